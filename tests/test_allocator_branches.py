"""Allocator branches with several coverable targets and more AUVs than targets.

No current anywhere (one eddy of strength 0), so the time-to-reach of AUV ``i`` to target
``j`` is ``dist / vmax`` (``eta``) and every expected plan below is worked out by hand from
the rules in ``apaa_jax/policies/coalition.py`` and ``assign.py``: a coalition's score is
``emerg_j / max(T_j, dt)`` with ``T_j`` its slowest member's arrival, ties to the lower
target index; a leftover AUV goes to the (allocated, for the coalition rule) target it
reaches first.
"""

from __future__ import annotations

import functools

import jax
import numpy as np
import pytest

from apaa_jax.env import EnvParams, make_scenario, reset
from apaa_jax.env.actions import NUM_ACTIONS, action_directions, action_speed_fractions
from apaa_jax.env.current import current_at, episode_time
from apaa_jax.policies.assign import assign_plan
from apaa_jax.policies.coalition import coalition_plan
from apaa_jax.policies.macro import macro_from_targets
from apaa_jax.policies.steering import affordable_speed, next_target_pos, steer

KEY = jax.random.PRNGKey(0)
RESET = jax.jit(reset)
ASSIGN = jax.jit(assign_plan)
COALITION = {m: jax.jit(functools.partial(coalition_plan, leftover=m))
             for m in ("coalition", "nearest")}


def params_for(auv_pos, target_pos, *, power=1.0, weight=1.0, emergency=8.0, speed=1.0):
    n_u, n_m = len(auv_pos), len(target_pos)

    def per(v, n):
        return np.broadcast_to(np.asarray(v, np.float32), (n,)).copy()

    sc = make_scenario(auv_pos=auv_pos, auv_speed=per(speed, n_u), auv_power=per(power, n_u),
                       auv_energy=per(600.0, n_u), target_pos=target_pos,
                       target_weight=per(weight, n_m), target_emergency=per(emergency, n_m),
                       eddy_center=[[50.0, 50.0]], eddy_strength=[0.0])
    return EnvParams(scenario=sc)


def plan(fn, params):
    return np.asarray(fn(RESET(KEY, params)[1], params)).tolist()


# ------------------------------------------------------------------ coalition scoring


# AUV 0 at (5, 5), AUV 1 at (2, 5), AUV 2 at (9, 5), powers 1. Target A at (3, 5) weighs 2
# (two AUVs needed), target B at (6, 5) weighs 1.
#   A: fastest free AUVs 1 (t = 1), 0 (t = 2): coalition {1, 0}, arrival T_A = 2.
#   B: AUV 0 (t = 1) alone covers it: T_B = 1.
# e = (5, 4): score A = 5 / 2 = 2.5 < score B = 4 / 1 = 4, so B goes first and takes AUV 0;
#   then A's coalition is {1, 2} (t = 1, 6): plan (B, A, A) = [1, 0, 0]. Ranking by emergency
#   alone, or by emerg * T, would give A first.
# e = (9, 4): score A = 4.5 > 4: A takes {1, 0}, then B gets AUV 2 (t = 3): [0, 0, 1].
SCORE_AUVS = [[5.0, 5.0], [2.0, 5.0], [9.0, 5.0]]
SCORE_TARGETS = [[3.0, 5.0], [6.0, 5.0]]


@pytest.mark.parametrize(("emergency", "expect"), [((5.0, 4.0), [1, 0, 0]),
                                                   ((9.0, 4.0), [0, 0, 1])])
@pytest.mark.parametrize("leftover", ["coalition", "nearest"])
def test_coalition_score_is_emergency_per_arrival_time(emergency, expect, leftover):
    p = params_for(SCORE_AUVS, SCORE_TARGETS, weight=[2.0, 1.0], emergency=emergency)
    assert plan(COALITION[leftover], p) == expect


