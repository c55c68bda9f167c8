"""Trained runs as policies: run directories of either trainer, and the shipped generalist.

A *policy spec* is what the CLI's ``--policy`` takes: the name of a classical allocator
(``random``, ``heading``, ``greedy``, ``assign``, ``coalition``), ``learned`` (the pretrained
generalist shipped inside the package) or ``run:DIR`` (a run directory written by ``train``).
"""

from __future__ import annotations

import json
from pathlib import Path

import jax

from apaa_jax.env.scenario_io import params_from_dict
from apaa_jax.training.checkpoint import Checkpointer
from apaa_jax.training.config import TrainConfig
from apaa_jax.training.evaluation import agent_policy
from apaa_jax.training.loop import RunDirError
from apaa_jax.training.make_train import make_train, seed_keys

PRETRAINED_DIR = Path(__file__).resolve().parent.parent / "pretrained" / "generalist"
"""The shipped generalist: ``config.json`` and ``params.msgpack`` of a ``train --preset
generalist`` run (``docs/generalization.md`` has the command and its held-out results)."""


def load_train_run(run_dir):
    """``(config, env_params, train, runner_state)`` of the newest checkpoint of a run of the
    paper-network trainer (``network=mlp``)."""
    run = Path(run_dir)
    cfg_path = run / "config.json"
    if not cfg_path.exists():
        raise RunDirError(f"'{run}' holds no config.json (not a training run directory)")
    stored = json.loads(cfg_path.read_text())
    config = TrainConfig.from_dict(stored["config"])
    params = params_from_dict(stored["scenario"])
    train = make_train(config, params)
    # Shapes only: the restore fills them (running init eagerly would compile each of its
    # small ops on its own, seconds of work for arrays that are overwritten).
    template = jax.eval_shape(jax.vmap(train.init), seed_keys(config))
    ck = Checkpointer(run / "checkpoints", keep=config.keep_checkpoints)
    try:
        state = ck.restore(template)
    finally:
        ck.close()
    return config, params, train, state


def _sized(policy, num_auvs: int, num_targets: int, where: str):
    """``policy`` that refuses scenarios of another size than the one it was trained on."""

    def checked(key, state, params):
        n_u, n_m = state.auv_pos.shape[0], state.target_pos.shape[0]
        if (n_u, n_m) != (num_auvs, num_targets):
            raise ValueError(f"{where} was trained with network=mlp on {num_auvs}x{num_targets} "
                             f"scenarios and cannot play {n_u}x{n_m}; evaluate it at its size or "
                             "train a network=attention generalist")
        return policy(key, state, params)

    return checked


def policy_from_run(run_dir, *, seed: int = 0, amended: bool = True):
    """The greedy policy ``policy(key, state, params)`` of a run directory.

    A generalist run (``network=attention``) plays any size; a paper-network run plays its
    own size only (seed ``seed`` of the run; APAA amended unless ``amended=False``).
    """
    run = Path(run_dir)
    cfg_path = run / "config.json"
    if not cfg_path.exists():
        raise RunDirError(f"'{run}' holds no config.json (not a training run directory)")
    try:
        network = json.loads(cfg_path.read_text())["config"].get("network", "mlp")
    except (json.JSONDecodeError, KeyError, TypeError) as err:
        raise RunDirError(f"'{cfg_path}' is not a run config ({err})") from None
    if network == "attention":
        from apaa_jax.training.generalist import network_policy
        from apaa_jax.training.generalist_loop import load_generalist

        config, net, net_params = load_generalist(run)
        return network_policy(net, net_params, config.interface)
    config, params, train, rs = load_train_run(run)
    if not 0 <= seed < config.num_seeds:
        raise ValueError(f"seed must be in 0..{config.num_seeds - 1} for '{run}', got {seed}")
    agent_state = jax.tree.map(lambda x: x[seed], rs.agent)
    greedy = None if amended or not hasattr(train.agent, "plain_greedy") else train.agent.plain_greedy
    return _sized(agent_policy(train.agent, agent_state, greedy), params.num_auvs,
                  params.num_targets, f"run '{run}'")


_PRETRAINED = {}


def pretrained_policy():
    """The shipped generalist's greedy policy (loaded once)."""
    if "policy" not in _PRETRAINED:
        if not (PRETRAINED_DIR / "params.msgpack").exists():
            raise RunDirError(f"the pretrained generalist is missing from '{PRETRAINED_DIR}'")
        _PRETRAINED["policy"] = policy_from_run(PRETRAINED_DIR)
    return _PRETRAINED["policy"]


def policy_from_spec(spec: str):
    """The policy a ``--policy`` spec names (see the module docstring)."""
    from apaa_jax.policies import POLICIES

    if spec.startswith("run:"):
        return policy_from_run(spec[len("run:"):])
    if spec in POLICIES:
        return POLICIES[spec]
    raise ValueError(f"--policy must be one of {sorted(POLICIES)} or run:DIR, got {spec!r}")
