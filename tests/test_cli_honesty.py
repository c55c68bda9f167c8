"""Honest numbers at every run size, and a CLI that survives Ctrl-C, conflicting options and
resumes from ``--out`` alone.

The interval, window, share and resume helpers are checked against hand-computed values and
(hypothesis) against the feasible range. One tiny configuration (2 seeds x 100 episodes,
5 chunks) serves every run of the module, so the XLA cache compiles it once: the ``compare``
run's DDQN (written by the same code as ``train``), the ``train`` subprocess stopped by
SIGINT and resumed, and the sweep's worker.
"""

from __future__ import annotations

import json
import math
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import matplotlib
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apaa_jax.analysis.intervals import (
    band,
    feasible_range,
    format_mean_sd,
    format_stat,
    summarize,
)
from apaa_jax.analysis.ratios import format_share, share
from apaa_jax.analysis.salvages import salvage_events
from apaa_jax.analysis.windows import (
    check_window,
    episodes_label,
    evaluations_label,
    final_window,
    plural,
    smoothing_window,
)
from apaa_jax.cli.run import build_parser, main
from apaa_jax.progress import Bar, train_fields
from apaa_jax.training import interrupt
from apaa_jax.training.resume import ResumeConflict, config_differences, reconcile
from tests.tiny import tiny_scenario

pytestmark = pytest.mark.xdist_group("cli_honesty")  # one worker builds the shared runs

ROOT = Path(__file__).resolve().parent.parent
TINY = ["--seeds", "2", "--episodes", "100", "--envs", "4", "--set", "hidden=16",
        "--set", "layers=1", "--set", "batch_size=32", "--set", "buffer_size=2000",
        "--set", "iters_per_call=5"]
"""2 seeds x 100 episodes in 5 compiled chunks of 20 episodes (one greedy evaluation)."""
MAX_TASK = 32.0  # the tiny scenario's task-reward bound: 2 AUVs x (8 + 8)
BOUNDS = {"task_reward": (0.0, MAX_TASK + 1e-4), "energy_used": (0.0, math.inf),
          "collisions": (0.0, math.inf), "salvaged": (0.0, 2.0), "time": (0.0, 20.0),
          "salvage_rate": (0.0, 1.0), "task_fraction": (0.0, 1.0)}


FORBIDDEN = (re.compile(r"(?<![\d.])500(?![\d.])"), re.compile(r"last 4"),
             re.compile(r"(?<![\d.])5000(?![\d.])"))


# --------------------------------------------------------------- intervals, by hand

def test_summarize_t_interval_by_hand():
    # mean 3, sd sqrt(2.5); t_0.975(4) = 2.776445: half-width 2.776445 * 1.581139 / sqrt(5)
    s = summarize([1, 2, 3, 4, 5])
    assert (s["n"], s["method"]) == (5, "t")
    assert s["mean"] == pytest.approx(3.0) and s["sd"] == pytest.approx(1.5811388)
    assert s["lo"] == pytest.approx(3 - 1.9632432, abs=1e-6)
    assert s["hi"] == pytest.approx(3 + 1.9632432, abs=1e-6)
    clipped = summarize([1, 2, 3, 4, 5], 2.0, 4.5)
    assert (clipped["lo"], clipped["hi"]) == (2.0, 4.5)


def test_summarize_below_five_samples_is_the_range_with_n():
    s = summarize([0.2, 0.9], 0.0, 1.0)
    assert (s["method"], s["n"], s["lo"], s["hi"]) == ("min-max", 2, 0.2, 0.9)
    assert s["sd"] == pytest.approx(0.4949747)
    one = summarize([7.0])
    # The sd of one sample is undefined: null in JSON, not 0.0; its formats leave it out.
    assert (one["method"], one["lo"], one["hi"], one["sd"]) == ("single", 7.0, 7.0, None)
    assert '"sd": null' in json.dumps(one)
    assert format_stat(one) == "7.0 (n=1)" and format_stat(s, 2) == "0.55 [0.20, 0.90]"
    assert format_mean_sd(one) == "7.0" and format_mean_sd(s, 2) == "0.55 ± 0.49"
    none = summarize([np.nan])
    assert none["n"] == 0 and format_stat(none) == "never"
    # The t interval of these two samples would be 0.55 +- 4.45: far outside [0, 1].


