"""The reports of runs, on hand-made inputs with every expected value worked out by hand.

- :mod:`apaa_jax.reports.training`: the feasible bounds of a scenario, the greedy-evaluation
  summary (Table 10), a run's ``summary.json`` statistics, the titles, lines and tables the
  ``train``/``eval`` commands print, the files they write (plots and compiled programs
  replaced by fakes that record what they were given) and the cache of evaluation programs;
- :mod:`apaa_jax.reports.study`: per-value statistics, the regenerate command, ``report.md``;
- :mod:`apaa_jax.reports.generalize`: summaries over scenarios (and over seeds), bounds of a
  batch, plans, learner and baseline evaluation (fake programs), the method order and
  ``report.md``, and the figure's contents.

Rendered text is compared line by line, whole.
"""

from __future__ import annotations

import json
import math
import types
from pathlib import Path
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
import pytest

from apaa_jax.env.params import EpisodeMetrics
from apaa_jax.env.trajectory import METRIC_NAMES
from apaa_jax.reports import generalize, study, training
from apaa_jax.training.result import RunResult

INF = math.inf
NS = types.SimpleNamespace
MINMAX2 = "min-max range of 2 seeds, too few for a t interval (fewer than 5)"
CLIPPED = "every interval is clipped to the metric's possible range."


def stat(mean, lo, hi, n, sd=None, method=None, **extra):
    """A :func:`~apaa_jax.analysis.intervals.summarize` result (level 0.95)."""
    if method is None:
        method = {0: "none", 1: "single"}.get(n, "min-max" if n < 5 else "t")
    return {"mean": mean, "sd": sd, "n": n, "lo": lo, "hi": hi, "method": method,
            "level": 0.95, **extra}


def _close(a, e) -> bool:
    if isinstance(e, dict):
        return isinstance(a, dict) and set(a) == set(e) and all(_close(a[k], e[k]) for k in e)
    if isinstance(e, (list, tuple)):
        return len(a) == len(e) and all(_close(x, y) for x, y in zip(a, e))
    if isinstance(e, float):
        return isinstance(a, (float, int)) and a == pytest.approx(e, abs=1e-9)
    return type(a) is type(e) and a == e


class approx:  # noqa: N801 - reads as pytest.approx
    """Equal to a dict of the same keys whose floats are within 1e-9 (nested)."""

    def __init__(self, expected):
        self.expected = expected

    def __eq__(self, actual):
        return _close(actual, self.expected)

    def __repr__(self):
        return repr(self.expected)


def eval_columns(values: dict, episodes) -> dict:
    """``eval.csv`` columns: ``values[metric]`` is ``(S, k)`` (missing metrics are 0)."""
    episodes = np.asarray(episodes)
    shape = np.asarray(next(iter(values.values()))).shape
    cols = {"seed": np.repeat(np.arange(shape[0]), shape[1]), "episode": np.tile(episodes, shape[0])}
    for m in METRIC_NAMES:
        cols[m] = np.asarray(values.get(m, np.zeros(shape)), float).ravel()
    return cols


def train_columns(tcr) -> dict:
    """``metrics.csv`` columns of per-seed TCR curves (episodes 1..T)."""
    tcr = np.asarray(tcr, float)
    S, T = tcr.shape
    return {"seed": np.repeat(np.arange(S), T), "episode": np.tile(np.arange(1, T + 1), S),
            "tcr": tcr.ravel(), "task_reward": np.zeros(S * T)}


# A scenario of 3 AUVs and 4 targets of emergency 1, 2, 3, 4: max task reward 3 * 10 = 30;
# 100 steps of 0.5 s: horizon 50 s.
PARAMS = NS(scenario=NS(auv_pos=np.zeros((3, 2)), target_emergency=np.array([1.0, 2, 3, 4])),
            max_steps=100, dt=0.5, num_targets=4)


# ---------------------------------------------------------------- training: statistics


def test_metric_bounds_are_the_scenarios_feasible_ranges():
    assert training.metric_bounds(PARAMS) == {
        "tcr": (-INF, INF), "task_reward": (0.0, 30.0), "energy_used": (0.0, INF),
        "collisions": (0.0, INF), "time": (0.0, 50.0), "salvaged": (0.0, 4.0)}


def test_per_seed_last_averages_each_seeds_last_evaluations_in_episode_order():
    ev = eval_columns({"task_reward": [[1, 2, 3, 4, 5], [10, 20, 30, 40, 50]]},
                      [10, 20, 30, 40, 50])
    shuffled = {k: v[::-1] for k, v in ev.items()}  # any row order
    np.testing.assert_allclose(training.per_seed_last(shuffled, "task_reward"), [3.5, 35.0])
    np.testing.assert_allclose(training.per_seed_last(ev, "task_reward", 2), [4.5, 45.0])
    np.testing.assert_allclose(training.per_seed_last(ev, "task_reward", 9), [3.0, 30.0])


def test_last_evals_uses_what_the_run_has_and_stays_inside_the_bounds():
    ev = eval_columns({"task_reward": [[10, 20, 30], [40, 50, 60]],
                       "tcr": [[-1, -2, -3], [1, 2, 3]]}, [100, 200, 300])
    out = training.last_evals(ev, bounds={"task_reward": (0.0, 45.0)})
    assert out["evaluations"] == 3 and out["episodes"] == [100, 200, 300] and out["seeds"] == 2
    assert out["label"] == ("per seed, the mean of its last 3 greedy evaluations (episodes 100, "
                            "200 and 300); then over 2 seeds")
    assert list(out["metrics"]) == list(METRIC_NAMES)
    # Per seed 20 and 50 (fewer than 4 evaluations: all 3); the top is clipped to 45.
    assert out["metrics"]["task_reward"] == approx(stat(35.0, 20.0, 45.0, 2, sd=30 / 2**0.5))
    # No bound given for TCR: unbounded. Per seed -2 and 2.
    assert out["metrics"]["tcr"] == approx(stat(0.0, -2.0, 2.0, 2, sd=8**0.5))
    assert out["metrics"]["time"] == approx(stat(0.0, 0.0, 0.0, 2, sd=0.0))

    two = training.last_evals(ev, count=2)
    assert (two["evaluations"], two["episodes"]) == (2, [200, 300])
    assert two["label"].startswith("per seed, the mean of its last 2 greedy evaluations "
                                   "(episodes 200 and 300); then")
    assert two["metrics"]["task_reward"]["mean"] == pytest.approx(40.0)  # (25 + 55) / 2


def test_last_evals_of_one_seed_and_one_evaluation_without_bounds():
    ev = eval_columns({"tcr": [[-5.0]], "task_reward": [[7.0]]}, [7])
    out = training.last_evals(ev)
    assert out["label"] == "per seed, the mean of its one greedy evaluation (episode 7); then " \
                           "over 1 seed"
    assert (out["evaluations"], out["episodes"], out["seeds"]) == (1, [7], 1)
    assert out["metrics"]["tcr"] == approx(stat(-5.0, -5.0, -5.0, 1))
    assert out["metrics"]["task_reward"] == approx(stat(7.0, 7.0, 7.0, 1))


CONVERGENCE_DEFINITION = (
    "first episode whose 10-episode moving average has covered 90 % of the way from the "
    "curve's start (its first 10 episodes) to its own final level (mean of the last 10 "
    "episodes); a falling curve is read the same way downward, so negative rewards are "
    "handled; 'never' if it is not reached")


def _run(tcr, evals=None, out_dir=None, config=None, summary=None, env_params=PARAMS):
    """A :class:`RunResult` of hand-made logs."""
    if evals is None:
        # Two evaluations per seed (episodes 10, 20). Task reward 40 and 20 (max 30), time 60
        # and 10 (horizon 50), salvaged 5 and 3 (4 targets), collisions 1 and 3, TCR -1, -3.
        evals = eval_columns({"task_reward": [[40, 40], [20, 20]], "time": [[60, 60], [10, 10]],
                              "salvaged": [[5, 5], [3, 3]], "collisions": [[1, 1], [3, 3]],
                              "tcr": [[-1, -1], [-3, -3]]}, [10, 20])
    return RunResult(config=config, env_params=env_params, state=None,
                     metrics=train_columns(tcr), evaluations=evals, summary=summary or {},
                     out_dir=out_dir)


# 20 episodes: final window 10, moving average 10. Seed 0 is flat at 5 (its start is its final
# level: converged at episode 1); seed 1 is 0 until its last episode, 10: start 0, final 1,
# 90 % of the way is 0.9, first reached by the moving average of episode 20 (10 / 10 = 1).
TWO_SEEDS = [[5.0] * 20, [0.0] * 19 + [10.0]]


