"""The generalist trainer as a :class:`~apaa_jax.training.host.Program`: the attention
policy's phases (the imitation warm start, then its learner), seeds in seed blocks, and a
held-out learning curve.

A run directory holds ``config.json`` (the trainer, the :class:`TrainConfig`, the scenario
constants, the seed layout, the provenance), ``curve.csv`` (one row per seed and chunk:
training and held-out metrics), ``timing.json``, ``params.msgpack`` (the first seed's final
network; with several seeds ``seed_params.msgpack`` holds every seed's), ``summary.json``,
``references.json`` and Orbax ``checkpoints/``. :func:`load_generalist` reads the weights back.
"""

from __future__ import annotations

import json
from pathlib import Path

import jax
import numpy as np
from flax import serialization

import apaa_jax.pretrained
from apaa_jax.env.entities import entity_observation
from apaa_jax.env.environment import reset
from apaa_jax.play.evaluation import (
    evaluate_batch,
    evaluate_jit,
    heldout_keys,
    per_scenario,
    scenario_batch,
)
from apaa_jax.policies import CLASSICAL
from apaa_jax.training.checkpoint import CheckpointError
from apaa_jax.training.config import TrainConfig
from apaa_jax.training.generalist import (
    make_generalist_train,
    make_network,
    network_policy,
    size_template,
)
from apaa_jax.training.host import Program, run
from apaa_jax.training.placement import LocalPlacement
from apaa_jax.training.result import RunResult
from apaa_jax.training.resume import RESUMABLE_GENERALIST
from apaa_jax.training.rundir import RunDirError

CURVE_COLUMNS_BASE = ("seed", "iteration", "phase", "env_steps", "episodes",
                      "train_salvage_rate", "train_task_fraction", "reward")
"""Columns of ``curve.csv`` before the learner's own (its ``log_fields``: PPO's losses and
entropy, or DDQN's TD loss and epsilon) and the held-out ones (``heldout_<size>_<metric>``).
``phase`` is 0 for the imitation warm start and 1 for the learner; wall time is in
``timing.json``, so the curve holds only numbers a re-run reproduces."""
PARAMS_FILE = "params.msgpack"
"""The first seed's final network parameters (``flax.serialization``)."""
SEED_PARAMS_FILE = "seed_params.msgpack"
"""Every seed's final parameters, stacked along a leading seed axis (runs of 2+ seeds)."""
PHASE_CODES = {"imitation": 0, "expert": 2}
"""``curve.csv``'s ``phase``: 0 the imitation warm start, 2 expert iteration, 1 the learner."""
HELDOUT_METRICS = ("salvage_rate", "task_fraction")
"""The held-out numbers of the learning curve, per size."""
REFERENCE_POLICIES = ("random", "coalition")
"""The floor and the best classical allocator, drawn beside the learning curve."""


def heldout_batches(train, count: int) -> dict:
    """``{"UxM": params batch}``: the learning curve's held-out scenarios of every size."""
    return {f"{u}x{m}": scenario_batch(t, heldout_keys(count))
            for (u, m), t in zip(train.sizes, train.templates)}


def _fractions(metrics, batch) -> dict:
    """Mean salvage rate and task reward / max of one batch's episode metrics."""
    per = per_scenario(metrics, batch)
    return {k: float(np.mean(per[k])) for k in HELDOUT_METRICS}


def reference_metrics(batches: dict) -> dict:
    """``{size: {policy: {"salvage_rate", "task_fraction"}}}`` of :data:`REFERENCE_POLICIES`
    on the learning curve's held-out scenarios."""
    # evaluate_jit: one program per policy and batch shape for the whole process, so a second
    # run (a resume, a test) reuses what the first traced and compiled.
    return {label: {name: _fractions(evaluate_jit(CLASSICAL[name], batch), batch)
                    for name in REFERENCE_POLICIES} for label, batch in batches.items()}


def _lane(tree, s: int):
    return jax.tree.map(lambda x: x[s], tree)


