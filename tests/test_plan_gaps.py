"""The optimality-gap yardstick (:mod:`apaa_jax.planning.gaps`) and the rollout improvement's
policy (:mod:`apaa_jax.planning.improve`), with the search replaced by a recorder where the
wiring is what is tested: the replayed plan is what is reported, the two objectives' plans,
their times added, the shares by hand. One AUV, two targets, 4 steps."""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import apaa_jax.planning as planning
from apaa_jax.analysis.terms import TERMS, as_floats, reward_terms
from apaa_jax.env.environment import reset, step
from apaa_jax.planning import gaps
from apaa_jax.planning.beam import PlanResult
from apaa_jax.planning.improve import improved_policy
from apaa_jax.play.rollout import replay
from apaa_jax.policies.macro import macro_to_motion
from tests.test_planner import _one_auv_params


@pytest.fixture(scope="module")
def params():
    return _one_auv_params()  # test_planner's exhaustively solved scenario


ACTIONS = jnp.array([[5], [5], [2], [0]], jnp.int32)


def _fake_search(calls, value=7.25):
    def search(params, width, objective):
        calls.append((width, objective))
        _, final, _ = replay(params, ACTIONS)
        return PlanResult(actions=ACTIONS, value=jnp.float32(value), metrics=final.metrics)
    return search


def test_best_plan_reports_the_replay_of_the_plan_and_its_search_time(params, monkeypatch,
                                                                      capsys):
    calls = []
    monkeypatch.setattr(planning, "beam_search", _fake_search(calls))
    clock = itertools.chain([100.0, 102.5], itertools.repeat(103.0))
    monkeypatch.setattr(gaps.time, "perf_counter", lambda: next(clock))
    # The clock stops after the search's result is ready (dispatch is asynchronous).
    waited = []
    ready = jax.block_until_ready
    monkeypatch.setattr(jax, "block_until_ready", lambda x: waited.append(x) or ready(x))
    plan = gaps.best_plan(params, 3, "task")
    assert len(waited) == 1 and isinstance(waited[0], PlanResult)
    np.testing.assert_array_equal(np.asarray(waited[0].actions), np.asarray(ACTIONS))
    assert calls == [(3, "task")]
    assert plan["objective"] == "task" and plan["width"] == 3
    assert plan["search_s"] == 2.5  # 102.5 - 100.0
    assert plan["planner_value"] == 7.25 and isinstance(plan["planner_value"], float)
    assert isinstance(plan["actions"], np.ndarray)
    np.testing.assert_array_equal(plan["actions"], np.asarray(ACTIONS))
    # What is reported is the replay of the plan's actions, metric by metric.
    s0, final, traj = replay(params, ACTIONS)
    want = {"tcr": float(final.metrics.tcr), "task_reward": float(final.metrics.task_reward),
            "salvaged": int(final.metrics.salvaged), "collisions": int(final.metrics.collisions)}
    for name, value in want.items():
        assert plan["metrics"][name] == pytest.approx(value, abs=1e-6), name
    r0, rf, rt = plan["replay"]
    assert int(r0.t) == int(s0.t) == 0 and int(rf.t) == int(final.t)
    np.testing.assert_array_equal(np.asarray(rt.actions), np.asarray(traj.actions))
    assert capsys.readouterr().err == ""  # no progress unless asked


def test_best_plan_shows_its_search_when_asked(params, monkeypatch, capsys):
    monkeypatch.setattr(planning, "beam_search", _fake_search([]))
    gaps.best_plan(params, 2, "tcr", progress=True)
    assert "beam search W=2 (tcr)" in capsys.readouterr().err


def test_the_yardstick_is_one_plan_per_objective_with_their_terms(params, monkeypatch):
    task_actions = jnp.array([[3], [0], [0], [0]], jnp.int32)
    calls = []

    def plan(p, width, objective, progress):
        assert p is params
        calls.append((width, objective, progress))
        actions = ACTIONS if objective == "tcr" else task_actions
        return {"metrics": {"tcr": 11.5 if objective == "tcr" else -2.0,
                            "task_reward": 1.0 if objective == "tcr" else 9.5},
                "search_s": 1.25 if objective == "tcr" else 2.0, "actions": actions}

    monkeypatch.setattr(gaps, "best_plan", plan)
    ys = gaps.yardstick(params, 5, progress=True)
    assert calls == [(5, "tcr", True), (5, "task", True)]
    # The TCR of the TCR plan, the task reward of the task plan, both searches' time.
    assert (ys["width"], ys["tcr"], ys["task_reward"], ys["search_s"]) == (5, 11.5, 9.5, 3.25)
    for objective, actions in (("tcr", ACTIONS), ("task_reward", task_actions)):
        want = as_floats(reward_terms(params, actions))
        assert sorted(ys["terms"][objective]) == sorted(TERMS)
        for t in TERMS:
            assert ys["terms"][objective][t] == pytest.approx(want[t], abs=1e-5), (objective, t)
    # The two plans differ, so their terms do: each objective got its own plan's split.
    assert ys["terms"]["tcr"] != ys["terms"]["task_reward"]
    gaps.yardstick(params, 2)
    assert calls[2:] == [(2, "tcr", False), (2, "task", False)]  # quiet by default


