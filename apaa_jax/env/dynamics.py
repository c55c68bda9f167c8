"""Kinematics, energy, target drift and decay, salvage (Eqs. 5-11, docs/model.md).

Each rule is its own pure function on arrays, so each can be tested on hand-computed values.
"""

from __future__ import annotations

import jax.numpy as jnp

from apaa_jax.env.actions import DIAGONAL, STAY


def commanded_velocity(actions, vmax, slow_fraction):
    """Velocity ``v_i`` commanded by each AUV's action (Sec. 4.2): ``(N_u,)`` -> ``(N_u, 2)``.

    The same numbers as ``action_directions()[a] * action_speed_fractions(slow)[a] * vmax``,
    bit for bit, computed from the action's direction index instead of read from the tables:
    XLA:CPU gathers are slow, and a one-hot sum over the 17 rows becomes a small-minor-axis
    reduction that took a third of the step (docs/performance.md).
    """
    k = (actions - 1) % 8  # the direction of actions 1..16, clockwise from north
    stay = actions == STAY
    frac = jnp.where(stay, 0.0, jnp.where(actions <= 8, 1.0,
                                          jnp.asarray(slow_fraction, jnp.float32)))
    x = jnp.where(stay, 0.0, _east_component(k))
    y = jnp.where(stay, 0.0, _east_component((k + 2) % 8))  # north is east turned back 90°
    return jnp.stack([x, y], axis=-1) * (frac * vmax)[:, None]


def _east_component(k):
    """East component of the unit direction ``d^(k+1)`` of Fig. 2 (``DIRECTIONS[k, 0]``)."""
    mag = jnp.where(k % 2 == 1, jnp.float32(DIAGONAL), jnp.where(k % 4 == 2, 1.0, 0.0))
    return jnp.where(k > 4, -mag, mag)


def apply_energy(velocity, energy, drag, dt):
    """Energy cost ``LE_i = k |v_i|^3 dt`` (Eq. 5) and the refusal rule (docs/model.md).

    An AUV whose cost would exceed its remaining energy does not propel this step.

    Returns:
      ``(velocity, cost, new_energy)``: velocity zeroed where refused, the cost paid, and
      ``energy - cost``.
    """
    speed = jnp.linalg.norm(velocity, axis=-1)
    cost = drag * speed**3 * dt
    refused = cost > energy
    velocity = jnp.where(refused[:, None], 0.0, velocity)
    cost = jnp.where(refused, 0.0, cost)
    return velocity, cost, energy - cost


def move_auvs(pos, velocity, current, region, dt):
    """``up(t+1) = clip(up(t) + dt (v + C(up(t))), 0, L)`` (Eq. 6)."""
    return jnp.clip(pos + dt * (velocity + current), 0.0, region)


def drift_and_decay(pos, weight, weight0, is_open, current, region, dt, decay, threshold,
                    steps_done=None):
    """Open targets drift with the current (Eq. 11) and dissolve (Eq. 7); others stay frozen.

    ``w(t+1) = max(0, w(t) - alpha w0 dt)``, and a weight below ``threshold * w0`` becomes 0
    so float rounding cannot keep a target alive (docs/model.md).

    The threshold alone does not achieve that in float32: 100 rounded subtractions of
    ``0.01 w0`` can leave up to ~1.5e-6 w0. So with ``steps_done = t + 1`` given, a target
    also dissolves once the exact schedule ``w0 (1 - alpha dt (t+1))`` of a target open since
    reset is below the threshold: the step at which Eq. 7 reaches 0 in exact arithmetic.
    """
    new_pos = jnp.clip(pos + dt * current, 0.0, region)
    new_weight = jnp.maximum(0.0, weight - decay * weight0 * dt)
    gone = new_weight < threshold * weight0
    if steps_done is not None:
        gone = gone | (1.0 - decay * dt * steps_done < threshold)
    new_weight = jnp.where(gone, 0.0, new_weight)
    pos = jnp.where(is_open[:, None], new_pos, pos)
    weight = jnp.where(is_open, new_weight, weight)
    return pos, weight


def pairwise_distance(a, b):
    """``(A, 2), (B, 2) -> (A, B)`` Euclidean distances (Eq. 9)."""
    # Components apart, for the same reason as in current.vortex_current.
    dx = a[:, None, 0] - b[None, :, 0]
    dy = a[:, None, 1] - b[None, :, 1]
    return jnp.sqrt(dx * dx + dy * dy)


def salvage(dist, power, weight, candidates, salvage_radius):
    """Which candidate targets complete this step, and by whom (Eq. 10, docs/model.md).

    Args:
      dist: ``(N_u, N_m)`` distances at ``t+1``.
      power: ``(N_u,)`` salvage powers.
      weight: ``(N_m,)`` weights at ``t+1``.
      candidates: ``(N_m,)`` targets open at ``t`` whose weight at ``t+1`` is still positive
        (a target that dissolves this very step is gone and cannot be salvaged).
      salvage_radius: ``R_c``.

    Returns:
      ``(completed_now (N_m,), salvagers (N_u, N_m))``, both bool.
    """
    in_range = dist < salvage_radius
    total = jnp.sum(jnp.where(in_range, power[:, None], 0.0), axis=0)
    completed_now = candidates & (total >= weight)
    return completed_now, in_range & completed_now[None, :]