def test_coalition_score_uses_the_current_emergency():
    # The case above with w0 = (2, 2) and B's weight decayed to 1 (one AUV lifts it, T_B = 1
    # as before): emerg_B = e0_B * 1 / 2. A scores 9 / 2 = 4.5.
    # e0_B = 8: emerg_B = 4 < 4.5, A first: [0, 0, 1] (e0_B itself, 8, would put B first).
    # e0_B = 10: emerg_B = 5 > 4.5, B first: [1, 0, 0].
    for e_b, expect in ((8.0, [0, 0, 1]), (10.0, [1, 0, 0])):
        p = params_for(SCORE_AUVS, SCORE_TARGETS, weight=[2.0, 2.0], emergency=[9.0, e_b])
        s = RESET(KEY, p)[1]
        s = s.replace(target_weight=s.target_weight.at[1].set(1.0))
        assert np.asarray(COALITION["coalition"](s, p)).tolist() == expect, e_b


def test_coalition_arrival_floor_is_one_step():
    # One AUV at (5, 5); A at (5.3, 5) (t = 0.3), e = 3; B at (4.2, 5) (t = 0.8), e = 5.
    # Without the floor A scores 3 / 0.3 = 10 > 5 / 0.8 = 6.25; with max(T, dt = 1) both
    # count as one step and B's larger emergency wins (5 > 3).
    p = params_for([[5.0, 5.0]], [[5.3, 5.0], [4.2, 5.0]], emergency=[3.0, 5.0])
    assert plan(COALITION["coalition"], p) == [1]
    # Past the floor time counts again: B at (1.5, 5) (t = 3.5) scores 5 / 3.5 = 1.43 < 3.
    p = params_for([[5.0, 5.0]], [[5.3, 5.0], [1.5, 5.0]], emergency=[3.0, 5.0])
    assert plan(COALITION["coalition"], p) == [0]


def test_coalition_equal_scores_go_to_the_lower_target():
    # Mirror image: AUV 0 1 m from A, AUV 1 1 m from B, equal emergencies: both score 8.
    # A (index 0) goes first with AUV 0, then B with AUV 1; swapping the targets' order
    # swaps the indices.
    auvs = [[2.0, 4.0], [8.0, 4.0]]
    assert plan(COALITION["coalition"], params_for(auvs, [[2.0, 5.0], [8.0, 5.0]])) == [0, 1]
    assert plan(COALITION["coalition"], params_for(auvs, [[8.0, 5.0], [2.0, 5.0]])) == [1, 0]
    # One AUV between two equally urgent targets at equal times: the lower index.
    p = params_for([[5.0, 5.0]], [[7.0, 5.0], [3.0, 5.0]])
    assert plan(COALITION["coalition"], p) == [0]


# ------------------------------------------------------------------ leftover AUVs

# Targets A (2, 5) and B (8, 5), weights 1, equal emergencies. AUV 0 at (2, 4) is 1 from A,
# AUV 1 at (8, 4) is 1 from B (6.08 from the other). The leftover AUV 2 at (x, 5):
# x = 5.5 is 3.5 from A and 2.5 from B (B first); x = 4.5 is 2.5 from A, 3.5 from B (A first).
LEFT_TARGETS = [[2.0, 5.0], [8.0, 5.0]]


@pytest.mark.parametrize(("x", "expect"), [(5.5, [0, 1, 1]), (4.5, [0, 1, 0])])
def test_assign_leftover_goes_to_the_target_it_reaches_first(x, expect):
    # Optimal one-to-one: 0 -> A, 1 -> B (total time 2; any use of AUV 2 costs more).
    p = params_for([[2.0, 4.0], [8.0, 4.0], [x, 5.0]], LEFT_TARGETS)
    assert plan(ASSIGN, p) == expect


@pytest.mark.parametrize("leftover", ["coalition", "nearest"])
@pytest.mark.parametrize(("x", "expect"), [(5.5, [0, 1, 1]), (4.5, [0, 1, 0])])
def test_coalition_leftover_joins_the_target_it_reaches_first(x, expect, leftover):
    # Round 1: A's coalition {0} and B's {1} both score 8 / 1: A first (lower index).
    # Round 2: B with AUV 1. AUV 2 is in no coalition and joins the nearer one.
    p = params_for([[2.0, 4.0], [8.0, 4.0], [x, 5.0]], LEFT_TARGETS)
    assert plan(COALITION[leftover], p) == expect


