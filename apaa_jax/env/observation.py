"""Each AUV's observation (Sec. 4.1, docs/model.md), and the small view of the state that
learning agents receive with it (:class:`AgentView`)."""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

from apaa_jax.env.current import episode_time
from apaa_jax.env.forecast import forecast_at


def obs_dim(num_auvs: int, num_targets: int) -> int:
    """Own (pos 2, vel 2, power, energy) + others (pos 2, vel 2) + targets (pos 2, w, emerg,
    cpl) + current at own position (2)."""
    return 6 + 4 * (num_auvs - 1) + 5 * num_targets + 2


def observe(state, params, current=None):
    """Observations of every AUV, ``(N_u, obs_dim)``, scaled to roughly ``[-1, 1]``.

    Positions map ``[0, L]`` to ``[-1, 1]``; speeds, powers/weights, energies, emergencies and
    current divide by the ``obs_*_scale`` fields of ``params``.

    Args:
      current: optional ``(N_u, 2)`` current at the AUVs, when the caller already has it.
    """
    sc = params.scenario
    n_u = state.auv_pos.shape[0]
    if current is None:
        current = forecast_at(state.auv_pos, params, episode_time(state, params))
    pos = 2.0 * state.auv_pos / params.region - 1.0
    vel = state.auv_vel / params.obs_speed_scale
    own = jnp.concatenate(
        [
            pos,
            vel,
            (sc.auv_power / params.obs_weight_scale)[:, None],
            (state.auv_energy / params.obs_energy_scale)[:, None],
        ],
        axis=1,
    )
    per_auv = jnp.concatenate([pos, vel], axis=1)  # (N_u, 4)
    # Static slices rather than a gather with _others_index (gathers are slow on XLA:CPU).
    others = jnp.stack(
        [jnp.concatenate([per_auv[j] for j in range(n_u) if j != i] or [per_auv[:0, 0]])
         for i in range(n_u)]
    ).reshape(n_u, 4 * (n_u - 1))
    emerg = sc.target_emergency * state.target_weight / sc.target_weight
    targets = jnp.concatenate(
        [
            2.0 * state.target_pos / params.region - 1.0,
            (state.target_weight / params.obs_weight_scale)[:, None],
            (emerg / params.obs_emergency_scale)[:, None],
            state.completed.astype(jnp.float32)[:, None],
        ],
        axis=1,
    ).reshape(-1)
    targets = jnp.broadcast_to(targets, (n_u, targets.shape[0]))
    cur = current / params.obs_current_scale
    return jnp.concatenate([own, others, targets, cur], axis=1).astype(jnp.float32)


@struct.dataclass
class AgentView:
    """What a learning agent sees of one episode: the observations, plus the few state
    fields the amended action choice (Eq. 33) reads. Agents never get the whole
    :class:`~apaa_jax.env.params.EnvState`; leading axes broadcast."""

    obs: object
    """Every AUV's observation: ``(N_u, obs_dim)`` (:func:`observe`), or an
    :class:`~apaa_jax.env.entities.EntityObs` for the attention network."""
    auv_pos: jnp.ndarray
    """``(N_u, 2)`` AUV positions ``up_i(t)``."""
    target_pos: jnp.ndarray
    """``(N_m, 2)`` target positions ``mp_j(t)``."""
    target_open: jnp.ndarray
    """``(N_m,)`` bool: the target is neither salvaged nor dissolved."""
    salvages: jnp.ndarray
    """``(N_u,)`` int32: targets each AUV has helped salvage, i.e. the index ``j`` of its
    current subtask (Eq. 33)."""


def agent_view(state, obs) -> AgentView:
    """The :class:`AgentView` of one (unbatched) ``state`` with its observation ``obs``."""
    return AgentView(obs=obs, auv_pos=state.auv_pos, target_pos=state.target_pos,
                     target_open=state.open_targets(), salvages=state.salvages)


def observe_view(state, params) -> AgentView:
    """:func:`agent_view` with the paper's observation :func:`observe`."""
    return agent_view(state, observe(state, params))
