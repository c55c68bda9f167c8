"""Offline planners over joint actions: yardsticks for the optimality gap of learned policies."""

from apaa_jax.planning.beam import (
    OBJECTIVES,
    PlanResult,
    beam_search,
    completion_bound,
    current_speed_bound,
    joint_action_table,
    open_steps_penalty,
    replay_check,
    state_key,
)

__all__ = [
    "OBJECTIVES",
    "PlanResult",
    "beam_search",
    "completion_bound",
    "current_speed_bound",
    "joint_action_table",
    "open_steps_penalty",
    "replay_check",
    "state_key",
]
