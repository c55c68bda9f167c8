"""Beam-search planner (apaa_jax.planning): exactness against exhaustive enumeration, replay
consistency, admissibility of the bound, and a run on the paper scenario."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from apaa_jax.env import EnvParams, make_scenario, paper_params, reset
from apaa_jax.planning import (
    PlanResult,
    beam_search,
    completion_bound,
    current_speed_bound,
    joint_action_table,
    replay_check,
    state_key,
)
from apaa_jax.play.rollout import replay

TOL = 1e-4


def _one_auv_params():
    """One AUV, two targets, one eddy, 4 steps: 17^4 = 83521 plans."""
    sc = make_scenario(
        auv_pos=[[5.0, 5.0]], auv_speed=[1.0], auv_power=[3.0], auv_energy=[20.0],
        target_pos=[[6.2, 5.3], [4.0, 3.6]], target_weight=[2.0, 3.0],
        target_emergency=[8.0, 9.0], eddy_center=[[5.0, 4.0]], eddy_strength=[0.6],
    )
    return dataclasses.replace(EnvParams(scenario=sc), max_steps=4)


def _two_auv_params():
    """Two AUVs (one heavy target needs both), 2 steps: 17^4 = 83521 plans."""
    sc = make_scenario(
        auv_pos=[[5.0, 5.0], [5.8, 5.0]], auv_speed=[1.0, 1.5], auv_power=[2.0, 2.0],
        auv_energy=[600.0, 600.0],
        target_pos=[[5.4, 6.0], [4.0, 5.2]], target_weight=[3.5, 1.5],
        target_emergency=[9.0, 7.5], eddy_center=[[7.0, 7.0]], eddy_strength=[0.5],
    )
    return dataclasses.replace(EnvParams(scenario=sc), max_steps=2)


@jax.jit
def _exhaustive_jit(params):
    n_steps, n_u = params.max_steps, params.num_auvs
    seqs = jnp.asarray(joint_action_table(n_steps * n_u).reshape(-1, n_steps, n_u))
    cmax = current_speed_bound(params)

    def one(actions):
        s0, final, traj = replay(params, actions)
        states = jax.tree.map(lambda a, b: jnp.concatenate([a[None], b]), s0, traj.state)
        bound = jax.vmap(completion_bound, in_axes=(0, None, None))(states, params, cmax)
        return final.metrics, states.metrics.tcr, states.metrics.task_reward, bound

    return jax.vmap(one)(seqs)


def _exhaustive(params):
    """Every action sequence replayed: final metrics, and (objective, bound) along the way."""
    final, tcr, task, bound = _exhaustive_jit(params)
    return {"final": jax.device_get(final), "tcr": np.asarray(tcr), "task": np.asarray(task),
            "bound": np.asarray(bound)}


@pytest.fixture(scope="module")
def one_auv():
    params = _one_auv_params()
    return params, _exhaustive(params)


@pytest.fixture(scope="module")
def two_auv():
    params = _two_auv_params()
    return params, _exhaustive(params)


def _optimum(ex, objective):
    return float(np.max(ex["final"].tcr if objective == "tcr" else ex["final"].task_reward))


def _assert_replays(params, res: PlanResult, objective):
    """The plan replays to the reported metrics and value, and is padded with stays."""
    n_steps, n_u = params.max_steps, params.num_auvs
    assert res.actions.shape == (n_steps, n_u) and res.actions.dtype == jnp.int32
    acts = np.asarray(res.actions)
    assert acts.min() >= 0 and acts.max() < 17
    m = replay_check(params, res)
    for field in ("tcr", "task_reward", "energy_used", "time"):
        np.testing.assert_allclose(float(getattr(m, field)), float(getattr(res.metrics, field)),
                                   rtol=1e-5, atol=TOL, err_msg=field)
    assert int(m.collisions) == int(res.metrics.collisions)
    assert int(m.salvaged) == int(res.metrics.salvaged)
    want = res.metrics.tcr if objective == "tcr" else res.metrics.task_reward
    assert float(res.value) == pytest.approx(float(want), abs=TOL)
    assert np.all(acts[int(round(float(m.time))):] == 0)


def test_joint_action_table():
    t = joint_action_table(2)
    assert t.shape == (289, 2) and t.dtype == np.int32
    assert np.all(t[0] == 0) and len({tuple(r) for r in t}) == 289
    assert t[18].tolist() == [1, 1]


def test_state_key_ignores_velocity_only():
    params = _two_auv_params()
    _, s = reset(None, params)
    k = np.asarray(state_key(s))
    assert k.shape == (2,) and k.dtype == np.uint32
    assert np.array_equal(np.asarray(state_key(s.replace(auv_vel=s.auv_vel + 1.0))), k)
    assert not np.array_equal(np.asarray(state_key(s.replace(auv_energy=s.auv_energy - 1.0))), k)
    moved = s.replace(auv_pos=s.auv_pos.at[1, 0].add(1e-3))
    assert not np.array_equal(np.asarray(state_key(moved)), k)


def test_state_key_rounds_to_its_quanta():
    """Positions to 1e-4, energies to 1e-3 by default: a change of two quanta is another
    state, a tenth of one is the same; coarser quanta merge what the default tells apart."""
    _, s = reset(None, _two_auv_params())
    k = np.asarray(state_key(s))

    def key(**fields):
        return np.asarray(state_key(s.replace(**fields)))

    assert not np.array_equal(key(auv_energy=s.auv_energy.at[0].add(2e-3)), k)
    assert np.array_equal(key(auv_energy=s.auv_energy.at[0].add(1e-4)), k)
    assert not np.array_equal(key(auv_pos=s.auv_pos.at[0, 1].add(2e-4)), k)
    assert np.array_equal(key(auv_pos=s.auv_pos.at[0, 1].add(1e-5)), k)
    coarse = s.replace(auv_energy=s.auv_energy.at[0].add(2e-3))
    assert np.array_equal(np.asarray(state_key(coarse, energy_quantum=1.0)),
                          np.asarray(state_key(s, energy_quantum=1.0)))


def _murmur3_fmix32(h: int) -> int:
    """murmur3's 32-bit finaliser as its reference C code writes it, on Python ints."""
    h ^= h >> 16
    h = (h * 0x85EBCA6B) & 0xFFFFFFFF
    h ^= h >> 13
    h = (h * 0xC2B2AE35) & 0xFFFFFFFF
    return h ^ (h >> 16)


