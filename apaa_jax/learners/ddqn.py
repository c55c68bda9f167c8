"""Double DQN (Eq. 13) with a shared Q-network, uniform replay and epsilon-greedy (Eq. 34).

Everything is a pure function of a :class:`DQNState`; :func:`make_ddqn` closes over the
static configuration (network shape, optimiser, batch size).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import optax
from flax import struct

from apaa_jax.learners import prioritized as per
from apaa_jax.learners import replay_buffer as rb
from apaa_jax.learners.defaults import EPS_MIN
from apaa_jax.learners.losses import batched_double_q_td_error, l2_loss, l2_regularization_mask
from apaa_jax.learners.networks import MLP
from apaa_jax.learners.schedules import decayed_epsilon, periodic_target


@struct.dataclass
class DQNState:
    params: dict
    """Online network ``theta``."""
    target_params: dict
    """Target network ``theta^-``."""
    opt_state: optax.OptState
    buffer: rb.ReplayBuffer
    """The experience pool ``EP`` shared by all AUVs (Algorithm 1 line 17)."""
    epsilon: jnp.ndarray
    """Current exploration rate (Eq. 34)."""
    updates: jnp.ndarray
    """Gradient updates so far (int32); the target network follows at multiples of the period."""


@dataclasses.dataclass(frozen=True)
class DDQN:
    """The DDQN learner's pure functions, bound to one static configuration."""

    network: MLP
    optimizer: optax.GradientTransformation
    obs_dim: int
    num_actions: int
    batch_size: int
    gamma: float
    buffer_size: int
    target_period: int
    eps0: float
    eps_decay: float
    updates_per_round: int
    prioritized: bool = False
    """Proportional prioritized replay (docs/training.md) instead of uniform sampling."""
    per_alpha: float = per.ALPHA
    per_beta0: float = per.BETA0
    per_beta1: float = per.BETA1
    per_eps: float = per.PRIORITY_EPS
    total_updates: int = 1
    """Updates of the whole run: ``beta`` anneals over them."""
    eps_min: float = EPS_MIN
    """Floor of epsilon (0: the paper's decay to zero)."""

    def init(self, key) -> DQNState:
        params = self.network.init(key, jnp.zeros((self.obs_dim,), jnp.float32))
        example = rb.Transition(
            obs=jnp.zeros((self.obs_dim,), jnp.float32),
            action=jnp.zeros((), jnp.int32),
            reward=jnp.zeros((), jnp.float32),
            next_obs=jnp.zeros((self.obs_dim,), jnp.float32),
            discount=jnp.zeros((), jnp.float32),
        )
        pool = (per.init_prioritized(example, self.buffer_size) if self.prioritized
                else rb.init_buffer(example, self.buffer_size))
        return DQNState(
            params=params,
            target_params=params,
            opt_state=self.optimizer.init(params),
            buffer=pool,
            epsilon=jnp.asarray(self.eps0, jnp.float32),
            updates=jnp.zeros((), jnp.int32),
        )

    def q_values(self, params, obs):
        """``(..., obs_dim) -> (..., num_actions)``."""
        return self.network.apply(params, obs)

    def loss(self, params, target_params, batch: rb.Transition, weights=None):
        """Mean of ``0.5 td^2`` over the batch (Eq. 13), optionally importance-weighted."""
        q_tm1 = self.q_values(params, batch.obs)
        q_t_value = self.q_values(target_params, batch.next_obs)
        q_t_selector = self.q_values(params, batch.next_obs)
        td = batched_double_q_td_error(
            q_tm1, batch.action, batch.reward, batch.discount, q_t_value, q_t_selector
        )
        per = l2_loss(td) if weights is None else weights * l2_loss(td)
        return jnp.mean(per), td

    def apply_gradients(self, state: DQNState, grads) -> DQNState:
        """One optimiser step, then the periodic target copy (every ``target_period`` updates)."""
        with jax.named_scope("optimizer"):
            upd, opt_state = self.optimizer.update(grads, state.opt_state, state.params)
            params = optax.apply_updates(state.params, upd)
        updates = state.updates + 1
        with jax.named_scope("target_copy"):
            target = periodic_target(params, state.target_params, updates, self.target_period)
        return state.replace(params=params, target_params=target, opt_state=opt_state, updates=updates)

    def update_on(self, state: DQNState, idx) -> DQNState:
        """One double-Q update on the uniform batch in pool slots ``idx``."""
        with jax.named_scope("sample"):
            batch = rb.gather(state.buffer, idx)
        with jax.named_scope("gradient"):
            grads, _ = jax.grad(self.loss, has_aux=True)(state.params, state.target_params, batch)
        return self.apply_gradients(state, grads)

    def update(self, state: DQNState, key) -> DQNState:
        """One double-Q update on a fresh batch (uniform, or prioritized with importance
        weights and priority update for PER)."""
        if not self.prioritized:
            return self.update_on(state, rb.sample_indices(state.buffer, key, self.batch_size))
        beta = per.beta_schedule(state.updates / self.total_updates, self.per_beta0, self.per_beta1)
        with jax.named_scope("sample"):
            batch, idx, weights = per.sample_prioritized(state.buffer, key, self.batch_size, beta)
        with jax.named_scope("gradient"):
            grads, td = jax.grad(self.loss, has_aux=True)(state.params, state.target_params, batch,
                                                           weights)
        with jax.named_scope("priorities"):
            pool = per.update_priorities(state.buffer, idx, td, self.per_alpha, self.per_eps)
        return self.apply_gradients(state.replace(buffer=pool), grads)

    def store(self, state: DQNState, batch: rb.Transition, mask) -> DQNState:
        """Append the masked rows to the pool (new rows get the top priority under PER)."""
        add = per.add_masked_prioritized if self.prioritized else rb.add_masked
        return state.replace(buffer=add(state.buffer, batch, mask))

    def train_round(self, state: DQNState, key) -> DQNState:
        """``G`` updates, each on its own batch, then ``eps <- max(eps_min, beta eps)``
        (Eq. 34)."""
        keys = jax.random.split(key, self.updates_per_round)
        if self.prioritized:
            state, _ = jax.lax.scan(lambda s, k: (self.update(s, k), None), state, keys)
        else:
            # The pool does not change within a round, so its G uniform batches are drawn in
            # one batch before the updates (the same keys, so the same slots).
            with jax.named_scope("sample"):
                idx = jax.vmap(lambda k: rb.sample_indices(state.buffer, k, self.batch_size))(keys)
            state, _ = jax.lax.scan(lambda s, i: (self.update_on(s, i), None), state, idx)
        return state.replace(epsilon=decayed_epsilon(state.epsilon, self.eps_decay, self.eps_min))

    def exploration_draw(self, key, num_auvs: int):
        """The random numbers one epsilon-greedy choice of ``num_auvs`` AUVs uses, drawn from
        ``key``: a uniform ``u`` and a uniform action per AUV. Drawn apart from the choice so
        that the training loop can draw every step's numbers before its step loop."""
        k_explore, k_action = jax.random.split(key)
        u = jax.random.uniform(k_explore, (num_auvs,))
        random_a = jax.random.randint(k_action, (num_auvs,), 0, self.num_actions, jnp.int32)
        return u, random_a

    def epsilon_greedy_drawn(self, draw, preference, epsilon):
        """Epsilon-greedy on numbers from :meth:`exploration_draw`: AUV ``i`` takes its uniform
        action where ``u_i < epsilon``, else ``argmax preference_i``."""
        u, random_a = draw
        return jnp.where(u < epsilon, random_a, jnp.argmax(preference, axis=-1).astype(jnp.int32))

    def epsilon_greedy(self, key, preference, epsilon):
        """Per AUV: a uniform action with probability ``epsilon``, else ``argmax preference``."""
        draw = self.exploration_draw(key, preference.shape[0])
        return self.epsilon_greedy_drawn(draw, preference, epsilon)