def test_band_by_hand():
    b = band([[0.0, 10.0], [2.0, 30.0]], 0.0, 25.0)
    assert b["method"] == "min-max" and b["n"] == 2
    np.testing.assert_allclose(b["mean"], [1.0, 20.0])
    np.testing.assert_allclose(b["lo"], [0.0, 10.0])
    np.testing.assert_allclose(b["hi"], [2.0, 25.0])
    t = band(np.arange(10.0).reshape(5, 2), 0.0)  # columns 0,2,..,8 and 1,..,9
    np.testing.assert_allclose(t["lo"], [4 - 3.9264864, 5 - 3.9264864], atol=1e-6)


def test_feasible_ranges():
    assert feasible_range("salvage_rate") == (0.0, 1.0)
    assert feasible_range("energy_used") == (0.0, math.inf)
    assert feasible_range("collisions") == (0.0, math.inf)
    assert feasible_range("task_reward", max_task_reward=124.47) == (0.0, 124.47)
    assert feasible_range("tcr") == (-math.inf, math.inf)


finite = st.floats(-1e6, 1e6, allow_nan=False)


@settings(max_examples=150, deadline=None)
@given(st.data(), st.integers(0, 12), finite, st.floats(0, 1e6, allow_nan=False))
def test_interval_inside_feasible_range(data, n, low, width):
    high = low + width
    x = data.draw(st.lists(st.floats(low, high, allow_nan=False), min_size=n, max_size=n))
    s = summarize(x, low, high)
    if n == 0:
        assert s["method"] == "none"
        return
    assert low <= s["lo"] <= s["mean"] <= s["hi"] <= high
    assert s["method"] == ("t" if n >= 5 else "min-max" if n >= 2 else "single")


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 7), st.integers(1, 4), st.data())
def test_band_inside_feasible_range(n, t, data):
    values = data.draw(st.lists(st.floats(0.0, 50.0), min_size=n * t, max_size=n * t))
    b = band(np.reshape(values, (n, t)), 0.0, 50.0)
    assert np.all(0.0 <= b["lo"]) and np.all(b["lo"] <= b["mean"])
    assert np.all(b["mean"] <= b["hi"]) and np.all(b["hi"] <= 50.0)


# ------------------------------------------------------- windows, shares, resume, salvages

def test_windows_follow_the_run():
    assert (final_window(5000), final_window(100), final_window(1)) == (500, 50, 1)
    assert (smoothing_window(5000), smoothing_window(100), smoothing_window(30)) == (50, 50, 15)
    assert plural(1, "seed") == "1 seed" and plural(2, "seed") == "2 seeds"
    assert episodes_label([100]) == "episode 100"
    assert episodes_label([250, 500]) == "episodes 250 and 500"
    assert episodes_label(range(250, 5001, 250)) == "episodes 250-5000 (20 of them)"
    assert evaluations_label(1, [100]) == "its one greedy evaluation (episode 100)"
    assert check_window(7, 100) == 7
    for bad in (-3, 0, 101, 2.5):
        with pytest.raises(ValueError, match=r"--window must be an integer in 1\.\.100"):
            check_window(bad, 100)


def test_shares_only_where_the_reference_is_positive():
    assert share(50.0, 100.0) == {"share": 0.5, "note": None}
    neg = share(-82.0, 100.0)
    assert neg["share"] == pytest.approx(-0.82) and "below zero" in neg["note"]
    above = share(107.0, 100.0)
    assert above["share"] == pytest.approx(1.07) and "above" in above["note"]
    for ref in (0.0, -3.0, float("nan")):
        assert share(5.0, ref)["share"] is None and "not positive" in share(5.0, ref)["note"]
    assert format_share(neg) == "-0.82 (below 0)" and format_share(share(1, 0)) == "—"


