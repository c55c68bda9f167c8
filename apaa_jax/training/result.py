"""What a training run produced, in memory: :class:`RunResult`.

:func:`~apaa_jax.training.loop.run_training` returns one, and
:func:`~apaa_jax.training.runs.load_run` rebuilds the same one from a run directory, so a
report is written from the numbers themselves, never from files just written.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np


@dataclasses.dataclass(frozen=True, eq=False)
class RunResult:
    """One finished (or stopped) run of either trainer (:attr:`trainer`).

    ``metrics`` and ``evaluations`` hold a run's logs as NumPy columns (``seed``, ``episode``
    and ``iteration`` as ints), with exactly the values those files hold (the logs' 6
    significant digits), so statistics computed from a result and from its run directory
    agree to the bit: for the paper trainer ``metrics.csv`` and ``eval.csv``, for the
    generalist ``curve.csv`` (one row per seed and chunk, held-out columns included) and no
    ``evaluations``. ``state`` is the final runner state, every leaf with a leading
    seed axis; ``train`` is the :func:`~apaa_jax.training.make_train.make_train` bundle that
    made it (its ``agent`` plays the state). ``summary`` is what ``summary.json`` holds.
    Results compare by identity (their arrays have no single truth value).
    """

    config: Any
    """The :class:`~apaa_jax.training.config.TrainConfig` of the run."""
    env_params: Any
    """The scenario (:class:`~apaa_jax.env.params.EnvParams`) the run trained on."""
    state: Any
    """Final runner state, seed-batched."""
    metrics: dict[str, np.ndarray]
    """Per training episode and seed: the columns of ``metrics.csv``."""
    evaluations: dict[str, np.ndarray]
    """Per greedy evaluation and seed: the columns of ``eval.csv``."""
    summary: dict
    """Episodes, seeds, wall and compile time (and, after a report, its statistics)."""
    train: Any = dataclasses.field(default=None, repr=False, compare=False)
    """The ``make_train`` bundle (``init``, ``chunk``, ``evaluate``, ``agent``)."""
    out_dir: Path | None = None
    """The run directory, if the run has one."""
    meta: dict = dataclasses.field(default_factory=dict)
    """``config.json``'s ``meta`` (e.g. the scenario's name)."""
    trainer: str = "paper"
    """``"paper"`` (``make_train``, ``network=mlp``) or ``"generalist"``."""

    @property
    def num_seeds(self) -> int:
        return int(self.config.num_seeds)

    @property
    def episodes(self) -> int:
        """Episodes per seed the run reached."""
        return int(self.summary.get("episodes", 0))

    def curves(self, column: str = "tcr") -> tuple[np.ndarray, np.ndarray]:
        """``(episodes, curves)``: ``curves[s]`` the per-episode ``column`` of seed ``s``
        (:func:`apaa_jax.analysis.curves.seed_curves`)."""
        from apaa_jax.analysis.curves import seed_curves

        return seed_curves(self.metrics, column)

    def agent_state(self, seed: int = 0):
        """The agent state of seed ``seed`` (leading seed axis removed)."""
        import jax

        if not 0 <= seed < self.num_seeds:
            raise ValueError(f"seed must be in 0..{self.num_seeds - 1}, got {seed}")
        return jax.tree.map(lambda x: x[seed], self.state.agent)