def make_optimizer(lr: float, l2: float) -> optax.GradientTransformation:
    """Adam with ``l2 * w`` added to the gradient of every kernel (docs/training.md)."""
    return optax.chain(
        optax.masked(optax.add_decayed_weights(l2), l2_regularization_mask), optax.adam(lr)
    )


def make_ddqn(config, obs_dim: int, num_actions: int) -> DDQN:
    """Build the learner from a :class:`~apaa_jax.training.config.TrainConfig`."""
    return DDQN(
        network=MLP(outputs=num_actions, hidden=config.paper.hidden, layers=config.paper.layers),
        optimizer=make_optimizer(config.lr, config.paper.l2),
        obs_dim=obs_dim,
        num_actions=num_actions,
        batch_size=config.dqn.batch_size,
        gamma=config.gamma,
        buffer_size=config.dqn.buffer_size,
        target_period=config.dqn.target_period,
        eps0=config.dqn.eps0,
        eps_decay=config.dqn.eps_decay,
        eps_min=config.dqn.eps_min,
        updates_per_round=config.dqn.updates_per_round,
        prioritized=config.algo == "per",
        per_alpha=config.per.alpha,
        per_beta0=config.per.beta0,
        per_beta1=config.per.beta1,
        per_eps=config.per.eps,
        total_updates=max(1, config.per_beta_iterations * config.rounds_per_iteration
                          * config.dqn.updates_per_round),
    )
