"""The reports' small rules, each on hand-made values: shares of a reference, salvage events
of a trajectory, report windows and their labels, interval kinds and their sentences, and the
edge cases of :func:`~apaa_jax.analysis.intervals.summarize` and ``band``."""

from __future__ import annotations

import math

import numpy as np
import pytest

from apaa_jax.analysis.intervals import (
    MIN_T_SAMPLES,
    band,
    describe,
    format_mean_sd,
    format_stat,
    method_for,
    note,
    summarize,
)
from apaa_jax.analysis.ratios import format_share, share
from apaa_jax.analysis.salvages import salvage_events
from apaa_jax.analysis.windows import (
    check_window,
    episodes_label,
    evaluations_label,
    final_label,
    final_window,
    smoothing_label,
    smoothing_window,
)

NAN = float("nan")


# ------------------------------------------------------------------------------ shares
def test_share_notes_by_hand():
    assert share(30.0, 0.5) == {"share": 60.0, "note": "above the plan: the plan (0.5) is "
                                                       "weaker than this method"}
    assert share(0.0, 10.0) == {"share": 0.0, "note": None}  # zero is not below zero
    assert share(10.0, 10.0) == {"share": 1.0, "note": None}  # the plan itself is no note
    assert share(-5.0, 10.0, "coalition") == {
        "share": -0.5, "note": "negative: the value (-5.0) is below zero"}
    assert share(5.0, None) == {"share": None,
                                "note": "no share: the plan's value (None) is not positive"}
    assert share(5.0, -2.25, "the best allocator")["note"] == (
        "no share: the best allocator's value (-2.2) is not positive")
    for value in (None, NAN, math.inf):
        assert share(value, 10.0) == {"share": None, "note": "no share: the value is not finite"}


def test_format_share_at_its_edges():
    assert format_share({"share": 0.0}) == "0.00"
    assert format_share({"share": 1.0}) == "1.00"
    assert format_share({"share": 0.5}) == "0.50"
    assert format_share({"share": 1.5}, 1) == "1.5 (above plan)"
    assert format_share({"share": -0.25}) == "-0.25 (below 0)"
    assert format_share({"share": None}) == "—"


# ---------------------------------------------------------------------- salvage events
def _state(completed, auv_pos, target_pos):
    return {"completed": completed, "auv_pos": auv_pos, "target_pos": target_pos}


def test_salvage_events_name_every_auv_inside_the_radius_and_only_new_completions():
    targets = [[0.0, 0.0], [10.0, 0.0]]
    # Target 1 was complete before the trajectory starts (a trajectory cut mid-episode): it
    # is no event. Step 1 completes target 0 with AUVs 0 and 2 inside the radius 1 (AUV 0 at
    # 0.99, AUV 2 on the rim itself is outside: the radius is strict) and AUV 1 far away.
    initial = _state([False, True], [[5.0, 5.0]] * 3, targets)
    s1 = _state([True, True], [[0.99, 0.0], [5.0, 5.0], [0.0, 0.5]], targets)
    s2 = _state([True, True], [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]], targets)
    events = salvage_events({"initial": initial, "steps": [s1, s2]}, 1.0)
    assert events == [{"target": 0, "step": 1, "auvs": [0, 2], "pos": [0.0, 0.0]}]
    on_rim = _state([True, True], [[1.0, 0.0], [5.0, 5.0], [0.0, -0.2]], targets)
    assert salvage_events({"initial": initial, "steps": [on_rim]}, 1.0)[0]["auvs"] == [2]


def test_a_salvage_with_every_auv_just_outside_the_rim_names_the_nearest():
    # The JSON's 6-digit rounding can move the salvaging AUV onto or past the rim.
    targets = [[0.0, 0.0]]
    initial = _state([False], [[9.0, 9.0], [9.0, 9.0]], targets)
    s1 = _state([True], [[3.0, 0.0], [0.0, 1.000001]], targets)
    assert salvage_events({"initial": initial, "steps": [s1]}, 1.0) == [
        {"target": 0, "step": 1, "auvs": [1], "pos": [0.0, 0.0]}]


