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
