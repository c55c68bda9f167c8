"""``study`` end to end at tiny size (every file, the same numbers as a plain ``train`` of one
value, resume), its refusals, and :func:`apaa_jax.reports.study.study_statistics` on
hand-made curves."""

from __future__ import annotations

import json

import numpy as np
import pytest

from apaa_jax.analysis.curves import final_level, seed_curves
from apaa_jax.cli.run import main
from apaa_jax.env.trajectory import METRIC_NAMES
from apaa_jax.reports.study import render_report, study_statistics
from apaa_jax.training import metrics_log
from tests.tiny import tiny_scenario

pytestmark = pytest.mark.xdist_group("study")  # one worker builds the module's shared fixtures

SMALL = ["--seeds", "2", "--episodes", "16", "--envs", "4", "--no-progress",
         "--set", "buffer_size=500", "--set", "batch_size=16", "--set", "eval_every=8",
         "--set", "hidden=16"]
"""Two seeds, four iterations of four episodes, two evaluations: every file, small programs
(compilation is most of this file's time)."""
VALUES = ("0.001", "0.0005")
FILES = ("study.json", "report.md", "study.png", "study_settings.json")


@pytest.fixture(scope="module")
def study(tmp_path_factory, compile_cache):
    base = tmp_path_factory.mktemp("study")
    args = ["--algo", "ddqn", "--param", "lr", "--values", *VALUES, *SMALL,
            "--scenario", str(tiny_scenario(base / "tiny.json"))]
    out = base / "s"
    assert main(["study", "--out", str(out), *args]) == 0
    return base, out, args


def test_study_writes_every_file_and_matches_a_plain_train_run(study):
    base, out, args = study
    for name in FILES:
        assert (out / name).stat().st_size > 0, name
    res = json.loads((out / "study.json").read_text())
    assert res["values"] == list(VALUES) and res["settings"]["param"] == "lr"
    assert set(res["references"]) == {"random", f"{_best(res['allocators'])} (best allocator)"}
    report = (out / "report.md").read_text()
    for needle in ("| lr |", "| 0.0005 |", "reference: random", "convergence episode",
                   "python experiments/run.py study", "(2/2)", "last 8 episodes"):
        assert needle in report, needle

    # The same value trained by `train` on its own: the same seeds, config and numbers.
    run = base / "plain"
    assert main(["train", "--algo", "ddqn", "--scenario", str(base / "tiny.json"), *SMALL,
                 "--set", "lr=0.0005", "--out", str(run)]) == 0
    assert (run / "metrics.csv").read_bytes() == (out / "lr=0.0005/ddqn/metrics.csv").read_bytes()
    metrics = metrics_log.read_csv(run / "metrics.csv")
    evals = metrics_log.read_csv(run / "eval.csv")
    row = res["per_value"]["0.0005"]
    _, tcr = seed_curves(metrics, "tcr")
    np.testing.assert_allclose(row["final_tcr"]["per_seed"], final_level(tcr, 8))
    _, ev = seed_curves(evals, "task_reward")
    np.testing.assert_allclose(row["eval_task_reward"]["per_seed"], ev[:, -4:].mean(axis=1))
    summary = json.loads((run / "summary.json").read_text())
    assert row["final_tcr"]["mean"] == pytest.approx(summary["final_tcr"]["mean"])
    assert row["eval_task_reward"]["mean"] == pytest.approx(
        summary["greedy_eval"]["metrics"]["task_reward"]["mean"])


def _best(allocators: dict) -> str:
    return max(allocators, key=lambda n: allocators[n]["task_reward"])


def test_study_resumes_without_retraining(study):
    _, out, args = study
    before = {v: (out / f"lr={v}/ddqn/metrics.csv").read_bytes() for v in VALUES}
    first = json.loads((out / "study.json").read_text())
    assert main(["study", "--out", str(out), *args]) == 0
    for v, data in before.items():
        assert (out / f"lr={v}/ddqn/metrics.csv").read_bytes() == data
    again = json.loads((out / "study.json").read_text())
    assert again["per_value"] == first["per_value"]


@pytest.mark.parametrize("extra, needles", [
    (["--param", "etaa", "--values", "0.2", "0.5"], ["'etaa'", "close matches: eta"]),
    (["--param", "eta", "--values", "0.5"], ["'eta'", "at least 2"]),
    (["--param", "eta", "--values", "0.5", "1.5"], ["--values 1.5", "'eta'", "in (0, 1)"]),
    (["--param", "tsm_size", "--values", "3", "x"], ["--values x", "'tsm_size'", "int"]),
    (["--param", "eta", "--values", "0.2", "0.5", "--set", "eta=0.3"],
     ["--set eta=0.3", "--param eta"]),
    (["--param", "num_seeds", "--values", "1", "2"], ["'num_seeds'", "--seeds"]),
])
def test_study_refuses_bad_options_before_writing(tmp_path, capsys, extra, needles):
    out = tmp_path / "s"
    assert main(["study", "--out", str(out), "--episodes", "8", *extra]) == 2
    err = capsys.readouterr().err
    for needle in needles:
        assert needle in err, (needle, err)
    assert not out.exists()


