"""A mean and an interval that stays inside what is possible, as named fields.

:func:`summarize` gives ``{"mean", "sd", "n", "lo", "hi", "method", "level"}``:

- ``n >= min_t`` (5 by default): the Student-t interval of the mean (``scipy.stats.t``) at
  ``level``, clipped to the feasible range ``[low, high]``; ``method = "t"``.
- ``2 <= n < min_t``: the samples' min-max range; ``method = "min-max"``. A t interval from
  two or three samples is wider than anything possible (with n = 2 its half-width is 12.7 sd)
  and says little, so the plain range of what was seen is shown instead, with ``n``.
- ``n = 1``: ``lo = hi = mean``, ``method = "single"``, and ``sd = None`` (JSON ``null``):
  the sd of one sample is undefined, not 0; ``n = 0``: NaNs, ``method = "none"``.

:func:`feasible_range` knows the range of each episode metric; :func:`band` does the same
per episode for learning curves.
"""

from __future__ import annotations

import math

import numpy as np

MIN_T_SAMPLES = 5
"""Fewest samples for a Student-t interval; below it the min-max range is shown."""

INF = float("inf")

FEASIBLE = {
    "salvage_rate": (0.0, 1.0),
    "task_fraction": (0.0, 1.0),
    "energy_used": (0.0, INF),
    "energy": (0.0, INF),
    "collisions": (0.0, INF),
    "time": (0.0, INF),
    "salvaged": (0.0, INF),
    "task_reward": (0.0, INF),
    "tcr": (-INF, INF),
    "auc": (-INF, INF),
}
"""Metric -> ``(low, high)``: what any episode can produce. Task reward is also bounded
above by the scenario's maximum and time by its horizon (:func:`feasible_range`)."""


def feasible_range(metric: str, *, max_task_reward: float | None = None,
                   horizon: float | None = None, num_targets: int | None = None):
    """``(low, high)`` of ``metric``, tightened by the scenario where it bounds the metric:
    task reward in ``[0, max_task_reward]``, time in ``[0, horizon]``, salvaged in
    ``[0, num_targets]``. Unknown metrics are unbounded."""
    low, high = FEASIBLE.get(metric, (-INF, INF))
    if metric == "task_reward" and max_task_reward is not None:
        high = float(max_task_reward)
    if metric == "time" and horizon is not None:
        high = float(horizon)
    if metric == "salvaged" and num_targets is not None:
        high = float(num_targets)
    return low, high


def _t_quantile(level: float, dof: int) -> float:
    """Two-sided Student-t quantile (``scipy.stats.t``, imported only when needed)."""
    from scipy import stats

    return float(stats.t.ppf(0.5 + level / 2, dof))


def method_for(n: int, min_t: int = MIN_T_SAMPLES) -> str:
    """``"t"``, ``"min-max"``, ``"single"`` or ``"none"`` for ``n`` samples."""
    if n >= max(2, min_t):
        return "t"
    if n >= 2:
        return "min-max"
    return "single" if n == 1 else "none"


def summarize(x, low: float = -INF, high: float = INF, *, level: float = 0.95,
              min_t: int = MIN_T_SAMPLES) -> dict:
    """Mean, sd (``ddof=1``; ``None`` for one sample), ``n`` and an interval inside
    ``[low, high]`` of the finite values of ``x`` (see the module docstring); JSON-ready."""
    x = np.asarray(x, float).ravel()
    x = x[np.isfinite(x)]
    n = int(x.size)
    method = method_for(n, min_t)
    if n == 0:
        nan = float("nan")
        return {"mean": nan, "sd": nan, "n": 0, "lo": nan, "hi": nan, "method": method,
                "level": level}
    mean = float(np.clip(x.mean(), low, high))
    sd = float(x.std(ddof=1)) if n > 1 else None
    if method == "t":
        half = float(_t_quantile(level, n - 1) * sd / math.sqrt(n))
        lo, hi = mean - half, mean + half
    else:
        lo, hi = float(x.min()), float(x.max())
    lo, hi = float(np.clip(lo, low, high)), float(np.clip(hi, low, high))
    return {"mean": mean, "sd": sd, "n": n, "lo": min(lo, mean), "hi": max(hi, mean),
            "method": method, "level": level}


