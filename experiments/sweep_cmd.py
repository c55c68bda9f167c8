"""``sweep``: split a seed sweep over worker processes, each pinned to its own core, then
merge their logs into one run directory.

Two runtimes. ``processes`` (default): independent ``train`` workers, one block of seeds each,
logs merged afterwards. ``distributed``: one ``jax.distributed`` job (CPU collectives over
gloo) whose processes shard the seed axis with ``jax.sharding``; locally the command starts
``--workers`` processes itself, on a cluster every host runs it with ``--coordinator``,
``--num-processes`` and ``--process-id`` (or ``--cluster`` to detect them).

One XLA CPU process does not use two cores well; ``W`` single-core processes each training a
contiguous block of seeds (``seed_offset``) do. Seed ``s`` is the same run whichever worker
trains it.
"""

from __future__ import annotations

import csv
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

from experiments.common import UsageError, prepare_out_dir, scenario_from_args, write_json

_SINGLE_THREAD = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"


def _start_pinned(cmd, env, log, core):
    """Start ``cmd`` and pin it to ``core`` from here: a ``preexec_fn`` would run Python in a
    child forked from this multithreaded (JAX) process, which can deadlock. The worker spends
    its first moments importing, so pinning just after the start costs nothing."""
    proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
    if core:
        try:
            os.sched_setaffinity(proc.pid, core)
        except OSError:  # the process already exited; its exit code tells the rest
            pass
    return proc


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


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("localhost", 0))
        return sock.getsockname()[1]


def _member_argv(args) -> list[str]:
    """The sweep's own options, for the processes a launcher starts."""
    argv = ["--algo", args.algo, "--scenario", args.scenario, "--seed", str(args.seed),
            "--episodes", str(args.episodes), "--envs", str(args.envs), "--seeds", str(args.seeds),
            "--out", str(args.out)]
    for x in args.set or []:
        argv += ["--set", x]
    return argv


def run_member(args) -> dict:
    """One process of a ``jax.distributed`` sweep: join the runtime, train this process's share
    of the seeds (sharded over every device of every process), and let process 0 write the run
    directory in ``train``'s format."""
    from apaa_jax.training.placement import SeedSharded, initialize_distributed
    from experiments.train_cmd import config_from_args, train_and_report

    initialize_distributed(args.coordinator, args.num_processes, args.process_id)
    import jax

    placement = SeedSharded()
    try:
        placement.check_seeds(args.seeds)
    except ValueError as err:
        raise UsageError(str(err)) from None
    config = config_from_args(args)
    params = scenario_from_args(args)
    t0 = time.perf_counter()
    summary = train_and_report(config, params, Path(args.out), scenario_label=args.scenario,
                               resume=args.resume, overwrite=args.overwrite,
                               progress=not args.no_progress and placement.is_writer,
                               quiet=not placement.is_writer, placement=placement)
    wall = time.perf_counter() - t0
    if placement.is_writer:
        info = {"algo": args.algo, "seeds": args.seeds, "runtime": "distributed",
                "processes": jax.process_count(), "devices": placement.num_devices,
                "episodes": args.episodes, "wall_s": wall, "compile_s": summary["compile_s"],
                "seed_episodes_per_s": args.seeds * args.episodes / wall}
        write_json(Path(args.out) / "sweep.json", info)
        print(f"{args.seeds} seeds x {args.episodes} episodes on {jax.process_count()} process(es), "
              f"{placement.num_devices} device(s), in {wall:.1f} s", flush=True)
    jax.distributed.shutdown()
    return summary


def launch_distributed(args) -> dict:
    """Start ``--workers`` local processes of a ``jax.distributed`` sweep (coordinator on
    localhost), each pinned to its own core, and wait for them."""
    out = Path(args.out) if args.resume else prepare_out_dir(args.out, args.overwrite)
    workers = args.workers
    if args.seeds % workers:
        raise UsageError(f"--seeds ({args.seeds}) must be a multiple of --workers ({workers}) "
                         "with --runtime distributed")
    port = _free_port()
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    run_py = Path(__file__).resolve().parent / "run.py"
    t0 = time.perf_counter()
    procs = []
    for w in range(workers):
        cmd = [sys.executable, str(run_py), "sweep", "--runtime", "distributed",
               "--coordinator", f"localhost:{port}", "--num-processes", str(workers),
               "--process-id", str(w), "--resume" if args.resume else "--overwrite",
               "--no-progress", *_member_argv(args)]
        env = dict(os.environ)
        if workers > 1:
            env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " " + _SINGLE_THREAD).strip()
        core = {cores[w % len(cores)]} if cores and workers > 1 else None
        log = (out / f"process-{w}.log").open("w")
        procs.append((_start_pinned(cmd, env, log, core), log))
        print(f"process {w} of {workers}" + (f" on core {next(iter(core))}" if core else ""),
              flush=True)
    codes = []
    for p, log in procs:
        codes.append(p.wait())
        log.close()
    wall = time.perf_counter() - t0
    failed = [w for w, c in enumerate(codes) if c != 0]
    if failed:
        raise UsageError(f"sweep processes {failed} failed; see {out}/process-<w>.log")
    info = json.loads((out / "sweep.json").read_text())
    info["launcher_wall_s"] = wall
    write_json(out / "sweep.json", info)
    print(f"{args.seeds} seeds x {args.episodes} episodes on {workers} jax.distributed process(es) "
          f"in {wall:.1f} s ({args.seeds * args.episodes / wall:.0f} seed-episodes/s); "
          f"wrote {out}/metrics.csv and eval.csv", flush=True)
    return info


def run_sweep(args) -> dict:
    if args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    if args.seeds < 1:
        raise UsageError(f"--seeds must be >= 1, got {args.seeds}")
    if args.runtime == "distributed":
        member = (args.process_id is not None or args.coordinator is not None
                  or args.num_processes is not None or args.cluster)
        return run_member(args) if member else launch_distributed(args)
    if args.resume:
        raise UsageError("--resume needs --runtime distributed (a 'processes' sweep restarts its "
                         "workers; resume each worker directory with 'train --resume')")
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
        procs.append((_start_pinned(cmd, env, log, core), log, offset))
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
