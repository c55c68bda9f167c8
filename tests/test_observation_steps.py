"""Observations several steps into an episode, block by block, against a NumPy rebuild.

The states come from ``benchmarks/numpy_env.py`` (the environment step in plain NumPy and
Python loops, written apart from ``apaa_jax.env``); the observation is rebuilt here from
docs/model.md. The scales are all set away from their defaults and the actions move every
AUV at mixed speeds, so a block left unscaled, scaled by the wrong field, read from the
wrong AUV or evaluated at the positions of the previous step differs from the rebuild.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from apaa_jax.env import EnvParams, make_scenario, reset, step
from apaa_jax.env.current import MovingEddies
from apaa_jax.env.observation import agent_view, obs_dim, observe, observe_view
from benchmarks.numpy_env import _current_point, from_env_params, reset_single, step_single

pytestmark = pytest.mark.xdist_group("observation_steps")  # one worker builds the module's shared fixtures

KEY = jax.random.PRNGKey(0)
STEP = jax.jit(step)
SCALES = dict(obs_speed_scale=2.5, obs_weight_scale=4.0, obs_energy_scale=450.0,
              obs_emergency_scale=7.0, obs_current_scale=0.4)
# Joint actions of the 3 AUVs: fast and slow moves in every direction, one stay.
ACTIONS = [[3, 12, 7], [2, 1, 16], [11, 5, 8], [4, 14, 0], [9, 6, 2], [15, 3, 10], [1, 13, 6],
           [8, 0, 4]]


def _params():
    sc = make_scenario(
        auv_pos=[[3.0, 3.2], [6.5, 4.0], [2.0, 7.5]], auv_speed=[1.0, 2.0, 1.5],
        auv_power=[2.0, 1.0, 3.0], auv_energy=[500.0, 400.0, 300.0],
        target_pos=[[3.6, 3.4], [8.0, 8.0], [1.5, 2.0]], target_weight=[1.5, 3.0, 2.5],
        target_emergency=[8.0, 5.0, 9.0], eddy_center=[[5.0, 5.0], [2.0, 8.0]],
        eddy_strength=[0.8, -0.6])
    return EnvParams(scenario=sc, max_steps=30, **SCALES)


def numpy_observation(s: dict, p, scales: dict) -> np.ndarray:
    """docs/model.md's observation of the NumPy state ``s``: own (pos, vel, power, energy),
    the others' (pos, vel) in index order, every target (pos, w, emerg, completed), and the
    current at the AUV's own position now."""
    n_u, n_m = p.num_auvs, p.num_targets
    big_l = p.region

    def scaled_pos(q):
        return [2.0 * q[0] / big_l - 1.0, 2.0 * q[1] / big_l - 1.0]

    targets = []
    for j in range(n_m):
        emerg = p.target_emergency[j] * s["target_weight"][j] / p.target_weight[j]
        targets += scaled_pos(s["target_pos"][j]) + [
            s["target_weight"][j] / scales["obs_weight_scale"],
            emerg / scales["obs_emergency_scale"], float(s["completed"][j])]
    rows = []
    for i in range(n_u):
        vel = [v / scales["obs_speed_scale"] for v in s["auv_vel"][i]]
        row = scaled_pos(s["auv_pos"][i]) + vel + [
            p.auv_power[i] / scales["obs_weight_scale"],
            s["auv_energy"][i] / scales["obs_energy_scale"]]
        for k in range(n_u):
            if k != i:
                row += scaled_pos(s["auv_pos"][k])
                row += [v / scales["obs_speed_scale"] for v in s["auv_vel"][k]]
        row += targets
        cx, cy = _current_point(float(s["auv_pos"][i, 0]), float(s["auv_pos"][i, 1]), p)
        row += [cx / scales["obs_current_scale"], cy / scales["obs_current_scale"]]
        rows.append(row)
    return np.asarray(rows, np.float64)


@pytest.fixture(scope="module")
def episode():
    """JAX observations and NumPy states after each of the steps of ``ACTIONS``."""
    params = _params()
    p = from_env_params(params)
    obs, state = jax.jit(reset)(KEY, params)
    s = reset_single(p)
    out = [(np.asarray(obs), s)]
    for a in ACTIONS:
        obs, state, _, _, _ = STEP(KEY, state, jnp.asarray(a, jnp.int32), params)
        s, _, _ = step_single(s, a, p)
        out.append((np.asarray(obs), s))
    return p, out


# Column blocks of the 3-AUV, 3-target observation (obs_dim = 6 + 8 + 15 + 2 = 31).
BLOCKS = {"own_pos": slice(0, 2), "own_vel": slice(2, 4), "own_power": slice(4, 5),
          "own_energy": slice(5, 6), "others": slice(6, 14), "targets": slice(14, 29),
          "current": slice(29, 31)}


def test_every_block_matches_numpy_at_every_step(episode):
    # One test for every block (not one per block): it is the test that builds the shared
    # episode, which is what mutation testing credits with calling the observation.
    p, out = episode
    for t, (obs, s) in enumerate(out):
        assert obs.shape == (3, 31)
        want = numpy_observation(s, p, SCALES)
        for block, cols in BLOCKS.items():
            np.testing.assert_allclose(obs[:, cols], want[:, cols], rtol=1e-5, atol=2e-5,
                                       err_msg=f"block {block} at step {t}")


