"""Non-learning allocators, each ``policy(key, state, params) -> (N_u,)`` int32 actions.

``greedy`` (nearest open target), ``assign`` (optimal one-to-one assignment by estimated
time to reach) and ``coalition`` (sequential-greedy coalitions whose power covers a target)
all steer with current compensation (:mod:`apaa_jax.policies.steering`); ``heading`` is the
uncompensated nearest-target heading and ``random`` the uniform policy. ``learned`` is the
pretrained attention generalist shipped with the package (``docs/generalization.md``).
"""

from apaa_jax.policies.assign import assign_policy
from apaa_jax.policies.baselines import greedy_policy, heading_policy, random_policy
from apaa_jax.policies.coalition import coalition_policy
from apaa_jax.policies.learned import learned_policy

POLICIES = {
    "random": random_policy,
    "heading": heading_policy,
    "greedy": greedy_policy,
    "assign": assign_policy,
    "coalition": coalition_policy,
    "learned": learned_policy,
}
"""Name -> policy, as the CLI's ``--policy`` spells them."""

ALLOCATORS = ("greedy", "assign", "coalition")
"""The classical allocators every report compares the learners with."""

__all__ = ["ALLOCATORS", "POLICIES", "assign_policy", "coalition_policy", "greedy_policy",
           "heading_policy", "learned_policy", "random_policy"]