def test_resume_lists_every_difference():
    stored = {"episodes": 100, "lr": 0.001, "num_seeds": 2, "keep_checkpoints": 3}
    given_ = {"episodes": (200, "--set episodes=200", True), "lr": (0.1, "--set lr=0.1", True),
              "num_seeds": (1, "--seeds 1", False), "keep_checkpoints": (3, "--set k=3", True)}
    with pytest.raises(ResumeConflict) as err:
        reconcile(stored, given_)
    assert len(err.value.problems) == 2
    assert "--set lr=0.1" in str(err.value) and "--seeds 1" in str(err.value)
    merged = reconcile(stored, {"episodes": (200, "--set episodes=200", True)})
    assert merged == {**stored, "episodes": 200}
    with pytest.raises(ResumeConflict, match=r"pass --set episodes=300"):
        reconcile(stored, {"episodes": (300, "--episodes 300", False)})
    assert len(config_differences(stored, {**stored, "lr": 1.0, "num_seeds": 4})) == 2


def test_salvage_events_name_the_auvs():
    s0 = {"auv_pos": [[0, 0], [5, 5]], "target_pos": [[1, 0], [9, 9]], "completed": [False, False]}
    s1 = {"auv_pos": [[0.9, 0], [5, 5]], "target_pos": [[1, 0], [9, 9]], "completed": [True, False]}
    s2 = {"auv_pos": [[3, 3], [8.8, 9.1]], "target_pos": [[1, 0], [9, 9]],
          "completed": [True, True]}
    events = salvage_events({"initial": s0, "steps": [s1, s2]}, 0.5)
    assert events == [{"target": 0, "step": 1, "auvs": [0], "pos": [1.0, 0.0]},
                      {"target": 1, "step": 2, "auvs": [1], "pos": [9.0, 9.0]}]


def _assert_placed(spots, anchors, sizes, xlim, ylim, marker):
    """Every box inside the limits, of its label's size, clear of every salvage marker and of
    every other box; no two labels at one point."""
    from apaa_jax.reports.labels import boxes_overlap

    boxes = [sp["box"] for sp in spots]
    for (x0, y0, x1, y1), (w, h) in zip(boxes, sizes):
        assert xlim[0] - 1e-9 <= x0 and x1 <= xlim[1] + 1e-9, (x0, x1)
        assert ylim[0] - 1e-9 <= y0 and y1 <= ylim[1] + 1e-9, (y0, y1)
        assert (x1 - x0, y1 - y0) == pytest.approx((w, h))
        for px, py in anchors:
            assert not boxes_overlap((x0, y0, x1, y1),
                                     (px - marker, py - marker, px + marker, py + marker))
    for i in range(len(boxes)):
        for j in range(i):
            assert not boxes_overlap(boxes[i], boxes[j]), (i, j, boxes[i], boxes[j])
    assert len({sp["center"] for sp in spots}) == len(spots)


def test_salvage_labels_at_one_spot_on_the_edge_neither_overlap_nor_leave_the_axes():
    """Three salvages by U1 where the targets drifted together onto the south edge (plan.png
    drew them as one clipped 'U1U1U1'), and 'U1+U3' beside a 'U1' (rollout.png drew one on
    the other)."""
    from apaa_jax.reports.labels import place_labels

    xlim = ylim = (-0.2, 10.2)
    anchors = [(5.0, 0.0), (5.05, 0.02), (4.98, 0.01), (7.0, 7.0), (7.1, 7.0)]
    sizes = [(0.45, 0.3)] * 3 + [(1.0, 0.3), (0.45, 0.3)]
    spots = place_labels(anchors, sizes, xlim, ylim, gap=0.3, marker=0.25)
    _assert_placed(spots, anchors, sizes, xlim, ylim, 0.25)
    # The first label goes where labels went before (below right of its salvage), here
    # lifted inside the axes, which earns it a leader line; every label stays near its own
    # salvage, and the one beside 'U1+U3' needs no line.
    assert spots[0]["center"][0] > 5.0 and spots[0]["moved"]
    assert spots[0]["box"][1] == pytest.approx(-0.2)
    assert not spots[3]["moved"]
    for sp, (x, y) in zip(spots, anchors):
        assert np.hypot(sp["center"][0] - x, sp["center"][1] - y) < 1.5


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 10.0), st.floats(0.0, 10.0)), min_size=1, max_size=6),
       st.data())
