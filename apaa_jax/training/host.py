"""The one host loop of every trainer: ``run(program, out_dir, ...)``.

A trainer is a :class:`Program`: pure, jittable pieces (``init(key)``, a list of phases,
``chunk(state, k, phase)`` as one ``lax.scan``, ``evaluate``) plus the host-side description
of what it logs. :func:`run` owns everything else, once for all trainers:

- the run directory (:func:`~apaa_jax.training.rundir.prepare`), which always records the
  trainer, the config, the scenario, the seed layout and the provenance;
- the seed blocks (:mod:`~apaa_jax.training.seed_blocks`) and the placement, so seed ``s``
  is the same run alone or in any sweep, for every trainer;
- the program cache, the compile messages, progress, checkpoints and resume;
- Ctrl-C (the chunk in flight finishes and is checkpointed), a wall-clock limit;
- ``timing.json``, ``summary.json``, TensorBoard event files;
- the :class:`~apaa_jax.training.result.RunResult` it returns.

Position is counted in iterations; a program says how many of its ``unit`` (episodes for the
paper trainer, iterations for the generalist) one iteration is, for progress and messages.
Each chunk is one call per seed block of a compiled program, so no host round-trip happens
inside an iteration. With the progress bar on, a program whose outputs allow it
(:attr:`Program.split_calls`) runs each chunk as several shorter calls of one compiled program
(:func:`call_length`), so the bar moves within a chunk; the host's work (logs, evaluation,
checkpoint) still happens only at chunk ends, and the numbers are the same bit for bit
(``tests/test_training.py``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path

import jax
import numpy as np

from apaa_jax.progress import Bar
from apaa_jax.training import interrupt, metrics_log, rundir
from apaa_jax.training.checkpoint import Checkpointer, CheckpointError
from apaa_jax.training.make_train import seed_keys
from apaa_jax.training.placement import LocalPlacement
from apaa_jax.training.program_cache import PROGRAM_CACHE_SIZE, ProgramCache, params_key
from apaa_jax.training.provenance import provenance, provenance_differences
from apaa_jax.training.result import RunResult
from apaa_jax.training.seed_blocks import SeedLayout

_PROGRAMS = ProgramCache(PROGRAM_CACHE_SIZE)

PROGRESS_CALLS = 10
"""About how many compiled calls a chunk runs as while the progress bar is shown."""


def call_length(k: int, usual: int | None = None, calls: int = PROGRESS_CALLS) -> int:
    """Iterations per compiled call when a ``k``-iteration chunk runs as several calls, one
    program for all of them: the divisor ``d`` of ``k`` (``2 <= d < k``) whose ``k / d``
    calls come nearest ``calls`` by ratio (a tie: more calls), or ``k`` (one call) if ``k``
    has none. (Never 1: XLA removes a loop of one trip, a program of another shape.)

    ``usual``, the run's chunk length, keeps its call length for a shorter chunk it divides,
    e.g. a last chunk: no other program to compile. A 250-iteration chunk runs as 10 calls of
    25, one of 62 as 31 calls of 2, one of 7 as one call."""
    if usual is not None and usual != k:
        d = call_length(usual, None, calls)
        if d < usual and k % d == 0:
            return d
    divisors = [d for d in range(2, k) if k % d == 0]
    if not divisors:
        return k
    return min(divisors, key=lambda d: (abs(math.log(k / d / calls)), d))


def _concat_calls(parts: list):
    """The outputs of a chunk's calls as one chunk's: iterations stack on axis 1."""
    if len(parts) == 1:
        return parts[0]
    return jax.tree.map(lambda *xs: np.concatenate(xs, axis=1), *parts)


class Program:
    """What a trainer plugs into :func:`run`. Subclasses set the class attributes and
    implement the methods marked *trainer*; one instance serves one run (it may keep that
    run's host-side state), while its compiled pieces are shared through the cache."""

    trainer = ""
    """``config.json``'s ``"trainer"``: which program a run directory holds."""
    unit = "iteration"
    """What progress, interrupts and the timeline count (``episode`` or ``iteration``)."""
    logs: dict = {}
    """``{file name: columns}`` of the per-chunk logs (``seed`` among the columns)."""
    own_files: tuple = ()
    """Files a fresh run replaces (beside ``checkpoints/`` and ``tensorboard/``)."""
    resumable = frozenset()
    """Config fields a resume may change."""
    split_calls = False
    """Whether a chunk may run as several shorter calls while the progress bar is shown:
    every leaf of the chunk's outputs stacks its iterations on axis 1 (after the seeds), so
    the calls' outputs concatenate to the chunk's."""

    def __init__(self, config, env_params, placement=None, meta: dict | None = None):
        self.config, self.env_params = config, env_params
        self.placement = LocalPlacement() if placement is None else placement
        self.layout = SeedLayout.of(config, groups=self.placement.groups)
        self.meta = dict(meta or {})
        self._own_programs = None  # a distributed placement's programs, built once per run

    # ------------------------------------------------------------------ trainer
    def make(self):
        """*trainer*: the pure bundle (``init``, ``chunk``, ``evaluate``...) of the config."""
        raise NotImplementedError

    def phases(self) -> list[tuple[str, int]]:
        """*trainer*: ``[(phase, iterations), ...]`` in order."""
        raise NotImplementedError

    def chunk_length(self) -> int:
        """*trainer*: ``K``, iterations per compiled call (the last of a phase may be shorter)."""
        raise NotImplementedError

    def step_fn(self, train, phase: str, k: int):
        """*trainer*: one seed's ``state -> (state, outs)`` of ``k`` iterations of ``phase``."""
        raise NotImplementedError

    def extras(self, train) -> dict:
        """Host-side pieces built once with the programs (e.g. held-out scenario batches)."""
        return {}

    def eval_fn(self, train, progs: dict):
        """*trainer*: one seed's evaluation, a function of the state's ``eval_input``."""
        raise NotImplementedError

    def eval_input(self, state):
        """The part of the (seed-batched) state the evaluation reads."""
        return state

    def position(self, state) -> int:
        """*trainer*: iterations the (host, seed-batched) state has done."""
        raise NotImplementedError

    def per_iteration(self) -> int:
        """Units (:attr:`unit`) per iteration."""
        return 1

    def describe(self, phase: str) -> str:
        """How the compile messages name the program of ``phase``."""
        return "the training program"

    def bar_desc(self) -> str:
        return f"{self.trainer} {self.config.algo}"

    def keep(self, name: str, done: int):
        """*trainer*: on resume at iteration ``done``, ``keep(row) -> bool`` for log ``name``."""
        raise NotImplementedError

    def chunk_rows(self, ctx, state, outs, start: int, end: int, phase: str) -> dict:
        """*trainer*: ``{log name: rows}`` after the chunk from iteration ``start`` to ``end``
        (``outs`` host-side, cut to the asked-for seeds); may call ``ctx.evaluate(state)``."""
        raise NotImplementedError

    def bar_fields(self, outs, rows: dict, k: int, dt: float) -> dict:
        """The progress bar's fields after a chunk."""
        return {}

    def finish(self, ctx, state, stopped: str | None) -> tuple[dict, dict]:
        """``({log name: rows}, summary entries)`` once the loop ends (``stopped`` says why it
        ended early, else None); may write files beside the logs (``ctx.out``)."""
        return {}, {}

    def record(self) -> dict:
        """What ``config.json`` holds besides the meta."""
        from apaa_jax.env.scenario_io import params_to_dict

        return {"trainer": self.trainer, "config": self.config.to_dict(),
                "scenario": params_to_dict(self.env_params), "layout": self.layout.to_dict(),
                "provenance": provenance()}

    # ------------------------------------------------------------------ shared
    def programs(self) -> dict:
        """The bundle and its block programs (``init``, ``eval``, compiled ``chunks`` by
        ``(phase, k)``), built once per process for a config, scenario and placement kind
        (a distributed placement builds its own for each run: its programs hold it)."""
        c, pl = self.config, self.placement

        def build():
            train = self.make()
            progs = {"train": train, "chunks": {}, **self.extras(train)}
            progs["init"] = pl.vmap_jit(train.init, c.seed_block, c.seed_threads)
            progs["eval"] = pl.vmap_jit(self.eval_fn(train, progs), c.seed_block,
                                        c.seed_threads)
            return progs

        if getattr(pl, "distributed", False):
            if self._own_programs is None:
                self._own_programs = build()
            return self._own_programs
        # Which seeds, how many, and what is kept or logged on the host do not enter a block's
        # program: a sweep's runs, and a seed re-run alone, share one entry.
        same = dataclasses.replace(c, num_seeds=1, seed_offset=0, keep_checkpoints=1, log="none",
                                   checkpoint_interval_s=0.0)
        return _PROGRAMS.get((self.trainer, same, params_key(self.env_params),
                              type(pl).__name__), build)

    def compiled_chunk(self, phase: str, k: int, state):
        """The compiled ``k``-iteration chunk of ``phase`` (compiled for ``state``'s shapes on
        first use, then kept)."""
        progs = self.programs()
        fns = progs["chunks"]
        if (phase, k) not in fns:
            fn = self.step_fn(progs["train"], phase, k)
            # The state is donated: the loop, and a replay of a run (workflows.snapshot),
            # only pass on the state a call returns, so the program updates it in place
            # instead of copying it (34 MB for the main job) into new buffers at every call.
            fns[(phase, k)] = self.placement.vmap_jit(fn, self.config.seed_block,
                                                      self.config.seed_threads, donate=True
                                                      ).lower(state).compile()
        return fns[(phase, k)]

    def compiled_eval(self, state):
        """The compiled evaluation of the (seed-batched) ``state``'s :meth:`eval_input`
        (compiled on first use, then kept with the programs): the host loop compiles it with
        the first chunk, so the first evaluation does not stall the run unannounced."""
        progs = self.programs()
        if "eval_compiled" not in progs:
            progs["eval_compiled"] = progs["eval"].lower(self.eval_input(state)).compile()
        return progs["eval_compiled"]

    def initial_state(self):
        """Every computed seed's initial state (whole blocks, on the placement)."""
        keys = self.placement.put_keys(seed_keys(self.config, self.layout.indices()))
        return self.programs()["init"](keys)

    def schedule(self, done: int) -> list[tuple[str, int]]:
        """``[(phase, k), ...]`` from iteration ``done`` on: each phase cut into chunks of
        :meth:`chunk_length` counted from ``done`` (or the phase's start), the last shorter."""
        K, out, start = self.chunk_length(), [], 0
        for phase, n in self.phases():
            at = max(done, start)
            while at < start + n:
                out.append((phase, min(K, start + n - at)))
                at += out[-1][1]
            start += n
        return out

    def total(self) -> int:
        return sum(n for _, n in self.phases())


class Context:
    """What a program's host hooks may use during :func:`run`."""

    def __init__(self, program: Program, out: Path, writer: bool, columns: dict):
        self.program, self.out, self.writer = program, out, writer
        self._columns = columns

    def logged(self, name: str) -> dict:
        """Log ``name``'s columns so far (earlier segments included), as arrays."""
        return self._columns[name].arrays()

    def evaluate(self, state):
        """The compiled evaluation of the (seed-batched) ``state``, host-side, cut to the
        asked-for seeds."""
        p = self.program
        ev = p.compiled_eval(state)(p.eval_input(state))
        return p.layout.select(p.placement.to_host(ev))


def timeline_columns(rows, unit: str = "episode") -> dict:
    """``summary.json``'s ``timeline`` from ``timing.json``'s rows ``[position, wall s,
    compile s]``: the position (in ``unit``) and the wall clock at every chunk end, and the
    cumulative compile seconds only at the first chunk and where they changed (a new chunk
    length, a resumed segment that compiled), as ``compile_s_at = [[position, s], ...]``."""
    changes = [[r[0], r[2]] for k, r in enumerate(rows) if k == 0 or r[2] != rows[k - 1][2]]
    return {unit: [r[0] for r in rows], "wall_s": [r[1] for r in rows], "compile_s_at": changes}


def _agreed(pl, flag: bool) -> bool:
    """``flag`` on any process: every process of a distributed run stops at the same chunk."""
    agree = getattr(pl, "any_process", None)
    return bool(agree(flag)) if agree is not None else bool(flag)


def run(program: Program, out_dir, *, resume: bool = False, overwrite: bool = False,
        progress: bool = True, log=print, max_wall_s: float | None = None) -> RunResult:
    """Train ``program`` into ``out_dir`` and return its
    :class:`~apaa_jax.training.result.RunResult`.

    ``resume`` continues from the newest checkpoint (the config, scenario and seed layout must
    match the stored ones, but for the program's resumable fields) and reproduces an
    uninterrupted run exactly. SIGINT lets the chunk in flight finish, saves its checkpoint
    and raises :class:`~apaa_jax.training.interrupt.Interrupted`. ``max_wall_s`` stops after
    the first chunk that ends past that much wall time of this segment (compile included):
    the checkpoint and logs stand, nothing final is added, and the summary says
    ``"finished": false, "stopped": "time limit"``; ``resume`` continues exactly.
    ``config.log = "tensorboard"`` also writes the logs as TensorBoard event files.
    """
    with interrupt.deferred():
        return _run(program, Path(out_dir), resume, overwrite, progress, log, max_wall_s)


def _run(p: Program, out: Path, resume, overwrite, progress, log, max_wall_s) -> RunResult:
    pl, layout, config = p.placement, p.layout, p.config
    writer = pl.is_writer
    if not writer:
        progress, log = False, (lambda *_: None)
    if config.log == "tensorboard" and writer:
        from apaa_jax.training.tensorboard import check_available

        check_available()  # before anything is written
    record = p.record()
    if p.meta:
        record["meta"] = p.meta
    record = rundir.prepare(out, record, resume=resume, overwrite=overwrite,
                            resumable=p.resumable, own_files=(*p.own_files, "timing.json"),
                            placement=pl)
    pl.sync("apaa_jax:prepared")
    progs = p.programs()
    scale, unit, total = p.per_iteration(), p.unit, p.total()
    ck = Checkpointer(out / "checkpoints", keep=config.keep_checkpoints)
    state = p.initial_state()
    done = 0
    if resume:
        try:
            state = ck.restore(state, keep_sharding=pl.distributed)
        except CheckpointError:
            ck.close()
            raise
        done = p.position(pl.to_host(state))
    keeps = {name: p.keep(name, done) for name in p.logs}
    if resume and writer:
        changed = provenance_differences(record.get("provenance") or {}, provenance())
        if changed:
            # Not refused: the run goes on, but its numbers may part from an uninterrupted run.
            log(f"warning: '{out}' was started with another setup ({'; '.join(changed)}); the "
                "resumed numbers may differ in the last bits from an uninterrupted run there")
        (out / "config.json").write_text(json.dumps(record, indent=1))
        for name, keep in keeps.items():
            metrics_log.truncate(out / name, keep)
        log(f"resuming '{out}' at {unit} {done * scale} of {total * scale}")
    pl.sync("apaa_jax:restored")
    # The result's columns: what the logs held before this segment (read with the filters
    # the writer truncates with, so every process agrees), then this segment's rows.
    before = {name: metrics_log.read_csv(out / name, keeps[name])
              if resume and (out / name).exists() else {} for name in p.logs}
    columns = {name: metrics_log.Columns(cols, before[name]) for name, cols in p.logs.items()}
    board = None
    if writer and config.log == "tensorboard":
        from apaa_jax.training.tensorboard import EventLog

        fresh = not (out / "tensorboard").exists()
        # A resume hides what an interrupted segment logged past the checkpoint (TensorBoard's
        # purge), then writes again the rows the logs keep from there: all of them if the
        # event files are new (logging turned on at this resume).
        board = EventLog(out / "tensorboard", config.num_seeds,
                         purge_step=done * scale if resume else None)
        if resume:
            for name, cols in before.items():
                step = _step_column(cols)
                sel = cols[step] >= (0 if fresh else done * scale) if cols else None
                board.add_columns(_kind(name), {c: v[sel] for c, v in cols.items()})
    ctx = Context(p, out, writer, columns)

    def write(rows_by_log: dict) -> None:
        for name, rows in rows_by_log.items():
            text = metrics_log.format_rows(rows)
            columns[name].add(text)
            if writer:
                metrics_log.write_rows(out / name, p.logs[name], text)
                if board is not None:
                    board.add(_kind(name), p.logs[name], text)

    def stop(at: int):
        if board is not None:
            board.close()
        ck.close()
        interrupt.stop_here(at * scale, total * scale, unit)

    if _agreed(pl, interrupt.requested()):  # Ctrl-C before the first chunk
        if ck.latest_step() is None:
            ck.save(done, state)
        stop(done)
    t_start = last_save = time.perf_counter()
    compile_s = 0.0
    seeds = config.num_seeds

    # With the bar on, a chunk runs as several calls of one shorter program (the same numbers,
    # bit for bit), so the bar moves within it; off, as one call (nothing to show between).
    # Only a run of one seed block (the main job, a seed alone): several blocks are cut apart
    # and joined again at every call, a copy of every seed's state each time.
    split = progress and p.split_calls and not pl.distributed and layout.blocks == 1
    usual = p.chunk_length()

    def calls_of(k: int) -> int:
        """Iterations per compiled call of a ``k``-iteration chunk."""
        return call_length(k, usual) if split else k

    bar = None

    def compile_chunk(phase: str, d: int, k: int) -> None:
        """Compile the ``d``-iteration program of a ``k``-iteration chunk (and, the first
        time, the evaluation, which would otherwise compile inside the first chunk's
        evaluation), saying so before and how long it took after (it can take a while, with
        nothing else on screen); only host time is measured, and it is left out of the
        bar's time left."""
        nonlocal compile_s
        calls = "" if d == k else f" in calls of {d}"
        log(f"compiling {p.describe(phase)} ({k}-iteration chunks{calls}, "
            f"{seeds} seed{'' if seeds == 1 else 's'}) ...")
        t_c = time.perf_counter()
        p.compiled_chunk(phase, d, state)
        p.compiled_eval(state)
        took = time.perf_counter() - t_c
        compile_s += took
        if bar is not None:
            bar.exclude(took)
        log(f"compiled {p.describe(phase)} in {took:.1f} s")

    def needs_compile(phase: str, d: int) -> bool:
        return (phase, d) not in progs["chunks"] or "eval_compiled" not in progs

    todo = p.schedule(done)
    # The first chunk compiles before the bar is drawn, so its lines come first.
    if todo and needs_compile(todo[0][0], calls_of(todo[0][1])):
        compile_chunk(todo[0][0], calls_of(todo[0][1]), todo[0][1])
    bar = Bar(total * scale, initial=done * scale, unit={"episode": "ep"}.get(unit, "it"),
              enabled=progress, desc=f"{p.bar_desc()} x{seeds} seed{'' if seeds == 1 else 's'}")
    timing_path = out / "timing.json"
    earlier = json.loads(timing_path.read_text()) if resume and timing_path.exists() else {}
    prev_wall, prev_compile = earlier.get("wall_s", 0.0), earlier.get("compile_s", 0.0)
    # (position, wall s, compile s) at every chunk end, cumulative over segments; rows past
    # the checkpoint were not kept.
    timeline = [row for row in earlier.get("timeline", []) if row[0] <= done * scale]
    stopped = None
    for index, (phase, k) in enumerate(todo):
        d = calls_of(k)
        if needs_compile(phase, d):  # the next phase, or a shorter last chunk
            compile_chunk(phase, d, k)
        fn = p.compiled_chunk(phase, d, state)
        t0 = t_call = time.perf_counter()
        n_calls, parts = k // d, []
        pending = fn(state)
        for i in range(n_calls):
            state, piece = pending
            if i + 1 < n_calls:
                # The next call is queued (JAX dispatches asynchronously) before this one's
                # outputs are waited for: no idle gap between the calls.
                pending = fn(state)
            parts.append(layout.select(pl.to_host(piece)))
            if i + 1 < n_calls:  # the last call's step waits for the chunk's rows
                now = time.perf_counter()
                bar.advance(d * scale, p.bar_fields(parts[-1], {}, d, now - t_call))
                t_call = now
        outs = _concat_calls(parts)
        dt = time.perf_counter() - t0
        rows = p.chunk_rows(ctx, state, outs, done, done + k, phase)
        write(rows)
        done += k
        last = index + 1 == len(todo)
        past_limit = (max_wall_s is not None and not last
                      and _agreed(pl, time.perf_counter() - t_start > max_wall_s))
        interrupted = not last and _agreed(pl, interrupt.requested())
        # A checkpoint at most every checkpoint_interval_s of wall time, and always where the
        # run ends or stops: at 32 seeds a save writes the replay pools, about 1 GB, which
        # cost a sweep worker a seventh of its time when it came after every chunk.
        due = (last or past_limit or interrupted or config.checkpoint_interval_s <= 0
               or _agreed(pl, time.perf_counter() - last_save >= config.checkpoint_interval_s))
        if due:
            ck.save(done, state)
            last_save = time.perf_counter()
        if board is not None:
            board.flush()
        timeline.append([done * scale, prev_wall + time.perf_counter() - t_start,
                         prev_compile + compile_s])
        if writer:
            timing_path.write_text(json.dumps({
                "wall_s": timeline[-1][1], "compile_s": timeline[-1][2], f"{unit}s": done * scale,
                "timeline": timeline}))
        bar.advance(d * scale, p.bar_fields(outs, rows, k, dt))
        interrupt.note(done * scale, total * scale, unit)
        if past_limit:
            stopped = "time limit"
            log(f"stopping at {unit} {done * scale} of {total * scale}: past the time limit of "
                f"{max_wall_s:.0f} s (--resume continues)")
            break
        if interrupted:
            bar.close()
            stop(done)  # after this chunk's checkpoint
    bar.close()
    ck.close()
    final_rows, extra = p.finish(ctx, state, stopped)
    write(final_rows)
    if board is not None:
        board.close()
    wall = prev_wall + time.perf_counter() - t_start
    compile_s += prev_compile
    summary = {f"{unit}s": done * scale, "iterations": done, "seeds": seeds, "wall_s": wall,
               "compile_s": compile_s,
               f"{unit}s_per_s": done * scale * seeds / max(wall - compile_s, 1e-9),
               "finished": stopped is None, "stopped": stopped,
               **extra, "timeline": timeline_columns(timeline, unit)}
    if writer:
        (out / "summary.json").write_text(json.dumps(summary, indent=1))
    # A distributed run's state is spread over the processes: every process gathers it
    # (a collective), so the result holds every seed wherever it is read.
    final_state = layout.select(pl.to_host(state) if pl.distributed else state)
    pl.sync("apaa_jax:finished")
    logs = {name: c.arrays() for name, c in columns.items()}
    names = list(p.logs)
    return RunResult(config=config, env_params=p.env_params, state=final_state,
                     metrics=logs[names[0]], evaluations=logs[names[1]] if len(names) > 1 else {},
                     summary=summary, train=progs["train"], out_dir=out, meta=p.meta,
                     trainer=p.trainer)


def _kind(name: str) -> str:
    """The TensorBoard tag prefix of a log file."""
    return {"metrics.csv": "train", "eval.csv": "eval"}.get(name, Path(name).stem)


def _step_column(cols: dict) -> str:
    return "episode" if "episode" in cols else "iteration"
