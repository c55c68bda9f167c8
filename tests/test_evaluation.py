"""Greedy evaluation on batches of scenarios (:mod:`apaa_jax.play.evaluation`), by hand:
the two key chains, the stacked scenarios against a loop, the normalised metrics, the
chunking and its progress calls, and the agent policy's wiring. Small sizes (2 AUVs, 3
targets, 6 steps): every program here compiles in about a second."""

from __future__ import annotations

from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from apaa_jax.env.params import EpisodeMetrics
from apaa_jax.env.scenarios import random_params_like
from apaa_jax.play import evaluation as ev
from apaa_jax.play.rollout import rollout
from apaa_jax.policies import random_policy
from apaa_jax.training.generalist import size_template
from tests.trees import CROSS_PROGRAM_ATOL, CROSS_PROGRAM_RTOL, assert_trees_close

STEPS = 6


@pytest.fixture(scope="module")
def template():
    return size_template(2, 3, max_steps=STEPS)


def _stay(key, state, params):
    """Every AUV holds still (action 0): the same actions whatever the key."""
    del key, params
    return jnp.zeros(state.auv_pos.shape[0], jnp.int32)


def test_the_two_key_chains_by_hand():
    # Held out: fold_in(fold_in(PRNGKey(seed), HELDOUT_DOMAIN), i); the evaluate command's:
    # fold_in(PRNGKey(seed), i). The constants are part of every recorded result.
    assert (ev.HELDOUT_SEED, ev.HELDOUT_DOMAIN) == (0x7E57, 0x5CE7A)
    for seed in (ev.HELDOUT_SEED, 3):
        root = jax.random.fold_in(jax.random.PRNGKey(seed), 0x5CE7A)
        want = np.stack([np.asarray(jax.random.fold_in(root, i)) for i in range(3)])
        np.testing.assert_array_equal(np.asarray(ev.heldout_keys(3, seed)), want)
    np.testing.assert_array_equal(np.asarray(ev.heldout_keys(3)),
                                  np.asarray(ev.heldout_keys(3, 0x7E57)))
    assert ev.heldout_keys(5).shape == (5, 2)


def test_scenario_batches_are_the_looped_draws(template):
    keys = ev.heldout_keys(3)
    batch = ev.scenario_batch(template, keys)
    for i in range(3):
        one = random_params_like(template, keys[i])
        assert_trees_close(jax.tree.map(lambda x, i=i: x[i], batch), one)
    # evaluate's scenarios: scenario i from fold_in(PRNGKey(seed), i).
    drawn = ev.evaluation_scenarios(template, 2, 7)
    for i in range(2):
        one = random_params_like(template, jax.random.fold_in(jax.random.PRNGKey(7), i))
        assert_trees_close(jax.tree.map(lambda x, i=i: x[i], drawn), one)
    assert drawn.scenario.target_pos.shape[0] == 2


def test_max_task_reward_by_hand():
    # N_u * sum(e0): 3 AUVs and emergencies 1, 2, 4 -> 21; batched: one per scenario.
    one = SimpleNamespace(scenario=SimpleNamespace(auv_pos=jnp.zeros((3, 2)),
                                                   target_emergency=jnp.array([1.0, 2.0, 4.0])))
    assert float(ev.max_task_reward(one)) == 21.0
    two = SimpleNamespace(scenario=SimpleNamespace(
        auv_pos=jnp.zeros((2, 3, 2)), target_emergency=jnp.array([[1.0, 2.0, 4.0], [0.5, 0.5, 0.0]])))
    np.testing.assert_array_equal(np.asarray(ev.max_task_reward(two)), [21.0, 3.0])