def band(curves, low: float = -INF, high: float = INF, *, level: float = 0.95,
         min_t: int = MIN_T_SAMPLES) -> dict:
    """Per column of ``curves`` (``(n, T)``: n samples, e.g. seeds, of a curve): ``mean``,
    ``lo`` and ``hi`` arrays and the ``method`` and ``n`` shared by every column, by the
    rules of :func:`summarize`."""
    c = np.asarray(curves, float)
    n = int(c.shape[0])
    method = method_for(n, min_t)
    mean = np.clip(c.mean(axis=0), low, high)
    if method == "t":
        half = _t_quantile(level, n - 1) * c.std(axis=0, ddof=1) / math.sqrt(n)
        lo, hi = mean - half, mean + half
    elif method == "min-max":
        lo, hi = c.min(axis=0), c.max(axis=0)
    else:
        lo, hi = mean, mean
    lo, hi = np.clip(lo, low, high), np.clip(hi, low, high)
    return {"mean": mean, "lo": np.minimum(lo, mean), "hi": np.maximum(hi, mean),
            "method": method, "n": n, "level": level}


def describe(method: str, n: int, of: str = "seeds", level: float = 0.95,
             short: bool = False) -> str:
    """A phrase for an interval's legend or table note, e.g. ``"95 % Student-t interval of
    the mean over 10 seeds"`` or ``"min-max range of 2 seeds, too few for a t interval
    (fewer than 5)"``; ``short``: ``"95 % t interval, 10 seeds"``, ``"min-max, 2 seeds"``."""
    if short:
        return {"t": f"{level:.0%} t interval, {n} {of}".replace("%", " %"),
                "min-max": f"min-max, {n} {of}", "single": "n = 1"}.get(method, "none")
    if method == "t":
        return f"{level:.0%} Student-t interval of the mean over {n} {of}".replace("%", " %")
    if method == "min-max":
        return f"min-max range of {n} {of}, too few for a t interval (fewer than {MIN_T_SAMPLES})"
    if method == "single":
        return f"one {of[:-1] if of.endswith('s') else of}: no interval"
    return "no samples"


def note(stats_list, of: str = "seeds") -> str:
    """One sentence naming every interval kind used in ``stats_list`` (a table's note), and
    that intervals are clipped to what is possible."""
    seen = {}
    for s in stats_list:
        seen.setdefault((s["method"], s["n"]), s.get("level", 0.95))
    # By kind, then by count as a number (6 seeds before 10).
    parts = [describe(m, n, of, lvl) for (m, n), lvl in sorted(seen.items(), key=lambda i: i[0])
             if m not in ("none", "single")]
    single = any(m == "single" for m, _ in seen)
    if not parts:
        return (describe("single", 1, of) + ".") if single else "No samples."
    return ("Intervals: " + "; ".join(parts)
            + (f"; {describe('single', 1, of)}" if single else "")
            + "; every interval is clipped to the metric's possible range.")


def format_stat(stat: dict, digits: int = 1, show_n: bool = True) -> str:
    """``"12.3 [10.1, 14.5]"`` (an interval), ``"12.3 (n=1)"`` (one sample; ``show_n=False``
    leaves the count to the caller) or ``"never"`` (no finite sample); the interval kind
    goes in the table's :func:`note`."""
    if stat["n"] == 0 or not np.isfinite(stat["mean"]):
        return "never"
    d = digits
    if stat["method"] == "single":
        return f"{stat['mean']:.{d}f}" + (" (n=1)" if show_n else "")
    return f"{stat['mean']:.{d}f} [{stat['lo']:.{d}f}, {stat['hi']:.{d}f}]"


def format_mean_sd(stat: dict, digits: int = 1) -> str:
    """``"12.3 ± 1.5"`` (mean ± sd), ``"12.3"`` for one sample (its sd is ``None``)."""
    if stat["n"] == 0 or not np.isfinite(stat["mean"]):
        return "never"
    if stat["n"] == 1 or stat.get("sd") is None:
        return f"{stat['mean']:.{digits}f}"
    return f"{stat['mean']:.{digits}f} ± {stat['sd']:.{digits}f}"
