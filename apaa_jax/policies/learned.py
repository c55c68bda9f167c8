"""The shipped pretrained generalist as a policy: ``POLICIES["learned"]``."""

from __future__ import annotations


def learned_policy(key, state, params):
    """The pretrained attention generalist, greedy: any fleet size, any number of targets.

    The weights load on first use. The import is deferred because the trainer that made them
    depends on this package's allocators (its imitation teacher), not the other way round.
    """
    from apaa_jax.training.runs import pretrained_policy

    return pretrained_policy()(key, state, params)