class _FakeRun:
    """What :func:`study_statistics` reads of a run: ``curves(column)`` and ``evaluations``."""

    def __init__(self, tcr, task, eval_task):
        self._curves = {"tcr": np.asarray(tcr, float), "task_reward": np.asarray(task, float)}
        eval_task = np.asarray(eval_task, float)
        seeds, k = eval_task.shape
        episodes = np.arange(1, k + 1) * (self._curves["tcr"].shape[1] // k)
        self.evaluations = {"seed": np.repeat(np.arange(seeds), k),
                            "episode": np.tile(episodes, seeds)}
        for m in METRIC_NAMES:
            self.evaluations[m] = (eval_task if m == "task_reward" else
                                   np.zeros_like(eval_task)).ravel()

    def curves(self, column):
        c = self._curves[column]
        return np.arange(1, c.shape[1] + 1), c


def test_study_statistics_by_hand():
    # 200 episodes: final window 100, moving average 50 (apaa_jax.analysis.windows).
    n = 200
    steady = np.full(n, 5.0)  # never leaves the band: converged at episode 1
    late = np.r_[np.zeros(120), np.full(80, 10.0)]  # final 8, still climbing at the end: never
    # final (20 * 5 + 10 * 95) / 100 = 10.5, band +- 1.05; the last moving average outside it
    # ends at index 141 (9.4, with 8 zeros, 5 x 20 and 37 x 10), so converged at episode 143.
    bump = np.r_[np.zeros(100), np.full(5, 20.0), np.full(95, 10.0)]
    a = _FakeRun([steady, late, bump], [np.full(n, 3.0), np.full(n, 4.0), np.full(n, 200.0)],
                 [[0, 1, 2, 3, 4], [10] * 5, [100, 0, 0, 0, 4]])
    b = _FakeRun([np.full(n, 1.0), np.full(n, 2.0), np.full(n, 3.0)], [np.full(n, 1.0)] * 3,
                 [[1] * 5] * 3)
    bounds = {m: (-np.inf, np.inf) for m in METRIC_NAMES}
    bounds["task_reward"] = (0.0, 100.0)
    refs = {"random": {"tcr": -1.0, "task_reward": 0.5}}
    stats = study_statistics(["x", "y"], {"x": a, "y": b}, bounds, refs)

    x = stats["per_value"]["x"]
    assert x["final_tcr"]["per_seed"] == [5.0, 8.0, 10.5]
    assert x["final_tcr"]["mean"] == pytest.approx(23.5 / 3)
    assert (x["final_tcr"]["lo"], x["final_tcr"]["hi"]) == (5.0, 10.5)
    assert x["final_tcr"]["method"] == "min-max" and x["final_tcr"]["n"] == 3
    # Task reward 200 is past the scenario's maximum of 100: the interval stops there.
    assert x["final_task_reward"]["mean"] == pytest.approx(69.0)
    assert x["final_task_reward"]["hi"] == 100.0
    # Per seed, the mean of the last 4 of 5 evaluations.
    assert x["eval_task_reward"]["per_seed"] == [2.5, 10.0, 1.0]
    assert x["eval_task_reward"]["mean"] == pytest.approx(4.5)
    conv = x["convergence"]
    assert conv["per_seed"] == [1.0, None, 143.0]
    assert (conv["converged"], conv["seeds"], conv["n"]) == (2, 3, 2)
    assert (conv["mean"], conv["lo"], conv["hi"]) == (72.0, 1.0, 143.0)
    y = stats["per_value"]["y"]
    assert y["final_tcr"]["per_seed"] == [1.0, 2.0, 3.0]
    assert y["convergence"]["per_seed"] == [1.0, 1.0, 1.0]
    assert stats["best_value"] == "x"
    w = stats["windows"]
    assert (w["episodes"], w["final_episodes"], w["smoothing_episodes"]) == (200, 100, 50)
    assert w["evaluations"] == 4 and w["evaluation_episodes"] == [80, 120, 160, 200]
    assert "50-episode moving average" in stats["definitions"]["convergence"]
    assert stats["references"] == refs

    settings = {"param": "eta", "values": ["x", "y"], "algo": "apaa", "scenario": "paper",
                "seed": 0, "seeds": 3, "episodes": n, "envs": 1, "set": ["lr=0.002"],
                "auvs": 3, "targets": 5}
    text = render_report(settings, stats)
    assert x["eval_tcr"]["per_seed"] == [0.0, 0.0, 0.0]  # the fake evaluations' TCR is 0
    assert "| x (best final TCR) | 7.8 [5.0, 10.5] |" in text
    assert "| 4.5 [1.0, 10.0] | 0.00 [0.00, 0.00] | 72 [1, 143] (2/3) |" in text
    assert "72 [1, 143] (2/3) |" in text
    assert "| reference: random | -1.0 | 0.5 | -1.0 | 0.5 | — | — |" in text
    assert "--param eta --values x y" in text and "--set lr=0.002" in text
