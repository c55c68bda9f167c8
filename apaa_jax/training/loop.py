"""The paper trainer as a :class:`~apaa_jax.training.host.Program`: ``make_train``'s
episode-synchronous iterations, ``metrics.csv`` (one row per seed and episode), ``eval.csv``
(a greedy episode per seed every ``eval_every`` episodes, and at the end).

:func:`run_training` runs it in the one host loop (:func:`apaa_jax.training.host.run`).
"""

from __future__ import annotations

import numpy as np

from apaa_jax.progress import train_fields
from apaa_jax.training import metrics_log
from apaa_jax.training.config import TrainConfig
from apaa_jax.training.host import Program, run, timeline_columns
from apaa_jax.training.make_train import make_train
from apaa_jax.training.placement import LocalPlacement
from apaa_jax.training.result import RunResult
from apaa_jax.training.resume import RESUMABLE

__all__ = ["PaperProgram", "chunk_fn", "programs", "run_training", "timeline_columns"]

PHASE = "learn"
"""The paper trainer's one phase."""


def _scheduled_eval(prev_episodes: int, episodes: int, eval_every: int) -> bool:
    """A chunk that ends past a multiple of ``eval_every`` is followed by an evaluation."""
    return episodes // eval_every > prev_episodes // eval_every


class PaperProgram(Program):
    """DDQN, PER, PPO or APAA on the paper's MLP (``network=mlp``), on one scenario."""

    trainer = "paper"
    unit = "episode"
    logs = {"metrics.csv": metrics_log.TRAIN_COLUMNS, "eval.csv": metrics_log.EVAL_COLUMNS}
    own_files = ("config.json", "metrics.csv", "eval.csv", "summary.json")
    resumable = RESUMABLE
    split_calls = True  # a chunk is one lax.scan: every output stacks (seeds, K, E)

    def __init__(self, config, env_params, placement=None, meta=None):
        super().__init__(config, env_params, placement, meta)
        self._last_eval = None  # episode of this segment's newest evaluation

    def make(self):
        return make_train(self.config, self.env_params)

    def phases(self):
        return [(PHASE, self.config.iterations)]

    def chunk_length(self) -> int:
        return self.config.chunk_iterations

    def step_fn(self, train, phase, k):
        return lambda r: train.chunk(r, k)

    def eval_fn(self, train, progs):
        return train.evaluate

    def eval_input(self, state):
        return state.agent

    def position(self, state) -> int:
        return int(np.asarray(state.episodes)[0]) // self.config.num_envs

    def per_iteration(self) -> int:
        return self.config.num_envs

    def bar_desc(self) -> str:
        return self.config.algo

    def keep(self, name, done):
        E, K = self.config.num_envs, self.config.chunk_iterations
        episodes = done * E
        if name == "metrics.csv":
            return lambda r: int(r["episode"]) <= episodes
        # An evaluation at the checkpoint itself stays only if an uninterrupted run (chunks
        # of K from the start) would have made it too, not just as a shorter run's final one.
        keep_last = done % K == 0 and _scheduled_eval((done - K) * E, episodes,
                                                      self.config.paper.eval_every)
        return lambda r: (int(r["episode"]) < episodes
                          or (int(r["episode"]) == episodes and keep_last))

    def chunk_rows(self, ctx, state, outs, start, end, phase):
        E = self.config.num_envs
        rows = {"metrics.csv": metrics_log.training_rows(outs["metrics"], outs["epsilon"],
                                                         start * E)}
        if _scheduled_eval(start * E, end * E, self.config.paper.eval_every):
            rows["eval.csv"] = metrics_log.eval_rows(ctx.evaluate(state).metrics, end * E)
            self._last_eval = end * E
        return rows

    def bar_fields(self, outs, rows, k, dt):
        E, S = self.config.num_envs, self.config.num_seeds
        tcr = float(np.mean(np.asarray(outs["metrics"].tcr)))
        # PPO samples its policy: no epsilon to show.
        eps = (float(np.mean(np.asarray(outs["epsilon"])[:, -1]))
               if self.config.algo != "ppo" else None)
        return train_fields(tcr, k * E * S / max(dt, 1e-9), eps)

    def finish(self, ctx, state, stopped):
        total = self.config.iterations * self.config.num_envs
        last = self._last_eval
        if last is None:
            logged = ctx.logged("eval.csv")
            last = int(logged["episode"].max()) if len(logged) else None
        rows = {}
        # Every finished run ends with an evaluation of its final state (also a resumed one);
        # a stopped one does not, so that a resume continues exactly.
        if last != total and stopped is None:
            rows["eval.csv"] = metrics_log.eval_rows(ctx.evaluate(state).metrics, total)
        return rows, {}


def programs(config: TrainConfig, env_params, placement=None) -> dict:
    """The trainer and block programs :func:`run_training` uses for ``config`` on
    ``env_params`` (the same objects while they are in this process's cache)."""
    return PaperProgram(config, env_params, placement).programs()


def chunk_fn(config: TrainConfig, env_params, k: int, state, placement=None):
    """The compiled ``k``-iteration chunk of the run's program: a run, and a replay of its
    first episodes, call the same executable."""
    return PaperProgram(config, env_params, placement).compiled_chunk(PHASE, k, state)


def run_training(config: TrainConfig, env_params, out_dir, *, resume: bool = False,
                 overwrite: bool = False, progress: bool = True, log=print,
                 placement=None, meta: dict | None = None,
                 max_wall_s: float | None = None) -> RunResult:
    """Train ``config.num_seeds`` seeds on ``env_params`` into ``out_dir``; returns the
    :class:`~apaa_jax.training.result.RunResult` (final state, per-episode metrics and
    evaluations as arrays, summary).

    Writes ``config.json``, ``metrics.csv``, ``eval.csv``, ``timing.json``, ``summary.json``
    and ``checkpoints/`` (Orbax, one per chunk); resume, Ctrl-C, ``max_wall_s`` and
    TensorBoard are the host loop's (:func:`apaa_jax.training.host.run`).

    ``placement`` (default :class:`~apaa_jax.training.placement.LocalPlacement`) decides where
    the seeds run; with :class:`~apaa_jax.training.placement.SeedSharded` every process of a
    ``jax.distributed`` job calls this, the seeds are split over all devices, and process 0
    writes the logs. ``meta`` (JSON) is stored in ``config.json`` beside the config for
    readers of the run (e.g. the scenario's name); resume does not compare it.
    """
    program = PaperProgram(config, env_params,
                           LocalPlacement() if placement is None else placement, meta)
    return run(program, out_dir, resume=resume, overwrite=overwrite, progress=progress,
               log=log, max_wall_s=max_wall_s)
