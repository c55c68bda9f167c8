"""rlax as an independent oracle for the learners' double-Q targets and GAE.

rlax's conventions: a transition is ``(q_tm1, a_tm1, r_t, discount_t, q_t)``, and a
sequence of ``k`` steps has ``k`` rewards and discounts but ``k + 1`` values. Ours stores one
``V(next_obs_t)`` per step instead (``next_values``) and pads every episode to ``T`` steps
with a ``valid`` mask, so each comparison builds rlax's view of the same data. Shapes are
fixed so each jitted function compiles once for all hypothesis examples.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import rlax
from hypothesis import given, settings
from hypothesis import strategies as st

from apaa_jax.learners import replay_buffer as rb
from apaa_jax.learners.ddqn import DDQN, make_optimizer
from apaa_jax.learners.losses import batched_double_q_td_error, double_q_td_error, l2_loss
from apaa_jax.learners.networks import MLP
from apaa_jax.learners.ppo import gae_advantages

B, A = 16, 5  # transitions per batch, actions
T, N = 8, 3  # padded episode length, agents
GAMMA = 0.9

OURS_TD = jax.jit(batched_double_q_td_error)
RLAX_TD = jax.jit(jax.vmap(rlax.double_q_learning))
OURS_GAE = jax.jit(gae_advantages)


@jax.jit
def _rlax_gae(rewards, discounts, values_k1, lam):
    """rlax's advantages and lambda-returns for each agent (trailing axis) of one sequence;
    ``lam`` a scalar or one per step and agent."""
    lam = jnp.broadcast_to(lam, rewards.shape)
    adv = jax.vmap(rlax.truncated_generalized_advantage_estimation, in_axes=(1, 1, 1, 1),
                   out_axes=1)(rewards, discounts, lam, values_k1)
    ret = jax.vmap(rlax.lambda_returns, in_axes=(1, 1, 1, 1), out_axes=1)(
        rewards, discounts, values_k1[1:], lam)
    return adv, ret


def _floats(rng, shape, scale=3.0):
    return jnp.asarray(rng.normal(size=shape) * scale, jnp.float32)


# ------------------------------------------------------------------------------ double Q


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), terminal_share=st.floats(0.0, 1.0))
def test_double_q_td_error_matches_rlax(seed, terminal_share):
    rng = np.random.default_rng(seed)
    q_tm1, q_t_value, q_t_selector = (_floats(rng, (B, A)) for _ in range(3))
    a_tm1 = jnp.asarray(rng.integers(0, A, B), jnp.int32)
    r_t = _floats(rng, (B,))
    # Terminal steps carry discount 0, the others gamma (truncation keeps gamma).
    discount_t = jnp.where(jnp.asarray(rng.random(B) < terminal_share), 0.0, GAMMA)
    args = (q_tm1, a_tm1, r_t, discount_t, q_t_value, q_t_selector)
    np.testing.assert_allclose(OURS_TD(*args), RLAX_TD(*args), rtol=1e-6, atol=1e-5)


def test_double_q_selects_with_online_and_values_with_target():
    # The two networks disagree on the best next action: the selector's choice (index 2) is
    # valued by the target network (q_t_value[2] = 4), not the target's own maximum (7).
    args = (jnp.array([1.0, 2.0, 0.0]), 1, 0.5, GAMMA, jnp.array([7.0, 0.0, 4.0]),
            jnp.array([0.0, 1.0, 3.0]))
    ours = double_q_td_error(*args)
    assert ours == pytest.approx(float(rlax.double_q_learning(*args)))
    assert ours == pytest.approx(0.5 + GAMMA * 4.0 - 2.0)
    # At termination the bootstrap vanishes: the target is the reward alone.
    done = args[:3] + (0.0,) + args[4:]
    assert double_q_td_error(*done) == pytest.approx(float(rlax.double_q_learning(*done)))
    assert double_q_td_error(*done) == pytest.approx(0.5 - 2.0)


def test_ddqn_loss_and_gradient_match_rlax():
    """The learner's loss (mean 0.5 td^2, optionally importance-weighted) and its gradient:
    the target is held fixed (rlax's ``stop_target_gradients``), also through the selector,
    which is the online network."""
    obs_dim = 4
    net = MLP(outputs=A, hidden=8, layers=1)
    ddqn = DDQN(network=net, optimizer=make_optimizer(1e-3, 0.0), obs_dim=obs_dim,
                num_actions=A, batch_size=B, gamma=GAMMA, buffer_size=32, target_period=1,
                eps0=1.0, eps_decay=0.9, updates_per_round=1)
    rng = np.random.default_rng(1)
    batch = rb.Transition(  # numpy: constants of the one compiled program below
        obs=rng.normal(size=(B, obs_dim)).astype(np.float32),
        action=rng.integers(0, A, B).astype(np.int32),
        reward=(3 * rng.normal(size=B)).astype(np.float32),
        next_obs=rng.normal(size=(B, obs_dim)).astype(np.float32),
        discount=np.where(rng.random(B) < 0.3, 0.0, GAMMA).astype(np.float32))
    weights = rng.random(B).astype(np.float32)

    @jax.jit
    def pairs():
        """(ours, rlax's) (loss, gradient) unweighted and weighted, in one program."""
        params = net.init(jax.random.PRNGKey(0), jnp.zeros((obs_dim,)))
        target_params = net.init(jax.random.PRNGKey(1), jnp.zeros((obs_dim,)))

        def rlax_loss(p, w):
            td = jax.vmap(rlax.double_q_learning)(
                net.apply(p, batch.obs), batch.action, batch.reward, batch.discount,
                net.apply(target_params, batch.next_obs), net.apply(p, batch.next_obs))
            return jnp.mean(w * rlax.l2_loss(td))

        ref = jax.value_and_grad(rlax_loss)
        unweighted = jax.value_and_grad(lambda p: ddqn.loss(p, target_params, batch)[0])
        weighted = jax.value_and_grad(lambda p: ddqn.loss(p, target_params, batch, weights)[0])
        return ((unweighted(params), ref(params, jnp.ones(B))),
                (weighted(params), ref(params, weights)))

    pairs = jax.device_get(pairs())
    for (l_ours, g_ours), (l_ref, g_ref) in pairs:
        np.testing.assert_allclose(l_ours, l_ref, rtol=1e-6)
        for a, b in zip(jax.tree.leaves(g_ours), jax.tree.leaves(g_ref)):
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7)
    x = np.arange(3.0)
    np.testing.assert_allclose(l2_loss(x), rlax.l2_loss(x))


# --------------------------------------------------------------------------------- GAE


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), length=st.integers(1, T), terminal=st.booleans(),
       lam=st.floats(0.0, 1.0))
