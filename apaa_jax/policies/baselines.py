"""Random, greedy and heading policies ``policy(key, state, params) -> actions`` (``(N_u,)``)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from apaa_jax.env.actions import DIRECTIONS, NUM_ACTIONS, STAY
from apaa_jax.env.current import episode_time
from apaa_jax.env.forecast import forecast_at
from apaa_jax.policies.macro import macro_to_motion
from apaa_jax.policies.steering import next_target_pos, steer


def random_policy(key, state, params):
    """Every AUV draws one of the 17 actions uniformly."""
    del params
    return jax.random.randint(key, (state.auv_pos.shape[0],), 0, NUM_ACTIONS, jnp.int32)


def nearest_open_target(state):
    """``(N_u,)`` index of each AUV's nearest open target (any index when none is open)."""
    is_open = state.open_targets()
    dist = jnp.linalg.norm(state.target_pos[None, :, :] - state.auv_pos[:, None, :], axis=-1)
    return jnp.argmin(jnp.where(is_open[None, :], dist, jnp.inf), axis=1)


def greedy_policy(key, state, params):
    """Each AUV steers, with current compensation (:func:`~apaa_jax.policies.steering.steer`),
    at where its nearest open target will be next step. With no target open it stays."""
    del key
    cur = forecast_at(state.auv_pos, params, episode_time(state, params))
    goal = next_target_pos(state, params)[nearest_open_target(state)]
    has_goal = jnp.broadcast_to(jnp.any(state.open_targets()), (state.auv_pos.shape[0],))
    return steer(state, params, goal, has_goal, cur)


def heading_policy(key, state, params):
    """Each AUV heads at full speed in the direction (of 8) closest to its nearest open
    target, ignoring the current: the uncompensated baseline. With no target open it stays."""
    del key, params
    is_open = state.open_targets()
    delta = state.target_pos[None, :, :] - state.auv_pos[:, None, :]  # (N_u, N_m, 2)
    goal = jnp.take_along_axis(delta, nearest_open_target(state)[:, None, None], axis=1)[:, 0, :]
    cos = goal @ jnp.asarray(DIRECTIONS).T  # (N_u, 8); argmax of cos = argmax of dot product
    action = 1 + jnp.argmax(cos, axis=1).astype(jnp.int32)
    return jnp.where(jnp.any(is_open), action, STAY)


def random_macro_policy(key, state, params):
    """Each AUV pursues a target drawn uniformly from the open ones, anew every step, with
    the allocators' current-compensated steering (:func:`~apaa_jax.policies.macro.macro_to_motion`);
    with no target open it stays. The floor of a target-level policy: what the macro actions
    and their steering earn with no allocation at all."""
    is_open = state.open_targets()
    n_u = state.auv_pos.shape[0]
    logits = jnp.where(is_open, 0.0, -jnp.inf)
    target = jax.random.categorical(key, jnp.broadcast_to(logits, (n_u, logits.shape[0])))
    macro = jnp.where(jnp.any(is_open), target + 1, 0).astype(jnp.int32)
    return macro_to_motion(state, params, macro)
