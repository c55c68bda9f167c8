"""The ``compare`` report (:mod:`apaa_jax.reports.compare`) from small hand-built inputs.

No training: a fake run (``.curves(metric)``, ``.evaluations``, ``.summary``) of a few
episodes feeds :func:`compare_statistics`; hand-made summaries feed :func:`render_report`,
whose whole text is checked line by line for two algorithms (with the amendment table, the
plan, the reward terms and Tables 1-2) and for all four (none of those, one seed, the
paper's length, one run without a timeline). :func:`amendment_statistics`,
:func:`term_statistics`, :func:`plan_gaps` and :func:`agreement` are checked by hand too.
Every expected number is worked out in the comments; the fixed prose is the report's own
text as the module writes it.
"""

from __future__ import annotations

import math
import types

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apaa_jax.reports import compare as cmp

INF = math.inf


# ---------------------------------------------------------------------------------------
# Hand-made summaries in the shape of ``analysis.intervals.summarize``.


def mm(mean, lo, hi, sd=1.0):
    """A min-max summary of two seeds."""
    return {"mean": mean, "sd": sd, "n": 2, "lo": lo, "hi": hi, "method": "min-max",
            "level": 0.95}


def one(mean):
    """A one-sample summary (no sd, no interval)."""
    return {"mean": mean, "sd": None, "n": 1, "lo": mean, "hi": mean, "method": "single",
            "level": 0.95}


def none():
    """No finite sample."""
    nan = float("nan")
    return {"mean": nan, "sd": nan, "n": 0, "lo": nan, "hi": nan, "method": "none",
            "level": 0.95}


def assert_summary(s, mean, lo, hi, n, method, sd=None):
    assert s["n"] == n and s["method"] == method
    assert s["mean"] == pytest.approx(mean) and s["lo"] == pytest.approx(lo)
    assert s["hi"] == pytest.approx(hi)
    if sd is not None:
        assert s["sd"] == pytest.approx(sd)


# ---------------------------------------------------------------------------------------
# compare_statistics on a fake RunResult.

TCR_CURVES = {
    # 4 episodes: final window 2 (half the run), smoothing window 2.
    "ddqn": np.array([[0.0, 10.0, 10.0, 10.0], [0.0, 0.0, 0.0, 10.0]]),
    "apaa": np.array([[20.0, 20.0, 20.0, 20.0], [0.0, 0.0, 20.0, 20.0]]),
}
EVAL_EPISODES = (2, 4)
# Per algorithm, metric: per seed the values at the two evaluations.
EVALS = {
    "ddqn": {"tcr": ((1, 3), (4, 6)), "task_reward": ((100, 100), (110, 110)),
             "energy_used": ((500, 500), (700, 700)), "collisions": ((1, 1), (2, 2)),
             "time": ((40, 40), (70, 70)), "salvaged": ((1, 1), (2, 2))},
    "apaa": {"tcr": ((10, 30), (40, 40)), "task_reward": ((120, 120), (120, 120)),
             "energy_used": ((300, 300), (340, 340)), "collisions": ((0, 0), (0, 0)),
             "time": ((10, 10), (12, 12)), "salvaged": ((2, 2), (2, 2))},
}
BOUNDS = {"tcr": (-100.0, 18.0), "task_reward": (0.0, 200.0), "energy_used": (0.0, INF),
          "collisions": (0.0, INF), "time": (0.0, 50.0), "salvaged": (0.0, 2.0)}
SUMMARIES = {
    "ddqn": {"wall_s": 9.0, "compile_s": 2.0},  # no timeline recorded
    "apaa": {"wall_s": 8.5, "compile_s": 1.0,
             "timeline": {"episode": [2, 4], "wall_s": [1.0, 9.0]}},
}


class FakeRun:
    """What compare_statistics reads of a RunResult."""

    def __init__(self, algo, summary=None):
        self.algo = algo
        self.summary = SUMMARIES[algo] if summary is None else summary
        cols = {"seed": [], "episode": []}
        for m, per_seed in EVALS[algo].items():
            cols[m] = []
            for values in per_seed:
                cols[m] += list(values)
        for s in range(2):
            cols["seed"] += [s, s]
            cols["episode"] += list(EVAL_EPISODES)
        self.evaluations = {k: np.asarray(v) for k, v in cols.items()}
        self.calls = []

    def curves(self, metric):
        self.calls.append(metric)
        ep = np.arange(1, 5)
        if metric == "tcr":
            return ep, TCR_CURVES[self.algo]
        # Any other metric: a distinct recognisable curve.
        base = {"task_reward": 1.0, "energy_used": 2.0, "collisions": 3.0}[metric]
        return ep, np.full((2, 4), base)


@pytest.fixture
def stats():
    runs = {"ddqn": FakeRun("ddqn"), "apaa": FakeRun("apaa")}
    return cmp.compare_statistics(runs, BOUNDS), runs


def test_compare_statistics_keys_and_best(stats):
    r, _ = stats
    assert set(r) == {"table10", "convergence", "table9", "best_algo", "best_final_tcr",
                      "eval_tcr", "windows", "greedy_eval", "curves"}
    # Final level = mean of the last 2 episodes: DDQN seeds 10 and 5 (mean 7.5), APAA 20, 20.
    assert r["best_algo"] == "apaa"
    assert r["best_final_tcr"] == 20.0 and isinstance(r["best_final_tcr"], float)


def test_compare_statistics_convergence_by_hand(stats):
    conv = stats[0]["convergence"]
    d, a = conv["ddqn"], conv["apaa"]
    # Final TCR: DDQN [10, 5] -> 7.5 [5, 10]; APAA [20, 20] clipped to the bound 18.
    assert_summary(d["final_tcr"], 7.5, 5, 10, 2, "min-max")
    assert_summary(a["final_tcr"], 18, 18, 18, 2, "min-max")
    # To 90 % of the best (20), 2-episode moving averages. DDQN seed 0: [0, 5, 10, 10] from
    # start 5 must reach 5 + 0.9 * 15 = 18.5: never; seed 1: [0, 0, 0, 5], goal 18: never.
    assert d["reached"] == 0 and d["to_90pct_best"]["n"] == 0
    # APAA seed 0 is flat at 20 (start 20, level 20): episode 1; seed 1 [0, 0, 10, 20]
    # reaches 18 at episode 4 -> [1, 4] in the span [1, 4].
    assert a["reached"] == 2
    assert_summary(a["to_90pct_best"], 2.5, 1, 4, 2, "min-max", sd=math.sqrt(4.5))
    # Own final: DDQN seed 0 goal 5 + 0.9 * 5 = 9.5 -> episode 3; seed 1 goal 4.5 -> 4.
    assert d["reached_own"] == 2
    assert_summary(d["to_90pct_own"], 3.5, 3, 4, 2, "min-max")
    assert a["reached_own"] == 2
    assert_summary(a["to_90pct_own"], 2.5, 1, 4, 2, "min-max")
    # AUC = mean over all episodes, per seed: DDQN 7.5, 2.5; APAA 20, 10 (hi clipped to 18).
    assert_summary(d["auc"], 5.0, 2.5, 7.5, 2, "min-max")
    assert_summary(a["auc"], 15.0, 10, 18, 2, "min-max")
    for c in conv.values():
        assert isinstance(c["reached"], int) and isinstance(c["reached_own"], int)