def test_gap_cells_by_hand():
    ref = {"tcr": 80.0, "task_reward": 40.0}
    tcr, task = gaps.gap_cells(60.0, 50.0, ref)
    assert tcr == {"share": 0.75, "note": None}  # 60 / 80
    assert task == {"share": 1.25, "note": "above the plan: the plan (40.0) is weaker than "
                                           "this method"}  # 50 / 40
    tcr, task = gaps.gap_cells(-8.0, 10.0, {"tcr": 0.0, "task_reward": 20.0})
    assert tcr == {"share": None, "note": "no share: the plan's value (0.0) is not positive"}
    assert task == {"share": 0.5, "note": None}


def test_the_improved_policy_plays_the_improved_choice_as_motion(params, monkeypatch):
    import apaa_jax.planning.improve as improve

    seen = []

    def choice(state, p, candidates, base):
        assert p is params and int(state.t) == 0
        seen.append((candidates, base))
        return jnp.array([2], jnp.int32)  # the second target

    monkeypatch.setattr(improve, "improve_choice", choice)

    def base(key, state, p):
        return jnp.zeros(1, jnp.int32)

    def candidates(state, p):
        assert p is params and int(state.t) == 0
        return jnp.array([[0, 1, 2]], jnp.int32)

    policy = improved_policy(candidates, base)
    _, s0 = reset(None, params)
    moved = policy(jax.random.PRNGKey(3), s0, params)
    np.testing.assert_array_equal(np.asarray(moved),
                                  np.asarray(macro_to_motion(s0, params, jnp.array([2]))))
    (cands, b), = seen
    np.testing.assert_array_equal(np.asarray(cands), [[0, 1, 2]])
    assert b is base
    # The motion heads for the chosen target: one step of it is a step toward target 2.
    _, s1, _, _, _ = step(None, s0, moved, params)
    target = np.asarray(params.scenario.target_pos[1])
    before = np.linalg.norm(np.asarray(s0.auv_pos[0]) - target)
    assert np.linalg.norm(np.asarray(s1.auv_pos[0]) - target) < before


def test_play_out_hands_the_policy_the_fixed_key(params):
    """The model ignores keys, so play_out passes PRNGKey(0) at every step: a policy that
    draws from its key plays the same actions as a loop that hands it that key."""
    from apaa_jax.planning.improve import play_out

    def drawn(key, state, p):
        return jax.random.randint(key, (1,), 0, 17).astype(jnp.int32) * (state.t < 3)

    _, s = reset(None, params)
    final = jax.jit(lambda s: play_out(s, params, drawn))(s)
    while not bool(s.done):
        _, s, _, _, _ = step(None, s, drawn(jax.random.PRNGKey(0), s, params), params)
    assert int(final.t) == int(s.t)
    np.testing.assert_allclose(np.asarray(final.auv_pos), np.asarray(s.auv_pos), rtol=1e-5)


def test_the_improved_choice_is_the_sequential_argmax_by_hand():
    """AUV 0 first, then AUV 1 given AUV 0's improved choice, each keeping the first of its
    best trials; written as a loop over the AUVs and candidates. Candidates are integer-valued
    floats here: they are choices all the same."""
    from apaa_jax.planning.improve import improve_choice, trial_value
    from apaa_jax.play.evaluation import evaluation_scenarios
    from apaa_jax.policies import coalition_policy
    from apaa_jax.training.generalist import size_template

    scenarios = evaluation_scenarios(size_template(2, 3), 4, 17)
    candidates = jnp.array([[0, 1, 2, 3], [3, 2, 1, 0]], jnp.float32)

    def both(p):
        _, s0 = reset(None, p)
        chosen = improve_choice(s0, p, candidates, coalition_policy)
        grid = jnp.array([[a, b] for a in range(4) for b in range(4)], jnp.int32)
        values = jax.vmap(lambda m: trial_value(s0, p, m, coalition_policy))(grid)
        return chosen, values.reshape(4, 4)

    chosen, values = jax.jit(jax.vmap(both))(scenarios)
    assert chosen.dtype == jnp.int32
    moved_first = 0
    for i in range(4):
        v = np.asarray(values[i])  # v[a, b]: AUV 0 plays a, AUV 1 plays b
        a = int(np.argmax(v[[0, 1, 2, 3], 3]))  # AUV 1 at its first candidate, 3
        b = [3, 2, 1, 0][int(np.argmax(v[a, [3, 2, 1, 0]]))]
        assert np.asarray(chosen[i]).tolist() == [a, b], (i, v)
        moved_first += a != 0
    assert moved_first > 0, "no scenario where AUV 0's improvement matters"
