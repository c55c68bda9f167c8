"""Trained runs as results and policies: run directories of either trainer.

The ``--policy`` name table that turns ``run:DIR`` and ``learned`` into policies is
:mod:`apaa_jax.named_policies`, a layer above this one.
"""

from __future__ import annotations

import json
from pathlib import Path

import jax

from apaa_jax.env.scenario_io import params_from_dict
from apaa_jax.play.evaluation import agent_policy
from apaa_jax.training import metrics_log
from apaa_jax.training.checkpoint import Checkpointer
from apaa_jax.training.config import TrainConfig
from apaa_jax.training.loop import PaperProgram
from apaa_jax.training.make_train import make_train, seed_keys
from apaa_jax.training.result import RunResult
from apaa_jax.training.rundir import RunDirError, read_record, trainer_of
from apaa_jax.training.seed_blocks import SeedLayout


def program_for(config: TrainConfig, env_params, placement=None, meta: dict | None = None):
    """The :class:`~apaa_jax.training.host.Program` that trains ``config``: the generalist's
    for ``network=attention``, else the paper trainer's."""
    if config.network == "attention":
        from apaa_jax.training.generalist_loop import GeneralistProgram

        return GeneralistProgram(config, env_params, placement, meta)
    return PaperProgram(config, env_params, placement, meta)


def program_of(stored: dict):
    """The :class:`~apaa_jax.training.host.Program` of a stored run record (its config and
    scenario)."""
    return program_for(TrainConfig.from_dict(stored["config"]),
                       params_from_dict(stored["scenario"]))


def restore_state(run: Path, stored: dict, computed: bool = False):
    """``(bundle, state)`` of the newest checkpoint of the run in ``run`` (``stored``: its
    record): every computed seed of the run's layout (whole seed blocks,
    :mod:`apaa_jax.training.seed_blocks`), or only its seeds."""
    return _restore(program_of(stored), stored, Path(run), computed)


def _restore(program, stored: dict, run: Path, computed: bool = False):
    # The programs the run built, if this process ran it (shapes only: the restore fills
    # them; running init eagerly would compile each of its small ops on its own).
    train = program.programs()["train"]
    config = program.config
    layout = (SeedLayout.from_dict(stored["layout"]) if "layout" in stored
              else SeedLayout.of(config))
    template = jax.eval_shape(jax.vmap(train.init), seed_keys(config, layout.indices()))
    ck = Checkpointer(run / "checkpoints", keep=config.keep_checkpoints)
    try:
        state = ck.restore(template)
    finally:
        ck.close()
    return train, state if computed else layout.select(state)


def load_train_run(run_dir, computed: bool = False):
    """``(config, env_params, train, runner_state)`` of the newest checkpoint of a run of the
    paper-network trainer (``network=mlp``): the run's seeds, or with ``computed`` every seed
    its blocks computed (:mod:`apaa_jax.training.seed_blocks`)."""
    run = Path(run_dir)
    stored = read_record(run)
    if trainer_of(stored) != "paper":
        raise RunDirError(f"'{run}' is a network=attention (generalist) run: load its "
                          "policy with policy_from_run")
    program = program_of(stored)
    train, state = _restore(program, stored, run, computed)
    return program.config, program.env_params, train, state


def load_run(run_dir) -> RunResult:
    """The :class:`~apaa_jax.training.result.RunResult` of a run directory of either trainer
    (``train``, ``sweep``): the newest checkpoint's state and the logs and summary, the same
    result the host loop returned."""
    run = Path(run_dir)
    stored = read_record(run)
    program = program_of(stored)
    if trainer_of(stored) == "generalist" and "layout" not in stored:
        raise RunDirError(f"'{run}' is a generalist run from before runs recorded their seed "
                          "layout: use it as a policy (--policy run:DIR)")
    _, state = _restore(program, stored, run)
    logs = {name: metrics_log.read_csv(run / name) for name in program.logs
            if (run / name).exists()}
    summary_path = run / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    return run_result(program, stored, state, logs, summary, run)


