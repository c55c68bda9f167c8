"""Each AUV's task sequence and subtask rewards within one episode (Sec. 5.1; docs/apaa.md).

The amendment's own per-episode bookkeeping, fed by what
:func:`apaa_jax.env.environment.step` reports: ``info["salvagers"]`` (which AUV helped
salvage which target this step) and the step's rewards. At the end of an episode the
sequences and subtask rewards are one row of the task sequence matrix (Eq. 19).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct


@struct.dataclass
class TaskSequences:
    """One episode's task sequences so far (leading axes broadcast, e.g. ``E`` episodes)."""

    seq: jnp.ndarray
    """``(N_u, N_m)`` int32: targets each AUV salvaged, in completion order, padded with -1."""
    count: jnp.ndarray
    """``(N_u,)`` int32: salvages so far (the index ``j`` of the AUV's current subtask)."""
    subtask_reward: jnp.ndarray
    """``(N_u, N_m)`` subtask reward ``SR`` of each entry of ``seq`` (docs/apaa.md); 0 where
    padded."""
    since: jnp.ndarray
    """``(N_u,)`` reward summed since the AUV's previous salvage (or the episode start)."""


def init_sequences(num_auvs: int, num_targets: int) -> TaskSequences:
    """Empty sequences at the start of an episode."""
    return TaskSequences(
        seq=jnp.full((num_auvs, num_targets), -1, jnp.int32),
        count=jnp.zeros((num_auvs,), jnp.int32),
        subtask_reward=jnp.zeros((num_auvs, num_targets), jnp.float32),
        since=jnp.zeros((num_auvs,), jnp.float32),
    )


def record_step(seqs: TaskSequences, salvagers, reward, valid) -> TaskSequences:
    """Append one step's salvages to each AUV's task sequence (docs/apaa.md).

    Targets completed in the same step enter in index order. The subtask reward of the first
    one is the AUV's reward since its previous salvage, this step included; a second salvage
    in the same step covers an empty stretch of steps and gets 0. A step that did not happen
    (``valid`` False: the episode had ended) changes nothing.

    Args:
      salvagers: ``(N_u, N_m)`` bool, ``info["salvagers"]`` of the step.
      reward: ``(N_u,)`` the step's rewards ``r_i`` (Eq. 18).
      valid: scalar bool, ``info["valid"]``.
    """
    n_m = seqs.seq.shape[-1]
    since = seqs.since + reward
    s = salvagers.astype(jnp.int32)  # (N_u, N_m)
    # Earlier salvages this step, as a product with a constant strictly-upper-triangular
    # matrix: XLA:CPU lowers cumsum to a slow reduce-window.
    earlier = jnp.asarray(np.triu(np.ones((n_m, n_m), np.int32), k=1))
    rank = jnp.sum(s[:, :, None] * earlier[None, :, :], axis=1)
    slot = seqs.count[:, None] + rank
    hit = salvagers[:, :, None] & (slot[:, :, None] == jnp.arange(n_m)[None, None, :])
    targets = jnp.arange(n_m, dtype=jnp.int32)[None, :, None]
    filled = jnp.any(hit, axis=1)  # (N_u, slots)
    new_seq = jnp.sum(jnp.where(hit, targets, 0), axis=1)
    first = hit & (rank == 0)[:, :, None]
    first_slot = jnp.any(first, axis=1)
    new = TaskSequences(
        seq=jnp.where(filled, new_seq, seqs.seq),
        count=seqs.count + jnp.sum(s, axis=1),
        subtask_reward=jnp.where(first_slot, since[:, None],
                                 jnp.where(filled, 0.0, seqs.subtask_reward)),
        since=jnp.where(jnp.any(salvagers, axis=1), 0.0, since),
    )
    return jax.tree.map(lambda a, b: jnp.where(valid, a, b), new, seqs)
