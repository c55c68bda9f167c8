"""The final TSM and APAM of APAA runs, in the form of the paper's Tables 1 and 2."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np


def _target(i: int) -> str:
    return f"T{i + 1}" if i >= 0 else "-"


def tsm_rows(amend, seed: int):
    """``[(row, [[targets of AUV 1], ...], V_R)]`` of the filled rows of one seed."""
    tsm = amend.tsm
    seq = np.asarray(tsm.seq[seed])
    v_r = np.asarray(tsm.v_r[seed])
    filled = np.asarray(tsm.filled[seed])
    return [(k, seq[k], float(v_r[k])) for k in range(len(v_r)) if filled[k]]


def write_tables(amend, out_dir) -> list[Path]:
    """Write ``tsm.md``/``tsm.csv`` (Table 1) and ``apam.md``/``apam.csv`` (Table 2) for every
    seed of a seed-batched :class:`~apaa_jax.amendment.state.AmendmentState`."""
    out = Path(out_dir)
    n_seeds = np.asarray(amend.tsm.v_r).shape[0]
    n_u, n_m = np.asarray(amend.tsm.seq).shape[2:]
    md = ["# Final task sequence matrix (the paper's Table 1)", "",
          "Row = one episode kept by Eq. 19; for each AUV its targets in salvage order; "
          "V_R = that episode's team cumulative reward.", ""]
    with (out / "tsm.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["seed", "row", *[f"U{m + 1}_{j + 1}" for m in range(n_u) for j in range(n_m)], "V_R"])
        for s in range(n_seeds):
            md += [f"## seed {s}", "",
                   "| row | " + " | ".join(f"U{m + 1}" for m in range(n_u)) + " | V_R |",
                   "|---:|" + "---|" * n_u + "---:|"]
            for k, seq, v in sorted(tsm_rows(amend, s), key=lambda r: -r[2]):
                w.writerow([s, k + 1, *[_target(int(t)) for t in seq.reshape(-1)], f"{v:.3f}"])
                cells = [" ".join(_target(int(t)) for t in seq[m]) for m in range(n_u)]
                md.append(f"| {k + 1} | " + " | ".join(cells) + f" | {v:.2f} |")
            md.append("")
    (out / "tsm.md").write_text("\n".join(md))

    apam = np.asarray(amend.apam)  # (S, N_u, N_m, N_m)
    md = ["# Final APAM of each AUV (the paper's Table 2)", "",
          "Entry [T_i, j] = probability that the AUV picks T_i as its j-th target (Eq. 30); "
          "'-' = 0.", ""]
    with (out / "apam.csv").open("w", newline="") as f:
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
    (out / "apam.md").write_text("\n".join(md))
    return [out / n for n in ("tsm.md", "tsm.csv", "apam.md", "apam.csv")]
