"""PPO-Clip (docs/training.md) with a shared actor and critic for every AUV.

On-policy: the behaviour policy is the current policy (params are fixed while the ``E``
episodes are collected), so :meth:`PPO.update` recomputes the old log-probabilities and values
from ``state.params`` before its ``epochs`` passes. Everything is a pure function of a
:class:`PPOState`; :func:`make_ppo` closes over the static configuration.

The small loss pieces (:func:`gae_advantages`, :func:`clipped_surrogate_loss`,
:func:`value_loss`, :func:`entropy`) work on plain arrays in the rlax style.
"""

from __future__ import annotations

import dataclasses

import distrax
import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

from apaa_jax.learners import replay_buffer as rb
from apaa_jax.learners.defaults import PPOConfig
from apaa_jax.learners.networks import MLP


class ActorCritic(nn.Module):
    """``obs -> (logits (..., num_actions), value (...))`` from two separate MLPs.

    Both have the DDQN shape (``layers`` hidden ``Dense(hidden) + tanh``); they share no
    weights, and one pair is shared by every AUV.
    """

    num_actions: int
    hidden: int
    layers: int

    @nn.compact
    def __call__(self, x: jnp.ndarray):
        logits = MLP(outputs=self.num_actions, hidden=self.hidden, layers=self.layers, name="actor")(x)
        value = MLP(outputs=1, hidden=self.hidden, layers=self.layers, name="critic")(x)
        return logits, value[..., 0]


def masked_mean(x, mask):
    """``sum(x * mask) / max(sum(mask), 1)`` (0 where nothing is valid)."""
    mask = jnp.broadcast_to(mask, jnp.shape(x)).astype(x.dtype)
    return jnp.sum(x * mask) / jnp.maximum(jnp.sum(mask), 1.0)


def _time_mask(valid, like):
    """``valid`` of shape ``(T,)`` (or ``like``'s shape) broadcast against ``like`` ``(T, ...)``."""
    valid = jnp.asarray(valid).astype(bool)
    valid = valid.reshape(valid.shape + (1,) * (like.ndim - valid.ndim))
    return jnp.broadcast_to(valid, like.shape)


def gae_advantages(rewards, values, next_values, discounts, valid, lam):
    """Generalised advantage estimates along the leading time axis ``T`` of one trajectory.

    ``delta_t = r_t + discount_t V(s_{t+1}) - V(s_t)`` and
    ``A_t = delta_t + discount_t lam valid_{t+1} A_{t+1}``, computed by a reverse ``lax.scan``.
    ``next_values[t]`` is ``V(next_obs_t)``, so a truncated last valid step (discount
    ``gamma``) bootstraps with ``V(s_T)`` and a terminal one (discount 0) does not. Steps with
    ``valid`` False get ``A = 0`` and pass nothing backwards.

    Arrays are ``(T, ...)``; ``valid`` is ``(T,)`` or the same shape (trailing axes broadcast),
    so ``(T, N_u)`` works directly and further batch axes by ``jax.vmap``.
    Returns ``(advantages, returns)`` with ``returns = advantages + values``.
    """
    rewards = jnp.asarray(rewards, jnp.float32)
    values = jnp.asarray(values, jnp.float32)
    next_values = jnp.asarray(next_values, jnp.float32)
    discounts = jnp.asarray(discounts, jnp.float32)
    valid = _time_mask(valid, rewards)
    deltas = rewards + discounts * next_values - values

    def step(carry, xs):
        next_adv, next_valid = carry
        delta, discount, ok = xs
        adv = delta + discount * lam * next_adv * next_valid
        adv = jnp.where(ok, adv, 0.0)
        return (adv, ok.astype(jnp.float32)), adv

    init = (jnp.zeros(rewards.shape[1:], jnp.float32), jnp.zeros(rewards.shape[1:], jnp.float32))
    _, advantages = jax.lax.scan(step, init, (deltas, discounts, valid), reverse=True)
    return advantages, advantages + values


def clipped_surrogate(logp_new, logp_old, advantages, clip):
    """PPO-Clip's objective per element, ``min(rho A, clip(rho, 1 - clip, 1 + clip) A)`` with
    ``rho = exp(new - old)`` (to be maximised; the losses below negate its mean)."""
    ratio = jnp.exp(logp_new - logp_old)
    clipped = jnp.clip(ratio, 1.0 - clip, 1.0 + clip)
    return jnp.minimum(ratio * advantages, clipped * advantages)


