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
import dataclasses
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from apaa_jax.training import interrupt
from apaa_jax.training.progress import Bar
from experiments import options
from experiments.common import UsageError, prepare_out_dir, scenario_from_args, write_json

_SINGLE_THREAD = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"


def _start_pinned(cmd, env, log, core):
    """Start ``cmd`` and pin it to ``core`` from here: a ``preexec_fn`` would run Python in a
    child forked from this multithreaded (JAX) process, which can deadlock. The worker spends
    its first moments importing, so pinning just after the start costs nothing.

    The child gets its own session, so a terminal's Ctrl-C reaches only this launcher, which
    forwards exactly one SIGINT (:func:`wait_all`)."""
    proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)
    if core:
        try:
            os.sched_setaffinity(proc.pid, core)
        except OSError:  # the process already exited; its exit code tells the rest
            pass
    return proc


def _episodes_done(path: Path) -> int:
    """Episodes per seed a run directory has checkpointed (its ``timing.json``)."""
    try:
        return int(json.loads((path / "timing.json").read_text()).get("episodes", 0))
    except (OSError, ValueError):
        return 0


def wait_all(procs, runs, total: int, progress: bool, desc: str) -> list[int]:
    """Wait for every process, showing seed-episodes done (``runs``: ``[(dir, seeds)]``,
    polled from each ``timing.json``); on Ctrl-C send each live process one SIGINT (it stops
    at its next checkpoint). Returns the exit codes."""
    bar = Bar(total, unit="ep", desc=desc, enabled=progress)
    shown, t0, forwarded = 0, time.perf_counter(), False
    while True:
        if interrupt.requested() and not forwarded:
            forwarded = True
            for p in procs:
                if p.poll() is None:
                    p.send_signal(signal.SIGINT)
        now = sum(_episodes_done(d) * n for d, n in runs)
        if now > shown:
            bar.advance(now - shown, {"ep/s": f"{now / max(time.perf_counter() - t0, 1e-9):.0f}"})
            shown = now
        if all(p.poll() is not None for p in procs):
            break
        time.sleep(0.25)
    bar.close()
    return [p.returncode for p in procs]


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
            "--auvs", str(args.auvs), "--targets", str(args.targets), "--out", str(args.out)]
    for x in args.set or []:
        argv += ["--set", x]
    return argv


def run_member(args) -> dict:
    """One process of a ``jax.distributed`` sweep: join the runtime, train this process's share
    of the seeds (sharded over every device of every process), and let process 0 write the run
    directory in ``train``'s format."""
    from apaa_jax.reports.training import train_and_report
    from apaa_jax.training.placement import SeedSharded, initialize_distributed

    config = options.train_config(args)  # conflicts are refused before joining the runtime
    initialize_distributed(args.coordinator, args.num_processes, args.process_id)
    import jax

    placement = SeedSharded()
    try:
        placement.check_seeds(args.seeds)
    except ValueError as err:
        raise UsageError(str(err)) from None
    params = scenario_from_args(args)
    t0 = time.perf_counter()
    summary = train_and_report(config, params, Path(args.out), scenario_label=args.scenario,
                               resume=args.resume, overwrite=args.overwrite,
                               progress=not args.no_progress and placement.is_writer,
                               quiet=not placement.is_writer, placement=placement).summary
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


def _interrupted(codes, runs, episodes: int, what: str) -> None:
    """Raise :class:`Interrupted` at the fewest episodes any run checkpointed, if a process
    stopped on SIGINT (exit 130)."""
    if 130 in codes:
        interrupt.stop_here(min(_episodes_done(d) for d, _ in runs), episodes, where=what)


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
    procs, logs = [], []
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
        procs.append(_start_pinned(cmd, env, log, core))
        logs.append(log)
        print(f"process {w} of {workers}" + (f" on core {next(iter(core))}" if core else ""),
              flush=True)
    codes = wait_all(procs, [(out, args.seeds)], args.seeds * args.episodes,
                     not args.no_progress, f"{args.algo} x{args.seeds} seeds, distributed")
    for log in logs:
        log.close()
    wall = time.perf_counter() - t0
    _interrupted(codes, [(out, args.seeds)], args.episodes, f"{workers} processes")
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


