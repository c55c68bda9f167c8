"""Small pure pieces every value learner shares: the target copy, the exploration schedule
and the discounts at episode ends. The paper's DDQN (:mod:`apaa_jax.learners.ddqn`) and the
generalist's learners (:mod:`apaa_jax.training.generalist_learners`) both call these."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def periodic_target(params, target_params, updates, period: int):
    """The target network after update number ``updates`` (counted from 1): a copy of
    ``params`` every ``period`` updates, else unchanged (``theta^-`` of Eq. 13)."""
    copy = (updates % period) == 0
    return jax.tree.map(lambda p, t: jnp.where(copy, p, t), params, target_params)


def decayed_epsilon(epsilon, decay: float, floor: float):
    """One step of the exploration schedule: ``max(floor, decay * epsilon)`` (Eq. 34 with
    ``floor = 0``)."""
    return jnp.maximum(epsilon * decay, floor)


def step_discounts(gamma: float, done):
    """``gamma`` per step, 0 where the step ended its episode: what a bootstrapped target
    (a TD target, GAE) multiplies the next value by."""
    return gamma * (1.0 - done.astype(jnp.float32))
