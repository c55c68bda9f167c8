"""What stays bit-identical on this machine: a matrix of invariances (docs/reproducibility.md).

    python benchmarks/bench_reproducibility.py                       # APAA, 500 episodes
    python benchmarks/bench_reproducibility.py --algo ddqn --episodes 1000 --cells alone resumed
    python benchmarks/bench_reproducibility.py --against benchmarks/results/reproducibility.json \
        --out /tmp/here.json                      # this CPU against the committed one
    python benchmarks/bench_reproducibility.py --list

Every cell trains the same two seeds on the paper scenario one other way, each in a fresh
process through the command line (XLA reads its flags once per process), and compares every
``metrics.csv`` and ``eval.csv`` row of the seeds it shares with the reference (seeds 0-1 in
one ``train`` process, default flags). A cell reads ``identical``, or ``differs from episode
N`` with the seed and column where the runs first part. The table is printed and written as
JSON with this machine's provenance (its CPU named), so that a user can see what holds on
their machine; ``--against OTHER.json`` (this benchmark's JSON from another machine) also
compares this machine's reference and ``portable`` runs with that machine's, row by row:
whether the bits travel between the two CPUs.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from apaa_jax.workflows.sweep import SINGLE_THREAD  # noqa: E402  (sweep workers' flags)

# name: (what it changes, how to run it: "train" or "sweep" arguments, or "resume", extra
# XLA_FLAGS, the run it is compared with).
CELLS = {
    "alone": ("seed 1 trained alone, not beside seed 0",
              ["train", "--seeds", "1", "--set", "seed_offset=1"], "", "reference"),
    "sweep-1-worker": ("sweep, one worker process", ["sweep", "--workers", "1"], "",
                       "reference"),
    "sweep-2-workers": ("sweep, two worker processes (one seed each)",
                        ["sweep", "--workers", "2"], "", "reference"),
    "distributed": ("sweep, JAX's distributed runtime (two processes)",
                    ["sweep", "--workers", "2", "--runtime", "distributed"], "",
                    "reference"),
    "one-thread": ("XLA on one thread", ["train"], SINGLE_THREAD, "reference"),
    "resumed": ("half the episodes, then --resume to the full length", ["resume"], "",
                "reference"),
    "eval-period": ("greedy evaluation every 500 episodes, not 250",
                    ["train", "--set", "eval_every=500"], "", "reference"),
    "isa-avx2": ("XLA compiles for AVX2 at most (--xla_cpu_max_isa=AVX2)", ["train"],
                 "--xla_cpu_max_isa=AVX2", "reference"),
    "isa-avx": ("XLA compiles for AVX at most: no fused multiply-add", ["train"],
                "--xla_cpu_max_isa=AVX", "reference"),
    "portable": ("--numerics portable", ["train", "--numerics", "portable"], "",
                 "reference"),
    "portable-2-workers": ("--numerics portable, sweep of two workers",
                           ["sweep", "--workers", "2", "--numerics", "portable"], "",
                           "portable"),
    "portable-alone": ("--numerics portable, seed 1 alone",
                       ["train", "--numerics", "portable", "--seeds", "1", "--set",
                        "seed_offset=1"], "", "portable"),
}


def _cli(args, out: Path, flags: str, base: list[str]) -> float:
    env = dict(os.environ)
    env.pop("APAA_NUMERICS", None)
    if flags:
        env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " " + flags).strip()
    cmd = [sys.executable, str(ROOT / "experiments" / "run.py"), *args, *base, "--out", str(out),
           "--no-progress"]
    start = time.perf_counter()
    done = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stderr[-2000:]}")
    return time.perf_counter() - start


def run_cell(name: str, spec, work: Path, algo: str, episodes: int) -> float:
    _, how, flags, _ = spec
    out = work / name
    common = ["--algo", algo, "--scenario", "paper", "--overwrite"]
    if how[0] == "resume":
        half = episodes // 2
        # PER anneals beta over the run's episodes: a run to be extended fixes the full
        # length from its start (the other learners ignore the field).
        wall = _cli(["train", "--seeds", "2", "--episodes", str(half),
                     "--set", f"per_beta_episodes={episodes}"], out, flags, common)
        wall += _cli(["train", "--resume", "--set", f"episodes={episodes}"], out, flags, [])
        return wall
    seeds = [] if "--seeds" in how else ["--seeds", "2"]
    return _cli([*how, *seeds, "--episodes", str(episodes)], out, flags, common)


def read_rows(run: Path, name: str, seed_shift: int = 0) -> dict:
    """``{(global seed, episode): row}`` of a log (the ``seed`` column left out)."""
    path = run / name
    if not path.exists():
        return {}
    with open(path, newline="") as f:
        rows = {}
        for r in csv.DictReader(f):
            key = (int(r.pop("seed")) + seed_shift, int(r["episode"]))
            rows[key] = r
        return rows


def first_difference(a: dict, b: dict):
    """``None`` if the shared rows agree, else ``(episode, seed, column, log)`` of the first
    episode (over every seed) where they do not. Raises if nothing is shared."""
    found = None
    for log in ("metrics.csv", "eval.csv"):
        shared = sorted(set(a[log]) & set(b[log]), key=lambda k: (k[1], k[0]))
        if log == "metrics.csv" and not shared:
            raise SystemExit("the runs share no rows: nothing to compare")
        for seed, ep in shared:
            ra, rb = a[log][(seed, ep)], b[log][(seed, ep)]
            if ra != rb:
                col = next(c for c in ra if ra[c] != rb.get(c))
                if found is None or ep < found[0]:
                    found = (ep, seed, col, log)
                break
    return found


def logs(run: Path, shift: int) -> dict:
    return {log: read_rows(run, log, shift) for log in ("metrics.csv", "eval.csv")}


def row_digests(runlogs: dict) -> dict:
    """``{log: [[seed, episode, digest], ...]}``: 12 hex digits of each row's SHA-256, so that
    another machine's run can be compared row by row without the rows."""
    out = {}
    for log, rows in runlogs.items():
        out[log] = [[seed, ep, hashlib.sha256(json.dumps(r, sort_keys=True).encode())
                     .hexdigest()[:12]] for (seed, ep), r in sorted(rows.items())]
    return out


