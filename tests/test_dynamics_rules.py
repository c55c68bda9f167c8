"""The kinematic rules of ``apaa_jax.env.dynamics`` (Eqs. 5-11) and the action tables of
``apaa_jax.env.actions`` (Sec. 4.2), each function called directly on hand-computed inputs.

Small programs that compile in well under a second, so this file is the fast test subset of
those two modules for mutation testing (docs/testing.md); ``tests/test_env_rules.py`` checks
the same rules through whole environment steps.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apaa_jax.env import actions as act
from apaa_jax.env import dynamics

commanded_velocity = jax.jit(dynamics.commanded_velocity)
apply_energy = jax.jit(dynamics.apply_energy)
move_auvs = jax.jit(dynamics.move_auvs)
drift_and_decay = jax.jit(dynamics.drift_and_decay)
pairwise_distance = jax.jit(dynamics.pairwise_distance)
salvage = jax.jit(dynamics.salvage)
R = float(np.sqrt(0.5))


def test_action_tables_by_hand():
    d = np.asarray(act.action_directions())
    assert d.shape == (act.NUM_ACTIONS, 2) == (17, 2)
    np.testing.assert_array_equal(d[0], [0.0, 0.0])  # stay
    # Clockwise from north, x east and y north; 9..16 repeat 1..8.
    hand = [[0, 1], [R, R], [1, 0], [R, -R], [0, -1], [-R, -R], [-1, 0], [-R, R]]
    np.testing.assert_allclose(d[1:9], hand, rtol=1e-7)
    np.testing.assert_array_equal(d[9:], d[1:9])
    assert act.DIRECTION_NAMES == ("N", "NE", "E", "SE", "S", "SW", "W", "NW")
    f = np.asarray(act.action_speed_fractions(0.3))
    assert f.dtype == np.float32 and f.shape == (17,)
    np.testing.assert_allclose(f, [0.0] + [1.0] * 8 + [0.3] * 8, rtol=1e-7)
    assert act.STAY == 0


def test_commanded_velocity_every_action_by_hand():
    # AUV i takes action i (0..16); vmax differs per AUV so a wrong broadcast shows.
    a = jnp.arange(17, dtype=jnp.int32)
    vmax = jnp.linspace(1.0, 3.0, 17).astype(jnp.float32)
    v = np.asarray(commanded_velocity(a, vmax, 0.25))
    vm = np.asarray(vmax)
    np.testing.assert_array_equal(v[0], [0.0, 0.0])
    np.testing.assert_allclose(v[1], [0.0, vm[1]], rtol=1e-6)  # N, full speed
    np.testing.assert_allclose(v[2], [R * vm[2], R * vm[2]], rtol=1e-6)  # NE
    np.testing.assert_allclose(v[3], [vm[3], 0.0], rtol=1e-6)  # E
    np.testing.assert_allclose(v[5], [0.0, -vm[5]], rtol=1e-6)  # S
    np.testing.assert_allclose(v[7], [-vm[7], 0.0], rtol=1e-6)  # W
    np.testing.assert_allclose(v[9], [0.0, 0.25 * vm[9]], rtol=1e-6)  # N, slow
    np.testing.assert_allclose(v[14], [-0.25 * R * vm[14], -0.25 * R * vm[14]], rtol=1e-6)  # SW
    np.testing.assert_allclose(v[16], [-0.25 * R * vm[16], 0.25 * R * vm[16]], rtol=1e-6)  # NW
    speed = np.linalg.norm(v, axis=1)
    np.testing.assert_allclose(speed, np.r_[0.0, vm[1:9], 0.25 * vm[9:]], rtol=1e-6)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.integers(0, 16), min_size=1, max_size=6),
       st.floats(0.05, 0.95), st.floats(0.1, 5.0))
def test_commanded_velocity_is_the_table_row_times_the_speed(actions, slow, vmax):
    # Bit for bit: the velocity is computed from the direction index, not read from the
    # tables, and must be the same float32 numbers as the table row times the speed.
    a = np.asarray(actions, np.int32)
    vm = np.full(a.shape, vmax, np.float32)
    v = np.asarray(commanded_velocity(jnp.asarray(a), jnp.asarray(vm), jnp.float32(slow)))
    table = np.asarray(act.action_directions())[a]
    frac = np.asarray(act.action_speed_fractions(np.float32(slow)))[a]
    np.testing.assert_array_equal(v.view(np.int32), (table * (frac * vm)[:, None]).view(np.int32))


def test_commanded_velocity_of_every_action_is_its_table_row_bit_for_bit():
    a = jnp.arange(17, dtype=jnp.int32)
    v = np.asarray(commanded_velocity(a, jnp.ones(17, jnp.float32), 0.5))
    expected = np.asarray(act.action_directions()) * np.asarray(act.action_speed_fractions(0.5))[:, None]
    np.testing.assert_array_equal(v.view(np.int32), expected.view(np.int32))  # +0.0, never -0.0


def test_apply_energy_cost_and_refusal_by_hand():
    # |v| = 5 (3, 4): LE = k |v|^3 dt = 0.1 * 125 * 0.5 = 6.25. AUV 0 has 10 (pays, 3.75 left);
    # AUV 1 has exactly 6.25 (not more than it has: pays, 0 left); AUV 2 has 6 (refused: no
    # propulsion, no cost); AUV 3 drifts (|v| = 0: free). AUV 4: |v| = 2, cost 0.4 of 1.
    v = jnp.asarray([[3.0, 4.0], [3.0, 4.0], [-3.0, 4.0], [0.0, 0.0], [0.0, -2.0]])
    e = jnp.asarray([10.0, 6.25, 6.0, 1.0, 1.0])
    v2, cost, e2 = apply_energy(v, e, 0.1, 0.5)
    np.testing.assert_allclose(cost, [6.25, 6.25, 0.0, 0.0, 0.4], rtol=1e-6)
    np.testing.assert_allclose(e2, [3.75, 0.0, 6.0, 1.0, 0.6], rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(v2, [[3, 4], [3, 4], [0, 0], [0, 0], [0, -2]])
    # dt and the drag coefficient scale the cost: 0.2 * 125 * 0.1 = 2.5 for AUV 0.
    _, cost, _ = apply_energy(v, e, 0.2, 0.1)
    np.testing.assert_allclose(cost[0], 2.5, rtol=1e-6)


def test_move_auvs_by_hand_and_clipped_at_both_walls():
    pos = jnp.asarray([[1.0, 1.0], [9.5, 0.2], [5.0, 5.0]])
    vel = jnp.asarray([[2.0, 0.0], [2.0, -1.0], [0.0, 0.0]])
    cur = jnp.asarray([[0.5, -0.5], [0.0, 0.0], [-0.4, 0.2]])
    out = np.asarray(move_auvs(pos, vel, cur, 10.0, 0.5))
    # up + dt (v + C): (1 + 1.25, 1 - 0.25); (10.5 -> 10, -0.3 -> 0); drift only.
    np.testing.assert_allclose(out, [[2.25, 0.75], [10.0, 0.0], [4.8, 5.1]], rtol=1e-6)
    # A smaller region clips sooner.
    out = np.asarray(move_auvs(pos, vel, cur, 2.0, 0.5))
    np.testing.assert_allclose(out, [[2.0, 0.75], [2.0, 0.0], [2.0, 2.0]], rtol=1e-6)


def test_drift_and_decay_by_hand():
    # w0 = (2, 4, 1, 2), alpha dt = 0.1 * 0.5: the weights lose 0.05 w0 = (0.1, 0.2, 0.05, 0.1).
    pos = jnp.asarray([[1.0, 1.0], [2.0, 9.9], [3.0, 3.0], [0.1, 5.0]])
    w = jnp.asarray([2.0, 0.5, 1.0, 0.05])
    w0 = jnp.asarray([2.0, 4.0, 1.0, 2.0])
    is_open = jnp.asarray([True, True, False, True])
    cur = jnp.asarray([[1.0, -1.0], [0.0, 1.0], [5.0, 5.0], [-1.0, 0.0]])
    p2, w2 = drift_and_decay(pos, w, w0, is_open, cur, 10.0, 0.5, 0.1, 0.1)
    # Target 0 drifts by dt C and loses 0.1; target 1 drifts into the wall (9.9 + 0.5 -> 10)
    # and its 0.3 is under 0.1 w0 = 0.4, so it dissolves; target 2 is closed: frozen;
    # target 3 would go below 0: 0, and clipped at x = 0.
    np.testing.assert_allclose(p2, [[1.5, 0.5], [2.0, 10.0], [3.0, 3.0], [0.0, 5.0]], rtol=1e-6)
    np.testing.assert_allclose(w2, [1.9, 0.0, 1.0, 0.0], rtol=1e-6)
    # The same weights with a lower threshold keep target 1 (0.3 >= 0.05 w0 = 0.2).
    _, w3 = drift_and_decay(pos, w, w0, is_open, cur, 10.0, 0.5, 0.1, 0.05)
    np.testing.assert_allclose(w3, [1.9, 0.3, 1.0, 0.0], rtol=1e-6)


def test_drift_and_decay_exact_schedule_dissolves_by_step_count():
    # With steps_done given, an open target dissolves once 1 - alpha dt (t + 1) < threshold,
    # whatever its rounded weight: alpha dt = 0.05, threshold 0.1 -> from step 19 on.
    pos = jnp.zeros((2, 2))
    w = jnp.asarray([1.5, 1.5])
    w0 = jnp.asarray([2.0, 2.0])
    is_open = jnp.asarray([True, False])
    cur = jnp.zeros((2, 2))
    args = (pos, w, w0, is_open, cur, 10.0, 0.5, 0.1, 0.1)
    _, keep = drift_and_decay(*args, steps_done=jnp.float32(10.0))  # 1 - 0.5 = 0.5 >= 0.1
    np.testing.assert_allclose(keep, [1.4, 1.5], rtol=1e-6)
    _, gone = drift_and_decay(*args, steps_done=jnp.float32(19.0))  # 1 - 0.95 < 0.1
    np.testing.assert_allclose(gone, [0.0, 1.5], rtol=1e-6)  # the closed one stays


def test_drift_and_decay_boundaries_are_strict():
    # Exactly representable: alpha dt = 0.25, w0 = 4, threshold 0.5 (so 0.5 w0 = 2). A weight
    # that lands exactly on the threshold stays open (dissolved only when below it).
    pos, cur = jnp.zeros((1, 2)), jnp.zeros((1, 2))
    w0, is_open = jnp.asarray([4.0]), jnp.asarray([True])
    _, w = drift_and_decay(pos, jnp.asarray([3.0]), w0, is_open, cur, 10.0, 0.5, 0.5, 0.5)
    np.testing.assert_array_equal(w, [2.0])
    # The exact schedule 1 - alpha dt (t + 1) = 1 - 0.25 * 2 = 0.5 equals the threshold at
    # t + 1 = 2: not below it, so a heavier target stays; at t + 1 = 3 (0.25) it dissolves.
    _, w = drift_and_decay(pos, jnp.asarray([4.0]), w0, is_open, cur, 10.0, 0.5, 0.5, 0.5,
                           steps_done=jnp.float32(2.0))
    np.testing.assert_array_equal(w, [3.0])
    _, w = drift_and_decay(pos, jnp.asarray([4.0]), w0, is_open, cur, 10.0, 0.5, 0.5, 0.5,
                           steps_done=jnp.float32(3.0))
    np.testing.assert_array_equal(w, [0.0])


def test_pairwise_distance_by_hand():
    a = jnp.asarray([[0.0, 0.0], [1.0, 2.0]])
    b = jnp.asarray([[3.0, 4.0], [1.0, 2.0], [-2.0, 0.0]])
    np.testing.assert_allclose(pairwise_distance(a, b),
                               [[5.0, np.sqrt(5.0), 2.0], [np.sqrt(8.0), 0.0, np.sqrt(13.0)]],
                               rtol=1e-6)


def test_salvage_by_hand():
    # R_c = 1. Target 0: AUVs 0 (power 2) and 1 (power 1) in range, 3 >= weight 3: done by
    # both. Target 1: AUV 2 (power 4) at exactly 1.0 (not < R_c): out of range, not done.
    # Target 2: AUV 2 alone, 4 >= 2.5, but it is not a candidate (dissolved or closed).
    # Target 3: AUVs 0 and 2 in range, 6 >= 5.5: done; AUV 1 too far.
    dist = jnp.asarray([[0.5, 3.0, 3.0, 0.9],
                        [0.99, 3.0, 3.0, 1.5],
                        [2.0, 1.0, 0.1, 0.2]])
    power = jnp.asarray([2.0, 1.0, 4.0])
    weight = jnp.asarray([3.0, 1.0, 2.5, 5.5])
    cand = jnp.asarray([True, True, False, True])
    done, who = salvage(dist, power, weight, cand, 1.0)
    np.testing.assert_array_equal(done, [True, False, False, True])
    np.testing.assert_array_equal(who, [[True, False, False, True],
                                        [True, False, False, False],
                                        [False, False, False, True]])
    # One unit short of the weight is not enough.
    done, who = salvage(dist, power, weight.at[0].set(3.01), cand, 1.0)
    np.testing.assert_array_equal(done, [False, False, False, True])
    assert not bool(who[:, 0].any())
    # A larger radius brings AUV 2 into target 1's range (1.0 < 1.5): 4 >= 1.
    done, _ = salvage(dist, power, weight, cand, 1.5)
    np.testing.assert_array_equal(done, [True, True, False, True])


def test_check_actions_accepts_and_names_what_is_wrong():
    np.testing.assert_array_equal(act.check_actions([0, 16, 3], 3), [0, 16, 3])
    out = act.check_actions([[1.0, 2.0], [3, 4]], 2)  # integer-valued floats are fine
    assert out.dtype == np.int32 and out.shape == (2, 2)
    np.testing.assert_array_equal(out, [[1, 2], [3, 4]])
    with pytest.raises(ValueError, match="3 entries per step"):
        act.check_actions([0, 1], 3)
    with pytest.raises(ValueError, match="3 entries per step"):
        act.check_actions(np.zeros((2, 2, 3), int), 3)
    with pytest.raises(ValueError, match=r"step 1, AUV 0 must be in 0..16, got 17"):
        act.check_actions([[0, 1], [17, 2]], 2)
    with pytest.raises(ValueError, match=r"step 0, AUV 1 must be in 0..16, got -1"):
        act.check_actions([0, -1], 2)
    with pytest.raises(ValueError, match=r"step 0, AUV 1 must be an integer in 0..16, got 1.5"):
        act.check_actions([0, 1.5], 2)
    with pytest.raises(ValueError, match=r"step 0, AUV 0 must be an integer"):
        act.check_actions([True, 1], 2)
    # An integer-valued float is accepted, and the entries after it are still checked.
    with pytest.raises(ValueError, match=r"step 0, AUV 1 must be in 0..16, got 17"):
        act.check_actions([1.0, 17], 2)
    with pytest.raises(ValueError, match=r"step 1, AUV 1 must be an integer in 0..16, got 0.5"):
        act.check_actions([[2.0, 3.0], [4.0, 0.5]], 2)
