"""Classical allocators: current-compensated steering, optimal assignment, greedy coalitions.

The hand-made cases put the AUVs where the right choice is known; every expected number is
worked out in the test from the model's formulas (docs/model.md) (Eqs. 5, 6, 10 and the vortex of section 2).
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apaa_jax.env import (
    EnvParams,
    RandomScenarioConfig,
    make_scenario,
    paper_params,
    reset,
    step,
)
from apaa_jax.env import random_params as _random_params
from apaa_jax.play.rollout import rollout
from apaa_jax.policies.assign import assign_plan, assign_policy, assign_targets, solve_assignment
from apaa_jax.policies.baselines import greedy_policy, heading_policy
from apaa_jax.policies.coalition import coalition_plan, coalition_policy
from apaa_jax.policies.steering import eta, next_target_pos, steer
from tests.trees import CROSS_PROGRAM_ATOL, CROSS_PROGRAM_RTOL

pytestmark = pytest.mark.xdist_group("allocators")  # one worker builds the module's shared fixtures

KEY = jax.random.PRNGKey(0)
CORE = 1.0 - math.exp(-1.0)  # vortex factor (1 - exp(-r2/delta^2)) at r = delta = 1
STAY, N, NE, E, SE, S, SW, W, NW = range(9)
SLOW = 8  # slow version of direction a is a + SLOW
S2 = math.sqrt(0.5)

POLICIES = {"assign": assign_policy, "coalition": coalition_policy}
ALL_POLICIES = {"greedy": greedy_policy, **POLICIES}
ASSIGN_TARGETS = jax.jit(assign_targets)
SOLVE = jax.jit(solve_assignment)
RESET = jax.jit(reset)
STEP = jax.jit(step)


def params_for(auv_pos, target_pos, *, speed=1.0, power=1.0, energy=600.0, weight=2.0,
               emergency=8.0, eddy_center=((50.0, 50.0),), eddy_strength=(0.0,)):
    """EnvParams with per-AUV / per-target scalars broadcast; by default one zero eddy."""
    n_u, n_m = len(auv_pos), len(target_pos)

    def per(v, n):
        return np.broadcast_to(np.asarray(v, np.float32), (n,)).copy()

    sc = make_scenario(
        auv_pos=auv_pos, auv_speed=per(speed, n_u), auv_power=per(power, n_u),
        auv_energy=per(energy, n_u), target_pos=target_pos,
        target_weight=per(weight, n_m), target_emergency=per(emergency, n_m),
        eddy_center=eddy_center, eddy_strength=eddy_strength,
    )
    return dataclasses.replace(EnvParams(scenario=sc))


def state_of(params):
    return RESET(KEY, params)[1]


def env_progress(params, goal, action):
    """How much one env step with ``action`` brings the (single) AUV closer to ``goal``."""
    s = state_of(params)
    s1 = STEP(KEY, s, jnp.asarray([action], jnp.int32), params)[1]
    return (math.dist(np.asarray(s.auv_pos[0]), goal)
            - math.dist(np.asarray(s1.auv_pos[0]), goal))


# --------------------------------------------------------------------------- steering (c)

STEER = jax.jit(steer, static_argnames=("stay_fraction",))


def test_stay_when_current_pushes_toward_goal():
    # Eddy G = 2 at (5, 4): at the AUV (5, 5) dx = 0, dy = 1, r2 = 1, so
    # s = 2 (1 - e^-1) and the current is (s dy, -s dx) = (1.264, 0): due east.
    p = params_for([[5.0, 5.0]], [[1.0, 9.0]], eddy_center=[[5.0, 4.0]], eddy_strength=[2.0])
    c = 2.0 * CORE
    goal = (9.0, 5.0)
    # Drift alone brings it 1.264 of 4 m closer, full speed east 1 + 1.264 = 2.264, the
    # best of the 17 actions; 1.264 >= 0.5 * 2.264 = 1.132: drift is good enough.
    assert env_progress(p, goal, STAY) == pytest.approx(c, abs=1e-5)
    assert env_progress(p, goal, E) == pytest.approx(1.0 + c, abs=1e-5)
    s = state_of(p)
    goal_arr = jnp.asarray([goal], jnp.float32)
    assert int(STEER(s, p, goal_arr)[0]) == STAY
    # Asking for 90% of the best progress (2.038 > 1.264) makes it propel east instead.
    assert int(STEER(s, p, goal_arr, stay_fraction=0.9)[0]) == E


def test_cross_current_is_compensated():
    # Eddy G = 1.5 at (6, 5): at (5, 5) dx = -1, dy = 0, so the current is (0, 1.5 (1-e^-1))
    # = (0, 0.948): due north, across the way to the goal 1.5 m east.
    p = params_for([[5.0, 5.0]], [[1.0, 9.0]], eddy_center=[[6.0, 5.0]], eddy_strength=[1.5])
    c = 1.5 * CORE
    goal = (6.5, 5.0)
    # Heading straight at the goal (E) lands at (6, 5.948), 1.072 m off; SE, (0.707, -0.707)
    # + (0, 0.948) = (0.707, 0.241) over ground, lands at (5.707, 5.241), 0.829 m off.
    assert env_progress(p, goal, E) == pytest.approx(1.5 - math.hypot(0.5, c), abs=1e-5)
    assert env_progress(p, goal, SE) == pytest.approx(1.5 - math.hypot(1.5 - S2, c - S2),
                                                      abs=1e-5)
    s = state_of(p)
    assert int(STEER(s, p, jnp.asarray([goal], jnp.float32))[0]) == SE


def test_arrival_takes_cheapest_action_in_range():
    p = params_for([[5.0, 5.0]], [[1.0, 9.0]])
    s = state_of(p)
    # Goal 0.9 m east: fast E lands 0.1 m off, slow E 0.2 m off; both within 0.8 R_c = 0.4,
    # and slow costs 0.343 of fast (Eq. 5), so slow E.
    assert int(STEER(s, p, jnp.asarray([[5.9, 5.0]]))[0]) == E + SLOW
    # Goal 0.3 m away: drifting (no current) already leaves it in range; stay costs nothing.
    assert int(STEER(s, p, jnp.asarray([[5.3, 5.0]]))[0]) == STAY
    # Without a goal the AUV stays.
    assert int(STEER(s, p, jnp.asarray([[9.0, 5.0]]), has_goal=jnp.asarray([False]))[0]) == STAY


def test_avoids_collision_with_auv_that_decided_first():
    # Two AUVs 0.05 m apart both heading north to (5, 9): both full-speed N would land 0.05 m
    # apart (< tau = 0.1, Eq. 16). AUV 0 decides first and goes N to (5, 4); for AUV 1, N is
    # forbidden, and slow N, landing at (5.05, 3.7), 0.304 m from AUV 0, makes the most
    # progress left: 6.0002 - 5.3002 = 0.7 against NE 0.653 and NW 0.666.
    p = params_for([[5.0, 3.0], [5.05, 3.0]], [[5.0, 9.0]])
    s = state_of(p)
    goal = jnp.asarray([[5.0, 9.0], [5.0, 9.0]])
    assert np.asarray(STEER(s, p, goal)).tolist() == [N, N + SLOW]
    assert np.asarray(jax.jit(steer, static_argnames="avoid_radius")(
        s, p, goal, avoid_radius=0.0)).tolist() == [N, N]


def test_unaffordable_full_speed_is_not_chosen():
    # vmax 3: a full-speed step costs 3.425 * 27 = 92.5 J, a slow one 3.425 * 2.1^3 = 31.7 J.
    p = params_for([[1.0, 5.0]], [[9.0, 9.0]], speed=3.0, energy=50.0)
    # 31.7 < 50 < 92.5: the full-speed step is refused (the AUV stays put), the slow one is not.
    assert env_progress(p, (9.0, 5.0), E) == pytest.approx(0.0, abs=1e-6)
    assert env_progress(p, (9.0, 5.0), E + SLOW) == pytest.approx(2.1, abs=1e-5)
    s = state_of(p)
    assert int(STEER(s, p, jnp.asarray([[9.0, 5.0]]))[0]) == E + SLOW
    s = s.replace(auv_energy=jnp.asarray([10.0]))  # not even a slow step: nothing beats drift
    assert int(STEER(s, p, jnp.asarray([[9.0, 5.0]]))[0]) == STAY


def test_eta_adds_current_along_the_line():
    p = params_for([[5.0, 5.0]], [[9.0, 5.0], [1.0, 5.0], [5.0, 8.0]],
                   eddy_center=[[5.0, 4.0]], eddy_strength=[2.0])
    c = 2.0 * CORE  # due east at the AUV (see test_stay_when_current_pushes_toward_goal)
    t = np.asarray(jax.jit(eta)(state_of(p), p))
    assert t.shape == (1, 3)
    assert t[0, 0] == pytest.approx(4.0 / (1.0 + c), rel=1e-5)  # tail current
    assert t[0, 1] == pytest.approx(4.0 / 0.1, rel=1e-5)  # head current beats vmax: floor
    assert t[0, 2] == pytest.approx(3.0 / 1.0, rel=1e-5)  # across: no help, no harm


# -------------------------------------------------------------------------- assignment (a)


def brute_force(cost, is_open):
    """Least total cost over the matchings of maximum cardinality, by enumeration."""
    n_u = cost.shape[0]
    cols = [j for j in range(cost.shape[1]) if is_open[j]]
    k = min(n_u, len(cols))
    best = math.inf
    for perm in itertools.permutations(cols + [None] * n_u, n_u):
        if sum(j is not None for j in perm) != k:
            continue
        best = min(best, sum(float(cost[i, j]) for i, j in enumerate(perm) if j is not None))
    return best, k


def test_heading_policy_heads_for_the_nearest_open_target_by_distance():
    # AUV at (9, 5): target 1 at (9, 8) is 3 m north, target 0 at (1, 5) 8 m west. Nearest
    # is the distance |target - auv| (a sum of positions, say, would pick target 0).
    from apaa_jax.policies.baselines import nearest_open_target

    p = params_for([[9.0, 5.0]], [[1.0, 5.0], [9.0, 8.0]])
    s = state_of(p)
    assert np.asarray(jax.jit(nearest_open_target)(s)).tolist() == [1]
    assert np.asarray(jax.jit(heading_policy)(KEY, s, p)).tolist() == [N]


def test_assign_beats_nearest_target_greedy():
    # A = (5, 5), B = (5, 9). AUV 0 at (5, 3): 2 to A, 6 to B. AUV 1 at (6, 6): 1.414 to A,
    # 3.162 to B. Both are nearest to A; the optimum sends AUV 1 to B: 2 + 3.162 = 5.16 < 7.41.
    p = params_for([[5.0, 3.0], [6.0, 6.0]], [[5.0, 5.0], [5.0, 9.0]])
    s = state_of(p)
    assert np.asarray(jax.jit(assign_plan)(s, p)).tolist() == [0, 1]
    # Greedy sends AUV 1 south-west to A; assign sends it north: from (6, 6) N lands 2.236 m
    # from B, NW 2.312 m, so N is the best one-step decrease.
    assert np.asarray(jax.jit(heading_policy)(KEY, s, p)).tolist() == [N, SW]
    assert np.asarray(jax.jit(greedy_policy)(KEY, s, p)).tolist()[0] == N
    assert np.asarray(jax.jit(assign_policy)(KEY, s, p)).tolist() == [N, N]
    # The same with the targets listed the other way round: AUV 1's assignment is target 0
    # (B) although its nearest is target 1 (A), and it keeps it.
    p = params_for([[5.0, 3.0], [6.0, 6.0]], [[5.0, 9.0], [5.0, 5.0]])
    assert np.asarray(jax.jit(assign_plan)(state_of(p), p)).tolist() == [1, 0]
    # Both are nearest to A, now target 1 (not the first open one): heading as before.
    assert np.asarray(jax.jit(heading_policy)(KEY, state_of(p), p)).tolist() == [N, SW]
    # The steering goes to the assigned target itself: target 0 east (target 1, west, closed).
    p = params_for([[5.0, 5.0]], [[9.0, 5.0], [1.0, 5.0]])
    s = state_of(p).replace(completed=jnp.asarray([False, True]))
    assert np.asarray(jax.jit(assign_policy)(KEY, s, p)).tolist()[0] in (E, E + SLOW)


def test_assign_leftovers_help_and_no_target_stays():
    # Three AUVs, one open target: one is assigned, the other two head to it as helpers.
    p = params_for([[1.0, 1.0], [9.0, 1.0], [5.0, 9.0]], [[5.0, 5.0], [2.0, 8.0]])
    s = state_of(p).replace(completed=jnp.asarray([False, True]))
    assert np.asarray(jax.jit(assign_plan)(s, p)).tolist() == [0, 0, 0]
    s = s.replace(completed=jnp.asarray([True, True]))
    assert np.asarray(jax.jit(assign_plan)(s, p)).tolist() == [-1, -1, -1]  # none open
    for pol in ALL_POLICIES.values():
        assert np.asarray(jax.jit(pol)(KEY, s, p)).tolist() == [STAY] * 3


@settings(max_examples=20, deadline=None)
@given(
    n_u=st.integers(2, 4),
    n_m=st.sampled_from([2, 5]),
    data=st.data(),
)
def test_assign_targets_matches_brute_force(n_u, n_m, data):
    # Costs on a 0.5 grid so ties happen; the totals, not the matchings, must agree.
    cost = np.asarray(
        data.draw(st.lists(st.integers(0, 40), min_size=n_u * n_m, max_size=n_u * n_m)),
        np.float32,
    ).reshape(n_u, n_m) / 2.0
    is_open = np.asarray(data.draw(st.lists(st.booleans(), min_size=n_m, max_size=n_m)))
    got = np.asarray(ASSIGN_TARGETS(jnp.asarray(cost), jnp.asarray(is_open)))
    best, k = brute_force(cost, is_open)
    chosen = got[got >= 0]
    assert len(chosen) == k and len(set(chosen.tolist())) == k
    assert all(is_open[j] for j in chosen)
    assert sum(float(cost[i, j]) for i, j in enumerate(got) if j >= 0) == pytest.approx(best)


@pytest.mark.parametrize("n", [8, 12])
def test_solver_exact_at_full_size(n):
    scipy_opt = pytest.importorskip("scipy.optimize")
    rng = np.random.default_rng(n)
    for _ in range(20):
        cost = rng.uniform(0.0, 30.0, (n, n)).astype(np.float32)
        col = np.asarray(SOLVE(jnp.asarray(cost)))
        assert sorted(col.tolist()) == list(range(n))
        r, c = scipy_opt.linear_sum_assignment(cost)
        assert cost[np.arange(n), col].sum() == pytest.approx(cost[r, c].sum(), abs=1e-3)


# --------------------------------------------------------------------------- coalition (b)


def test_heavy_target_gets_both_auvs():
    # Weight 3.5 needs both powers (2 + 2 >= 3.5, Eq. 10); the light target (weight 1,
    # emergency 1) ranks far lower, and with no AUV left over it is skipped.
    p = params_for([[2.0, 5.0], [8.0, 5.0]], [[5.0, 5.0], [5.0, 9.0]], power=2.0,
                   weight=[3.5, 1.0], emergency=[10.0, 1.0])
    s = state_of(p)
    assert np.asarray(jax.jit(coalition_plan)(s, p)).tolist() == [0, 0]
    # One-to-one assignment splits them, so neither can lift the heavy target alone.
    assert sorted(np.asarray(jax.jit(assign_plan)(s, p)).tolist()) == [0, 1]
    _, final, traj = jax.jit(lambda k: rollout(k, p, coalition_policy, num_steps=8))(KEY)
    assert bool(final.completed[0])
    # Both had to be in range together: 3 m each at 1 m/s, in range after 3 steps.
    assert int(np.argmax(np.asarray(traj.state.completed[:, 0]))) + 1 <= 4


def test_uncoverable_target_skipped_and_leftovers():
    # Target 0 weighs 5 > 1 + 1 + 1: skipped. Target 1 (weight 1) needs one AUV: the fastest
    # to it, AUV 0. AUVs 1 and 2 are left over: "coalition" sends them to target 1, "nearest"
    # to their nearest open target (target 0 for AUV 2).
    p = params_for([[4.0, 2.0], [8.0, 2.0], [5.0, 8.0]], [[5.0, 9.0], [5.0, 2.0]], power=1.0,
                   weight=[5.0, 1.0])
    s = state_of(p)
    assert np.asarray(jax.jit(coalition_plan)(s, p)).tolist() == [1, 1, 1]
    near = jax.jit(functools.partial(coalition_plan, leftover="nearest"))
    assert np.asarray(near(s, p)).tolist() == [1, 1, 0]
    with pytest.raises(ValueError, match="leftover"):
        coalition_plan(s, p, leftover="bogus")


# ------------------------------------------------------------------------- jit + vmap (d)


@functools.partial(jax.jit, static_argnums=(0,))
def random_batch(cfg, keys):
    """Random scenarios (one per key) and states of them with random completions, weights
    and energies (energy refusal included), batched along axis 0."""
    pb = jax.vmap(lambda k: _random_params(k, cfg))(keys)
    _, s = jax.vmap(reset)(keys, pb)
    k1, k2, k3 = jax.random.split(keys[0], 3)
    shape_m, shape_u = s.target_weight.shape, s.auv_energy.shape
    sb = s.replace(
        completed=jax.random.bernoulli(k1, 0.3, shape_m),
        target_weight=s.target_weight * jax.random.uniform(k2, shape_m, minval=0.2, maxval=1),
        auv_energy=jax.random.uniform(k3, shape_u, minval=0.0, maxval=600.0),
    )
    return pb, sb


@pytest.mark.parametrize("n_u,n_m", [(2, 3), (8, 12)])
def test_jit_vmap_equals_loop(n_u, n_m):
    n = 4
    keys = jax.random.split(jax.random.PRNGKey(n_u * 100 + n_m), n)
    pb, sb = random_batch(RandomScenarioConfig(num_auvs=n_u, num_targets=n_m), keys)
    # Slice on the host: an eager x[i] per leaf would compile a gather per leaf shape.
    host_p, host_s = jax.device_get((pb, sb))
    item = lambda tree, i: jax.tree.map(lambda x: x[i], tree)  # noqa: E731
    for name, pol in POLICIES.items():
        batched = np.asarray(jax.jit(jax.vmap(pol, in_axes=(None, 0, 0)))(KEY, sb, pb))
        single = jax.jit(pol)
        loop = np.stack(
            [np.asarray(single(KEY, item(host_s, i), item(host_p, i))) for i in range(n)]
        )
        assert batched.shape == (n, n_u) and batched.dtype == np.int32, name
        assert ((batched >= 0) & (batched <= 16)).all(), name
        # Actions are int32: exact, though vmap and the loop are different programs.
        np.testing.assert_array_equal(batched, loop, err_msg=name)
        if n_u != 2:
            continue
        # vmap over states alone, one scenario (one size is enough for this batching rule).
        p0 = item(host_p, 0)
        over_states = jax.jit(jax.vmap(pol, in_axes=(None, 0, None)))(KEY, sb, p0)
        expect = np.stack([np.asarray(single(KEY, item(host_s, i), p0)) for i in range(n)])
        np.testing.assert_array_equal(np.asarray(over_states), expect, err_msg=name)


# ---------------------------------------------------------------------------- rollouts (e)


@pytest.fixture(scope="module")
def paper_and_random_metrics():
    """Episode metrics of every policy on the paper scenario (row 0) and on 11 random
    scenarios of the same size (Sec. 6.1: 3 AUVs, 5 targets), one vmapped rollout each."""
    keys = jax.random.split(jax.random.PRNGKey(3), 11)
    plist = [paper_params()] + [_random_params(k) for k in keys]
    pb = jax.tree.map(lambda *x: jnp.stack(x), *plist)

    def metrics(pol):
        one = lambda p: rollout(KEY, p, pol)[1].metrics  # noqa: E731
        return jax.device_get(jax.jit(jax.vmap(one))(pb))

    return {name: metrics(pol) for name, pol in {**ALL_POLICIES, "heading": heading_policy}.items()}


def test_paper_rollouts_salvage_at_least_greedy(paper_and_random_metrics):
    m = {name: jax.tree.map(lambda x: x[0], v) for name, v in paper_and_random_metrics.items()}
    for name in POLICIES:
        assert int(m[name].salvaged) >= int(m["greedy"].salvaged), name
        assert int(m[name].salvaged) > 0 and float(m[name].task_reward) > 0.0, name
        assert np.isfinite(float(m[name].tcr)), name


def test_random_batch_compensated_allocators_beat_heading(paper_and_random_metrics):
    # The uncompensated heading sends lone AUVs to targets they cannot lift, fights the
    # current and burns the fast AUVs' energy; every current-compensated allocator does better.
    m = {name: v for name, v in paper_and_random_metrics.items()}
    heading = m["heading"]
    for name in ("greedy", *POLICIES):
        assert m[name].salvaged[1:].mean() >= heading.salvaged[1:].mean(), name
        assert m[name].task_reward[1:].mean() >= heading.task_reward[1:].mean(), name
        assert m[name].energy_used[1:].mean() < heading.energy_used[1:].mean(), name


@pytest.mark.parametrize("name", list(POLICIES))
def test_largest_random_scenario(name):
    p = _random_params(jax.random.PRNGKey(11), RandomScenarioConfig(num_auvs=8, num_targets=12))
    m = jax.jit(lambda p: rollout(KEY, p, POLICIES[name])[1].metrics)(p)
    assert int(m.salvaged) > 0
    assert np.isfinite(float(m.tcr)) and np.isfinite(float(m.energy_used))


def test_next_target_pos_follows_eq_11():
    # Open target drifts with the current at it (and is clipped); a completed one is frozen.
    p = params_for([[1.0, 1.0]], [[5.0, 5.0], [5.0, 3.0]], eddy_center=[[5.0, 4.0]],
                   eddy_strength=[2.0])
    s = state_of(p).replace(completed=jnp.asarray([False, True]))
    got = np.asarray(jax.jit(next_target_pos)(s, p))
    np.testing.assert_allclose(got[0], [5.0 + 2.0 * CORE, 5.0], rtol=1e-5)
    np.testing.assert_allclose(got[1], [5.0, 3.0])


def test_replay_reproduces_allocator_rollouts():
    """`replay` of the actions an allocator chose gives its rollout: the same trajectory and
    TCR. `rollout` and `replay` are two programs (one also runs the policy), which XLA fuses
    and contracts each on its own, so the floats agree to the cross-program tolerance
    (tests/trees.py), not bit for bit; the salvages (booleans) agree exactly."""
    from apaa_jax.play.rollout import replay

    p = paper_params()
    run = jax.jit(lambda k, p, pol: rollout(k, p, pol), static_argnums=2)
    rep = jax.jit(replay)
    for name, pol in ALL_POLICIES.items():
        _, fin, traj = run(KEY, p, pol)
        _, fin2, traj2 = rep(p, traj.actions)
        np.testing.assert_allclose(np.asarray(traj.state.auv_pos), np.asarray(traj2.state.auv_pos),
                                   rtol=CROSS_PROGRAM_RTOL, atol=CROSS_PROGRAM_ATOL, err_msg=name)
        np.testing.assert_array_equal(np.asarray(traj.state.completed),
                                      np.asarray(traj2.state.completed), err_msg=name)
        np.testing.assert_allclose(float(fin.metrics.tcr), float(fin2.metrics.tcr),
                                   rtol=CROSS_PROGRAM_RTOL, atol=CROSS_PROGRAM_ATOL, err_msg=name)


# --------------------------------------------------------------------------- the floor


def test_random_policy_draws_every_action_uniformly_from_its_key():
    """One int32 action in ``0..16`` per AUV, uniform (chi-square over 17 bins), a function
    of the key alone."""
    from scipy import stats

    from apaa_jax.policies.baselines import random_policy

    params = params_for([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]], [[9.0, 9.0]])
    s = state_of(params)
    draw = jax.jit(jax.vmap(lambda k: random_policy(k, s, params)))
    acts = np.asarray(draw(jax.random.split(jax.random.PRNGKey(3), 4000)))
    assert acts.shape == (4000, 3) and acts.dtype == np.int32
    counts = np.bincount(acts.ravel(), minlength=17)
    assert counts.size == 17 and counts.min() > 0
    assert stats.chisquare(counts).pvalue > 1e-4
    again = np.asarray(draw(jax.random.split(jax.random.PRNGKey(3), 4000)))
    np.testing.assert_array_equal(acts, again)
    assert not np.array_equal(acts[0], acts[1]) or not np.array_equal(acts[1], acts[2])



def test_allocators_read_a_moving_field_at_the_episode_time():
    """On drifting eddies every allocator evaluates the field at the episode time (leaving
    the time out of a time-varying field is an error), and ``assign_plan`` without a current
    plans with the one at the AUVs then."""
    from apaa_jax.env.current import MovingEddies, current_at, episode_time

    p = params_for([[4.0, 5.0], [6.0, 2.0]], [[5.0, 8.0], [8.0, 5.0]],
                   eddy_center=((5.0, 5.0),), eddy_strength=(1.5,))
    p = dataclasses.replace(p, current_model="moving_eddies",
                            current=MovingEddies(velocity=jnp.asarray([[0.2, -0.1]])))
    s = state_of(p).replace(t=jnp.int32(7))
    cur = current_at(s.auv_pos, p, episode_time(s, p))
    np.testing.assert_array_equal(jax.jit(assign_plan)(s, p), jax.jit(assign_plan)(s, p, cur))
    for name, pol in ALL_POLICIES.items():
        acts = np.asarray(jax.jit(pol)(KEY, s, p))
        assert acts.shape == (2,) and ((0 <= acts) & (acts <= 16)).all(), name
