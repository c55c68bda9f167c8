"""The team-level task sequence matrix (Sec. 5.1, Eq. 19; docs/apaa.md).

Row ``k`` holds one episode: every AUV's task sequence (targets in salvage order, padded with
-1), that episode's team cumulative reward ``V_R[k]``, the subtask rewards ``V_SR[k, m, :]``
and the entropy weights ``w_e[k, m]`` computed when the row entered.
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct


@struct.dataclass
class TSM:
    seq: jnp.ndarray
    """``(N, N_u, N_m)`` int32: ``seq[k, m, j]`` = AUV m's j-th target in row k, or -1."""
    v_r: jnp.ndarray
    """``(N,)`` TCR of each row (``V_R``)."""
    v_sr: jnp.ndarray
    """``(N, N_u, N_m)`` subtask rewards (``V_SR``); 0 where ``seq`` is -1."""
    w_e: jnp.ndarray
    """``(N, N_u)`` entropy weight of each row, fixed when it entered (Eq. 25)."""
    filled: jnp.ndarray
    """``(N,)`` bool: the row holds an episode."""

    @property
    def size(self) -> int:
        return self.v_r.shape[-1]


def init_tsm(size: int, num_auvs: int, num_targets: int) -> TSM:
    """An empty TSM of ``size`` rows (Table 5: N = 15)."""
    return TSM(
        seq=jnp.full((size, num_auvs, num_targets), -1, jnp.int32),
        v_r=jnp.zeros((size,), jnp.float32),
        v_sr=jnp.zeros((size, num_auvs, num_targets), jnp.float32),
        w_e=jnp.ones((size, num_auvs), jnp.float32),
        filled=jnp.zeros((size,), bool),
    )


def holds(tsm: TSM, seq):
    """Whether a filled row already holds exactly the task sequences ``seq`` (``(N_u, N_m)``)."""
    same = jnp.all(tsm.seq == seq, axis=(-2, -1))
    return jnp.any(same & tsm.filled)


def choose_row(tsm: TSM, tcr, seq=None, unique: bool = False):
    """Eq. 19: the row an episode of team reward ``tcr`` goes to, and whether it goes at all.

    An empty row is filled first (the lowest-index one); in a full TSM the episode replaces
    the lowest-``V_R`` row (the first on ties) only if ``tcr`` is strictly greater. With
    ``unique`` (``config.amendment.tsm_unique``), an episode whose sequences ``seq`` a row already
    holds is not admitted at all: Eq. 19 updates the TSM "when a new task sequence emerges",
    read literally (docs/apaa.md).
    """
    has_empty = ~jnp.all(tsm.filled)
    first_empty = jnp.argmin(tsm.filled)  # first False
    lowest = jnp.argmin(jnp.where(tsm.filled, tsm.v_r, jnp.inf))  # first on ties
    beats = tcr > tsm.v_r[lowest]
    row = jnp.where(has_empty, first_empty, lowest)
    admit = has_empty | beats
    if unique:
        admit = admit & ~holds(tsm, seq)
    return row.astype(jnp.int32), admit


def write_row(tsm: TSM, row, seq, tcr, sr, w_e) -> TSM:
    """``tsm`` with row ``row`` replaced by one episode."""
    return TSM(
        seq=tsm.seq.at[row].set(seq),
        v_r=tsm.v_r.at[row].set(tcr),
        v_sr=tsm.v_sr.at[row].set(jnp.where(seq >= 0, sr, 0.0)),
        w_e=tsm.w_e.at[row].set(w_e),
        filled=tsm.filled.at[row].set(True),
    )


def mean_reward(tsm: TSM):
    """``er``: mean ``V_R`` over the filled rows (0 for an empty TSM)."""
    n = jnp.sum(tsm.filled)
    return jnp.where(n > 0, jnp.sum(jnp.where(tsm.filled, tsm.v_r, 0.0)) / jnp.maximum(n, 1), 0.0)