def test_salvage_labels_never_overlap_and_stay_inside(anchors, data):
    from apaa_jax.reports.labels import place_labels

    sizes = [(data.draw(st.floats(0.2, 1.2)), data.draw(st.floats(0.15, 0.4))) for _ in anchors]
    spots = place_labels(anchors, sizes, (-0.2, 10.2), (-0.2, 10.2), gap=0.3, marker=0.25)
    _assert_placed(spots, anchors, sizes, (-0.2, 10.2), (-0.2, 10.2), 0.25)


def _crowded_trajectory():
    """Three targets salvaged by U1 in turn where they drifted together on the south edge,
    then one by U1 and U3 together beside one by U1 alone."""
    auv = [[5.0, 0.3], [1.0, 9.0], [9.0, 9.0]]
    tgt = [[5.0, 0.0], [5.05, 0.02], [4.98, 0.01], [7.0, 7.0], [7.2, 7.0]]
    states, done = [], [False] * 5
    for j, joint in [(0, False), (1, False), (2, False), (3, True), (4, False)]:
        done = [d or k == j for k, d in enumerate(done)]
        a = [list(p) for p in auv]
        a[0] = [tgt[j][0], tgt[j][1] + 0.2]
        if joint:  # U3 beside U1 at target 4
            a[2] = [tgt[j][0] + 0.2, tgt[j][1]]
        states.append({"auv_pos": a, "target_pos": tgt, "completed": list(done),
                       "target_weight": [1.0] * 5})
    initial = {"auv_pos": auv, "target_pos": tgt, "completed": [False] * 5,
               "target_weight": [1.0] * 5}
    return {"initial": initial, "steps": states,
            "metrics": {"salvaged": 5, "task_reward": 1.0, "tcr": 1.0, "time": 5.0}}


def test_drawn_salvage_labels_neither_overlap_nor_leave_the_axes(tmp_path):
    """The labels as drawn, after the figure's layout, measured in pixels: one per salvage,
    none overlapping another or outside the axes; the legend says what 'U1+U3' means."""
    import matplotlib.pyplot as plt

    from apaa_jax.env import paper_params
    from apaa_jax.reports.plots import draw_trajectory

    params = paper_params()
    traj = _crowded_trajectory()
    events = salvage_events(traj, float(params.salvage_radius))
    assert [e["auvs"] for e in events] == [[0], [0], [0], [0, 2], [0]]
    fig, ax = plt.subplots(figsize=(6.4, 6.0))
    relabel = draw_trajectory(ax, params, traj)
    fig.tight_layout()
    relabel()
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    labels = [t for t in ax.texts if t.get_text() in ("U1", "U1+U3")]
    assert sorted(t.get_text() for t in labels) == ["U1"] * 4 + ["U1+U3"]
    inside = ax.get_window_extent(renderer)
    boxes = [t.get_window_extent(renderer) for t in labels]
    for b in boxes:
        assert (inside.x0 <= b.x0 and b.x1 <= inside.x1 and inside.y0 <= b.y0
                and b.y1 <= inside.y1), (b, inside)
    for i in range(len(boxes)):
        for j in range(i):
            assert not boxes[i].overlaps(boxes[j]), (labels[i].get_text(), labels[j].get_text())
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(x.startswith("label U1+U3: AUVs 1 and 3") for x in legend), legend
    plt.close(fig)


def test_sigint_is_deferred_to_a_safe_point():
    with interrupt.deferred():
        signal.raise_signal(signal.SIGINT)  # the first: a flag, no exception
        assert interrupt.requested()
        with pytest.raises(KeyboardInterrupt):  # the second stops at once
            signal.raise_signal(signal.SIGINT)
    assert not interrupt.requested()
    err = interrupt.Interrupted(40, 100)
    assert err.line("CMD") == "interrupted at episode 40 of 100; resume with: CMD"


def test_progress_fields_are_named():
    assert list(train_fields(1.0, 20.0, 0.5)) == ["TCR", "epsilon", "ep/s"]
    assert list(train_fields(1.0, 20.0, None)) == ["TCR", "ep/s"]  # PPO: no epsilon


