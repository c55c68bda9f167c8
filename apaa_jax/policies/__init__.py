"""Non-learning allocators, each ``policy(key, state, params) -> (N_u,)`` int32 actions.

``greedy`` (nearest open target), ``assign`` (optimal one-to-one assignment by estimated
time to reach) and ``coalition`` (sequential-greedy coalitions whose power covers a target)
all steer with current compensation (:mod:`apaa_jax.policies.steering`); ``heading`` is the
uncompensated nearest-target heading, ``random`` the uniform policy over the 17 actions and
``random-macro`` a uniformly random open target each step with the same steering (the floor
of a target-level policy). These are pure
functions of the model; the ``--policy`` name table, which adds trained policies (the
shipped generalist, ``run:DIR``), is :mod:`apaa_jax.named_policies`, above training.
"""

from apaa_jax.policies.assign import assign_policy
from apaa_jax.policies.baselines import (
    greedy_policy,
    heading_policy,
    random_macro_policy,
    random_policy,
)
from apaa_jax.policies.coalition import coalition_policy

CLASSICAL = {
    "random": random_policy,
    "random-macro": random_macro_policy,
    "heading": heading_policy,
    "greedy": greedy_policy,
    "assign": assign_policy,
    "coalition": coalition_policy,
}
"""Name -> classical (non-learning) policy."""

ALLOCATORS = ("greedy", "assign", "coalition")
"""The classical allocators every report compares the learners with."""

__all__ = ["ALLOCATORS", "CLASSICAL", "assign_policy", "coalition_policy", "greedy_policy",
           "heading_policy", "random_macro_policy", "random_policy"]
