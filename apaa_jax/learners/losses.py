"""Small pure loss functions in the rlax style, each on plain arrays."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def double_q_td_error(q_tm1, a_tm1, r_t, discount_t, q_t_value, q_t_selector):
    """Double-Q TD error of one transition (Eq. 13).

    ``r_t + discount_t * q_t_value[argmax q_t_selector] - q_tm1[a_tm1]``: the online network
    (``q_t_selector``) picks the next action and the target network (``q_t_value``) values it.
    ``discount_t`` is ``gamma`` for a non-terminal step and 0 at termination; truncation keeps
    ``gamma`` (the episode was cut, not finished).
    """
    best = jnp.argmax(q_t_selector)
    target = jax.lax.stop_gradient(r_t + discount_t * q_t_value[best])
    return target - q_tm1[a_tm1]


batched_double_q_td_error = jax.vmap(double_q_td_error)
""":func:`double_q_td_error` over a leading batch axis."""


def l2_loss(x):
    """``0.5 x^2`` elementwise (so its gradient is ``x``)."""
    return 0.5 * jnp.square(x)


def l2_regularization_mask(params):
    """True on kernels, False on biases: MATLAB's default L2Regularization (BiasL2Factor 0)."""
    from flax.traverse_util import path_aware_map

    return path_aware_map(lambda path, _: path[-1] == "kernel", params)


def large_margin_loss(q, expert_action, valid, margin):
    """Large-margin imitation loss of one state (DQfD's supervised term).

    ``max_a [q_a + margin * (a != expert_action)] - q[expert_action]`` over the ``valid``
    choices: zero once the expert's choice leads every other valid one by ``margin``.
    """
    bonus = jnp.where(jnp.arange(q.shape[-1]) == expert_action, 0.0, margin)
    best = jnp.max(jnp.where(valid, q + bonus, -jnp.inf))
    return best - q[expert_action]