def test_the_mixer_is_murmur3s_finaliser():
    from apaa_jax.planning.beam import _fmix

    words = [0, 1, 2, 0xDEADBEEF, 0xFFFFFFFF, 123456789, 1 << 31]
    got = np.asarray(_fmix(jnp.asarray(np.array(words, np.uint32))))
    assert got.dtype == np.uint32
    assert got.tolist() == [_murmur3_fmix32(w) for w in words]
    assert _murmur3_fmix32(0) == 0 and _murmur3_fmix32(1) != 1


def test_chunks_of_parents_by_hand():
    from apaa_jax.planning.beam import CHUNK_CANDIDATES, _chunk

    assert CHUNK_CANDIDATES == 32768
    # target = max(1, min(W, 32768 // n_act)); 32768 // 17 = 1927.
    assert _chunk(10, 17) == 10  # W itself divides W
    assert _chunk(3000, 17) == 1500  # the largest divisor <= 1927, at least half of it
    assert _chunk(2003, 17) == 1927  # 2003 is prime: divisor 1 is under half, so the target
    assert _chunk(7, 40000) == 1  # 32768 // 40000 = 0 -> at least one parent


def test_the_penalty_weight_reaches_the_tcr_search_only(monkeypatch):
    import apaa_jax.planning.beam as beam

    seen = []
    monkeypatch.setattr(beam, "_beam_search",
                        lambda params, weight, width, objective, horizon: seen.append(
                            (weight, width, objective, horizon)))
    params = _one_auv_params()
    beam.beam_search(params, 3)
    beam.beam_search(params, 3, "tcr", penalty_weight=0.25)
    beam.beam_search(params, 2, "task", horizon=2, penalty_weight=0.25)
    assert [(float(w), *rest) for w, *rest in seen] == [
        (1.0, 3, "tcr", 4), (0.25, 3, "tcr", 4), (0.0, 2, "task", 2)]
    assert all(w.dtype == jnp.float32 for w, *_ in seen)


