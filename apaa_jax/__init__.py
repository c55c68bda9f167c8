"""apaa_jax: multi-AUV task allocation in ocean currents with Automatic Policy Amendment
(APAA), on JAX.

The names a researcher needs, importable from the package itself (loaded on first use, so
``import apaa_jax`` stays cheap):

Scenarios
    ``paper_params()``: the paper's scenario (Tables 6-8) as ``EnvParams``;
    ``random_params(key, config)``: a random scenario (Sec. 6.1) of a
    ``RandomScenarioConfig(num_auvs=..., num_targets=...)``;
    ``load_scenario(path)``: a scenario JSON file;
    ``draw_forecast(key, params, config)``: the scenario with a forecast, drawn around its
    truth by a ``ForecastErrorConfig(rms=...)``, that every decision reads while the truth
    moves the AUVs (``docs/forecast.md``).
Policies and episodes
    ``POLICIES``: name -> ``policy(key, state, params)`` (the classical allocators and the
    shipped generalist, as ``--policy`` spells them);
    ``rollout(key, params, policy)``: one episode, ``(initial state, final state,
    trajectory)``; ``evaluate_batch(policy, params_batch)``: one episode per scenario of a
    batch, vmapped; ``beam_search(params, width, objective)``: the best plan found over
    joint actions (the optimality-gap yardstick).
Training
    ``TrainConfig(algo=..., episodes=...)``: every setting of a run;
    ``make_train(config, env_params)``: the pure ``init``/``chunk``/``evaluate`` functions
    (``jit``/``vmap`` them yourself); ``run_training(config, env_params, out_dir, ...)``:
    the host loop with logs, checkpoints and resume, returning a ``RunResult``;
    ``load_run(dir)``: the same ``RunResult`` from a run directory;
    ``policy_from_run(dir_or_result, amended=True)``: a trained run's greedy policy.
Errors
    ``MissingExtra``: the ``ImportError`` of a feature whose optional extra (``ocean``,
    ``ecosystem``, ``tensorboard``) is not installed; its message names the extra and the
    pip commands.

Packages: :mod:`apaa_jax.env` (the model: current, dynamics, rewards, observations),
:mod:`apaa_jax.policies` (allocators), :mod:`apaa_jax.learners` (DDQN, PER, PPO-Clip,
networks), :mod:`apaa_jax.amendment` (TSM, APAM and the amended action, Sec. 5),
:mod:`apaa_jax.training` (the training programs and the host loop),
:mod:`apaa_jax.planning` (beam search), :mod:`apaa_jax.analysis` (report statistics) and
:mod:`apaa_jax.reports` (report tables and figures). ``docs/api.md`` walks through them.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_EXPORTS = {
    "TrainConfig": "apaa_jax.training.config",
    "make_train": "apaa_jax.training.make_train",
    "run_training": "apaa_jax.training.loop",
    "RunResult": "apaa_jax.training.result",
    "load_run": "apaa_jax.training.runs",
    "policy_from_run": "apaa_jax.training.runs",
    "paper_params": "apaa_jax.env.scenarios",
    "random_params": "apaa_jax.env.scenarios",
    "RandomScenarioConfig": "apaa_jax.env.scenarios",
    "load_scenario": "apaa_jax.env.scenario_io",
    "ForecastErrorConfig": "apaa_jax.env.forecast",
    "draw_forecast": "apaa_jax.env.forecast",
    "POLICIES": "apaa_jax.named_policies",
    "evaluate_batch": "apaa_jax.play.evaluation",
    "beam_search": "apaa_jax.planning",
    "rollout": "apaa_jax.play.rollout",
    "MissingExtra": "apaa_jax.env.extras",
}
"""Public name -> the module that defines it."""

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'apaa_jax' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
