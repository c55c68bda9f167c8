"""``apaa_jax.workflows.sweep`` in-process: each function of the seed sweep with fakes in
place of its worker processes, clocks, checkpoints and reports (tests/test_sweep.py runs the
real worker processes, where mutation testing cannot see the code).

What is checked: how a process is started and pinned (:func:`start_pinned`, :func:`launch`),
how progress is polled and a Ctrl-C forwarded once (:func:`wait_all`), how seeds are split
(:func:`split_seeds`) and logs merged (:func:`merge_csv`), the stop at the fewest
checkpointed episodes (:func:`stop_if_interrupted`, :func:`run_processes`), the sweep record
and its resume checks (:func:`write_record`, :func:`check_resume`), and what the merge hands
on (:func:`merge_checkpoints`, :func:`merged_result`, :func:`merge_workers`) and what one
``jax.distributed`` member writes (:func:`train_member`).
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import signal
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apaa_jax.training import interrupt
from apaa_jax.training.numerics import SINGLE_THREAD_FLAGS
from apaa_jax.workflows import sweep

# ------------------------------------------------------------------ fakes


class Clock:
    """``time`` for the sweep module: ``perf_counter`` reads ``now``; ``sleep`` records its
    argument, moves ``now`` on by ``step`` seconds and runs ``on_sleep(tick)``."""

    def __init__(self, now=100.0, step=2.0, on_sleep=None):
        self.now, self.step, self.on_sleep = now, step, on_sleep
        self.ticks, self.sleeps = 0, []

    def perf_counter(self):
        return self.now

    def sleep(self, s):
        self.sleeps.append(s)
        self.now += self.step
        self.ticks += 1
        if self.on_sleep is not None:
            self.on_sleep(self.ticks)


class Proc:
    """A process that has exited with ``code`` once ``clock.ticks >= done_at``."""

    def __init__(self, clock, done_at, code):
        self.clock, self.done_at, self.code = clock, done_at, code
        self.returncode, self.signals = None, []

    def poll(self):
        if self.clock.ticks >= self.done_at:
            self.returncode = self.code
        return self.returncode

    def send_signal(self, sig):
        self.signals.append(sig)


class RecordingBar:
    made = []

    def __init__(self, total, **kwargs):
        self.args = (total, kwargs)
        self.advances, self.closed = [], 0
        RecordingBar.made.append(self)

    def advance(self, n, fields=None):
        self.advances.append((n, fields))

    def close(self):
        self.closed += 1


@pytest.fixture
def bar(monkeypatch):
    RecordingBar.made = []
    monkeypatch.setattr(sweep, "Bar", RecordingBar)
    return RecordingBar.made


@pytest.fixture
def no_interrupt(monkeypatch):
    monkeypatch.setitem(interrupt._STATE, "requested", False)
    monkeypatch.setitem(interrupt._STATE, "last", None)


def timing(path: Path, **fields):
    path.mkdir(parents=True, exist_ok=True)
    (path / "timing.json").write_text(json.dumps(fields))


# ------------------------------------------------------------------ start_pinned


class FakePopen:
    made = []

    def __init__(self, cmd, **kwargs):
        self.cmd, self.kwargs, self.pid = cmd, kwargs, 4242
        FakePopen.made.append(self)


@pytest.fixture
def popen(monkeypatch):
    FakePopen.made = []
    pinned = []
    monkeypatch.setattr(subprocess, "Popen", FakePopen)
    monkeypatch.setattr(os, "sched_setaffinity", lambda pid, core: pinned.append((pid, core)),
                        raising=False)
    return pinned


def test_start_pinned_starts_in_its_own_session_with_stderr_into_the_log(popen):
    env, log = {"A": "1"}, object()
    proc = sweep.start_pinned(["prog", "x"], env, log, {3})
    assert proc is FakePopen.made[0]
    assert proc.cmd == ["prog", "x"]
    assert proc.kwargs == {"env": env, "stdout": log, "stderr": subprocess.STDOUT,
                           "start_new_session": True}
    assert popen == [(4242, {3})]


@pytest.mark.parametrize("core", [None, set()])
def test_start_pinned_without_a_core_pins_nothing(popen, core):
    proc = sweep.start_pinned(["prog"], {}, None, core)
    assert proc is FakePopen.made[0] and popen == []


def test_start_pinned_of_a_process_that_already_exited_still_returns_it(popen, monkeypatch):
    def gone(pid, core):
        raise ProcessLookupError(pid)  # an OSError

    monkeypatch.setattr(os, "sched_setaffinity", gone, raising=False)
    assert sweep.start_pinned(["prog"], {}, None, {0}) is FakePopen.made[0]


@pytest.mark.skipif(not hasattr(os, "sched_getaffinity"), reason="no CPU affinity here")
def test_start_pinned_real_process_is_pinned_in_its_own_session(tmp_path):
    core = max(os.sched_getaffinity(0))
    code = ("import os, sys, time; time.sleep(0.3); "
            "print('sid', os.getsid(0) == os.getpid(), flush=True); "
            "print('cores', sorted(os.sched_getaffinity(0)), file=sys.stderr, flush=True)")
    with (tmp_path / "w.log").open("w") as log:
        proc = sweep.start_pinned([sys.executable, "-c", code], dict(os.environ), log, {core})
        assert proc.wait(timeout=30) == 0
    assert (tmp_path / "w.log").read_text().split("\n") == ["sid True", f"cores [{core}]", ""]


# ------------------------------------------------------------------ episodes_done


def test_episodes_done_reads_episodes_then_iterations_then_nothing(tmp_path):
    timing(tmp_path / "a", episodes=7, iterations=3)
    timing(tmp_path / "b", iterations=3)
    timing(tmp_path / "c", compile_s=1.0)
    timing(tmp_path / "d", episodes="12")
    assert sweep.episodes_done(tmp_path / "a") == 7
    assert sweep.episodes_done(tmp_path / "b") == 3
    assert sweep.episodes_done(tmp_path / "c") == 0
    assert sweep.episodes_done(tmp_path / "d") == 12
    assert isinstance(sweep.episodes_done(tmp_path / "d"), int)


def test_episodes_done_of_a_missing_or_broken_timing_is_zero(tmp_path):
    assert sweep.episodes_done(tmp_path / "nowhere") == 0
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "timing.json").write_text("{not json")
    assert sweep.episodes_done(tmp_path / "bad") == 0
    (tmp_path / "dir" / "timing.json").mkdir(parents=True)  # reading it is an OSError
    assert sweep.episodes_done(tmp_path / "dir") == 0


# ------------------------------------------------------------------ wait_all


def test_wait_all_shows_seed_episodes_until_every_process_exited(tmp_path, monkeypatch, bar,
                                                                 no_interrupt):
    d0, d1 = tmp_path / "w0", tmp_path / "w1"

    def progress(tick):
        if tick == 1:
            timing(d0, episodes=3)
        if tick == 3:
            timing(d1, episodes=4)

    clock = Clock(now=100.0, step=2.0, on_sleep=progress)
    monkeypatch.setattr(sweep, "time", clock)
    procs = [Proc(clock, 2, 0), Proc(clock, 3, 5)]
    codes = sweep.wait_all(procs, [(d0, 2), (d1, 1)], 50, False, "desc", unit="it")
    assert codes == [0, 5]
    # tick 0: nothing logged; tick 1 (2 s): 3 episodes x 2 seeds = 6, 3/s; tick 2: no change;
    # tick 3 (6 s): 6 + 4 x 1 = 10, 10/6 = 1.67/s shown as 2; both exited at tick 3.
    (b,) = bar
    assert b.args == (50, {"unit": "it", "desc": "desc", "enabled": False})
    assert b.advances == [(6, {"it/s": "3"}), (4, {"it/s": "2"})]
    assert b.closed == 1
    assert clock.sleeps == [0.25, 0.25, 0.25]
    assert procs[0].signals == procs[1].signals == []


def test_wait_all_rate_at_no_elapsed_time_divides_by_a_nanosecond(tmp_path, monkeypatch, bar,
                                                                  no_interrupt):
    timing(tmp_path / "w", episodes=6)
    clock = Clock()
    monkeypatch.setattr(sweep, "time", clock)
    assert sweep.wait_all([Proc(clock, 0, 0)], [(tmp_path / "w", 1)], 6, True, "d") == [0]
    (b,) = bar
    assert b.args == (6, {"unit": "ep", "desc": "d", "enabled": True})
    assert b.advances == [(6, {"ep/s": "6000000000"})]  # 6 / 1e-9
    assert clock.sleeps == [] and b.closed == 1


def test_wait_all_forwards_one_sigint_to_each_live_process(tmp_path, monkeypatch, bar,
                                                           no_interrupt):
    clock = Clock()
    monkeypatch.setattr(sweep, "time", clock)
    interrupt.request()
    live, dead = Proc(clock, 3, 130), Proc(clock, 0, 0)
    assert sweep.wait_all([live, dead], [(tmp_path / "none", 1)], 4, False, "d") == [130, 0]
    assert live.signals == [signal.SIGINT]  # once, though it ran on for three more polls
    assert dead.signals == []
    assert clock.sleeps == [0.25] * 3
    assert bar[0].advances == []


# ------------------------------------------------------------------ split_seeds


def test_split_seeds_by_hand():
    assert sweep.split_seeds(7, 3) == [(0, 3), (3, 2), (5, 2)]
    assert [type(x) for x in sweep.split_seeds(9, 2, block=2)[1]] == [int, int]
    assert sweep.split_seeds(1, 1) == [(0, 1)]
    # 9 seeds in blocks of 2: 5 blocks; 2 workers get 3 and 2 blocks, the last one partial.
    assert sweep.split_seeds(9, 2, block=2) == [(0, 6), (6, 3)]
    assert sweep.split_seeds(9, 2, 2) == [(0, 6), (6, 3)]
    # one block of 5 for 3 workers: the others get none
    assert sweep.split_seeds(5, 3, block=8) == [(0, 5)]
    assert sweep.split_seeds(4, 4, block=1) == [(0, 1), (1, 1), (2, 1), (3, 1)]


@settings(max_examples=150, deadline=None)
@given(st.integers(1, 60), st.integers(1, 12), st.integers(1, 9))
def test_split_seeds_tiles_the_seeds_on_block_boundaries(num_seeds, workers, block):
    shares = sweep.split_seeds(num_seeds, workers, block)
    blocks_total = (num_seeds + block - 1) // block
    assert len(shares) == min(workers, blocks_total)
    start = 0
    for offset, count in shares:
        assert offset == start and count > 0 and offset % block == 0
        start += count
    assert start == num_seeds
    assert all(type(x) is int for share in shares for x in share)  # they become CLI text
    nblocks = [(count + block - 1) // block for _, count in shares]
    assert max(nblocks) - min(nblocks) <= 1
    assert nblocks == sorted(nblocks, reverse=True)  # the extra blocks go to the first workers


# ------------------------------------------------------------------ merge_csv


def write_csv(path: Path, text: str):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(text.replace("\n", "\r\n").encode())


def test_merge_csv_shifts_seeds_and_sorts_numerically(tmp_path):
    write_csv(tmp_path / "a.csv", "seed,episode,tcr\n1,10,0.4\n0,10,0.2\n1,9,0.3\n0,9,0.1\n")
    write_csv(tmp_path / "b.csv", "seed,episode,tcr\n1,9,0.7\n0,10,0.6\n0,9,0.5\n")
    out = tmp_path / "m.csv"
    rows = sweep.merge_csv([(tmp_path / "a.csv", 0), (tmp_path / "gone.csv", 5),
                            (tmp_path / "b.csv", 9)], out)
    # b's seeds 0, 1 are 9, 10: sorted as numbers (10 after 9, episode 10 after 9)
    want = [("0", "9", "0.1"), ("0", "10", "0.2"), ("1", "9", "0.3"), ("1", "10", "0.4"),
            ("9", "9", "0.5"), ("9", "10", "0.6"), ("10", "9", "0.7")]
    assert rows == [{"seed": s, "episode": e, "tcr": t} for s, e, t in want]
    assert out.read_bytes().decode().split("\r\n") == [
        "seed,episode,tcr", *(",".join(r) for r in want), ""]


def test_merge_csv_of_iteration_logs_sorts_by_iteration(tmp_path):
    write_csv(tmp_path / "w0" / "curve.csv", "iteration,seed,loss\n10,0,1.5\n9,0,2.5\n")
    write_csv(tmp_path / "w1" / "curve.csv", "iteration,seed,loss\n2,0,3.5\n")
    rows = sweep.merge_csv([(tmp_path / "w0" / "curve.csv", 0),
                            (tmp_path / "w1" / "curve.csv", 1)], tmp_path / "curve.csv")
    assert rows == [{"iteration": "9", "seed": "0", "loss": "2.5"},
                    {"iteration": "10", "seed": "0", "loss": "1.5"},
                    {"iteration": "2", "seed": "1", "loss": "3.5"}]
    assert (tmp_path / "curve.csv").read_text().split("\n") == [
        "iteration,seed,loss", "9,0,2.5", "10,0,1.5", "2,1,3.5", ""]


def test_merge_csv_keeps_a_quoted_line_break_of_a_cell(tmp_path):
    write_csv(tmp_path / "a.csv", 'seed,episode,note\n0,1,"x\ny"\n')  # the cell is "x\r\ny"
    out = tmp_path / "m.csv"
    rows = sweep.merge_csv([(tmp_path / "a.csv", 2)], out)
    assert rows == [{"seed": "2", "episode": "1", "note": "x\r\ny"}]
    assert out.read_bytes() == b'seed,episode,note\r\n2,1,"x\r\ny"\r\n'


def test_merge_csv_of_no_existing_part_writes_nothing(tmp_path):
    out = tmp_path / "m.csv"
    assert sweep.merge_csv([(tmp_path / "a.csv", 0), (tmp_path / "b.csv", 3)], out) == []
    assert sweep.merge_csv([], out) == []
    assert not out.exists()


def test_merge_csv_of_a_header_only_part_writes_the_header(tmp_path):
    write_csv(tmp_path / "a.csv", "seed,episode\n")
    assert sweep.merge_csv([(tmp_path / "a.csv", 0)], tmp_path / "m.csv") == []
    assert (tmp_path / "m.csv").read_bytes() == b"seed,episode\r\n"


# ------------------------------------------------------------------ free_port


def test_free_port_is_an_unprivileged_port_one_can_bind():
    import socket

    port = sweep.free_port()
    assert isinstance(port, int) and 1024 <= port <= 65535
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("localhost", port))


# ------------------------------------------------------------------ stop_if_interrupted


def test_stop_if_interrupted_stops_at_the_fewest_checkpointed_episodes(tmp_path, no_interrupt):
    timing(tmp_path / "a", episodes=8)
    timing(tmp_path / "b", episodes=5)
    timing(tmp_path / "c", episodes=9)
    runs = [(tmp_path / "a", 2), (tmp_path / "b", 1), (tmp_path / "c", 3)]
    with pytest.raises(interrupt.Interrupted) as err:
        sweep.stop_if_interrupted([0, 130, 1], runs, 20, "3 workers")
    e = err.value
    assert (e.done, e.total, e.unit, e.where) == (5, 20, "episode", "3 workers")
    assert interrupt.last_safe_point() == (5, 20, "episode", "3 workers")


def test_stop_if_interrupted_without_a_sigint_exit_returns(tmp_path, no_interrupt):
    timing(tmp_path / "a", episodes=8)
    assert sweep.stop_if_interrupted([0, 1, 2, 131], [(tmp_path / "a", 1)], 20, "w") is None
    assert sweep.stop_if_interrupted([], [(tmp_path / "a", 1)], 20, "w") is None
    assert interrupt.last_safe_point() is None


# ------------------------------------------------------------------ launch


@pytest.fixture
def started(monkeypatch):
    calls = []

    def fake(cmd, env, log, core):
        calls.append(SimpleNamespace(cmd=cmd, env=env, log=log, core=core))
        return f"proc-{len(calls) - 1}"

    monkeypatch.setattr(sweep, "start_pinned", fake)
    return calls


def test_single_thread_flags_are_joined_by_spaces():
    assert sweep.SINGLE_THREAD == " ".join(SINGLE_THREAD_FLAGS)
    assert sweep.SINGLE_THREAD == ("--xla_cpu_multi_thread_eigen=false "
                                   "intra_op_parallelism_threads=1")


def affinity(cores):
    """``os.sched_getaffinity`` of this process only (pid 0)."""

    def read(pid):
        assert pid == 0 and type(pid) is int
        return set(cores)

    return read


class Stdout(io.StringIO):
    """``sys.stdout`` that records what was written before each flush."""

    def __init__(self):
        super().__init__()
        self.flushed = []

    def flush(self):
        self.flushed.append(self.getvalue())


def test_launch_pins_each_worker_to_its_own_core_round_robin(tmp_path, monkeypatch, started,
                                                             capsys):
    monkeypatch.setattr(os, "sched_getaffinity", affinity({7, 3}), raising=False)
    monkeypatch.setenv("XLA_FLAGS", "--xla_old=1")
    monkeypatch.setenv("APAA_PROBE", "seen")
    for name in ("a", "b"):
        (tmp_path / f"{name}.log").write_text("before\n")
    logs = [(tmp_path / "a.log", "a"), (str(tmp_path / "b.log"), "w"), (tmp_path / "c.log", "w")]
    procs, files = sweep.launch([["x"], ["y"], ["z"]], logs, ["w0", "w1", "w2"])
    try:
        assert procs == ["proc-0", "proc-1", "proc-2"]
        assert [c.cmd for c in started] == [["x"], ["y"], ["z"]]
        assert [c.core for c in started] == [{3}, {7}, {3}]  # sorted cores, then round again
        assert [c.log for c in started] == files
        assert [f.name for f in files] == [str(tmp_path / f"{n}.log") for n in "abc"]
        assert [f.mode for f in files] == ["a", "w", "w"]
        for c in started:
            assert c.env["XLA_FLAGS"] == "--xla_old=1 " + " ".join(SINGLE_THREAD_FLAGS)
            assert c.env["APAA_PROBE"] == "seen"
        assert os.environ["XLA_FLAGS"] == "--xla_old=1"
    finally:
        for f in files:
            f.close()
    assert (tmp_path / "a.log").read_text() == "before\n"  # appended to: kept
    assert (tmp_path / "b.log").read_text() == ""  # written: emptied
    assert capsys.readouterr().out.split("\n") == ["w0 on core 3", "w1 on core 7",
                                                   "w2 on core 3", ""]


def test_launch_without_xla_flags_sets_only_the_single_thread_ones(tmp_path, monkeypatch,
                                                                   started):
    monkeypatch.setattr(os, "sched_getaffinity", affinity({0}), raising=False)
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    _, files = sweep.launch([["x"], ["y"]], [(tmp_path / "a", "w"), (tmp_path / "b", "w")],
                            ["a", "b"])
    for f in files:
        f.close()
    assert [c.env["XLA_FLAGS"] for c in started] == [" ".join(SINGLE_THREAD_FLAGS)] * 2
    assert [c.core for c in started] == [{0}, {0}]


def test_launch_of_one_command_keeps_all_cores_and_threads(tmp_path, monkeypatch, started,
                                                           capsys):
    monkeypatch.setattr(os, "sched_getaffinity", affinity({1, 2}), raising=False)
    monkeypatch.setenv("XLA_FLAGS", "--xla_old=1")
    procs, files = sweep.launch([["x"]], [(tmp_path / "a.log", "w")], ["only"])
    files[0].close()
    assert procs == ["proc-0"]
    (c,) = started
    assert c.core is None and c.env["XLA_FLAGS"] == "--xla_old=1"
    assert capsys.readouterr().out == "only\n"


def test_launch_where_cores_cannot_be_read_pins_nothing(tmp_path, monkeypatch, started, capsys):
    monkeypatch.delattr(os, "sched_getaffinity", raising=False)
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    _, files = sweep.launch([["x"], ["y"]], [(tmp_path / "a", "w"), (tmp_path / "b", "w")],
                            ["a", "b"])
    for f in files:
        f.close()
    assert [c.core for c in started] == [None, None]
    assert [c.env["XLA_FLAGS"] for c in started] == [" ".join(SINGLE_THREAD_FLAGS)] * 2
    assert capsys.readouterr().out == "a\nb\n"


def test_launch_flushes_each_label_as_its_worker_starts(tmp_path, monkeypatch, started):
    monkeypatch.setattr(os, "sched_getaffinity", affinity({0, 1}), raising=False)
    out = Stdout()
    monkeypatch.setattr(sys, "stdout", out)
    _, files = sweep.launch([["x"], ["y"]], [(tmp_path / "a", "w"), (tmp_path / "b", "w")],
                            ["a", "b"])
    for f in files:
        f.close()
    assert out.flushed == ["a on core 0\n", "a on core 0\nb on core 1\n"]


# ------------------------------------------------------------------ run_processes


class Log:
    def __init__(self):
        self.closed = 0

    def close(self):
        self.closed += 1


def test_run_processes_waits_closes_the_logs_and_names_the_failed(tmp_path, monkeypatch,
                                                                  no_interrupt):
    clock = Clock(now=10.0)
    monkeypatch.setattr(sweep, "time", clock)
    logs = [Log(), Log(), Log()]
    seen = {}

    def launch(cmds, log_specs, labels):
        seen["launch"] = (cmds, log_specs, labels)
        return ["p0", "p1", "p2"], logs

    def wait_all(procs, runs, total, progress, desc, unit):
        seen["wait"] = (procs, runs, total, progress, desc, unit)
        clock.now = 17.5
        return [0, 3, -9]

    monkeypatch.setattr(sweep, "launch", launch)
    monkeypatch.setattr(sweep, "wait_all", wait_all)
    runs = [(tmp_path / "w0", 2)]
    failed, wall = sweep.run_processes(["c0", "c1", "c2"], ["l0", "l1", "l2"], ["a", "b", "c"],
                                       runs, 40, True, "desc", 20, "3 workers", unit="it")
    assert failed == [1, 2] and wall == 7.5  # 17.5 - 10.0
    assert seen["launch"] == (["c0", "c1", "c2"], ["l0", "l1", "l2"], ["a", "b", "c"])
    assert seen["wait"] == (["p0", "p1", "p2"], runs, 40, True, "desc", "it")
    assert [f.closed for f in logs] == [1, 1, 1]


def test_run_processes_unit_defaults_to_episodes(monkeypatch, no_interrupt):
    seen = {}
    monkeypatch.setattr(sweep, "time", Clock())
    monkeypatch.setattr(sweep, "launch", lambda c, lg, lb: ([], []))
    monkeypatch.setattr(sweep, "wait_all",
                        lambda *a: seen.setdefault("unit", a[-1]) and [0])
    assert sweep.run_processes([], [], [], [], 0, False, "d", 1, "w") == ([], 0.0)
    assert seen["unit"] == "ep"


def test_run_processes_stops_after_closing_the_logs_if_one_was_interrupted(tmp_path,
                                                                           monkeypatch,
                                                                           no_interrupt):
    timing(tmp_path / "w0", episodes=6)
    timing(tmp_path / "w1", episodes=4)
    logs = [Log(), Log()]
    monkeypatch.setattr(sweep, "time", Clock())
    monkeypatch.setattr(sweep, "launch", lambda c, lg, lb: (["p0", "p1"], logs))
    monkeypatch.setattr(sweep, "wait_all", lambda *a: [130, 0])
    runs = [(tmp_path / "w0", 1), (tmp_path / "w1", 1)]
    with pytest.raises(interrupt.Interrupted) as err:
        sweep.run_processes(["a", "b"], [], [], runs, 20, False, "d", 10, "2 workers")
    assert (err.value.done, err.value.total, err.value.where) == (4, 10, "2 workers")
    assert [f.closed for f in logs] == [1, 1]


# ------------------------------------------------------------------ write_record, check_resume


@pytest.fixture(scope="module")
def scenario():
    from apaa_jax.env import EnvParams, make_scenario

    sc = make_scenario(auv_pos=[[3, 3], [7, 7]], auv_speed=[1, 1], auv_power=[3, 3],
                       auv_energy=[600, 600], target_pos=[[3, 5], [7, 5]],
                       target_weight=[2, 2], target_emergency=[8, 8], eddy_center=[[5, 5]],
                       eddy_strength=[1.0])
    return EnvParams(scenario=sc, max_steps=20), EnvParams(scenario=sc, max_steps=21)


def config_of(*sets):
    from apaa_jax.training.config import TrainConfig

    return TrainConfig().with_overrides(list(sets))


def test_write_record_of_a_paper_sweep(tmp_path, scenario):
    from apaa_jax.env.scenario_io import params_to_dict
    from apaa_jax.training.config import TrainConfig

    config = config_of("num_seeds=5", "seed_block=2")
    sweep.write_record(tmp_path, config, scenario[0], "tiny.json", [(0, 4), (4, 1)])
    stored = json.loads((tmp_path / "config.json").read_text())
    assert sorted(stored) == ["config", "layout", "meta", "scenario", "trainer"]
    assert stored["trainer"] == "paper"
    assert TrainConfig.from_dict(stored["config"]) == config
    assert stored["scenario"] == json.loads(json.dumps(params_to_dict(scenario[0])))
    # 5 seeds from 0 in blocks of 2: 3 blocks, seeds [0, 6) computed
    assert stored["layout"] == {"seed_block": 2, "first_seed": 0, "seeds": 5,
                                "computed_seeds": [0, 6], "processes": 1}
    assert stored["meta"] == {"scenario": "tiny.json",
                              "sweep": {"runtime": "processes", "workers": 2,
                                        "blocks": [[0, 4], [4, 1]]}}


def test_write_record_of_a_generalist_sweep(tmp_path, scenario):
    config = config_of("network=attention", "num_seeds=2")
    sweep.write_record(tmp_path, config, scenario[0], "s", [(0, 1), (1, 1)])
    stored = json.loads((tmp_path / "config.json").read_text())
    assert stored["trainer"] == "generalist"
    assert stored["meta"]["sweep"]["blocks"] == [[0, 1], [1, 1]]


def test_check_resume_of_the_same_settings_returns_the_record(tmp_path, scenario):
    config = config_of("num_seeds=4")
    sweep.write_record(tmp_path, config, scenario[0], "s", [(0, 2), (2, 2)])
    stored = json.loads((tmp_path / "config.json").read_text())
    assert sweep.check_resume(tmp_path, config, scenario[0], 2, 2) == stored
    # the paper trainer's resumable fields may change: episodes extends the run
    longer = config_of("num_seeds=4", "episodes=9000", "keep_checkpoints=7")
    assert sweep.check_resume(tmp_path, longer, scenario[0], 2, 9) == stored


def test_check_resume_of_a_generalist_may_change_its_own_resumable_fields(tmp_path, scenario):
    config = config_of("network=attention", "num_seeds=2")
    sweep.write_record(tmp_path, config, scenario[0], "s", [(0, 1), (1, 1)])
    stored = json.loads((tmp_path / "config.json").read_text())
    more = config_of("network=attention", "num_seeds=2", "learn_iterations=7")
    assert more.generalist.learn_iterations == 7
    assert sweep.check_resume(tmp_path, more, scenario[0], 2, 2) == stored


def test_check_resume_lists_every_difference(tmp_path, scenario):
    from apaa_jax.training.resume import ResumeConflict

    sweep.write_record(tmp_path, config_of("num_seeds=4"), scenario[0], "s", [(0, 2), (2, 2)])
    with pytest.raises(ResumeConflict) as err:
        sweep.check_resume(tmp_path, config_of("num_seeds=4", "lr=0.002"), scenario[1], 3, 5)
    assert err.value.problems == ["config field 'lr' is 0.002 but the run used 0.001",
                                  "the scenario differs from the one the sweep used",
                                  "--workers 5 differs from the sweep's 2"]
    assert str(err.value).startswith(f"--resume: 3 setting(s) differ from the run in '{tmp_path}'")
    with pytest.raises(ResumeConflict) as err:
        sweep.check_resume(tmp_path, config_of("num_seeds=4"), scenario[0], 1, 1)
    assert err.value.problems == ["--workers 1 differs from the sweep's 2"]


def test_check_resume_refuses_a_folder_without_a_record(tmp_path, scenario):
    with pytest.raises(ValueError) as err:
        sweep.check_resume(tmp_path, config_of(), scenario[0], 1, 1)
    assert str(err.value) == (f"--resume: '{tmp_path}' holds no config.json, so there is no "
                              "sweep to resume")


@pytest.mark.parametrize("record", [{}, {"meta": {}}, {"meta": {"sweep": {}}},
                                    {"meta": {"sweep": {"runtime": "distributed"}}}])
def test_check_resume_refuses_what_is_no_processes_sweep(tmp_path, scenario, record):
    (tmp_path / "config.json").write_text(json.dumps(record))
    with pytest.raises(ValueError) as err:
        sweep.check_resume(tmp_path, config_of(), scenario[0], 1, 1)
    assert type(err.value) is ValueError
    assert str(err.value) == (f"--resume: '{tmp_path}' is not a 'processes' sweep (resume a "
                              "distributed one with --runtime distributed)")


# ------------------------------------------------------------------ merge_checkpoints


class FakeCheckpointer:
    made = []

    def __init__(self, directory, keep=3):
        self.directory, self.keep, self.saved, self.closed = directory, keep, [], 0
        FakeCheckpointer.made.append(self)

    def save(self, step, state):
        self.saved.append((step, state))

    def close(self):
        self.closed += 1


def test_merge_checkpoints_concatenates_the_workers_states_in_order(tmp_path, monkeypatch):
    import jax.numpy as jnp

    from apaa_jax.training import checkpoint, rundir, runs

    states = {tmp_path / "w0": {"a": np.array([[1, 2], [3, 4]]), "b": jnp.array([1.0, 2.0])},
              tmp_path / "w1": {"a": np.array([[5, 6]]), "b": jnp.array([3.0])}}
    restored = []

    def restore_state(run, stored, computed=False):
        restored.append((run, stored, computed))
        return "bundle", states[run]

    FakeCheckpointer.made = []
    monkeypatch.setattr(rundir, "read_record", lambda p: {"record of": p.name})
    monkeypatch.setattr(runs, "restore_state", restore_state)
    monkeypatch.setattr(checkpoint, "Checkpointer", FakeCheckpointer)
    program = SimpleNamespace(config=SimpleNamespace(keep_checkpoints=4), total=lambda: 12)
    merged = sweep.merge_checkpoints([tmp_path / "w0", tmp_path / "w1"], tmp_path, program)
    assert restored == [(tmp_path / "w0", {"record of": "w0"}, True),
                        (tmp_path / "w1", {"record of": "w1"}, True)]
    assert sorted(merged) == ["a", "b"]
    assert type(merged["a"]) is np.ndarray and type(merged["b"]) is np.ndarray
    np.testing.assert_array_equal(merged["a"], [[1, 2], [3, 4], [5, 6]])
    np.testing.assert_array_equal(merged["b"], [1.0, 2.0, 3.0])
    (ck,) = FakeCheckpointer.made
    assert (ck.directory, ck.keep, ck.closed) == (tmp_path / "checkpoints", 4, 1)
    assert ck.saved == [(12, merged)]


# ------------------------------------------------------------------ merged_result


def test_merged_result_selects_the_asked_for_seeds_and_reads_the_columns(tmp_path,
                                                                         monkeypatch):
    import jax

    from apaa_jax.training import runs

    seen = []
    monkeypatch.setattr(runs, "run_result", lambda *a: seen.append(a) or "result")
    # seeds 1, 2 in blocks of 2: blocks [0, 2) and [2, 4) computed, lanes 1 and 2 asked for
    stored = {"layout": {"seed_block": 2, "first_seed": 1, "seeds": 2,
                         "computed_seeds": [0, 4], "processes": 1}}
    logs = {"metrics.csv": [{"seed": "1", "episode": "1", "tcr": "0.5"},
                            {"seed": "2", "episode": "1", "tcr": "0.25"}],
            "eval.csv": []}
    computed = {"x": np.arange(4) * 10, "y": np.arange(8).reshape(4, 2)}
    program = object()
    assert sweep.merged_result(program, stored, computed, logs, tmp_path) == "result"
    ((prog, st_, state, columns, summary, out),) = seen
    assert prog is program and st_ is stored and summary == {} and out == tmp_path
    assert isinstance(state["x"], jax.Array) and isinstance(state["y"], jax.Array)
    np.testing.assert_array_equal(state["x"], [10, 20])
    np.testing.assert_array_equal(state["y"], [[2, 3], [4, 5]])
    assert list(columns) == ["metrics.csv", "eval.csv"] and columns["eval.csv"] == {}
    assert list(columns["metrics.csv"]) == ["seed", "episode", "tcr"]
    np.testing.assert_array_equal(columns["metrics.csv"]["seed"], [1, 2])
    np.testing.assert_array_equal(columns["metrics.csv"]["tcr"], [0.5, 0.25])


# ------------------------------------------------------------------ merge_workers


@dataclasses.dataclass
class Result:
    state: object
    summary: object = None


@pytest.fixture
def merge_fakes(monkeypatch):
    from apaa_jax.reports import training as reports
    from apaa_jax.training import generalist_loop, runs

    seen = {"reports": [], "params": []}

    def merge_checkpoints(parts, out, program):
        seen["checkpoints"] = (parts, out, program)
        return "computed"

    def merged_result(program, stored, computed, logs, out):
        seen["merged"] = (program, stored, computed, logs, out)
        return Result(state=SimpleNamespace(params="seed params"))

    def run_reports(result, label, say):
        seen["reports"].append(("run", result, label, say(1, 2)))

    def generalist_reports(result, say):
        seen["reports"].append(("generalist", result, say("x")))

    seen["program_of"] = []
    monkeypatch.setattr(runs, "program_of",
                        lambda stored: seen["program_of"].append(stored) or seen["program"])
    monkeypatch.setattr(sweep, "merge_checkpoints", merge_checkpoints)
    monkeypatch.setattr(sweep, "merged_result", merged_result)
    monkeypatch.setattr(reports, "write_run_reports", run_reports)
    monkeypatch.setattr(reports, "write_generalist_reports", generalist_reports)
    monkeypatch.setattr(generalist_loop, "write_params",
                        lambda out, params, seeds: seen["params"].append((out, params, seeds)))
    return seen


def test_merge_workers_of_a_paper_sweep(tmp_path, merge_fakes):
    seen = merge_fakes
    seen["program"] = program = SimpleNamespace(
        trainer="paper", logs=("metrics.csv", "eval.csv"), total=lambda: 6,
        per_iteration=lambda: 4, unit="episode")
    (tmp_path / "config.json").write_text(json.dumps({"the": "record"}))
    w0, w1 = tmp_path / "worker-0", tmp_path / "worker-1"
    write_csv(w0 / "metrics.csv", "seed,episode\n0,1\n1,1\n0,2\n1,2\n")
    write_csv(w1 / "metrics.csv", "seed,episode\n0,1\n0,2\n")
    write_csv(w0 / "eval.csv", "seed,episode,tcr\n0,2,0.5\n")
    (w0 / "summary.json").write_text(json.dumps({"compile_s": 2.0, "env_steps": 10}))
    (w1 / "summary.json").write_text(json.dumps({"compile_s": 3.0, "env_steps": 30}))
    info = sweep.merge_workers(tmp_path, [(0, 2), (2, 1)], None, 13.0, "tiny.json")
    # 6 iterations x 4 envs = 24 episodes; 3 seeds; 24 x 3 / (13 - 3) = 7.2 episodes/s
    summary = {"episodes": 24, "iterations": 6, "seeds": 3, "wall_s": 13.0, "compile_s": 3.0,
               "episodes_per_s": 7.2}
    assert json.loads((tmp_path / "summary.json").read_text()) == summary
    assert info == {"seeds": 3, "workers": 2, "episodes": 24, "runtime": "processes",
                    "wall_s": 13.0, "rows": 6, "seed_episodes_per_s": 3 * 24 / 13.0,
                    "workers_detail": [{"compile_s": 2.0, "env_steps": 10},
                                       {"compile_s": 3.0, "env_steps": 30}]}
    assert seen["program_of"] == [{"the": "record"}]
    assert seen["checkpoints"] == ([w0, w1], tmp_path, program)
    prog, stored, computed, logs, out = seen["merged"]
    assert (prog, stored, computed, out) == (program, {"the": "record"}, "computed", tmp_path)
    assert list(logs) == ["metrics.csv", "eval.csv"]
    assert [(r["seed"], r["episode"]) for r in logs["metrics.csv"]] == [
        ("0", "1"), ("0", "2"), ("1", "1"), ("1", "2"), ("2", "1"), ("2", "2")]
    assert logs["eval.csv"] == [{"seed": "0", "episode": "2", "tcr": "0.5"}]
    assert (tmp_path / "metrics.csv").read_text().split("\n")[:3] == ["seed,episode", "0,1",
                                                                      "0,2"]
    assert seen["reports"] == [("run", Result(state=SimpleNamespace(params="seed params"),
                                              summary=summary), "tiny.json", None)]
    assert seen["params"] == [] and not (tmp_path / "references.json").exists()


def test_merge_workers_of_a_generalist_sweep(tmp_path, merge_fakes):
    seen = merge_fakes
    seen["program"] = SimpleNamespace(trainer="generalist", logs=("curve.csv",),
                                      total=lambda: 5, per_iteration=lambda: 1,
                                      unit="iteration")
    (tmp_path / "config.json").write_text("{}")
    for w, steps in enumerate([300, 100]):
        d = tmp_path / f"worker-{w}"
        write_csv(d / "curve.csv", "iteration,seed\n1,0\n2,0\n")
        (d / "summary.json").write_text(json.dumps({"compile_s": 1.0, "env_steps": steps}))
        (d / "references.json").write_text(json.dumps({"worker": w}))
    info = sweep.merge_workers(tmp_path, [(0, 1), (1, 1)], None, 9.0, "tiny.json")
    # 5 iterations (x 1), 2 seeds: 5 x 2 / (9 - 1) = 1.25 iterations/s
    summary = {"iterations": 5, "seeds": 2, "wall_s": 9.0, "compile_s": 1.0,
               "iterations_per_s": 1.25, "env_steps": 300}
    assert json.loads((tmp_path / "summary.json").read_text()) == summary
    assert json.loads((tmp_path / "references.json").read_text()) == {"worker": 0}
    assert seen["params"] == [(tmp_path, "seed params", 2)]
    assert info == {"seeds": 2, "workers": 2, "iterations": 5, "runtime": "processes",
                    "wall_s": 9.0, "rows": 4, "seed_iterations_per_s": 2 * 5 / 9.0,
                    "workers_detail": [{"compile_s": 1.0, "env_steps": 300},
                                       {"compile_s": 1.0, "env_steps": 100}]}
    assert seen["reports"] == [("generalist", Result(state=SimpleNamespace(params="seed params"),
                                                     summary=summary), None)]


def test_merge_workers_rate_when_the_wall_is_all_compile(tmp_path, merge_fakes):
    merge_fakes["program"] = SimpleNamespace(trainer="paper", logs=("metrics.csv",),
                                             total=lambda: 1, per_iteration=lambda: 1,
                                             unit="episode")
    (tmp_path / "config.json").write_text("{}")
    write_csv(tmp_path / "worker-0" / "metrics.csv", "seed,episode\n0,1\n")
    (tmp_path / "worker-0" / "summary.json").write_text(json.dumps({"compile_s": 2.0}))
    sweep.merge_workers(tmp_path, [(0, 1)], None, 2.0, "s")
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["episodes_per_s"] == pytest.approx(1e9)  # 1 x 1 / 1e-9


# ------------------------------------------------------------------ train_member


@pytest.fixture
def member_fakes(monkeypatch):
    import jax

    from apaa_jax.training import placement
    from apaa_jax.workflows import train

    calls = []

    class Placement:
        is_writer = True
        num_devices = 4

        def __init__(self):
            calls.append(("placement",))

    def train_and_report(config, params, out, **kwargs):
        calls.append(("train", config, params, out, kwargs))
        clock.now = 14.0
        return SimpleNamespace(summary={"compile_s": 1.5, "episodes": 8})

    clock = Clock(now=10.0)
    monkeypatch.setattr(sweep, "time", clock)
    monkeypatch.setattr(placement, "initialize_distributed",
                        lambda *a: calls.append(("init", *a)))
    monkeypatch.setattr(placement, "SeedSharded", Placement)
    monkeypatch.setattr(train, "train_and_report", train_and_report)
    monkeypatch.setattr(jax, "process_count", lambda: 2)
    monkeypatch.setattr(jax.distributed, "shutdown", lambda: calls.append(("shutdown",)))
    return calls, Placement


def make_params_of(calls):
    return lambda: calls.append(("params",)) or "params"


def test_train_member_writer_trains_then_writes_sweep_json(tmp_path, member_fakes, capsys):
    calls, _ = member_fakes
    config = config_of("num_seeds=3", "episodes=8")
    summary = sweep.train_member(config, make_params_of(calls), tmp_path, "tiny.json",
                                 coordinator="localhost:1234", num_processes=2, process_id=0,
                                 resume=True, overwrite=False, progress=True)
    assert summary == {"compile_s": 1.5, "episodes": 8}
    assert [c[0] for c in calls] == ["init", "placement", "params", "train", "shutdown"]
    assert calls[0] == ("init", "localhost:1234", 2, 0)
    _, c, params, out, kwargs = calls[3]
    assert (c, params, out) == (config, "params", tmp_path)
    assert set(kwargs) == {"scenario_label", "resume", "overwrite", "progress", "quiet",
                           "placement"}
    assert (kwargs["scenario_label"], kwargs["resume"], kwargs["overwrite"], kwargs["progress"],
            kwargs["quiet"]) == ("tiny.json", True, False, True, False)
    assert kwargs["placement"].num_devices == 4
    # 3 seeds x 8 episodes in 14 - 10 = 4 s: 6 seed-episodes/s
    assert json.loads((tmp_path / "sweep.json").read_text()) == {
        "algo": "ddqn", "seeds": 3, "runtime": "distributed", "processes": 2, "devices": 4,
        "episodes": 8, "wall_s": 4.0, "compile_s": 1.5, "seed_episodes_per_s": 6.0}
    assert capsys.readouterr().out == ("3 seeds x 8 episodes on 2 process(es), 4 device(s), "
                                       "in 4.0 s\n")


def test_train_member_flushes_its_line(tmp_path, member_fakes, monkeypatch):
    calls, _ = member_fakes
    out = Stdout()
    monkeypatch.setattr(sys, "stdout", out)
    sweep.train_member(config_of("num_seeds=3", "episodes=8"), make_params_of(calls), tmp_path,
                       "s", coordinator=None, num_processes=None, process_id=None,
                       resume=False, overwrite=True, progress=False)
    assert out.flushed == ["3 seeds x 8 episodes on 2 process(es), 4 device(s), in 4.0 s\n"]


def test_train_member_without_progress_shows_none(tmp_path, member_fakes, capsys):
    calls, _ = member_fakes
    sweep.train_member(config_of(), make_params_of(calls), tmp_path, "s", coordinator=None,
                       num_processes=None, process_id=None, resume=False, overwrite=True,
                       progress=False)
    kwargs = calls[3][4]
    assert (kwargs["resume"], kwargs["overwrite"], kwargs["progress"], kwargs["quiet"]) == (
        False, True, False, False)
    assert calls[0] == ("init", None, None, None)
    assert (tmp_path / "sweep.json").exists()


def test_train_member_other_processes_train_quietly_and_write_nothing(tmp_path, member_fakes,
                                                                      capsys):
    calls, placement = member_fakes
    placement.is_writer = False
    summary = sweep.train_member(config_of(), make_params_of(calls), tmp_path, "s",
                                 coordinator="h:1", num_processes=2, process_id=1,
                                 resume=False, overwrite=True, progress=True)
    assert summary == {"compile_s": 1.5, "episodes": 8}
    kwargs = calls[3][4]
    assert (kwargs["progress"], kwargs["quiet"]) == (False, True)
    assert [c[0] for c in calls] == ["init", "placement", "params", "train", "shutdown"]
    assert not (tmp_path / "sweep.json").exists()
    assert capsys.readouterr().out == ""