# ----------------------------------------------------------------------------- windows
def test_windows_and_their_labels_by_hand():
    assert final_window(101) == 50 and isinstance(final_window(101), int)
    assert final_window(5000, 300) == 300 and final_window(0) == 1
    assert smoothing_window(1) == 1 and smoothing_window(40, 10) == 10
    assert episodes_label([]) == "no episodes"
    assert episodes_label([750, 250, 500]) == "episodes 250, 500 and 750"
    assert episodes_label([1, 2, 3, 4]) == "episodes 1, 2, 3 and 4"
    assert episodes_label([1, 2, 3, 4, 5]) == "episodes 1-5 (5 of them)"
    assert final_label(1) == "the last episode" and final_label(2) == "the last 2 episodes"
    assert smoothing_label(1) == "no smoothing (raw episodes)"
    assert smoothing_label(0) == "no smoothing (raw episodes)"
    assert smoothing_label(2) == "2-episode moving average"
    assert evaluations_label(2, [500, 250]) == (
        "its last 2 greedy evaluations (episodes 250 and 500)")


def test_check_window_takes_its_whole_range_and_names_the_run():
    assert check_window(1, 100) == 1 and check_window(100, 100) == 100
    with pytest.raises(ValueError) as e:
        check_window(0, 100)
    assert str(e.value) == ("--window must be an integer in 1..100 (the run holds 100 episodes "
                            "per seed), got 0")
    with pytest.raises(ValueError) as e:
        check_window(2, 1, source="config field 'window'")
    assert str(e.value) == ("config field 'window' must be an integer in 1..1 (the run holds "
                            "1 episode per seed), got 2")


# --------------------------------------------------------------------------- intervals
def test_method_for_passes_its_threshold_and_never_gives_t_below_two():
    assert method_for(2, 2) == "t" and method_for(3, 3) == "t" and method_for(2, 3) == "min-max"
    assert method_for(2, 1) == "t" and method_for(1, 1) == "single"  # a t needs 2 samples
    assert summarize([1.0, 2.0, 3.0], min_t=3)["method"] == "t"
    assert band([[1.0], [2.0], [3.0]], min_t=3)["method"] == "t"
    assert summarize([1.0, 2.0, 3.0])["method"] == "min-max"  # MIN_T_SAMPLES = 5
    assert MIN_T_SAMPLES == 5


def test_summarize_of_no_finite_sample_is_every_field_nan():
    s = summarize([NAN, None, math.inf], level=0.9)  # JSON nulls count as missing
    assert set(s) == {"mean", "sd", "n", "lo", "hi", "method", "level"}
    assert (s["n"], s["method"], s["level"]) == (0, "none", 0.9)
    assert all(isinstance(s[k], float) and math.isnan(s[k]) for k in ("mean", "sd", "lo", "hi"))
    assert summarize([1.0, None, 3.0])["n"] == 2
    assert summarize([1.0, 3.0], level=0.8)["level"] == 0.8


def test_summarize_and_band_clip_the_mean_to_what_is_possible():
    below = summarize([-1.0, -2.0], 0.0, 1.0)
    assert (below["mean"], below["lo"], below["hi"]) == (0.0, 0.0, 0.0)
    above = summarize([3.0, 2.0], 0.0, 1.0)
    assert (above["mean"], above["lo"], above["hi"]) == (1.0, 1.0, 1.0)
    b = band([[-1.0, 3.0], [-3.0, 5.0]], 0.0, 2.0, level=0.9)
    np.testing.assert_array_equal(b["mean"], [0.0, 2.0])
    assert b["level"] == 0.9


