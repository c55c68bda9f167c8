"""Per-episode CSV logs (``metrics.csv``, ``eval.csv``) that survive interruption."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from apaa_jax.env.trajectory import METRIC_NAMES

TRAIN_COLUMNS = ("seed", "episode", *METRIC_NAMES, "epsilon")
"""Columns of ``metrics.csv``."""
EVAL_COLUMNS = ("seed", "episode", *METRIC_NAMES)
"""Columns of ``eval.csv``: one greedy episode per seed at each evaluation."""


def _fmt(v) -> str:
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return f"{float(v):.6g}"


def append_rows(path, columns, rows) -> None:
    """Append rows (sequences in ``columns`` order), writing the header for a new file."""
    path = Path(path)
    new = not path.exists()
    with path.open("a", newline="") as f:
        w = csv.writer(f)
        if new:
            w.writerow(columns)
        for r in rows:
            w.writerow([_fmt(v) for v in r])


def training_rows(metrics, epsilon, first_episode: int):
    """Rows of ``metrics.csv`` from chunk outputs with leading axes ``(S, K, E)``."""
    arrs = {n: np.asarray(getattr(metrics, n)) for n in METRIC_NAMES}
    eps = np.asarray(epsilon)
    s_, k_, e_ = eps.shape
    rows = []
    for s in range(s_):
        for k in range(k_):
            for e in range(e_):
                ep = first_episode + k * e_ + e + 1
                rows.append([s, ep, *(arrs[n][s, k, e] for n in METRIC_NAMES), eps[s, k, e]])
    return rows


def eval_rows(metrics, episode: int):
    """Rows of ``eval.csv`` from greedy-episode metrics with leading axis ``S``."""
    arrs = {n: np.asarray(getattr(metrics, n)) for n in METRIC_NAMES}
    return [[s, episode, *(arrs[n][s] for n in METRIC_NAMES)] for s in range(len(arrs["tcr"]))]


def truncate(path, keep) -> None:
    """Drop rows for which ``keep(row_dict)`` is False (resume after an interruption)."""
    path = Path(path)
    if not path.exists():
        return
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
        cols = rows[0].keys() if rows else None
    if cols is None:
        return
    kept = [r for r in rows if keep(r)]
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(cols))
        w.writeheader()
        w.writerows(kept)
    tmp.replace(path)


def read_csv(path) -> dict[str, np.ndarray]:
    """Columns of a log as float arrays (``seed`` and ``episode`` as ints)."""
    with Path(path).open(newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return {}
    out = {}
    for c in rows[0]:
        vals = np.array([float(r[c]) for r in rows])
        out[c] = vals.astype(int) if c in ("seed", "episode") else vals
    return out