def test_the_time_left_is_the_average_rate_without_compile_time(capsys):
    """A run of 1000 episodes whose first update comes 30 s after the bar starts, 20 s of
    them compiling (a program the first chunk needed), then 100 episodes every 10 s: the
    time left is the rate of the work (10 ep/s) from the first update on, not one skewed by
    the compile (tqdm's smoothed rate said 270 s, then 146 s, then 101 s)."""
    now = [0.0]
    bar = Bar(1000, clock=lambda: now[0])
    assert bar.remaining_s() is None  # nothing done yet: "?"
    now[0] = 20.0
    bar.exclude(20.0)
    left = []
    for t in (30.0, 40.0, 50.0):
        now[0] = t
        bar.advance(100)
        left.append(bar.remaining_s())
    assert left == pytest.approx([90.0, 80.0, 70.0])
    assert "<01:10" in capsys.readouterr().err  # what the line shows
    bar.close()
    # A resumed run's bar starts at its episode: only this segment's episodes count.
    now[0] = 0.0
    bar = Bar(1000, initial=500, clock=lambda: now[0])
    now[0] = 10.0
    bar.advance(100)
    assert bar.remaining_s() == pytest.approx(40.0)
    bar.close()


# ---------------------------------------------------------------------- help, backend

def _subparsers():
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")  # noqa: SLF001
    return action.choices


def test_help_shows_every_default_and_own_texts():
    subs = _subparsers()
    for name, p in subs.items():
        text = p.format_help()
        for action in p._actions:  # noqa: SLF001
            if action.dest == "help":
                continue
            helptext = p._get_formatter()._get_help_string(action)  # noqa: SLF001
            assert "(default" in helptext or "(required)" in helptext, (name, action.dest)
        if name in ("plan", "rollout", "replay"):
            assert "every episode" not in text, name
    for name in ("compare", "generalize", "train", "sweep"):
        helps = {a.dest: a.help for a in subs[name]._actions}  # noqa: SLF001
        assert all(helps[d] for d in ("episodes", "envs", "seeds")), name
        assert "--seeds" in helps["seed"] and "--seed" in helps["seeds"], name
    # The top-level --help says what rollout plays: trained policies too, not only allocators.
    command = next(a for a in build_parser()._actions if a.dest == "command")  # noqa: SLF001
    rollout = next(a.help for a in command._choices_actions if a.dest == "rollout")  # noqa: SLF001
    assert "learned" in rollout and "run:DIR" in rollout and "non-learning" not in rollout


def test_plots_choose_no_backend_on_import():
    modules = [*(ROOT / "apaa_jax" / "reports").glob("*.py"),
               *(ROOT / "apaa_jax" / "cli").glob("*.py"), *(ROOT / "experiments").glob("*.py")]
    assert any(p.name == "plots.py" for p in modules)
    for path in modules:
        if path.name != "run.py":
            text = path.read_text()
            assert "matplotlib.use(" not in text and "MPLBACKEND" not in text, path.name
    # Only the entry point (`cli`, behind `python experiments/run.py` and `apaa`) picks Agg.
    run_py = (ROOT / "apaa_jax" / "cli" / "run.py").read_text()
    cli = run_py.index("def cli(")
    assert run_py.index('.use("Agg")') > cli and run_py.index('"MPLBACKEND"') > cli
    shim = (ROOT / "experiments" / "run.py").read_text()
    assert "from apaa_jax.cli.run import cli" in shim
    assert shim.index("sys.exit(cli())") > shim.index('if __name__ == "__main__":')


# --------------------------------------------------------------------------- conflicts

