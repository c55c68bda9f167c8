"""``train --log tensorboard`` and ``train --config FILE``: the event files hold exactly the
numbers of ``metrics.csv`` and ``eval.csv`` and change no result, ``log`` may change on
``--resume``, and a config file is checked like ``--set`` and conflicts like it.

The run is the README's Python API example run (same scenario, same config), so the
session's compile cache serves both."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import sys

import jax
import numpy as np
import pytest

from apaa_jax.cli.run import main
from apaa_jax.env import RandomScenarioConfig, paper_params, random_params, save_scenario
from apaa_jax.env.extras import MissingExtra
from apaa_jax.training.config import TrainConfig
from apaa_jax.training.loop import run_training
from apaa_jax.training.tensorboard import read_scalars

CONFIG_TOML = """# the README example's settings
hidden = 16
layers = 1
batch_size = 16
buffer_size = 512
eval_every = 8
"""
TRAIN_COLUMNS = ("tcr", "task_reward", "energy_used", "collisions", "time", "salvaged",
                 "epsilon")


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("tb")
    scenario = base / "s.json"
    save_scenario(scenario, random_params(jax.random.PRNGKey(0),
                                          RandomScenarioConfig(num_auvs=2, num_targets=2)))
    (base / "c.toml").write_text(CONFIG_TOML)
    argv = ["train", "--algo", "ddqn", "--scenario", str(scenario), "--episodes", "8",
            "--envs", "4", "--seeds", "2", "--config", str(base / "c.toml"), "--no-progress"]
    # The programs kept in this process may already hold this config (another test of the
    # worker trained it: `log` does not enter the program's key); start without them, so the
    # first run compiles and announces it.
    from apaa_jax.training import host

    host._PROGRAMS.clear()
    for name, extra in (("tb", ["--log", "tensorboard"]), ("plain", [])):
        printed = io.StringIO()  # what the user reads, kept beside the run for the tests
        with contextlib.redirect_stdout(printed):
            assert main([*argv, *extra, "--out", str(base / name)]) == 0
        (base / f"{name}.stdout").write_text(printed.getvalue())
    return base, argv


def _check_events_equal_logs(run):
    metrics, evals = _rows(run / "metrics.csv"), _rows(run / "eval.csv")
    seeds = sorted({int(r["seed"]) for r in metrics})
    assert sorted(p.name for p in (run / "tensorboard").iterdir()) == [f"seed_{s}" for s in seeds]
    for s in seeds:
        scalars = read_scalars(run / "tensorboard" / f"seed_{s}")
        for kind, rows, columns in (("train", metrics, TRAIN_COLUMNS),
                                    ("eval", evals, TRAIN_COLUMNS[:-1])):
            mine = [r for r in rows if int(r["seed"]) == s]
            for col in columns:
                steps, values = scalars[f"{kind}/{col}"]
                np.testing.assert_array_equal(steps, [int(r["episode"]) for r in mine])
                np.testing.assert_array_equal(
                    values, np.array([float(r[col]) for r in mine], np.float32),
                    err_msg=f"{kind}/{col} of seed {s}")


def test_event_files_hold_the_logged_numbers(runs):
    base, _ = runs
    _check_events_equal_logs(base / "tb")
    stored = json.loads((base / "tb" / "config.json").read_text())["config"]
    assert stored["log"] == "tensorboard" and stored["paper"]["hidden"] == 16  # from the config file


def test_logging_changes_no_result(runs):
    base, _ = runs
    for name in ("metrics.csv", "eval.csv"):
        assert (base / "tb" / name).read_bytes() == (base / "plain" / name).read_bytes(), name
    assert not (base / "plain" / "tensorboard").exists()


def test_log_may_change_on_resume(runs):
    base, _ = runs
    run = base / "plain"
    assert main(["train", "--out", str(run), "--resume", "--log", "tensorboard", "--set",
                 "episodes=16", "--no-progress"]) == 0
    assert json.loads((run / "config.json").read_text())["config"]["log"] == "tensorboard"
    assert len(_rows(run / "metrics.csv")) == 2 * 16
    _check_events_equal_logs(run)  # the 8 episodes logged before the resume included


def test_missing_tensorboardx_names_the_extra(runs, monkeypatch, capsys, tmp_path):
    _, argv = runs
    monkeypatch.setitem(sys.modules, "tensorboardX", None)  # import fails
    assert main([*argv, "--log", "tensorboard", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "'tensorboard' extra" in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()
    # The Python API raises the same line, as an ImportError, before anything is written.
    config = TrainConfig(algo="ddqn", episodes=8, num_envs=4, log="tensorboard")
    with pytest.raises(MissingExtra) as caught:
        run_training(config, paper_params(), tmp_path / "api", progress=False)
    api = caught.value
    assert isinstance(api, ImportError) and (api.extra, api.name) == ("tensorboard", "tensorboardX")
    assert str(api) == (
        "TrainConfig.log='tensorboard' (train --log tensorboard) needs the 'tensorboardX' "
        "package, which is not installed; install the 'tensorboard' extra: pip install -e "
        "\".[tensorboard]\" in the apaa_jax folder, or pip install \"tensorboardX>=2.6\"; or "
        "train with log='none' (--log none)")
    assert f"error: {api}" in err
    assert not (tmp_path / "api").exists()


@pytest.mark.parametrize("text, suffix, message", [
    ("lrr = 0.1\n", ".toml", "unknown config field 'lrr'"),
    ('lr = "fast"\n', ".toml", "config field 'lr' expects float, got 'fast'"),
    ("eps_decay = 1.5\n", ".toml", "eps_decay"),
    ("lr = \n", ".toml", "is not valid TOML"),
    ('{"hidden": 16,}', ".json", "is not valid JSON"),
    ("[1, 2]", ".json", "must hold a table"),
])
def test_bad_config_files_are_refused_like_set(tmp_path, capsys, text, suffix, message):
    path = tmp_path / f"c{suffix}"
    path.write_text(text)
    assert main(["train", "--config", str(path), "--out", str(tmp_path / "x")]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_config_file_conflicts_name_both_sources(tmp_path, capsys):
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"episodes": 40, "lr": 0.01}))
    for extra, other in ((["--episodes", "20"], "--episodes 20"),
                         (["--set", "lr=0.1"], "--set lr=0.1")):
        assert main(["train", "--config", str(path), *extra, "--out", str(tmp_path / "x")]) == 2
        err = capsys.readouterr().err
        assert other in err and f"--config {path}" in err, err
    assert main(["train", "--config", str(tmp_path / "missing.toml")]) == 2
    assert "cannot be read" in capsys.readouterr().err


def test_train_prints_short_lines_and_every_file_it_wrote(runs):
    base, _ = runs
    files = "config.json, metrics.csv, eval.csv, timing.json, summary.json, learning_curves.png"
    for name, tail in (("plain", " and checkpoints/"), ("tb", ", checkpoints/ and tensorboard/")):
        run, printed = base / name, (base / f"{name}.stdout").read_text()
        assert f"wrote {run}/{files}{tail}\n" in printed, printed
        for path in ("config.json", "metrics.csv", "eval.csv", "timing.json", "summary.json",
                     "learning_curves.png", "checkpoints"):
            assert (run / path).exists(), path
        # The convergence definition is written once, in summary.json; the line points to it.
        definition = json.loads((run / "summary.json").read_text())["convergence"]["definition"]
        assert "moving average has covered 90 %" in definition
        assert definition not in printed and "moving average" not in printed
        line = next(x for x in printed.splitlines() if x.startswith("convergence"))
        assert line.startswith("convergence to 90 % of the way to the final level (defined in "
                               "summary.json, docs/training.md): ") and len(line) < 140, line


def test_summary_timeline_holds_compile_time_once(runs):
    base, _ = runs
    summary = json.loads((base / "tb" / "summary.json").read_text())
    line = summary["timeline"]  # 8 episodes at E = 4, eval_every 8: one chunk
    assert set(line) == {"episode", "wall_s", "compile_s_at"}
    # The run's wall time also holds the final evaluation, after the last chunk.
    assert line["episode"] == [8] and 0 < line["wall_s"][0] <= summary["wall_s"]
    assert line["compile_s_at"] == [[8, summary["compile_s"]]]


def test_compiling_is_announced_before_the_run_and_timed(runs):
    base, _ = runs
    # The tensorboard run's config is new to the process, so it compiles its one chunk
    # length (2 iterations of E = 4); its lines come first, before anything is trained.
    lines = (base / "tb.stdout").read_text().splitlines()
    summary = json.loads((base / "tb" / "summary.json").read_text())
    assert lines[0] == "compiling the training program (2-iteration chunks, 2 seeds) ..."
    assert lines[1] == f"compiled the training program in {summary['compile_s']:.1f} s"
    assert lines[2].startswith("trained 8 episodes x 2 seeds")
    assert sum(x.startswith("compil") for x in lines) == 2  # and once only