class GeneralistProgram(Program):
    """The attention generalist (``network=attention``): PPO, DDQN or APAA after an optional
    imitation warm start, on random scenarios of ``config.generalist.sizes``."""

    trainer = "generalist"
    unit = "iteration"
    own_files = ("config.json", "curve.csv", "summary.json", "references.json", PARAMS_FILE,
                 SEED_PARAMS_FILE)
    resumable = RESUMABLE_GENERALIST

    def __init__(self, config, env_params, placement=None, meta=None):
        super().__init__(config, env_params, placement, meta)
        progs = self.programs()
        self.train, self.batches = progs["train"], progs["batches"]
        self.logs = {"curve.csv": CURVE_COLUMNS_BASE + self.train.log_fields + tuple(
            f"heldout_{s}_{k}" for s in self.batches for k in HELDOUT_METRICS)}

    def make(self):
        return make_generalist_train(self.config, self.env_params,
                                     initial_weights(self.config))

    def extras(self, train):
        return {"batches": heldout_batches(train, self.config.generalist.eval_scenarios)}

    def phases(self):
        return [("imitation", self.config.generalist.imitation_iterations),
                ("expert", self.config.generalist.expert_iterations),
                (self.config.algo, self.config.generalist.learn_iterations)]

    def chunk_length(self) -> int:
        return self.config.iters_per_call or 10

    def step_fn(self, train, phase, k):
        return lambda s: train.chunk(s, k, phase)

    def eval_fn(self, train, progs):
        batches, interface = progs["batches"], self.config.interface
        return lambda p: {label: evaluate_batch(network_policy(train.network, p, interface), b)
                          for label, b in batches.items()}

    def eval_input(self, state):
        return state.params

    def position(self, state) -> int:
        return int(np.asarray(state.iteration)[0])

    def describe(self, phase):
        return f"the generalist's {phase} program"

    def bar_desc(self):
        return f"generalist {self.config.algo}"

    def keep(self, name, done):
        return lambda r: int(r["iteration"]) <= done

    def chunk_rows(self, ctx, state, outs, start, end, phase):
        ev = ctx.evaluate(state)
        steps = self.layout.select(self.placement.to_host(state.env_steps))
        rows = []
        for s in range(self.config.num_seeds):
            logs = _lane(outs, s)
            row = [s, end, PHASE_CODES.get(phase, 1), float(steps[s]),
                   float(np.sum(logs["episodes"])), float(np.mean(logs["salvage_rate"])),
                   float(np.mean(logs["task_fraction"]))]
            row += [float(np.mean(logs[n])) for n in ("reward", *self.train.log_fields)]
            for label, batch in self.batches.items():
                fr = _fractions(_lane(ev[label], s), batch)
                row += [fr[k] for k in HELDOUT_METRICS]
            rows.append(row)
        return {"curve.csv": rows}

    def bar_fields(self, outs, rows, k, dt):
        cols = self.logs["curve.csv"]
        first = next(iter(self.batches))
        task = np.mean([r[cols.index(f"heldout_{first}_task_fraction")] for r in rows["curve.csv"]])
        return {f"held-out {first} task": f"{task:.3f}",
                "env steps": f"{rows['curve.csv'][0][cols.index('env_steps')]:.2e}"}

    def finish(self, ctx, state, stopped):
        if ctx.writer:
            write_params(ctx.out, self.layout.select(self.placement.to_host(state.params)),
                         self.config.num_seeds)
            if not (ctx.out / "references.json").exists():
                (ctx.out / "references.json").write_text(
                    json.dumps(reference_metrics(self.batches), indent=1))
        curve = ctx.logged("curve.csv")
        extra = {"env_steps": float(self.layout.select(self.placement.to_host(
            state.env_steps))[0])}
        if len(curve):
            last = curve["iteration"] == curve["iteration"].max()
            extra["final"] = {c: float(np.mean(v[last])) for c, v in curve.items()
                              if c not in ("seed",)}
            extra["final_per_seed"] = {c: [float(x) for x in v[last]] for c, v in curve.items()
                                       if c.startswith("heldout_")}
        if self.config.algo == "apaa" and stopped is None:
            extra["heldout_amended"] = amended_heldout(self.train, self.layout.select(state),
                                                       self.batches)
        return {}, extra


def write_params(out: Path, seed_params, seeds: int) -> None:
    """``params.msgpack`` (the first seed's network) and, with 2+ seeds,
    ``seed_params.msgpack`` (every seed's, stacked) from seed-batched parameters."""
    params = jax.device_get(seed_params)
    (out / PARAMS_FILE).write_bytes(serialization.to_bytes(_lane(params, 0)))
    if seeds > 1:
        (out / SEED_PARAMS_FILE).write_bytes(serialization.to_bytes(params))


