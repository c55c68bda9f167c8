"""Sequential-greedy coalition allocation (CBBA-style), re-planned every step.

A target completes only when the AUVs within ``R_c`` together bring at least its weight in
salvage power (Eq. 10), so a one-to-one assignment can send a lone AUV to a target it can
never lift. This allocator instead forms a *coalition* per target: greedily, as the
sequential-greedy bundle phase of CBBA does with a shared score, it takes the target with
the best emergency per unit of coalition arrival time, gives it the fewest free AUVs (fastest
first) whose powers cover its weight, and repeats with the AUVs left.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from apaa_jax.env.current import episode_time
from apaa_jax.env.forecast import forecast_at
from apaa_jax.env.rewards import emergency
from apaa_jax.policies.steering import eta, next_target_pos, steer

LEFTOVER_MODES = ("coalition", "nearest")
"""Where :func:`coalition_plan` sends AUVs no coalition needs (see its ``leftover``)."""


def _coalitions(times, power, weight, free):
    """For every target, the coalition the free AUVs would form and its arrival time.

    Free AUVs join in order of arrival time (stable: lower index first on ties) until their
    summed power covers the weight; the coalition's arrival is its last member's, since the
    salvage needs all of them in range at once (Eq. 10).

    Args:
      times: ``(N_u, N_m)`` time-to-reach.
      power: ``(N_u,)`` salvage powers.
      weight: ``(N_m,)`` current weights.
      free: ``(N_u,)`` bool, AUVs not yet in a coalition.

    Returns:
      ``(members (N_u, N_m) bool, arrival (N_m,), coverable (N_m,) bool)``.
    """
    t = jnp.where(free[:, None], times, jnp.inf)
    order = jnp.argsort(t, axis=0, stable=True)  # (N_u, N_m): k-th fastest AUV per target
    p_sorted = jnp.where(free[order], power[order], 0.0)
    cum = jnp.cumsum(p_sorted, axis=0)  # power of the k+1 fastest free AUVs
    covered = cum >= weight[None, :]
    coverable = covered[-1]
    size = jnp.argmax(covered, axis=0)  # index of the last member needed (first True)
    rank = jnp.argsort(order, axis=0)  # rank of each AUV per target
    members = free[:, None] & (rank <= size[None, :]) & coverable[None, :]
    arrival = jnp.take_along_axis(jnp.sort(t, axis=0), size[None, :], axis=0)[0]
    return members, arrival, coverable


def coalition_plan(state, params, current=None, *, leftover="coalition"):
    """``(N_u,)`` target each AUV pursues under :func:`coalition_policy`; ``-1`` if none open.

    Up to ``N_m`` rounds (a ``lax.fori_loop``; a round with nothing left to allocate changes
    nothing). In each, every open, unallocated target that the free AUVs can cover gets the
    score ``emerg_j / max(T_j, dt)``: ``emerg_j = e0_j w_j / w0_j`` (Eq. 8 as scaled in
    docs/model.md) is the reward its completion pays now (Eq. 17), and it is earned no earlier
    than the coalition's arrival ``T_j``, so this is reward per unit of time committed.
    The ``dt`` floor makes targets reachable within one step equally urgent by time, and
    ranks them by emergency alone. The best target takes its coalition; ties go to the lower
    index. A target that even all free AUVs together cannot cover is skipped this step (its
    weight only decays, Eq. 7, so it may become coverable later).

    Args:
      state, params: environment state and parameters.
      current: ``(N_u, 2)`` current at the AUVs, evaluated here when not given.
      leftover: where AUVs in no coalition go. ``"coalition"``: the allocated target they
        reach first. Extra power changes nothing once the weight is covered, but an extra AUV
        that arrives before the slowest member can shorten the wait, and it makes the salvage
        robust to a member being swept out of range. ``"nearest"``: the open target they reach
        first, allocated or not, which pre-positions them at targets that decay into reach.
        Either falls back to the nearest open target when no coalition could be formed.

    Returns:
      ``(N_u,)`` int32 target indices, ``-1`` for every AUV when no target is open.
    """
    if leftover not in LEFTOVER_MODES:
        raise ValueError(f"leftover must be one of {LEFTOVER_MODES}, got {leftover!r}")
    sc = params.scenario
    n_u, n_m = state.auv_pos.shape[0], state.target_pos.shape[0]
    if current is None:
        current = forecast_at(state.auv_pos, params, episode_time(state, params))
    times = eta(state, params, current)
    is_open = state.open_targets()
    emerg = emergency(state.target_weight, sc.target_weight, sc.target_emergency)
    weight = state.target_weight

    def round_(_, carry):
        target, free, remaining = carry
        members, arrival, coverable = _coalitions(times, sc.auv_power, weight, free)
        ok = remaining & coverable
        score = jnp.where(ok, emerg / jnp.maximum(arrival, params.dt), -jnp.inf)
        best = jnp.argmax(score)
        take = ok[best]
        join = take & members[:, best]
        target = jnp.where(join, best, target)
        free = free & ~join
        remaining = remaining & ~(take & (jnp.arange(n_m) == best))
        return target, free, remaining

    init = (jnp.full((n_u,), -1, jnp.int32), jnp.ones((n_u,), bool), is_open)
    target, free, remaining = jax.lax.fori_loop(0, n_m, round_, init)

    allocated = is_open & ~remaining
    nearest = jnp.argmin(jnp.where(is_open[None, :], times, jnp.inf), axis=1)
    if leftover == "coalition":
        join = jnp.argmin(jnp.where(allocated[None, :], times, jnp.inf), axis=1)
        fallback = jnp.where(jnp.any(allocated), join, nearest)
    else:
        fallback = nearest
    target = jnp.where(target >= 0, target, fallback.astype(jnp.int32))
    return jnp.where(jnp.any(is_open), target, -1).astype(jnp.int32)


def coalition_policy(key, state, params, *, leftover="coalition"):
    """Coalition allocator: ``policy(key, state, params) -> (N_u,)`` int32 actions.

    Re-plans :func:`coalition_plan` every step and steers each AUV, current-compensated, at
    its target's position at ``t+1`` (:func:`~apaa_jax.policies.steering.steer`); everyone
    stays when no target is open. ``key`` is unused: the policy is deterministic. Bind
    ``leftover`` with :func:`functools.partial` for the other variant.
    """
    del key
    n_u = state.auv_pos.shape[0]
    cur = forecast_at(jnp.concatenate([state.auv_pos, state.target_pos], axis=0), params,
                      episode_time(state, params))
    cur_auv, cur_tgt = cur[:n_u], cur[n_u:]
    target = coalition_plan(state, params, cur_auv, leftover=leftover)
    goal = next_target_pos(state, params, cur_tgt)[jnp.clip(target, 0, None)]
    return steer(state, params, goal, has_goal=target >= 0, current=cur_auv)