def test_run_statistics_by_hand():
    out = training.run_statistics(_run(TWO_SEEDS))
    assert list(out) == ["final_tcr", "convergence", "greedy_eval"]
    assert out["final_tcr"] == approx(stat(3.0, 1.0, 5.0, 2, sd=8**0.5, window=10,
                                           label="per seed, the mean TCR of the last 10 episodes"))
    assert out["convergence"] == approx(stat(
        10.5, 1.0, 20.0, 2, sd=19 / 2**0.5, definition=CONVERGENCE_DEFINITION, fraction=0.9,
        window=10, last=10, per_seed=[1.0, 20.0], reached=2, seeds=2))
    g = out["greedy_eval"]
    assert g["label"] == ("per seed, the mean of its last 2 greedy evaluations (episodes 10 and "
                          "20); then over 2 seeds")
    m = g["metrics"]  # inside the scenario's bounds (metric_bounds)
    assert m["task_reward"] == approx(stat(30.0, 20.0, 30.0, 2, sd=20 / 2**0.5))
    assert m["time"] == approx(stat(35.0, 10.0, 50.0, 2, sd=50 / 2**0.5))
    assert m["salvaged"] == approx(stat(4.0, 3.0, 4.0, 2, sd=2 / 2**0.5))
    assert m["collisions"] == approx(stat(2.0, 1.0, 3.0, 2, sd=2 / 2**0.5))
    assert m["tcr"] == approx(stat(-2.0, -3.0, -1.0, 2, sd=2 / 2**0.5))


def test_run_statistics_counts_the_seeds_that_never_converge(monkeypatch):
    seen = {}

    def fake(episodes, curves, fraction, last, window):
        seen.update(episodes=list(episodes), shape=curves.shape, fraction=fraction, last=last,
                    window=window)
        return np.array([7.0, np.nan])

    monkeypatch.setattr(training, "episodes_to_fraction", fake)
    conv = training.run_statistics(_run(TWO_SEEDS))["convergence"]
    assert seen == {"episodes": list(range(1, 21)), "shape": (2, 20), "fraction": 0.9,
                    "last": 10, "window": 10}
    assert conv["per_seed"] == [7.0, None]
    assert (conv["reached"], conv["seeds"]) == (1, 2)
    assert {k: conv[k] for k in ("mean", "sd", "n", "lo", "hi", "method")} == {
        "mean": 7.0, "sd": None, "n": 1, "lo": 7.0, "hi": 7.0, "method": "single"}


def test_learning_title_names_learner_scenario_seeds_and_smoothing():
    assert training.learning_title("ddqn", "paper", 1, 1) == (
        "DDQN on 'paper', 1 seed: no smoothing (raw episodes) of the training episodes (one "
        "seed, no band); points: greedy evaluations")
    assert training.learning_title("apaa", "random 3x5", 2, 50) == (
        "APAA on 'random 3x5', 2 seeds: 50-episode moving average of the training episodes "
        "(seed min-max band); points: greedy evaluations")


def test_eval_summary_line_lists_the_reported_metrics():
    metrics = {"task_reward": {"mean": 112.3, "sd": 1.2, "n": 3},
               "collisions": {"mean": 0.5, "sd": 0.25, "n": 3},
               "energy_used": {"mean": 400.0, "sd": 10.0, "n": 3},
               "time": {"mean": 17.0, "sd": 0.0, "n": 3},
               "salvaged": {"mean": 5.0, "sd": None, "n": 1},
               "tcr": {"mean": 99.0, "sd": 1.0, "n": 3}}
    assert training.eval_summary_line({"metrics": metrics}) == (
        "  task_reward 112.30 ± 1.20 | collisions 0.50 ± 0.25 | energy_used 400.00 ± 10.00 | "
        "time 17.00 ± 0.00 | salvaged 5.00")


def test_written_files_lists_what_the_run_holds_in_run_files_order(tmp_path):
    for name in ("summary.json", "learning_curves.png", "config.json", "timing.json"):
        (tmp_path / name).write_text("x")
    (tmp_path / "checkpoints").mkdir()
    assert training.written_files(tmp_path) == ["config.json", "timing.json", "summary.json",
                                                "learning_curves.png", "checkpoints/"]
    (tmp_path / "tensorboard").mkdir()
    assert training.written_files(str(tmp_path))[-1] == "tensorboard/"


def test_listed_joins_with_commas_and_a_final_and():
    assert training.listed(["a"]) == "a"
    assert training.listed(["a", "b"]) == "a and b"
    assert training.listed(iter(["a", "b", "c"])) == "a, b and c"


def test_eval_table_lines():
    m = NS(tcr=np.array([1.0, 2.0]), task_reward=np.array([10.0, 20.5]),
           energy_used=np.array([100.0, 300.0]), collisions=np.array([0, 1]),
           time=np.array([5.0, 6.0]), salvaged=np.array([3, 5]))
    assert training.eval_table("Greedy", m, 2) == [
        "Greedy",
        "  seed          tcr  task_reward   collisions  energy_used         time     salvaged",
        "     0         1.00        10.00         0.00       100.00         5.00         3.00",
        "     1         2.00        20.50         1.00       300.00         6.00         5.00",
        "  mean         1.50        15.25         0.50       200.00         5.50         4.00",
    ]
    assert training.eval_table("One", m, 1)[2:] == [
        "     0         1.00        10.00         0.00       100.00         5.00         3.00",
        "  mean         1.50        15.25         0.50       200.00         5.50         4.00"]


# ---------------------------------------------------------------- training: files


def _fake_plots(monkeypatch, calls):
    from apaa_jax.reports import apaa_tables, plots

    def curves(metrics, path, **kw):
        calls.append(("curves", metrics, Path(path), kw))
        Path(path).write_text("png")

    monkeypatch.setattr(plots, "plot_learning_curves", curves)
    monkeypatch.setattr(apaa_tables, "write_tables",
                        lambda amend, out: calls.append(("tables", amend, Path(out))))


def test_write_run_reports_prints_writes_and_returns_the_full_summary(tmp_path, monkeypatch):
    calls, said = [], []
    _fake_plots(monkeypatch, calls)
    (tmp_path / "config.json").write_text("{}")
    summary = {"episodes": 20, "seeds": 2, "wall_s": 3.26, "compile_s": 1.04}
    run = _run(TWO_SEEDS, out_dir=tmp_path, config=NS(algo="ddqn"), summary=summary)
    new = training.write_run_reports(run, "paper", say=said.append)
    assert said == [
        "trained 20 episodes x 2 seeds in 3.3 s (compile 1.0 s)",
        f"mean TCR of the last 10 episodes: 3.00 [1.00, 5.00] ({MINMAX2})",
        "convergence to 90 % of the way to the final level (defined in summary.json, "
        "docs/training.md): episode 10 [1, 20] in 2 of 2 seeds",  # 10.5 rounds to even
        "greedy evaluation (per seed, the mean of its last 2 greedy evaluations (episodes 10 "
        "and 20); then over 2 seeds; mean ± sd):",
        "  task_reward 30.00 ± 14.14 | collisions 2.00 ± 1.41 | energy_used 0.00 ± 0.00 | "
        "time 35.00 ± 35.36 | salvaged 4.00 ± 1.41",
        f"wrote {tmp_path}/config.json, summary.json and learning_curves.png",
    ]
    assert calls == [("curves", run.metrics, tmp_path / "learning_curves.png",
                      {"window": 10, "evals": run.evaluations,
                       "title": training.learning_title("ddqn", "paper", 2, 10)})]
    written = json.loads((tmp_path / "summary.json").read_text())
    assert written["wall_s"] == 3.26 and written["episodes"] == 20
    assert written["final_tcr"]["mean"] == pytest.approx(3.0)
    assert written["convergence"]["per_seed"] == [1.0, 20.0]
    assert written["greedy_eval"]["evaluations"] == 2
    assert new.summary == written and new is not run and run.summary == summary
    assert new.metrics is run.metrics


def test_write_run_reports_of_one_apaa_seed_that_never_converges(tmp_path, monkeypatch):
    calls, said = [], []
    _fake_plots(monkeypatch, calls)
    monkeypatch.setattr(training, "episodes_to_fraction", lambda *a, **k: np.array([np.nan]))
    evals = eval_columns({"task_reward": [[3.0, 5.0]]}, [10, 20])
    summary = {"episodes": 20, "seeds": 1, "wall_s": 2.0, "compile_s": 0.5}
    run = dataclasses_replace(_run([[5.0] * 20], evals=evals, out_dir=tmp_path,
                                   config=NS(algo="apaa"), summary=summary),
                              state=NS(agent=NS(amend="AMEND")))
    training.write_run_reports(run, "paper", say=said.append)
    assert said == [
        "trained 20 episodes x 1 seed in 2.0 s (compile 0.5 s)",
        "mean TCR of the last 10 episodes: 5.00 (n=1) (one seed: no interval)",
        "convergence to 90 % of the way to the final level (defined in summary.json, "
        "docs/training.md): never",
        "greedy evaluation (per seed, the mean of its last 2 greedy evaluations (episodes 10 "
        "and 20); then over 1 seed):",
        "  task_reward 4.00 | collisions 0.00 | energy_used 0.00 | time 0.00 | salvaged 0.00",
        f"wrote {tmp_path}/summary.json and learning_curves.png",
        f"wrote {tmp_path}/tsm.md, tsm.csv (Table 1) and apam.md, apam.csv (Table 2)",
    ]
    assert calls[1] == ("tables", "AMEND", tmp_path)
    assert calls[0][3]["title"].startswith("APAA on 'paper', 1 seed: 10-episode moving average")


