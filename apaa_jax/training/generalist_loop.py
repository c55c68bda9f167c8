"""The generalist trainer's host loop: compiled chunks, a held-out learning curve, the run
directory, checkpoints and resume.

A run directory holds ``config.json`` (the :class:`TrainConfig` and the scenario constants),
``curve.csv`` (one row per chunk: env steps, wall time, training and held-out metrics),
``params.msgpack`` (the final network), ``summary.json`` and Orbax ``checkpoints/``.
:func:`load_generalist` reads it back as a policy.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import jax
import numpy as np
from flax import serialization

from apaa_jax.env.entities import entity_observation
from apaa_jax.env.environment import reset
from apaa_jax.env.scenario_io import params_to_dict
from apaa_jax.play.evaluation import (
    evaluate_batch,
    evaluate_jit,
    heldout_keys,
    per_scenario,
    scenario_batch,
)
from apaa_jax.policies import CLASSICAL
from apaa_jax.progress import Bar
from apaa_jax.training import interrupt, metrics_log, rundir
from apaa_jax.training.checkpoint import Checkpointer, CheckpointError
from apaa_jax.training.config import TrainConfig
from apaa_jax.training.generalist import (
    make_generalist_train,
    make_network,
    network_policy,
    size_template,
)
from apaa_jax.training.program_cache import PROGRAM_CACHE_SIZE, ProgramCache
from apaa_jax.training.provenance import provenance
from apaa_jax.training.resume import RESUMABLE_GENERALIST
from apaa_jax.training.rundir import RunDirError

CURVE_COLUMNS_BASE = ("iteration", "phase", "env_steps", "episodes", "wall_s", "train_salvage_rate",
                      "train_task_fraction", "reward")
"""Columns of ``curve.csv`` before the learner's own (its ``log_fields``: PPO's losses and
entropy, or DDQN's TD loss and epsilon) and the held-out ones (``heldout_<size>_<metric>``)."""
PARAMS_FILE = "params.msgpack"
"""The final network parameters (``flax.serialization``)."""
_OWN_FILES = ("config.json", "curve.csv", "summary.json", "references.json", PARAMS_FILE)


REFERENCE_POLICIES = ("random", "coalition")
"""The floor and the best classical allocator, drawn beside the learning curve."""


def heldout_batches(train, count: int) -> dict:
    """``{"UxM": params batch}``: the learning curve's held-out scenarios of every size."""
    return {f"{u}x{m}": scenario_batch(t, heldout_keys(count))
            for (u, m), t in zip(train.sizes, train.templates)}


def _fractions(metrics, batch) -> dict:
    """Mean salvage rate and task reward / max of one batch's episode metrics."""
    per = per_scenario(metrics, batch)
    return {k: float(np.mean(per[k])) for k in ("salvage_rate", "task_fraction")}


def reference_metrics(batches: dict) -> dict:
    """``{size: {policy: {"salvage_rate", "task_fraction"}}}`` of :data:`REFERENCE_POLICIES`
    on the learning curve's held-out scenarios."""
    # evaluate_jit: one program per policy and batch shape for the whole process, so a second
    # run (a resume, a test) reuses what the first traced and compiled.
    out = {}
    for label, batch in batches.items():
        out[label] = {name: _fractions(evaluate_jit(CLASSICAL[name], batch), batch)
                      for name in REFERENCE_POLICIES}
    return out


_PROGRAMS = ProgramCache(PROGRAM_CACHE_SIZE)


def _programs(config: TrainConfig, env_params, scenario_record: dict) -> dict:
    """The trainer, held-out batches and jitted programs of one configuration, built once per
    process (:mod:`~apaa_jax.training.program_cache`: keyed by the configuration, the
    scenario and the JAX and XLA flags, as the paper trainer's)."""

    def build():
        train = make_generalist_train(config, env_params)
        batches = heldout_batches(train, config.eval_scenarios)
        eval_fn = jax.jit(lambda p: {k: evaluate_batch(network_policy(train.network, p,
                                                                      config.interface), b)
                                     for k, b in batches.items()})
        return {"train": train, "batches": batches, "eval": eval_fn,
                "init": jax.jit(train.init), "chunks": {}}

    return _PROGRAMS.get((config, json.dumps(scenario_record, sort_keys=True)), build)


def _chunks(config: TrainConfig):
    """``[(phase, iterations), ...]`` of the run, at most ``iters_per_call`` (or 10) each."""
    k = config.iters_per_call or 10
    out = []
    for phase, total in (("imitation", config.imitation_iterations),
                         (config.algo, config.ppo_iterations)):
        done = 0
        while done < total:
            out.append((phase, min(k, total - done)))
            done += out[-1][1]
    return out


