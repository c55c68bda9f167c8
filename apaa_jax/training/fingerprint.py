"""Per-seed fingerprints of a run's logs: an exact digest of every logged number and the
final levels, to tell whether a re-run reproduced a recorded one to the bit, and if not, by
how much it moved (:func:`seed_fingerprints`, :func:`compare_fingerprints`).

The digest of seed ``s`` covers that seed's rows of ``metrics.csv`` and ``eval.csv`` but not
the ``seed`` column, so seed ``s`` trained alone and seed ``s`` of a sweep hash the same when
their numbers are the same.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np

SKIP = ("seed",)
"""Columns left out of a digest (the seed's position differs between a sweep and a run
alone)."""
KEYS = ("seed", "episode")
"""Columns that index rows; the rest are the numbers ``final`` and ``last_eval`` report."""


def _text(name: str, value) -> str:
    """One value as exact text: integers as integers, floats as the shortest text that reads
    back to the same float64 (so any change of any bit changes the text)."""
    if name in KEYS or isinstance(value, (int, np.integer)):
        return str(int(value))
    return repr(float(value))


def _rows(columns: dict, seed_column: int) -> tuple[list[str], np.ndarray]:
    """The number columns (sorted) and the row indices of one seed, in episode order."""
    if not columns:
        return [], np.zeros(0, dtype=int)
    seed = np.asarray(columns["seed"]).astype(int)
    idx = np.flatnonzero(seed == seed_column)
    if "episode" in columns:
        idx = idx[np.argsort(np.asarray(columns["episode"])[idx], kind="stable")]
    return sorted(c for c in columns if c not in SKIP), idx


def rows_digest(columns: dict, seed_column: int) -> str:
    """SHA-256 (hex) of seed ``seed_column``'s rows of a log: a header line of the column
    names (sorted, ``seed`` left out), then one line per row in episode order, values joined
    by commas as exact text (:func:`_text`). A log without that seed hashes its header alone."""
    names, idx = _rows(columns, seed_column)
    lines = [",".join(names)]
    arrays = {c: np.asarray(columns[c]) for c in names}
    lines += [",".join(_text(c, arrays[c][i]) for c in names) for i in idx]
    return hashlib.sha256("\n".join(lines).encode()).hexdigest()


def seed_fingerprints(metrics: dict, evaluations: dict, window: int,
                      seed_offset: int = 0) -> list[dict]:
    """One fingerprint per seed of a run's logs, in seed order.

    ``metrics`` and ``evaluations`` are the column dicts of ``metrics.csv`` and ``eval.csv``
    (:attr:`~apaa_jax.training.result.RunResult.metrics` and ``.evaluations``, or
    :func:`~apaa_jax.training.metrics_log.read_csv`): ``{column: array}`` with ``seed`` and
    ``episode`` columns. Their ``seed`` column is the seed's position in the run; the
    fingerprint names the global seed ``seed_offset + position`` (``seed_offset`` of the
    run's config), the index that ``fold_in(PRNGKey(config.seed), .)`` takes.

    Each fingerprint is ``{"seed": s, "metrics_sha256": ..., "eval_sha256": ...,
    "final": {metric: mean over the seed's last window episodes}, "last_eval": {metric:
    value at its last evaluation}}``; the digests are :func:`rows_digest` of the seed's rows.
    ``final`` covers every column of ``metrics`` but ``seed`` and ``episode`` (``epsilon``
    too); ``last_eval`` is ``{}`` for a run without evaluations.
    """
    if window < 1:
        raise ValueError(f"window must be at least 1, got {window}")
    positions = sorted({int(s) for s in np.asarray(metrics.get("seed", []))}
                       | {int(s) for s in np.asarray(evaluations.get("seed", []))})
    out = []
    for pos in positions:
        names, idx = _rows(metrics, pos)
        tail = idx[-window:]
        final = {c: float(np.mean(np.asarray(metrics[c], dtype=float)[tail])) if len(tail)
                 else math.nan for c in names if c not in KEYS}
        enames, eidx = _rows(evaluations, pos)
        last = {c: float(np.asarray(evaluations[c], dtype=float)[eidx[-1]])
                for c in enames if c not in KEYS} if len(eidx) else {}
        out.append({"seed": int(seed_offset) + pos,
                    "metrics_sha256": rows_digest(metrics, pos),
                    "eval_sha256": rows_digest(evaluations, pos),
                    "final": final, "last_eval": last})
    return out


def _difference(a, b) -> float:
    """``|a - b|``: 0 for two equal values (two NaNs included), ``inf`` if only one is NaN
    or missing."""
    if a is None or b is None:
        return 0.0 if a is None and b is None else math.inf
    a, b = float(a), float(b)
    if math.isnan(a) or math.isnan(b):
        return 0.0 if math.isnan(a) and math.isnan(b) else math.inf
    return abs(a - b)


def compare_fingerprints(recorded: dict, now: dict) -> dict:
    """How the fingerprint ``now`` of a re-run differs from the ``recorded`` one (both of the
    same seed, from :func:`seed_fingerprints`).

    Returns ``{"identical": bool, "metrics_identical": bool, "eval_identical": bool,
    "max_abs_diff": float, "field": str | None}``: ``identical`` when both digests agree
    (every logged number of the seed, bit for bit) and so do ``final`` and ``last_eval``;
    ``max_abs_diff`` is the largest ``|recorded - now|`` over the ``final`` and ``last_eval``
    numbers and ``field`` names it (``"final.tcr"``, ``"last_eval.energy_used"``; ``None``
    where all of them agree, as when only an episode in the middle moved). A number one side
    lacks counts as an infinite difference.
    """
    metrics_same = recorded.get("metrics_sha256") == now.get("metrics_sha256")
    eval_same = recorded.get("eval_sha256") == now.get("eval_sha256")
    worst, field = 0.0, None
    for part in ("final", "last_eval"):
        a, b = recorded.get(part) or {}, now.get(part) or {}
        for name in sorted(set(a) | set(b)):
            d = _difference(a.get(name), b.get(name))
            if d > worst:
                worst, field = d, f"{part}.{name}"
    return {"identical": bool(metrics_same and eval_same and field is None),
            "metrics_identical": bool(metrics_same), "eval_identical": bool(eval_same),
            "max_abs_diff": worst, "field": field}


def run_record(result, window: int) -> dict:
    """What :mod:`apaa_jax.workflows.reproduce` needs to re-run a finished
    :class:`~apaa_jax.training.result.RunResult` and check it: ``{"config":
    TrainConfig.to_dict(), "scenario": params_to_dict(env_params), "final_episodes":
    window, "seeds": seed_fingerprints(...)}``, from the result in memory."""
    from apaa_jax.env.scenario_io import params_to_dict

    return {"config": result.config.to_dict(), "scenario": params_to_dict(result.env_params),
            "final_episodes": int(window),
            "seeds": seed_fingerprints(result.metrics, result.evaluations, window,
                                       result.config.seed_offset)}