def test_per_scenario_by_hand():
    # Two scenarios of 2 AUVs and 4 targets: salvage rate = salvaged / 4, task fraction =
    # task reward / (2 * sum(e0)) = task reward / 2 * (4, 2).
    m = EpisodeMetrics(tcr=jnp.array([5.0, -1.0]), task_reward=jnp.array([4.0, 1.0]),
                       energy_used=jnp.array([7.0, 8.0]), collisions=jnp.array([0, 3]),
                       time=jnp.array([10.0, 12.0]), salvaged=jnp.array([1, 4]))
    batch = SimpleNamespace(scenario=SimpleNamespace(
        auv_pos=jnp.zeros((2, 2, 2)), target_pos=jnp.zeros((2, 4, 2)),
        target_emergency=jnp.array([[1.0, 1.0, 1.0, 1.0], [0.5, 0.5, 0.5, 0.5]])))
    per = ev.per_scenario(m, batch)
    want = {"salvage_rate": [0.25, 1.0], "task_fraction": [0.5, 0.25], "task_reward": [4.0, 1.0],
            "tcr": [5.0, -1.0], "energy_used": [7.0, 8.0], "collisions": [0.0, 3.0],
            "time": [10.0, 12.0]}
    assert set(per) == set(want)
    for k, v in want.items():
        assert isinstance(per[k], np.ndarray) and per[k].dtype == np.float64, k
        np.testing.assert_array_equal(per[k], v, err_msg=k)


def test_evaluate_batch_is_the_looped_rollouts(template):
    batch = ev.evaluation_scenarios(template, 3, 1)
    key = jax.random.PRNGKey(4)
    got = ev.evaluate_batch(random_policy, batch, key)
    default = ev.evaluate_batch(random_policy, batch)  # the key defaults to PRNGKey(0)
    for i in range(3):
        one = jax.tree.map(lambda x, i=i: x[i], batch)
        want = rollout(key, one, random_policy)[1].metrics
        want0 = rollout(jax.random.PRNGKey(0), one, random_policy)[1].metrics
        for a, b in ((got, want), (default, want0)):
            for f in ("tcr", "task_reward", "energy_used", "collisions", "time", "salvaged"):
                np.testing.assert_allclose(np.asarray(getattr(a, f))[i],
                                           np.asarray(getattr(b, f)), rtol=CROSS_PROGRAM_RTOL, atol=CROSS_PROGRAM_ATOL,
                                           err_msg=f)
    # The random policy's draws depend on the key: another key, other episodes.
    assert not np.array_equal(np.asarray(got.tcr), np.asarray(default.tcr))


def test_chunking_changes_no_number_and_reports_progress(template):
    # 5 scenarios in chunks of 2: calls of 2, 2 and 1, progress after each (2, 4, 5 of 5).
    batch = ev.evaluation_scenarios(template, 5, 2)
    whole = ev.evaluate_policy(random_policy, batch, chunk=5)
    seen = []
    parts = ev.evaluate_policy(random_policy, batch, chunk=2,
                               progress=lambda done, total: seen.append((done, total)))
    assert seen == [(2, 5), (4, 5), (5, 5)]
    assert set(parts) == set(whole) and all(parts[k].shape == (5,) for k in parts)
    for k in whole:
        np.testing.assert_allclose(parts[k], whole[k], rtol=CROSS_PROGRAM_RTOL,
                                   atol=CROSS_PROGRAM_ATOL, err_msg=k)
    # A chunk as long as the batch is one call; the default chunk holds all 5.
    one = []
    ev.evaluate_policy(random_policy, batch, progress=lambda d, t: one.append((d, t)))
    assert one == [(5, 5)]


def test_the_default_chunk_is_250_scenarios(monkeypatch, template):
    # 600 scenarios in calls of 250, 250 and 100, each given its own slice in order (the
    # stand-in episode's TCR is its scenario's first target's x, so the concatenation is
    # the batch's column). Only the slicing is under test: the episodes are stood in for.
    def fake(policy, part):
        x = part.scenario.target_pos[:, 0, 0]
        zero = jnp.zeros_like(x)
        return EpisodeMetrics(tcr=x, task_reward=zero, energy_used=zero, collisions=zero,
                              time=zero, salvaged=jnp.full(x.shape, part.scenario.target_pos.shape[0]))

    monkeypatch.setattr(ev, "evaluate_jit", fake)
    batch = ev.evaluation_scenarios(template, 600, 0)
    seen = []
    per = ev.evaluate_policy(None, batch, progress=lambda d, t: seen.append((d, t)))
    assert seen == [(250, 600), (500, 600), (600, 600)]
    np.testing.assert_array_equal(per["tcr"], np.asarray(batch.scenario.target_pos[:, 0, 0], float))
    # salvaged = the call's length, / 3 targets: the calls were 250, 250 and 100 long.
    np.testing.assert_array_equal(per["salvage_rate"] * 3, [250] * 500 + [100] * 100)