@pytest.mark.parametrize("argv, sources", [
    (["train", "--set", "episodes=20", "--episodes", "10"], ["--set episodes=20", "--episodes 10"]),
    (["train", "--algo", "ddqn", "--set", "algo=ppo"], ["--algo ddqn", "--set algo=ppo"]),
    (["train", "--episodes", "10", "--envs", "3"], ["--episodes 10", "--envs 3"]),
    (["train", "--episodes", "10", "--set", "num_envs=3"], ["--episodes 10", "--set num_envs=3"]),
    (["train", "--set", "lr=0.1", "--set", "lr=0.2"], ["--set lr=0.1", "--set lr=0.2"]),
    (["train", "--preset", "generalist", "--algo", "ddqn"], ["--algo ddqn", "--preset generalist"]),
    (["compare", "--set", "algo=ppo"], ["--set algo=ppo", "--algos"]),
    (["compare", "--episodes", "10", "--envs", "4"], ["--episodes 10", "--envs 4"]),
    (["generalize", "--set", "random_scenarios=false"], ["--set random_scenarios=false",
                                                         "generalize"]),
    (["sweep", "--set", "num_seeds=3"], ["--set num_seeds=3", "--seeds"]),
])
def test_conflicts_exit_2_naming_both_sources(tmp_path, capsys, argv, sources):
    out = tmp_path / "out"
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    for source in sources:
        assert source in err, (source, err)
    assert not out.exists() or not any(out.iterdir())


# ------------------------------------------------------------------ the tiny runs

class _Recorder:
    """Every text of every saved figure, and every band and error bar drawn."""

    def __init__(self):
        self.texts, self.bands = [], []

    def install(self, mp):
        from matplotlib.axes import Axes
        from matplotlib.figure import Figure

        save, fill, errbar = Figure.savefig, Axes.fill_between, Axes.errorbar
        rec = self

        def savefig(fig, *a, **k):
            if fig._suptitle is not None:  # noqa: SLF001
                rec.texts.append(fig._suptitle.get_text())  # noqa: SLF001
            for ax in fig.axes:
                rec.texts += [ax.get_title(), ax.get_ylabel(), ax.get_xlabel()]
                if ax.get_legend():
                    rec.texts += [t.get_text() for t in ax.get_legend().get_texts()]
            return save(fig, *a, **k)

        def fill_between(ax, x, y1, y2=0, *a, **k):
            rec.bands.append((ax, np.asarray(y1, float), np.asarray(y2, float)))
            return fill(ax, x, y1, y2, *a, **k)

        def errorbar(ax, x, y, yerr=None, *a, **k):
            if yerr is not None:
                lo, hi = (np.asarray(y) - np.asarray(yerr[0]), np.asarray(y) + np.asarray(yerr[1]))
                rec.bands.append((ax, lo, hi))
            return errbar(ax, x, y, yerr, *a, **k)

        mp.setattr(Figure, "savefig", savefig)
        mp.setattr(Axes, "fill_between", fill_between)
        mp.setattr(Axes, "errorbar", errorbar)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """One ``compare`` (DDQN, no planner) at 2 seeds x 100 episodes; its ``ddqn`` folder is
    the run ``train`` writes with the same options (``train_and_report``)."""
    matplotlib.use("Agg")
    base = tmp_path_factory.mktemp("honest")
    scenario = tiny_scenario(base / "tiny.json")
    rec = _Recorder()
    with pytest.MonkeyPatch.context() as mp:
        rec.install(mp)
        mp.chdir(base)  # labels name the scenario as given: 'tiny.json'
        assert main(["compare", "--scenario", "tiny.json", "--algos", "ddqn", *TINY,
                     "--plan-width", "0", "--out", "compare", "--no-progress"]) == 0
    return {"base": base, "train": base / "compare" / "ddqn", "compare": base / "compare",
            "rec": rec, "scenario": str(scenario)}


def _summary_labels(summary: dict) -> list[str]:
    out = []

    def walk(node):
        if isinstance(node, dict):
            for k, v in node.items():
                out.append(k)
                if k in ("label", "definition", "convergence_definition"):
                    out.append(v)
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)

    walk(summary)
    return out


def _forbidden(labels) -> list:
    return [(p.pattern, t) for t in labels for p in FORBIDDEN if p.search(str(t))]


def _labels(runs) -> list[str]:
    out = list(runs["rec"].texts)
    summary = json.loads((runs["train"] / "summary.json").read_text())

    out += _summary_labels(summary)
    out += _summary_labels(json.loads((runs["compare"] / "compare_results.json").read_text()))
    report = (runs["compare"] / "report.md").read_text().splitlines()
    out += [line for line in report if not line.startswith("| ") or line.startswith("| algorithm")
            or line.startswith("| method")]
    return out