OWNED = {"num_seeds": "--seeds", "seed_offset": "the sweep (it splits --seeds over --workers)"}
"""Config fields the sweep sets itself (no ``--set`` may)."""


def _stored_sweep(out: Path, config, params, args) -> dict:
    """The sweep record of ``out/config.json`` for ``--resume``, after checking that the
    options given now match it (every difference listed)."""
    from apaa_jax.env.scenario_io import params_to_dict
    from apaa_jax.training.resume import RESUMABLE, ResumeConflict, config_differences

    path = out / "config.json"
    if not path.exists():
        raise UsageError(f"--resume: '{out}' holds no config.json, so there is no sweep to resume")
    stored = json.loads(path.read_text())
    sweep = stored.get("meta", {}).get("sweep")
    if not sweep or sweep.get("runtime") != "processes":
        raise UsageError(f"--resume: '{out}' is not a 'processes' sweep (resume a distributed "
                         "one with --runtime distributed)")
    problems = config_differences(stored["config"], config.to_dict(), RESUMABLE)
    if stored["scenario"] != params_to_dict(params):
        problems.append("the scenario differs from the one the sweep used")
    if sweep["workers"] != len(split_seeds(args.seeds, min(args.workers, args.seeds))):
        problems.append(f"--workers {args.workers} differs from the sweep's {sweep['workers']}")
    if problems:
        raise ResumeConflict(str(out), problems)
    return stored


def merge_checkpoints(parts: list[Path], out: Path, config) -> None:
    """One checkpoint in ``out/checkpoints`` holding every worker's final state, seeds in
    order: the sweep directory then restores like one ``train`` run of all the seeds."""
    import jax
    import numpy as np

    from apaa_jax.training.checkpoint import Checkpointer
    from apaa_jax.training.runs import load_train_run

    states = [load_train_run(p)[3] for p in parts]
    merged = jax.tree.map(lambda *xs: np.concatenate([np.asarray(x) for x in xs]), *states)
    ck = Checkpointer(out / "checkpoints", keep=config.keep_checkpoints)
    ck.save(config.iterations, merged)
    ck.close()


