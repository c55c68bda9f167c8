"""The host loop: compiled chunks of iterations, progress, CSV logs, checkpoints, resume.

Only this module talks to the file system during training; each chunk is one call per seed
block of a jitted program (:mod:`apaa_jax.training.seed_blocks`), so no host round-trip
happens inside an iteration.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from apaa_jax.env.scenario_io import params_to_dict
from apaa_jax.progress import Bar, train_fields
from apaa_jax.training import interrupt, metrics_log, rundir
from apaa_jax.training.checkpoint import Checkpointer, CheckpointError
from apaa_jax.training.config import TrainConfig
from apaa_jax.training.make_train import make_train, seed_keys
from apaa_jax.training.placement import LocalPlacement
from apaa_jax.training.program_cache import PROGRAM_CACHE_SIZE, ProgramCache, params_key
from apaa_jax.training.provenance import provenance, provenance_differences
from apaa_jax.training.result import RunResult
from apaa_jax.training.resume import RESUMABLE as _RESUMABLE
from apaa_jax.training.seed_blocks import SeedLayout

_OWN_FILES = ("config.json", "metrics.csv", "eval.csv", "summary.json", "timing.json")


def _prepare(out: Path, config: TrainConfig, env_params, resume: bool, overwrite: bool,
             placement, layout: SeedLayout, meta: dict | None = None) -> dict:
    """The paper trainer's record, checked against ``out`` (:func:`rundir.prepare`)."""
    record = {"trainer": "paper", "config": config.to_dict(),
              "scenario": params_to_dict(env_params), "layout": layout.to_dict(),
              "provenance": provenance()}
    if meta:
        record["meta"] = meta
    return rundir.prepare(out, record, resume=resume, overwrite=overwrite, resumable=_RESUMABLE,
                          own_files=_OWN_FILES, placement=placement)


_PROGRAMS = ProgramCache(PROGRAM_CACHE_SIZE)


def _programs(config: TrainConfig, env_params, pl) -> dict:
    """The trainer and its block programs (``init``, ``eval`` and the compiled ``chunks`` by
    length) for one configuration and scenario, built once per process
    (:mod:`~apaa_jax.training.program_cache`). A distributed placement builds its own each
    time (its programs hold the placement)."""
    B, threads = config.seed_block, config.seed_threads

    def build():
        train = make_train(config, env_params)
        return {"train": train, "init": pl.vmap_jit(train.init, B, threads),
                "eval": pl.vmap_jit(train.evaluate, B, threads), "chunks": {}}

    if getattr(pl, "distributed", False):
        return build()
    return _PROGRAMS.get((config, params_key(env_params), type(pl).__name__), build)


def programs(config: TrainConfig, env_params, placement=None) -> dict:
    """The trainer and block programs :func:`run_training` uses for ``config`` on
    ``env_params`` (the same objects while they are in this process's cache)."""
    return _programs(config, env_params, LocalPlacement() if placement is None else placement)


def chunk_fn(progs: dict, config: TrainConfig, k: int, rs, pl):
    """The compiled ``k``-iteration chunk of ``progs`` (compiled for ``rs``'s shapes on first
    use, then kept): a run, and a replay of its first episodes, call the same executable."""
    fns = progs["chunks"]
    if k not in fns:
        train = progs["train"]
        fns[k] = pl.vmap_jit(lambda r: train.chunk(r, k), config.seed_block,
                             config.seed_threads).lower(rs).compile()
    return fns[k]


def _scheduled_eval(prev_episodes: int, episodes: int, eval_every: int) -> bool:
    """A chunk that ends past a multiple of ``eval_every`` is followed by an evaluation."""
    return episodes // eval_every > prev_episodes // eval_every


def timeline_columns(rows) -> dict:
    """``summary.json``'s ``timeline`` from ``timing.json``'s rows ``[episode, wall s,
    compile s]``: the episode and the wall clock at every chunk end, and the cumulative
    compile seconds only at the first chunk and where they changed (a new chunk length, a
    resumed segment that compiled), as ``compile_s_at = [[episode, compile s], ...]``."""
    changes = [[r[0], r[2]] for k, r in enumerate(rows) if k == 0 or r[2] != rows[k - 1][2]]
    return {"episode": [r[0] for r in rows], "wall_s": [r[1] for r in rows],
            "compile_s_at": changes}


