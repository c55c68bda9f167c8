"""Seed sweeps over worker processes (``sweep``): each worker pinned to its own core, the
seeds split in contiguous blocks, then their logs and final states merged into one run
directory in ``train``'s format.

One XLA CPU process does not use two cores well; ``W`` single-core processes each training a
contiguous block of seeds (``seed_offset``) do. Seed ``s`` is the same run whichever worker
trains it (``fold_in(PRNGKey(seed), s)``).
"""

from __future__ import annotations

import csv
import json
import os
import signal
import socket
import subprocess
import time
from pathlib import Path

from apaa_jax.progress import Bar
from apaa_jax.training import interrupt
from apaa_jax.training.numerics import SINGLE_THREAD_FLAGS

SINGLE_THREAD = " ".join(SINGLE_THREAD_FLAGS)


def start_pinned(cmd, env, log, core):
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


def episodes_done(path: Path) -> int:
    """Episodes (the paper trainer) or iterations (the generalist) per seed a run directory
    has logged (its ``timing.json``). A run stopped by Ctrl-C or at its end has a checkpoint
    there too; one that crashed may have saved its last checkpoint earlier
    (``checkpoint_interval_s``)."""
    try:
        timing = json.loads((path / "timing.json").read_text())
    except (OSError, ValueError):
        return 0
    return int(timing.get("episodes", timing.get("iterations", 0)))


def wait_all(procs, runs, total: int, progress: bool, desc: str, unit: str = "ep") -> list[int]:
    """Wait for every process, showing seed-episodes (or seed-iterations, ``unit="it"``) done
    (``runs``: ``[(dir, seeds)]``, polled from each ``timing.json``); on Ctrl-C send each live
    process one SIGINT (it stops at its next checkpoint). Returns the exit codes."""
    bar = Bar(total, unit=unit, desc=desc, enabled=progress)
    shown, t0, forwarded = 0, time.perf_counter(), False
    while True:
        if interrupt.requested() and not forwarded:
            forwarded = True
            for p in procs:
                if p.poll() is None:
                    p.send_signal(signal.SIGINT)
        now = sum(episodes_done(d) * n for d, n in runs)
        if now > shown:
            rate = now / max(time.perf_counter() - t0, 1e-9)
            bar.advance(now - shown, {f"{unit}/s": f"{rate:.0f}"})
            shown = now
        if all(p.poll() is not None for p in procs):
            break
        time.sleep(0.25)
    bar.close()
    return [p.returncode for p in procs]


def split_seeds(num_seeds: int, workers: int, block: int = 1) -> list[tuple[int, int]]:
    """Contiguous ``(offset, count)`` shares on seed-block boundaries (``block``), the numbers
    of blocks differing by at most one, so that no block is computed by two workers."""
    blocks_total = -(-num_seeds // block)
    base, extra = divmod(blocks_total, workers)
    shares, start = [], 0
    for w in range(workers):
        n = min((base + (1 if w < extra else 0)) * block, num_seeds - start)
        if n > 0:
            shares.append((start, n))
        start += max(n, 0)
    return shares


def merge_csv(parts: list[tuple[Path, int]], out: Path) -> list[dict]:
    """Concatenate worker CSVs, shifting each ``seed`` column by the worker's offset; returns
    the merged rows (``{column: text}``, in the file's order)."""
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
        return []
    step = "episode" if "episode" in header else "iteration"
    rows.sort(key=lambda r: (int(r["seed"]), int(r[step])))
    with out.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=header)
        w.writeheader()
        w.writerows(rows)
    return rows


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("localhost", 0))
        return sock.getsockname()[1]


def stop_if_interrupted(codes, runs, episodes: int, what: str) -> None:
    """Raise :class:`Interrupted` at the fewest episodes any run checkpointed, if a process
    stopped on SIGINT (exit 130)."""
    if 130 in codes:
        interrupt.stop_here(min(episodes_done(d) for d, _ in runs), episodes, where=what)


def launch(cmds, logs, labels) -> tuple[list, list]:
    """Start one process per command, each on its own core (single-threaded XLA) when there
    are several, output to the log files ``logs`` (``(path, mode)``); prints ``labels[w]`` and
    the core. Returns ``(processes, open log files)``."""
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    procs, files = [], []
    for w, cmd in enumerate(cmds):
        env = dict(os.environ)
        if len(cmds) > 1:
            env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " " + SINGLE_THREAD).strip()
        core = {cores[w % len(cores)]} if cores and len(cmds) > 1 else None
        path, mode = logs[w]
        log = Path(path).open(mode)
        procs.append(start_pinned(cmd, env, log, core))
        files.append(log)
        print(labels[w] + (f" on core {next(iter(core))}" if core else ""), flush=True)
    return procs, files