def clipped_surrogate_loss(logp_new, logp_old, advantages, clip, mask):
    """``-mean_mask(min(rho A, clip(rho, 1 - clip, 1 + clip) A))`` with ``rho = exp(new - old)``."""
    return -masked_mean(clipped_surrogate(logp_new, logp_old, advantages, clip), mask)


def squared_error(values, returns):
    """``0.5 (v - R)^2`` per element: the plain squared error, without PPO's value clipping."""
    return 0.5 * jnp.square(values - returns)


def value_loss(values, returns, mask):
    """``0.5 mean_mask((v - R)^2)`` (:func:`squared_error`)."""
    return masked_mean(squared_error(values, returns), mask)


def entropy(logits):
    """Entropy of ``Categorical(logits)`` over the last axis."""
    return distrax.Categorical(logits=logits).entropy()


@struct.dataclass
class PPOState:
    params: dict
    """Actor and critic parameters (one :class:`ActorCritic`)."""
    opt_state: optax.OptState


@dataclasses.dataclass(frozen=True)
class PPO:
    """The PPO-Clip learner's pure functions, bound to one static configuration.

    ``gamma`` is recorded for reference only: the discount used by GAE comes from each
    transition (``gamma``, or 0 on the terminating step).
    """

    network: ActorCritic
    optimizer: optax.GradientTransformation
    gamma: float
    lam: float = PPOConfig.lam
    clip: float = PPOConfig.clip
    epochs: int = PPOConfig.epochs
    minibatches: int = PPOConfig.minibatches
    ent_coef: float = PPOConfig.ent_coef
    vf_coef: float = PPOConfig.vf_coef
    obs_dim: int | None = None
    """Default for :meth:`init` (set by :func:`make_ppo`)."""

    def init(self, key, obs_dim: int | None = None) -> PPOState:
        obs_dim = self.obs_dim if obs_dim is None else obs_dim
        params = self.network.init(key, jnp.zeros((obs_dim,), jnp.float32))
        return PPOState(params=params, opt_state=self.optimizer.init(params))

    def apply(self, params, obs):
        """``(..., obs_dim) -> (logits (..., A), value (...))``."""
        return self.network.apply(params, obs)

    def act(self, state: PPOState, key, obs):
        """A sample from the policy per AUV: ``obs (N_u, obs_dim) -> (N_u,)`` int32."""
        logits, _ = self.apply(state.params, obs)
        return distrax.Categorical(logits=logits).sample(seed=key).astype(jnp.int32)

    def greedy(self, state: PPOState, obs):
        """``argmax`` of the logits per AUV (evaluation)."""
        logits, _ = self.apply(state.params, obs)
        return jnp.argmax(logits, axis=-1).astype(jnp.int32)

    def loss(self, params, obs, actions, logp_old, advantages, returns, mask):
        """Clipped surrogate + ``vf_coef`` value loss - ``ent_coef`` entropy, on masked rows.

        Returns ``(total, metrics)``.
        """
        logits, values = self.apply(params, obs)
        dist = distrax.Categorical(logits=logits)
        logp = dist.log_prob(actions)
        pg = clipped_surrogate_loss(logp, logp_old, advantages, self.clip, mask)
        vl = value_loss(values, returns, mask)
        ent = masked_mean(dist.entropy(), mask)
        total = pg + self.vf_coef * vl - self.ent_coef * ent
        log_ratio = logp - logp_old
        metrics = {
            "loss": total,
            "policy_loss": pg,
            "value_loss": vl,
            "entropy": ent,
            "approx_kl": masked_mean(jnp.exp(log_ratio) - 1.0 - log_ratio, mask),
            "clip_frac": masked_mean((jnp.abs(jnp.exp(log_ratio) - 1.0) > self.clip).astype(jnp.float32), mask),
        }
        return total, metrics

    def prepare(self, params, transitions: rb.Transition, valid):
        """Old log-probs, values, normalised advantages and returns, all ``(E, T, N_u)``.

        Also returns the ``(E, T, N_u)`` float mask. Advantages are GAE per (env, AUV) over
        time, then standardised with the mean and std of the valid entries (invalid ones 0).
        """
        logits, values = self.apply(params, transitions.obs)
        _, next_values = self.apply(params, transitions.next_obs)
        logp_old = distrax.Categorical(logits=logits).log_prob(transitions.action)
        gae = jax.vmap(gae_advantages, in_axes=(0, 0, 0, 0, 0, None))
        adv, returns = gae(
            transitions.reward, values, next_values, transitions.discount, valid, self.lam
        )
        mask = jnp.broadcast_to(
            valid.astype(jnp.float32)[..., None], transitions.action.shape
        ).astype(jnp.float32)
        mean = masked_mean(adv, mask)
        std = jnp.sqrt(masked_mean(jnp.square(adv - mean), mask))
        adv = (adv - mean) / (std + 1e-8) * mask
        return logp_old, values, adv, returns, mask

    def update(self, state: PPOState, key, transitions: rb.Transition, valid):
        """``epochs`` passes of ``minibatches`` Adam steps over the collected episodes.

        ``transitions`` has leaves ``(E, T, N_u, ...)``, ``valid`` is ``(E, T)``. The
        ``E * T * N_u`` rows are padded (mask 0) to a multiple of ``minibatches``; each epoch
        draws a fresh permutation. A minibatch with no valid row leaves the state unchanged.
        Returns ``(state, metrics)`` with metrics averaged over all minibatch steps.
        """
        logp_old, _, adv, returns, mask = jax.lax.stop_gradient(
            self.prepare(state.params, transitions, valid)
        )
        rows = {
            "obs": transitions.obs,
            "actions": transitions.action,
            "logp_old": logp_old,
            "advantages": adv,
            "returns": returns,
            "mask": mask,
        }
        lead = transitions.action.ndim  # E, T, N_u
        rows = jax.tree.map(lambda x: x.reshape((-1, *x.shape[lead:])), rows)
        n = rows["mask"].shape[0]
        pad = (-n) % self.minibatches
        if pad:
            rows = jax.tree.map(
                lambda x: jnp.concatenate([x, jnp.zeros((pad, *x.shape[1:]), x.dtype)]), rows
            )
        size = (n + pad) // self.minibatches
        grad_fn = jax.grad(self.loss, has_aux=True)

        def minibatch_step(st: PPOState, idx):
            mb = jax.tree.map(lambda x: x[idx], rows)
            grads, metrics = grad_fn(
                st.params, mb["obs"], mb["actions"], mb["logp_old"], mb["advantages"],
                mb["returns"], mb["mask"],
            )
            upd, opt_state = self.optimizer.update(grads, st.opt_state, st.params)
            new = PPOState(params=optax.apply_updates(st.params, upd), opt_state=opt_state)
            any_valid = jnp.sum(mb["mask"]) > 0
            new = jax.tree.map(lambda a, b: jnp.where(any_valid, a, b), new, st)
            return new, metrics

        def epoch(st: PPOState, k):
            perm = jax.random.permutation(k, n + pad).reshape(self.minibatches, size)
            return jax.lax.scan(minibatch_step, st, perm)

        state, metrics = jax.lax.scan(epoch, state, jax.random.split(key, self.epochs))
        return state, jax.tree.map(jnp.mean, metrics)


def make_optimizer(lr: float, max_grad_norm: float) -> optax.GradientTransformation:
    """Global-norm gradient clipping, then Adam."""
    return optax.chain(optax.clip_by_global_norm(max_grad_norm), optax.adam(lr))


def make_ppo(config, obs_dim: int, num_actions: int) -> PPO:
    """Build the learner from a :class:`~apaa_jax.training.config.TrainConfig` (its
    ``ppo`` section, :class:`~apaa_jax.learners.defaults.PPOConfig`)."""
    hp = dataclasses.asdict(config.ppo)
    max_grad_norm = hp.pop("max_grad_norm")
    return PPO(
        network=ActorCritic(num_actions=num_actions, hidden=config.paper.hidden,
                            layers=config.paper.layers),
        optimizer=make_optimizer(config.lr, max_grad_norm),
        gamma=config.gamma,
        obs_dim=obs_dim,
        **hp,
    )