def run_training(config: TrainConfig, env_params, out_dir, *, resume: bool = False,
                 overwrite: bool = False, progress: bool = True, log=print,
                 placement=None, meta: dict | None = None,
                 max_wall_s: float | None = None) -> RunResult:
    """Train ``config.num_seeds`` seeds on ``env_params`` into ``out_dir``; returns the
    :class:`~apaa_jax.training.result.RunResult` (final state, per-episode metrics and
    evaluations as arrays, summary).

    Writes ``config.json``, ``metrics.csv`` (one row per seed and episode), ``eval.csv``
    (greedy episode per seed every ``eval_every`` episodes, and at the end), ``summary.json``
    and ``checkpoints/`` (Orbax, one per chunk). ``resume`` continues from the newest
    checkpoint and reproduces an uninterrupted run exactly.

    ``placement`` (default :class:`~apaa_jax.training.placement.LocalPlacement`) decides where
    the seeds run; with :class:`~apaa_jax.training.placement.SeedSharded` every process of a
    ``jax.distributed`` job calls this, the seeds are split over all devices, and process 0
    writes the logs.

    ``meta`` (JSON) is stored in ``config.json`` beside the config for readers of the run
    (e.g. the scenario's name); resume does not compare it.

    ``config.log = "tensorboard"`` also writes the logged numbers as TensorBoard event files
    under ``out_dir/tensorboard/seed_<s>/`` (:mod:`apaa_jax.training.tensorboard`); it
    changes no result and may change on resume.

    SIGINT (Ctrl-C) lets the compiled call in flight finish, saves its checkpoint and raises
    :class:`~apaa_jax.training.interrupt.Interrupted` (a ``KeyboardInterrupt``) naming the
    episode reached; ``resume`` from there gives the numbers of an uninterrupted run.

    ``max_wall_s`` stops after the first chunk that ends past that much wall time (this
    segment's, compile included), as the generalist trainer does: the checkpoint and logs
    stand, no final evaluation is added (so that ``resume`` continues exactly), and the
    summary says ``"finished": false, "stopped": "time limit"`` with the episodes done.
    """
    with interrupt.deferred():
        return _run_training(config, env_params, out_dir, resume, overwrite, progress, log,
                             placement, meta, max_wall_s)


def _agreed(pl, flag: bool) -> bool:
    """``flag`` on any process: every process of a distributed run stops at the same chunk."""
    agree = getattr(pl, "any_process", None)
    return bool(agree(flag)) if agree is not None else bool(flag)