@pytest.mark.parametrize("fixture", ["one_auv", "two_auv"])
def test_bound_is_admissible(fixture, request):
    """objective so far + bound >= final objective, on every plan at every step."""
    _, ex = request.getfixturevalue(fixture)
    for key, final in (("tcr", ex["final"].tcr), ("task", ex["final"].task_reward)):
        slack = ex[key] + ex["bound"] - np.asarray(final)[:, None]
        assert slack.min() >= -TOL, (key, slack.min())


@pytest.mark.parametrize("objective", ["tcr", "task"])
def test_wide_beam_is_exact_one_auv(one_auv, objective):
    params, ex = one_auv
    # At most 17^3 distinct states before the last step.
    res = beam_search(params, width=17**3, objective=objective)
    assert float(res.value) == pytest.approx(_optimum(ex, objective), abs=TOL)
    _assert_replays(params, res, objective)


def test_wide_beam_is_exact_two_auvs(two_auv):
    params, ex = two_auv
    for objective in ("tcr", "task"):
        res = beam_search(params, width=17**2, objective=objective)
        assert float(res.value) == pytest.approx(_optimum(ex, objective), abs=TOL)
        _assert_replays(params, res, objective)


def test_duplicates_are_pruned():
    """A dead AUV (no energy) makes its 17 actions one state, so after 2 steps there are 17^2
    distinct states: a beam of 289 holds them all only if duplicates are dropped (without
    the rule it keeps 17 copies of 17 states and misses the optimum of this scenario)."""
    sc = make_scenario(
        auv_pos=[[5.0, 5.0], [0.5, 9.5]], auv_speed=[1.0, 1.0], auv_power=[3.0, 1.0],
        auv_energy=[20.0, 0.0], target_pos=[[6.2, 5.3], [4.0, 3.6]], target_weight=[2.0, 3.0],
        target_emergency=[8.0, 9.0], eddy_center=[[5.0, 4.0]], eddy_strength=[0.6],
    )
    params = dataclasses.replace(EnvParams(scenario=sc), max_steps=3)
    live = joint_action_table(3)  # the dead AUV's actions change nothing: enumerate AUV 0's
    seqs = jnp.asarray(np.stack([live, np.zeros_like(live)], axis=-1))
    final = jax.jit(jax.vmap(lambda a: replay(params, a)[1].metrics))(seqs)
    res = beam_search(params, width=17**2, objective="tcr")
    assert float(res.value) == pytest.approx(float(np.max(final.tcr)), abs=TOL)
    assert np.all(np.asarray(res.actions)[:, 1] == 0)  # the first of equal children is kept
    _assert_replays(params, res, "tcr")


def test_narrow_beams_never_beat_the_optimum(one_auv):
    params, ex = one_auv
    best = _optimum(ex, "tcr")
    values = []
    for width in (1, 16):
        res = beam_search(params, width=width, objective="tcr")
        _assert_replays(params, res, "tcr")
        values.append(float(res.value))
    assert all(v <= best + TOL for v in values)
    # Not true of beam search in general; it holds on this scenario (1 -> 16 -> exact).
    assert values[0] <= values[1] + TOL


def test_horizon_pads_with_stays(one_auv):
    params, ex = one_auv
    res = beam_search(params, width=17, objective="task", horizon=2)
    assert np.all(np.asarray(res.actions)[2:] == 0)
    assert float(res.value) <= _optimum(ex, "task") + TOL
    _assert_replays(params, res, "task")


def test_bad_arguments():
    params = _one_auv_params()
    with pytest.raises(ValueError, match="objective"):
        beam_search(params, 4, objective="energy")
    with pytest.raises(ValueError, match="width"):
        beam_search(params, 0)
    with pytest.raises(ValueError, match="horizon"):
        beam_search(params, 4, horizon=5)


def test_paper_scenario_small_beam():
    params = paper_params()
    res = beam_search(params, width=4, objective="task")
    assert float(res.metrics.task_reward) > 0.0
    assert float(res.metrics.task_reward) <= 124.5 + TOL
    _assert_replays(params, res, "task")
    assert int(res.metrics.salvaged) >= 1