def test_band_t_interval_by_hand_both_ends_and_floats_from_integers():
    # Columns 0, 2, 4, 6, 8 and 1, 3, 5, 7, 9: mean 4 and 5, sd sqrt(10), t_0.975(4) = 2.776445:
    # half-width 2.776445 * 3.1622777 / sqrt(5) = 3.9264864.
    t = band(np.arange(10).reshape(5, 2))
    assert t["lo"].dtype == np.float64 and t["mean"].dtype == np.float64
    np.testing.assert_allclose(t["lo"], [4 - 3.9264864, 5 - 3.9264864], atol=1e-6)
    np.testing.assert_allclose(t["hi"], [4 + 3.9264864, 5 + 3.9264864], atol=1e-6)
    mm = band([[1, 4], [3, 2]])
    assert mm["lo"].dtype == np.float64 and mm["lo"].tolist() == [1.0, 2.0]


def test_formats_of_a_stat_without_a_finite_mean_or_count():
    nan_mean = {"n": 3, "mean": NAN, "lo": NAN, "hi": NAN, "sd": NAN, "method": "t"}
    assert format_stat(nan_mean) == "never" and format_mean_sd(nan_mean) == "never"
    empty = summarize([])
    assert format_stat(empty) == "never" and format_mean_sd(empty) == "never"
    one = summarize([7.25])
    assert format_stat(one, show_n=False) == "7.2" and format_stat(one, 2) == "7.25 (n=1)"
    # A stat of several samples without its sd (e.g. read from a file) shows the mean.
    assert format_mean_sd({"n": 3, "mean": 2.0, "sd": None}) == "2.0"
    assert format_mean_sd({"n": 3, "mean": 2.0, "sd": 0.25}, 2) == "2.00 ± 0.25"


def test_describe_every_kind_by_hand():
    assert describe("t", 10) == "95 % Student-t interval of the mean over 10 seeds"
    assert describe("t", 6, "scenarios", 0.9) == (
        "90 % Student-t interval of the mean over 6 scenarios")
    assert describe("min-max", 2) == (
        "min-max range of 2 seeds, too few for a t interval (fewer than 5)")
    assert describe("single", 1) == "one seed: no interval"
    assert describe("single", 1, "data") == "one data: no interval"
    assert describe("none", 0) == "no samples"
    assert describe("t", 10, short=True) == "95 % t interval, 10 seeds"
    assert describe("t", 8, "runs", 0.99, short=True) == "99 % t interval, 8 runs"
    assert describe("min-max", 3, short=True) == "min-max, 3 seeds"
    assert describe("single", 1, short=True) == "n = 1"
    assert describe("none", 0, short=True) == "none"


def test_note_names_every_kind_used_once():
    t10 = {"method": "t", "n": 10, "level": 0.95}
    mm2 = {"method": "min-max", "n": 2}
    one = {"method": "single", "n": 1}
    none = {"method": "none", "n": 0}
    # Kinds in the order of their names (min-max before t), whatever the table's order.
    assert note([t10, t10, mm2]) == (
        "Intervals: min-max range of 2 seeds, too few for a t interval (fewer than 5); 95 % "
        "Student-t interval of the mean over 10 seeds; every interval is clipped to the "
        "metric's possible range.")
    assert note([mm2, one], of="scenarios") == (
        "Intervals: min-max range of 2 scenarios, too few for a t interval (fewer than 5); "
        "one scenario: no interval; every interval is clipped to the metric's possible range.")
    assert note([one, none]) == "one seed: no interval."
    assert note([none]) == "No samples." and note([]) == "No samples."
    # Each kind at its own level; a stat without a level is read at 95 %.
    assert note([{"method": "t", "n": 6, "level": 0.9}]) == (
        "Intervals: 90 % Student-t interval of the mean over 6 seeds; every interval is "
        "clipped to the metric's possible range.")
    assert note([{"method": "t", "n": 6}]).startswith(
        "Intervals: 95 % Student-t interval of the mean over 6 seeds;")
    # Counts in numeric order, not as text ("10" before "6").
    assert note([{"method": "t", "n": 10}, {"method": "t", "n": 6}]) == (
        "Intervals: 95 % Student-t interval of the mean over 6 seeds; 95 % Student-t interval "
        "of the mean over 10 seeds; every interval is clipped to the metric's possible range.")
