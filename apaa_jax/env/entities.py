"""Egocentric, size-agnostic observations: one feature row per AUV, per (AUV, target) pair and
per (AUV, AUV) pair, with masks.

The paper's observation (:mod:`apaa_jax.env.observation`) is one flat vector whose length
and meaning depend on ``N_u`` and ``N_m`` and on the order of the targets, so a network trained
on it only works on the scenario it saw. These features instead describe every target and every
other AUV *relative to the observing AUV*, so one network with shared weights can read any
number of them in any order (``docs/generalization.md``). Padding to a larger size adds rows
whose mask is False.
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

from apaa_jax.env.current import episode_time
from apaa_jax.env.forecast import forecast_at

AUV_FEATURES = 10
"""Own position (2), velocity (2), ``vmax``, power, energy, current at the AUV (2), and the
speed it can still afford this step."""
TARGET_FEATURES = 12
"""Offset (2) and distance to the target, its weight and emergency, steps until it dissolves
and until the episode ends, the current at the target (2), the estimated time to reach it,
whether the AUV alone can lift it, and whether it is open."""
OTHER_FEATURES = 7
"""Offset (2) and distance to the other AUV, its power, energy and ``vmax``, and whether it
is the observing AUV itself."""


@struct.dataclass
class EntityObs:
    """The egocentric observation of every AUV of one episode (leading axes broadcast)."""

    auv: jnp.ndarray
    """``(N_u, AUV_FEATURES)`` each AUV's own state."""
    target: jnp.ndarray
    """``(N_u, N_m, TARGET_FEATURES)``: target ``j`` as seen from AUV ``i``."""
    other: jnp.ndarray
    """``(N_u, N_u, OTHER_FEATURES)``: AUV ``k`` as seen from AUV ``i`` (``k = i`` included)."""
    auv_mask: jnp.ndarray
    """``(N_u,)`` bool: a real AUV (False only for padding)."""
    target_mask: jnp.ndarray
    """``(N_m,)`` bool: an open target (not salvaged, not dissolved, not padding)."""

    @property
    def num_auvs(self) -> int:
        return self.auv.shape[-2]

    @property
    def num_targets(self) -> int:
        return self.target.shape[-2]


def _affordable_speed(vmax, energy, params):
    """Fastest speed an AUV can still pay for one step (Eq. 5 with the refusal rule)."""
    cost = lambda v: params.drag * v**3 * params.dt  # noqa: E731
    slow = params.slow_fraction * vmax
    return jnp.where(cost(vmax) <= energy, vmax, jnp.where(cost(slow) <= energy, slow, 0.0))