def test_labels_come_from_the_run(runs):
    labels = _labels(runs)
    assert not _forbidden(labels)
    joined = "\n".join(map(str, labels))
    for needle in ("the last 50 episodes", "its one greedy evaluation (episode 100)",
                   "50-episode moving average", "2 seeds", "no speed ratio",
                   "min-max range of 2 seeds"):
        assert needle in joined, needle
    summary = json.loads((runs["train"] / "summary.json").read_text())
    assert summary["final_tcr"]["window"] == 50 and summary["final_tcr"]["n"] == 2
    assert summary["greedy_eval"]["evaluations"] == 1
    assert set(summary["greedy_eval"]["metrics"]["task_reward"]) >= {"mean", "sd", "n"}
    assert not any(k.startswith("last_") or k.endswith("last4") for k in summary)


def _intervals(node, key=""):
    if isinstance(node, dict):
        if {"lo", "hi", "mean"} <= set(node):
            yield key, node
        for k, v in node.items():
            yield from _intervals(v, k if k in BOUNDS or k == "tcr" else key)
    elif isinstance(node, list):
        for v in node:
            yield from _intervals(v, key)


def test_every_interval_inside_its_feasible_range(runs):
    seen = 0
    for path in (runs["train"] / "summary.json", runs["compare"] / "compare_results.json"):
        for key, stat in _intervals(json.loads(path.read_text())):
            low, high = BOUNDS.get(key, (-math.inf, math.inf))
            assert low <= stat["lo"] <= stat["mean"] <= stat["hi"] <= high, (path.name, key, stat)
            seen += 1
    assert seen >= 10
    checked = 0
    for ax, lo, hi in runs["rec"].bands:  # bands and error bars of every figure
        label = ax.get_ylabel()
        if any(w in label for w in ("energy", "collisions", "task reward")):
            assert np.all(np.minimum(lo, hi) >= 0.0), label
            checked += 1
        if "task reward" in label:
            assert np.all(np.maximum(lo, hi) <= MAX_TASK + 0.01), label
    assert checked >= 4


def test_fig10_has_a_panel_per_method(runs):
    titles = [t for t in runs["rec"].texts if "best of 2 seeds" in t or "best allocator" in t]
    assert any(t.startswith("DDQN: best of 2 seeds") for t in titles)
    assert any("best allocator by task reward" in t for t in titles)
    assert (runs["compare"] / "fig10_trajectories.png").stat().st_size > 0


@pytest.mark.parametrize("argv", [
    ["rollout", "--scenario", "paper"],
    ["evaluate", "--scenarios", "2"],
    ["compare", "--scenario", "paper", "--algos", "ddqn", "--episodes", "10", "--seeds", "1",
     "--plan-width", "0"],
    ["generalize", "--algos", "ddqn", "--sizes", "3x5", "--episodes", "10", "--seeds", "1",
     "--plan-width", "0", "--heldout", "2"],
])
def test_a_run_of_another_size_is_refused_before_anything_is_created(runs, tmp_path, capsys,
                                                                       argv):
    """A paper-network run plays its own size only: ``--policy run:DIR`` of the 2x2 tiny run
    on 3x5 scenarios is refused before ``--out`` exists (rollout and evaluate made it, then
    failed while playing; compare and generalize trained every learner first)."""
    out = tmp_path / "x" / ("e.json" if argv[0] == "evaluate" else "run")
    spec = f"run:{runs['train']}"
    quiet = [] if argv[0] == "rollout" else ["--no-progress"]  # rollout shows no progress
    assert main([*argv, "--policy", spec, "--out", str(out), *quiet]) == 2
    err = capsys.readouterr().err
    assert f"--policy {spec}: " in err and "on 2x2 scenarios and cannot play 3x5" in err, err
    assert not (tmp_path / "x").exists()


