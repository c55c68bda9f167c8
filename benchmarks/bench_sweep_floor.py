"""A seed sweep end to end against its update floor, measured in the same run.

    python benchmarks/bench_sweep_floor.py [--algo ddqn] [--seeds 64] [--episodes 5000]
                                           [--workers 2] [--out benchmarks/results/sweep_floor.json]

1. ``update_floor`` (before): the update-only program of ``bench_train.py`` (``G`` DDQN
   updates of one fixed batch, vmapped over ``--seeds`` seeds, XLA's default threads), in
   this process.
2. The sweep as a user runs it, ``python experiments/run.py sweep --algo A --seeds S
   --workers W --episodes N --out RUN --no-progress``, timed from launch to exit: imports,
   compiles, the pinned single-core workers, the merge of their logs and checkpoints, and the
   reports. Its phases come from the workers' ``summary.json`` (compile and wall seconds) and
   the times their files were written.
3. ``update_floor`` (after): the same program again, so a drift of the machine during the
   sweep shows.

The floor of the sweep is ``S x N x G x`` the floor's time per seed-update (the faster of
the two measurements), and ``ratio_to_floor`` is the sweep's wall time over it.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

PHASES = {"launch": "launch and imports, to the workers' start",
          "compile": "compile (the slower worker)",
          "training": "training (the slower worker, compile excluded)",
          "after_workers": "merge of logs and checkpoints, reports, exit"}
"""The phases of ``phases_s`` in the JSON, and what each holds."""

FLOOR_ROUNDS = 50
"""Rounds of ``G`` updates in one timed call of the update-only program."""


def cpu() -> dict:
    """The CPU model and its ISA flags (the project's provenance), and the core count."""
    from apaa_jax.training.provenance import provenance

    p = provenance()
    flags = p["cpu_flags"]
    return {"cpu_model": p["cpu_model"], "avx512": any(f.startswith("avx512") for f in flags),
            "avx2": "avx2" in flags, "cores": os.cpu_count()}


def floor(seeds: int) -> dict:
    from bench_train import bench_update_floor

    from apaa_jax.training.config import TrainConfig

    return bench_update_floor(TrainConfig(num_seeds=seeds), FLOOR_ROUNDS)


def pinned_floor(seeds: int) -> dict | None:
    """:func:`floor` in a child process on one core with XLA on one thread, as each sweep
    worker runs (``None`` where the core cannot be pinned)."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    from apaa_jax.training.numerics import SINGLE_THREAD_FLAGS

    core = min(os.sched_getaffinity(0))
    env = dict(os.environ, XLA_FLAGS=" ".join([os.environ.get("XLA_FLAGS", ""),
                                                *SINGLE_THREAD_FLAGS]).strip())
    paths = [str(ROOT), str(ROOT / "benchmarks")]
    code = (f"import json, os, sys; os.sched_setaffinity(0, {{{core}}}); sys.path[:0] = {paths!r}; "
            f"from bench_sweep_floor import floor; print(json.dumps(floor({seeds})))")
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"the pinned floor failed:\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def run_sweep(args, out: Path) -> dict:
    cmd = [sys.executable, str(ROOT / "experiments" / "run.py"), "sweep", "--algo", args.algo,
           "--seeds", str(args.seeds), "--workers", str(args.workers), "--episodes",
           str(args.episodes), "--out", str(out), "--no-progress"]
    t0 = time.time()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    end = time.time()
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}):\n"
                           f"{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    workers = []
    for w in range(args.workers):
        path = out / f"worker-{w}" / "summary.json"
        s = json.loads(path.read_text())
        workers.append({"seeds": s["seeds"], "wall_s": s["wall_s"], "compile_s": s["compile_s"],
                        "finished_at_s": path.stat().st_mtime - t0})
    summary = json.loads((out / "summary.json").read_text())
    import csv

    with (out / "metrics.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    steps = sum(float(r["time"]) for r in rows) if rows and "time" in rows[0] else None
    last = {}
    for r in rows:
        if int(r["episode"]) > args.episodes - 50:
            last.setdefault(int(r["seed"]), []).append(float(r["tcr"]))
    tcr = [float(np.mean(v)) for v in last.values()]
    workers_done = max(w["finished_at_s"] for w in workers)
    return {"command": " ".join(["python", "experiments/run.py", *cmd[2:-3], "--out", "RUN",
                                 "--no-progress"]),
            "wall_s": end - t0, "workers": workers,
            "compile_s_max_worker": max(w["compile_s"] for w in workers),
            "before_workers_s": workers_done - max(w["wall_s"] for w in workers),
            "after_workers_s": end - t0 - workers_done,
            "rows": len(rows), "env_steps": steps, "summary_compile_s": summary["compile_s"],
            "final_tcr_last50_mean_over_seeds": float(np.mean(tcr)),
            "final_tcr_last50_range": [float(min(tcr)), float(max(tcr))]}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--algo", default="ddqn")
    ap.add_argument("--seeds", type=int, default=64)
    ap.add_argument("--episodes", type=int, default=5000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="benchmarks/results/sweep_floor.json")
    args = ap.parse_args(argv)
    info = cpu()
    print(f"CPU: {info['cpu_model']} (AVX-512: {info['avx512']}), {info['cores']} cores",
          flush=True)
    load0 = os.getloadavg()[0]
    before = floor(args.seeds)
    print(f"update floor (before): {before['ms_per_seed_update']:.3f} ms per seed-update", flush=True)
    share = -(-args.seeds // args.workers)
    pinned = pinned_floor(share)
    if pinned is not None:
        print(f"update floor of one worker's {share} seeds on one core, one thread: "
              f"{pinned['ms_per_seed_update']:.3f} ms per seed-update", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        print(f"sweep: {args.seeds} seeds x {args.episodes} episodes, {args.workers} workers ...",
              flush=True)
        sweep = run_sweep(args, Path(tmp) / "run")
    after = floor(args.seeds)
    print(f"update floor (after):  {after['ms_per_seed_update']:.3f} ms per seed-update", flush=True)
    g = before["updates_per_round"]
    # The faster of the two: a floor, and the harder ratio to meet.
    ms = min(before["ms_per_seed_update"], after["ms_per_seed_update"])
    floor_s = args.seeds * args.episodes * g * ms / 1e3
    # What the workers' updates alone take side by side: each runs its share of the seeds on
    # one core, so the machine's floor for the sweep's layout is one share's updates.
    parallel_floor_s = (share * args.episodes * g * pinned["ms_per_seed_update"] / 1e3
                        if pinned is not None else None)
    train_s = max(w["wall_s"] - w["compile_s"] for w in sweep["workers"])
    phases = {"launch": sweep["before_workers_s"], "compile": sweep["compile_s_max_worker"],
              "training": train_s, "after_workers": sweep["after_workers_s"]}
    result = {
        "benchmark": "bench_sweep_floor", "code": _commit(), **info,
        "machine": platform.platform(), "load_average_1min_before": load0,
        "load_average_1min_after": os.getloadavg()[0],
        "seeds": args.seeds, "episodes_per_seed": args.episodes, "workers": args.workers,
        "algo": args.algo, "updates_per_seed_episode": g,
        "update_floor": {"before": before, "after": after, "ms_per_seed_update": ms},
        "floor_s": floor_s, "sweep": sweep, "pinned_floor": pinned,
        "parallel_floor_s": parallel_floor_s,
        "ratio_to_parallel_floor": (sweep["wall_s"] / parallel_floor_s
                                    if parallel_floor_s else None), "phases_s": phases,
        "wall_min": sweep["wall_s"] / 60, "ratio_to_floor": sweep["wall_s"] / floor_s,
        "train_ratio_to_floor": train_s / floor_s,
        "seed_episodes_per_s": args.seeds * args.episodes / sweep["wall_s"],
        "note": "floor_s = seeds x episodes x G x the update-only program's ms per seed-update "
                "(the faster of before and after, XLA's default threads, this process); wall from "
                "the sweep's launch to its exit",
    }
    print(f"\n{'phase':<64} {'s':>8} {'x floor':>8}")
    for name, s in phases.items():
        print(f"{PHASES[name]:<64} {s:>8.1f} {s / floor_s:>8.2f}")
    print(f"{'end to end':<64} {sweep['wall_s']:>8.1f} {result['ratio_to_floor']:>8.2f}")
    print(f"{'floor: S x N x G x ' + f'{ms:.3f} ms':<64} {floor_s:>8.1f} {1.0:>8.2f}")
    if parallel_floor_s:
        label = (f"the same, one worker's share on one core: {share} x N x G x "
                 f"{pinned['ms_per_seed_update']:.3f} ms")
        print(f"{label:<64} {parallel_floor_s:>8.1f} {parallel_floor_s / floor_s:>8.2f}")
        print(f"{'end to end over that':<64} {'':>8} {result['ratio_to_parallel_floor']:>8.2f}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1))
    print(f"wrote {args.out}")
    return result


def _commit() -> str | None:
    try:
        return subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


if __name__ == "__main__":
    main()
