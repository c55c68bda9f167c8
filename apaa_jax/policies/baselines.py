"""Non-learning policies ``policy(key, state, params) -> actions`` (shape ``(N_u,)``)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from apaa_jax.env.actions import DIRECTIONS, NUM_ACTIONS, STAY


def random_policy(key, state, params):
    """Every AUV draws one of the 17 actions uniformly."""
    del params
    return jax.random.randint(key, (state.auv_pos.shape[0],), 0, NUM_ACTIONS, jnp.int32)


def greedy_policy(key, state, params):
    """Each AUV heads at full speed in the direction (of 8) closest to its nearest open target.

    With no target open it stays (action 0).
    """
    del key, params
    is_open = state.open_targets()
    delta = state.target_pos[None, :, :] - state.auv_pos[:, None, :]  # (N_u, N_m, 2)
    dist = jnp.linalg.norm(delta, axis=-1)
    nearest = jnp.argmin(jnp.where(is_open[None, :], dist, jnp.inf), axis=1)
    goal = jnp.take_along_axis(delta, nearest[:, None, None], axis=1)[:, 0, :]
    cos = goal @ jnp.asarray(DIRECTIONS).T  # (N_u, 8); argmax of cos = argmax of dot product
    action = 1 + jnp.argmax(cos, axis=1).astype(jnp.int32)
    return jnp.where(jnp.any(is_open), action, STAY)


POLICIES = {"random": random_policy, "greedy": greedy_policy}
"""Name -> policy, as the CLI's ``--policy`` spells them."""