def merge_checkpoints(parts: list[Path], out: Path, program):
    """One checkpoint in ``out/checkpoints`` holding every worker's final state, seeds in
    order: the sweep directory then restores like one ``train`` run of all the seeds. Returns
    that state (every computed seed, as host arrays)."""
    import jax
    import numpy as np

    from apaa_jax.training.checkpoint import Checkpointer
    from apaa_jax.training.rundir import read_record
    from apaa_jax.training.runs import restore_state

    # Each worker's share starts on a seed-block boundary, so their computed seeds tile the
    # sweep's own layout (whole blocks) exactly.
    states = [restore_state(p, read_record(p), computed=True)[1] for p in parts]
    merged = jax.tree.map(lambda *xs: np.concatenate([np.asarray(x) for x in xs]), *states)
    ck = Checkpointer(out / "checkpoints", keep=program.config.keep_checkpoints)
    ck.save(program.total(), merged)
    ck.close()
    return merged


def check_resume(out: Path, config, params, workers: int, asked_workers: int) -> dict:
    """The sweep record of ``out/config.json`` for a resume, after checking that the settings
    asked for now match it: a :class:`~apaa_jax.training.resume.ResumeConflict` lists every
    difference; a folder that is no ``processes`` sweep is a ``ValueError``."""
    from apaa_jax.env.scenario_io import params_to_dict
    from apaa_jax.training.resume import (
        RESUMABLE,
        RESUMABLE_GENERALIST,
        ResumeConflict,
        config_differences,
    )

    path = out / "config.json"
    if not path.exists():
        raise ValueError(f"--resume: '{out}' holds no config.json, so there is no sweep to resume")
    stored = json.loads(path.read_text())
    sweep = stored.get("meta", {}).get("sweep")
    if not sweep or sweep.get("runtime") != "processes":
        raise ValueError(f"--resume: '{out}' is not a 'processes' sweep (resume a distributed "
                         "one with --runtime distributed)")
    allowed = RESUMABLE_GENERALIST if config.network == "attention" else RESUMABLE
    problems = config_differences(stored["config"], config.to_dict(), allowed)
    if stored["scenario"] != params_to_dict(params):
        problems.append("the scenario differs from the one the sweep used")
    if sweep["workers"] != workers:
        problems.append(f"--workers {asked_workers} differs from the sweep's {sweep['workers']}")
    if problems:
        raise ResumeConflict(str(out), problems)
    return stored


def merge_workers(out: Path, blocks, config, wall: float, scenario_label: str) -> dict:
    """Merge the worker folders ``out/worker-<w>`` (seed blocks ``blocks``) into ``out``: logs,
    one checkpoint of every seed, the generalist's weights, ``summary.json`` and the run's
    reports (:mod:`apaa_jax.reports.training`). Returns the sweep's record."""
    import dataclasses
    import shutil

    from apaa_jax.reports.files import write_json
    from apaa_jax.reports.training import write_generalist_reports, write_run_reports
    from apaa_jax.training.runs import program_of

    stored = json.loads((out / "config.json").read_text())
    program = program_of(stored)
    generalist = program.trainer == "generalist"
    seeds = sum(n for _, n in blocks)
    parts = [(out / f"worker-{w}", off) for w, (off, _) in enumerate(blocks)]
    logs = {name: merge_csv([(p / name, off) for p, off in parts], out / name)
            for name in program.logs}
    n = len(next(iter(logs.values())))  # rows of the main log
    computed = merge_checkpoints([p for p, _ in parts], out, program)
    details = [json.loads((p / "summary.json").read_text()) for p, _ in parts]
    length = program.total() * program.per_iteration()  # episodes, or iterations
    compile_s = max(d["compile_s"] for d in details)
    unit = f"{program.unit}s"
    summary = {unit: length, "iterations": program.total(), "seeds": seeds, "wall_s": wall,
               "compile_s": compile_s,
               f"{unit}_per_s": length * seeds / max(wall - compile_s, 1e-9)}
    # The merged result in memory, as load_run would read it back from the files just written
    # (at 64 seeds the checkpoint is gigabytes: reading it again was a third of the merge).
    merged = merged_result(program, stored, computed, logs, out)
    if generalist:
        from apaa_jax.training.generalist_loop import write_params

        shutil.copy(parts[0][0] / "references.json", out / "references.json")
        write_params(out, merged.state.params, seeds)
        summary["env_steps"] = max(d["env_steps"] for d in details)
    write_json(out / "summary.json", summary)
    report = write_generalist_reports if generalist else (
        lambda r, say: write_run_reports(r, scenario_label, say))
    report(dataclasses.replace(merged, summary=summary), say=lambda *a: None)
    return {"seeds": seeds, "workers": len(blocks), unit: length,
            "runtime": "processes", "wall_s": wall, "rows": n,
            f"seed_{unit}_per_s": seeds * length / wall, "workers_detail": details}