def test_the_episode_exercises_every_block(episode):
    # Guards the scenario: velocities of every AUV are non-zero and differ, the AUVs and
    # targets moved (so the current at the old and the new positions differ), energies fell
    # and a target was salvaged midway (its completed flag and frozen weight are observed).
    p, out = episode
    s0, s5, s_end = out[0][1], out[5][1], out[-1][1]
    assert np.all(np.linalg.norm(s5["auv_vel"], axis=1) > 0.1)
    assert len({tuple(np.round(v, 4)) for v in s5["auv_vel"]}) == 3
    assert np.all(s_end["auv_energy"] < s0["auv_energy"])
    assert s_end["completed"].any() and not s_end["completed"].all()
    assert not s_end["done"]
    moved = [np.abs(np.subtract(_current_point(*a, p), _current_point(*b, p))).max()
             for a, b in zip(out[5][1]["auv_pos"], out[4][1]["auv_pos"])]
    assert min(moved) > 1e-3


def test_current_block_reads_the_field_at_the_episode_time():
    # Moving eddies: centre p_e + t dt V_e. At t = 4, dt = 0.5 the eddy at (5, 5) with
    # V = (0.25, -0.5) sits at (5.5, 4.0); an AUV at (5.5, 5.0) has dx = 0, dy = 1, r2 = 1:
    # s = G (1 - e^-1) = 0.9 * 0.63212 = 0.56891 and the current is (s dy, -s dx) = (s, 0).
    sc = make_scenario(auv_pos=[[5.5, 5.0], [1.0, 1.0]], auv_speed=[1.0, 1.0],
                       auv_power=[1.0, 1.0], auv_energy=[600.0, 600.0],
                       target_pos=[[9.0, 9.0]], target_weight=[2.0], target_emergency=[8.0],
                       eddy_center=[[5.0, 5.0]], eddy_strength=[0.9])
    params = EnvParams(scenario=sc, dt=0.5, current_model="moving_eddies", obs_current_scale=0.5,
                       current=MovingEddies(velocity=jnp.asarray([[0.25, -0.5]], jnp.float32)))
    _, state = reset(KEY, params)
    obs = np.asarray(jax.jit(observe)(state.replace(t=jnp.asarray(4, jnp.int32)), params))
    s = 0.9 * (1.0 - math.exp(-1.0))
    np.testing.assert_allclose(obs[0, -2:], [s / 0.5, 0.0], atol=1e-5)
    # At t = 0 the eddy is at (5, 5): dx = 0.5, dy = 0, r2 = 0.25, current (0, -s0 * 0.5).
    obs0 = np.asarray(jax.jit(observe)(state, params))
    s0 = 0.9 * (1.0 - math.exp(-0.25)) / 0.25
    np.testing.assert_allclose(obs0[0, -2:], [0.0, -s0 * 0.5 / 0.5], atol=1e-5)


def test_given_current_replaces_the_field():
    # observe(..., current=c) uses c for the current block (the caller already has it).
    params = _params()
    _, state = reset(KEY, params)
    c = jnp.asarray([[0.1, -0.2], [0.3, 0.0], [-0.4, 0.2]], jnp.float32)
    obs = np.asarray(jax.jit(observe)(state, params, c))
    np.testing.assert_allclose(obs[:, -2:], np.asarray(c) / SCALES["obs_current_scale"],
                               rtol=1e-6)


def test_obs_dim_and_a_lone_auv():
    # Hand counts: own 6 + others 4 (N_u - 1) + targets 5 N_m + current 2.
    assert [obs_dim(1, 1), obs_dim(3, 3), obs_dim(2, 4), obs_dim(5, 2)] == [13, 31, 32, 34]
    # One AUV sees no other: own block, then the target, then the current (no eddies: 0).
    sc = make_scenario(auv_pos=[[2.0, 8.0]], auv_speed=[1.0], auv_power=[2.0],
                       auv_energy=[300.0], target_pos=[[5.0, 5.0]], target_weight=[2.0],
                       target_emergency=[7.0], eddy_center=np.zeros((0, 2)),
                       eddy_strength=np.zeros((0,)))
    params = EnvParams(scenario=sc, **SCALES)
    obs, _ = reset(KEY, params)
    np.testing.assert_allclose(
        np.asarray(obs), [[-0.6, 0.6, 0.0, 0.0, 0.5, 300.0 / 450.0,
                           0.0, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0]], rtol=1e-6, atol=1e-7)


def test_agent_view_carries_the_amendment_fields(episode):
    # The view of a mid-episode state: its observation and the state fields Eq. 33 reads.
    params = _params()
    _, state = reset(KEY, params)
    state = state.replace(completed=state.completed.at[1].set(True),
                          target_weight=state.target_weight.at[2].set(0.0),
                          salvages=jnp.asarray([1, 0, 2], jnp.int32))
    obs = observe(state, params)
    for view in (agent_view(state, obs), observe_view(state, params)):
        np.testing.assert_array_equal(np.asarray(view.obs), np.asarray(obs))
        np.testing.assert_array_equal(np.asarray(view.auv_pos), np.asarray(state.auv_pos))
        np.testing.assert_array_equal(np.asarray(view.target_pos), np.asarray(state.target_pos))
        np.testing.assert_array_equal(np.asarray(view.target_open), [True, False, False])
        np.testing.assert_array_equal(np.asarray(view.salvages), [1, 0, 2])