def test_compare_statistics_table9_by_hand(stats):
    t9 = stats[0]["table9"]
    d, a = t9["ddqn"], t9["apaa"]
    # Settling (band 0.1 of |final - start|). DDQN seed 0: smooth [0, 5, 10, 10], final 10,
    # start 5, half-width 0.5: outside at episodes 1-2 -> settles at 3; seed 1: smooth
    # [0, 0, 0, 5], final 5, half 0.5: outside at 1-3 -> 4.
    assert d["per_seed_episode"] == [3, 4] and d["settled"] == 2
    assert all(isinstance(x, int) for x in d["per_seed_episode"])
    assert_summary(d["settle_episode"], 3.5, 3, 4, 2, "min-max")
    # No timeline: no wall time to it.
    assert d["timeline"] is False
    assert d["per_seed_wall_s"] == [None, None] and d["settle_wall_s"]["n"] == 0
    assert (d["wall_s"], d["compile_s"]) == (9.0, 2.0)
    # APAA seed 0 flat: in the band from episode 1; seed 1 smooth [0, 0, 10, 20], final 20,
    # half 2: outside at 1-3 -> 4. Timeline (0, 0), (2, 1), (4, 9): episode 1 -> 0.5 s,
    # episode 4 -> 9 s; the interval is clipped to [0, wall_s = 8.5].
    assert a["per_seed_episode"] == [1, 4] and a["settled"] == 2
    assert a["timeline"] is True
    assert a["per_seed_wall_s"] == pytest.approx([0.5, 9.0])
    assert all(isinstance(x, float) for x in a["per_seed_wall_s"])
    assert_summary(a["settle_episode"], 2.5, 1, 4, 2, "min-max")
    assert_summary(a["settle_wall_s"], 4.75, 0.5, 8.5, 2, "min-max")
    assert (a["wall_s"], a["compile_s"]) == (8.5, 1.0)


def test_compare_statistics_table10_and_windows(stats):
    r, runs = stats
    t10 = r["table10"]
    assert set(t10["ddqn"]) == {"task_reward", "collisions", "energy_used", "time"}
    # Per seed the mean of its 2 evaluations, then over the 2 seeds (bounds applied).
    assert_summary(t10["ddqn"]["task_reward"], 105, 100, 110, 2, "min-max",
                   sd=math.sqrt(50))
    assert_summary(t10["ddqn"]["energy_used"], 600, 500, 700, 2, "min-max")
    assert_summary(t10["ddqn"]["collisions"], 1.5, 1, 2, 2, "min-max")
    assert_summary(t10["ddqn"]["time"], 50, 40, 50, 2, "min-max")  # 55 clipped to 50
    assert_summary(t10["apaa"]["energy_used"], 320, 300, 340, 2, "min-max")
    # TCR: DDQN seeds 2 and 5 -> 3.5; APAA 20 and 40 -> 30, clipped to 18.
    assert r["eval_tcr"] == {"ddqn": pytest.approx(3.5), "apaa": pytest.approx(18.0)}
    ge = r["greedy_eval"]
    assert set(ge) == {"ddqn", "apaa"} and ge["ddqn"]["evaluations"] == 2
    assert ge["apaa"]["metrics"]["tcr"]["mean"] == pytest.approx(18.0)
    w = r["windows"]
    assert w["final_episodes"] == 2 and w["smoothing_episodes"] == 2 and w["episodes"] == 4
    assert w["evaluations"] == {"ddqn": 2, "apaa": 2}
    assert w["evaluation_episodes"] == {"ddqn": [2, 4], "apaa": [2, 4]}
    assert w["settle_band"] == 0.1
    assert w["convergence_definition"] == (
        "first episode whose 2-episode moving average has covered 90 % of the way from the "
        "curve's start (its first 2 episodes) to the target level (mean of the last 2 "
        "episodes); a falling curve is read the same way downward, so negative rewards are "
        "handled; 'never' if it is not reached")
    assert w["settle_definition"] == (
        "first episode from which the 2-episode moving average of TCR stays, to the end of "
        "the run, within ± 10 % of the distance the curve travelled (from the mean of its "
        "first 2 episodes to its final level, the mean of the last 2 episodes) around that "
        "final level; 'never' if it is outside the band at the last episode")
    # The figures' curves: every metric of every run, as the run gave them.
    assert set(r["curves"]) == {"tcr", "task_reward", "energy_used", "collisions"}
    assert r["curves"]["tcr"]["apaa"][1] is TCR_CURVES["apaa"]
    for m, base in (("task_reward", 1.0), ("energy_used", 2.0), ("collisions", 3.0)):
        ep, c = r["curves"][m]["ddqn"]
        assert list(ep) == [1, 2, 3, 4] and np.all(c == base)


def test_compare_statistics_windows_of_a_longer_run():
    # 120 episodes: final window min(500, 60) = 60, smoothing min(50, 60) = 50.
    class Flat(FakeRun):
        def curves(self, metric):
            return np.arange(1, 121), np.full((2, 120), 5.0)

    runs = {"ddqn": Flat("ddqn"), "apaa": Flat("apaa")}
    r = cmp.compare_statistics(runs, BOUNDS)
    w = r["windows"]
    assert (w["final_episodes"], w["smoothing_episodes"], w["episodes"]) == (60, 50, 120)
    assert "whose 50-episode moving average" in w["convergence_definition"]
    assert "(its first 50 episodes)" in w["convergence_definition"]
    assert "(mean of the last 60 episodes)" in w["convergence_definition"]
    assert "the last 60 episodes) around" in w["settle_definition"]
    assert "whose" not in w["settle_definition"]
    assert "from which the 50-episode" in w["settle_definition"]
    # A flat curve is at its level (and settled) from episode 1; ties: the first algorithm.
    assert r["best_algo"] == "ddqn"
    for a in ("ddqn", "apaa"):
        assert r["convergence"][a]["to_90pct_best"]["mean"] == 1.0
        assert r["table9"][a]["per_seed_episode"] == [1, 1]


def test_compare_statistics_settle_never_and_timeline_none():
    # 120 episodes (final window 60, smoothing 50). Seed 1 drops to 0 over its last 30
    # episodes: its final level (mean of the last 60) is 5, but the 50-episode average at
    # the end is (20 * 10 + 30 * 0) / 50 = 4, outside 5 +- 0.1 * |5 - 10| = 0.5: never.
    c = np.array([[10.0] * 120, [10.0] * 90 + [0.0] * 30])

    class Drop(FakeRun):
        def curves(self, metric):
            return np.arange(1, 121), c

    runs = {"ddqn": Drop("ddqn", {"wall_s": 3.0, "compile_s": 1.0, "timeline": None})}
    t9 = cmp.compare_statistics(runs, BOUNDS)["table9"]["ddqn"]
    assert t9["per_seed_episode"] == [1, None] and t9["settled"] == 1
    assert t9["timeline"] is False and t9["per_seed_wall_s"] == [None, None]
    assert_summary(t9["settle_episode"], 1, 1, 1, 1, "single")


def test_compare_statistics_timeline_with_unsettled_seed():
    c = np.array([[10.0] * 120, [10.0] * 90 + [0.0] * 30])  # seed 1 never settles (above)

    class Drop(FakeRun):
        def curves(self, metric):
            return np.arange(1, 121), c

    line = {"episode": [60, 120], "wall_s": [3.0, 6.0]}
    runs = {"apaa": Drop("apaa", {"wall_s": 6.0, "compile_s": 1.0, "timeline": line})}
    t9 = cmp.compare_statistics(runs, BOUNDS)["table9"]["apaa"]
    # Episode 1 on the timeline (0, 0)-(60, 3): 0.05 s.
    assert t9["per_seed_episode"] == [1, None]
    assert t9["per_seed_wall_s"][0] == pytest.approx(0.05) and t9["per_seed_wall_s"][1] is None
    assert t9["timeline"] is True
    assert_summary(t9["settle_wall_s"], 0.05, 0.05, 0.05, 1, "single")


# ---------------------------------------------------------------------------------------
# amendment_statistics, term_statistics, plan_gaps.


