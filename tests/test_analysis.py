"""Learning-curve statistics on tiny hand-made curves."""

import numpy as np

from apaa_jax.analysis.curves import (
    episodes_to_fraction,
    episodes_to_settle,
    final_level,
    moving_average,
    seed_curves,
    wall_at,
)


def test_moving_average_by_hand():
    y = np.array([[0.0, 2.0, 4.0, 6.0]])
    np.testing.assert_allclose(moving_average(y, 2), [[0.0, 1.0, 3.0, 5.0]])
    np.testing.assert_allclose(moving_average(y, 1), y)


def test_seed_curves_sorts_by_episode_per_seed():
    m = {"seed": np.array([1, 0, 0, 1]), "episode": np.array([2, 2, 1, 1]),
         "tcr": np.array([40.0, 20.0, 10.0, 30.0])}
    ep, c = seed_curves(m, "tcr")
    assert ep.tolist() == [1, 2]
    assert c.tolist() == [[10.0, 20.0], [30.0, 40.0]]


def test_episodes_to_fraction_rising_and_falling_and_never():
    ep = np.arange(1, 11)
    # Seed 0 rises 0, 1, ..., 8, then 10: start (window 1) = 0, final (last 1) = 10,
    # 90 % level = 9, first reached at episode 10.
    rise = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8, 10], float)
    # Seed 1 falls from -10 toward -100 (a cost): level -10 + 0.9 (-90) = -91 at episode 9.
    fall = np.array([-10, -20, -30, -40, -50, -60, -70, -80, -100, -100], float)
    curves = np.stack([rise, fall])
    np.testing.assert_allclose(final_level(curves, last=3), [(7 + 8 + 10) / 3, (-80 - 100 - 100) / 3])
    out = episodes_to_fraction(ep, curves, 0.9, last=1, window=1)
    assert out.tolist() == [10.0, 9.0]
    # A target above anything reached is never reached.
    never = episodes_to_fraction(ep, curves[:1], 0.9, last=1, window=1, target=100.0)
    assert np.isnan(never[0])


def test_episodes_to_settle_by_hand():
    ep = np.arange(1, 11)
    curves = np.array([
        # start 0, final (last 2) 10, band 1: last outside is 5 (episode 3), so episode 4.
        [0, 10, 5, 9, 10, 10, 9.5, 10, 10, 10],
        # Falling: start 0, final -100, band 10: last outside is -60 (episode 6), so 7.
        [0, -50, -100, -100, -100, -60, -100, -100, -100, -100],
        # Final (10 + 0) / 2 = 5, band 0.5; the last episode is outside: never.
        [0, 0, 0, 0, 0, 0, 0, 0, 10, 0],
        # Flat: a zero band, and never outside it.
        [3, 3, 3, 3, 3, 3, 3, 3, 3, 3],
    ], float)
    out = episodes_to_settle(ep, curves, 0.1, last=2, window=1)
    np.testing.assert_array_equal(out, [4, 7, np.nan, 1])
    # Window 2: start 5, band 0.5; moving average 0, 5, 7.5, 7, 9.5, 10, ...: episode 5.
    assert episodes_to_settle(ep, curves[:1], 0.1, last=2, window=2).tolist() == [5.0]
    # A wider band settles earlier: band 5 admits 5 (episode 3) and 9.
    assert episodes_to_settle(ep, curves[:1], 0.5, last=2, window=1).tolist() == [2.0]


def test_wall_at_reads_the_timeline_linearly_within_chunks():
    got = wall_at(np.array([4.0, 6.0, 2.0, np.nan, 10.0]), [4, 8, 10], [2.0, 6.0, 7.0])
    np.testing.assert_allclose(got, [2.0, 4.0, 1.0, np.nan, 7.0])


