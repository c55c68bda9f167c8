"""PPO-Clip pieces (docs/training.md) on hand-computed tiny arrays."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from apaa_jax.learners import replay_buffer as rb
from apaa_jax.learners.ppo import (
    PPO,
    ActorCritic,
    clipped_surrogate_loss,
    entropy,
    gae_advantages,
    make_ppo,
    masked_mean,
    value_loss,
)
from apaa_jax.training.config import TrainConfig
from tests.trees import trees_close

REWARDS = [1.0, 0.0, 2.0, 1.0]
VALUES = [0.5, 1.0, 0.0, 2.0]
NEXT_VALUES = [1.0, 0.0, 2.0, 3.0]
LAM = 0.5


def _hand_gae(discount_last):
    # delta_t = r_t + d_t V(s_{t+1}) - V(s_t), written out with literal numbers.
    d0 = 1.0 + 0.9 * 1.0 - 0.5  # 1.4
    d1 = 0.0 + 0.9 * 0.0 - 1.0  # -1.0
    d2 = 2.0 + 0.9 * 2.0 - 0.0  # 3.8
    d3 = 1.0 + discount_last * 3.0 - 2.0
    a3 = d3
    a2 = d2 + 0.9 * 0.5 * a3
    a1 = d1 + 0.9 * 0.5 * a2
    a0 = d0 + 0.9 * 0.5 * a1
    return np.array([a0, a1, a2, a3])


def test_gae_terminal_by_hand():
    adv, ret = gae_advantages(
        jnp.array(REWARDS), jnp.array(VALUES), jnp.array(NEXT_VALUES),
        jnp.array([0.9, 0.9, 0.9, 0.0]), jnp.ones(4, bool), LAM,
    )
    expected = np.array([1.628375, 0.5075, 3.35, -1.0])
    np.testing.assert_allclose(adv, expected, rtol=1e-6)
    np.testing.assert_allclose(ret, expected + np.array(VALUES), rtol=1e-6)


def test_gae_truncated_bootstraps_from_next_value():
    adv, _ = gae_advantages(
        jnp.array(REWARDS), jnp.array(VALUES), jnp.array(NEXT_VALUES),
        jnp.array([0.9, 0.9, 0.9, 0.9]), jnp.ones(4, bool), LAM,
    )
    # Last step: 1 + 0.9 * V(s_4) - 2 = 1 + 0.9 * 3 - 2 = 1.7.
    expected = np.array([1.8744125, 1.05425, 4.565, 1.7])
    np.testing.assert_allclose(adv, expected, rtol=1e-6)


@pytest.mark.parametrize("discount_last", [0.0, 0.9])
def test_gae_invalid_steps_are_zero_and_do_not_leak(discount_last):
    # Two junk steps after the episode ended, with large rewards and a non-zero discount.
    rewards = jnp.array([*REWARDS, 100.0, -50.0])
    values = jnp.array([*VALUES, 7.0, 9.0])
    next_values = jnp.array([*NEXT_VALUES, 11.0, 13.0])
    discounts = jnp.array([0.9, 0.9, 0.9, discount_last, 0.9, 0.9])
    valid = jnp.array([True, True, True, True, False, False])
    adv, _ = gae_advantages(rewards, values, next_values, discounts, valid, LAM)
    np.testing.assert_allclose(adv[:4], _hand_gae(discount_last), rtol=1e-6)
    np.testing.assert_array_equal(adv[4:], 0.0)


def test_gae_trailing_axes_and_vmap_match_loop():
    key = jax.random.PRNGKey(0)
    k = jax.random.split(key, 4)
    b, t, n = 3, 5, 2
    rewards = jax.random.normal(k[0], (b, t, n))
    values = jax.random.normal(k[1], (b, t, n))
    next_values = jax.random.normal(k[2], (b, t, n))
    discounts = jnp.where(jax.random.uniform(k[3], (b, t, n)) < 0.3, 0.0, 0.99)
    valid = jnp.array([[1, 1, 1, 1, 1], [1, 1, 1, 0, 0], [1, 0, 0, 0, 0]], bool)
    vm_adv, vm_ret = jax.vmap(gae_advantages, in_axes=(0, 0, 0, 0, 0, None))(
        rewards, values, next_values, discounts, valid, 0.95
    )
    gae = jax.jit(gae_advantages)
    for i in range(b):
        for j in range(n):
            adv, ret = gae(
                rewards[i, :, j], values[i, :, j], next_values[i, :, j], discounts[i, :, j],
                valid[i], 0.95,
            )
            np.testing.assert_allclose(vm_adv[i, :, j], adv, rtol=1e-5, atol=1e-6)
            np.testing.assert_allclose(vm_ret[i, :, j], ret, rtol=1e-5, atol=1e-6)


def test_clipped_surrogate_by_hand():
    ratio = jnp.array([1.5, 0.5, 1.1, 0.5, 1.5, 2.0])
    adv = jnp.array([1.0, -1.0, 1.0, 1.0, -1.0, 5.0])
    mask = jnp.array([1.0, 1.0, 1.0, 1.0, 1.0, 0.0])
    # min(r A, clip(r) A): 1.2, -0.8, 1.1, 0.5, -1.5 (last masked) -> mean 0.1.
    loss = clipped_surrogate_loss(jnp.log(ratio), jnp.zeros(6), adv, 0.2, mask)
    np.testing.assert_allclose(loss, -(1.2 - 0.8 + 1.1 + 0.5 - 1.5) / 5, rtol=1e-6)
    np.testing.assert_allclose(loss, -0.1, rtol=1e-5)


def test_value_loss_and_entropy_by_hand():
    v = jnp.array([1.0, 2.0, 3.0])
    ret = jnp.array([0.0, 2.0, 5.0])
    np.testing.assert_allclose(value_loss(v, ret, jnp.array([1.0, 1.0, 0.0])), 0.25, rtol=1e-6)
    np.testing.assert_allclose(entropy(jnp.zeros(17)), math.log(17), rtol=1e-6)
    np.testing.assert_allclose(entropy(jnp.zeros((2, 2))), [math.log(2)] * 2, rtol=1e-6)
    np.testing.assert_allclose(entropy(jnp.array([0.0, -1e9, -1e9])), 0.0, atol=1e-6)
    np.testing.assert_allclose(masked_mean(jnp.ones(3), jnp.zeros(3)), 0.0)


def test_make_ppo_defaults_and_network_shapes():
    ppo = make_ppo(TrainConfig(algo="ppo"), obs_dim=6, num_actions=17)
    assert (ppo.gamma, ppo.lam, ppo.clip, ppo.epochs, ppo.minibatches) == (0.99, 0.95, 0.2, 4, 4)
    assert (ppo.ent_coef, ppo.vf_coef) == (0.01, 0.5)
    assert ppo.network == ActorCritic(num_actions=17, hidden=64, layers=2)
    state = jax.eval_shape(ppo.init, jax.random.PRNGKey(0))
    p = state.params["params"]
    assert set(p) == {"actor", "critic"}
    assert p["actor"]["Dense_0"]["kernel"].shape == (6, 64)
    assert p["actor"]["Dense_1"]["kernel"].shape == (64, 64)
    assert p["actor"]["Dense_2"]["kernel"].shape == (64, 17)
    assert p["critic"]["Dense_2"]["kernel"].shape == (64, 1)
    assert "Dense_3" not in p["actor"]
    logits, value = jax.eval_shape(ppo.apply, state.params, jnp.zeros((3, 6)))
    assert logits.shape == (3, 17) and value.shape == (3,)
    # A caller may give another observation width (the adapters' wrapped observations).
    wide = jax.eval_shape(lambda k: ppo.init(k, obs_dim=9), jax.random.PRNGKey(0))
    assert wide.params["params"]["actor"]["Dense_0"]["kernel"].shape == (9, 64)


def test_make_ppo_passes_its_fields_and_lr_through():
    cfg = TrainConfig(algo="ppo", gamma=0.8, ppo_lambda=0.7, ppo_clip=0.3, ppo_epochs=3,
                      ppo_minibatches=2, ppo_ent_coef=0.05, ppo_vf_coef=0.25,
                      ppo_max_grad_norm=1e6, lr=0.1, hidden=8, layers=1)
    ppo = make_ppo(cfg, obs_dim=2, num_actions=3)
    assert (ppo.gamma, ppo.lam, ppo.clip, ppo.epochs, ppo.minibatches, ppo.ent_coef,
            ppo.vf_coef) == (0.8, 0.7, 0.3, 3, 2, 0.05, 0.25)
    # Adam's first step on a unit gradient is lr in size (the clip norm is far above it).
    params = {"w": jnp.zeros((4,))}
    upd, _ = ppo.optimizer.update({"w": jnp.ones((4,))}, ppo.optimizer.init(params), params)
    np.testing.assert_allclose(upd["w"], -0.1 * np.ones(4), rtol=1e-5)


def _ppo(**kw):
    cfg = TrainConfig(algo="ppo", hidden=16, layers=2, **kw)
    return make_ppo(cfg, obs_dim=4, num_actions=17)


PPO_SMALL = _ppo()
_init = jax.jit(PPO_SMALL.init)


def test_act_and_greedy():
    ppo = PPO_SMALL
    state = _init(jax.random.PRNGKey(0))
    obs = jnp.asarray(np.random.default_rng(0).normal(size=(3, 4)), jnp.float32)
    logits, _ = ppo.apply(state.params, obs)
    actions = jax.jit(ppo.act)(state, jax.random.PRNGKey(1), obs)
    assert actions.shape == (3,) and actions.dtype == jnp.int32
    assert np.all((actions >= 0) & (actions < 17))
    np.testing.assert_array_equal(jax.jit(ppo.greedy)(state, obs), jnp.argmax(logits, -1))


def _random_batch(seed, e, t, n_u, obs_dim=4):
    """Random ``(E, T, N_u)`` transitions (numpy, so no compilation) and ragged ``valid``."""
    rng = np.random.default_rng(seed)
    trans = rb.Transition(
        obs=jnp.asarray(rng.normal(size=(e, t, n_u, obs_dim)), jnp.float32),
        action=jnp.asarray(rng.integers(0, 17, (e, t, n_u)), jnp.int32),
        reward=jnp.asarray(rng.normal(size=(e, t, n_u)), jnp.float32),
        next_obs=jnp.asarray(rng.normal(size=(e, t, n_u, obs_dim)), jnp.float32),
        discount=jnp.asarray(np.where(rng.uniform(size=(e, t, n_u)) < 0.2, 0.0, 0.99), jnp.float32),
    )
    lengths = np.arange(e) % t + 1
    valid = jnp.asarray(np.arange(t)[None, :] < lengths[:, None])
    return trans, valid


def test_prepare_matches_per_trajectory_gae_and_normalises_over_valid_entries():
    ppo = PPO_SMALL
    state = _init(jax.random.PRNGKey(0))
    e, t, n_u = 4, 3, 2
    trans, valid = _random_batch(1, e, t, n_u)
    logp_old, values, adv, returns, mask = jax.jit(ppo.prepare)(state.params, trans, valid)
    assert mask.shape == (e, t, n_u)
    np.testing.assert_array_equal(mask, jnp.broadcast_to(valid[..., None], (e, t, n_u)))
    logits, v = ppo.apply(state.params, trans.obs)
    _, nv = ppo.apply(state.params, trans.next_obs)
    logp = jnp.take_along_axis(jax.nn.log_softmax(logits), trans.action[..., None], -1)[..., 0]
    np.testing.assert_allclose(logp_old, logp, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(values, v, rtol=1e-5, atol=1e-6)
    raw = np.zeros((e, t, n_u))
    for i in range(e):
        for j in range(n_u):
            a, r = gae_advantages(
                trans.reward[i, :, j], v[i, :, j], nv[i, :, j], trans.discount[i, :, j],
                valid[i], ppo.lam,
            )
            raw[i, :, j] = a
            np.testing.assert_allclose(returns[i, :, j], r, rtol=1e-5, atol=1e-6)
    ok = np.asarray(mask) > 0
    expected = np.where(ok, (raw - raw[ok].mean()) / (raw[ok].std() + 1e-8), 0.0)
    np.testing.assert_allclose(adv, expected, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(masked_mean(adv, mask), 0.0, atol=1e-6)
    np.testing.assert_allclose(masked_mean(adv**2, mask), 1.0, rtol=1e-4)


def _five_rows():
    """PPO_SMALL's initial state on five random observations: the actions taken, their
    log-probabilities, the logits and values."""
    state = _init(jax.random.PRNGKey(0))
    obs = jax.random.normal(jax.random.PRNGKey(1), (5, 4))
    actions = jnp.array([0, 3, 16, 3, 7])
    logits, values = PPO_SMALL.apply(state.params, obs)
    logp = jax.nn.log_softmax(logits)[jnp.arange(5), actions]
    return state, obs, actions, logits, values, logp


def test_loss_at_old_policy():
    ppo = PPO_SMALL
    state, obs, actions, logits, values, logp = _five_rows()
    adv = jnp.array([1.0, -2.0, 0.5, 3.0, 100.0])
    ret = values + jnp.array([1.0, 0.0, -1.0, 2.0, 100.0])
    mask = jnp.array([1.0, 1.0, 1.0, 1.0, 0.0])
    total, m = jax.jit(ppo.loss)(state.params, obs, actions, logp, adv, ret, mask)
    ent = jnp.mean(entropy(logits)[:4])
    # ratio 1: policy loss -mean(A); value loss 0.5 mean(1, 0, 1, 4).
    np.testing.assert_allclose(m["policy_loss"], -(1.0 - 2.0 + 0.5 + 3.0) / 4, rtol=1e-5)
    np.testing.assert_allclose(m["value_loss"], 0.75, rtol=1e-5)
    np.testing.assert_allclose(total, -0.625 + 0.5 * 0.75 - 0.01 * ent, rtol=1e-5)
    np.testing.assert_allclose(m["approx_kl"], 0.0, atol=1e-6)


def test_loss_diagnostics_by_hand():
    """approx_kl = mean(r - 1 - log r) and clip_frac = share of |r - 1| > clip over the valid
    rows, for ratios r = 2, 1/2, 1, e^0.1 (and a masked row of ratio 10)."""
    ppo = PPO_SMALL
    state, obs, actions, logits, values, logp = _five_rows()
    log_ratio = jnp.log(jnp.array([2.0, 0.5, 1.0, np.exp(0.1), 10.0]))
    log_ratio = log_ratio.at[2].set(0.0)  # exactly 1
    mask = jnp.array([1.0, 1.0, 1.0, 1.0, 0.0])

    def diagnostics(learner):
        # The old log-probs are the loss's own ones, computed in the same program, so the
        # ratio-1 row is exactly 1 whatever rounding the compiler picks.
        def f(params):
            now = learner.apply(params, obs)[0]
            logp_now = jax.nn.log_softmax(now)[jnp.arange(5), actions]
            return learner.loss(params, obs, actions, logp_now - log_ratio, jnp.ones(5), values,
                                mask)[1]
        return jax.jit(f)(state.params)

    m = diagnostics(ppo)
    kl = ((2 - 1 - np.log(2)) + (0.5 - 1 + np.log(2)) + 0.0 + (np.exp(0.1) - 1.1)) / 4
    np.testing.assert_allclose(m["approx_kl"], kl, rtol=1e-4)
    np.testing.assert_allclose(m["clip_frac"], 2 / 4)  # |1|, |-0.5| > 0.2; 0, 0.105 not
    # At clip 0 the ratio-1 row is not clipped (strictly greater): 3 of 4.
    np.testing.assert_allclose(diagnostics(dataclasses.replace(ppo, clip=0.0))["clip_frac"], 3 / 4)


def test_update_jit_vmap_over_seeds_changes_params():
    ppo = PPO_SMALL
    seeds = 3
    stack = lambda *xs: jnp.stack(xs)  # noqa: E731
    states = jax.tree.map(stack, *[_init(jax.random.PRNGKey(s)) for s in range(seeds)])
    # 2 * 3 * 3 = 18 rows: padded to 20 for 4 minibatches.
    trans, valid = jax.tree.map(stack, *[_random_batch(s, 2, 3, 3) for s in range(seeds)])
    update = jax.jit(jax.vmap(ppo.update))
    new, metrics = update(states, jax.random.split(jax.random.PRNGKey(1), seeds), trans, valid)
    for name in ("loss", "policy_loss", "value_loss", "entropy", "approx_kl", "clip_frac"):
        assert metrics[name].shape == (seeds,)
        assert np.all(np.isfinite(metrics[name]))
    for s in range(seeds):
        for old, upd in zip(
            jax.tree.leaves(jax.tree.map(lambda x, s=s: x[s], states.params)),
            jax.tree.leaves(jax.tree.map(lambda x, s=s: x[s], new.params)),
        ):
            assert not np.allclose(old, upd)


def test_update_ignores_invalid_rows():
    ppo = PPO_SMALL
    state = _init(jax.random.PRNGKey(0))
    trans, valid = _random_batch(1, 4, 3, 2)
    junk = ~valid[..., None]
    corrupt = trans.replace(
        obs=jnp.where(junk[..., None], 5.0, trans.obs),
        action=jnp.where(junk, 3, trans.action),
        reward=jnp.where(junk, 50.0, trans.reward),
        next_obs=jnp.where(junk[..., None], -5.0, trans.next_obs),
        discount=jnp.where(junk, 0.99, trans.discount),
    )
    update = jax.jit(ppo.update)
    key = jax.random.PRNGKey(2)
    a, _ = update(state, key, trans, valid)
    b, _ = update(state, key, corrupt, valid)
    for x, y in zip(jax.tree.leaves(a.params), jax.tree.leaves(b.params)):
        np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-7)


def test_bandit_updates_raise_probability_of_rewarded_action():
    ppo: PPO = PPO_SMALL
    e, n_u = 16, 4
    obs = jnp.ones((e, 1, n_u, 4))

    def iteration(state, key):
        k_act, k_upd = jax.random.split(key)
        actions = jax.vmap(ppo.act, in_axes=(None, 0, 0))(
            state, jax.random.split(k_act, e), obs[:, 0]
        )[:, None]
        trans = rb.Transition(
            obs=obs,
            action=actions,
            reward=(actions == 3).astype(jnp.float32),
            next_obs=obs,
            discount=jnp.zeros((e, 1, n_u)),  # single-step episodes: terminal
        )
        state, _ = ppo.update(state, k_upd, trans, jnp.ones((e, 1), bool))
        return state, None

    def prob3(state):
        logits, _ = ppo.apply(state.params, obs[0, 0, 0])
        return jax.nn.softmax(logits)[3]

    state = _init(jax.random.PRNGKey(0))
    before = prob3(state)
    state, _ = jax.jit(lambda s, k: jax.lax.scan(iteration, s, k))(
        state, jax.random.split(jax.random.PRNGKey(1), 15)
    )
    after = prob3(state)
    assert before < 0.2 and after > 0.5, (before, after)
    assert int(ppo.greedy(state, obs[0, 0])[0]) == 3


def test_ppo_agent_trains_in_the_shared_loop():
    """``algo='ppo'``: the on-policy agent runs in the same compiled iteration as DDQN."""
    from apaa_jax.env import paper_params
    from apaa_jax.training.config import TrainConfig
    from apaa_jax.training.make_train import make_train

    cfg = TrainConfig(algo="ppo", episodes=4, num_envs=2)
    train = make_train(cfg, paper_params())
    init = train.init(jax.random.PRNGKey(0))
    final, out = jax.jit(train.train)(jax.random.PRNGKey(0))
    # init ran op by op, final's own init inside the jitted train: two programs, so "moved"
    # means outside the cross-program tolerance (a last-bit difference is not a move).
    moved = jax.tree.map(lambda a, b: not trees_close(a, b), init.agent.params, final.agent.params)
    assert all(jax.tree.leaves(moved))
    assert out["epsilon"].shape == (2, 2) and float(out["epsilon"].max()) == 0.0
    assert int(final.episodes) == 4
    ev = train.evaluate(final.agent)
    assert np.isfinite(float(ev.metrics.tcr))
