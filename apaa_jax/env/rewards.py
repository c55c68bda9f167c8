"""The four reward terms of Sec. 4.3 (Eqs. 14-18, docs/model.md)."""

from __future__ import annotations

import jax.numpy as jnp


def energy_reward(velocity, vmax, coef):
    """``r_e = -coef * (|v_i| / vmax_i)^3`` (Eq. 14); 0 while drifting."""
    ratio = jnp.linalg.norm(velocity, axis=-1) / vmax
    return -coef * ratio**3


def move_reward(dist_before, dist_after, was_open, penalty):
    """``r_m`` (Eq. 15): 0 if the AUV got strictly closer to its nearest target, else ``-penalty``.

    Both minima run over the targets open at ``t``; with none open the reward is 0.

    Args:
      dist_before: ``(N_u, N_m)`` distances at ``t``.
      dist_after: ``(N_u, N_m)`` distances at ``t+1``.
      was_open: ``(N_m,)`` targets open at ``t``.
    """
    big = jnp.inf
    before = jnp.min(jnp.where(was_open[None, :], dist_before, big), axis=1)
    after = jnp.min(jnp.where(was_open[None, :], dist_after, big), axis=1)
    closer = after < before
    any_open = jnp.any(was_open)
    return jnp.where(any_open & ~closer, -penalty, 0.0)


def collision_reward(auv_dist, tau, penalty):
    """``r_o`` (Eq. 16) and the number of colliding unordered pairs.

    Args:
      auv_dist: ``(N_u, N_u)`` distances between AUVs at ``t+1``.

    Returns:
      ``(r_o (N_u,), pairs)``: ``-penalty`` for an AUV with any other within ``tau``.
    """
    n = auv_dist.shape[0]
    close = (auv_dist < tau) & ~jnp.eye(n, dtype=bool)
    r_o = jnp.where(jnp.any(close, axis=1), -penalty, 0.0)
    pairs = jnp.sum(close.astype(jnp.int32)) // 2
    return r_o, pairs


def emergency(weight, weight0, emergency0):
    """``emerg_j = e0_j * w_j / w0_j`` (Eq. 8 scaled by ``e0_j``, docs/model.md)."""
    return emergency0 * weight / weight0


def completion_reward(emerg, completed_now):
    """``r_c`` = sum of ``emerg_j(t+1)`` over targets completed this step (Eq. 17), for every AUV."""
    return jnp.sum(jnp.where(completed_now, emerg, 0.0))
