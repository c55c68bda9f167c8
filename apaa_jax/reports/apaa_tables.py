"""The TSM and APAM of APAA runs, in the form of the paper's Tables 1 and 2."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from apaa_jax.analysis.windows import plural


def _target(i: int) -> str:
    return f"T{i + 1}" if i >= 0 else "-"


def tsm_rows(amend, seed: int):
    """``[(row, [[targets of AUV 1], ...], V_R)]`` of the filled rows of one seed."""
    tsm = amend.tsm
    seq = np.asarray(tsm.seq[seed])
    v_r = np.asarray(tsm.v_r[seed])
    filled = np.asarray(tsm.filled[seed])
    return [(k, seq[k], float(v_r[k])) for k in range(len(v_r)) if filled[k]]


def distinct_rows(amend, seed: int) -> int:
    """How many different task sequences the filled rows of one seed's TSM hold."""
    return len({seq.tobytes() for _, seq, _ in tsm_rows(amend, seed)})


def tsm_table(amend, seed: int, top: int | None = None) -> list[str]:
    """Markdown lines of one seed's TSM: a count line, then its ``top`` rows of highest
    ``V_R`` (None: all), highest first."""
    n_u = np.asarray(amend.tsm.seq).shape[2]
    rows = sorted(tsm_rows(amend, seed), key=lambda r: -r[2])
    lines = [f"{plural(len(rows), 'filled row')}, "
             f"{plural(distinct_rows(amend, seed), 'different sequence')}.", "",
             "| row | " + " | ".join(f"U{m + 1}" for m in range(n_u)) + " | V_R |",
             "|---:|" + "---|" * n_u + "---:|"]
    for k, seq, v in rows[:top]:
        cells = [" ".join(_target(int(t)) for t in seq[m]) for m in range(n_u)]
        lines.append(f"| {k + 1} | " + " | ".join(cells) + f" | {v:.2f} |")
    return lines


TOP_ROWS = 10
"""Rows of the TSM a markdown table shows, highest ``V_R`` first (the paper's Table 1 shows
10); the CSV holds every row."""


def write_tables(amend, out_dir, episode: int | None = None, top: int | None = TOP_ROWS,
                 suffix: str = "") -> list[Path]:
    """Write ``tsm{suffix}.md``/``.csv`` (Table 1) and ``apam{suffix}.md``/``.csv`` (Table 2)
    for every seed of a seed-batched :class:`~apaa_jax.amendment.state.AmendmentState`;
    ``episode``: the episode the state is from (None: the final one); ``top``: rows per seed
    in the markdown TSM (None: all)."""
    out = Path(out_dir)
    n_seeds = np.asarray(amend.tsm.v_r).shape[0]
    n_u, n_m = np.asarray(amend.tsm.seq).shape[2:]
    when = "Final" if episode is None else f"After episode {episode}:"
    shown = "every row" if top is None else f"the {top} rows of highest V_R"
    md = [f"# {when} task sequence matrix (the paper's Table 1)", "",
          "Row = one episode kept by Eq. 19; for each AUV its targets in salvage order; "
          f"V_R = that episode's team cumulative reward. Each seed shows {shown}, highest "
          f"first (`tsm{suffix}.csv` holds every row), and how many of its rows are different "
          "sequences.", ""]
    with (out / f"tsm{suffix}.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["seed", "row", *[f"U{m + 1}_{j + 1}" for m in range(n_u) for j in range(n_m)], "V_R"])
        for s in range(n_seeds):
            for k, seq, v in sorted(tsm_rows(amend, s), key=lambda r: -r[2]):
                w.writerow([s, k + 1, *[_target(int(t)) for t in seq.reshape(-1)], f"{v:.3f}"])
            md += [f"## seed {s}", "", *tsm_table(amend, s, top), ""]
    (out / f"tsm{suffix}.md").write_text("\n".join(md))

    apam = np.asarray(amend.apam)  # (S, N_u, N_m, N_m)
    md = [f"# {when} APAM of each AUV (the paper's Table 2)", "",
          "Entry [T_i, j] = probability that the AUV picks T_i as its j-th target (Eq. 30); "
          "'-' = 0.", ""]
    with (out / f"apam{suffix}.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["seed", "auv", "target", *[f"position_{j + 1}" for j in range(n_m)]])
        for s in range(n_seeds):
            md += [f"## seed {s}", ""]
            header = "| | " + " | ".join(f"U{m + 1}:{j + 1}" for m in range(n_u) for j in range(n_m)) + " |"
            md += [header, "|---|" + "---:|" * (n_u * n_m)]
            for i in range(n_m):
                cells = []
                for m in range(n_u):
                    w.writerow([s, m + 1, f"T{i + 1}", *[f"{x:.4f}" for x in apam[s, m, i]]])
                    cells += ["-" if x == 0 else f"{x:.3f}" for x in apam[s, m, i]]
                md.append(f"| T{i + 1} | " + " | ".join(cells) + " |")
            md.append("")
    (out / f"apam{suffix}.md").write_text("\n".join(md))
    return [out / f"{n}{suffix}.{x}" for n in ("tsm", "apam") for x in ("md", "csv")]
