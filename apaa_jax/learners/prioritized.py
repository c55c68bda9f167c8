"""Proportional prioritized experience replay (Schaul et al., 2016) for DDQN (docs/training.md).

docs/training.md: proportional priorities on DDQN, priority exponent ``alpha``, ``beta``
annealed linearly and priority ``eps``, with the defaults of
:class:`~apaa_jax.learners.defaults.PERConfig`.

Proportional variant (Schaul et al. 2016, Sec. 3.3): slot ``i`` stores the priority
``p_i = (|delta_i| + eps)^alpha`` (``alpha`` already applied), is sampled with probability
``P(i) = p_i / sum_j p_j`` over the filled slots, and its update is scaled by the importance
weight ``w_i = (N * P(i))^(-beta)``, ``N`` the number of filled slots. Rows enter with the
largest priority stored so far, so every transition is replayed at least once with high
probability.

Design choices (all functions are pure, jittable and vmappable, with static shapes, float32):

- No sum tree. A tree of cumulative float32 partial sums updated incrementally drifts from the
  true sums. Instead :func:`sample_prioritized` takes a fresh float32 ``cumsum`` of the
  priority vector at every call, which is exact up to the rounding of that one cumsum (a 100k
  cumsum per update is cheap on an accelerator).
- Stratified sampling as in Schaul et al. (Appendix B.2.1): the total mass is split into ``B``
  equal segments, one uniform is drawn in each, and its slot is found by ``searchsorted`` on
  the cumsum. Marginally each draw has probability ``P(i)``; the batch is less variable than
  ``B`` independent draws.
- Weights are normalised by the largest weight *in the batch* (so the batch maximum is 1), not
  by the buffer-wide maximum of Schaul et al.'s Algorithm 1 line 10; this only rescales the
  loss of a batch by a positive constant.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from apaa_jax.learners import replay_buffer as rb
from apaa_jax.learners.defaults import PERConfig

ALPHA = PERConfig.alpha
"""Priority exponent (docs/training.md)."""
BETA0 = PERConfig.beta0
"""Initial importance-sampling exponent (docs/training.md)."""
BETA1 = PERConfig.beta1
"""Final importance-sampling exponent (docs/training.md)."""
PRIORITY_EPS = PERConfig.eps
"""Added to ``|td|`` so that no stored transition has zero priority (docs/training.md)."""


@struct.dataclass
class PrioritizedBuffer:
    """A :class:`~apaa_jax.learners.replay_buffer.ReplayBuffer` with proportional priorities."""

    pool: rb.ReplayBuffer
    """The transitions, ``ptr`` and ``size``, written exactly as by ``replay_buffer.add_masked``."""
    priorities: jnp.ndarray
    """``(capacity,)`` float32 ``p_i = (|td_i| + eps)^alpha``; 0 for empty slots."""
    max_priority: jnp.ndarray
    """Scalar float32: running maximum of the stored priorities (starts at 1.0); new rows get it."""

    @property
    def capacity(self) -> int:
        return self.pool.capacity


def init_prioritized(example: rb.Transition, capacity: int) -> PrioritizedBuffer:
    """Empty prioritized buffer whose slots are shaped like ``example`` (one transition).

    All priorities are 0 and ``max_priority`` is 1.0 (Schaul et al. 2016, Algorithm 1: ``p_1 = 1``).
    """
    return PrioritizedBuffer(
        pool=rb.init_buffer(example, capacity),
        priorities=jnp.zeros((capacity,), jnp.float32),
        max_priority=jnp.ones((), jnp.float32),
    )


def _write_slots(ptr, mask, capacity: int):
    """The slot each row of a masked append goes to, ``capacity`` (dropped) for unwritten rows.

    The same formula as ``replay_buffer.add_masked`` (kept in sync by ``tests/test_per.py``):
    valid rows go, in order, to consecutive slots after ``ptr`` modulo ``capacity``; masked rows
    and all but the last ``capacity`` valid rows go to the out-of-range index ``capacity``.
    """
    mask = mask.astype(bool)
    rank = jnp.cumsum(mask.astype(jnp.int32)) - 1
    n = jnp.sum(mask.astype(jnp.int32))
    keep = mask & (rank >= n - capacity)
    return jnp.where(keep, (ptr + rank) % capacity, capacity)


def add_masked_prioritized(buf: PrioritizedBuffer, batch: rb.Transition, mask) -> PrioritizedBuffer:
    """Append the rows of ``batch`` where ``mask`` is True, each with priority ``max_priority``.

    The data, ``ptr`` and ``size`` follow ``replay_buffer.add_masked`` exactly (it does the
    write); the priorities are scattered to the same slots (Schaul et al. 2016, Algorithm 1
    line 6: ``p_t = max_{i<t} p_i``). Overwritten slots lose their old priority.
    """
    slot = _write_slots(buf.pool.ptr, mask, buf.capacity)
    priorities = buf.priorities.at[slot].set(buf.max_priority, mode="drop")
    return buf.replace(pool=rb.add_masked(buf.pool, batch, mask), priorities=priorities)


def sample_prioritized(buf: PrioritizedBuffer, key, batch_size: int, beta):
    """Stratified proportional sample: ``(batch, indices (B,), weights (B,))``.

    ``P(i) = p_i / sum_j p_j`` over the filled slots (``p`` already includes ``alpha``), drawn
    by one uniform in each of ``B`` equal segments of the total mass and a ``searchsorted`` on
    a fresh float32 cumsum, with indices clamped to the filled slots. Importance weights
    ``w_i = (N P(i))^(-beta)`` with ``N = size`` (Schaul et al. 2016, Sec. 3.4), divided by their
    batch maximum. On an empty buffer the indices are 0 and the weights 1.
    """
    cap = buf.capacity
    size = buf.pool.size
    filled = jnp.arange(cap) < size
    p = jnp.where(filled, buf.priorities, 0.0).astype(jnp.float32)
    cdf = jnp.cumsum(p)
    total = cdf[-1]
    u = (jnp.arange(batch_size, dtype=jnp.float32) + jax.random.uniform(key, (batch_size,)))
    u = u * (total / batch_size)
    idx = jnp.searchsorted(cdf, u, side="right").astype(jnp.int32)
    idx = jnp.clip(idx, 0, jnp.maximum(size - 1, 0))

    prob = p[idx] / jnp.where(total > 0, total, 1.0)
    n = jnp.maximum(size, 1).astype(jnp.float32)
    w = (n * prob) ** (-jnp.asarray(beta, jnp.float32))
    w = w / jnp.max(w)
    w = jnp.where(total > 0, w, 1.0).astype(jnp.float32)
    batch = jax.tree.map(lambda x: x[idx], buf.pool.data)
    return batch, idx, w


def update_priorities(buf: PrioritizedBuffer, indices, td, alpha=ALPHA,
                      eps=PRIORITY_EPS) -> PrioritizedBuffer:
    """Write ``p = (|td| + eps)^alpha`` at ``indices`` and raise ``max_priority`` to ``max p``.

    Schaul et al. 2016, Algorithm 1 line 12. When ``indices`` repeats a slot (sampling is with
    replacement) the scatter keeps one of that slot's new values, unspecified which; all are
    from the same update, so any is a valid priority for it.
    """
    p = (jnp.abs(td.astype(jnp.float32)) + eps) ** alpha
    p = p.astype(jnp.float32)
    priorities = buf.priorities.at[indices].set(p)
    return buf.replace(priorities=priorities,
                       max_priority=jnp.maximum(buf.max_priority, jnp.max(p)))


def beta_schedule(progress, beta0=BETA0, beta1=BETA1):
    """Linear anneal of the importance exponent, ``beta0 -> beta1`` as ``progress`` goes 0 -> 1.

    ``progress`` (e.g. updates done / total updates) is clipped to ``[0, 1]`` (docs/training.md;
    Schaul et al. 2016, Sec. 3.4).
    """
    t = jnp.clip(jnp.asarray(progress, jnp.float32), 0.0, 1.0)
    return (beta0 + (beta1 - beta0) * t).astype(jnp.float32)