def test_agent_policy_is_the_greedy_of_the_observation(template):
    # The policy drops its key and asks the agent's greedy (or the one given) for the
    # observation's actions with the agent's state.
    from apaa_jax.env.environment import reset
    from apaa_jax.env.observation import observe_view

    params = jax.tree.map(lambda x: x[0], ev.evaluation_scenarios(template, 1, 0))
    _, state = reset(jax.random.PRNGKey(1), params)
    calls = []

    def greedy(agent_state, obs, p):
        calls.append((agent_state, obs, p))
        return jnp.full(state.auv_pos.shape[0], agent_state, jnp.int32)

    agent = SimpleNamespace(greedy=greedy)
    out = ev.agent_policy(agent, 3)(jax.random.PRNGKey(9), state, params)
    np.testing.assert_array_equal(np.asarray(out), [3, 3])
    assert calls[0][0] == 3 and calls[0][2] is params
    assert_trees_close(calls[0][1], observe_view(state, params), rtol=0, atol=0)
    other = ev.agent_policy(agent, 3, lambda s, o, p: jnp.full(2, s + 1, jnp.int32))
    np.testing.assert_array_equal(np.asarray(other(None, state, params)), [4, 4])
    assert len(calls) == 1  # the given greedy, not the agent's


def test_summarize_bounds_time_by_the_longest_horizon():
    # The time interval's upper bound is the longest horizon of the batch: max(20 * 2, 30 * 1)
    # = 40 s. Five equal values give a point, and a spread one is clipped at 40.
    per = {"salvage_rate": np.full(5, 1.0), "task_fraction": np.zeros(5),
           "energy_used": np.full(5, 2.0), "collisions": np.full(5, 1.0),
           "time": np.array([40.0, 40, 40, 40, 0])}
    batch = SimpleNamespace(max_steps=np.array([20, 30]), dt=np.array([2.0, 1.0]))
    means, cis = ev.summarize_evaluation(per, batch)
    assert set(means) == {*ev.EVALUATE_FIELDS, "n"} and set(cis) == set(ev.EVALUATE_FIELDS)
    assert means["n"] == 5 and means["time"] == pytest.approx(32.0)
    assert cis["time"][1] == 40.0 and 0.0 <= cis["time"][0] < 32.0
    assert cis["salvage_rate"] == [1.0, 1.0] and cis["task_fraction"] == [0.0, 0.0]
    assert means["energy"] == 2.0 and cis["energy"] == [2.0, 2.0]
    assert means["collisions"] == 1.0 and cis["collisions"] == [1.0, 1.0]
    # Each share is clipped to [0, 1] at both ends and the time at 0: 0, 0, 0, 0, 1 has mean
    # 0.2 and half width 2.77645 * 0.44721 / sqrt(5) = 0.55529 -> [0, 0.75529]; 0, 1, 1, 1, 1
    # -> [0.24471, 1]; the time 0, 0, 0, 0, 40 -> 8 +- 22.212 -> [0, 30.212].
    low, high = np.array([0.0, 0, 0, 0, 1]), np.array([0.0, 1, 1, 1, 1])
    for a, b in ((low, high), (high, low)):
        _, cis = ev.summarize_evaluation({**per, "salvage_rate": a, "task_fraction": b,
                                          "time": 40 * low}, batch)
        for field, v in (("salvage_rate", a), ("task_fraction", b)):
            want = [0.0, 0.2 + 0.555290] if v is low else [0.8 - 0.555290, 1.0]
            np.testing.assert_allclose(cis[field], want, rtol=1e-5, err_msg=field)
        np.testing.assert_allclose(cis["time"], [0.0, 8 + 22.2116], rtol=1e-5)
    # Energy and collisions are bounded below by 0 only. 0, 0, 0, 0, 100: mean 20, sd
    # 44.721, half width 2.77645 * 44.721 / sqrt(5) = 55.529 -> [-35.5, 75.53], clipped to
    # [0, 75.53]; the same values as collisions give the same interval.
    per["energy_used"] = per["collisions"] = np.array([0.0, 0, 0, 0, 100])
    _, cis = ev.summarize_evaluation(per, batch)
    for field in ("energy", "collisions"):
        assert cis[field][0] == 0.0, field
        assert cis[field][1] == pytest.approx(20.0 + 55.529, rel=1e-4), field