def dataclasses_replace(obj, **changes):
    import dataclasses

    return dataclasses.replace(obj, **changes)


def _metrics(**cols):
    return EpisodeMetrics(**{k: np.asarray(v) for k, v in cols.items()})


M2 = dict(tcr=[1.5, 2.5], task_reward=[10.0, 20.0], energy_used=[100.0, 200.0],
          collisions=[0, 1], time=[5.0, 6.0], salvaged=[3, 4])
SEED0 = {"tcr": 1.5, "task_reward": 10.0, "energy_used": 100.0, "collisions": 0, "time": 5.0,
         "salvaged": 3}
SEED1 = {"tcr": 2.5, "task_reward": 20.0, "energy_used": 200.0, "collisions": 1, "time": 6.0,
         "salvaged": 4}


def test_write_evaluation_writes_the_trajectory_figure_and_summary(tmp_path, monkeypatch):
    from apaa_jax.reports import plots

    titles = []
    monkeypatch.setattr(plots, "plot_trajectory",
                        lambda params, data, path, title: titles.append((params, data,
                                                                         Path(path), title)))
    data = {"initial": {}, "steps": [], "metrics": SEED1}
    ev = {"trajectory": data, "label": "greedy policy (eps = 0)", "best_seed": 1,
          "episodes": 40, "metrics": _metrics(**M2), "plain": None}
    result = NS(config=NS(algo="ddqn", num_seeds=2), env_params=NS(num_targets=5),
                meta={"scenario": "paper"}, out_dir=tmp_path)
    out = training.write_evaluation(result, ev)
    assert out == {"per_seed": [SEED0, SEED1], "best_seed": 1, "episodes": 40}
    assert json.loads((tmp_path / "eval_summary.json").read_text()) == out
    assert json.loads((tmp_path / "eval_best_trajectory.json").read_text()) == data
    nb = "\u00a0"
    assert titles == [(result.env_params, data, tmp_path / "eval_best.png",
                       "DDQN greedy policy (eps = 0), best of 2 seeds (seed 1) after 40 "
                       "episodes on 'paper':\n"
                       f"task reward 20.0, TCR 2.5, energy 200{nb}J, collisions 1, "
                       f"t{nb}={nb}6{nb}s, salvaged 4/5")]

    # The plain argmax's seeds come first; another directory; no scenario name.
    other = tmp_path / "other"
    other.mkdir()
    plain = _metrics(**{**M2, "tcr": [0.5, 0.25]})
    result.meta = {}
    out = training.write_evaluation(result, {**ev, "plain": plain}, run=other)
    assert list(out) == ["plain_q_argmax", "per_seed", "best_seed", "episodes"]
    assert out["plain_q_argmax"] == [{**SEED0, "tcr": 0.5}, {**SEED1, "tcr": 0.25}]
    assert json.loads((other / "eval_summary.json").read_text()) == out
    assert (other / "eval_best_trajectory.json").exists()
    assert titles[-1][2] == other / "eval_best.png"
    assert titles[-1][3].startswith("DDQN greedy policy (eps = 0), best of 2 seeds (seed 1) "
                                    "after 40 episodes:\n")


# A generalist's curve.csv: two seeds, two chunks; held-out columns of two sizes.
CURVE = {"iteration": np.array([1, 1, 2, 2]), "seed": np.array([0, 1, 0, 1]),
         "loss": np.array([9.0, 9.0, 9.0, 9.0]),
         "heldout_3x5_task_fraction": np.array([0.1, 0.2, 0.5, 0.7]),
         "heldout_3x5_salvage_rate": np.array([0.0, 0.0, 0.9, 1.3]),
         "heldout_2x3_task_fraction": np.array([0.3, 0.3, -0.1, 0.3])}


def _generalist(out_dir=None):
    config = NS(num_seeds=2, generalist=NS(eval_scenarios=100))
    summary = {"iterations": 2, "env_steps": 123456.0, "wall_s": 12.4, "compile_s": 3.6}
    return RunResult(config=config, env_params=None, state=None, metrics=CURVE, evaluations={},
                     summary=summary, out_dir=out_dir, trainer="generalist")


def _label(size):
    return f"per seed, greedy on the 100 held-out {size} scenarios after the last chunk"


def test_generalist_statistics_of_the_last_chunk_inside_zero_one():
    h = training.generalist_statistics(_generalist())["heldout"]
    assert list(h) == ["3x5", "2x3"] and list(h["3x5"]) == ["task_fraction", "salvage_rate"]
    assert h["3x5"]["task_fraction"] == approx(stat(0.6, 0.5, 0.7, 2, sd=0.2 / 2**0.5,
                                                    label=_label("3x5")))
    # 0.9 and 1.3: the mean 1.1 and the top are clipped to 1.
    assert h["3x5"]["salvage_rate"] == approx(stat(1.0, 0.9, 1.0, 2, sd=0.4 / 2**0.5,
                                                   label=_label("3x5")))
    # -0.1 and 0.3: the bottom is clipped to 0.
    assert h["2x3"]["task_fraction"] == approx(stat(0.1, 0.0, 0.3, 2, sd=0.4 / 2**0.5,
                                                    label=_label("2x3")))


def test_write_generalist_reports(tmp_path, monkeypatch):
    plotted, said = [], []

    def fake_plot(out, curve=None):
        plotted.append((out, curve))
        return out / "learning_curve.png"

    monkeypatch.setattr(training, "plot_generalist_run", fake_plot)
    run = _generalist(tmp_path)
    new = training.write_generalist_reports(run, say=said.append)
    assert said == [
        "trained 2 iterations x 2 seeds, 1.23e+05 env steps per seed in 12 s (compile 4 s)",
        f"held-out 3x5 task reward / max (greedy): 0.600 [0.500, 0.700] ({MINMAX2})",
        f"held-out 2x3 task reward / max (greedy): 0.100 [0.000, 0.300] ({MINMAX2})",
        f"wrote {tmp_path}/config.json, curve.csv, params.msgpack, summary.json and "
        f"learning_curve.png; use it with --policy run:{tmp_path}",
    ]
    assert plotted == [(tmp_path, CURVE)]
    written = json.loads((tmp_path / "summary.json").read_text())
    assert list(written) == ["iterations", "env_steps", "wall_s", "compile_s", "heldout"]
    assert written["heldout"]["3x5"]["task_fraction"]["mean"] == pytest.approx(0.6)
    assert new.summary == written and run.summary.get("heldout") is None


def _generalist_dir(tmp_path, config):
    (tmp_path / "config.json").write_text(json.dumps({"config": config, "scenario": {"s": 1}}))
    return tmp_path


def test_plot_generalist_run_reads_its_directory(tmp_path, monkeypatch):
    from apaa_jax.reports import plots

    calls = []
    monkeypatch.setattr(plots, "plot_generalist_curve",
                        lambda curve, refs, path, learner: calls.append((curve, refs, path,
                                                                         learner)))
    run = _generalist_dir(tmp_path, {"algo": "apaa"})
    (run / "references.json").write_text(json.dumps({"3x5": {"tcr": 1.5}}))
    assert training.plot_generalist_run(run, curve=CURVE) == run / "learning_curve.png"
    assert calls == [(CURVE, {"3x5": {"tcr": 1.5}}, run / "learning_curve.png", "APAA")]

    # Without an algo the learner is PPO; without a curve it is read from curve.csv.
    _generalist_dir(tmp_path, {})
    (run / "curve.csv").write_text("seed,episode,iteration,heldout_3x5_task_fraction\n"
                                   "0,4,1,0.25\n")
    assert training.plot_generalist_run(str(run), run / "x.png") == run / "x.png"
    curve, _, path, learner = calls[-1]
    assert (path, learner) == (run / "x.png", "PPO")
    assert list(curve) == ["seed", "episode", "iteration", "heldout_3x5_task_fraction"]
    assert curve["heldout_3x5_task_fraction"].tolist() == [0.25]


