"""Learning curves: per-seed curves from the logged columns, their moving average, final level
and convergence episode. The one place each of these is computed; every report and figure
uses them.
"""

from __future__ import annotations

import numpy as np


def seed_curves(metrics: dict, column: str) -> tuple[np.ndarray, np.ndarray]:
    """``(episodes, curves)`` with ``curves[s]`` the per-episode ``column`` of seed ``s``,
    from the columns of ``metrics.csv`` (any row order; cut to the shortest seed)."""
    seeds = np.unique(metrics["seed"])
    rows = []
    for s in seeds:
        sel = metrics["seed"] == s
        order = np.argsort(metrics["episode"][sel])
        rows.append((metrics["episode"][sel][order], metrics[column][sel][order].astype(float)))
    n = min(len(r[0]) for r in rows)
    return rows[0][0][:n], np.stack([r[1][:n] for r in rows])


def moving_average(y: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over ``window`` episodes along the last axis (shorter at the start)."""
    y = np.asarray(y, float)
    c = np.cumsum(np.concatenate([np.zeros(y.shape[:-1] + (1,)), y], axis=-1), axis=-1)
    n = np.arange(1, y.shape[-1] + 1)
    lo = np.maximum(0, n - window)
    return (c[..., n] - c[..., lo]) / (n - lo)


def final_level(curves: np.ndarray, last: int = 500) -> np.ndarray:
    """Per seed: the mean of the last ``last`` episodes."""
    return curves[:, -last:].mean(axis=1)


def episodes_to_fraction(episodes, curves, fraction: float = 0.9, last: int = 500,
                         window: int = 50, target: np.ndarray | float | None = None) -> np.ndarray:
    """Per seed: the first episode whose ``window``-episode moving average reaches
    ``fraction`` of ``target`` (default: the seed's own final level).

    Rewards can be negative, so "reaching 90 %" is read on the distance travelled from the
    curve's start: ``start + fraction * (target - start)``, with ``start`` the mean of the
    first ``window`` episodes (:func:`apaa_jax.analysis.convergence.definition` states it).
    NaN where it is never reached.
    """
    smooth = moving_average(curves, window)
    start = curves[:, :window].mean(axis=1)
    goal = final_level(curves, last) if target is None else np.broadcast_to(target, start.shape)
    level = start + fraction * (goal - start)
    out = np.full(curves.shape[0], np.nan)
    for s in range(curves.shape[0]):
        up = goal[s] >= start[s]
        hit = smooth[s] >= level[s] if up else smooth[s] <= level[s]
        idx = np.flatnonzero(hit)
        if idx.size:
            out[s] = episodes[idx[0]]
    return out


SETTLE_BAND = 0.1
"""Half-width of the settling band, as a fraction of the distance a curve travels."""


def episodes_to_settle(episodes, curves, band: float = SETTLE_BAND, last: int = 500,
                       window: int = 50) -> np.ndarray:
    """Per seed: the first episode from which the ``window``-episode moving average stays,
    to the end of the run, within ``band * |final - start|`` of the final level.

    ``final`` is the mean of the last ``last`` episodes and ``start`` the mean of the first
    ``window`` (as in :func:`episodes_to_fraction`), so the band scales with how far the curve
    moved and reads the same for negative rewards. This is "convergence time" in the sense of
    the paper's Table 9: when the curve stopped changing, not how good it got.
    (:func:`apaa_jax.analysis.convergence.settle_definition` states it.) NaN where the moving
    average is outside the band at the last episode.
    """
    smooth = moving_average(curves, window)
    start = curves[:, :window].mean(axis=1)
    final = final_level(curves, last)
    half = band * np.abs(final - start)
    out = np.full(curves.shape[0], np.nan)
    for s in range(curves.shape[0]):
        outside = np.flatnonzero(np.abs(smooth[s] - final[s]) > half[s])
        if outside.size == 0:
            out[s] = episodes[0]
        elif outside[-1] + 1 < len(episodes):
            out[s] = episodes[outside[-1] + 1]
    return out


def wall_at(episode, timeline_episodes, timeline_wall) -> np.ndarray:
    """Wall seconds at ``episode`` (array), read off a run's timeline (cumulative wall time
    at the end of each compiled chunk, starting from ``(0, 0)``), linear within a chunk.
    NaN stays NaN."""
    ep = np.concatenate([[0.0], np.asarray(timeline_episodes, float)])
    wall = np.concatenate([[0.0], np.asarray(timeline_wall, float)])
    e = np.asarray(episode, float)
    return np.where(np.isfinite(e), np.interp(np.nan_to_num(e), ep, wall), np.nan)