def amended_heldout(train, gs, batches: dict) -> dict:
    """``{size: {"salvage_rate", "task_fraction"}}``, the mean over seeds, of an APAA run's
    amended greedy policy on the learning curve's held-out scenarios of each training size
    (``gs``: the seed-batched final state; the plain greedy network is the curve's last row).
    One program per size, vmapped over the seeds."""
    from apaa_jax.training.generalist_learners import amended_policy

    seeds = int(np.asarray(gs.iteration).shape[0])
    out = {}
    for i, (label, batch) in enumerate(batches.items()):
        metrics = jax.jit(jax.vmap(lambda p, size, b=batch: evaluate_batch(
            amended_policy(train.learner, p, size), b)))(gs.params, gs.learner.sizes[i])
        per_seed = [_fractions(_lane(metrics, s), batch) for s in range(seeds)]
        out[label] = {k: float(np.mean([f[k] for f in per_seed])) for k in HELDOUT_METRICS}
    return out


def run_generalist(config: TrainConfig, env_params, out_dir, *, resume: bool = False,
                   overwrite: bool = False, progress: bool = True, log=print,
                   max_wall_s: float | None = None, placement=None,
                   meta: dict | None = None) -> RunResult:
    """Train the attention generalist of ``config`` (``num_seeds`` seeds in seed blocks) into
    ``out_dir``; returns the :class:`~apaa_jax.training.result.RunResult` (``metrics``: the
    columns of ``curve.csv``).

    ``env_params`` gives the model constants (and the size when ``config.generalist.sizes`` is
    empty). Resume, Ctrl-C, ``max_wall_s`` and TensorBoard are the host loop's
    (:func:`apaa_jax.training.host.run`)."""
    program = GeneralistProgram(config, env_params,
                                LocalPlacement() if placement is None else placement, meta)
    return run(program, out_dir, resume=resume, overwrite=overwrite, progress=progress,
               log=log, max_wall_s=max_wall_s)


SHIPPED_WEIGHTS = Path(apaa_jax.pretrained.__file__).resolve().parent / "generalist"
"""The folder ``init_weights=learned`` names: the shipped generalist's weights."""


def initial_weights(config: TrainConfig):
    """The network weights ``init_weights`` names (NumPy leaves), or None for a random
    start. Raises ``RunDirError`` naming the folder when it holds no generalist's weights, and
    ``ValueError`` when their network differs from this run's."""
    name = config.generalist.init_weights
    if not name:
        return None
    folder = SHIPPED_WEIGHTS if name == "learned" else Path(name)
    try:
        stored, _, net_params = load_generalist(folder)
    except RunDirError as err:
        raise RunDirError(f"config field 'init_weights': {err}") from None
    for field in ("attention_dim", "attention_heads"):
        if getattr(stored.generalist, field) != getattr(config.generalist, field):
            raise ValueError(f"config field 'init_weights' names weights with {field}="
                             f"{getattr(stored.generalist, field)}, but this run has "
                             f"{field}={getattr(config.generalist, field)}")
    if stored.interface != config.interface:
        raise ValueError(f"config field 'init_weights' names weights of interface="
                         f"{stored.interface!r}, but this run has interface={config.interface!r}")
    return net_params


def load_generalist(run_dir, seed: int = 0):
    """``(config, network, net_params)`` of a generalist run directory (or the shipped
    weights' folder): seed ``seed`` (its position in the run). Errors name the file and
    what is wrong with it."""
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
    if not 0 <= seed < config.num_seeds:
        raise ValueError(f"seed must be in 0..{config.num_seeds - 1} for '{run}', got {seed}")
    network = make_network(config)
    # Plain NumPy leaves: the weights may first be loaded while a policy is being traced,
    # and must then become constants of that program, not tracers that outlive it.
    t = size_template(3, 5)
    with jax.ensure_compile_time_eval():
        _, s0 = reset(None, t)
        shapes = jax.eval_shape(network.init, jax.random.PRNGKey(0), entity_observation(s0, t))
    like = jax.tree.map(lambda x: np.zeros(x.shape, x.dtype), shapes)
    if seed > 0:
        params_path = run / SEED_PARAMS_FILE
        like = jax.tree.map(lambda x: np.zeros((config.num_seeds, *x.shape), x.dtype), like)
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
    if seed > 0:
        net_params = _lane(net_params, seed)
    return config, network, net_params