def run_sweep(args) -> dict:
    config_from_args = options.train_config
    if args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    if args.seeds < 1:
        raise UsageError(f"--seeds must be >= 1, got {args.seeds}")
    if args.runtime == "distributed":
        member = (args.process_id is not None or args.coordinator is not None
                  or args.num_processes is not None or args.cluster)
        if not member:
            options.check_conflicts(args, OWNED)
            config_from_args(args)
        return run_member(args) if member else launch_distributed(args)
    from apaa_jax.env.scenario_io import params_to_dict

    options.check_conflicts(args, OWNED)
    config = config_from_args(args)
    params = scenario_from_args(args)
    blocks = split_seeds(args.seeds, min(args.workers, args.seeds))
    out = Path(args.out)
    if args.resume:
        _stored_sweep(out, config, params, args)
    else:
        out = prepare_out_dir(args.out, args.overwrite)
        write_json(out / "config.json", {
            "config": config.to_dict(), "scenario": params_to_dict(params),
            "meta": {"scenario": args.scenario,
                     "sweep": {"runtime": "processes", "workers": len(blocks),
                               "blocks": [list(b) for b in blocks]}}})
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    run_py = Path(__file__).resolve().parent / "run.py"
    procs, logs = [], []
    t0 = time.perf_counter()
    for w, (offset, count) in enumerate(blocks):
        wdir = out / f"worker-{w}"
        if args.resume and any((wdir / "checkpoints").glob("[0-9]*")):
            cmd = [sys.executable, str(run_py), "train", "--out", str(wdir), "--resume",
                   "--no-progress"]
        else:
            cmd = [sys.executable, str(run_py), "train", "--algo", args.algo, "--scenario",
                   args.scenario, "--seed", str(args.seed), "--episodes", str(args.episodes),
                   "--envs", str(args.envs), "--seeds", str(count), "--set",
                   f"seed_offset={offset}", "--out", str(wdir), "--no-progress", "--overwrite",
                   "--auvs", str(args.auvs), "--targets", str(args.targets),
                   *sum((["--set", x] for x in (args.set or [])), [])]
        env = dict(os.environ)
        if len(blocks) > 1:
            env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " " + _SINGLE_THREAD).strip()
        core = {cores[w % len(cores)]} if cores and len(blocks) > 1 else None
        log = (out / f"worker-{w}.log").open("a" if args.resume else "w")
        procs.append(_start_pinned(cmd, env, log, core))
        logs.append(log)
        print(f"worker {w}: seeds {offset}..{offset + count - 1}"
              + (f" on core {next(iter(core))}" if core else ""), flush=True)
    runs = [(out / f"worker-{w}", count) for w, (_, count) in enumerate(blocks)]
    codes = wait_all(procs, runs, args.seeds * config.iterations * config.num_envs,
                     not args.no_progress, f"{args.algo} x{args.seeds} seeds, {len(blocks)} workers")
    for log in logs:
        log.close()
    wall = time.perf_counter() - t0
    _interrupted(codes, runs, config.iterations * config.num_envs, f"{len(blocks)} workers")
    failed = [w for w, c in enumerate(codes) if c != 0]
    if failed:
        raise UsageError(f"sweep workers {failed} failed; see {out}/worker-<w>.log")
    return _merge(args, config, params, out, blocks, wall)


def _merge(args, config, params, out: Path, blocks, wall: float) -> dict:
    """Merge the workers' logs and final states into ``out`` and write the run's reports,
    so that the folder reads like one ``train`` run (``eval`` and ``plot`` take it)."""
    from apaa_jax.reports.training import write_run_reports
    from apaa_jax.training.runs import load_run

    parts = [(out / f"worker-{w}", off) for w, (off, _) in enumerate(blocks)]
    n = merge_csv([(p / "metrics.csv", off) for p, off in parts], out / "metrics.csv")
    merge_csv([(p / "eval.csv", off) for p, off in parts], out / "eval.csv")
    merge_checkpoints([p for p, _ in parts], out, config)
    details = [json.loads((p / "summary.json").read_text()) for p, _ in parts]
    episodes = config.iterations * config.num_envs
    compile_s = max(d["compile_s"] for d in details)
    summary = {"episodes": episodes, "seeds": args.seeds, "wall_s": wall, "compile_s": compile_s,
               "episodes_per_s": episodes * args.seeds / max(wall - compile_s, 1e-9)}
    write_json(out / "summary.json", summary)
    merged = load_run(out)  # the workers' results, merged in the folder above
    write_run_reports(dataclasses.replace(merged, summary=summary), args.scenario,
                      say=lambda *a: None)
    info = {"algo": args.algo, "seeds": args.seeds, "workers": len(blocks), "episodes": episodes,
            "runtime": "processes", "wall_s": wall, "rows": n,
            "seed_episodes_per_s": args.seeds * episodes / wall, "workers_detail": details}
    write_json(out / "sweep.json", info)
    print(f"{args.seeds} seeds x {episodes} episodes on {len(blocks)} worker(s) in {wall:.1f} s "
          f"({info['seed_episodes_per_s']:.0f} seed-episodes/s); merged {n} rows into "
          f"{out}/metrics.csv and eval.csv; wrote config.json, checkpoints/, summary.json and "
          "learning_curves.png (eval and plot take this folder)")
    return info