def digest_rows(digests: dict) -> dict:
    """The inverse view of :func:`row_digests`, for :func:`first_difference`."""
    return {log: {(seed, ep): {"row": d} for seed, ep, d in rows}
            for log, rows in digests.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--algo", default="apaa", choices=["ddqn", "per", "ppo", "apaa"])
    ap.add_argument("--episodes", type=int, default=500)
    ap.add_argument("--cells", nargs="+", default=list(CELLS), choices=list(CELLS))
    ap.add_argument("--work", default="/tmp/apaa-bench-reproducibility",
                    help="where the runs go (replaced)")
    ap.add_argument("--out", default="benchmarks/results/reproducibility.json")
    ap.add_argument("--against", default=None, metavar="JSON",
                    help="a result of this benchmark from another machine: also compare this "
                    "machine's reference and portable runs with that one's, row by row")
    ap.add_argument("--list", action="store_true", help="list the cells and exit")
    args = ap.parse_args(argv)
    if args.list:
        for name, (what, *_rest) in CELLS.items():
            print(f"{name:20s} {what}")
        return 0
    if args.episodes < 2 or args.episodes % 2:
        ap.error(f"--episodes must be an even number >= 2, got {args.episodes}")

    from apaa_jax.training.provenance import provenance

    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    walls = {"reference": run_cell("reference", ("", ["train"], "", None), work, args.algo,
                                   args.episodes)}
    refs = {"reference": logs(work / "reference", 0)}
    if any(CELLS[c][3] == "portable" for c in args.cells) and "portable" not in args.cells:
        args.cells.insert(0, "portable")
    rows = []
    for name in args.cells:
        what, how, flags, against = CELLS[name]
        walls[name] = run_cell(name, CELLS[name], work, args.algo, args.episodes)
        shift = 1 if "seed_offset=1" in how else 0
        mine = logs(work / name, shift)
        if name == "portable":
            refs["portable"] = mine
        diff = first_difference(refs[against], mine)
        verdict = "identical" if diff is None else f"differs from episode {diff[0]}"
        rows.append({"cell": name, "what": what, "against": against, "verdict": verdict,
                     "first_difference": None if diff is None else
                     {"episode": diff[0], "seed": diff[1], "column": diff[2], "log": diff[3]},
                     "wall_s": round(walls[name], 1)})
        print(f"{name:20s} {verdict:28s} {what}", flush=True)

    digests = {name: row_digests(runlogs) for name, runlogs in refs.items()}
    if args.against:
        other = json.loads(Path(args.against).read_text())
        if (other.get("algo"), other.get("episodes")) != (args.algo, args.episodes):
            raise SystemExit(f"{args.against} ran {other.get('algo')} for "
                             f"{other.get('episodes')} episodes: run this one alike")
        for name, theirs in (other.get("row_digests") or {}).items():
            if name not in digests:
                continue
            diff = first_difference(digest_rows(theirs), digest_rows(digests[name]))
            verdict = "identical" if diff is None else f"differs from episode {diff[0]}"
            what = f"{name} here vs on {other.get('cpu_model')}"
            rows.append({"cell": f"{name}-across-machines", "what": what,
                         "against": args.against, "verdict": verdict,
                         "first_difference": None if diff is None else
                         {"episode": diff[0], "seed": diff[1], "log": diff[3]}})
            print(f"{name + '-across-machines':20s} {verdict:28s} {what}", flush=True)
    p = provenance()
    result = {"command": "python benchmarks/bench_reproducibility.py " + " ".join(
                  sys.argv[1:] if argv is None else argv),
              "algo": args.algo, "episodes": args.episodes, "seeds": [0, 1],
              "scenario": "paper", "cpu_model": p["cpu_model"],
              "avx512": any(f.startswith("avx512") for f in p["cpu_flags"]),
              "reference_wall_s": round(walls["reference"], 1), "cells": rows,
              "row_digests": digests, "provenance": p}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1) + "\n")
    print("\n| cell | against | result |\n|---|---|---|")
    for r in rows:
        print(f"| {r['cell']} | {r['against']} | {r['verdict']} |")
    print(f"CPU: {p['cpu_model']} (AVX-512: {'yes' if result['avx512'] else 'no'}); wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
