"""Optimal one-to-one assignment of AUVs to open targets, re-planned every step.

The solver is the Hungarian (Kuhn-Munkres) algorithm in its shortest-augmenting-path form
with row and column potentials, written with ``lax`` loops so it compiles, vmaps and keeps
static shapes. It was chosen over an auction because it is exact on float costs as they
are: an auction is only optimal for integer costs with ``eps < 1/n``, which would mean
quantising the time estimates (optimal for the rounded costs, not the real ones) and tuning
a scaling schedule. Its loops have a fixed bound (``n`` rows, at most ``n + 1`` Dijkstra-like
iterations and ``n`` augmentation steps per row), so no iteration cap can cut it short.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from apaa_jax.env.current import current_at, episode_time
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
    # 1-based as in the textbook formulation: column 0 is a virtual start, row 0 unused.
    a = jnp.zeros((n + 1, n + 1), jnp.float32).at[1:, 1:].set(cost)
    cols = jnp.arange(n + 1)
    inf = jnp.float32(jnp.inf)

    def add_row(i, carry):
        u, v, p, way = carry
        p = p.at[0].set(i)
        minv = jnp.full((n + 1,), inf)
        used = jnp.zeros((n + 1,), bool)

        def search_cond(c):
            _, _, p, _, _, _, j0 = c
            return p[j0] != 0

        def search(c):
            # One Dijkstra step on reduced costs: grow the alternating tree by the cheapest
            # column, then shift potentials so every tree edge stays tight (reduced cost 0).
            u, v, p, way, minv, used, j0 = c
            used = used.at[j0].set(True)
            i0 = p[j0]
            reduced = a[i0] - u[i0] - v
            free = ~used & (cols > 0)
            better = free & (reduced < minv)
            minv = jnp.where(better, reduced, minv)
            way = jnp.where(better, j0, way)
            masked = jnp.where(free, minv, inf)
            j1 = jnp.argmin(masked)
            delta = masked[j1]
            u = u.at[p].add(jnp.where(used, delta, 0.0))
            v = jnp.where(used, v - delta, v)
            minv = jnp.where(free, minv - delta, minv)
            return u, v, p, way, minv, used, j1

        u, v, p, way, _, _, j0 = jax.lax.while_loop(
            search_cond, search, (u, v, p, way, minv, used, jnp.zeros((), jnp.int32))
        )

        def augment(c):
            p, j0 = c
            j1 = way[j0]
            return p.at[j0].set(p[j1]), j1

        p, _ = jax.lax.while_loop(lambda c: c[1] != 0, augment, (p, j0))
        return u, v, p, way

    init = (
        jnp.zeros((n + 1,), jnp.float32),
        jnp.zeros((n + 1,), jnp.float32),
        jnp.zeros((n + 1,), jnp.int32),
        jnp.zeros((n + 1,), jnp.int32),
    )
    _, _, p, _ = jax.lax.fori_loop(1, n + 1, add_row, init)
    # p[j] = row (1-based) matched to column j (1-based); invert to a column per row.
    col_of_row = jnp.zeros((n + 1,), jnp.int32).at[p[1:]].set(jnp.arange(n, dtype=jnp.int32))
    return col_of_row[1:]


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
        current = current_at(state.auv_pos, params, episode_time(state, params))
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
    cur = current_at(jnp.concatenate([state.auv_pos, state.target_pos], axis=0), params,
                     episode_time(state, params))
    cur_auv, cur_tgt = cur[:n_u], cur[n_u:]
    target = assign_plan(state, params, cur_auv)
    goal = next_target_pos(state, params, cur_tgt)[jnp.clip(target, 0, None)]
    return steer(state, params, goal, has_goal=target >= 0, current=cur_auv)
