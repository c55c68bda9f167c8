"""Action choice amended by the APAM (Sec. 5.3, Eq. 33; docs/apaa.md)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from apaa_jax.env.actions import action_directions


def amendment_factors(apam_column, auv_pos, target_pos, is_open):
    """Per action: ``1 + sum_i APAM[i, j] max(0, cos(d^k, mp_i - up_m))`` (Eq. 33).

    Args:
      apam_column: ``(N_m,)`` column ``j`` of the AUV's APAM (its current subtask).
      auv_pos: ``(2,)`` the AUV's position.
      target_pos: ``(N_m, 2)`` target positions.
      is_open: ``(N_m,)`` targets still open; closed ones contribute nothing.

    Returns ``(17,)``; the stay action's factor is 1.
    """
    dirs = action_directions()  # (17, 2); stay is (0, 0)
    delta = target_pos - auv_pos[None, :]
    norm = jnp.linalg.norm(delta, axis=-1)
    unit = delta / jnp.where(norm > 0, norm, 1.0)[:, None]
    cos = dirs @ unit.T  # (17, N_m); |d^k| = 1 for moves, 0 for stay
    cos = jnp.where(norm[None, :] > 0, cos, 0.0)
    weight = jnp.where(is_open, apam_column, 0.0)
    return 1.0 + jnp.sum(weight[None, :] * jnp.maximum(0.0, cos), axis=1)


def amended_distribution(q_values, apam, subtask, auv_pos, target_pos, is_open, active):
    """One AUV's amended action distribution.

    ``p = softmax(Q(s))``; while ``active`` (episode ``> M``) and ``subtask < N_m``, move
    actions are scaled by :func:`amendment_factors` of APAM column ``subtask``, and ``p`` is
    renormalised. Stay is never scaled.
    """
    p = jax.nn.softmax(q_values)
    n_m = apam.shape[-1]
    j = jnp.minimum(subtask, n_m - 1)
    factors = amendment_factors(apam[:, j], auv_pos, target_pos, is_open)
    use = active & (subtask < n_m)
    amended = p * jnp.where(use, factors, 1.0)
    return amended / jnp.sum(amended)


def amended_distributions(q_values, apam, view, active):
    """:func:`amended_distribution` for every AUV: ``q_values (N_u, 17)``, ``apam (N_u, N_m, N_m)``.

    ``view``: the episode's :class:`~apaa_jax.env.observation.AgentView` (each AUV's subtask
    is its salvage count).
    """
    return jax.vmap(amended_distribution, in_axes=(0, 0, 0, 0, None, None, None))(
        q_values, apam, view.salvages, view.auv_pos, view.target_pos, view.target_open, active,
    )
