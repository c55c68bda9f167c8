"""Beam search over joint actions: a feasible, near-optimal plan to measure optimality gaps.

The environment is deterministic (docs/model.md), so a plan is a fixed ``(T, N_u)`` action
sequence from reset. :func:`beam_search` keeps ``width`` states and, at every step, expands
each of them by all ``17 ** N_u`` joint actions and keeps the ``width`` best distinct children.
The objective is the team reward ``metrics.tcr`` (``"tcr"``) or the completion reward
``metrics.task_reward`` (``"task"``). Each child has

    score = accumulated objective + completion_bound(child)          (optimistic)
    rank  = score - penalty_weight * open_steps_penalty(child)       ("tcr" only; else = score)

Rules of the search (one jitted ``lax.while_loop`` over steps, ``width``/``objective``/
``horizon`` static):

- **Bound.** :func:`completion_bound` is an admissible (never too low) estimate of the
  completion reward still to come; every other reward term is ``<= 0`` and counts as 0, so
  ``score`` is an upper bound on the objective of any continuation of the child.
- **Rank.** The children kept are the ``width`` best by ``rank``. For ``"tcr"`` the bound
  alone makes the beam lazy: staying costs ``0.5`` per AUV and step now, while the bound
  barely drops, so wide beams fill with plans that put off moving and pay later. ``rank``
  subtracts an estimate (not a bound: a drift that carries an AUV closer is free) of the step
  penalties still to come, :func:`open_steps_penalty`. ``penalty_weight = 0`` ranks by
  ``score``.
- **Branch and bound.** The best finished child seen so far is the *incumbent*. A child whose
  ``score`` is not above the incumbent's value cannot beat it and is dropped (finished ones
  included, which therefore never occupy a beam slot); the search stops when nothing is left
  or after ``horizon`` steps. The result is the better, by actual objective, of the incumbent
  and the best beam entry at the end.
- **Duplicates.** The future of a state depends only on ``(t, done, completed, auv_pos,
  auv_energy)``: an open target's position and weight are fixed functions of ``t`` (it has
  drifted and decayed since reset), a completed one never matters again, and ``auv_vel`` only
  feeds the observation. Children with equal keys, positions rounded to ``pos_quantum`` (1e-4 m)
  and energies to ``energy_quantum`` (1e-3 J), are the same state: only the best-ranked one
  (hence the one with the highest accumulated objective: bound and penalty are equal) is kept,
  the others get ``-inf`` before ``lax.top_k``. Keys are compared through a 64-bit hash (two
  32-bit murmur-mixed hashes of the rounded integers, :func:`state_key`) after one sort of all
  children of the step, so the rule is exact up to the rounding and a ~2^-64 collision chance.
- **Done states** stay done: they are expanded by joint action 0 only (the other 17^N_u - 1
  children get ``-inf``), so a finished plan never multiplies.
- **Exactness.** With ``width`` at least the number of distinct states of every step, every
  distinct state survives (pruning drops only children that cannot win), so the plan is
  optimal.
- **Memory.** Children are stepped and scored in chunks of parents (``lax.map`` with a batch
  size of about ``CHUNK_CANDIDATES / 17**N_u``), keeping only ``(score, rank, value, done,
  key)`` per child; the ``width`` survivors are stepped again from their parents. Peak memory
  is ``O(width * 17**N_u)`` scalars plus one chunk of states.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from apaa_jax.env.actions import NUM_ACTIONS
from apaa_jax.env.current import current_at, episode_time, speed_bound
from apaa_jax.env.dynamics import pairwise_distance
from apaa_jax.env.environment import reset, step
from apaa_jax.env.forecast import error_speed_bound, forecast_world, world_at, world_model
from apaa_jax.env.params import EnvParams, EnvState, EpisodeMetrics
from apaa_jax.play.rollout import replay

OBJECTIVES = ("tcr", "task")
"""``"tcr"``: maximise ``metrics.tcr``; ``"task"``: maximise ``metrics.task_reward``."""

CHUNK_CANDIDATES = 32768
"""At most about this many children are stepped together (``lax.map`` batch of parents)."""


@struct.dataclass
class PlanResult:
    """The best plan found by :func:`beam_search`."""

    actions: jnp.ndarray
    """``(T, N_u)`` int32 joint actions, ``T = max_steps``; 0 (stay) after the episode ends."""
    value: jnp.ndarray
    """The objective of the plan: ``metrics.tcr`` or ``metrics.task_reward``."""
    metrics: EpisodeMetrics
    """Episode metrics of the plan's final state."""


