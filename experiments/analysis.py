"""Learning-curve statistics shared by the reports: final level, convergence episode."""

from __future__ import annotations

import numpy as np


def seed_curves(metrics: dict, column: str) -> tuple[np.ndarray, np.ndarray]:
    """``(episodes, curves)`` with ``curves[s]`` the per-episode values of seed ``s``."""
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
    first ``window`` episodes. NaN where it is never reached.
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


# Two-sided 97.5 % Student-t quantiles by degrees of freedom (a 95 % CI of a mean).
_T975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306,
         9: 2.262, 10: 2.228, 11: 2.201, 12: 2.179, 13: 2.160, 14: 2.145, 15: 2.131,
         16: 2.120, 17: 2.110, 18: 2.101, 19: 2.093, 20: 2.086, 25: 2.060, 30: 2.042}


def t975(dof: int) -> float:
    """Student-t 0.975 quantile (table above; the next lower tabulated dof, 1.96 past 30)."""
    if dof < 1:
        return float("nan")
    if dof > 30:
        return 1.96
    return _T975[max(k for k in _T975 if k <= dof)]


def ci95(samples: np.ndarray, axis: int = 0) -> np.ndarray:
    """Half-width of the 95 % CI of the mean over ``axis`` (t-interval; 0 for one sample)."""
    n = samples.shape[axis]
    if n < 2:
        return np.zeros(np.delete(samples.shape, axis))
    return t975(n - 1) * samples.std(axis=axis, ddof=1) / np.sqrt(n)
