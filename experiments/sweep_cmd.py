"""``sweep``: split a seed sweep over worker processes, each pinned to its own core, then
merge their logs into one run directory.

One XLA CPU process does not use two cores well; ``W`` single-core processes each training a
contiguous block of seeds (``seed_offset``) do. Seed ``s`` is the same run whichever worker
trains it.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from experiments.common import UsageError, prepare_out_dir, write_json

_SINGLE_THREAD = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"


def split_seeds(num_seeds: int, workers: int) -> list[tuple[int, int]]:
    """Contiguous ``(offset, count)`` blocks, sizes differing by at most one."""
    base, extra = divmod(num_seeds, workers)
    blocks, start = [], 0
    for w in range(workers):
        n = base + (1 if w < extra else 0)
        if n:
            blocks.append((start, n))
        start += n
    return blocks


def merge_csv(parts: list[tuple[Path, int]], out: Path) -> int:
    """Concatenate worker CSVs, shifting each ``seed`` column by the worker's offset."""
    rows, header = [], None
    for path, offset in parts:
        if not path.exists():
            continue
        with path.open(newline="") as f:
            reader = csv.DictReader(f)
            header = reader.fieldnames
            for r in reader:
                r["seed"] = str(int(r["seed"]) + offset)
                rows.append(r)
    if header is None:
        return 0
    rows.sort(key=lambda r: (int(r["seed"]), int(r["episode"])))
    with out.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=header)
        w.writeheader()
        w.writerows(rows)
    return len(rows)


def run_sweep(args) -> dict:
    if args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    if args.seeds < 1:
        raise UsageError(f"--seeds must be >= 1, got {args.seeds}")
    out = prepare_out_dir(args.out, args.overwrite)
    blocks = split_seeds(args.seeds, min(args.workers, args.seeds))
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    run_py = Path(__file__).resolve().parent / "run.py"
    procs = []
    t0 = time.perf_counter()
    for w, (offset, count) in enumerate(blocks):
        cmd = [sys.executable, str(run_py), "train", "--algo", args.algo, "--scenario", args.scenario,
               "--seed", str(args.seed), "--episodes", str(args.episodes), "--envs", str(args.envs),
               "--seeds", str(count), "--set", f"seed_offset={offset}", "--out", str(out / f"worker-{w}"),
               "--no-progress", *sum((["--set", x] for x in (args.set or [])), [])]
        env = dict(os.environ)
        if len(blocks) > 1:
            env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " " + _SINGLE_THREAD).strip()
        core = {cores[w % len(cores)]} if cores and len(blocks) > 1 else None
        log = (out / f"worker-{w}.log").open("w")
        procs.append((subprocess.Popen(
            cmd, env=env, stdout=log, stderr=subprocess.STDOUT,
            preexec_fn=(lambda c=core: os.sched_setaffinity(0, c)) if core else None), log, offset))
        print(f"worker {w}: seeds {offset}..{offset + count - 1}"
              + (f" on core {next(iter(core))}" if core else ""), flush=True)
    failed = []
    for w, (p, log, _) in enumerate(procs):
        if p.wait() != 0:
            failed.append(w)
        log.close()
    wall = time.perf_counter() - t0
    if failed:
        raise UsageError(f"sweep workers {failed} failed; see {out}/worker-<w>.log")
    parts = [(out / f"worker-{w}", off) for w, (_, _, off) in enumerate(procs)]
    n = merge_csv([(p / "metrics.csv", off) for p, off in parts], out / "metrics.csv")
    merge_csv([(p / "eval.csv", off) for p, off in parts], out / "eval.csv")
    summary = {"algo": args.algo, "seeds": args.seeds, "workers": len(blocks), "episodes": args.episodes,
               "wall_s": wall, "rows": n,
               "seed_episodes_per_s": args.seeds * args.episodes / wall,
               "workers_detail": [json.loads((p / "summary.json").read_text()) for p, _ in parts]}
    write_json(out / "sweep.json", summary)
    print(f"{args.seeds} seeds x {args.episodes} episodes on {len(blocks)} worker(s) in {wall:.1f} s "
          f"({summary['seed_episodes_per_s']:.0f} seed-episodes/s); merged {n} rows into "
          f"{out}/metrics.csv and eval.csv")
    return summary