def joint_action_table(num_auvs: int) -> np.ndarray:
    """All ``17 ** num_auvs`` joint actions, ``(17 ** num_auvs, num_auvs)`` int32.

    Row ``r`` is ``r`` written in base 17, AUV 0 the most significant digit; row 0 is all-stay.
    """
    n = NUM_ACTIONS**num_auvs
    digits = np.unravel_index(np.arange(n), (NUM_ACTIONS,) * num_auvs)
    return np.stack(digits, axis=-1).astype(np.int32).reshape(n, num_auvs)


def current_speed_bound(params: EnvParams, grid: int = 801) -> jnp.ndarray:
    """An upper bound on the speed of the field that moves the sea (the truth, or the
    forecast in a planner's world, :func:`apaa_jax.env.forecast.world_at`) over the region:
    the bound of its base model (:func:`model_speed_bound`) plus that of a forecast's random
    error (:func:`apaa_jax.env.forecast.error_speed_bound`)."""
    base, error = world_model(params)
    bound = model_speed_bound(base, grid)
    return bound if error is None else bound + error_speed_bound(error) * 1.001


def model_speed_bound(params: EnvParams, grid: int = 801) -> jnp.ndarray:
    """An upper bound on ``|C(x)|`` of the truth's model over the region ``[0, L]^2``.

    The field is evaluated on a ``grid x grid`` lattice and a Lipschitz margin added (any point
    is within ``h / sqrt(2)`` of a lattice point): each Lamb-Oseen eddy has a velocity gradient
    of norm at most ``3 |G| / delta^2``, a paper-model eddy at most ``4 (|a_x| + |a_y|) /
    delta^2``. The result is capped by the analytic bound, the sum of the eddies' peak speeds
    (``0.6382 |G| / delta``, resp. ``sqrt(2) (|a_x| + |a_y|) / delta``). The unsteady and
    gridded models use their bound over every time (:func:`apaa_jax.env.current.speed_bound`).
    """
    if params.current_model not in ("vortex", "paper"):
        return speed_bound(params) * 1.001 + 1e-6
    sc = params.scenario
    delta = jnp.asarray(params.core_radius, jnp.float32)
    if params.current_model == "vortex":
        mag = jnp.sum(jnp.abs(sc.eddy_strength))
        lip = 3.0 * mag / delta**2
        analytic = 0.6382 * mag / delta
    else:
        mag = jnp.sum(jnp.abs(sc.eddy_coef))
        lip = 4.0 * mag / delta**2
        analytic = np.sqrt(2.0) * mag / delta
    axis = jnp.linspace(0.0, params.region, grid)
    xx, yy = jnp.meshgrid(axis, axis)
    points = jnp.stack([xx.reshape(-1), yy.reshape(-1)], axis=-1)
    speed = jnp.linalg.norm(current_at(points, params), axis=-1)
    h = params.region / (grid - 1)
    sampled = jnp.max(speed) + lip * h * np.sqrt(0.5)
    return jnp.minimum(sampled, analytic) * 1.001 + 1e-6