def test_evaluate_takes_no_progress(tmp_path, capsys):
    """``evaluate`` shows a progress line per policy on stderr, which ``--no-progress`` turns
    off as on every command with one; the results are the same."""
    argv = ["evaluate", "--policy", "greedy", "--scenarios", "2", "--auvs", "2", "--targets",
            "2"]
    assert main([*argv, "--out", str(tmp_path / "a.json")]) == 0
    assert "greedy: 2/2 scenarios" in capsys.readouterr().err
    assert main([*argv, "--no-progress", "--out", str(tmp_path / "b.json")]) == 0
    assert "scenarios," not in capsys.readouterr().err
    a, b = (json.loads((tmp_path / f).read_text()) for f in ("a.json", "b.json"))
    assert a["policies"] == b["policies"] and a["ci95"] == b["ci95"]


def test_resume_from_out_alone_and_its_refusals(runs, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(runs["train"], run)
    before = (run / "metrics.csv").read_bytes()
    rc = main(["train", "--out", str(run), "--resume", "--seeds", "1", "--episodes", "200",
               "--set", "lr=0.1"])
    err = capsys.readouterr().err
    assert rc == 2
    for source in ("--seeds 1", "--episodes 200", "--set episodes=200", "--set lr=0.1"):
        assert source in err, source
    assert main(["train", "--out", str(run), "--resume", "--no-progress"]) == 0
    assert (run / "metrics.csv").read_bytes() == before
    assert main(["train", "--resume"]) == 2


def test_eval_and_plot_never_replace_files(runs, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(runs["compare"] / "ddqn", run)  # compare's eval already wrote its files
    assert main(["eval", "--run", str(run)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert main(["plot", "--run", str(run)]) == 0  # learning_curves.png exists: a new name
    assert (run / "learning_curves-w50.png").exists()
    assert main(["plot", "--run", str(run)]) == 2
    for window in ("-3", "0", "100000"):
        assert main(["plot", "--run", str(run), "--window", window]) == 2
        assert "--window" in capsys.readouterr().err


def test_sigint_stops_at_a_checkpoint_and_the_printed_command_resumes(runs, tmp_path):
    out = tmp_path / "sig"
    cmd = [sys.executable, str(ROOT / "experiments" / "run.py"), "train", "--scenario",
           runs["scenario"], *TINY, "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    metrics = out / "metrics.csv"
    deadline = time.monotonic() + 300
    while proc.poll() is None and time.monotonic() < deadline:
        if metrics.exists() and metrics.stat().st_size > 200:  # the first chunk is logged
            proc.send_signal(signal.SIGINT)
            break
        time.sleep(0.005)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    assert "epsilon=" in stderr and "ep/s=" in stderr and "TCR=" in stderr
    last = stderr.strip().splitlines()[-1]
    m = re.fullmatch(r"interrupted at episode (\d+) of 100; resume with: (.+)", last)
    assert m and 0 < int(m.group(1)) < 100, last
    again = shlex.split(m.group(2))
    assert again[:2] == [sys.executable, str(ROOT / "experiments" / "run.py")] or \
        Path(tmp_path, again[1]).resolve() == ROOT / "experiments" / "run.py"
    assert again[2:] == ["train", "--out", str(out), "--resume"]
    assert main([*again[2:], "--no-progress"]) == 0  # the printed command, run here
    for name in ("metrics.csv", "eval.csv"):
        assert (out / name).read_text() == (runs["train"] / name).read_text(), name
    # The train command's own labels: computed from this run as well.
    summary = json.loads((out / "summary.json").read_text())
    assert not _forbidden(_summary_labels(summary))
    assert summary["final_tcr"]["label"] == "per seed, the mean TCR of the last 50 episodes"


def test_eval_and_plot_take_a_processes_sweep_folder(runs, tmp_path):
    out = tmp_path / "sweep"
    assert main(["sweep", "--scenario", runs["scenario"], "--workers", "1", *TINY, "--out",
                 str(out), "--no-progress"]) == 0
    for name in ("config.json", "learning_curves.png", "summary.json", "metrics.csv"):
        assert (out / name).exists(), name
    assert main(["eval", "--run", str(out)]) == 0
    res = json.loads((out / "eval_summary.json").read_text())
    ref = json.loads((runs["compare"] / "ddqn" / "eval_summary.json").read_text())
    assert res["per_seed"] == ref["per_seed"]  # the sweep's seeds are the train run's
    assert main(["plot", "--run", str(out), "--window", "10"]) == 0
    assert (out / "learning_curves-w10.png").exists()
