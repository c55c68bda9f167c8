"""A fixed-capacity circular replay buffer as a pytree (uniform sampling)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Transition:
    """One AUV's step ``<s, a, r, s'>`` (Algorithm 1 line 17) plus its discount."""

    obs: jnp.ndarray
    action: jnp.ndarray
    reward: jnp.ndarray
    next_obs: jnp.ndarray
    discount: jnp.ndarray
    """``gamma``, or 0 where the step terminated the episode."""


@struct.dataclass
class ReplayBuffer:
    data: Transition
    """Leaves of shape ``(capacity, ...)``."""
    ptr: jnp.ndarray
    """Next slot to write (int32)."""
    size: jnp.ndarray
    """Filled slots (int32), at most ``capacity``."""

    @property
    def capacity(self) -> int:
        return self.data.action.shape[0]


def init_buffer(example: Transition, capacity: int) -> ReplayBuffer:
    """Empty buffer whose slots are shaped like ``example`` (one unbatched transition)."""
    data = jax.tree.map(lambda x: jnp.zeros((capacity, *jnp.shape(x)), jnp.asarray(x).dtype), example)
    return ReplayBuffer(data=data, ptr=jnp.zeros((), jnp.int32), size=jnp.zeros((), jnp.int32))


def add_masked(buffer: ReplayBuffer, batch: Transition, mask) -> ReplayBuffer:
    """Append the rows of ``batch`` (leading axis ``B``) where ``mask`` is True, in order.

    Static shapes: rows are scattered to consecutive slots after ``ptr`` and masked rows go to
    an out-of-range index that the scatter drops. When more than ``capacity`` rows are valid
    only the last ``capacity`` are written, so no slot is written twice.
    """
    cap = buffer.capacity
    mask = mask.astype(bool)
    rank = jnp.cumsum(mask.astype(jnp.int32)) - 1
    n = jnp.sum(mask.astype(jnp.int32))
    keep = mask & (rank >= n - cap)
    slot = jnp.where(keep, (buffer.ptr + rank) % cap, cap)

    def put(store, rows):
        return store.at[slot].set(rows.astype(store.dtype), mode="drop")

    data = jax.tree.map(put, buffer.data, batch)
    return ReplayBuffer(
        data=data, ptr=(buffer.ptr + n) % cap, size=jnp.minimum(buffer.size + n, cap)
    )


def sample_indices(buffer: ReplayBuffer, key, batch_size: int) -> jnp.ndarray:
    """``(batch_size,)`` slots drawn uniformly with replacement from the filled ones."""
    return jax.random.randint(key, (batch_size,), 0, jnp.maximum(buffer.size, 1))


def gather(buffer: ReplayBuffer, idx) -> Transition:
    """The transitions in slots ``idx``."""
    return jax.tree.map(lambda x: x[idx], buffer.data)


def sample_uniform(buffer: ReplayBuffer, key, batch_size: int) -> Transition:
    """``batch_size`` transitions drawn uniformly with replacement from the filled slots."""
    return gather(buffer, sample_indices(buffer, key, batch_size))