def run_generalist(config: TrainConfig, env_params, out_dir, *, resume: bool = False,
                   overwrite: bool = False, progress: bool = True, log=print,
                   max_wall_s: float | None = None) -> dict:
    """Train the attention generalist of ``config`` into ``out_dir``; returns the summary.

    ``env_params`` gives the model constants (and the size when ``config.sizes`` is empty).
    ``resume`` continues from the newest checkpoint and gives the numbers of an uninterrupted
    run. ``max_wall_s`` stops after the first chunk that ends past that much wall time (this
    segment's, compile included) and keeps what was trained: ``summary.json`` then says
    ``"stopped": "time limit"``, and ``--resume`` with the same config continues the run.
    SIGINT stops after the chunk in flight and its checkpoint, raising
    :class:`~apaa_jax.training.interrupt.Interrupted` at that iteration.
    """
    with interrupt.deferred():
        return _run_generalist(config, env_params, Path(out_dir), resume, overwrite, progress,
                               log, max_wall_s)


def _run_generalist(config, env_params, out, resume, overwrite, progress, log,
                    max_wall_s) -> dict:
    record = {"trainer": "generalist", "config": config.to_dict(),
              "scenario": params_to_dict(env_params), "provenance": provenance()}
    record = rundir.prepare(out, record, resume=resume, overwrite=overwrite,
                            resumable=RESUMABLE_GENERALIST, own_files=_OWN_FILES)

    progs = _programs(config, env_params, record["scenario"])
    train, batches = progs["train"], progs["batches"]
    if not (out / "references.json").exists():
        (out / "references.json").write_text(json.dumps(reference_metrics(batches), indent=1))
    columns = CURVE_COLUMNS_BASE + train.log_fields + tuple(f"heldout_{s}_{k}" for s in batches
                                         for k in ("salvage_rate", "task_fraction"))
    gs = progs["init"](jax.random.PRNGKey(config.seed))
    ck = Checkpointer(out / "checkpoints", keep=config.keep_checkpoints)
    chunks = _chunks(config)
    done_chunks, prev_wall = 0, 0.0
    if resume:
        gs = ck.restore(gs)
        (out / "config.json").write_text(json.dumps(record, indent=1))
        it = int(gs.iteration)
        bounds = np.cumsum([k for _, k in chunks])
        done_chunks = int(np.searchsorted(bounds, it, side="right"))
        metrics_log.truncate(out / "curve.csv", lambda r: int(r["iteration"]) <= it)
        timing = out / "summary.json"
        prev_wall = json.loads(timing.read_text()).get("wall_s", 0.0) if timing.exists() else 0.0
        log(f"resuming '{out}' at iteration {it}")

    fns, eval_fn = progs["chunks"], progs["eval"]
    total_it = sum(k for _, k in chunks)
    if interrupt.requested():  # Ctrl-C before the first chunk
        if ck.latest_step() is None:
            ck.save(int(gs.iteration), gs)
        ck.close()
        interrupt.stop_here(int(gs.iteration), total_it, "iteration")
    t_start = time.perf_counter()
    compile_s = 0.0

    def compile_chunk(phase: str, k: int) -> None:
        """Compile the ``phase`` chunk of ``k`` iterations, saying so before and how long it
        took after (it can take a while, with nothing else on screen)."""
        nonlocal compile_s
        log(f"compiling the generalist's {phase} program ({k}-iteration chunks) ...")
        t_c = time.perf_counter()
        fns[(phase, k)] = jax.jit(lambda s, k=k, im=phase == "imitation": train.chunk(s, k, im)
                                  ).lower(gs).compile()
        took = time.perf_counter() - t_c
        compile_s += took
        log(f"compiled the generalist's {phase} program in {took:.1f} s")

    last = {}
    stopped = None
    todo = chunks[done_chunks:]
    # The first chunk compiles before the bar is drawn, so its lines come first.
    if todo and tuple(todo[0]) not in fns:
        compile_chunk(*todo[0])
    bar = Bar(total_it, initial=int(gs.iteration), unit="it", enabled=progress,
              desc=f"generalist {config.algo}")
    for index, (phase, k) in enumerate(todo):
        key = (phase, k)
        if key not in fns:  # the next phase, or a shorter last chunk
            compile_chunk(phase, k)
        gs, logs = fns[key](gs)
        logs = jax.device_get(logs)
        ev = jax.device_get(eval_fn(gs.params))
        wall = prev_wall + time.perf_counter() - t_start
        row = {"iteration": int(gs.iteration), "phase": phase, "env_steps": float(gs.env_steps),
               "episodes": float(np.sum(logs["episodes"])), "wall_s": wall,
               "train_salvage_rate": float(np.mean(logs["salvage_rate"])),
               "train_task_fraction": float(np.mean(logs["task_fraction"])),
               **{n: float(np.mean(logs[n])) for n in ("reward", *train.log_fields)}}
        for label, b in batches.items():
            for metric, value in _fractions(ev[label], b).items():
                row[f"heldout_{label}_{metric}"] = value
        metrics_log.append_rows(out / "curve.csv", columns,
                                [[row[c] if c != "phase" else (0 if phase == "imitation" else 1)
                                  for c in columns]])
        ck.save(int(gs.iteration), gs)
        last = row
        first = next(iter(batches))
        bar.advance(k, {"phase": phase,
                        f"held-out {first} task": f"{row[f'heldout_{first}_task_fraction']:.3f}",
                        "env steps": f"{row['env_steps']:.2e}"})
        (out / "summary.json").write_text(json.dumps(
            {"wall_s": wall, "compile_s": compile_s, "env_steps": row["env_steps"],
             "iterations": row["iteration"], "finished": False}, indent=1))
        if (max_wall_s is not None and time.perf_counter() - t_start > max_wall_s
                and index + 1 < len(todo)):
            stopped = "time limit"
            log(f"stopping at iteration {int(gs.iteration)}: past the time limit of "
                f"{max_wall_s:.0f} s (--resume continues)")
            break
        interrupt.note(int(gs.iteration), total_it, "iteration")
        if interrupt.requested() and index + 1 < len(todo):
            bar.close()
            ck.close()
            interrupt.stop_here(int(gs.iteration), total_it, "iteration")
    bar.close()
    ck.close()
    (out / PARAMS_FILE).write_bytes(serialization.to_bytes(jax.device_get(gs.params)))
    summary = {"wall_s": prev_wall + time.perf_counter() - t_start, "compile_s": compile_s,
               "env_steps": float(gs.env_steps), "iterations": int(gs.iteration),
               "finished": stopped is None, "stopped": stopped, "final": last}
    if config.algo == "apaa":
        summary["heldout_amended"] = amended_heldout(train, gs, batches)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def amended_heldout(train, gs, batches: dict) -> dict:
    """``{size: {"salvage_rate", "task_fraction"}}`` of an APAA run's amended greedy policy
    on the learning curve's held-out scenarios of each training size (the plain greedy
    network is the curve's last row)."""
    from apaa_jax.training.generalist_learners import amended_policy

    out = {}
    for (label, batch), size_state in zip(batches.items(), gs.learner.sizes):
        policy = amended_policy(train.learner, gs.params, size_state)
        metrics = jax.jit(lambda b, pol=policy: evaluate_batch(pol, b))(batch)
        out[label] = _fractions(metrics, batch)
    return out


