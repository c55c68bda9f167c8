"""Current-compensating steering and time-to-reach estimates for the classical allocators.

An allocator decides *which* target each AUV pursues; this module decides *how* to get there
in one step of the eddy field. Both functions are pure, jittable and vmappable, and work for
any ``N_u``, ``N_m`` (static shapes, float32).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from apaa_jax.env.actions import NUM_ACTIONS, STAY, action_directions, action_speed_fractions
from apaa_jax.env.current import episode_time
from apaa_jax.env.forecast import forecast_at

ARRIVE_FRACTION = 0.8
"""Default ``arrive_radius`` of :func:`steer` as a fraction of ``R_c``.

The one-step prediction is exact up to float rounding, so the margin only has to absorb
rounding, while a goal in range is still counted as reached well inside ``R_c`` (Eq. 10
uses a strict ``<``).
"""

AVOID_FRACTION = 1.5
"""Default ``avoid_radius`` of :func:`steer` as a multiple of ``tau`` (Eq. 16)."""


def _action_velocities(state, params):
    """``(N_u, 17, 2)`` velocity each action would really command, refusal included.

    An action whose energy ``k |v|^3 dt`` (Eq. 5) exceeds the AUV's remaining energy is
    refused by the environment (docs/model.md) and drifts like stay, so it is scored as drift:
    otherwise a nearly empty AUV would keep "choosing" a full-speed move it cannot make.
    Returns ``(velocity, cost)``, cost ``(N_u, 17)`` the energy each action would spend.
    """
    sc = params.scenario
    dirs = action_directions()  # (17, 2)
    frac = action_speed_fractions(params.slow_fraction)  # (17,)
    speed = frac[None, :] * sc.auv_speed[:, None]  # (N_u, 17)
    vel = dirs[None, :, :] * speed[..., None]
    cost = params.drag * jnp.abs(speed) ** 3 * params.dt
    refused = cost > state.auv_energy[:, None]
    vel = jnp.where(refused[..., None], 0.0, vel)
    cost = jnp.where(refused, 0.0, cost)
    return vel, cost


def next_target_pos(state, params, current=None):
    """``(N_m, 2)`` where each target will be at ``t+1``: ``clip(mp + dt C(mp), 0, L)`` (Eq. 11).

    Salvage is checked against the targets' *new* positions (docs/model.md), so steering at this
    point instead of the present one removes the one-step lag an AUV would otherwise chase.
    Completed targets are frozen (docs/model.md) and keep their position. ``current`` is the field
    at the targets, evaluated here when not given.
    """
    if current is None:
        current = forecast_at(state.target_pos, params, episode_time(state, params))
    moved = jnp.clip(state.target_pos + params.dt * current, 0.0, params.region)
    return jnp.where(state.open_targets()[:, None], moved, state.target_pos)


def _pick(progress, cost, d_next, allowed, stay_fraction, arrive_radius):
    """The rules of :func:`steer` for one AUV over its ``(17,)`` allowed actions."""
    allowed = jnp.where(jnp.any(allowed), allowed, True)
    masked = jnp.where(allowed, progress, -jnp.inf)
    best = jnp.argmax(masked)
    drift = progress[STAY]
    stay_ok = allowed[STAY] & (drift > 0.0) & (drift >= stay_fraction * masked[best])
    reach = allowed & (d_next < arrive_radius)
    cheapest = jnp.min(jnp.where(reach, cost, jnp.inf))
    arrive = jnp.argmin(jnp.where(reach & (cost == cheapest), d_next, jnp.inf))
    return jnp.where(jnp.any(reach), arrive, jnp.where(stay_ok, STAY, best)).astype(jnp.int32)


def steer(state, params, goal_pos, has_goal=None, current=None, *, stay_fraction=0.5,
          arrive_radius=None, avoid_radius=None):
    """One current-compensated action per AUV toward ``goal_pos``.

    Each AUV scores all 17 actions by its *predicted one-step decrease in distance* to its
    goal, ``|up - g| - |clip(up + dt (v_k + C(up)), 0, L) - g|``. Eq. 6 evaluates the current
    at ``up(t)``, so this prediction is exact, not a linearisation. It was preferred over the
    ground velocity's component toward the goal, its first-order approximation, because the
    component keeps rewarding full speed when the goal is closer than one step, so the AUV
    overshoots and oscillates about the target. The exact decrease also counts the sideways
    drift an action fails to cancel, and the clip at the region's border.

    Then, in this order:

    1. *Arrival*: if some action lands within ``arrive_radius`` of the goal, take the
       cheapest such action (stay, then slow, then fast: Eq. 5 charges ``k |v|^3 dt``, so a
       slow step costs ``0.7^3 = 0.34`` of a fast one), and of equal cost the one that lands
       closest. Going faster buys nothing once the AUV is in salvage range (Eq. 10), and a
       coalition member that is already there waits for the others cheaply.
    2. *Drift*: take stay (action 0) when drift alone brings the AUV strictly closer and by
       at least ``stay_fraction`` of the best action's decrease. Stay costs no energy; on the
       fast AUVs of the paper scenario a full-speed step costs ``3.425 * 27 = 92.5`` J of 600,
       so riding a helpful current makes the energy last.
    3. Otherwise the action with the largest decrease (first on ties, so stay wins a tie).

    *Collision avoidance*: AUVs sent to one target would otherwise all aim at the same point
    and collide (Eq. 16 charges both), while salvage only needs them within ``R_c``. So the
    AUVs decide in index order, each applying the rules above to the actions that land at
    least ``avoid_radius`` from where the AUVs already decided (and those without a goal)
    will be; the prediction is exact, so this avoids every collision between them unless an
    AUV has no such action, in which case it ignores the others.

    Args:
      state: the :class:`~apaa_jax.env.params.EnvState`.
      params: the :class:`~apaa_jax.env.params.EnvParams`.
      goal_pos: ``(N_u, 2)`` goal of each AUV (e.g. :func:`next_target_pos` of its target).
      has_goal: ``(N_u,)`` bool; an AUV without a goal stays (action 0). Default: all True.
      current: ``(N_u, 2)`` current at the AUVs, evaluated here when not given (pass it when
        the caller already has it, to evaluate the field once per step).
      stay_fraction: how much of the best achievable one-step progress drift alone must make
        for the AUV to save its energy and drift. 0 means "stay whenever drift helps at all",
        1 means "only when no action beats drift"; values above 1 never choose to drift
        except on a tie with the best action.
      arrive_radius: distance to the goal that counts as arrived; default ``0.8 R_c``.
      avoid_radius: least predicted distance to another AUV; default ``1.5 tau``
        (``params.collision_radius``); 0 turns avoidance off.

    Returns:
      ``(N_u,)`` int32 actions in ``0..16``.
    """
    n_u = state.auv_pos.shape[0]
    if current is None:
        current = forecast_at(state.auv_pos, params, episode_time(state, params))
    if has_goal is None:
        has_goal = jnp.ones((n_u,), bool)
    if arrive_radius is None:
        arrive_radius = ARRIVE_FRACTION * params.salvage_radius
    if avoid_radius is None:
        avoid_radius = AVOID_FRACTION * params.collision_radius
    goal_pos = jnp.asarray(goal_pos, jnp.float32)

    vel, cost = _action_velocities(state, params)  # (N_u, 17, 2), (N_u, 17)
    pos = state.auv_pos[:, None, :]
    nxt = jnp.clip(pos + params.dt * (vel + current[:, None, :]), 0.0, params.region)
    d_now = jnp.linalg.norm(state.auv_pos - goal_pos, axis=-1)  # (N_u,)
    d_next = jnp.linalg.norm(nxt - goal_pos[:, None, :], axis=-1)  # (N_u, 17)
    progress = d_now[:, None] - d_next

    def decide(carry, i):
        placed, is_placed = carry
        gap = jnp.linalg.norm(nxt[i][:, None, :] - placed[None, :, :], axis=-1)  # (17, N_u)
        others = is_placed & (jnp.arange(n_u) != i)
        allowed = jnp.all(jnp.where(others[None, :], gap >= avoid_radius, True), axis=1)
        action = _pick(progress[i], cost[i], d_next[i], allowed, stay_fraction, arrive_radius)
        action = jnp.where(has_goal[i], action, STAY)
        return (placed.at[i].set(nxt[i, action]), is_placed.at[i].set(True)), action

    # AUVs without a goal drift (stay), so where they will be is known before anyone decides.
    init = (nxt[:, STAY], ~has_goal)
    _, actions = jax.lax.scan(decide, init, jnp.arange(n_u))
    return jnp.clip(actions, 0, NUM_ACTIONS - 1).astype(jnp.int32)


def affordable_speed(state, params):
    """``(N_u,)`` fastest speed each AUV can still pay for this step (Eq. 5, docs/model.md).

    ``vmax`` if a full-speed step is affordable, else ``slow_fraction * vmax`` if a slow one
    is, else 0: an AUV that has spent its energy only drifts, and time estimates that ignored
    it would keep assigning it targets it can no longer reach.
    """
    sc = params.scenario
    vmax = sc.auv_speed
    slow = params.slow_fraction * vmax
    e = state.auv_energy
    step_cost = lambda v: params.drag * v**3 * params.dt  # noqa: E731
    return jnp.where(step_cost(vmax) <= e, vmax, jnp.where(step_cost(slow) <= e, slow, 0.0))


def eta(state, params, current=None, *, min_speed_fraction=0.1):
    """``(N_u, N_m)`` estimated time for each AUV to reach each target.

    ``distance / max(v + c_along, min_speed_fraction * vmax)``, where ``v`` is the AUV's
    affordable speed (:func:`affordable_speed`, ``vmax`` while its energy lasts) and
    ``c_along`` the component of the current at the AUV along the straight line to the
    target (Eq. 6 adds the current to the commanded velocity). A current can add to or
    subtract from the speed toward a target; the floor keeps a head current from making the
    estimate negative or infinite, so the allocators still rank such targets (as far away)
    instead of dividing by zero. The estimate is deliberately cheap: it ignores that the
    current changes along the way and that targets drift (Eq. 11); re-planning every step
    corrects for both.

    Args:
      state, params: environment state and parameters.
      current: ``(N_u, 2)`` current at the AUVs, evaluated here when not given.
      min_speed_fraction: floor of the effective speed as a fraction of ``vmax``.
    """
    sc = params.scenario
    if current is None:
        current = forecast_at(state.auv_pos, params, episode_time(state, params))
    delta = state.target_pos[None, :, :] - state.auv_pos[:, None, :]  # (N_u, N_m, 2)
    dist = jnp.linalg.norm(delta, axis=-1)
    safe = jnp.where(dist > 0.0, dist, 1.0)
    unit = jnp.where((dist > 0.0)[..., None], delta / safe[..., None], 0.0)
    along = jnp.sum(current[:, None, :] * unit, axis=-1)
    speed = affordable_speed(state, params)[:, None] + along
    floor = min_speed_fraction * sc.auv_speed[:, None]
    return (dist / jnp.maximum(speed, floor)).astype(jnp.float32)