def test_plot_generalist_run_computes_missing_references(tmp_path, monkeypatch):
    from apaa_jax.env import scenario_io
    from apaa_jax.reports import plots
    from apaa_jax.training import config as config_mod
    from apaa_jax.training import generalist, generalist_loop

    log = []
    monkeypatch.setattr(plots, "plot_generalist_curve",
                        lambda curve, refs, path, learner: log.append(("plot", refs, learner)))
    monkeypatch.setattr(config_mod.TrainConfig, "from_dict", staticmethod(
        lambda d: NS(d=d, generalist=NS(eval_scenarios=7))))
    monkeypatch.setattr(scenario_io, "params_from_dict", lambda d: ("params", d))
    monkeypatch.setattr(generalist, "make_generalist_train",
                        lambda config, params: log.append(("make", config.d, params)) or "T")
    monkeypatch.setattr(generalist_loop, "heldout_batches",
                        lambda train, n: log.append(("batches", train, n)) or "B")
    monkeypatch.setattr(generalist_loop, "reference_metrics",
                        lambda batches: {"ref": batches})
    run = _generalist_dir(tmp_path, {"algo": "ddqn"})
    training.plot_generalist_run(run, curve=CURVE)
    assert json.loads((run / "references.json").read_text()) == {"ref": "B"}
    assert log == [("make", {"algo": "ddqn"}, ("params", {"s": 1})), ("batches", "T", 7),
                   ("plot", {"ref": "B"}, "DDQN")]


# ---------------------------------------------------------------- training: greedy programs


class _Final(NamedTuple):
    metrics: EpisodeMetrics


class _Traj(NamedTuple):
    x: object
    actions: object


def _fake_rollouts(monkeypatch, calls):
    """Fake episodes: seed ``s`` of agent state ``a`` scores TCR ``a`` (``-a`` for the plain
    argmax), its trajectory holds ``3 a`` and its "goal" term is ``10 a``."""
    from apaa_jax.analysis import terms
    from apaa_jax.env import trajectory
    from apaa_jax.play import evaluation, rollout

    def policy(agent, agent_state, greedy):
        calls.append(("policy", agent, greedy))
        return agent_state, greedy

    def fake_rollout(key, params, pol):
        calls.append(("rollout", params))
        a, greedy = pol
        tcr = -a if greedy is not None else a
        m = EpisodeMetrics(tcr=tcr, task_reward=2 * a, energy_used=a, collisions=a, time=a,
                           salvaged=a)
        return {"s0": a}, _Final(m), _Traj(3 * a, a)

    monkeypatch.setattr(evaluation, "agent_policy", policy)
    monkeypatch.setattr(rollout, "rollout", fake_rollout)
    monkeypatch.setattr(terms, "reward_terms",
                        lambda params, actions: {"goal": (-10 if params else 10) * actions})
    monkeypatch.setattr(trajectory, "trajectory_to_dict",
                        lambda s0, traj, sf: {"s0": float(s0["s0"]), "x": float(traj.x),
                                              "tcr": float(sf.metrics.tcr)})
    monkeypatch.setattr(training, "_EPISODE_PROGRAMS", {})


def _greedy_result(algo, plain):
    agent = NS(plain_greedy="PLAIN") if plain else NS()
    train = NS(env_params=0, agent=agent)
    state = NS(agent=jnp.array([1.0, 3.0, 2.0]), episodes=jnp.array([40, 40, 40]))
    return NS(train=train, state=state, config=NS(algo=algo))


def test_greedy_evaluation_of_an_apaa_run_with_the_plain_argmax(monkeypatch):
    calls, steps = [], []
    _fake_rollouts(monkeypatch, calls)
    out = training.greedy_evaluation(_greedy_result("apaa", True), advance=steps.append,
                                     with_plain_trajectory=True, with_terms=True)
    assert steps == [1, 1]
    assert out["best_seed"] == 1 and out["plain_best_seed"] == 0  # argmax of 1, 3, 2 / -1, -3, -2
    assert out["trajectory"] == {"s0": 3.0, "x": 9.0, "tcr": 3.0}
    assert out["plain_trajectory"] == {"s0": 1.0, "x": 3.0, "tcr": -1.0}
    assert out["episodes"] == 40 and out["label"] == "policy (amended argmax, eps = 0)"
    np.testing.assert_allclose(out["metrics"].tcr, [1.0, 3.0, 2.0])
    np.testing.assert_allclose(out["plain"].tcr, [-1.0, -3.0, -2.0])
    assert list(out["terms"]) == ["goal"] and list(out["plain_terms"]) == ["goal"]
    np.testing.assert_allclose(out["terms"]["goal"], [10.0, 30.0, 20.0])
    np.testing.assert_allclose(out["plain_terms"]["goal"], [10.0, 30.0, 20.0])
    assert isinstance(out["terms"]["goal"], np.ndarray)
    assert isinstance(out["plain_terms"]["goal"], np.ndarray)
    assert [c[2] for c in calls if c[0] == "policy"] == [None, "PLAIN"]  # traced once each
    assert [c[1] for c in calls if c[0] == "rollout"] == [0, 0]


def test_greedy_evaluation_of_a_plain_learner(monkeypatch):
    calls = []
    _fake_rollouts(monkeypatch, calls)
    out = training.greedy_evaluation(_greedy_result("ddqn", False))
    assert out["label"] == "greedy policy (eps = 0)" and out["plain"] is None
    assert out["best_seed"] == 1
    assert list(out) == ["metrics", "plain", "best_seed", "episodes", "label", "trajectory"]
    # The APAA networks without --with-plain-trajectory: no plain trajectory, no terms.
    calls.clear()
    out = training.greedy_evaluation(_greedy_result("apaa", True))
    assert list(out) == ["metrics", "plain", "best_seed", "episodes", "label", "trajectory"]
    assert out["plain"] is not None


def test_the_program_cache_keeps_the_newest_trainers(monkeypatch):
    monkeypatch.setattr(training, "_EPISODE_PROGRAMS", {})
    trains = [NS(env_params=None, agent=NS()) for _ in range(10)]
    first = training._episodes_program(trains[0], False, False)
    assert training._episodes_program(trains[0], False, False) is first
    assert training._episodes_program(trains[0], False, True) is not first
    for t in trains[1:8]:
        training._episodes_program(t, False, False)
    training._episodes_program(trains[0], False, False)  # trains[0] is the newest again
    training._episodes_program(trains[8], False, False)  # 9 trainers: the oldest goes
    cache = training._EPISODE_PROGRAMS
    assert len(cache) == training.EPISODE_PROGRAM_TRAINERS == 8
    assert id(trains[1]) not in cache and list(cache)[-2:] == [id(trains[0]), id(trains[8])]
    assert training._episodes_program(trains[0], False, False) is first
    # An entry under a reused id but of another trainer is not this trainer's.
    cache[id(trains[9])] = (trains[0], {(False, False): first})
    assert training._episodes_program(trains[9], False, False) is not first
    assert cache[id(trains[9])][0] is trains[9]


# ---------------------------------------------------------------- study


class _StudyRun:
    """What :func:`study.study_statistics` reads of a run: ``curves`` and ``evaluations``."""

    def __init__(self, tcr, task, evals):
        self._curves = {"tcr": np.asarray(tcr, float), "task_reward": np.asarray(task, float)}
        self.evaluations = evals

    def curves(self, column):
        c = self._curves[column]
        return np.arange(1, c.shape[1] + 1), c


# 20 episodes: final window 10, moving average 10, settling band 0.1 of the distance travelled.
# Seed 0: ten 0s, nine 10s and a 20: start 0, final (90 + 20) / 10 = 11, band 1.1; the moving
# average of episode 19 is 9 (outside), of episode 20 it is 11: settled at the last episode.
# Seed 1: flat at 4, settled at episode 1.
LATE = [0.0] * 10 + [10.0] * 9 + [20.0]
EVAL_EPISODES = [4, 8, 12, 16, 20]
STUDY_EVALS = eval_columns({"task_reward": [[1, 2, 3, 4, 5], [5, 5, 5, 5, 5]],
                            "tcr": [[0, 0, 0, 0, -8], [2, 2, 2, 2, 2]],
                            "collisions": [[1, 1, 1, 1, 1], [0, 0, 0, 0, 4]]}, EVAL_EPISODES)
STUDY_BOUNDS = {**training.metric_bounds(PARAMS), "task_reward": (0.0, 40.0)}
SETTLE = ("first episode from which the 10-episode moving average of TCR stays, to the end of "
          "the run, within ± 10 % of the distance the curve travelled (from the mean of its first "
          "10 episodes to its final level, the mean of the last 10 episodes) around that final "
          "level; 'never' if it is outside the band at the last episode")


def _study_runs():
    a = _StudyRun([LATE, [4.0] * 20], [[30.0] * 20, [50.0] * 20], STUDY_EVALS)
    b = _StudyRun([[20.0] * 20, [20.0] * 20], [[1.0] * 20, [1.0] * 20], STUDY_EVALS)
    return {"A": a, "B": b}