def load_generalist(run_dir):
    """``(config, network, net_params)`` of a generalist run directory (or the shipped
    weights' folder). Errors name the file and what is wrong with it."""
    run = Path(run_dir)
    cfg_path, params_path = run / "config.json", run / PARAMS_FILE
    if not cfg_path.exists() or not params_path.exists():
        raise RunDirError(f"'{run}' is not a finished generalist run: it needs config.json and "
                          f"{PARAMS_FILE}")
    try:
        record = json.loads(cfg_path.read_text())
        config = TrainConfig.from_dict(record["config"])
    except (json.JSONDecodeError, KeyError, TypeError) as err:
        raise RunDirError(f"'{cfg_path}' is not a generalist run config ({err})") from None
    if config.network != "attention":
        raise RunDirError(f"'{run}' was trained with network={config.network!r}, not attention")
    network = make_network(config)
    # Plain NumPy leaves: the weights may first be loaded while a policy is being traced,
    # and must then become constants of that program, not tracers that outlive it.
    t = size_template(3, 5)
    with jax.ensure_compile_time_eval():
        _, s0 = reset(None, t)
        shapes = jax.eval_shape(network.init, jax.random.PRNGKey(0), entity_observation(s0, t))
    like = jax.tree.map(lambda x: np.zeros(x.shape, x.dtype), shapes)
    try:
        net_params = serialization.from_bytes(like, params_path.read_bytes())
    except Exception as err:  # msgpack raises many types for a corrupt file
        raise CheckpointError(f"'{params_path}' is corrupt or does not match the network of "
                              f"its config.json ({type(err).__name__})") from None
    net_params = jax.tree.map(np.asarray, net_params)
    for a, b in zip(jax.tree.leaves(like), jax.tree.leaves(net_params)):
        if a.shape != b.shape:
            raise CheckpointError(f"'{params_path}' holds an array of shape {b.shape} where the "
                                  f"network of its config.json has {a.shape}")
    return config, network, net_params