def merged_result(program, stored: dict, computed, logs: dict, out: Path):
    """The :class:`~apaa_jax.training.result.RunResult` of a merged sweep folder from its
    merged state and log rows (what :func:`~apaa_jax.training.runs.load_run` reads back)."""
    import jax
    import jax.numpy as jnp

    from apaa_jax.training import metrics_log
    from apaa_jax.training.runs import run_result
    from apaa_jax.training.seed_blocks import SeedLayout

    layout = SeedLayout.from_dict(stored["layout"])
    return run_result(program, stored, jax.tree.map(jnp.asarray, layout.select(computed)),
                      {name: metrics_log.columns_of(rows) for name, rows in logs.items()}, {},
                      out)


def run_processes(cmds, logs, labels, runs, total: int, progress: bool, desc: str,
                  episodes: int, what: str, unit: str = "ep") -> tuple[list[int], float]:
    """:func:`launch` the commands, :func:`wait_all` for them (``runs``: ``[(dir, seeds)]``,
    ``total`` seed-episodes), close their logs and stop at the fewest checkpointed episodes if
    one stopped on Ctrl-C. Returns ``(failed process indices, wall seconds)``."""
    t0 = time.perf_counter()
    procs, files = launch(cmds, logs, labels)
    codes = wait_all(procs, runs, total, progress, desc, unit)
    for f in files:
        f.close()
    wall = time.perf_counter() - t0
    stop_if_interrupted(codes, runs, episodes, what)
    return [w for w, c in enumerate(codes) if c != 0], wall


def train_member(config, make_params, out: Path, scenario_label: str, *, coordinator,
                 num_processes, process_id, resume: bool, overwrite: bool, progress: bool):
    """One process of a ``jax.distributed`` sweep: join the runtime, train this process's
    share of the seeds (sharded over every device of every process) and let process 0 write
    the run directory in ``train``'s format and ``sweep.json``. ``make_params()`` builds the
    scenario once the runtime is joined (no JAX call may come before). Returns the run's
    summary."""
    from apaa_jax.reports.files import write_json
    from apaa_jax.training.placement import SeedSharded, initialize_distributed
    from apaa_jax.workflows.train import train_and_report

    initialize_distributed(coordinator, num_processes, process_id)
    import jax

    placement = SeedSharded()
    params = make_params()
    t0 = time.perf_counter()
    summary = train_and_report(config, params, out, scenario_label=scenario_label,
                               resume=resume, overwrite=overwrite,
                               progress=progress and placement.is_writer,
                               quiet=not placement.is_writer, placement=placement).summary
    wall = time.perf_counter() - t0
    if placement.is_writer:
        seeds, episodes = config.num_seeds, config.paper.episodes
        info = {"algo": config.algo, "seeds": seeds, "runtime": "distributed",
                "processes": jax.process_count(), "devices": placement.num_devices,
                "episodes": episodes, "wall_s": wall, "compile_s": summary["compile_s"],
                "seed_episodes_per_s": seeds * episodes / wall}
        write_json(out / "sweep.json", info)
        print(f"{seeds} seeds x {episodes} episodes on {jax.process_count()} process(es), "
              f"{placement.num_devices} device(s), in {wall:.1f} s", flush=True)
    jax.distributed.shutdown()
    return summary


def write_record(out: Path, config, params, scenario_label: str, blocks) -> None:
    """``out/config.json`` of a ``processes`` sweep: the config of all its seeds, the scenario
    and (``meta.sweep``) how the seeds are split over the workers."""
    from apaa_jax.env.scenario_io import params_to_dict
    from apaa_jax.reports.files import write_json
    from apaa_jax.training.seed_blocks import SeedLayout

    write_json(out / "config.json", {
        "trainer": "generalist" if config.network == "attention" else "paper",
        "config": config.to_dict(), "scenario": params_to_dict(params),
        "layout": SeedLayout.of(config).to_dict(),
        "meta": {"scenario": scenario_label,
                 "sweep": {"runtime": "processes", "workers": len(blocks),
                           "blocks": [list(b) for b in blocks]}}})