def test_study_statistics_of_two_values_by_hand():
    stats = study.study_statistics(("A", "B"), _study_runs(), STUDY_BOUNDS)
    assert list(stats) == ["values", "per_value", "best_value", "windows", "definitions",
                           "references"]
    assert stats["values"] == ["A", "B"] and stats["best_value"] == "B"  # final TCR 20 > 7.5
    assert stats["references"] == {}
    a = stats["per_value"]["A"]
    assert list(a) == [k for k, _ in study.QUANTITIES]
    assert a["final_tcr"] == approx(stat(7.5, 4.0, 11.0, 2, sd=7 / 2**0.5, per_seed=[11.0, 4.0]))
    # 30 and 50 with at most 40 possible: the mean 40 and the top stay at 40.
    assert a["final_task_reward"] == approx(stat(40.0, 30.0, 40.0, 2, sd=20 / 2**0.5,
                                                 per_seed=[30.0, 50.0]))
    # The last 4 evaluations: task reward 3.5 and 5, TCR -2 and 2, collisions 1 and 1.
    assert a["eval_task_reward"] == approx(stat(4.25, 3.5, 5.0, 2, sd=1.5 / 2**0.5,
                                                per_seed=[3.5, 5.0]))
    assert a["eval_tcr"] == approx(stat(0.0, -2.0, 2.0, 2, sd=8**0.5, per_seed=[-2.0, 2.0]))
    assert a["eval_collisions"] == approx(stat(1.0, 1.0, 1.0, 2, sd=0.0, per_seed=[1.0, 1.0]))
    assert a["convergence"] == approx(stat(10.5, 1.0, 20.0, 2, sd=19 / 2**0.5,
                                           per_seed=[20.0, 1.0], converged=2, seeds=2))
    b = stats["per_value"]["B"]
    assert b["final_tcr"]["per_seed"] == [20.0, 20.0]
    assert b["final_task_reward"]["mean"] == 1.0
    assert b["convergence"]["per_seed"] == [1.0, 1.0]
    assert stats["windows"] == {"episodes": 20, "final_episodes": 10, "smoothing_episodes": 10,
                                "evaluations": 4, "evaluation_episodes": [8, 12, 16, 20],
                                "settle_band": 0.1}
    assert stats["definitions"] == {
        "final_tcr": "per seed, the mean TCR of the last 10 episodes of training",
        "final_task_reward": "per seed, the mean task reward of the last 10 episodes of training",
        "eval_task_reward": "per seed, the mean task reward of its last 4 greedy evaluations "
                            "(episodes 8, 12, 16 and 20) (eps = 0)",
        "eval_tcr": "the same of TCR", "eval_collisions": "the same of collisions",
        "convergence": SETTLE}


def test_study_statistics_keeps_unsettled_seeds_as_none(monkeypatch):
    seen = []

    def fake(episodes, curves, band, last, window):
        seen.append((episodes[0], episodes[-1], curves.shape, band, last, window))
        return np.array([np.nan, 3.0])

    monkeypatch.setattr(study, "episodes_to_settle", fake)
    refs = {"random": {"tcr": 1.0, "task_reward": 2.0}}
    stats = study.study_statistics(["A", "B"], _study_runs(), STUDY_BOUNDS, refs)
    assert seen == [(1, 20, (2, 20), 0.1, 10, 10)] * 2
    conv = stats["per_value"]["A"]["convergence"]
    assert conv == approx(stat(3.0, 3.0, 3.0, 1, per_seed=[None, 3.0], converged=1, seeds=2))
    assert stats["references"] == refs and stats["references"] is not refs


def test_study_statistics_refuses_runs_of_other_lengths():
    runs = _study_runs()
    runs["B"] = _StudyRun([[1.0] * 10], [[1.0] * 10], STUDY_EVALS)
    with pytest.raises(ValueError) as err:
        study.study_statistics(["A", "B"], runs, STUDY_BOUNDS)
    assert str(err.value) == ("value 'B' ran 10 episodes, the first value 20: a study compares "
                              "runs of one length")


STUDY_SETTINGS = {"param": "eta", "values": ["0.2", "0.5"], "algo": "apaa", "scenario": "paper",
                  "seed": 7, "seeds": 2, "episodes": 40, "envs": 4, "set": ["lr=0.01"],
                  "auvs": 3, "targets": 5}


def test_regenerate_command_quotes_and_adds_the_random_size():
    assert study.regenerate_command(STUDY_SETTINGS) == (
        "python experiments/run.py study --algo apaa --param eta --values 0.2 0.5 --scenario "
        "paper --seed 7 --seeds 2 --episodes 40 --envs 4 --out DIR --set lr=0.01")
    odd = {**STUDY_SETTINGS, "values": ["a b", "c"], "scenario": "random", "set": None}
    assert study.regenerate_command(odd) == (
        "python experiments/run.py study --algo apaa --param eta --values 'a b' c --scenario "
        "random --seed 7 --seeds 2 --episodes 40 --envs 4 --out DIR --auvs 3 --targets 5")
    spaced = {**STUDY_SETTINGS, "scenario": "my file.json", "set": ["x=1 2", "y=3"]}
    assert study.regenerate_command(spaced).endswith(
        "--scenario 'my file.json' --seed 7 --seeds 2 --episodes 40 --envs 4 --out DIR "
        "--set 'x=1 2' --set y=3")


def _two(mean, lo, hi):
    return stat(mean, lo, hi, 2)


def _study_stats():
    conv = {**_two(12.0, 10.0, 14.0), "converged": 2, "seeds": 2}
    one = {**stat(20.0, 20.0, 20.0, 1), "converged": 1, "seeds": 2}
    pv = {"0.2": {"final_tcr": _two(10.04, 8.0, 12.0), "final_task_reward": _two(50, 40, 60),
                  "eval_tcr": _two(9.0, 8.5, 9.5), "eval_task_reward": _two(45, 44, 46),
                  "eval_collisions": _two(0.5, 0.0, 1.0), "convergence": conv},
          "0.5": {"final_tcr": _two(11.0, 10.0, 12.0), "final_task_reward": _two(51, 41, 61),
                  "eval_tcr": _two(9.25, 8.75, 9.75), "eval_task_reward": _two(46, 45, 47),
                  "eval_collisions": _two(0.25, 0.0, 0.5), "convergence": one}}
    return {"values": ["0.2", "0.5"], "per_value": pv, "best_value": "0.5",
            "windows": {"episodes": 40, "smoothing_episodes": 20},
            "definitions": {"final_tcr": "D1", "final_task_reward": "D2",
                            "eval_task_reward": "D3", "convergence": "D4"},
            "references": {"random": {"tcr": -1.26, "task_reward": 3.0, "how": "random: uniform"},
                           "greedy (best allocator)": {"tcr": 5.0, "task_reward": 60.0,
                                                       "collisions": 0.333, "how": "greedy: b"}}}


def _study_tail(param):
    return ["", "## Figure", "", "![study](study.png)", "",
            f"`study.png`: final TCR, greedy-eval task reward and convergence episode against "
            f"`{param}`, with the intervals above as error bars and the reference policies as "
            "horizontal lines.", ""]


def test_study_report_lines():
    text = study.render_report(STUDY_SETTINGS, _study_stats())
    assert text.split("\n") == [
        "# Study of `eta`: APAA on the 'paper' scenario",
        "",
        "2 values of `eta`, each trained with the same 2 seeds (base seed 7) x 40 episodes, E = 4 "
        "episodes per iteration, overrides ['lr=0.01'] for every value. Every number below was "
        "produced by this study.",
        "",
        "Regenerate with:",
        "",
        "```bash",
        "python experiments/run.py study --algo apaa --param eta --values 0.2 0.5 --scenario "
        "paper --seed 7 --seeds 2 --episodes 40 --envs 4 --out DIR --set lr=0.01",
        "```",
        "",
        "## Results",
        "",
        "Definitions (windows from the run's length, 40 episodes per seed; curves read with the "
        "20-episode moving average):",
        "",
        "- **final TCR**: D1.",
        "- **final task reward**: D2.",
        "- **greedy-eval task reward**: D3; **greedy-eval TCR** and **collisions**: the same of "
        "TCR and collisions.",
        "- **convergence episode**: D4. The episode is averaged over the seeds that converged; "
        "(k/2) says how many did.",
        "",
        f"Each cell: mean over seeds [interval]. Intervals: {MINMAX2}; one seed: no interval; "
        + CLIPPED,
        "",
        "| eta | final TCR | final task reward | greedy-eval TCR | greedy-eval task reward | "
        "greedy-eval collisions | convergence episode (seeds converged/2) |",
        "|---|---:|---:|---:|---:|---:|---:|",
        "| 0.2 | 10.0 [8.0, 12.0] | 50.0 [40.0, 60.0] | 9.0 [8.5, 9.5] | 45.0 [44.0, 46.0] | "
        "0.50 [0.00, 1.00] | 12 [10, 14] (2/2) |",
        "| 0.5 (best final TCR) | 11.0 [10.0, 12.0] | 51.0 [41.0, 61.0] | 9.2 [8.8, 9.8] | "
        "46.0 [45.0, 47.0] | 0.25 [0.00, 0.50] | 20 (1/2) |",
        "| reference: random | -1.3 | 3.0 | -1.3 | 3.0 | — | — |",
        "| reference: greedy (best allocator) | 5.0 | 60.0 | 5.0 | 60.0 | 0.33 | — |",
        "",
        "Reference rows are policies that do not learn, played on the same scenario: their TCR "
        "and task reward of an episode stand in every reward column. random: uniform; "
        "greedy: b.",
        *_study_tail("eta"),
    ]


