"""``sweep``: split a seed sweep over worker processes, each pinned to its own core, then
merge their logs into one run directory (:mod:`apaa_jax.workflows.sweep`).

Two runtimes. ``processes`` (default): independent ``train`` workers, one block of seeds each,
logs merged afterwards. ``distributed``: one ``jax.distributed`` job (CPU collectives over
gloo) whose processes shard the seed axis with ``jax.sharding``; locally the command starts
``--workers`` processes itself, on a cluster every host runs it with ``--coordinator``,
``--num-processes`` and ``--process-id`` (or ``--cluster`` to detect them).
"""

from __future__ import annotations

import json
from pathlib import Path

from apaa_jax.cli import options
from apaa_jax.cli.common import UsageError, prepare_out_dir, scenario_from_args, write_json
from apaa_jax.workflows.sweep import (
    check_resume,
    free_port,
    merge_workers,
    run_processes,
    split_seeds,
    train_member,
    write_record,
)

__all__ = ["run_sweep", "split_seeds"]


def _config_argv(args, episodes: int | None = None) -> list[str]:
    """The options that make a member's config: learner, preset, length, envs, ``--set``."""
    argv = ["--algo", args.algo] if options.given(args, "algo") or not args.preset else []
    if args.preset:
        argv += ["--preset", args.preset]
    if options.given(args, "episodes") or episodes is not None:
        argv += ["--episodes", str(args.episodes if episodes is None else episodes)]
    if options.given(args, "envs"):
        argv += ["--envs", str(args.envs)]
    for x in args.set or []:
        argv += ["--set", x]
    return argv


def _member_argv(args) -> list[str]:
    """The sweep's own options, for the processes a launcher starts."""
    return [*_config_argv(args), "--scenario", args.scenario, "--seed", str(args.seed),
            "--seeds", str(args.seeds), "--auvs", str(args.auvs), "--targets",
            str(args.targets), "--out", str(args.out)]


def run_member(args) -> dict:
    """One process of a ``jax.distributed`` sweep (:func:`apaa_jax.workflows.sweep.train_member`)."""
    config = options.train_config(args)  # conflicts are refused before joining the runtime
    try:
        return train_member(config, lambda: scenario_from_args(args), Path(args.out),
                            args.scenario,
                            coordinator=args.coordinator, num_processes=args.num_processes,
                            process_id=args.process_id, resume=args.resume,
                            overwrite=args.overwrite, progress=not args.no_progress)
    except ValueError as err:  # seeds that the devices do not divide
        raise UsageError(str(err)) from None


def launch_distributed(args) -> dict:
    """Start ``--workers`` local processes of a ``jax.distributed`` sweep (coordinator on
    localhost), each pinned to its own core, and wait for them."""
    out = Path(args.out) if args.resume else prepare_out_dir(args.out, args.overwrite)
    # Any --seeds: each process holds whole seed blocks, the last ones padded (seed_blocks).
    workers = args.workers
    port = free_port()
    failed, wall = run_processes(
        [[*options.launcher(relative=False), "sweep", "--runtime", "distributed", "--coordinator",
          f"localhost:{port}", "--num-processes", str(workers), "--process-id", str(w),
          "--resume" if args.resume else "--overwrite", "--no-progress", *_member_argv(args)]
         for w in range(workers)],
        [(out / f"process-{w}.log", "w") for w in range(workers)],
        [f"process {w} of {workers}" for w in range(workers)], [(out, args.seeds)],
        args.seeds * args.episodes, not args.no_progress,
        f"{args.algo} x{args.seeds} seeds, distributed", args.episodes, f"{workers} processes")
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


def resumed_config(args, stored: dict):
    """``(config, changes)`` of ``sweep --resume``: the sweep's stored config with the resumable
    fields this command gives (``--episodes``, ``--log`` or ``--set``, e.g. to extend it), and
    those changes as ``field=value`` items for the workers' ``train --resume``. A resumable
    field the command does not give keeps the sweep's value, never the option's default."""
    from apaa_jax.training.config import TrainConfig
    from apaa_jax.training.resume import RESUMABLE

    base = TrainConfig.from_dict(stored["config"])
    items = [f"{field}={getattr(args, dest)}" for dest, field in options.FLAG_FIELDS.items()
             if field in RESUMABLE and options.given(args, dest)]
    items += [f"{name}={raw}" for name, raw, _ in options.parse_sets(args.set)
              if name in RESUMABLE]
    try:
        config = base.with_overrides(items) if items else base
    except ValueError as err:
        raise UsageError(str(err)) from None
    changes = [f"{name}={config.get(name)}" for name in sorted(RESUMABLE)
               if config.get(name) != base.get(name)]
    return config, changes


