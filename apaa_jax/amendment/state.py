"""Everything APAA carries between episodes, and its update after one episode (Alg. 1 l. 21)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from apaa_jax.amendment.apam import compute_apam, insert_episode, update_momentum
from apaa_jax.amendment.config import AmendmentConfig
from apaa_jax.amendment.tsm import TSM, init_tsm


@struct.dataclass
class AmendmentState:
    tsm: TSM
    """The task sequence matrix (Sec. 5.1)."""
    min_r: jnp.ndarray
    """``MIN_R``: the lowest episode TCR seen so far (Eq. 20)."""
    max_r: jnp.ndarray
    """``MAX_R``: the highest episode TCR seen so far."""
    apam: jnp.ndarray
    """``(N_u, N_m, N_m)`` current APAM (Eq. 30)."""
    momentum: jnp.ndarray
    """``(N_u, N_m, N_m)`` ``Delta apam`` (Eq. 31)."""
    changes: jnp.ndarray
    """Number of episodes that entered the TSM (int32), for logs."""


def init_amendment(cfg: AmendmentConfig, num_auvs: int, num_targets: int) -> AmendmentState:
    zeros = jnp.zeros((num_auvs, num_targets, num_targets), jnp.float32)
    return AmendmentState(
        tsm=init_tsm(cfg.tsm_size, num_auvs, num_targets),
        min_r=jnp.asarray(jnp.inf, jnp.float32),
        max_r=jnp.asarray(-jnp.inf, jnp.float32),
        apam=zeros,
        momentum=zeros,
        changes=jnp.zeros((), jnp.int32),
    )


def observe_episode(cfg: AmendmentConfig, state: AmendmentState, seq, tcr, sr) -> AmendmentState:
    """After one episode: running ``MIN_R``/``MAX_R``, TSM update (Eq. 19), new APAM
    (Eqs. 20-30) and momentum (Eq. 31).

    ``seq``, ``sr``: ``(N_u, N_m)`` task sequences and subtask rewards; ``tcr``: team reward.
    """
    min_r = jnp.minimum(state.min_r, tcr)
    max_r = jnp.maximum(state.max_r, tcr)
    tsm, changed = insert_episode(state.tsm, seq, tcr, sr, cfg.entropy_clip, cfg.tsm_unique)
    apam = compute_apam(tsm, min_r, max_r, cfg.eta, cfg.terms, cfg.renormalize)
    momentum = update_momentum(state.momentum, apam, state.apam, changed, cfg.w2, cfg.w3)
    return AmendmentState(tsm=tsm, min_r=min_r, max_r=max_r, apam=apam, momentum=momentum,
                          changes=state.changes + changed.astype(jnp.int32))


def observe_episodes(cfg: AmendmentConfig, state: AmendmentState, seqs, tcrs, srs):
    """:func:`observe_episode` for ``E`` episodes in env-index order (docs/training.md)."""

    def body(s, ep):
        return observe_episode(cfg, s, *ep), None

    state, _ = jax.lax.scan(body, state, (seqs, tcrs, srs))
    return state