def run_result(program, stored: dict, state, logs: dict, summary: dict, out: Path) -> RunResult:
    """The :class:`~apaa_jax.training.result.RunResult` of a run directory's record
    (``stored``), its state (the run's seeds) and its logs' columns (``{file name: columns}``;
    a missing log is empty)."""
    names = list(program.logs)
    return RunResult(config=program.config, env_params=program.env_params, state=state,
                     metrics=logs.get(names[0], {}),
                     evaluations=logs.get(names[1], {}) if len(names) > 1 else {},
                     summary=summary, train=program.programs()["train"], out_dir=Path(out),
                     meta=stored.get("meta", {}), trainer=program.trainer)


def _sized(policy, num_auvs: int, num_targets: int, where: str):
    """``policy`` that refuses scenarios of another size than the one it was trained on (as
    it is traced); :func:`check_policy_size` asks it the same before anything runs."""

    def refuse(n_u: int, n_m: int) -> None:
        if (n_u, n_m) != (num_auvs, num_targets):
            raise ValueError(f"{where} was trained with network=mlp on {num_auvs}x{num_targets} "
                             f"scenarios and cannot play {n_u}x{n_m}; evaluate it at its size or "
                             "train a network=attention generalist")

    def checked(key, state, params):
        refuse(state.auv_pos.shape[0], state.target_pos.shape[0])
        return policy(key, state, params)

    checked.refuse_size = refuse
    return checked


def check_policy_size(policy, num_auvs: int, num_targets: int) -> None:
    """Raise the ``ValueError`` that ``policy`` would raise on a ``num_auvs x num_targets``
    scenario (a paper-network run plays its own size only), without playing it: a command
    checks its ``--policy`` before it writes or trains anything. Any other policy plays every
    size: nothing to check."""
    refuse = getattr(policy, "refuse_size", None)
    if refuse is not None:
        refuse(num_auvs, num_targets)


def result_policy(result: RunResult, seed: int = 0, amended: bool = True):
    """The greedy (``eps = 0``) policy of seed ``seed`` of a result, unchecked: APAA plays
    its amended argmax unless ``amended=False`` (the plain Q argmax)."""
    train = result.train if result.train is not None else make_train(result.config,
                                                                      result.env_params)
    plain = getattr(train.agent, "plain_greedy", None)
    greedy = None if amended or plain is None else plain
    return agent_policy(train.agent, result.agent_state(seed), greedy)


def policy_from_run(run, *, seed: int = 0, amended: bool = True):
    """The greedy policy ``policy(key, state, params)`` of a run: a run directory or a
    :class:`~apaa_jax.training.result.RunResult`; it plays with
    :func:`~apaa_jax.play.rollout.rollout`, :func:`~apaa_jax.play.evaluation.evaluate_batch`
    and the CLI's ``--policy run:DIR``.

    A generalist run (``network=attention``) plays any size; a paper-network run plays its
    own size only (seed ``seed`` of the run; APAA amended unless ``amended=False``).
    """
    if isinstance(run, RunResult):
        where = f"run '{run.out_dir}'" if run.out_dir is not None else "the run"
        if not 0 <= seed < run.num_seeds:
            raise ValueError(f"seed must be in 0..{run.num_seeds - 1} for {where}, got {seed}")
        if run.trainer == "generalist":
            from apaa_jax.training.generalist import network_policy

            params = jax.tree.map(lambda x: x[seed], run.state.params)
            return network_policy(run.train.network, params, run.config.interface)
        return _sized(result_policy(run, seed, amended), run.env_params.num_auvs,
                      run.env_params.num_targets, where)
    run = Path(run)
    if trainer_of(read_record(run)) == "generalist":
        from apaa_jax.training.generalist import network_policy
        from apaa_jax.training.generalist_loop import load_generalist

        config, net, net_params = load_generalist(run, seed)
        return network_policy(net, net_params, config.interface)
    config, params, train, rs = load_train_run(run)
    if not 0 <= seed < config.num_seeds:
        raise ValueError(f"seed must be in 0..{config.num_seeds - 1} for '{run}', got {seed}")
    result = RunResult(config=config, env_params=params, state=rs, metrics={},
                       evaluations={}, summary={}, train=train, out_dir=run)
    return _sized(result_policy(result, seed, amended), params.num_auvs, params.num_targets,
                  f"run '{run}'")