def test_amendment_statistics_by_hand():
    ns = types.SimpleNamespace
    ev = {"episodes": 24,
          "metrics": ns(tcr=[10, 30], task_reward=[90, 100], energy_used=[5, 7],
                        collisions=[5, 5], time=[0, 0]),
          "plain": ns(tcr=[0, 10], task_reward=[100, 110], energy_used=[3, 3],
                      collisions=[0, 0], time=[5, 5])}
    # tcr absent: unbounded; collisions in [1, 3] (difference in [-2, 2]), time in [1, 2]
    # (difference in [-1, 1]). Values outside them are clipped on both sides.
    bounds = {"task_reward": (0.0, 100.0), "energy_used": (0.0, INF),
              "collisions": (1.0, 3.0), "time": (1.0, 2.0)}
    out = cmp.amendment_statistics(ev, bounds)
    assert out["episode"] == 24
    assert set(out) == {"amended", "plain", "difference", "episode"}
    for side in ("amended", "plain", "difference"):
        assert set(out[side]) == {"tcr", "task_reward", "energy_used", "collisions", "time"}
    am, pl, df = out["amended"], out["plain"], out["difference"]
    assert_summary(am["tcr"], 20, 10, 30, 2, "min-max")
    assert_summary(pl["tcr"], 5, 0, 10, 2, "min-max")
    assert_summary(df["tcr"], 15, 10, 20, 2, "min-max")  # [10, 20]
    assert_summary(am["task_reward"], 95, 90, 100, 2, "min-max")
    assert_summary(pl["task_reward"], 100, 100, 100, 2, "min-max")  # 105 clipped to 100
    assert_summary(df["task_reward"], -10, -10, -10, 2, "min-max")
    assert_summary(df["energy_used"], 3, 2, 4, 2, "min-max")  # [2, 4], unbounded width
    assert_summary(am["collisions"], 3, 3, 3, 2, "min-max")  # 5 clipped to 3
    assert_summary(pl["collisions"], 1, 1, 1, 2, "min-max")  # 0 clipped to 1
    assert_summary(df["collisions"], 2, 2, 2, 2, "min-max")  # 5 clipped to 3 - 1
    assert_summary(am["time"], 1, 1, 1, 2, "min-max")  # 0 clipped to 1
    assert_summary(pl["time"], 2, 2, 2, 2, "min-max")  # 5 clipped to 2
    assert_summary(df["time"], -1, -1, -1, 2, "min-max")  # -5 clipped to 1 - 2


TERM_BOUNDS = {"task_reward": (0.0, 100.0), "tcr": (-50.0, 100.0)}


def _terms(r_c, r_e, r_m, r_o):
    return {"r_c": np.asarray(r_c, float), "r_e": np.asarray(r_e, float),
            "r_m": np.asarray(r_m, float), "r_o": np.asarray(r_o, float)}


def test_term_statistics_by_hand():
    evals = {
        "ddqn": {"terms": _terms([80, 120], [-1, -3], [-4, -6], [1, -1]), "plain_terms": None},
        "ppo": {"terms": _terms([10, 10], [0, 0], [0, 0], [0, 0])},
        "apaa": {"terms": _terms([90, 100], [-2, -2], [-3, -5], [0, -2]),
                 "plain_terms": _terms([60, 70], [-1, -1], [-1, -1], [0, 0])},
    }
    allocators = {"greedy": _terms(50.0, -20.0, -30.0, -10.0)}
    plan = {"tcr": _terms(100.0, -1.0, -2.0, 0.0), "task_reward": _terms(110.0, -5.0, -8.0, -3.0)}
    out = cmp.term_statistics(evals, allocators, plan, TERM_BOUNDS)
    L = out["learners"]
    assert list(L) == ["ddqn", "ppo", "apaa", "apaa_plain"]
    d = L["ddqn"]
    assert set(d) == {"r_c", "r_e", "r_m", "r_o", "tcr"}
    assert_summary(d["r_c"], 100, 80, 100, 2, "min-max")  # hi 120 clipped to 100
    assert_summary(d["r_e"], -2, -3, -1, 2, "min-max")
    assert_summary(d["r_o"], 0, -1, 0, 2, "min-max")  # a penalty is <= 0: hi 1 clipped
    # TCR per seed: 80 - 1 - 4 + 1 = 76, 120 - 3 - 6 - 1 = 110 (clipped to 100).
    assert_summary(d["tcr"], 93, 76, 100, 2, "min-max")
    # APAA plain: 60 - 1 - 1 = 58, 70 - 2 = 68.
    assert_summary(L["apaa_plain"]["tcr"], 63, 58, 68, 2, "min-max")
    assert_summary(L["apaa_plain"]["r_c"], 65, 60, 70, 2, "min-max")
    assert out["allocators"] == {"greedy": {"r_c": 50.0, "r_e": -20.0, "r_m": -30.0,
                                            "r_o": -10.0, "tcr": -10.0}}
    assert out["plans"] == {"tcr": {"r_c": 100.0, "r_e": -1.0, "r_m": -2.0, "r_o": 0.0,
                                    "tcr": 97.0},
                            "task_reward": {"r_c": 110.0, "r_e": -5.0, "r_m": -8.0,
                                            "r_o": -3.0, "tcr": 94.0}}
    gap = out["gap"]
    assert set(gap) == {"r_c", "r_e", "r_m", "r_o", "total"}
    # plan - APAA per seed: r_c [10, 0], r_e [1, 1], r_m [1, 3], r_o [0, 2]; total [12, 6].
    assert_summary(gap["r_c"], 5, 0, 10, 2, "min-max")
    assert_summary(gap["r_m"], 2, 1, 3, 2, "min-max")
    assert_summary(gap["total"], 9, 6, 12, 2, "min-max")


def test_term_statistics_sums_float32_terms_in_float64():
    # JAX gives float32 terms. 1e8 is a float32 (a multiple of its spacing 8 there), but
    # 1e8 - 1 is not: summed in float32 the three -1 penalties vanish; in float64 the TCR is
    # 1e8 - 3 = 99999997.
    f32 = np.float32
    terms = {"r_c": np.array([1e8], f32), "r_e": np.array([-1.0], f32),
             "r_m": np.array([-1.0], f32), "r_o": np.array([-1.0], f32)}
    out = cmp.term_statistics({"ddqn": {"terms": terms}}, {}, None,
                              {"task_reward": (0.0, INF), "tcr": (-INF, INF)})
    assert out["learners"]["ddqn"]["tcr"]["mean"] == 99999997.0


def test_term_statistics_without_plan_or_apaa():
    evals = {"ddqn": {"terms": _terms([10], [-1], [-1], [0])}}
    out = cmp.term_statistics(evals, {}, None, TERM_BOUNDS)
    assert out["plans"] == {} and out["gap"] is None and out["allocators"] == {}
    assert_summary(out["learners"]["ddqn"]["tcr"], 8, 8, 8, 1, "single")
    # A plan but no APAA: no gap either.
    plan = {"tcr": _terms(20.0, 0.0, 0.0, 0.0)}
    assert cmp.term_statistics(evals, {}, plan, TERM_BOUNDS)["gap"] is None
    # APAA but no plan.
    evals["apaa"] = {"terms": _terms([10], [-1], [-1], [0])}
    assert cmp.term_statistics(evals, {}, None, TERM_BOUNDS)["gap"] is None
    assert cmp.term_statistics(evals, {}, {}, TERM_BOUNDS)["gap"] is None


def test_plan_gaps_by_hand():
    plan = {"tcr": 80.0, "task_reward": 100.0, "width": 2, "search_s": 1.5}
    out = cmp.plan_gaps(plan, {"ddqn": (40.0, 50.0), "apaa": (100.0, 120.0)},
                        {"greedy": {"tcr": -8.0, "task_reward": 0.0, "time": 3.0}})
    assert {k: out[k] for k in plan} == plan
    assert out["gaps"] == {"ddqn": [0.5, 0.5], "apaa": [1.25, 1.2], "greedy": [-0.1, 0.0]}
    assert out["share_notes"] == {
        "ddqn": [None, None],
        "apaa": ["above the plan: the plan (80.0) is weaker than this method",
                 "above the plan: the plan (100.0) is weaker than this method"],
        "greedy": ["negative: the value (-8.0) is below zero", None]}


# ---------------------------------------------------------------------------------------
# render_report: two algorithms, everything on.

TABLE9_TEXT = (
    "Wall time to it = the run's wall clock (compile included) when that episode finished, "
    "read off the time recorded after every compiled chunk (linear within a chunk). All "
    "{S} of an algorithm train together in one process on this machine's CPU (in seed "
    "blocks, side by side on the cores), so it is the time of the whole {S} run, not of "
    "one. The paper trained one run at a time in MATLAB on an i7-10700, so its hours and our "
    "seconds measure different work and no speed ratio is shown. Mean [interval] over the "
    "seeds that converged.")
MINMAX2 = ("Intervals: min-max range of 2 seeds, too few for a t interval (fewer than 5); "
           "every interval is clipped to the metric's possible range.")
MINMAX2_SINGLE = ("Intervals: min-max range of 2 seeds, too few for a t interval (fewer than "
                  "5); one seed: no interval; every interval is clipped to the metric's "
                  "possible range.")