def run_sweep(args) -> dict:
    if args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    if args.seeds < 1:
        raise UsageError(f"--seeds must be >= 1, got {args.seeds}")
    if args.runtime == "distributed":
        member = (args.process_id is not None or args.coordinator is not None
                  or args.num_processes is not None or args.cluster)
        if not member:
            options.check_conflicts(args, OWNED)
            options.train_config(args)
        return run_member(args) if member else launch_distributed(args)
    options.check_conflicts(args, OWNED)
    config = options.train_config(args)
    params = scenario_from_args(args)
    blocks = split_seeds(args.seeds, min(args.workers, args.seeds), config.seed_block)
    out = Path(args.out)
    changes, stored = [], None
    if args.resume:
        stored = check_resume(out, config, params, len(blocks), args.workers)  # ValueError: 2
        config, changes = resumed_config(args, stored)
    else:
        out = prepare_out_dir(args.out, args.overwrite)
        write_record(out, config, params, args.scenario, blocks)
    generalist = config.network == "attention"
    cmds = []
    for w, (offset, count) in enumerate(blocks):
        wdir = out / f"worker-{w}"
        cmd = [*options.launcher(relative=False), "train", "--out", str(wdir)]
        if args.resume and any((wdir / "checkpoints").glob("[0-9]*")):
            cmds.append([*cmd, "--resume", "--no-progress",
                         *sum((["--set", c] for c in changes), [])])
        else:
            cmds.append([*cmd[:3],
                         *_config_argv(args, None if generalist else config.paper.episodes),
                         "--scenario", args.scenario, "--seed", str(args.seed), "--seeds",
                         str(count), "--set", f"seed_offset={offset}", *cmd[3:],
                         "--no-progress", "--overwrite", "--auvs", str(args.auvs),
                         "--targets", str(args.targets)])
    runs = [(out / f"worker-{w}", count) for w, (_, count) in enumerate(blocks)]
    # Progress in seed-episodes, or the generalist's seed-iterations.
    length = (config.generalist.iterations if generalist
              else config.iterations * config.num_envs)
    failed, wall = run_processes(
        cmds, [(out / f"worker-{w}.log", "a" if args.resume else "w") for w in range(len(blocks))],
        [f"worker {w}: seeds {off}..{off + n - 1}" for w, (off, n) in enumerate(blocks)], runs,
        args.seeds * length, not args.no_progress,
        f"{'generalist ' if generalist else ''}{config.algo} x{args.seeds} seeds, "
        f"{len(blocks)} workers", length, f"{len(blocks)} workers",
        unit="it" if generalist else "ep")
    if failed:
        raise UsageError(f"sweep workers {failed} failed; see {out}/worker-<w>.log")
    if stored is not None and changes:  # the record follows its workers once they resumed
        stored["config"] = config.to_dict()
        write_json(out / "config.json", stored)
    # Merge the workers into `out`, a folder that reads like one `train` run.
    info = merge_workers(out, blocks, config, wall, args.scenario)
    info = {"algo": args.algo, **info}
    write_json(out / "sweep.json", info)
    unit = "iterations" if generalist else "episodes"
    logs = "curve.csv" if generalist else "metrics.csv and eval.csv"
    figure = "learning_curve.png" if generalist else "learning_curves.png"
    print(f"{args.seeds} seeds x {info[unit]} {unit} on {len(blocks)} worker(s) in "
          f"{wall:.1f} s ({info[f'seed_{unit}_per_s']:.1f} seed-{unit}/s); merged "
          f"{info['rows']} rows into {out}/{logs}; wrote config.json, checkpoints/, "
          f"summary.json and {figure}")
    return info