def test_leftover_rules_differ_on_an_uncoverable_target():
    # A third target C at (5, 8) weighs 5: even all three AUVs (power 3) cannot lift it, so
    # no coalition takes it. AUV 2 at (4.5, 7) is sqrt(6.25 + 4) = 3.20 from A,
    # sqrt(12.25 + 4) = 4.03 from B and sqrt(0.25 + 1) = 1.12 from C.
    # "coalition": the allocated target it reaches first, A. "nearest": any open one, C.
    # The one-to-one assignment has 3 AUVs for 3 targets and gives C to AUV 2 as well.
    p = params_for([[2.0, 4.0], [8.0, 4.0], [4.5, 7.0]], [*LEFT_TARGETS, [5.0, 8.0]],
                   weight=[1.0, 1.0, 5.0])
    assert plan(COALITION["coalition"], p) == [0, 1, 0]
    assert plan(COALITION["nearest"], p) == [0, 1, 2]
    assert plan(ASSIGN, p) == [0, 1, 2]


@pytest.mark.parametrize("leftover", ["coalition", "nearest"])
def test_coalition_falls_back_to_the_nearest_target_when_nothing_is_coverable(leftover):
    # Two AUVs of power 1 (2 together) and targets of weight 5 and 6: no coalition covers
    # either, so no round allocates anything, and under both leftover rules every AUV heads
    # for the open target it reaches first: AUV 0 at (8, 8) is 1 from target 1 at (8, 7) and
    # 7.3 from target 0 at (2, 4); AUV 1 at (3, 3) is 1.41 from target 0. Plan [1, 0]; were the
    # fallback the "allocated target reached first" of the coalition rule with none
    # allocated, both would go to target 0.
    p = params_for([[8.0, 8.0], [3.0, 3.0]], [[2.0, 4.0], [8.0, 7.0]], weight=[5.0, 6.0])
    assert plan(COALITION[leftover], p) == [1, 0]


def test_assign_leftover_ignores_closed_targets():
    # Same as x = 5.5 but B already salvaged: the one open target A goes to AUV 0 (1 away),
    # and both others go to A, the only open target, though B is nearer to AUV 2 and 1.
    p = params_for([[2.0, 4.0], [8.0, 4.0], [5.5, 5.0]], LEFT_TARGETS)
    s = RESET(KEY, p)[1]
    s = s.replace(completed=s.completed.at[1].set(True))
    assert np.asarray(ASSIGN(s, p)).tolist() == [0, 0, 0]
    assert np.asarray(COALITION["coalition"](s, p)).tolist() == [0, 0, 0]


def test_coalition_plans_no_target_when_every_target_is_closed():
    # Target A salvaged, target B dissolved (weight 0): nothing is open, so every AUV gets
    # -1 (none) under both leftover rules, and the policy keeps every AUV still (action 0).
    from apaa_jax.policies import coalition_policy

    p = params_for([[2.0, 4.0], [8.0, 4.0]], LEFT_TARGETS)
    s = RESET(KEY, p)[1]
    s = s.replace(completed=s.completed.at[0].set(True),
                  target_weight=s.target_weight.at[1].set(0.0))
    for leftover in ("coalition", "nearest"):
        assert np.asarray(COALITION[leftover](s, p)).tolist() == [-1, -1]
    assert np.asarray(jax.jit(coalition_policy)(KEY, s, p)).tolist() == [0, 0]


def test_coalition_ties_in_arrival_go_to_the_lower_auv():
    # Target 0: all three AUVs arrive at t = 1 and one (power 1) covers its weight 1, so the
    # coalition is the lowest index alone, AUV 0 (stable order on ties), arrival 1.
    # Target 1 (weight 2): times (3, 2, 5), so AUV 1 then AUV 0 join: arrival 3.
    from apaa_jax.policies.coalition import _coalitions

    members, arrival, coverable = jax.jit(_coalitions)(
        np.array([[1.0, 3.0], [1.0, 2.0], [1.0, 5.0]], np.float32), np.ones(3, np.float32),
        np.array([1.0, 2.0], np.float32), np.ones(3, bool))
    assert np.asarray(members).tolist() == [[True, True], [False, True], [False, False]]
    assert np.asarray(arrival).tolist() == [1.0, 3.0]
    assert np.asarray(coverable).tolist() == [True, True]