def test_gae_matches_rlax_on_one_padded_episode(seed, length, terminal, lam):
    """One episode of ``length`` valid steps padded to ``T``, per agent.

    Ours reads ``next_values[t] = V(s_{t+1})``, which inside an episode is ``values[t+1]``;
    at the last valid step it is the bootstrap ``V(s_L)``. A terminated episode ends with
    discount 0 (no bootstrap), a truncated one keeps gamma (bootstraps ``V(s_L)``). The
    padding holds garbage that must not leak into the valid steps; there ours gives 0.
    """
    # Inputs in numpy, so the only compiled programs are the two GAEs (fixed shapes).
    rng = np.random.default_rng(seed)
    rewards, values = (3 * rng.normal(size=(2, T, N))).astype(np.float32)
    bootstrap = (3 * rng.normal(size=N)).astype(np.float32)
    next_values = np.concatenate([values[1:], bootstrap[None]])
    next_values[length - 1] = bootstrap
    discounts = rng.random((T, N)).astype(np.float32)  # garbage in the padding
    discounts[:length] = GAMMA
    discounts[length - 1] = 0.0 if terminal else GAMMA
    valid = np.arange(T) < length

    adv, ret = jax.device_get(OURS_GAE(rewards, values, next_values, discounts, valid, lam))

    # rlax's view at fixed shapes: values_k1[L] is the bootstrap V(s_L), and lambda_t = 0 at
    # the last valid step stops the padding's advantages flowing back.
    values_k1 = np.concatenate([values, bootstrap[None]])
    values_k1[length] = bootstrap
    lam_t = np.where(np.arange(T)[:, None] < length - 1, lam, 0.0) * np.ones((T, N))
    ref_adv, ref_ret = jax.device_get(_rlax_gae(rewards, discounts, values_k1,
                                                lam_t.astype(np.float32)))
    ref_adv, ref_ret = ref_adv[:length], ref_ret[:length]
    np.testing.assert_allclose(adv[:length], ref_adv, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(ret[:length], ref_ret, rtol=1e-5, atol=1e-4)
    np.testing.assert_array_equal(adv[length:], 0.0)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), done_share=st.floats(0.0, 1.0), lam=st.floats(0.0, 1.0))
def test_gae_matches_rlax_with_any_discounts(seed, done_share, lam):
    """Per-step discounts anywhere in [0, 1], zeros included (an episode boundary inside the
    sequence: nothing flows back across it), with contiguous values as rlax assumes."""
    rng = np.random.default_rng(seed)
    rewards = _floats(rng, (T, N))
    values_k1 = _floats(rng, (T + 1, N))
    discounts = jnp.asarray(rng.random((T, N)), jnp.float32)
    discounts = jnp.where(jnp.asarray(rng.random((T, N)) < done_share), 0.0, discounts)
    adv, ret = OURS_GAE(rewards, values_k1[:-1], values_k1[1:], discounts, jnp.ones(T, bool), lam)
    ref_adv, ref_ret = _rlax_gae(rewards, discounts, values_k1, lam)
    np.testing.assert_allclose(adv, ref_adv, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(ret, ref_ret, rtol=1e-5, atol=1e-4)