def _earliest_completion(state: EnvState, params: EnvParams, cmax):
    """Relaxed earliest completion of every target (see :func:`completion_bound`).

    Returns ``(ok, s, w_at)``, each ``(N_m,)``: the target is open and can still complete,
    the relaxed number of steps ``s >= 1`` until it can, and its weight then.
    """
    sc = params.scenario
    n_u = sc.num_auvs
    dt = params.dt
    w0 = sc.target_weight
    slack = 1e-4  # float rounding of distances: err on the optimistic side
    points = jnp.concatenate([state.auv_pos, state.target_pos], axis=0)
    drift = jnp.clip(points + dt * world_at(points, params, episode_time(state, params)),
                     0.0, params.region)
    p_next, m_next = drift[:n_u], drift[n_u:]
    y = pairwise_distance(p_next, m_next) - params.salvage_radius - slack  # (N_u, N_m)
    vmax = sc.auv_speed[:, None] * dt
    c2 = 2.0 * cmax * dt
    # min(x vmax, D) + c2 (x - 1) > y  <=>  x > (y + c2) / (vmax + c2)  and  x > 1 + (y - D) / c2
    rate = vmax + c2
    x_speed = jnp.where(rate > 0, (y + c2) / jnp.where(rate > 0, rate, 1.0), jnp.inf)
    x_speed = jnp.where(y <= 0, 0.0, x_speed)
    fmin = jnp.minimum(1.0, params.slow_fraction)
    denom = params.drag * fmin**2 * sc.auv_speed**2
    reach = jnp.where(denom > 0, state.auv_energy / jnp.where(denom > 0, denom, 1.0), jnp.inf)
    short_d = y - reach[:, None]
    x_energy = jnp.where(c2 > 0, 1.0 + short_d / jnp.where(c2 > 0, c2, 1.0), jnp.inf)
    x_energy = jnp.where(short_d <= 0, 0.0, x_energy)
    x = jnp.maximum(1.0, jnp.maximum(x_speed, x_energy))  # (N_u, N_m)

    # Power present once AUV i (row) has arrived: every AUV arriving no later.
    earlier = x[None, :, :] <= x[:, None, :]  # [i, i', j]
    power = jnp.sum(jnp.where(earlier, sc.auv_power[None, :, None], 0.0), axis=1)  # (N_u, N_m)
    decay = params.decay * w0 * dt  # weight lost per step
    w = state.target_weight
    short_w = w[None, :] - power - slack
    x_weight = jnp.where(decay > 0, short_w / jnp.where(decay > 0, decay, 1.0), jnp.inf)
    x_weight = jnp.where(short_w <= 0, 0.0, x_weight)
    s = jnp.min(jnp.maximum(x, x_weight), axis=0)  # (N_m,)
    s_safe = jnp.where(jnp.isfinite(s), s, 0.0)
    w_at = w - decay * s_safe
    t_done = state.t.astype(jnp.float32) + s_safe
    ok = state.open_targets() & jnp.isfinite(s) & (w_at > 0) & (t_done <= params.max_steps + 1e-3)
    return ok, s_safe, w_at


def completion_bound(state: EnvState, params: EnvParams, cmax) -> jnp.ndarray:
    """Optimistic completion reward still possible from ``state`` (summed over AUVs).

    A relaxation where every open target may be salvaged independently (an AUV may serve
    several targets at once) and time is continuous:

    - The next step is known up to the command: open target ``j`` moves to the known
      ``m_j = clip(mp_j + dt C(mp_j))``, and AUV ``i`` ends within ``dt vmax_i`` of
      ``p_i = clip(up_i + dt C(up_i))`` (the clip to the region is 1-Lipschitz). Every later
      step closes the gap by at most ``dt (vmax_i + 2 cmax)`` (``cmax`` from
      :func:`current_speed_bound`: current on the AUV and on the target). In all, the AUV propels at most ``D_i = eg_i / (k f^2 vmax_i^2)``
      metres with its remaining energy (``f = min(1, slow_fraction)``: the cheapest metres,
      Eq. 5). With ``y = |p_i - m_j| - R_c``, the AUV is within ``R_c`` after ``x`` steps only
      if ``min(x dt vmax_i, D_i) + 2 cmax dt (x - 1) > y``, which gives its earliest arrival
      ``x_ij >= 1``.
    - With AUV ``i`` the last to arrive, the AUVs with ``x_i'j <= x_ij`` bring power ``P``;
      they cannot lift the target before its weight ``w_j - alpha w0_j dt s`` is ``<= P``.
      ``s_j`` is the earliest such time over ``i``.
    - Target ``j`` counts ``N_u * e0_j * w_j(s_j) / w0_j`` (``r_c`` is paid to every AUV)
      if ``t + s_j <= max_steps`` and its weight is still positive then, else 0.

    Each relaxed arrival time is no later than any real one and the emergency only decreases
    with time, so the bound is never below what any continuation achieves. A finished state
    gets 0.
    """
    return _bound_and_penalty(state, params, cmax)[0]


