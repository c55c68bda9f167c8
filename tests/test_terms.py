"""The TCR split into its four reward terms (``apaa_jax.analysis.terms``), by hand and
against the environment's own metrics."""

from __future__ import annotations

import jax
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apaa_jax.analysis.terms import TERMS, as_floats, gap_by_term, reward_terms
from apaa_jax.env import EnvParams, make_scenario
from apaa_jax.play.rollout import replay

split = jax.jit(reward_terms)


def _still_water(auv_pos, max_steps):
    # No current (eddy strength 0) and a heavy far target: nothing is salvaged, nothing
    # drifts, so every term can be counted by hand.
    sc = make_scenario(auv_pos=auv_pos, auv_speed=[1, 1], auv_power=[3, 3],
                       auv_energy=[600, 600], target_pos=[[3, 9]], target_weight=[50],
                       target_emergency=[8], eddy_center=[[5, 5]], eddy_strength=[0.0])
    return EnvParams(scenario=sc, max_steps=max_steps)


def test_terms_by_hand_moving_and_still():
    # AUV 0 heads N at full speed toward the target above it: r_e = -2 (Eq. 14 with
    # |v| = vmax), r_m = 0 (closer). AUV 1 stays: r_e = 0, r_m = -0.5 (not closer). Three
    # steps: r_e = -6, r_m = -1.5, no collision, no completion; TCR -7.5.
    params = _still_water([[3, 3], [7, 7]], 3)
    t = as_floats(split(params, np.array([[1, 0]] * 3)))
    assert t == pytest.approx({"r_c": 0.0, "r_e": -6.0, "r_m": -1.5, "r_o": 0.0}, abs=1e-5)


def test_terms_by_hand_collision():
    # Two AUVs 0.05 apart (tau = 0.1), both staying for two steps: each pays r_o = -2 and
    # r_m = -0.5 every step: r_o = -8, r_m = -2.
    params = _still_water([[3, 3], [3, 3.05]], 2)
    t = as_floats(split(params, np.zeros((2, 2), int)))
    assert t == pytest.approx({"r_c": 0.0, "r_e": 0.0, "r_m": -2.0, "r_o": -8.0}, abs=1e-5)


@pytest.fixture(scope="module")
def paper():
    from apaa_jax.env.scenarios import paper_params

    return paper_params()


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_terms_add_up_to_the_episode_tcr_and_task_reward(paper, seed):
    # Any action sequence: the terms sum to the replayed episode's TCR, and the completion
    # term is its task reward (every AUV receives r_c).
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, 17, size=(paper.max_steps, 3))
    t = as_floats(split(paper, actions))
    final = jax.jit(replay)(paper, actions)[1].metrics
    assert sum(t.values()) == pytest.approx(float(final.tcr), abs=1e-3)
    assert t["r_c"] == pytest.approx(float(final.task_reward), abs=1e-3)
    assert all(t[k] <= 0.0 for k in ("r_e", "r_m", "r_o"))


def test_vmapped_terms_equal_looped(paper):
    rng = np.random.default_rng(3)
    batch = rng.integers(0, 17, size=(3, paper.max_steps, 3))
    vm = as_floats(jax.jit(jax.vmap(reward_terms, in_axes=(None, 0)))(paper, batch))
    for i in range(3):
        one = as_floats(split(paper, batch[i]))
        for k in TERMS:
            assert vm[k][i] == pytest.approx(one[k], abs=1e-4)


def test_gap_by_term_by_hand():
    ref = {"r_c": 120.0, "r_e": -10.0, "r_m": -5.0, "r_o": 0.0}
    seeds = {"r_c": [115.0, 118.0], "r_e": [-12.0, -9.0], "r_m": [-8.0, -5.0], "r_o": [-2.0, 0.0]}
    g = gap_by_term(seeds, ref)
    np.testing.assert_allclose(g["r_c"], [5.0, 2.0])
    np.testing.assert_allclose(g["r_e"], [2.0, -1.0])  # seed 1 spent less than the plan
    np.testing.assert_allclose(g["r_m"], [3.0, 0.0])
    np.testing.assert_allclose(g["r_o"], [2.0, 0.0])
    np.testing.assert_allclose(g["total"], [12.0, 1.0])
