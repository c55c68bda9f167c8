"""Playing policies on scenarios: one episode (:mod:`~apaa_jax.play.rollout`), a replay of
recorded actions, and batched greedy evaluation on scenario sets
(:mod:`~apaa_jax.play.evaluation`). Below training, so the planner, the analysis and the
trainers all play episodes the same way.
"""
