"""The size-agnostic generalist: egocentric features, the attention network, macro actions."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apaa_jax.env import (
    RandomScenarioConfig,
    make_scenario,
    paper_params,
    random_params,
    reset,
    step,
)
from apaa_jax.env.entities import (
    AUV_FEATURES,
    OTHER_FEATURES,
    TARGET_FEATURES,
    entity_observation,
    pad_entities,
)
from apaa_jax.env.params import EnvParams
from apaa_jax.learners.attention import NEG_INF, AllocationNet, masked_attention
from apaa_jax.play.rollout import rollout
from apaa_jax.policies.coalition import coalition_plan, coalition_policy
from apaa_jax.policies.macro import macro_from_targets, macro_to_motion
from apaa_jax.policies.steering import next_target_pos, steer

NET = AllocationNet(dim=16, heads=2)
MOTION_NET = AllocationNet(interface="motion", dim=16, heads=2)


@functools.partial(jax.jit, static_argnums=(0, 1, 3))
def _midgame_jit(n_u, n_m, key, steps):
    params = random_params(key, RandomScenarioConfig(num_auvs=n_u, num_targets=n_m))
    _, state = reset(None, params)

    def body(s, _):
        return step(None, s, coalition_policy(None, s, params), params)[1], None

    return jax.lax.scan(body, state, None, length=steps)[0], params


def _midgame(n_u, n_m, seed, steps=6):
    """A random scenario after a few coalition steps, so some targets may be closed."""
    return _midgame_jit(n_u, n_m, jax.random.PRNGKey(seed), steps)


@pytest.fixture(scope="module")
def net_params():
    state, params = _midgame(3, 5, 0, 0)
    obs = entity_observation(state, params)
    return NET.init(jax.random.PRNGKey(1), obs), MOTION_NET.init(jax.random.PRNGKey(2), obs)


_apply = jax.jit(NET.apply)
_apply_motion = jax.jit(MOTION_NET.apply)
_obs = jax.jit(entity_observation)


def test_features_hand_computed():
    # One AUV at (2, 2), one target at (5, 6), no current: distances 3-4-5.
    sc = make_scenario(auv_pos=[[2.0, 2.0]], auv_speed=[2.0], auv_power=[3.0], auv_energy=[600.0],
                       target_pos=[[5.0, 6.0]], target_weight=[4.0], target_emergency=[8.0],
                       eddy_center=[[0.0, 0.0]], eddy_strength=[0.0])
    params = EnvParams(scenario=sc)
    _, state = reset(None, params)
    obs = entity_observation(state, params)
    assert obs.auv.shape == (1, AUV_FEATURES)
    assert obs.target.shape == (1, 1, TARGET_FEATURES)
    assert obs.other.shape == (1, 1, OTHER_FEATURES)
    t = np.asarray(obs.target[0, 0])
    # offset / L, distance / L, weight / 5, emergency / 10
    np.testing.assert_allclose(t[:5], [0.3, 0.4, 0.5, 0.8, 0.8], rtol=1e-6)
    # w / (alpha w0) = 100 steps until dissolution, 100 steps left in the episode: both 1.
    np.testing.assert_allclose(t[5:7], [1.0, 1.0], rtol=1e-6)
    np.testing.assert_allclose(t[7:9], [0.0, 0.0], atol=1e-7)  # no current at the target
    # eta = 5 m at 2 m/s (full speed is affordable: 3.425 * 8 = 27.4 J <= 600) = 2.5 s of 100.
    np.testing.assert_allclose(t[9], 0.025, rtol=1e-6)
    assert t[10] == 0.0  # power 3 < weight 4: cannot lift it alone
    assert t[11] == 1.0  # open
    a = np.asarray(obs.auv[0])
    np.testing.assert_allclose(a, [-0.6, -0.6, 0, 0, 2 / 3, 0.6, 1.0, 0, 0, 2 / 3], rtol=1e-6,
                               atol=1e-7)
    np.testing.assert_allclose(np.asarray(obs.other[0, 0]), [0, 0, 0, 0.6, 1.0, 2 / 3, 1.0],
                               rtol=1e-6, atol=1e-7)


def test_features_of_two_auvs_hand_computed():
    """Offsets and the other AUV's row between two AUVs (with one AUV they are always zero),
    and each target as the second AUV sees it, by hand: L = 10, speed scale 3, weight and
    power scale 5, energy scale 600, emergency scale 10, horizon 100 s, no current."""
    sc = make_scenario(auv_pos=[[2.0, 2.0], [6.0, 5.0]], auv_speed=[2.0, 1.5],
                       auv_power=[3.0, 4.0], auv_energy=[600.0, 300.0],
                       target_pos=[[5.0, 6.0], [1.0, 1.0]], target_weight=[4.0, 2.0],
                       target_emergency=[8.0, 5.0], eddy_center=[[0.0, 0.0]],
                       eddy_strength=[0.0])
    params = EnvParams(scenario=sc)
    _, state = reset(None, params)
    # Energy spent since the start: the features read what is left, not the initial energy.
    state = state.replace(auv_energy=jnp.array([450.0, 150.0]))
    obs = entity_observation(state, params)
    other = np.asarray(obs.other)
    # AUV 1 seen from AUV 0: offset (4, 3) / 10, distance 5 / 10, power 4 / 5, energy
    # 150 / 600, vmax 1.5 / 3, not itself; AUV 0 seen from AUV 1: the opposite offset.
    np.testing.assert_allclose(other[0, 1], [0.4, 0.3, 0.5, 0.8, 0.25, 0.5, 0.0], rtol=1e-6)
    np.testing.assert_allclose(other[1, 0], [-0.4, -0.3, 0.5, 0.6, 0.75, 2 / 3, 0.0], rtol=1e-6)
    np.testing.assert_allclose(other[1, 1], [0.0, 0.0, 0.0, 0.8, 0.25, 0.5, 1.0], atol=1e-7)
    np.testing.assert_allclose(np.asarray(obs.auv[1]),
                               [0.2, 0.0, 0, 0, 0.5, 0.8, 0.25, 0, 0, 0.5], rtol=1e-6, atol=1e-7)
    t = np.asarray(obs.target[1])
    # From AUV 1 at (6, 5): target 0 at offset (-1, 1), distance sqrt 2, reached at the
    # affordable 1.5 m/s (3.425 * 1.5^3 = 11.6 J <= 150) in sqrt(2) / 1.5 s; power 4 >= 4.
    np.testing.assert_allclose(
        t[0], [-0.1, 0.1, np.sqrt(2) / 10, 0.8, 0.8, 1, 1, 0, 0, np.sqrt(2) / 1.5 / 100, 1, 1],
        rtol=1e-5, atol=1e-7)
    # Target 1 at offset (-5, -4), distance sqrt 41; weight 2 / 5, emergency 5 / 10.
    np.testing.assert_allclose(
        t[1], [-0.5, -0.4, np.sqrt(41) / 10, 0.4, 0.5, 1, 1, 0, 0, np.sqrt(41) / 1.5 / 100, 1, 1],
        rtol=1e-5, atol=1e-7)
    # From AUV 0 (power 3), target 0 (weight 4) cannot be lifted alone, target 1 (2) can.
    np.testing.assert_array_equal(np.asarray(obs.target[0, :, 10]), [0.0, 1.0])


def test_affordable_speed_by_hand_at_each_boundary():
    """Full speed while ``k vmax^3 dt`` fits the energy, then ``slow_fraction`` of it, then
    0: k = 0.5, dt = 2, vmax = 2, slow 0.5 * 2 = 1, so full speed costs 8 J and slow 1 J."""
    from types import SimpleNamespace

    from apaa_jax.env.entities import _affordable_speed

    params = SimpleNamespace(drag=0.5, dt=2.0, slow_fraction=0.5)
    energy = jnp.array([8.0, 7.9, 1.0, 0.9, 100.0])
    got = _affordable_speed(jnp.full((5,), 2.0), energy, params)
    np.testing.assert_allclose(got, [2.0, 1.0, 1.0, 0.0, 2.0])


def test_features_with_current_decay_and_spent_energy_by_hand():
    """Mid-episode (step 10 of 50 at dt = 2 s: horizon 100 s, 80 s left), a decayed target,
    energy for the slow speed only (20 J: 3.425 * 2^3 * 2 = 54.8 J > 20 >= 3.425 * 1.4^3 * 2
    = 18.8 J, so 1.4 m/s is affordable), a velocity, and a current scale of 0.5. The current
    is given: (0.3, 1.3) at the AUV, so the line to target 0 gains 1.22 m/s and the line to
    target 1 loses 1.3, below the floor of a tenth of vmax (0.2 m/s); target 2 lies closer
    than a metre, target 3 under the AUV itself."""
    sc = make_scenario(auv_pos=[[2.0, 2.0]], auv_speed=[2.0], auv_power=[3.0], auv_energy=[600.0],
                       target_pos=[[5.0, 6.0], [2.0, 0.0], [2.3, 2.4], [2.0, 2.0]],
                       target_weight=[4.0, 2.0, 3.0, 1.0], target_emergency=[6.0, 5.0, 4.0, 2.0],
                       eddy_center=[[0.0, 0.0]],
                       eddy_strength=[0.0])
    params = EnvParams(scenario=sc, dt=2.0, max_steps=50, obs_current_scale=0.5)
    _, state = reset(None, params)
    state = state.replace(t=jnp.asarray(10, state.t.dtype), auv_energy=jnp.array([20.0]),
                          target_weight=jnp.array([1.0, 2.0, 3.0, 1.0]),
                          auv_vel=jnp.array([[0.6, -0.3]]))
    current = jnp.array([[0.3, 1.3], [-0.2, 0.1], [0.4, -0.3], [0.0, 0.0], [0.0, 0.0]])
    obs = entity_observation(state, params, current)
    # AUV: position, velocity / 3, vmax / 3, power / 5, energy / 600, current / 0.5, and the
    # affordable 1.4 m/s / 3.
    np.testing.assert_allclose(
        obs.auv[0], [-0.6, -0.6, 0.2, -0.1, 2 / 3, 0.6, 1 / 30, 0.6, 2.6, 1.4 / 3], rtol=1e-5)
    # Target 0: 25 steps (50 s) until it dissolves (w / (alpha w0) = 1 / 0.04), emergency
    # 6 * 1/4 = 1.5, eta 5 / (1.4 + 1.22) s. Target 1: 100 steps (200 s), eta 2 / 0.2 = 10 s.
    t = np.asarray(obs.target[0])
    np.testing.assert_allclose(
        t[0], [0.3, 0.4, 0.5, 0.2, 0.15, 0.5, 0.8, -0.4, 0.2, 5 / 2.62 / 100, 1, 1], rtol=1e-5)
    np.testing.assert_allclose(
        t[1], [0.0, -0.2, 0.2, 0.4, 0.5, 2.0, 0.8, 0.8, -0.6, 0.1, 1, 1], rtol=1e-5, atol=1e-7)
    # Target 2, 0.5 m away: the current along the line is still per metre of the line,
    # (0.3 * 0.3 + 1.3 * 0.4) / 0.5 = 1.22 m/s, so eta 0.5 / 2.62 s.
    np.testing.assert_allclose(
        t[2], [0.03, 0.04, 0.05, 0.6, 0.4, 2.0, 0.8, 0, 0, 0.5 / 2.62 / 100, 1, 1], rtol=1e-5,
        atol=1e-7)
    # Target 3 lies under the AUV: no line, so no current along it, and no time to reach it
    # (and no 0 / 0 anywhere).
    np.testing.assert_allclose(t[3], [0, 0, 0, 0.2, 0.2, 2.0, 0.8, 0, 0, 0, 1, 1], atol=1e-7)
    assert obs.auv_mask.dtype == bool and obs.target_mask.dtype == bool
    # Without a current given, the features read the field at the AUV and the targets at
    # the episode's time t * dt.
    # The field changes with time (a drifting eddy), so the time read matters.
    from apaa_jax.env.current import MovingEddies, current_at

    moving = params.replace(scenario=sc.replace(eddy_center=jnp.array([[4.0, 3.0]]),
                                                eddy_strength=jnp.array([2.0])),
                            current_model="moving_eddies",
                            current=MovingEddies(velocity=jnp.array([[0.1, -0.05]])))

    points = jnp.concatenate([state.auv_pos, state.target_pos], axis=0)
    want = entity_observation(state, moving, current_at(points, moving, jnp.float32(20.0)))
    got = entity_observation(state, moving)
    assert np.abs(np.asarray(got.auv[0, 7:9])).max() > 0.01  # the eddy is felt
    at_start = entity_observation(state, moving, current_at(points, moving, jnp.float32(0.0)))
    assert np.abs(np.asarray(got.auv - at_start.auv)).max() > 1e-3  # and it has moved
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want)):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)


def test_pad_entities_refuses_to_shrink():
    sc = make_scenario(auv_pos=[[2.0, 2.0]], auv_speed=[2.0], auv_power=[3.0], auv_energy=[600.0],
                       target_pos=[[5.0, 6.0], [1.0, 1.0]], target_weight=[4.0, 2.0],
                       target_emergency=[8.0, 5.0], eddy_center=[[0.0, 0.0]],
                       eddy_strength=[0.0])
    params = EnvParams(scenario=sc)
    _, state = reset(None, params)
    obs = entity_observation(state, params)
    with pytest.raises(ValueError, match="cannot pad a 1x2 observation down to 1x1"):
        pad_entities(obs, 1, 1)
    # Padding to the same size, or in one of the two counts only, is allowed.
    for same in (pad_entities(obs, 1, 2), pad_entities(obs, 1, 3), pad_entities(obs, 2, 2)):
        assert same.auv_mask[0] and same.target_mask[:2].all()
    for a, b in zip(jax.tree.leaves(pad_entities(obs, 1, 2)), jax.tree.leaves(obs)):
        np.testing.assert_array_equal(a, b)
    padded = pad_entities(obs, 3, 4)
    assert padded.auv.shape[0] == 3 and padded.target.shape[:2] == (3, 4)
    np.testing.assert_array_equal(padded.auv_mask, [True, False, False])
    np.testing.assert_array_equal(padded.target_mask, [True, True, False, False])


def test_masked_attention_hand_computed():
    q = jnp.array([[[1.0]]])  # one query, one head, d = 1
    k = jnp.array([[[[0.0]], [[jnp.log(3.0)]], [[5.0]]]])
    v = jnp.array([[[[1.0]], [[5.0]], [[100.0]]]])
    mask = jnp.array([[True, True, False]])
    # softmax over logits (0, log 3) = (1/4, 3/4): 1/4 + 15/4 = 4; the masked key is ignored.
    np.testing.assert_allclose(np.asarray(masked_attention(q, k, v, mask))[0, 0, 0], 4.0,
                               rtol=1e-6)
    assert float(masked_attention(q, k, v, jnp.zeros((1, 3), bool))[0, 0, 0]) == 0.0


def test_masked_attention_scales_by_the_head_width_and_keeps_heads_apart():
    # d = 4 per head, H = 2 heads: logits are q . k / sqrt(4). Key 1 is ln 3 / 2 in every
    # component, so q . k = 2 ln 3 and the logit is ln 3: weights (1/4, 3/4) in both heads.
    q = jnp.ones((1, 2, 4))
    k = jnp.stack([jnp.zeros((2, 4)), jnp.full((2, 4), jnp.log(3.0) / 2)])[None]
    v = jnp.array([[[1.0, 2.0], [5.0, 6.0]]])[..., None] * jnp.ones((1, 2, 2, 4))
    out = np.asarray(masked_attention(q, k, v, jnp.array([[True, True]])))
    # Head 0: 1/4 + 15/4 = 4; head 1: 2/4 + 18/4 = 5; the same in every component.
    np.testing.assert_allclose(out, np.broadcast_to([[[4.0], [5.0]]], (1, 2, 4)), rtol=1e-6)


def _permute_targets(state, params, perm):
    sc = params.scenario
    sc = sc.replace(target_pos=sc.target_pos[perm], target_weight=sc.target_weight[perm],
                    target_emergency=sc.target_emergency[perm])
    state = state.replace(target_pos=state.target_pos[perm],
                          target_weight=state.target_weight[perm], completed=state.completed[perm])
    return state, params.replace(scenario=sc)


def _permute_auvs(state, params, perm):
    sc = params.scenario
    sc = sc.replace(auv_pos=sc.auv_pos[perm], auv_speed=sc.auv_speed[perm],
                    auv_power=sc.auv_power[perm], auv_energy=sc.auv_energy[perm])
    state = state.replace(auv_pos=state.auv_pos[perm], auv_vel=state.auv_vel[perm],
                          auv_energy=state.auv_energy[perm])
    return state, params.replace(scenario=sc)


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 10_000), perm_seed=st.integers(0, 10_000))
def test_permuting_targets_permutes_outputs(net_params, seed, perm_seed):
    state, params = _midgame(3, 5, seed)
    perm = np.random.default_rng(perm_seed).permutation(5)
    logits, value = _apply(net_params[0], _obs(state, params))
    p_logits, p_value = _apply(net_params[0], _obs(*_permute_targets(state, params, perm)))
    np.testing.assert_allclose(p_logits[:, 1:], logits[:, 1:][:, perm], rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(p_logits[:, 0], logits[:, 0], rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(p_value, value, rtol=1e-4, atol=1e-4)
    m_logits, _ = _apply_motion(net_params[1], _obs(state, params))
    pm_logits, _ = _apply_motion(net_params[1], _obs(*_permute_targets(state, params, perm)))
    np.testing.assert_allclose(pm_logits, m_logits, rtol=1e-4, atol=1e-4)


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 10_000), perm_seed=st.integers(0, 10_000))
def test_permuting_auvs_permutes_outputs(net_params, seed, perm_seed):
    state, params = _midgame(3, 5, seed)
    perm = np.random.default_rng(perm_seed).permutation(3)
    logits, value = _apply(net_params[0], _obs(state, params))
    p_logits, p_value = _apply(net_params[0], _obs(*_permute_auvs(state, params, perm)))
    np.testing.assert_allclose(p_logits, logits[perm], rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(p_value, value[perm], rtol=1e-4, atol=1e-4)


def test_masked_targets_are_never_chosen(net_params):
    params = paper_params()
    _, state = reset(None, params)
    # Close targets 0 and 3: one salvaged, one dissolved.
    state = state.replace(completed=state.completed.at[0].set(True),
                          target_weight=state.target_weight.at[3].set(0.0))
    obs = entity_observation(state, params)
    logits, _ = NET.apply(net_params[0], obs)
    assert np.all(np.asarray(logits[:, 1 + 0]) == NEG_INF)
    assert np.all(np.asarray(logits[:, 1 + 3]) == NEG_INF)
    probs = jax.nn.softmax(logits, axis=-1)
    assert np.all(np.asarray(probs[:, [1, 4]]) == 0.0)
    draws = jax.random.categorical(jax.random.PRNGKey(0), logits, shape=(4000, 3))
    assert not np.isin(np.asarray(draws), [1, 4]).any()


def test_same_parameters_run_at_2x3_and_8x12(net_params):
    for n_u, n_m in ((2, 3), (8, 12)):
        params = random_params(jax.random.PRNGKey(3),
                               RandomScenarioConfig(num_auvs=n_u, num_targets=n_m))
        _, state = reset(None, params)
        obs = _obs(state, params)
        logits, value = _apply(net_params[0], obs)
        assert logits.shape == (n_u, 1 + n_m) and value.shape == (n_u,)
        assert np.all(np.isfinite(np.asarray(value))) and np.all(np.isfinite(np.asarray(logits)))
        m_logits, _ = _apply_motion(net_params[1], obs)
        assert m_logits.shape == (n_u, 17)


def test_padding_changes_nothing_real(net_params):
    state, params = _midgame(3, 5, 4)
    obs = entity_observation(state, params)
    logits, value = NET.apply(net_params[0], obs)
    p_logits, p_value = NET.apply(net_params[0], pad_entities(obs, 6, 10))
    np.testing.assert_allclose(p_logits[:3, :6], logits, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(p_value[:3], value, rtol=1e-5, atol=1e-5)
    assert np.all(np.asarray(p_logits[:3, 6:]) == NEG_INF)
    with pytest.raises(ValueError, match="cannot pad"):
        pad_entities(obs, 2, 5)


def test_macro_actions_reproduce_coalition_steering():
    """Macro actions of the coalition plan give exactly the coalition policy's actions, at
    every step of whole episodes on random scenarios."""

    def macro_coalition(key, state, params):
        del key
        return macro_to_motion(state, params, macro_from_targets(coalition_plan(state, params)))

    keys = jax.random.split(jax.random.PRNGKey(7), 6)
    batch = jax.vmap(lambda k: random_params(k, RandomScenarioConfig(num_auvs=3, num_targets=5)))(keys)

    @jax.jit
    def both(p):
        _, _, a = rollout(jax.random.PRNGKey(0), p, coalition_policy)
        _, _, b = rollout(jax.random.PRNGKey(0), p, macro_coalition)
        return a.actions, b.actions, a.valid

    a, b, valid = jax.vmap(both)(batch)
    assert np.asarray(valid).sum() > 50
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_macro_target_and_stay_match_steer():
    params = paper_params()
    _, state = reset(None, params)
    macro = jnp.array([0, 3, 5])  # AUV 0 stays, AUV 1 -> target 2, AUV 2 -> target 4
    got = np.asarray(macro_to_motion(state, params, macro))
    goal = next_target_pos(state, params)[jnp.array([0, 2, 4])]
    want = np.asarray(steer(state, params, goal, has_goal=jnp.array([False, True, True])))
    np.testing.assert_array_equal(got, want)
    assert got[0] == 0
    # A closed target is not pursued: the AUV stays.
    closed = state.replace(completed=state.completed.at[2].set(True))
    assert int(macro_to_motion(closed, params, macro)[1]) == 0