def test_macro_from_targets_shifts_targets_and_maps_none_to_stay():
    """A plan's target ``j`` is macro action ``1 + j`` and ``-1`` (none) is stay, as int32
    action indices (the generalist's teacher labels index Q-values with them)."""
    got = macro_from_targets(np.array([-1, 0, 2, -1, 1]))
    assert got.dtype == np.int32
    np.testing.assert_array_equal(got, [0, 1, 3, 0, 2])  # STAY_MACRO is 0


def test_next_target_pos_clips_at_both_walls():
    """Eq. 11's prediction is clipped to ``[0, L]`` on each axis: one eddy at the centre of
    the region pushes each of four targets just inside the corners out across one wall."""
    e = 0.01
    corners = [[10 - e, 10 - e], [10 - e, e], [e, 10 - e], [e, e]]
    sc = make_scenario(auv_pos=[[5.0, 5.0]], auv_speed=[1.0], auv_power=[1.0],
                       auv_energy=[600.0], target_pos=corners, target_weight=[1.0] * 4,
                       target_emergency=[8.0] * 4, eddy_center=[[5.0, 5.0]], eddy_strength=[5.0])
    params = EnvParams(scenario=sc)
    state = RESET(KEY, params)[1]
    raw = np.asarray(state.target_pos) + params.dt * np.asarray(
        current_at(state.target_pos, params, episode_time(state, params)))
    assert (raw > params.region).sum() == 2 and (raw < 0).sum() == 2  # both walls crossed
    np.testing.assert_allclose(next_target_pos(state, params), np.clip(raw, 0.0, params.region),
                               rtol=1e-6)


def test_steer_can_take_every_action():
    """With no current, a goal exactly where action ``k`` lands one AUV is reached by ``k``
    alone (arrival radius 0.05 m; the nearest other landing is 0.3 m away), so ``steer``
    returns each of the 16 moves, the slow ones included."""
    params = params_for([[5.0, 5.0]], [[9.0, 9.0]])
    state = RESET(KEY, params)[1]
    speed = action_speed_fractions(params.slow_fraction) * params.scenario.auv_speed[0]
    land = 5.0 + params.dt * action_directions()[:, None, :] * speed[:, None, None]  # (17, 1, 2)
    pick = jax.jit(lambda g: steer(state, params, g, arrive_radius=0.05))
    got = [int(pick(land[k])[0]) for k in range(1, NUM_ACTIONS)]
    assert got == list(range(1, NUM_ACTIONS))


def test_affordable_speed_charges_one_step_of_dt():
    """Eq. 5 at ``dt = 2``: a full-speed step costs ``k v^3 dt = 2k``, a slow one
    ``0.343 * 2k = 0.686k``. Energies 3k, k, k/2 afford full, slow and no speed."""
    params = params_for([[1.0, 1.0]] * 3, [[9.0, 9.0]]).replace(dt=2.0)
    k = params.drag
    state = RESET(KEY, params)[1]
    state = state.replace(auv_energy=np.array([3 * k, k, k / 2], np.float32))
    np.testing.assert_allclose(affordable_speed(state, params), [1.0, 0.7, 0.0], rtol=1e-6)


def test_macro_to_motion_reads_a_time_varying_current_at_the_episode_time():
    # The macro policy steers with the current of the state's episode time (t * dt): given
    # none, it reads the field there itself, the same actions as with that current passed
    # in. On a double gyre the field changes with time, and at t = 0 it is another field.
    from apaa_jax.env import paper_params
    from apaa_jax.env.current import DoubleGyre
    from apaa_jax.policies.macro import macro_to_motion

    gyre = DoubleGyre(amplitude=np.float32(2.0), epsilon=np.float32(0.5),
                      omega=np.float32(2 * np.pi / 8), scale=np.float32(25.0))
    p = paper_params(current_model="double_gyre", current=gyre)
    _, s = RESET(KEY, p)
    s = s.replace(t=np.int32(2))  # t = 2 steps: a quarter period in, the field at its most skewed
    pts = np.concatenate([np.asarray(s.auv_pos), np.asarray(s.target_pos)])
    n_m = s.target_pos.shape[0]
    macro = np.arange(s.auv_pos.shape[0]) % (n_m + 1)  # stay and several targets
    now = current_at(pts, p, episode_time(s, p))
    assert not np.allclose(now, current_at(pts, p, 0.0))
    motion = jax.jit(macro_to_motion)
    np.testing.assert_array_equal(motion(s, p, macro), motion(s, p, macro, now))