def open_steps_penalty(state: EnvState, params: EnvParams, cmax) -> jnp.ndarray:
    """Estimated step penalties still to come while some target stays open (``>= 0``).

    The episode cannot end before every open target is resolved: completed, at the earliest
    after the relaxed ``s_j`` of :func:`completion_bound`, or, if it cannot complete,
    dissolved (``w_j / (alpha w0_j dt)`` steps), and never after ``max_steps``. On each of
    these steps but the last an AUV pays ``r_m = -move_penalty`` unless it gets closer to its
    nearest open target, and getting closer under its own power costs at least the slow
    energy reward. The estimate is ``N_u * min(move_penalty, energy_reward_coef * f^3) *
    (span - 1)`` with ``span`` the longest of those times. It is not a bound (a current may
    carry an AUV closer for free); it only ranks children.
    """
    return _bound_and_penalty(state, params, cmax)[1]


def _bound_and_penalty(state: EnvState, params: EnvParams, cmax):
    """``(completion_bound, open_steps_penalty)`` from one relaxed arrival computation."""
    sc = params.scenario
    ok, s, w_at = _earliest_completion(state, params, cmax)
    bound = sc.num_auvs * jnp.sum(jnp.where(ok, sc.target_emergency * w_at / sc.target_weight, 0.0))
    left = params.max_steps - state.t.astype(jnp.float32)
    decay = params.decay * sc.target_weight * params.dt
    w = state.target_weight
    dissolve = jnp.where(decay > 0, w / jnp.where(decay > 0, decay, 1.0), left)
    span = jnp.where(ok, s, jnp.minimum(dissolve, left))
    span = jnp.max(jnp.where(state.open_targets(), span, 0.0), initial=0.0)
    span = jnp.maximum(0.0, jnp.minimum(span, left) - 1.0)
    f = jnp.minimum(1.0, params.slow_fraction)
    per_step = jnp.minimum(params.move_penalty, params.energy_reward_coef * f**3)
    penalty = sc.num_auvs * per_step * span
    return jnp.where(state.done, 0.0, bound), jnp.where(state.done, 0.0, penalty)


_MIX1 = np.uint32(0x85EBCA6B)
_MIX2 = np.uint32(0xC2B2AE35)


def _fmix(h):
    """murmur3's 32-bit finaliser (uint32 in, uint32 out)."""
    h = h ^ (h >> 16)
    h = h * _MIX1
    h = h ^ (h >> 13)
    h = h * _MIX2
    return h ^ (h >> 16)


def _hash_constants(size: int) -> np.ndarray:
    rng = np.random.default_rng(0x5EA5A1)
    return (rng.integers(0, 2**32, size=(2, 2, size), dtype=np.uint64) | 1).astype(np.uint32)


def state_key(state: EnvState, pos_quantum: float = 1e-4, energy_quantum: float = 1e-3):
    """``(2,)`` uint32 hash of ``(t, done, completed, round(auv_pos), round(auv_energy))``.

    Two states with equal rounded fields have the same future (see the module docstring), so
    they get the same key. Each rounded integer is multiplied by a fixed random odd constant,
    offset by another and murmur-mixed; the mixed words are summed, twice with independent
    constants.
    """
    pos = jnp.round(state.auv_pos / pos_quantum).astype(jnp.int32).reshape(-1)
    energy = jnp.round(state.auv_energy / energy_quantum).astype(jnp.int32).reshape(-1)
    words = jnp.concatenate(
        [
            state.t.astype(jnp.int32)[None],
            state.done.astype(jnp.int32)[None],
            state.completed.astype(jnp.int32),
            pos,
            energy,
        ]
    ).astype(jnp.uint32)
    consts = _hash_constants(words.shape[0])
    mult, offset = jnp.asarray(consts[0]), jnp.asarray(consts[1])
    mixed = _fmix(words[None, :] * mult + offset)  # (2, K)
    return jnp.sum(mixed, axis=1, dtype=jnp.uint32)


