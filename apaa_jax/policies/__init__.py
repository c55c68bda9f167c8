"""Non-learning allocators (random, greedy)."""

from apaa_jax.policies.baselines import POLICIES, greedy_policy, random_policy

__all__ = ["POLICIES", "greedy_policy", "random_policy"]