def test_study_report_of_one_value_without_overrides_or_references():
    stats = _study_stats()
    stats["values"] = ["0.5"]
    stats["per_value"] = {"0.5": stats["per_value"]["0.5"]}
    del stats["references"]
    settings = {**STUDY_SETTINGS, "param": "lr", "values": ["0.5"], "scenario": "random",
                "set": None, "algo": "ddqn", "seeds": 3}
    lines = study.render_report(settings, stats).split("\n")
    assert lines[0] == "# Study of `lr`: DDQN on the 'random' scenario"
    assert lines[2] == ("1 values of `lr`, each trained with the same 3 seeds (base seed 7) x "
                        "40 episodes, E = 4 episodes per iteration. Every number below was "
                        "produced by this study.")
    assert lines[7] == ("python experiments/run.py study --algo ddqn --param lr --values 0.5 "
                        "--scenario random --seed 7 --seeds 3 --episodes 40 --envs 4 --out DIR "
                        "--auvs 3 --targets 5")
    assert lines[17] == ("- **convergence episode**: D4. The episode is averaged over the seeds "
                         "that converged; (k/3) says how many did.")
    assert lines[21:] == [
        "| lr | final TCR | final task reward | greedy-eval TCR | greedy-eval task reward | "
        "greedy-eval collisions | convergence episode (seeds converged/3) |",
        "|---|---:|---:|---:|---:|---:|---:|",
        "| 0.5 | 11.0 [10.0, 12.0] | 51.0 [41.0, 61.0] | 9.2 [8.8, 9.8] | "
        "46.0 [45.0, 47.0] | 0.25 [0.00, 0.50] | 20 (1/2) |",
        *_study_tail("lr"),
    ]


def test_study_report_of_a_reference_without_how_and_a_never_converged_value():
    stats = _study_stats()
    stats["references"] = {"r": {"tcr": 1.0, "task_reward": 2.0}}
    stats["per_value"]["0.2"]["convergence"] = {**stat(float("nan"), float("nan"), float("nan"),
                                                       0), "converged": 0, "seeds": 2}
    lines = study.render_report({**STUDY_SETTINGS, "set": []}, stats).split("\n")
    assert lines[2].endswith("E = 4 episodes per iteration. Every number below was produced "
                             "by this study.")
    assert lines[7].endswith("--out DIR")
    assert lines[23].endswith("| 0.50 [0.00, 1.00] | never (0/2) |")
    assert lines[25:29] == [
        "| reference: r | 1.0 | 2.0 | 1.0 | 2.0 | — | — |", "",
        "Reference rows are policies that do not learn, played on the same scenario: their TCR "
        "and task reward of an episode stand in every reward column.", ""]  # no "how": no ". ."


# ---------------------------------------------------------------- generalize


def test_summarise_over_scenarios_with_the_first_k_and_bounds():
    # Two seeds on three scenarios. TCR by scenario 2, 4, 6; task reward 15, 25, 35 with at
    # most 20 possible.
    per_seed = [{"tcr": np.array([1.0, 3.0, 5.0]), "task_reward": np.array([10.0, 20.0, 30.0])},
                {"tcr": np.array([3.0, 5.0, 7.0]), "task_reward": np.array([20.0, 30.0, 40.0])}]
    out = generalize.summarise(per_seed, first=2, bounds={"task_reward": (0.0, 20.0)})
    assert list(out) == ["first_k", "tcr", "task_reward"]
    # The first 2 scenarios: TCR (1 + 3 + 3 + 5) / 4, task reward (10 + 20 + 20 + 30) / 4.
    assert out["first_k"] == {"tcr": 3.0, "task_reward": 20.0}
    # seed_sd: the population sd of the seeds' means (3 and 5; 20 and 30).
    assert out["tcr"] == approx(stat(4.0, 2.0, 6.0, 3, sd=2.0, over="scenarios", seed_sd=1.0))
    # The interval and the mean are clipped to the bound: the plain mean over scenarios, 25,
    # is past the 20 possible, so the mean is 20, the interval's top.
    assert out["task_reward"] == approx(stat(20.0, 15.0, 20.0, 3, sd=10.0, over="scenarios",
                                             seed_sd=5.0))
    low = generalize.summarise(per_seed, bounds={"tcr": (5.0, 100.0)})["tcr"]
    assert (low["mean"], low["lo"]) == (5.0, 5.0)  # mean 4 below the floor 5


def test_summarise_one_scenario_is_over_seeds_or_one_run():
    two = generalize.summarise([{"tcr": np.array([2.0])}, {"tcr": np.array([4.0])}])
    assert two == {"tcr": approx(stat(3.0, 2.0, 4.0, 2, sd=2**0.5, over="seeds", seed_sd=1.0))}
    one = generalize.summarise([{"tcr": np.array([2.0]), "task_reward": np.array([5.0])}],
                               first=1)
    assert one["first_k"] == {"tcr": 2.0, "task_reward": 5.0}
    assert one["tcr"] == approx(stat(2.0, 2.0, 2.0, 1, over="runs", seed_sd=None))


def test_summarise_unbounded_by_default():
    out = generalize.summarise([{"tcr": np.array([-3.0, -5.0])}])
    assert out["tcr"] == approx(stat(-4.0, -5.0, -3.0, 2, sd=2**0.5, over="scenarios",
                                     seed_sd=None))


# Two scenarios of 2 AUVs and 3 targets (emergency 1 and 2 each): max task reward 6 and 12;
# 100 steps of 0.5 s and 80 of 1 s.
BATCH = NS(scenario=NS(auv_pos=np.zeros((2, 2, 2)), target_pos=np.zeros((2, 3, 2)),
                       target_emergency=np.array([[1.0, 1, 1], [2.0, 2, 2]])),
           max_steps=np.array([100, 80]), dt=np.array([0.5, 1.0]))
BATCH_METRICS = dict(tcr=[4.0, 2.0], task_reward=[6.0, 6.0], energy_used=[10.0, 20.0],
                     collisions=[0, 2], time=[5.0, 7.0], salvaged=[3, 0])


def test_bounds_of_a_batch_take_the_loosest_scenario():
    assert generalize.bounds_of(BATCH) == {
        "salvage_rate": (0.0, 1.0), "task_fraction": (0.0, 1.0), "task_reward": (0.0, 12.0),
        "tcr": (-INF, INF), "energy_used": (0.0, INF), "collisions": (0.0, INF),
        "time": (0.0, 80.0)}


def test_per_episode_adds_the_normalised_metrics():
    out = generalize.per_episode(_metrics(**BATCH_METRICS), BATCH)
    assert {k: v.tolist() for k, v in out.items()} == {
        "salvage_rate": [1.0, 0.0], "task_fraction": [1.0, 0.5], "task_reward": [6.0, 6.0],
        "tcr": [4.0, 2.0], "energy_used": [10.0, 20.0], "collisions": [0.0, 2.0],
        "time": [5.0, 7.0]}


def test_plans_of_average_the_first_scenarios(monkeypatch):
    calls = []

    def fake(scenario, width, progress=False):
        s = float(scenario["x"])
        calls.append((s, width, progress))
        return {"tcr": s, "task_reward": 10 * s, "search_s": 0.5}

    monkeypatch.setattr(generalize, "yardstick", fake)
    sets = {"heldout": {"x": np.array([1.0, 2.0, 3.0])}, "paper": {"x": np.array([7.0])}}
    plans = generalize.plans_of(sets, 8, {"heldout": 2, "paper": 1})
    assert plans == {"heldout": {"width": 8, "scenarios": 2, "tcr": 1.5, "task_reward": 15.0,
                                 "search_s": 1.0},
                     "paper": {"width": 8, "scenarios": 1, "tcr": 7.0, "task_reward": 70.0,
                               "search_s": 0.5}}
    assert calls == [(1.0, 8, False), (2.0, 8, False), (7.0, 8, False)]
    generalize.plans_of({"heldout": sets["heldout"]}, 4, {"heldout": 1}, progress=True)
    assert calls[3:] == [(1.0, 4, True)]


def test_evaluate_baseline_summarises_one_run_per_set(monkeypatch):
    from apaa_jax.play import evaluation

    seen = []

    def fake(policy, batch):
        seen.append((policy, batch))
        return _metrics(**BATCH_METRICS)

    monkeypatch.setattr(evaluation, "evaluate_jit", fake)
    out = generalize.evaluate_baseline("POL", {"heldout": BATCH}, {"heldout": 1},
                                       {"heldout": {"tcr": (-INF, 3.5)}})
    assert seen == [("POL", BATCH)]
    h = out["heldout"]
    assert list(h) == ["first_k", "salvage_rate", "task_fraction", "task_reward", "tcr",
                       "energy_used", "collisions", "time", "eval_s"]
    assert h["first_k"] == {"tcr": 4.0, "task_reward": 6.0}
    assert h["salvage_rate"] == approx(stat(0.5, 0.0, 1.0, 2, sd=0.5**0.5, over="scenarios",
                                            seed_sd=None))
    assert h["tcr"] == approx(stat(3.0, 2.0, 3.5, 2, sd=2**0.5, over="scenarios", seed_sd=None))
    assert h["task_fraction"]["mean"] == 0.75
    assert 0.0 <= h["eval_s"] < 60.0


