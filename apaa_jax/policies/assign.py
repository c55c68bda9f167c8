"""Optimal one-to-one assignment of AUVs to open targets, re-planned every step.

The solver is the Hungarian (Kuhn-Munkres) algorithm in its shortest-augmenting-path form
with row and column potentials, as :func:`optax.assignment.hungarian_algorithm` implements
it with ``lax`` loops (it compiles, vmaps and keeps static shapes). It was chosen over an
auction because it is exact on float costs as they are: an auction is only optimal for
integer costs with ``eps < 1/n``, which would mean quantising the time estimates (optimal
for the rounded costs, not the real ones) and tuning a scaling schedule. Its loops have a
fixed bound, so no iteration cap can cut it short.

Ties: the solver takes the first column of least reduced cost at every step, the same rule
as the hand-written solver this module used before, so the assignments (and every committed
allocator result) are the same, ties included (``tests/test_assign_optax.py``).
"""

from __future__ import annotations

import jax.numpy as jnp
import optax

from apaa_jax.env.current import episode_time
from apaa_jax.env.forecast import forecast_at
from apaa_jax.policies.steering import eta, next_target_pos, steer


def solve_assignment(cost):
    """Minimum-cost perfect matching of a square ``(n, n)`` cost matrix.

    Args:
      cost: ``(n, n)`` finite costs, row ``i`` to column ``j``.

    Returns:
      ``(n,)`` int32: the column matched to each row; a permutation of ``0..n-1`` minimising
      ``sum_i cost[i, col[i]]`` (up to float32 rounding of the potentials).
    """
    cost = jnp.asarray(cost, jnp.float32)
    n = cost.shape[0]
    # For a square matrix optax returns (row matched to column j, j) for j = 0..n-1.
    rows, cols = optax.assignment.hungarian_algorithm(cost)
    return jnp.zeros((n,), jnp.int32).at[rows].set(cols.astype(jnp.int32))


def assign_targets(cost, is_open):
    """Optimal one-to-one assignment of ``N_u`` agents to the open columns of ``cost``.

    Among the matchings that cover as many (agent, open target) pairs as possible,
    ``min(N_u, #open)``, returns one of least total cost. The rectangular, masked problem is
    padded to a square one: closed or padding columns cost ``C0 = max open cost + 1`` and
    padding rows cost 0. Because every agent can reach every open target (the bipartite
    graph is complete), a matching that leaves a free agent and a free open target is never
    optimal (re-matching that agent saves ``C0 - cost > 0``), so this padding yields the
    maximum cardinality without a huge "forbidden" constant that would swamp the float32
    potentials.

    Args:
      cost: ``(N_u, N_m)`` costs (e.g. :func:`~apaa_jax.policies.steering.eta`).
      is_open: ``(N_m,)`` bool, the targets that may be assigned.

    Returns:
      ``(N_u,)`` int32 target of each agent, ``-1`` for an agent left without one (more
      agents than open targets, or none open).
    """
    cost = jnp.asarray(cost, jnp.float32)
    n_u, n_m = cost.shape
    n = max(n_u, n_m)
    c0 = jnp.max(jnp.where(is_open[None, :], cost, -jnp.inf))
    c0 = jnp.where(jnp.any(is_open), c0 + 1.0, 1.0)
    real = jnp.where(is_open[None, :], cost, c0)
    square = jnp.full((n, n), c0, jnp.float32).at[:n_u, :n_m].set(real)
    square = square.at[n_u:, :].set(0.0)
    col = solve_assignment(square)[:n_u]
    valid = (col < n_m) & is_open[jnp.clip(col, 0, n_m - 1)]
    return jnp.where(valid, col, -1).astype(jnp.int32)


def assign_plan(state, params, current=None):
    """``(N_u,)`` target each AUV pursues under :func:`assign_policy`; ``-1`` if none is open.

    The one-to-one part minimises the summed time-to-reach (:func:`eta`), the classical
    linear assignment objective. An AUV left over (more AUVs than open targets) goes to the
    open target it reaches first: it cannot displace anyone, but added power may complete a
    target whose weight one AUV cannot cover (Eq. 10 sums the powers in range).

    ``current`` is the field at the AUVs, evaluated here when not given.
    """
    if current is None:
        current = forecast_at(state.auv_pos, params, episode_time(state, params))
    t = eta(state, params, current)
    is_open = state.open_targets()
    target = assign_targets(t, is_open)
    nearest = jnp.argmin(jnp.where(is_open[None, :], t, jnp.inf), axis=1).astype(jnp.int32)
    target = jnp.where(target >= 0, target, nearest)
    return jnp.where(jnp.any(is_open), target, -1).astype(jnp.int32)


def assign_policy(key, state, params):
    """Optimal-assignment allocator: ``policy(key, state, params) -> (N_u,)`` int32 actions.

    Re-plans :func:`assign_plan` every step (targets drift, dissolve and complete, so a
    plan made once goes stale) and steers each AUV, current-compensated, at its target's
    position at ``t+1`` (:func:`~apaa_jax.policies.steering.steer`). Everyone stays when no
    target is open. ``key`` is unused: the policy is deterministic.
    """
    del key
    n_u = state.auv_pos.shape[0]
    cur = forecast_at(jnp.concatenate([state.auv_pos, state.target_pos], axis=0), params,
                      episode_time(state, params))
    cur_auv, cur_tgt = cur[:n_u], cur[n_u:]
    target = assign_plan(state, params, cur_auv)
    goal = next_target_pos(state, params, cur_tgt)[jnp.clip(target, 0, None)]
    return steer(state, params, goal, has_goal=target >= 0, current=cur_auv)