def entity_observation(state, params, current=None) -> EntityObs:
    """The :class:`EntityObs` of ``state`` (one episode, unbatched; ``jax.vmap`` for more).

    Lengths are divided by the region side ``L``, speeds, powers/weights, energies and
    emergencies by the ``obs_*_scale`` fields of ``params`` (as in the paper's observation),
    and times by the episode length ``max_steps * dt``. The time to reach a target is the
    distance over the affordable speed plus the current along the line to it, floored at a
    tenth of ``vmax`` (the estimate the classical allocators use).

    Args:
      current: optional ``(N_u + N_m, 2)`` current at the AUVs then the targets.
    """
    sc = params.scenario
    n_u = state.auv_pos.shape[0]
    if current is None:
        current = forecast_at(jnp.concatenate([state.auv_pos, state.target_pos], axis=0), params,
                              episode_time(state, params))
    cur_auv, cur_tgt = current[:n_u], current[n_u:]
    region = params.region
    horizon = params.max_steps * params.dt
    spd, wgt = params.obs_speed_scale, params.obs_weight_scale
    afford = _affordable_speed(sc.auv_speed, state.auv_energy, params)

    auv = jnp.concatenate([
        2.0 * state.auv_pos / region - 1.0,
        state.auv_vel / spd,
        (sc.auv_speed / spd)[:, None],
        (sc.auv_power / wgt)[:, None],
        (state.auv_energy / params.obs_energy_scale)[:, None],
        cur_auv / params.obs_current_scale,
        (afford / spd)[:, None],
    ], axis=1)

    is_open = state.open_targets()
    delta = state.target_pos[None, :, :] - state.auv_pos[:, None, :]  # (N_u, N_m, 2)
    dist = jnp.sqrt(jnp.sum(delta * delta, axis=-1))
    safe = jnp.where(dist > 0.0, dist, 1.0)
    along = jnp.sum(cur_auv[:, None, :] * delta, axis=-1) / safe
    eff = jnp.maximum(afford[:, None] + along, 0.1 * sc.auv_speed[:, None])
    eta = dist / eff
    # Eq. 7 removes alpha * w0 per step, so w / (alpha w0) steps remain until dissolution.
    steps_left = state.target_weight / (params.decay * sc.target_weight)
    episode_left = (params.max_steps - state.t).astype(jnp.float32)
    emerg = sc.target_emergency * state.target_weight / sc.target_weight
    n_m = state.target_pos.shape[0]
    per_target = jnp.concatenate([
        (state.target_weight / wgt)[:, None],
        (emerg / params.obs_emergency_scale)[:, None],
        (steps_left * params.dt / horizon)[:, None],
        jnp.broadcast_to(episode_left * params.dt / horizon, (n_m, 1)),
        cur_tgt / params.obs_current_scale,
    ], axis=1)
    target = jnp.concatenate([
        delta / region,
        (dist / region)[..., None],
        jnp.broadcast_to(per_target[None], (n_u, *per_target.shape)),
        (jnp.minimum(eta, horizon) / horizon)[..., None],
        (sc.auv_power[:, None] >= state.target_weight[None, :]).astype(jnp.float32)[..., None],
        jnp.broadcast_to(is_open[None, :, None], (n_u, n_m, 1)).astype(jnp.float32),
    ], axis=-1)

    rel = state.auv_pos[None, :, :] - state.auv_pos[:, None, :]  # (N_u, N_u, 2): k seen from i
    rel_dist = jnp.sqrt(jnp.sum(rel * rel, axis=-1))
    per_other = jnp.stack([sc.auv_power / wgt, state.auv_energy / params.obs_energy_scale,
                           sc.auv_speed / spd], axis=-1)  # (N_u, 3)
    other = jnp.concatenate([
        rel / region,
        (rel_dist / region)[..., None],
        jnp.broadcast_to(per_other[None], (n_u, n_u, 3)),
        jnp.eye(n_u, dtype=jnp.float32)[..., None],
    ], axis=-1)
    return EntityObs(auv=auv.astype(jnp.float32), target=target.astype(jnp.float32),
                     other=other.astype(jnp.float32), auv_mask=jnp.ones((n_u,), bool),
                     target_mask=is_open)


def pad_entities(obs: EntityObs, num_auvs: int, num_targets: int) -> EntityObs:
    """Pad ``obs`` (unbatched) with masked rows to ``num_auvs`` AUVs and ``num_targets``
    targets, so observations of different sizes stack into one batch."""
    du, dm = num_auvs - obs.num_auvs, num_targets - obs.num_targets
    if du < 0 or dm < 0:
        raise ValueError(f"cannot pad a {obs.num_auvs}x{obs.num_targets} observation down to "
                         f"{num_auvs}x{num_targets}")
    pad = lambda x, widths: jnp.pad(x, widths + [(0, 0)] * (x.ndim - len(widths)))  # noqa: E731
    return EntityObs(
        auv=pad(obs.auv, [(0, du)]),
        target=pad(obs.target, [(0, du), (0, dm)]),
        other=pad(obs.other, [(0, du), (0, du)]),
        auv_mask=jnp.pad(obs.auv_mask, (0, du)),
        target_mask=jnp.pad(obs.target_mask, (0, dm)),
    )