def test_evaluate_learner_plays_every_seed_and_the_plain_argmax(monkeypatch):
    from apaa_jax.play import evaluation

    def policy(agent, agent_state, greedy):
        return agent_state, greedy

    def batch_metrics(pol, batch):
        a, greedy = pol
        sign = -1.0 if greedy is not None else 1.0
        scale = jnp.asarray(batch.scenario.target_emergency[:, 0])  # 1, 2
        z = jnp.zeros(2)
        return EpisodeMetrics(tcr=sign * a * scale, task_reward=z + 3.0, energy_used=z,
                              collisions=z, time=z, salvaged=z + 3.0)

    monkeypatch.setattr(evaluation, "agent_policy", policy)
    monkeypatch.setattr(evaluation, "evaluate_batch", batch_metrics)
    result = NS(train=NS(agent=NS(plain_greedy="PLAIN")), config=NS(algo="apaa", num_seeds=2),
                state=NS(agent=jnp.array([1.0, 3.0])))
    out = generalize.evaluate_learner(result, {"heldout": BATCH}, {"heldout": 1},
                                      {"heldout": {}})
    assert list(out) == ["apaa", "apaa-plain"] and list(out["apaa"]) == ["heldout"]
    # Seeds 1 and 3 on scales 1 and 2: TCR [1, 2] and [3, 6]; by scenario 2 and 4; seed means
    # 1.5 and 4.5; the first scenario's mean (1 + 3) / 2.
    h = out["apaa"]["heldout"]
    assert h["tcr"] == approx(stat(3.0, 2.0, 4.0, 2, sd=2**0.5, over="scenarios", seed_sd=1.5))
    assert h["first_k"] == {"tcr": 2.0, "task_reward": 3.0}
    assert h["salvage_rate"]["mean"] == 1.0 and h["task_fraction"]["mean"] == 0.375
    p = out["apaa-plain"]["heldout"]
    assert p["tcr"] == approx(stat(-3.0, -4.0, -2.0, 2, sd=2**0.5, over="scenarios",
                                   seed_sd=1.5))
    ddqn = NS(train=NS(agent=NS()), config=NS(algo="ddqn", num_seeds=1),
              state=NS(agent=jnp.array([2.0])))
    out = generalize.evaluate_learner(ddqn, {"paper": BATCH}, {"paper": 0}, {"paper": {}})
    assert list(out) == ["ddqn"] and "first_k" not in out["ddqn"]["paper"]
    assert out["ddqn"]["paper"]["tcr"]["mean"] == 3.0  # TCR 2 and 4


def test_scenario_sets_add_the_paper_scenario_as_a_batch_of_one(monkeypatch):
    from apaa_jax.play import evaluation

    monkeypatch.setattr(evaluation, "heldout_keys", lambda n: f"keys{n}")
    monkeypatch.setattr(evaluation, "scenario_batch", lambda template, keys: (template, keys))
    assert generalize.scenario_sets("T", 5) == {"heldout": ("T", "keys5")}
    sets = generalize.scenario_sets("T", 3, paper={"a": np.array([1.0, 2.0])})
    assert list(sets) == ["heldout", "paper"] and sets["heldout"] == ("T", "keys3")
    assert sets["paper"]["a"].shape == (1, 2) and sets["paper"]["a"].tolist() == [[1.0, 2.0]]


def test_baselines_and_methods_in_table_order():
    assert generalize.baselines() == ["random", "random-macro", "heading", "greedy", "assign",
                                      "coalition"]
    assert generalize.baselines(["learned", "greedy", "heading", "run:x"]) == [
        "random", "random-macro", "heading", "greedy", "assign", "coalition", "learned", "run:x"]
    block = {"greedy": 1, "apaa-plain": 2, "random-macro": 3, "ddqn": 4, "per": 5, "x": 6,
             "ppo": 7}
    assert generalize.methods_of(block) == ["apaa-plain", "ddqn", "per", "ppo", "greedy",
                                            "random-macro", "x"]


def test_cell_is_the_mean_and_interval():
    assert generalize.cell(stat(0.8123, 0.79, 0.834, 5), 3, "salvage_rate") == \
        "0.812 [0.790, 0.834]"
    assert generalize.cell(stat(400.4, 400.4, 400.4, 1), 0) == "400 (n=1)"


def _g(mean, lo, hi, n=50, over="scenarios", first=None):
    out = stat(mean, lo, hi, n, over=over)
    if first:
        out["first_k"] = {"tcr": first[0], "task_reward": first[1]}
    return out


def _method(salvage, first=None, n=50, over="scenarios"):
    """A method's summary: salvage ``(mean, lo, hi)``, fixed other columns."""
    out = {"salvage_rate": _g(*salvage, n=n, over=over), "task_fraction": _g(0.75, 0.7, 0.8, n=n,
                                                                             over=over),
           "energy_used": _g(400.0, 380.0, 420.0, n=n, over=over),
           "collisions": _g(0.5, 0.25, 0.75, n=n, over=over),
           "time": _g(17.5, 16.0, 19.0, n=n, over=over)}
    if n == 1:
        out = {k: {**v, "lo": v["mean"], "hi": v["mean"]} for k, v in out.items()}
    if first:
        out["first_k"] = {"tcr": first[0], "task_reward": first[1]}
    return out


G_SETTINGS = {"command": "generalize", "episodes": 100, "envs": 4, "seeds": 2, "seed": 0,
              "algos": ["apaa"], "heldout": 50, "sizes": ["3x5", "2x3"], "set": ["lr=0.01"],
              "plan_width": 8, "plan_scenarios": 5, "policy": ["learned"]}
HEAD = "| method | salvage rate | task reward / max | energy [J] | collisions | time [s]"
REST = " | 0.750 [0.700, 0.800] | 400 [380, 420] | 0.50 [0.25, 0.75] | 17.5 [16.0, 19.0] |"
T50 = "Intervals: 95 % Student-t interval of the mean over 50 scenarios; " + CLIPPED


def _intro(command):
    return [
        "# Generalization to held-out random scenarios",
        "",
        "Each learner trained 2 seeds x 100 episodes (E = 4) on random scenarios (the ranges of "
        "Sec. 6.1), a new one at every episode reset; then every learner (greedy, eps = 0) and "
        "every allocator played the same 50 held-out random scenarios (a key chain training "
        "never uses) and the paper scenario.",
        "Each cell: the mean and its interval [lo, hi], over scenarios of the seed-averaged "
        "value (on the one paper scenario: over seeds), clipped to what is possible; each "
        "table's note says which interval. `-plain` = the APAA networks' plain Q argmax, "
        "without the amendment. `random` and `heading` are the floor; `learned` is the shipped "
        "generalist.",
        "",
        "```bash",
        command,
        "```",
    ]


def test_generalize_report_of_two_sizes_with_plans_and_training():
    first = {"size": "3x5",
             "results": {"heldout": {"greedy": _method((0.6, 0.55, 0.65), (-5.0, 110.0)),
                                     "apaa": _method((0.8, 0.7, 0.9), (45.0, 90.0))},
                         "paper": {"apaa": _method((1.0, 0.8, 1.0), n=2, over="seeds"),
                                   "greedy": _method((0.6, 0.6, 0.6), n=1, over="runs")}},
             "plans": {"heldout": {"width": 8, "scenarios": 5, "tcr": 50.0,
                                   "task_reward": 100.0, "search_s": 12.4}},
             "training": {"apaa": {"wall_s": 12.4, "compile_s": 3.6}}}
    second = {"size": "2x3", "results": {"heldout": {"apaa": _method((0.9, 0.85, 0.95))}},
              "plans": {}, "training": {}}
    text = generalize.render_report(G_SETTINGS, [first, second])
    assert text.split("\n") == _intro(
        "python experiments/run.py generalize --episodes 100 --seeds 2 --envs 4 --seed 0 "
        "--heldout 50 --sizes 3x5 2x3 --plan-width 8 --plan-scenarios 5 --out DIR --algos apaa "
        "--set lr=0.01 --policy learned") + [
        "",
        "## 50 held-out 3x5 scenarios",
        "",
        HEAD + " | share of plan TCR | share of plan task reward |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
        "| apaa | 0.800 [0.700, 0.900]" + REST + " 0.90 | 0.90 |",
        "| greedy | 0.600 [0.550, 0.650]" + REST + " -0.10 (below 0) | 1.10 (above plan) |",
        "",
        T50,
        "",
        "Optimality gap: shares of the best plans found by beam search (`plan`, width 8, one "
        "search per objective) on the first 5 scenarios of this set: mean plan TCR 50.0, task "
        "reward 100.0 (12 s of search). Ratios of means over those scenarios.",
        "",
        "## the paper scenario",
        "",
        HEAD + " |",
        "|---|---:|---:|---:|---:|---:|",
        "| apaa | 1.000 [0.800, 1.000]" + REST,
        "| greedy | 0.600 (n=1) | 0.750 (n=1) | 400 (n=1) | 0.50 (n=1) | 17.5 (n=1) |",
        "",
        "one run: no interval.",
        "",
        f"Intervals: {MINMAX2}; " + CLIPPED,
        "",
        "Training cost (3x5): APAA 12 s (compile 4 s) for 2 seeds together.",
        "",
        "## 50 held-out 2x3 scenarios",
        "",
        HEAD + " |",
        "|---|---:|---:|---:|---:|---:|",
        "| apaa | 0.900 [0.850, 0.950]" + REST,
        "",
        T50,
        "",
        "## Salvage rate by scenario size (held-out)",
        "",
        "| method | 3x5 | 2x3 |",
        "|---|---:|---:|",
        "| apaa | 0.800 [0.700, 0.900] | 0.900 [0.850, 0.950] |",
        "| greedy | 0.600 [0.550, 0.650] | — |",
        "",
        "![held-out and paper scenario](generalization.png)",
        "",
    ]


