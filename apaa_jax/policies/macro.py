"""Target-level (macro) actions: each AUV picks a target to pursue, or stays.

A macro action ``m_i`` in ``0..N_m`` means ``0`` = stay (motion action 0) and ``1 + j`` =
pursue target ``j``. The current-compensated steering of :mod:`apaa_jax.policies.steering`
turns it into one of the 17 motion actions for this step, exactly as the classical allocators
do, so a learner on this interface learns the allocation and reuses steering that is already
tested. A choice of a target that is no longer open also stays.
"""

from __future__ import annotations

import jax.numpy as jnp

from apaa_jax.env.current import episode_time
from apaa_jax.env.forecast import forecast_at
from apaa_jax.policies.steering import next_target_pos, steer

STAY_MACRO = 0
"""The macro action that stays (drifts) this step."""


def macro_to_motion(state, params, macro, current=None):
    """``(N_u,)`` macro actions -> ``(N_u,)`` int32 motion actions in ``0..16``.

    Args:
      state, params: the environment state and parameters.
      macro: ``(N_u,)`` ints in ``0..N_m``.
      current: optional ``(N_u + N_m, 2)`` current at the AUVs then the targets.
    """
    n_u = state.auv_pos.shape[0]
    if current is None:
        current = forecast_at(jnp.concatenate([state.auv_pos, state.target_pos], axis=0), params,
                              episode_time(state, params))
    cur_auv, cur_tgt = current[:n_u], current[n_u:]
    macro = jnp.asarray(macro, jnp.int32)
    target = jnp.clip(macro - 1, 0, state.target_pos.shape[0] - 1)
    has_goal = (macro > STAY_MACRO) & state.open_targets()[target]
    goal = next_target_pos(state, params, cur_tgt)[target]
    return steer(state, params, goal, has_goal=has_goal, current=cur_auv)


def macro_from_targets(target):
    """The macro actions of target indices as :func:`~apaa_jax.policies.coalition.coalition_plan`
    returns them (``-1`` = none -> stay)."""
    return jnp.where(target >= 0, target + 1, STAY_MACRO).astype(jnp.int32)
