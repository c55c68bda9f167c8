"""The four reward terms of ``apaa_jax.env.rewards`` (Eqs. 14-18) on hand-computed inputs.

Each function is called directly (small programs, compiled in well under a second), so this
file is the fast test subset of the module for mutation testing (docs/testing.md);
``tests/test_env_rules.py`` checks the same rules through whole environment steps.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from apaa_jax.env import rewards

energy_reward = jax.jit(rewards.energy_reward)
move_reward = jax.jit(rewards.move_reward)
collision_reward = jax.jit(rewards.collision_reward)
emergency = jax.jit(rewards.emergency)
completion_reward = jax.jit(rewards.completion_reward)


def test_energy_reward_is_minus_coef_times_cubed_speed_ratio():
    # |v| = 0.6 of vmax 1.2 -> ratio 0.5, r_e = -2 * 0.125 = -0.25; |v| = 5 (3, 4) of vmax 5
    # -> -2; drifting (v = 0) -> 0; |v| = 0.7 of 1 -> -2 * 0.343 = -0.686.
    v = jnp.asarray([[0.6, 0.0], [3.0, 4.0], [0.0, 0.0], [0.0, -0.7]])
    r = energy_reward(v, jnp.asarray([1.2, 5.0, 1.0, 1.0]), 2.0)
    np.testing.assert_allclose(r, [-0.25, -2.0, 0.0, -0.686], rtol=1e-5, atol=1e-7)
    # The coefficient scales it.
    np.testing.assert_allclose(energy_reward(v, jnp.asarray([1.2, 5.0, 1.0, 1.0]), 0.5),
                               [-0.0625, -0.5, 0.0, -0.1715], rtol=1e-5, atol=1e-7)


def test_move_reward_nearest_open_target_strictly_closer():
    # AUV 0: nearest open target goes 2 -> 1.5 (closer): 0. AUV 1: 1 -> 1 (not strictly): -0.5.
    # AUV 2: nearest 3 -> 3.5 though another target got closer 4 -> 3.6: the minimum went
    # 3 -> 3.5, -0.5. AUV 3: only the closed target (column 2) got closer: -0.5.
    before = jnp.asarray([[2.0, 5.0, 9.0], [1.0, 4.0, 9.0], [3.0, 4.0, 9.0], [6.0, 5.0, 1.0]])
    after = jnp.asarray([[1.5, 5.5, 9.0], [1.0, 4.0, 9.0], [3.5, 3.6, 9.0], [6.0, 5.0, 0.2]])
    was_open = jnp.asarray([True, True, False])
    np.testing.assert_array_equal(move_reward(before, after, was_open, 0.5),
                                  [0.0, -0.5, -0.5, -0.5])
    # Where the minimum switches targets: 3 (col 0) -> 2.9 (col 1) is strictly closer.
    b2 = jnp.asarray([[3.0, 3.2, 9.0]])
    a2 = jnp.asarray([[3.4, 2.9, 9.0]])
    np.testing.assert_array_equal(move_reward(b2, a2, was_open, 0.25), [0.0])
    np.testing.assert_array_equal(move_reward(a2, b2, was_open, 0.25), [-0.25])
    # Nothing open: 0 for everyone, moving or not.
    none = jnp.zeros((3,), bool)
    np.testing.assert_array_equal(move_reward(before, after, none, 0.5), [0.0] * 4)


def test_collision_reward_and_pairs():
    # AUVs 0, 1 at 0.05 (< tau 0.1) and 1, 2 at 0.09; 3 is alone at 0.1 from 2 (not <).
    d = np.full((4, 4), 5.0, np.float32)
    np.fill_diagonal(d, 0.0)
    for i, j, x in [(0, 1, 0.05), (1, 2, 0.09), (2, 3, 0.1), (0, 2, 0.14)]:
        d[i, j] = d[j, i] = x
    r_o, pairs = collision_reward(jnp.asarray(d), 0.1, 2.0)
    np.testing.assert_array_equal(r_o, [-2.0, -2.0, -2.0, 0.0])
    assert int(pairs) == 2
    assert pairs.dtype == jnp.int32  # a count: the episode metrics add it to an int32
    r_o, pairs = collision_reward(jnp.asarray(d), 0.2, 3.0)
    np.testing.assert_array_equal(r_o, [-3.0, -3.0, -3.0, -3.0])
    assert int(pairs) == 4  # (0,1), (1,2), (2,3), (0,2)
    # One AUV never collides with itself.
    r_o, pairs = collision_reward(jnp.zeros((1, 1)), 0.1, 2.0)
    np.testing.assert_array_equal(r_o, [0.0])
    assert int(pairs) == 0


def test_emergency_and_completion_reward():
    # emerg = e0 w / w0: 8 * 1.5 / 2 = 6; 10 * 3 / 4 = 7.5; 5 * 1 / 1 = 5.
    e = emergency(jnp.asarray([1.5, 3.0, 1.0]), jnp.asarray([2.0, 4.0, 1.0]),
                  jnp.asarray([8.0, 10.0, 5.0]))
    np.testing.assert_allclose(e, [6.0, 7.5, 5.0], rtol=1e-6)
    # r_c sums the completed targets' emergencies: 6 + 5 = 11; none completed: 0.
    np.testing.assert_allclose(completion_reward(e, jnp.asarray([True, False, True])), 11.0)
    np.testing.assert_allclose(completion_reward(e, jnp.zeros((3,), bool)), 0.0)
    np.testing.assert_allclose(completion_reward(e, jnp.asarray([False, True, False])), 7.5)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(0.0, 4.0), min_size=2, max_size=2),
       st.floats(0.1, 3.0), st.floats(0.1, 5.0))
def test_energy_reward_bounds(v, vmax, coef):
    # 0 >= r_e >= -coef (|v| / vmax)^3 exactly as Eq. 14 (no clipping).
    r = float(energy_reward(jnp.asarray([v], jnp.float32), jnp.asarray([vmax], jnp.float32),
                            coef)[0])
    want = -coef * (np.hypot(*v) / vmax) ** 3
    assert r <= 0.0
    np.testing.assert_allclose(r, want, rtol=1e-4, atol=1e-6)