def _run_training(config, env_params, out_dir, resume, overwrite, progress, log, placement,
                  meta, max_wall_s=None) -> RunResult:
    pl = LocalPlacement() if placement is None else placement
    layout = SeedLayout.of(config, groups=pl.groups)
    writer = pl.is_writer
    if not writer:
        progress, log = False, (lambda *_: None)
    out = Path(out_dir)
    if config.log == "tensorboard" and writer:
        from apaa_jax.training.tensorboard import check_available

        check_available()  # before anything is written
    record = _prepare(out, config, env_params, resume, overwrite, pl, layout, meta)
    pl.sync("apaa_jax:prepared")
    progs = _programs(config, env_params, pl)
    train = progs["train"]
    E, S, K = config.num_envs, config.num_seeds, config.chunk_iterations
    total = config.iterations
    ck = Checkpointer(out / "checkpoints", keep=config.keep_checkpoints)

    # Every computed seed (whole blocks, docs/training.md), through the block program.
    rs = progs["init"](pl.put_keys(seed_keys(config, layout.indices())))
    done = 0
    episodes_done = 0
    if resume:
        try:
            rs = ck.restore(rs, keep_sharding=pl.distributed)
        except CheckpointError:
            ck.close()
            raise
        episodes_done = int(pl.to_host(rs.episodes)[0])
        done = episodes_done // E
    # An evaluation at the checkpoint itself stays only if an uninterrupted run (chunks of K
    # from the start) would have made it too, not just as a shorter run's final one.
    keep_last = done % K == 0 and _scheduled_eval((done - K) * E, done * E, config.eval_every)

    def keep_metrics(r):
        return int(r["episode"]) <= episodes_done

    def keep_evals(r):
        return int(r["episode"]) < episodes_done or (int(r["episode"]) == episodes_done
                                                     and keep_last)

    if resume and writer:
        changed = provenance_differences(record.get("provenance") or {}, provenance())
        if changed:
            # Not refused: the run goes on, but its numbers may part from an uninterrupted run.
            log(f"warning: '{out}' was started with another setup ({'; '.join(changed)}); the "
                "resumed numbers may differ in the last bits from an uninterrupted run there")
        (out / "config.json").write_text(json.dumps(record, indent=1))
        metrics_log.truncate(out / "metrics.csv", keep_metrics)
        metrics_log.truncate(out / "eval.csv", keep_evals)
        log(f"resuming '{out}' at episode {episodes_done} of {total * E}")
    pl.sync("apaa_jax:restored")
    # The result's columns: what the logs held before this segment (read with the filters
    # the writer truncates with, so every process agrees), then this segment's rows.
    before = {name: metrics_log.read_csv(out / name, keep)
              if resume and (out / name).exists() else {}
              for name, keep in (("metrics.csv", keep_metrics), ("eval.csv", keep_evals))}
    train_log = metrics_log.Columns(metrics_log.TRAIN_COLUMNS, before["metrics.csv"])
    eval_log = metrics_log.Columns(metrics_log.EVAL_COLUMNS, before["eval.csv"])
    board = None
    if writer and config.log == "tensorboard":
        from apaa_jax.training.tensorboard import EventLog

        fresh = not (out / "tensorboard").exists()
        # A resume hides what an interrupted segment logged from the checkpoint's episode on
        # (TensorBoard's purge), then writes again the rows the logs keep from there: all of
        # them if the event files are new (logging turned on at this resume).
        board = EventLog(out / "tensorboard", S, purge_step=episodes_done if resume else None)
        if resume:
            first = 0 if fresh else episodes_done
            for kind, name in (("train", "metrics.csv"), ("eval", "eval.csv")):
                cols = before[name]
                sel = cols["episode"] >= first if cols else None
                board.add_columns(kind, {c: v[sel] for c, v in cols.items()})

    chunk_fns = progs["chunks"]  # compiled, by chunk length
    eval_fn = progs["eval"]
    last_eval = None
    if _agreed(pl, interrupt.requested()):  # Ctrl-C before the first chunk
        if ck.latest_step() is None:
            ck.save(done, rs)
        ck.close()
        interrupt.stop_here(done * E, total * E)
    explores = config.algo != "ppo"  # PPO samples its policy: no epsilon to show
    t_start = time.perf_counter()
    compile_s = 0.0

    def compile_chunk(k: int) -> None:
        """Compile the ``k``-iteration chunk, saying so before and how long it took after
        (it can take a while, with nothing else on screen); only host time is measured."""
        nonlocal compile_s
        log(f"compiling the training program ({k}-iteration chunks, "
            f"{S} seed{'' if S == 1 else 's'}) ...")
        t_c = time.perf_counter()
        chunk_fn(progs, config, k, rs, pl)
        took = time.perf_counter() - t_c
        compile_s += took
        log(f"compiled the training program in {took:.1f} s")

    # The first chunk compiles before the bar is drawn, so its lines come first.
    if done < total and min(K, total - done) not in chunk_fns:
        compile_chunk(min(K, total - done))
    bar = Bar(total * E, initial=done * E, unit="ep", enabled=progress,
              desc=f"{config.algo} x{S} seed{'' if S == 1 else 's'}")
    # Wall and compile time of earlier segments of this run (before an interruption).
    timing_path = out / "timing.json"
    before = json.loads(timing_path.read_text()) if resume and timing_path.exists() else {}
    prev_wall, prev_compile = before.get("wall_s", 0.0), before.get("compile_s", 0.0)
    # (episode, wall s, compile s) at the end of every chunk, cumulative over segments: what
    # Table 9's convergence time is read from. Rows past the checkpoint were not kept.
    timeline = [row for row in before.get("timeline", []) if row[0] <= done * E]
    stopped = None
    while done < total:
        k = min(K, total - done)
        t0 = time.perf_counter()
        if k not in chunk_fns:  # a shorter last chunk
            compile_chunk(k)
            t0 = time.perf_counter()
        rs, outs = chunk_fns[k](rs)
        outs = layout.select(pl.to_host(outs))
        dt = time.perf_counter() - t0
        rows = metrics_log.format_rows(
            metrics_log.training_rows(outs["metrics"], outs["epsilon"], done * E))
        train_log.add(rows)
        if writer:
            metrics_log.write_rows(out / "metrics.csv", metrics_log.TRAIN_COLUMNS, rows)
            if board is not None:
                board.add("train", metrics_log.TRAIN_COLUMNS, rows)
        prev_ep = done * E
        done += k
        ep = done * E
        if _scheduled_eval(prev_ep, ep, config.eval_every):
            ev = layout.select(pl.to_host(eval_fn(rs.agent)))
            last_eval = ep
            _log_eval(ev, ep, eval_log, out if writer else None, board)
        ck.save(done, rs)
        if board is not None:
            board.flush()
        timeline.append([done * E, prev_wall + time.perf_counter() - t_start,
                         prev_compile + compile_s])
        if writer:
            timing_path.write_text(json.dumps({
                "wall_s": timeline[-1][1], "compile_s": timeline[-1][2], "episodes": done * E,
                "timeline": timeline}))
        tcr = float(np.mean(np.asarray(outs["metrics"].tcr)))
        eps = float(np.mean(np.asarray(outs["epsilon"])[:, -1])) if explores else None
        bar.advance(k * E, train_fields(tcr, k * E * S / max(dt, 1e-9), eps))
        interrupt.note(done * E, total * E)
        if (max_wall_s is not None and done < total
                and _agreed(pl, time.perf_counter() - t_start > max_wall_s)):
            stopped = "time limit"
            log(f"stopping at episode {done * E} of {total * E}: past the time limit of "
                f"{max_wall_s:.0f} s (--resume continues)")
            break
        if done < total and _agreed(pl, interrupt.requested()):
            bar.close()
            ck.close()
            if board is not None:
                board.close()
            interrupt.stop_here(done * E, total * E)  # after this chunk's checkpoint
    bar.close()
    ck.close()
    # Every run ends with an evaluation of its final state (also a resumed, finished one).
    if last_eval is None:
        logged = eval_log.arrays()
        last_eval = int(logged["episode"].max()) if len(logged) else None
    if last_eval != total * E and stopped is None:
        ev = layout.select(pl.to_host(eval_fn(rs.agent)))
        _log_eval(ev, total * E, eval_log, out if writer else None, board)
    if board is not None:
        board.close()
    wall = prev_wall + time.perf_counter() - t_start
    compile_s += prev_compile
    summary = {"episodes": done * E, "seeds": S, "wall_s": wall, "compile_s": compile_s,
               "episodes_per_s": (done * E * S) / max(wall - compile_s, 1e-9),
               "finished": stopped is None, "stopped": stopped,
               "timeline": timeline_columns(timeline)}
    if writer:
        (out / "summary.json").write_text(json.dumps(summary, indent=1))
    # A distributed run's state is spread over the processes: every process gathers it
    # (a collective), so the result holds every seed wherever it is read.
    state = layout.select(pl.to_host(rs) if pl.distributed else rs)
    pl.sync("apaa_jax:finished")
    return RunResult(config=config, env_params=env_params, state=state,
                     metrics=train_log.arrays(), evaluations=eval_log.arrays(),
                     summary=summary, train=train, out_dir=out, meta=dict(meta or {}))


def _log_eval(ev, episode: int, eval_log, out: Path | None, board) -> None:
    """One evaluation's rows: into the result, and (the writer) into ``eval.csv`` and the
    event files."""
    rows = metrics_log.format_rows(metrics_log.eval_rows(ev.metrics, episode))
    eval_log.add(rows)
    if out is not None:
        metrics_log.write_rows(out / "eval.csv", metrics_log.EVAL_COLUMNS, rows)
    if board is not None:
        board.add("eval", metrics_log.EVAL_COLUMNS, rows)
