"""``sweep``: seeds split over worker processes, or sharded over a two-process
``jax.distributed`` job on localhost, give the same per-seed runs as one process."""

from __future__ import annotations

import csv
import json

import pytest

from apaa_jax.cli.run import main
from apaa_jax.cli.sweep_cmd import split_seeds
from tests.tiny import tiny_scenario

pytestmark = pytest.mark.xdist_group("sweep")  # one worker builds the module's shared fixtures

# On the two-AUV tiny scenario: its programs compile in about half the paper scenario's time,
# and how seeds are split over processes does not depend on the scenario.
TINY = ["--episodes", "12", "--envs", "4", "--set", "buffer_size=1000", "--set", "batch_size=16",
        "--set", "eval_every=8"]
COLUMNS = ("tcr", "task_reward", "energy_used", "collisions", "salvaged", "epsilon")


def test_split_seeds_blocks():
    assert split_seeds(8, 2) == [(0, 4), (4, 4)]
    assert split_seeds(5, 2) == [(0, 3), (3, 2)]
    assert split_seeds(2, 4) == [(0, 1), (1, 1)]
    # On seed-block boundaries: 10 seeds in blocks of 4 are blocks [0,4) [4,8) [8,10).
    assert split_seeds(10, 2, block=4) == [(0, 8), (8, 2)]
    assert split_seeds(10, 3, block=4) == [(0, 4), (4, 4), (8, 2)]
    assert split_seeds(3, 2, block=4) == [(0, 3)]


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _same_runs(path_a, path_b, count, columns=COLUMNS, exact=False, keep=None):
    key = lambda r: (int(r["seed"]), int(r["episode"]))  # noqa: E731
    a, b = sorted(_rows(path_a), key=key), sorted(_rows(path_b), key=key)
    if keep is not None:
        a = [r for r in a if keep(r)]
    assert len(a) == len(b) == count
    assert [key(r) for r in a] == [key(r) for r in b]
    for x, y in zip(a, b):
        for col in columns:
            tol = 0.0 if exact else 1e-3 * max(1.0, abs(float(x[col])))
            assert abs(float(x[col]) - float(y[col])) <= tol, (col, x, y)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The command-line settings of every run here, the scenario file included."""
    path = tiny_scenario(tmp_path_factory.mktemp("scenario") / "tiny.json")
    return [*TINY, "--scenario", str(path)]


@pytest.fixture(scope="module")
def one_process(tmp_path_factory, tiny):
    """Four seeds trained by one ``train`` process: the reference for every split."""
    out = tmp_path_factory.mktemp("one") / "run"
    assert main(["train", "--algo", "ddqn", "--seeds", "4", "--out", str(out), "--no-progress",
                 *tiny]) == 0
    # Every seed's run is its own, so a split that swapped or repeated seeds would show.
    rows = _rows(out / "metrics.csv")
    assert len({tuple(r["tcr"] for r in rows if int(r["seed"]) == s) for s in range(4)}) == 4
    return out


def test_two_worker_sweep_equals_one_process(tmp_path, one_process, tiny):
    """Trained to 8 episodes, then extended to 12 by ``--resume --episodes 12``: the numbers
    of one uninterrupted process (its workers' ``train --resume`` get the new length: they
    once resumed at the old one while the sweep reported the new)."""
    sweep = tmp_path / "sweep"
    short = [x if x != "12" else "8" for x in tiny]
    args = ["sweep", "--algo", "ddqn", "--seeds", "4", "--workers", "2", "--out", str(sweep)]
    assert main([*args, *short]) == 0
    assert main([*args, "--resume", *tiny]) == 0
    _same_runs(one_process / "metrics.csv", sweep / "metrics.csv", 4 * 12, exact=True)
    info = json.loads((sweep / "sweep.json").read_text())
    assert info["workers"] == 2 and info["rows"] == 48
    assert json.loads((sweep / "config.json").read_text())["config"]["paper"]["episodes"] == 12
    assert json.loads((sweep / "summary.json").read_text())["episodes"] == 12
    assert sorted({int(r["seed"]) for r in _rows(sweep / "eval.csv")}) == [0, 1, 2, 3]
    _merged_in_memory_is_what_load_run_reads(sweep)


def _merged_in_memory_is_what_load_run_reads(sweep):
    """The merge hands its reports the result in memory (:func:`merged_result`): the same
    state and columns that ``load_run`` reads back from the folder."""
    import jax
    import numpy as np

    from apaa_jax.training.runs import load_run, program_of, restore_state
    from apaa_jax.workflows.sweep import merged_result

    stored = json.loads((sweep / "config.json").read_text())
    program = program_of(stored)
    logs = {name: _rows(sweep / name) for name in program.logs}
    computed = restore_state(sweep, stored, computed=True)[1]
    mine, ref = merged_result(program, stored, computed, logs, sweep), load_run(sweep)
    assert jax.tree.structure(mine.state) == jax.tree.structure(ref.state)
    for a, b in zip(jax.tree.leaves(mine.state), jax.tree.leaves(ref.state)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    for got, want in ((mine.metrics, ref.metrics), (mine.evaluations, ref.evaluations)):
        assert list(got) == list(want) and got
        for c in want:
            np.testing.assert_array_equal(got[c], want[c])
    assert mine.config == ref.config and mine.meta == ref.meta and mine.trainer == ref.trainer


def test_two_process_distributed_sweep_equals_one_process(tmp_path, one_process, tiny):
    """jax.distributed on localhost (gloo), 3 seeds on 2 processes (the seed axis padded to
    two whole blocks each: seeds 0-1 and 2 + a padding seed), stopped after 8 episodes and
    resumed to 12: the same numbers, bit for bit, as seeds 0-2 of one uninterrupted process,
    and one run directory in ``train``'s format. (Two distributed runs, not three: the
    uninterrupted distributed run would only repeat the reference.)"""
    out = tmp_path / "dist"
    short = [x if x != "12" else "8" for x in tiny]
    first3 = lambda r: int(r["seed"]) < 3  # noqa: E731
    assert main(["sweep", "--algo", "ddqn", "--seeds", "3", "--workers", "2", "--runtime",
                 "distributed", "--out", str(out), *short]) == 0
    _same_runs(one_process / "metrics.csv", out / "metrics.csv", 3 * 8, exact=True,
               keep=lambda r: int(r["episode"]) <= 8 and first3(r))  # episodes count from 1
    assert main(["sweep", "--algo", "ddqn", "--seeds", "3", "--workers", "2", "--runtime",
                 "distributed", "--out", str(out), "--resume", *tiny]) == 0
    _same_runs(one_process / "metrics.csv", out / "metrics.csv", 3 * 12, exact=True, keep=first3)
    _same_runs(one_process / "eval.csv", out / "eval.csv", 3 * 2, columns=("tcr", "task_reward"),
               exact=True, keep=first3)
    info = json.loads((out / "sweep.json").read_text())
    assert info["processes"] == 2 and info["devices"] == 2 and info["runtime"] == "distributed"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seeds"] == 3 and summary["episodes"] == 12
    layout = json.loads((out / "config.json").read_text())["layout"]
    assert layout["computed_seeds"] == [0, 4] and layout["processes"] == 2
    assert (out / "learning_curves.png").stat().st_size > 0


def test_sweep_refuses_an_existing_directory(tmp_path, capsys, tiny):
    out = tmp_path / "s"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    assert main(["sweep", "--seeds", "2", "--out", str(out), *tiny]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert (out / "keep.txt").read_text() == "x"
    assert main(["sweep", "--seeds", "2", "--runtime", "distributed", "--out", str(out), *tiny]) == 2
    assert (out / "keep.txt").read_text() == "x"


def test_a_resumed_sweep_keeps_what_the_command_does_not_change():
    """``sweep --resume`` starts from the sweep's stored config: a resumable field the command
    does not give keeps the stored value (not the option's default), one it gives changes."""
    from apaa_jax.cli.options import explicit_options
    from apaa_jax.cli.run import build_parser
    from apaa_jax.cli.sweep_cmd import resumed_config
    from apaa_jax.training.config import TrainConfig

    stored = {"config": TrainConfig(episodes=8, num_envs=4, log="none").to_dict()}

    def resumed(argv):
        argv = ["--out", "s", *argv]
        parser = build_parser()
        args = parser.parse_args(["sweep", *argv])
        args._explicit = explicit_options(parser, ["sweep", *argv])
        return resumed_config(args, stored)

    config, changes = resumed(["--resume"])
    assert (config.paper.episodes, config.log, changes) == (8, "none", [])
    config, changes = resumed(["--resume", "--episodes", "12"])
    assert config.paper.episodes == 12 and changes == ["episodes=12"]
    config, changes = resumed(["--resume", "--set", "episodes=16", "--set", "seed_threads=1"])
    assert (config.paper.episodes, config.seed_threads) == (16, 1)
    assert changes == ["episodes=16", "seed_threads=1"]
    assert config.num_envs == 4  # not resumable: left to check_resume, kept here
