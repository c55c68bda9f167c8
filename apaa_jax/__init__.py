"""apaa_jax: multi-AUV task allocation in ocean currents, reimplemented on JAX.

Layout (imports flow one way: experiments -> training -> learners/amendment -> env):

- :mod:`apaa_jax.env`: current field, scenarios, dynamics, rewards, observations, facade.
- :mod:`apaa_jax.policies`: non-learning allocators (random, greedy).
- :mod:`apaa_jax.training`: batched rollouts.
"""

__version__ = "0.1.0"