def test_convergence_definitions_state_the_windows_and_levels_they_were_given():
    """The sentences a report prints beside its convergence columns, every argument in its
    place (a report that trained with other windows must not state the defaults)."""
    from apaa_jax.analysis.convergence import definition, settle_definition

    assert definition(0.8, 20, 300, target="the best level") == (
        "first episode whose 20-episode moving average has covered 80 % of the way from the "
        "curve's start (its first 20 episodes) to the best level (mean of the last 300 "
        "episodes); a falling curve is read the same way downward, so negative rewards are "
        "handled; 'never' if it is not reached")
    assert settle_definition(0.05, 20, 300) == (
        "first episode from which the 20-episode moving average of TCR stays, to the end of "
        "the run, within ± 5 % of the distance the curve travelled (from the mean of its first "
        "20 episodes to its final level, the mean of the last 300 episodes) around that final "
        "level; 'never' if it is outside the band at the last episode")
    # The defaults are the windows of docs/results.md: 90 %, 50 episodes, the last 500.
    assert definition() == definition(0.9, 50, 500, target="its own final level")
    assert settle_definition() == settle_definition(0.1, 50, 500)


def test_final_level_is_the_mean_of_the_last_500_episodes_by_default():
    from apaa_jax.analysis.curves import final_level

    curves = np.concatenate([np.zeros((2, 500)), np.ones((2, 500))], axis=1)
    curves[1, -1] = 3.0
    np.testing.assert_array_equal(final_level(curves), [1.0, 1.0 + 2.0 / 500])
    np.testing.assert_array_equal(final_level(curves, last=1000), [0.5, 0.5 + 2.0 / 1000])


def test_feasible_range_tightens_only_the_metric_each_bound_is_for():
    from apaa_jax.analysis.intervals import feasible_range

    inf = float("inf")
    bounds = dict(max_task_reward=50.0, horizon=200.0, num_targets=5)
    assert feasible_range("time", **bounds) == (0.0, 200.0)
    assert feasible_range("task_reward", **bounds) == (0.0, 50.0)
    assert feasible_range("salvaged", **bounds) == (0.0, 5.0)
    # Each bound is one metric's: the others keep their own ranges.
    assert feasible_range("energy_used", **bounds) == (0.0, inf)
    assert feasible_range("tcr", horizon=200.0) == (-inf, inf)
    assert feasible_range("salvage_rate", **bounds) == (0.0, 1.0)
    assert feasible_range("time") == (0.0, inf)
    assert feasible_range("no_such_metric", **bounds) == (-inf, inf)


def test_episodes_to_fraction_counts_reaching_the_level_exactly_both_ways():
    """The level is reached when the moving average equals it (``>=`` rising, ``<=``
    falling), and the default window is 50 episodes. Halves of small counts are exact."""
    from apaa_jax.analysis.curves import episodes_to_fraction

    episodes = np.arange(1, 201)
    # Window 4: four zeros, then ones. Start 0, final level 1, the 50 % level 0.5: the
    # 4-episode average is 2/4 at episode 6. Falling (the mirror): 0.5 again, at 6.
    up = np.concatenate([np.zeros(4), np.ones(196)])
    curves = np.stack([up, 1.0 - up])
    np.testing.assert_array_equal(
        episodes_to_fraction(episodes, curves, 0.5, last=100, window=4), [6, 6])
    # The default window: 50 zeros, then ones; 25 ones of 50 at episode 75.
    up = np.concatenate([np.zeros(50), np.ones(150)])
    np.testing.assert_array_equal(
        episodes_to_fraction(episodes, np.stack([up, 1.0 - up]), 0.5, last=100), [75, 75])


def test_an_interval_holds_its_mean_when_the_mean_rounds_past_the_samples():
    """Three samples of 0.7 average to 0.6999999999999998 in floating point, below their own
    minimum (and six of 0.7 to 0.7000000000000001, above their maximum): the min-max interval
    still holds the mean, as every interval this project reports does."""
    from apaa_jax.analysis.intervals import summarize

    for n in (3, 6):
        stat = summarize(np.full(n, 0.7))
        assert stat["lo"] <= stat["mean"] <= stat["hi"], stat
    assert summarize(np.full(3, 0.7))["lo"] == np.full(3, 0.7).mean()
