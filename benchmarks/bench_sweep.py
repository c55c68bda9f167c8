"""Seed-sweep scaling over processes: ``sweep`` with 1 and 2 workers, both runtimes.

    python benchmarks/bench_sweep.py [--algo ddqn] [--seeds 8] [--episodes 1000]
                                     [--workers 1 2] [--out benchmarks/results/sweep.json]

Each cell is a fresh ``python experiments/run.py sweep`` (compile included, as a user sees
it): ``processes`` = independent pinned workers whose logs are merged, ``distributed`` = one
``jax.distributed`` job with the seeds sharded over its processes. Speedups are against the
same runtime's first ``--workers`` entry, measured in the same run. Also reports how far each
cell's per-seed TCRs are from the first cell's (0 = the same runs).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def run_cell(runtime: str, workers: int, args, out: Path) -> dict:
    cmd = [sys.executable, str(ROOT / "experiments" / "run.py"), "sweep", "--runtime", runtime,
           "--algo", args.algo, "--seeds", str(args.seeds), "--workers", str(workers),
           "--episodes", str(args.episodes), "--out", str(out)]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    with (out / "metrics.csv").open(newline="") as f:
        rows = sorted((int(r["seed"]), int(r["episode"]), float(r["tcr"])) for r in csv.DictReader(f))
    return {"runtime": runtime, "workers": workers, "wall_s": wall,
            "seed_episodes_per_s": args.seeds * args.episodes / wall, "_rows": rows}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--algo", default="ddqn")
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--runtimes", nargs="+", default=["processes", "distributed"])
    ap.add_argument("--out", default="benchmarks/results/sweep.json")
    args = ap.parse_args(argv)
    cells = []
    with tempfile.TemporaryDirectory() as tmp:
        for runtime in args.runtimes:
            for w in args.workers:
                cells.append(run_cell(runtime, w, args, Path(tmp) / f"{runtime}-{w}"))
                c = cells[-1]
                print(f"{runtime:>11} W={w}: {c['wall_s']:6.1f} s "
                      f"{c['seed_episodes_per_s']:8.1f} seed-episodes/s", flush=True)
    reference = cells[0]["_rows"]
    for c in cells:
        base = next(b for b in cells if b["runtime"] == c["runtime"])
        c["speedup"] = base["wall_s"] / c["wall_s"]
        rows = c.pop("_rows")
        same_keys = [r[:2] for r in rows] == [r[:2] for r in reference]
        c["max_tcr_diff_vs_first"] = (max(abs(a[2] - b[2]) for a, b in zip(rows, reference))
                                      if same_keys else float("inf"))
    print(f"\n{'runtime':>11} {'W':>3} {'wall s':>8} {'seed-eps/s':>11} {'speedup':>8} {'max |dTCR|':>11}")
    for c in cells:
        print(f"{c['runtime']:>11} {c['workers']:>3} {c['wall_s']:>8.1f} "
              f"{c['seed_episodes_per_s']:>11.1f} {c['speedup']:>8.2f} {c['max_tcr_diff_vs_first']:>11.2g}")
    result = {"benchmark": "sweep_scaling", "algo": args.algo, "seeds": args.seeds,
              "episodes": args.episodes, "machine": platform.platform(),
              "cpu_count": os.cpu_count(), "cells": cells}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))
    print(f"wrote {out}")
    return result


if __name__ == "__main__":
    main()