def test_generalize_report_of_one_size_with_a_one_scenario_plan():
    settings = {k: v for k, v in G_SETTINGS.items() if k != "policy"}
    settings.update(algos=list(generalize.ORDER), set=[], sizes=["3x5"], plan_width=4)
    block = {"size": "3x5",
             "results": {"heldout": {"ddqn": _method((0.5, 0.4, 0.6))},
                         "paper": {"ddqn": _method((0.5, 0.5, 0.5), (3.0, 10.0), n=1,
                                                   over="runs")}},
             "plans": {"paper": {"width": 4, "scenarios": 1, "tcr": 0.0, "task_reward": 20.0,
                                 "search_s": 1.6}},
             "training": {"ddqn": {"wall_s": 1.0, "compile_s": 0.4},
                          "ppo": {"wall_s": 2.5, "compile_s": 1.5}}}
    lines = generalize.render_report(settings, [block]).split("\n")
    assert lines[6] == ("python experiments/run.py generalize --episodes 100 --seeds 2 --envs 4 "
                        "--seed 0 --heldout 50 --sizes 3x5 --plan-width 4 --plan-scenarios 5 "
                        "--out DIR")
    assert lines[8:] == [
        "", "## 50 held-out 3x5 scenarios", "", HEAD + " |", "|---|---:|---:|---:|---:|---:|",
        "| ddqn | 0.500 [0.400, 0.600]" + REST, "", T50,
        "", "## the paper scenario", "",
        HEAD + " | share of plan TCR | share of plan task reward |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
        "| ddqn | 0.500 (n=1) | 0.750 (n=1) | 400 (n=1) | 0.50 (n=1) | 17.5 (n=1) | — | 0.50 |",
        "", "one run: no interval.",
        "", "Optimality gap: shares of the best plans found by beam search (`plan`, width 4, one "
        "search per objective) on the one scenario of this set: mean plan TCR 0.0, task reward "
        "20.0 (2 s of search). Ratios of means over those scenarios.",
        "", "Training cost (3x5): DDQN 1 s (compile 0 s), PPO 2 s (compile 2 s) for 2 seeds "
        "together.",
        "", "![held-out and paper scenario](generalization.png)", "",
    ]


def test_the_generalization_figure(tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figures = []
    monkeypatch.setattr(plt, "close", figures.append)  # keep the figure to read it
    size = {"size": "3x5",
            "results": {"heldout": {"greedy": _method((0.6, 0.55, 0.65)),
                                    "apaa": _method((0.8, 0.7, 0.9))},
                        "paper": {"apaa": _method((1.0, 0.8, 1.0), n=2, over="seeds")}}}
    path = tmp_path / "g.png"
    generalize.plot_generalization(size, path)
    (fig,) = figures
    assert path.read_bytes()[16:24] == (1320).to_bytes(4, "big") + (462).to_bytes(4, "big")
    assert tuple(fig.get_size_inches()) == pytest.approx((12.0, 4.2))
    assert fig.get_suptitle() == (
        "3x5 scenarios, greedy policies: mean and interval, clipped to [0, 1] (heldout: 95 % t "
        "interval, 50 scenarios; paper: min-max, 2 seeds)")
    assert fig._suptitle.get_fontsize() == 9
    left, right = fig.axes
    assert (left.get_ylabel(), right.get_ylabel()) == ("salvage rate", "task reward / maximum")
    for ax, means, tops in ((left, [0.8, 0.6, 1.0], [0.9, 0.65, 1.0]),
                            (right, [0.75, 0.75, 0.75], [0.8, 0.8, 0.8])):
        assert ax.get_ylim() == pytest.approx((0.0, 1.05))
        labels = ax.get_xticklabels()
        assert [lab.get_text() for lab in labels] == ["apaa", "greedy"]
        assert list(ax.get_xticks()) == [0, 1]
        assert {(lab.get_rotation(), lab.get_ha(), lab.get_fontsize()) for lab in labels} == {
            (30.0, "right", 8.0)}
        # Bars: methods apaa, greedy on held-out at -0.2, 0.8; apaa on the paper at 0.2;
        # each 0.4 wide (0.8 / 2 sets).
        bars = ax.patches
        assert [round(b.get_x() + b.get_width() / 2, 9) for b in bars] == [-0.2, 0.8, 0.2]
        assert [b.get_width() for b in bars] == pytest.approx([0.4] * 3)
        assert [b.get_height() for b in bars] == pytest.approx(means)
        caps = [line for line in ax.lines if line.get_marker() == "_"]
        assert len(caps) == 4 and caps[0].get_markersize() == pytest.approx(6.0)  # capsize 3
        tops_drawn = sorted(float(y) for line in caps for y in line.get_ydata())
        assert max(tops_drawn) == pytest.approx(max(tops))
        assert [t.get_text() for t in ax.get_legend().get_texts()] == ["heldout", "paper"]
        assert ax.get_legend().get_texts()[0].get_fontsize() == 8.0
        grid = ax.yaxis.get_gridlines()[0]
        assert grid.get_visible() and grid.get_alpha() == 0.3
        assert not ax.xaxis.get_gridlines()[0].get_visible()
    monkeypatch.undo()
    plt.close(fig)


# Five samples give a Student-t interval (t(0.975, 4) = 2.776), wider than the run: the
# convergence episodes' interval stops at the run's first and last episodes (1 and 20).
# [20, 20, 20, 20, 1]: mean 16.2, sd sqrt(72.2) = 8.50, half-width 2.776 * 8.50 / sqrt(5)
# = 10.55: [5.65, 26.75] -> top 20. [1, 1, 1, 1, 20]: mean 4.8, [-5.75, 15.35] -> bottom 1.
LATE5, EARLY5 = [20.0, 20.0, 20.0, 20.0, 1.0], [1.0, 1.0, 1.0, 1.0, 20.0]


def test_run_statistics_clips_the_convergence_interval_to_the_run(monkeypatch):
    picks = iter([LATE5, EARLY5])
    monkeypatch.setattr(training, "episodes_to_fraction", lambda *a, **k: np.array(next(picks)))
    evals = eval_columns({"tcr": [[1.0]] * 5}, [20])
    late = training.run_statistics(_run([[1.0] * 20] * 5, evals=evals))["convergence"]
    assert (late["method"], late["hi"], late["mean"]) == ("t", 20.0, pytest.approx(16.2))
    assert late["lo"] == pytest.approx(5.65, abs=0.01)
    early = training.run_statistics(_run([[1.0] * 20] * 5, evals=evals))["convergence"]
    assert (early["method"], early["lo"], early["mean"]) == ("t", 1.0, pytest.approx(4.8))
    assert early["hi"] == pytest.approx(15.35, abs=0.01)


def test_study_clips_the_convergence_interval_to_the_run(monkeypatch):
    picks = iter([LATE5, EARLY5])
    monkeypatch.setattr(study, "episodes_to_settle", lambda *a, **k: np.array(next(picks)))
    run = _StudyRun([[1.0] * 20] * 5, [[1.0] * 20] * 5, eval_columns({"tcr": [[1.0]] * 5}, [20]))
    stats = study.study_statistics(["A", "B"], {"A": run, "B": run}, STUDY_BOUNDS)
    late, early = (stats["per_value"][v]["convergence"] for v in ("A", "B"))
    assert (late["method"], late["hi"], late["mean"]) == ("t", 20.0, pytest.approx(16.2))
    assert late["lo"] == pytest.approx(5.65, abs=0.01)
    assert (early["method"], early["lo"], early["mean"]) == ("t", 1.0, pytest.approx(4.8))
    assert early["hi"] == pytest.approx(15.35, abs=0.01)
    assert (late["converged"], late["seeds"]) == (5, 5)
