"""Learners adapted to the shared training loop.

An agent is a small set of pure functions that :func:`apaa_jax.training.make_train.make_train`
plugs into one loop:

- ``init(key) -> agent_state``
- ``act(agent_state, key, obs, env_state, episode) -> actions``: one environment, ``episode``
  the 1-based number of the episode being played (SPEC section 9).
- ``learn(agent_state, key, batch: EpisodeBatch) -> agent_state``: after the ``E`` episodes.
- ``greedy(agent_state, obs, env_state) -> actions``: evaluation policy (``eps = 0``).
- ``epsilon(agent_state) -> scalar``: for logging.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from apaa_jax.learners import replay_buffer as rb
from apaa_jax.learners.ddqn import DDQN, DQNState, make_ddqn


@struct.dataclass
class EpisodeBatch:
    """What one iteration's ``E`` episodes hand to ``learn``."""

    transitions: rb.Transition
    """Leaves ``(E, T, N_u, ...)``: every AUV's step."""
    valid: jnp.ndarray
    """``(E, T)``: the step happened before its episode ended."""
    final_state: object
    """:class:`~apaa_jax.env.params.EnvState` with leading axis ``E`` at ``max_steps``."""
    episode: jnp.ndarray
    """``(E,)`` 1-based episode numbers."""


def flatten_valid(batch: EpisodeBatch):
    """Transitions as ``(E * T * N_u, ...)`` rows in env, time, AUV order, and their mask."""
    n_u = batch.transitions.action.shape[-1]
    flat = jax.tree.map(lambda x: x.reshape((-1, *x.shape[3:])), batch.transitions)
    mask = jnp.repeat(batch.valid.reshape(-1), n_u)
    return flat, mask


@dataclasses.dataclass(frozen=True)
class DQNAgent:
    """DDQN (Eq. 13) in the loop: epsilon-greedy on Q, every valid step into the pool, then
    ``E / L`` training rounds (SPEC sections 7 and 9)."""

    learner: DDQN
    rounds_per_iteration: int

    def init(self, key) -> DQNState:
        return self.learner.init(key)

    def act(self, state: DQNState, key, obs, env_state, episode):
        del env_state, episode
        q = self.learner.q_values(state.params, obs)
        return self.learner.epsilon_greedy(key, q, state.epsilon)

    def greedy(self, state: DQNState, obs, env_state):
        del env_state
        return jnp.argmax(self.learner.q_values(state.params, obs), axis=-1).astype(jnp.int32)

    def store(self, state: DQNState, batch: EpisodeBatch) -> DQNState:
        flat, mask = flatten_valid(batch)
        return state.replace(buffer=rb.add_masked(state.buffer, flat, mask))

    def learn(self, state: DQNState, key, batch: EpisodeBatch) -> DQNState:
        state = self.store(state, batch)
        keys = jax.random.split(key, self.rounds_per_iteration)
        state, _ = jax.lax.scan(lambda s, k: (self.learner.train_round(s, k), None), state, keys)
        return state

    def epsilon(self, state: DQNState):
        return state.epsilon


def make_agent(config, obs_dim: int, num_actions: int):
    """The agent of ``config.algo``."""
    if config.algo == "ddqn":
        return DQNAgent(make_ddqn(config, obs_dim, num_actions), config.rounds_per_iteration)
    raise ValueError(f"config field 'algo' must be one of ['ddqn'], got {config.algo!r}")