DEF = ("first episode whose {w}-episode moving average has covered 90 % of the way from the "
       "curve's start (its first {w} episodes) to the target level (mean of the last {f} "
       "episodes); a falling curve is read the same way downward, so negative rewards are "
       "handled; 'never' if it is not reached")
T9_HEAD = ["| algorithm | converged at episode (seeds) | wall time to it [s] | total wall [s] "
           "| of which compile [s] | paper convergence time [h] |",
           "|---|---:|---:|---:|---:|---:|"]
T10_HEAD = ["| algorithm | task reward (ours) | task reward (paper) | collisions (ours) | "
            "collisions (paper) | energy [J] (ours) | energy [J] (paper) | time [s] (ours) | "
            "time [s] (paper) |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
CONV_HEAD = ["| algorithm | final TCR | to 90 % of best (seeds reaching) | to 90 % of own "
             "final (seeds reaching) | AUC |", "|---|---:|---:|---:|---:|"]
ALLOC_TEXT = ("One episode of each allocator (deterministic) on the same scenario; learners as "
              "in Table 10 (TCR likewise from {label}).")
FIGS_HEAD = ["", "## Figures", "", "![Fig. 7](fig7_tcr.png)", ""]
WALL_FIG = ["Against training wall time (Sec. 7 compares the methods at equal time; every seed "
            "of an algorithm trained at once, so the clock is the whole run's):", "",
            "![Fig. 7 against wall time](fig7_tcr_wall.png)", ""]
FIGS_TAIL = ["![Fig. 8](fig8_task_reward.png)", "", "![Fig. 9](fig9_energy_collisions.png)",
             "", "![Fig. 10](fig10_trajectories.png)", "",
             "## Where we agree with the paper and where we don't", ""]
T9_WALL_TAIL = (" Wall times here include every seed at once and depend on episode lengths (a "
                "policy that finishes early plays fewer steps).")

SETTINGS2 = {"scenario": "tiny", "seed": 3, "episodes": 24, "envs": 4, "seeds": 2,
             "algos": ["ddqn", "apaa"], "set": ["a=1"], "plan_width": 2}


def result2(**over):
    """compare_results of DDQN and APAA, two seeds, with every optional section."""
    terms = {
        "learners": {
            "ddqn": {"tcr": mm(20, 10, 30), "r_c": mm(100, 90, 110), "r_e": mm(-30, -35, -25),
                     "r_m": mm(-40, -45, -35), "r_o": mm(-10, -20, 0)},
            "apaa": {"tcr": mm(66, 60, 72), "r_c": mm(103, 100, 106), "r_e": mm(-20, -22, -18),
                     "r_m": mm(-14, -16, -12), "r_o": mm(-3, -6, 0)},
            "apaa_plain": {"tcr": mm(30, 20, 40), "r_c": mm(90, 85, 95),
                           "r_e": mm(-25, -30, -20), "r_m": mm(-25, -27, -23),
                           "r_o": mm(-10, -15, -5)}},
        "allocators": {"greedy": {"tcr": -10.0, "r_c": 50.0, "r_e": -20.0, "r_m": -30.0,
                                  "r_o": -10.0}},
        "plans": {"tcr": {"tcr": 80.0, "r_c": 120.0, "r_e": -20.0, "r_m": -15.0, "r_o": -5.0},
                  "task_reward": {"tcr": 70.0, "r_c": 130.0, "r_e": -30.0, "r_m": -20.0,
                                  "r_o": -10.0}},
        # plan - APAA: 120 - 103 = 17, 0, -15 + 14 = -1, -5 + 3 = -2; total 80 - 66 = 14.
        "gap": {"total": mm(14, 8, 20), "r_c": mm(17, 14, 20), "r_e": mm(0, -2, 2),
                "r_m": mm(-1, -3, 1), "r_o": mm(-2, -6, 2)},
    }
    unfinite = "no share: the value is not finite"
    r = {
        "algos": ["ddqn", "apaa"],
        "table10": {
            "ddqn": {"task_reward": mm(131.25, 129, 133, sd=2.0),
                     "collisions": mm(1.5, 1, 2, sd=0.5),
                     "energy_used": mm(800, 790, 810, sd=10.0), "time": mm(80, 76, 84, sd=4.0)},
            "apaa": {"task_reward": mm(120, 119, 121, sd=1.0),
                     "collisions": mm(0.0, 0.0, 0.0, sd=0.0),
                     "energy_used": mm(300, 295, 305, sd=5.0), "time": one(10.0)}},
        "table9": {
            # No "timeline" key: a run read as having one.
            "ddqn": {"wall_s": 55.0, "compile_s": 12.34, "settled": 2,
                     "settle_episode": mm(12, 8, 16), "settle_wall_s": mm(30.25, 20.4, 40.0)},
            "apaa": {"wall_s": 20.0, "compile_s": 5.0, "timeline": True, "settled": 1,
                     "settle_episode": one(4), "settle_wall_s": one(40.6)}},
        "convergence": {
            "ddqn": {"final_tcr": mm(30, 25, 35), "to_90pct_best": none(), "reached": 0,
                     "to_90pct_own": one(9), "reached_own": 1, "auc": mm(20, 15, 25)},
            "apaa": {"final_tcr": mm(45.67, 44.0, 47.34), "to_90pct_best": mm(7.0, 5, 9),
                     "reached": 2, "to_90pct_own": mm(6, 4, 8), "reached_own": 2,
                     "auc": one(33.3)}},
        "best_algo": "apaa", "best_final_tcr": 45.67,
        "eval_tcr": {"ddqn": 40.0, "apaa": 90.0},
        "allocators": {
            "greedy": {"tcr": -10.0, "task_reward": 50.0, "energy_used": 400.0,
                       "collisions": 2.0, "time": 30.0},
            "coalition": {"tcr": 1.0, "task_reward": 2.0, "energy_used": 3.0,
                          "collisions": 4.0, "time": 5.0},
            "assign": {"tcr": 5.0, "task_reward": 65.0, "energy_used": 100.0,
                       "collisions": 0.0, "time": 20.0}},
        "plan": {"tcr": 80.0, "task_reward": 130.0, "width": 2, "search_s": 12.6,
                 "gaps": {"ddqn": [0.5, 0.77], "apaa": [1.13, 0.92], "greedy": [-0.13, 0.38],
                          "coalition": [None, None], "assign": [None, 0.5]},
                 "share_notes": {"ddqn": [None, None], "apaa": ["above the plan: x", None],
                                 "greedy": ["negative: y", None],
                                 "coalition": [unfinite, unfinite], "assign": [unfinite, None]}},
        "windows": {"final_episodes": 12, "smoothing_episodes": 6, "episodes": 24,
                    "evaluations": {"ddqn": 3, "apaa": 2},
                    "evaluation_episodes": {"ddqn": [8, 16, 24], "apaa": [16, 24]},
                    "settle_definition": "SETTLE-DEF"},
        "apaa": {
            "episode": 24,
            "amended": {"tcr": mm(50, 40, 60), "task_reward": mm(120, 119, 121),
                        "energy_used": mm(300, 295, 305), "collisions": mm(0, 0, 0),
                        "time": mm(10, 9, 11)},
            "plain": {"tcr": mm(30, 20, 40, sd=10.0), "task_reward": mm(110, 107, 113, sd=3.0),
                      "energy_used": mm(350, 330, 370, sd=20.0),
                      "collisions": mm(1, 0, 2, sd=1.0), "time": mm(15, 13, 17, sd=2.0)},
            "difference": {"tcr": mm(20, 10, 30), "task_reward": mm(10, 8, 12),
                           "energy_used": mm(-50, -60, -40), "collisions": mm(-1, -2, 0),
                           "time": mm(-5, -6, -4)},
            "tables": {"episode": 8, "matches_run": True,
                       "seeds": {"early": {"distinct": [3, 4], "filled": [5, 6]},
                                 "final": {"distinct": [7, 8], "filled": [9, 10]}},
                       "seed0_early": ["| early |", "|---|"], "seed0_final": ["| final |"]}},
        "terms": terms,
    }
    r.update(over)
    return r


EV_LABEL2 = "its last 2 greedy evaluations (episodes 8, 16 and 24)"  # the fewest, DDQN's episodes

HEAD2 = [
    "# DDQN vs APAA on the 'tiny' scenario",
    "",
    "2 seeds x 24 episodes per algorithm, E = 4 episodes per iteration, base seed 3, "
    "overrides ['a=1'].",
    "Every number below was produced by this run; the paper's values stand beside them.",
    "",
    "Regenerate with:",
    "",
    "```bash",
    "python experiments/run.py compare --scenario tiny --seeds 2 --episodes 24 --envs 4 "
    "--seed 3 --plan-width 2 --out DIR --algos ddqn apaa --set a=1",
    "```",
    "",
    "## Table 10: greedy evaluation after training",
    "",
    f"Mean ± sd over 2 seeds of each seed's mean over {EV_LABEL2}.",
    "",
    *T10_HEAD,
    "| DDQN | 131.2 ± 2.0 | 105 | 1.5 ± 0.5 | 3 | 800.0 ± 10.0 | 560 | 80.0 ± 4.0 | 84 |",
    "| APAA | 120.0 ± 1.0 | 117 | 0.0 ± 0.0 | 0 | 300.0 ± 5.0 | 337 | 10.0 | 12 |",
]
APAA_T10 = [
    "| APAA plain argmax | 110.0 ± 3.0 | - | 1.0 ± 1.0 | - | 350.0 ± 20.0 | - | 15.0 ± 2.0 | - |",
    "",
    "APAA is evaluated as it acts, with the amendment (Eq. 33). The plain argmax row plays the "
    "same networks without it, once per seed at the final state (episode 24), so its window "
    "differs from the rows above; the next table compares the two on equal terms.",
]
TABLE9_2 = [
    "", "## Table 9: convergence time", "",
    "Converged at = per seed, the SETTLE-DEF. " + TABLE9_TEXT.format(S="2 seeds"),
    "",
    *T9_HEAD,
    "| DDQN | 12 [8, 16] (2/2) | 30 [20, 40] | 55.0 | 12.3 | 2.75 |",
    "| APAA | 4 (n=1) (1/2) | 41 (n=1) | 20.0 | 5.0 | 0.5 |",
    "",
    "This run trained 24 episodes per seed, the paper runs of its full length (Table 4): the "
    "convergence episodes are of curves of other lengths.",
]
AMEND2 = [
    "", "## APAA with and without the amendment at test time", "",
    "One greedy episode of every seed's final state (episode 24) with the amended action "
    "choice (Eq. 33) and with the plain Q argmax of the same networks. Mean [interval] over 2 "
    "seeds; the difference is per seed, amended - plain. " + MINMAX2,
    "",
    "| metric | amended | plain argmax | amended - plain |", "|---|---:|---:|---:|",
    "| TCR | 50.0 [40.0, 60.0] | 30.0 [20.0, 40.0] | 20.0 [10.0, 30.0] |",
    "| task reward | 120.0 [119.0, 121.0] | 110.0 [107.0, 113.0] | 10.0 [8.0, 12.0] |",
    "| energy [J] | 300.0 [295.0, 305.0] | 350.0 [330.0, 370.0] | -50.0 [-60.0, -40.0] |",
    "| collisions | 0.0 [0.0, 0.0] | 1.0 [0.0, 2.0] | -1.0 [-2.0, 0.0] |",
    "| time [s] | 10.0 [9.0, 11.0] | 15.0 [13.0, 17.0] | -5.0 [-6.0, -4.0] |",
]
CONV2 = [
    "", "## Convergence", "",
    "Final TCR = per seed, the mean TCR of the last 12 episodes of 24. 'To 90 %' = "
    + DEF.format(w=6, f=12) + ". The target is the best algorithm's final TCR (APAA, 45.7) "
    "or the algorithm's own final TCR. AUC = mean TCR over all episodes. Episode counts are "
    "over the seeds that reach the level. " + MINMAX2_SINGLE,
    "",
    *CONV_HEAD,
    "| DDQN | 30.0 [25.0, 35.0] | never (0/2) | 9 (1/2) | 20.0 [15.0, 25.0] |",
    "| APAA | 45.7 [44.0, 47.3] | 7 [5, 9] (2/2) | 6 [4, 8] (2/2) | 33.3 (n=1) |",
]
ALLOC2 = [
    "", "## Classical allocators and the best plan", "",
    ALLOC_TEXT.format(label=EV_LABEL2),
    "Optimality gap: the share of the best plan's TCR (80.0) and task reward (130.0) each "
    "method reaches; beam search of width 2, one search per objective (13 s), so these are "
    "shares of the best plan found, not of a proven optimum. A share is shown only where the "
    "plan's value is positive; '(above plan)' marks a method that beat the plan found, "
    "'(below 0)' a negative value.",
    "",
    "| method | TCR | task reward | energy [J] | collisions | time [s] | share of plan TCR | "
    "share of plan task reward |",
    "|---|---:|---:|---:|---:|---:|---:|---:|",
    "| DDQN | 40.0 | 131.2 | 800.0 | 1.5 | 80.0 | 0.50 | 0.77 |",
    "| APAA | 90.0 | 120.0 | 300.0 | 0.0 | 10.0 | 1.13 (above plan) | 0.92 |",
    "| greedy | -10.0 | 50.0 | 400.0 | 2.0 | 30.0 | -0.13 (below 0) | 0.38 |",
    "| coalition | 1.0 | 2.0 | 3.0 | 4.0 | 5.0 | — | — |",
    "| assign | 5.0 | 65.0 | 100.0 | 0.0 | 20.0 | — | 0.50 |",
    "",
    "No share: assign: no share: the value is not finite; coalition: no share: the value is "
    "not finite.",
]
TERMS2 = [
    "", "## Where the TCR goes: its four reward terms", "",
    "Team totals over the episode of each reward term (Eqs. 14-17); they add up to the TCR "
    "(Eq. 18). The completion term is the task reward. Learners: one greedy episode of every "
    "seed's final state (episode 24), mean [interval] over 2 seeds (a single episode, so not "
    "Table 10's window); plans and allocators: their one deterministic episode. " + MINMAX2,
    "",
    "| method | TCR | completion r_c (Eq. 17) | energy r_e (Eq. 14) | move r_m (Eq. 15) | "
    "collision r_o (Eq. 16) |",
    "|---|---:|---:|---:|---:|---:|",
    "| best TCR plan (beam width 2) | 80.0 | 120.0 | -20.0 | -15.0 | -5.0 |",
    "| best task reward plan (beam width 2) | 70.0 | 130.0 | -30.0 | -20.0 | -10.0 |",
    "| DDQN | 20.0 [10.0, 30.0] | 100.0 [90.0, 110.0] | -30.0 [-35.0, -25.0] | "
    "-40.0 [-45.0, -35.0] | -10.0 [-20.0, 0.0] |",
    "| APAA amended | 66.0 [60.0, 72.0] | 103.0 [100.0, 106.0] | -20.0 [-22.0, -18.0] | "
    "-14.0 [-16.0, -12.0] | -3.0 [-6.0, 0.0] |",
    "| APAA plain argmax | 30.0 [20.0, 40.0] | 90.0 [85.0, 95.0] | -25.0 [-30.0, -20.0] | "
    "-25.0 [-27.0, -23.0] | -10.0 [-15.0, -5.0] |",
    "| greedy | -10.0 | 50.0 | -20.0 | -30.0 | -10.0 |",
    "",
    "APAA's gap to the best TCR plan: per seed, the plan's total of each term minus amended "
    "APAA's, mean [interval] over seeds. A positive gap is a term where the plan does better; "
    "a negative one, where APAA does.",
    "",
    "| term | best TCR plan | APAA amended | plan - APAA |", "|---|---:|---:|---:|",
    "| TCR (all terms) | 80.0 | 66.0 [60.0, 72.0] | 14.0 [8.0, 20.0] |",
    "| completion r_c (Eq. 17) | 120.0 | 103.0 [100.0, 106.0] | 17.0 [14.0, 20.0] |",
    "| energy r_e (Eq. 14) | -20.0 | -20.0 [-22.0, -18.0] | 0.0 [-2.0, 2.0] |",
    "| move r_m (Eq. 15) | -15.0 | -14.0 [-16.0, -12.0] | -1.0 [-3.0, 1.0] |",
    "| collision r_o (Eq. 16) | -5.0 | -3.0 [-6.0, 0.0] | -2.0 [-6.0, 2.0] |",
    "",
    # Most gained: r_c (17); APAA better where the gap is below 0 (not r_e's 0).
    "The plan gains most on the completion r_c (Eq. 17) term (17.0, against a TCR gap of "
    "14.0); APAA does better on move r_m (Eq. 15), collision r_o (Eq. 16).",
]
TABLES2 = [
    "", "## Tables 1 and 2: APAA's TSM and APAM after episode 8 and at the end", "",
    "The paper shows them after 8 iterations. The state after episode 8 is recomputed with "
    "the run's own program from the same keys (its recomputed episodes' metrics equal the "
    "run's logged ones).",
    "Different sequences among the filled rows, per seed: after episode 8: 3, 4 (of 5, 6 "
    "filled); at the end: 7, 8 (of 9, 10).",
    "",
    "Every seed: [tsm_ep8.md](tsm_ep8.md), [apam_ep8.md](apam_ep8.md), "
    "[tsm_final.md](tsm_final.md), [apam_final.md](apam_final.md) (CSV beside them).",
    "", "### Seed 0 after episode 8: the 10 rows of highest V_R", "",
    "| early |", "|---|", "", "### Seed 0 at the end: the 10 rows of highest V_R", "",
    "| final |",
]
AGREE2 = [
    "These orderings come from 24 training episodes per seed, the paper's from runs of its "
    "full length (Table 4), so they say little about the paper's claims.",
    "",
    # task reward: DDQN 131.25 > APAA 120 (paper APAA 117 > DDQN 105); DDQN is off the
    # paper by 26.25 / 105 = exactly 25 %, not more: no line.
    "- **task reward**: best here is DDQN, in the paper APAA (differs); our order DDQN > APAA "
    "(best first), the paper's APAA > DDQN.",
    "- **collisions**: best here is APAA, in the paper APAA (agrees); our order APAA > DDQN "
    "(best first), the paper's APAA > DDQN.",
    "  - DDQN: 1.5 here vs 3 in the paper (lower by 50%).",  # APAA: paper 0, no ratio
    "- **energy [J]**: best here is APAA, in the paper APAA (agrees); our order APAA > DDQN "
    "(best first), the paper's APAA > DDQN.",
    "  - DDQN: 800.0 here vs 560 in the paper (higher by 43%).",  # 240 / 560 = 42.9 %
    "- **time [s]**: best here is APAA, in the paper APAA (agrees); our order APAA > DDQN "
    "(best first), the paper's APAA > DDQN.",  # 10 vs 12 and 80 vs 84: within 25 %
    # DDQN reached 90 % of the best in no seed: APAA, 7 episodes, is fastest.
    "- **convergence**: fastest to 90 % of the best final TCR is APAA; the paper finds APAA "
    "fastest (Fig. 7) (agrees).",
    # Both timed: by wall time, DDQN 30.25 s < APAA 40.6 s (by episodes it would be APAA).
    "- **convergence time (Table 9, by wall time)**: quickest to converge here is DDQN, in the "
    "paper APAA (differs); our order DDQN < APAA, the paper's APAA < DDQN." + T9_WALL_TAIL,
    "",
]


def expected2():
    return [*HEAD2, *APAA_T10, *TABLE9_2, *AMEND2, *CONV2, *ALLOC2, *TERMS2, *TABLES2,
            *FIGS_HEAD, *WALL_FIG, *FIGS_TAIL, *AGREE2]


def test_render_report_two_algorithms_every_section():
    text = cmp.render_report(SETTINGS2, result2())
    assert text.endswith("\n")
    assert text.split("\n") == expected2()


def test_render_report_sections_one_by_one():
    # The same, compared section by section (a failure then names the section).
    lines = cmp.render_report(SETTINGS2, result2()).split("\n")
    start = 0
    for part in (HEAD2, APAA_T10, TABLE9_2, AMEND2, CONV2, ALLOC2, TERMS2, TABLES2):
        assert lines[start:start + len(part)] == part
        start += len(part)


def test_render_report_tables_not_matching_the_run():
    r = result2()
    r["apaa"]["tables"]["matches_run"] = False
    lines = cmp.render_report(SETTINGS2, r).split("\n")
    warn = ("The paper shows them after 8 iterations. The state after episode 8 is recomputed "
            "with the run's own program from the same keys - WARNING: its recomputed "
            "episodes' metrics differ from the run's logged ones, so this is not the run's own "
            "state.")
    exp = expected2()
    i = exp.index(TABLES2[3])
    exp[i] = warn
    assert lines == exp


def test_render_report_two_algorithms_without_optional_sections():
    # No amendment table (no APAA result), no plan, no terms: those sections go, the plan's
    # columns too; the rest is as before.
    r = result2(apaa=None, plan=None, terms=None)
    lines = cmp.render_report(SETTINGS2, r).split("\n")
    alloc = [*ALLOC2[:4], "",
             "| method | TCR | task reward | energy [J] | collisions | time [s] |",
             "|---|---:|---:|---:|---:|---:|",
             "| DDQN | 40.0 | 131.2 | 800.0 | 1.5 | 80.0 |",
             "| APAA | 90.0 | 120.0 | 300.0 | 0.0 | 10.0 |",
             "| greedy | -10.0 | 50.0 | 400.0 | 2.0 | 30.0 |",
             "| coalition | 1.0 | 2.0 | 3.0 | 4.0 | 5.0 |",
             "| assign | 5.0 | 65.0 | 100.0 | 0.0 | 20.0 |"]
    assert lines == [*HEAD2, *TABLE9_2, *CONV2, *alloc, *FIGS_HEAD, *WALL_FIG, *FIGS_TAIL,
                     *AGREE2]


def test_render_report_terms_without_apaa_or_gap():
    # Terms of DDQN alone: no episode named, no gap table.
    terms = result2()["terms"]
    terms = {"learners": {"ddqn": terms["learners"]["ddqn"]}, "allocators": {},
             "plans": {}, "gap": None}
    lines = cmp.render_report(SETTINGS2, result2(apaa=None, plan=None, terms=terms))
    lines = lines.split("\n")
    i = lines.index("## Where the TCR goes: its four reward terms")
    assert lines[i + 2] == (
        "Team totals over the episode of each reward term (Eqs. 14-17); they add up to the "
        "TCR (Eq. 18). The completion term is the task reward. Learners: one greedy episode of "
        "every seed's final state, mean [interval] over 2 seeds (a single episode, so not "
        "Table 10's window); plans and allocators: their one deterministic episode. " + MINMAX2)
    assert lines[i + 3:i + 7] == ["", TERMS2[5], TERMS2[6], TERMS2[9]]
    assert lines[i + 7] == ""
    assert lines[i + 8] == "## Figures"


def test_terms_section_gap_without_better_terms():
    gap = {"total": mm(10, 8, 12), "r_c": mm(4, 3, 5), "r_e": mm(1, 0, 2),
           "r_m": mm(5, 4, 6), "r_o": mm(0.5, 0, 1)}
    terms = {**result2()["terms"], "gap": gap}
    lines = cmp._terms_section(terms, ["ddqn", "apaa"], {"width": 3}, {"episode": 7}, 2)
    # Largest gap: r_m (5); no negative gap: the sentence ends there.
    assert lines[-1] == ("The plan gains most on the move r_m (Eq. 15) term (5.0, against a "
                         "TCR gap of 10.0).")
    assert lines[7] == "| best TCR plan (beam width 3) | 80.0 | 120.0 | -20.0 | -15.0 | -5.0 |"
    assert "final state (episode 7), mean" in lines[3]


# ---------------------------------------------------------------------------------------
# render_report: all four, one seed, the paper's length, PPO without a timeline.

SETTINGS4 = {"scenario": "paper", "seed": 0, "episodes": 5000, "envs": 8, "seeds": 1,
             "algos": ["ddqn", "per", "ppo", "apaa"], "set": None, "plan_width": 0}


def result4():
    def t10(task, coll, energy, time):
        return {"task_reward": one(task), "collisions": one(coll), "energy_used": one(energy),
                "time": one(time)}

    def conv(final, best, own, auc):
        return {"final_tcr": one(final), "to_90pct_best": best, "reached": best["n"],
                "to_90pct_own": own, "reached_own": own["n"], "auc": one(auc)}

    return {
        "algos": ["ddqn", "per", "ppo", "apaa"],
        "table10": {"ddqn": t10(90, 2, 500, 70), "per": t10(100, 1, 600, 75),
                    "ppo": t10(120, 4, 1400, 100), "apaa": t10(110, 0, 350, 20)},
        "table9": {
            "ddqn": {"wall_s": 100.0, "compile_s": 10.0, "timeline": True, "settled": 1,
                     "settle_episode": one(400), "settle_wall_s": one(12.0)},
            "per": {"wall_s": 110.0, "compile_s": 11.0, "timeline": True, "settled": 0,
                    "settle_episode": none(), "settle_wall_s": none()},
            "ppo": {"wall_s": 50.0, "compile_s": 5.0, "timeline": False, "settled": 1,
                    "settle_episode": one(150), "settle_wall_s": none()},
            "apaa": {"wall_s": 60.0, "compile_s": 6.0, "timeline": True, "settled": 1,
                     "settle_episode": one(250), "settle_wall_s": one(30.0)}},
        "convergence": {"ddqn": conv(30, one(300), one(250), 20),
                        "per": conv(35, one(200), none(), 22),
                        "ppo": conv(40, one(100), one(90), 25),
                        "apaa": conv(38, none(), one(150), 24)},
        "best_algo": "ppo", "best_final_tcr": 40.0,
        "eval_tcr": {"ddqn": 31.0, "per": 32.0, "ppo": 33.0, "apaa": 34.0},
        "allocators": {"greedy": {"tcr": 15.0, "task_reward": 60.0, "energy_used": 200.0,
                                  "collisions": 1.0, "time": 40.0}},
        "plan": None,
        "windows": {"final_episodes": 500, "smoothing_episodes": 50, "episodes": 5000,
                    "evaluations": {a: 1 for a in ("ddqn", "per", "ppo", "apaa")},
                    "evaluation_episodes": {a: [5000] for a in ("ddqn", "per", "ppo", "apaa")},
                    "settle_definition": "SETTLE"},
        "apaa": None,
        "terms": None,
    }


EXPECTED4 = [
    "# DDQN vs PER vs PPO-Clip vs APAA on the 'paper' scenario",
    "",
    "1 seed x 5000 episodes per algorithm, E = 8 episodes per iteration, base seed 0.",
    "Every number below was produced by this run; the paper's values stand beside them.",
    "",
    "Regenerate with:",
    "",
    "```bash",
    "python experiments/run.py compare --scenario paper --seeds 1 --episodes 5000 --envs 8 "
    "--seed 0 --plan-width 0 --out DIR",
    "```",
    "",
    "## Table 10: greedy evaluation after training",
    "",
    "Mean ± sd over 1 seed of each seed's mean over its one greedy evaluation (episode 5000).",
    "",
    *T10_HEAD,
    "| DDQN | 90.0 | 105 | 2.0 | 3 | 500.0 | 560 | 70.0 | 84 |",
    "| PER | 100.0 | 110 | 1.0 | 2 | 600.0 | 650 | 75.0 | 75 |",
    "| PPO | 120.0 | 82 | 4.0 | 4 | 1400.0 | 1350 | 100.0 | 111 |",
    "| APAA | 110.0 | 117 | 0.0 | 0 | 350.0 | 337 | 20.0 | 12 |",
    "", "## Table 9: convergence time", "",
    "Converged at = per seed, the SETTLE. " + TABLE9_TEXT.format(S="1 seed"),
    "",
    *T9_HEAD,
    "| DDQN | 400 (n=1) (1/1) | 12 (n=1) | 100.0 | 10.0 | 2.75 |",
    "| PER | never (0/1) | never | 110.0 | 11.0 | 3.77 |",
    "| PPO | 150 (n=1) (1/1) | not recorded | 50.0 | 5.0 | 0.74 |",
    "| APAA | 250 (n=1) (1/1) | 30 (n=1) | 60.0 | 6.0 | 0.5 |",
    "",
    "'not recorded': the run was trained before runs recorded their wall time after every "
    "chunk (`timing.json`'s timeline), so only its episodes and its total time are known.",
    "", "## Convergence", "",
    "Final TCR = per seed, the mean TCR of the last 500 episodes of 5000. 'To 90 %' = "
    + DEF.format(w=50, f=500) + ". The target is the best algorithm's final TCR (PPO, 40.0) "
    "or the algorithm's own final TCR. AUC = mean TCR over all episodes. Episode counts are "
    "over the seeds that reach the level. one seed: no interval.",
    "",
    *CONV_HEAD,
    "| DDQN | 30.0 (n=1) | 300 (1/1) | 250 (1/1) | 20.0 (n=1) |",
    "| PER | 35.0 (n=1) | 200 (1/1) | never (0/1) | 22.0 (n=1) |",
    "| PPO | 40.0 (n=1) | 100 (1/1) | 90 (1/1) | 25.0 (n=1) |",
    "| APAA | 38.0 (n=1) | never (0/1) | 150 (1/1) | 24.0 (n=1) |",
    "", "## Classical allocators and the best plan", "",
    ALLOC_TEXT.format(label="its one greedy evaluation (episode 5000)"),
    "",
    "| method | TCR | task reward | energy [J] | collisions | time [s] |",
    "|---|---:|---:|---:|---:|---:|",
    "| DDQN | 31.0 | 90.0 | 500.0 | 2.0 | 70.0 |",
    "| PER | 32.0 | 100.0 | 600.0 | 1.0 | 75.0 |",
    "| PPO | 33.0 | 120.0 | 1400.0 | 4.0 | 100.0 |",
    "| APAA | 34.0 | 110.0 | 350.0 | 0.0 | 20.0 |",
    "| greedy | 15.0 | 60.0 | 200.0 | 1.0 | 40.0 |",
    *FIGS_HEAD,  # PPO has no timeline: no figure against wall time
    *FIGS_TAIL,
    # 5000 episodes, the paper's length: no caveat. Task reward: ours PPO 120 > APAA 110 >
    # PER 100 > DDQN 90; the paper's APAA 117 > PER 110 > DDQN 105 > PPO 82.
    "- **task reward**: best here is PPO, in the paper APAA (differs); our order PPO > APAA > "
    "PER > DDQN (best first), the paper's APAA > PER > DDQN > PPO.",
    "  - PPO: 120.0 here vs 82 in the paper (higher by 46%).",  # 38 / 82 = 46.3 %
    "- **collisions**: best here is APAA, in the paper APAA (agrees); our order APAA > PER > "
    "DDQN > PPO (best first), the paper's APAA > PER > DDQN > PPO.",
    "  - DDQN: 2.0 here vs 3 in the paper (lower by 33%).",
    "  - PER: 1.0 here vs 2 in the paper (lower by 50%).",
    "- **energy [J]**: best here is APAA, in the paper APAA (agrees); our order APAA > DDQN > "
    "PER > PPO (best first), the paper's APAA > DDQN > PER > PPO.",
    "- **time [s]**: best here is APAA, in the paper APAA (agrees); our order APAA > DDQN > "
    "PER > PPO (best first), the paper's APAA > PER > DDQN > PPO.",
    "  - APAA: 20.0 here vs 12 in the paper (higher by 67%).",  # 8 / 12
    # To 90 % of the best: PPO 100 < PER 200 < DDQN 300; APAA never.
    "- **convergence**: fastest to 90 % of the best final TCR is PPO; the paper finds APAA "
    "fastest (Fig. 7) (differs).",
    # PPO has no timeline: by episodes, PPO 150 < APAA 250 < DDQN 400 (PER never settled);
    # the paper's hours APAA 0.5 < PPO 0.74 < DDQN 2.75 < PER 3.77.
    "- **convergence time (Table 9, by episodes)**: quickest to converge here is PPO, in the "
    "paper APAA (differs); our order PPO < APAA < DDQN, the paper's APAA < PPO < DDQN < PER."
    + T9_WALL_TAIL,
    "",
]


def test_render_report_four_algorithms_one_seed():
    text = cmp.render_report(SETTINGS4, result4())
    assert text.split("\n") == EXPECTED4


def test_render_report_every_algorithm_timed_shows_the_wall_figure():
    r = result4()
    r["table9"]["ppo"]["timeline"] = True
    r["table9"]["ppo"]["settle_wall_s"] = one(5.0)
    lines = cmp.render_report(SETTINGS4, r).split("\n")
    assert "| PPO | 150 (n=1) (1/1) | 5 (n=1) | 50.0 | 5.0 | 0.74 |" in lines
    assert not any(x.startswith("'not recorded'") for x in lines)
    i = lines.index("![Fig. 7](fig7_tcr.png)")
    assert lines[i + 1:i + 1 + len(WALL_FIG) + 1] == ["", *WALL_FIG]
    # By wall time now: PPO 5 < DDQN 12 < APAA 30.
    assert lines[-2] == (
        "- **convergence time (Table 9, by wall time)**: quickest to converge here is PPO, in "
        "the paper APAA (differs); our order PPO < DDQN < APAA, the paper's APAA < PPO < DDQN "
        "< PER." + T9_WALL_TAIL)


def test_render_report_lists_algos_and_overrides_only_when_given():
    s = {**SETTINGS4, "algos": ["ddqn", "per", "ppo", "apaa"], "set": ["x=1", "y=2"]}
    lines = cmp.render_report(s, result4()).split("\n")
    assert lines[2] == ("1 seed x 5000 episodes per algorithm, E = 8 episodes per iteration, "
                        "base seed 0, overrides ['x=1', 'y=2'].")
    assert lines[8].endswith("--plan-width 0 --out DIR --set x=1 --set y=2")
    s = {**SETTINGS4, "algos": ("ddqn", "per", "ppo", "apaa"), "set": []}
    assert cmp.render_report(s, result4()).split("\n")[8].endswith("--out DIR")
    # Another order of the same four is written out.
    s = {**SETTINGS4, "algos": ["per", "ddqn", "ppo", "apaa"]}
    assert cmp.render_report(s, result4()).split("\n")[8].endswith(
        "--out DIR --algos per ddqn ppo apaa")


def test_settings_namespace():
    ns = cmp._Settings({"seeds": 2, "set": None})
    assert ns.seeds == 2 and ns.set == []
    assert cmp._Settings({"seeds": 2}).set == []
    assert cmp._Settings({"set": ["a=1"]}).set == ["a=1"]


# ---------------------------------------------------------------------------------------
# agreement on its own.


def _t10(**means):
    """Table 10 rows where every metric of an algorithm has the given means."""
    return {a: {c: one(float(v)) for c, v in zip(("task_reward", "collisions", "energy_used",
                                                   "time"), vals)}
            for a, vals in means.items()}


def test_agreement_nothing_settled_and_paper_values():
    # Exactly the paper's Table 10: every best agrees, no deviation line.
    t10 = _t10(**{a: [cmp.PAPER_TABLE10[a][c] for c in ("task_reward", "collisions",
                                                        "energy_used", "time")]
                  for a in ("ppo", "apaa")})
    t9 = {a: {"settled": 0, "settle_wall_s": none(), "settle_episode": none()}
          for a in ("ppo", "apaa")}
    conv = {"ppo": {"reached": 1, "to_90pct_best": one(10)},
            "apaa": {"reached": 1, "to_90pct_best": one(20)}}
    out = cmp.agreement(["ppo", "apaa"], t10, t9, conv)
    assert out == [
        # task reward APAA 117 > PPO 82; collisions APAA 0 < PPO 4; energy 337 < 1350;
        # time 12 < 111.
        "- **task reward**: best here is APAA, in the paper APAA (agrees); our order APAA > PPO "
        "(best first), the paper's APAA > PPO.",
        "- **collisions**: best here is APAA, in the paper APAA (agrees); our order APAA > PPO "
        "(best first), the paper's APAA > PPO.",
        "- **energy [J]**: best here is APAA, in the paper APAA (agrees); our order APAA > PPO "
        "(best first), the paper's APAA > PPO.",
        "- **time [s]**: best here is APAA, in the paper APAA (agrees); our order APAA > PPO "
        "(best first), the paper's APAA > PPO.",
        "- **convergence**: fastest to 90 % of the best final TCR is PPO; the paper finds APAA "
        "fastest (Fig. 7) (differs).",
        "- **convergence time (Table 9)**: no algorithm's curve settled in this run.",
    ]


def test_agreement_skips_a_settled_run_without_a_finite_time():
    t10 = _t10(ddqn=[1, 1, 1, 1], per=[1, 1, 1, 1])
    # PER "settled" but its wall time is not finite; DDQN settled at 9 s.
    t9 = {"ddqn": {"settled": 1, "settle_wall_s": one(9.0)},
          "per": {"settled": 1, "settle_wall_s": none()}}
    conv = {a: {"reached": 0, "to_90pct_best": none()} for a in ("ddqn", "per")}
    out = cmp.agreement(["ddqn", "per"], t10, t9, conv)
    # Ties keep the given order (sorted is stable): DDQN first everywhere.
    assert out[0] == ("- **task reward**: best here is DDQN, in the paper PER (differs); our "
                      "order DDQN > PER (best first), the paper's PER > DDQN.")
    assert out[1] == "  - DDQN: 1.0 here vs 105 in the paper (lower by 99%)."
    assert out[-1] == (
        "- **convergence time (Table 9, by wall time)**: quickest to converge here is DDQN, in "
        "the paper DDQN (agrees); our order DDQN, the paper's DDQN < PER." + T9_WALL_TAIL)
    # Neither reached 90 % of the best: both "infinitely slow", DDQN first.
    assert out[-2] == ("- **convergence**: fastest to 90 % of the best final TCR is DDQN; the "
                       "paper finds APAA fastest (Fig. 7) (differs).")


def test_agreement_settled_zero_with_a_finite_time_is_skipped():
    t10 = _t10(ddqn=[1, 1, 1, 1], apaa=[1, 1, 1, 1])
    t9 = {"ddqn": {"settled": 0, "settle_wall_s": one(1.0)},
          "apaa": {"settled": 2, "settle_wall_s": one(50.0)}}
    conv = {"ddqn": {"reached": 0, "to_90pct_best": one(1.0)},
            "apaa": {"reached": 2, "to_90pct_best": one(30.0)}}
    out = cmp.agreement(["ddqn", "apaa"], t10, t9, conv)
    # DDQN's 1.0 counts for neither: it reached / settled in no seed.
    assert out[-2] == ("- **convergence**: fastest to 90 % of the best final TCR is APAA; the "
                       "paper finds APAA fastest (Fig. 7) (agrees).")
    assert out[-1].startswith("- **convergence time (Table 9, by wall time)**: quickest to "
                              "converge here is APAA, in the paper APAA (agrees); our order "
                              "APAA, the paper's APAA < DDQN.")


def test_agreement_deviation_just_above_a_quarter():
    # Collisions 3.76 vs the paper's 3: 0.76 / 3 = 25.3 % > 25 %, higher.
    t10 = _t10(ddqn=[105, 3.76, 560, 84])
    t9 = {"ddqn": {"settled": 0, "settle_wall_s": none()}}
    conv = {"ddqn": {"reached": 0, "to_90pct_best": none()}}
    out = cmp.agreement(["ddqn"], t10, t9, conv)
    assert out[2] == "  - DDQN: 3.8 here vs 3 in the paper (higher by 25%)."
    assert len(out) == 7


def test_rank():
    vals = {"a": 2.0, "b": 1.0, "c": 3.0}
    assert cmp._rank(vals, True) == ["c", "a", "b"]
    assert cmp._rank(vals, False) == ["b", "a", "c"]


@settings(max_examples=50, deadline=None)
@given(st.dictionaries(st.sampled_from(cmp.ORDER), st.integers(-100, 100), min_size=1))
def test_rank_orders_best_first(vals):
    hi = cmp._rank(vals, True)
    lo = cmp._rank(vals, False)
    assert sorted(hi) == sorted(vals) == sorted(lo)
    assert [vals[a] for a in hi] == sorted(vals.values(), reverse=True)
    assert [vals[a] for a in lo] == sorted(vals.values())