def _objective(metrics: EpisodeMetrics, objective: str):
    return metrics.tcr if objective == "tcr" else metrics.task_reward


def _take(tree, idx):
    return jax.tree.map(lambda x: x[idx], tree)


def _chunk(width: int, n_act: int) -> int:
    """Parents per ``lax.map`` batch, about ``CHUNK_CANDIDATES`` children at most: a divisor
    of ``width`` if one is at least half that (no remainder batch to compile a second time)."""
    target = max(1, min(width, CHUNK_CANDIDATES // n_act))
    best = max(d for d in range(1, target + 1) if width % d == 0)
    return best if 2 * best >= target else target


def _check(params: EnvParams, width: int, objective: str, horizon):
    if objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    if not isinstance(width, (int, np.integer)) or isinstance(width, bool) or width < 1:
        raise ValueError(f"width must be a positive int, got {width!r}")
    horizon = params.max_steps if horizon is None else horizon
    if not isinstance(horizon, (int, np.integer)) or not 1 <= horizon <= params.max_steps:
        raise ValueError(f"horizon must be an int in 1..max_steps={params.max_steps}, got {horizon!r}")
    return int(width), int(horizon)


def beam_search(params: EnvParams, width: int, objective: str = "tcr",
                horizon: int | None = None, penalty_weight: float = 1.0) -> PlanResult:
    """Beam search over joint actions from reset (rules in the module docstring).

    Args:
      params: the scenario and constants (one scenario, no batch axis).
      width: beam width ``W`` (static). With ``W`` at least the number of distinct states of
        every step the search is exhaustive and the plan optimal.
      objective: ``"tcr"`` (team reward) or ``"task"`` (completion reward), static.
      horizon: steps searched, default ``max_steps``. After it every AUV stays (action 0) to
        ``max_steps``; the beam is ranked on the completed episodes.
      penalty_weight: weight of :func:`open_steps_penalty` in the rank of ``"tcr"`` children
        (0: rank by the optimistic score alone); ignored for ``"task"``. Not static.

    Returns:
      :class:`PlanResult`; ``replay(params, result.actions)`` reproduces ``result.metrics``
      (see :func:`replay_check`). A scenario with a forecast is planned on the forecast
      (:func:`apaa_jax.env.forecast.forecast_world`): the metrics are then the forecast
      world's, and ``replay(params, result.actions)`` scores the plan in the truth.
    """
    width, horizon = _check(params, width, objective, horizon)
    params = forecast_world(params)
    weight = jnp.asarray(penalty_weight if objective == "tcr" else 0.0, jnp.float32)
    return _beam_search(params, weight, width, objective, horizon)


@partial(jax.jit, static_argnames=("width", "objective", "horizon"))
def _beam_search(params: EnvParams, penalty_weight, width: int, objective: str,
                 horizon: int) -> PlanResult:
    n_u = params.scenario.num_auvs
    n_steps = params.max_steps
    table_np = joint_action_table(n_u)
    n_act = table_np.shape[0]
    table = jnp.asarray(table_np)
    cmax = current_speed_bound(params)
    neg_inf = jnp.float32(-jnp.inf)
    batch = _chunk(width, n_act)

    _, state0 = reset(None, params)
    beam = jax.tree.map(lambda x: jnp.broadcast_to(x, (width,) + x.shape), state0)
    valid = jnp.arange(width) == 0
    hist = jnp.zeros((width, n_steps, n_u), jnp.int32)

    def child(state, a):
        return step(None, state, a, params)[1]

    def expand(parent):
        state, ok = parent
        kids = jax.vmap(child, in_axes=(None, 0))(state, table)
        value = _objective(kids.metrics, objective)
        bound, penalty = jax.vmap(_bound_and_penalty, in_axes=(0, None, None))(kids, params, cmax)
        keep = ok & (~state.done | (jnp.arange(n_act) == 0))
        score = jnp.where(keep, value + bound, neg_inf)
        rank = score - penalty_weight * penalty
        keys = jax.vmap(state_key)(kids)
        return score, rank, value, kids.done, keys[:, 0], keys[:, 1]

    def search_step(carry):
        t, beam, valid, hist, inc = carry
        score, rank, value, done, h1, h2 = jax.lax.map(expand, (beam, valid), batch_size=batch)
        score, rank = score.reshape(-1), rank.reshape(-1)
        value, done = value.reshape(-1), done.reshape(-1)
        n = score.shape[0]

        # Incumbent: the best finished child so far (stepped below with the survivors).
        fin = jnp.where((score > neg_inf) & done, value, neg_inf)
        j = jnp.argmax(fin).astype(jnp.int32)
        better = fin[j] > inc[2]
        # Branch and bound: a child whose optimistic score cannot beat the incumbent goes
        # (finished children included: the incumbent holds the best of them).
        rank = jnp.where(score > jnp.maximum(inc[2], fin[j]), rank, neg_inf)

        # Duplicates: sort by (key, -rank); all but the first of a key get -inf.
        s1, s2, s_neg, s_idx = jax.lax.sort(
            (h1.reshape(-1), h2.reshape(-1), -rank, jnp.arange(n, dtype=jnp.int32)),
            num_keys=3,
        )
        dup = jnp.concatenate([jnp.zeros((1,), bool), (s1[1:] == s1[:-1]) & (s2[1:] == s2[:-1])])
        s_score = jnp.where(dup, neg_inf, -s_neg)
        top, pos = jax.lax.top_k(s_score, width)
        chosen = jnp.concatenate([s_idx[pos], j[None]])
        parent, joint = chosen // n_act, table[chosen % n_act]
        kids = jax.vmap(child)(_take(beam, parent), joint)
        kid_hist = hist[parent].at[:, t].set(joint)
        beam, hist = _take(kids, slice(0, width)), kid_hist[:width]
        cand = (_take(kids, width), kid_hist[width], _objective(kids.metrics, objective)[width])
        inc = jax.tree.map(lambda new, old: jnp.where(better, new, old), cand, inc)
        return t + 1, beam, top > neg_inf, hist, inc

    def searching(carry):
        t, _, valid, _, _ = carry
        return (t < horizon) & jnp.any(valid)

    inc0 = (state0, jnp.zeros((n_steps, n_u), jnp.int32), neg_inf)
    t0 = jnp.zeros((), jnp.int32)
    _, beam, valid, hist, inc = jax.lax.while_loop(
        searching, search_step, (t0, beam, valid, hist, inc0)
    )
    if horizon < n_steps:
        # Every AUV stays to the end (a no-op on finished or emptied entries).
        stay = jnp.zeros((n_u,), jnp.int32)

        def idle(b, _):
            return jax.vmap(child, in_axes=(0, None))(b, stay), None

        beam, _ = jax.lax.scan(idle, beam, None, length=n_steps - horizon)

    final_value = jnp.where(valid, _objective(beam.metrics, objective), neg_inf)
    b = jnp.argmax(final_value)
    inc_state, inc_hist, inc_value = inc
    use_inc = inc_value > final_value[b]
    best = jax.tree.map(lambda i, x: jnp.where(use_inc, i, x), inc_state, _take(beam, b))
    actions = jnp.where(use_inc, inc_hist, hist[b])
    return PlanResult(actions=actions, value=_objective(best.metrics, objective),
                      metrics=best.metrics)


def replay_check(params: EnvParams, result: PlanResult) -> EpisodeMetrics:
    """Metrics of the final state of ``replay`` of the plan in the world it was planned in
    (the forecast's, for a scenario with one; else the truth).

    Compare with ``result.metrics`` to confirm the plan reproduces what the planner reported.
    """
    _, final, _ = jax.jit(replay)(forecast_world(params), result.actions)
    return final.metrics
