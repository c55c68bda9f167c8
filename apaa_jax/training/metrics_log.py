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


def format_rows(rows) -> list[list[str]]:
    """Rows as the logs write them (ints as ints, floats to 6 significant digits)."""
    return [[_fmt(v) for v in r] for r in rows]


def write_rows(path, columns, text_rows) -> None:
    """Append already formatted rows (:func:`format_rows`), writing the header for a new
    file."""
    path = Path(path)
    new = not path.exists()
    with path.open("a", newline="") as f:
        w = csv.writer(f)
        if new:
            w.writerow(columns)
        w.writerows(text_rows)


def _column(name: str, values) -> np.ndarray:
    """One column as :func:`read_csv` gives it: parsed from the logged text."""
    vals = np.array([float(v) for v in values])
    return vals.astype(int) if name in ("seed", "episode") else vals


class Columns:
    """The columns of a log built in memory, equal to :func:`read_csv` of the same rows: each
    value goes through the text the file holds, so a report from memory and one from the file
    cannot differ."""

    def __init__(self, columns, start: dict | None = None):
        self.names = tuple(columns)
        self._text = {c: [] for c in self.names}
        self._start = {c: np.asarray(v) for c, v in (start or {}).items()}

    def add(self, text_rows) -> None:
        for r in text_rows:
            for c, v in zip(self.names, r):
                self._text[c].append(v)

    def arrays(self) -> dict[str, np.ndarray]:
        if not self._start and not self._text[self.names[0]]:
            return {}
        out = {}
        for c in self.names:
            new = _column(c, self._text[c])
            out[c] = np.concatenate([self._start[c], new]) if c in self._start else new
        return out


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


def read_csv(path, keep=None) -> dict[str, np.ndarray]:
    """Columns of a log as float arrays (``seed`` and ``episode`` as ints); ``keep(row_dict)``
    selects rows as :func:`truncate` does."""
    with Path(path).open(newline="") as f:
        rows = [r for r in csv.DictReader(f) if keep is None or keep(r)]
    return columns_of(rows)


def columns_of(rows: list[dict]) -> dict[str, np.ndarray]:
    """Columns of CSV rows (``{column: text}`` each) as :func:`read_csv` returns them."""
    if not rows:
        return {}
    return {c: _column(c, [r[c] for r in rows]) for c in rows[0]}
