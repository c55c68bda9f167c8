"""Training: the compiled programs and the host loop around them.

- :mod:`~apaa_jax.training.config`: :class:`TrainConfig`, every setting of a run;
- :mod:`~apaa_jax.training.make_train`: ``make_train(config, env_params)``, the pure
  ``init``/``chunk``/``evaluate`` functions of one seed;
- :mod:`~apaa_jax.training.loop`: ``run_training``, the host loop (logs, checkpoints, resume,
  TensorBoard) returning a :class:`~apaa_jax.training.result.RunResult`;
- :mod:`~apaa_jax.training.runs`: ``load_run`` and ``policy_from_run`` of run directories;
- :mod:`~apaa_jax.play.evaluation`: batched greedy evaluation on scenario sets;
- :mod:`~apaa_jax.play.rollout`: one episode of a policy, or a replay of actions.
"""
