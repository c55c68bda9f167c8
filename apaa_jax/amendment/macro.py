"""The amended action choice for target-level (macro) actions, and the amendment's update
from episodes that end at different steps (the generalist trainer's auto-reset).

With macro actions an AUV picks a target directly, so the APAM needs no projection onto
motion directions (Eq. 33's cosine). The analogue of Eq. 33 scales the probability of
pursuing open target ``t`` by ``1 + APAM[rank(t), j]``, where ``j`` is the AUV's current
subtask (the number of targets it has salvaged) and ``rank`` is the amendment's key
(:mod:`apaa_jax.amendment.keys`). Staying is never scaled.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from apaa_jax.amendment.keys import apam_by_target, sequences_to_ranks, target_ranks
from apaa_jax.amendment.sequences import TaskSequences
from apaa_jax.amendment.state import AmendmentConfig, AmendmentState, observe_episode


def macro_amendment_factors(apam_by_tgt, subtask, is_open):
    """``(1 + N_m,)`` factors of one AUV: ``1`` for stay, ``1 + APAM[t, j]`` for open target
    ``t`` (``j = subtask``), ``1`` for closed targets and once ``subtask >= N_m``.

    ``apam_by_tgt``: ``(N_m, N_m)`` the AUV's APAM with row ``t`` = target ``t``.
    """
    n_m = apam_by_tgt.shape[-1]
    col = apam_by_tgt[:, jnp.minimum(subtask, n_m - 1)]
    use = (subtask < n_m) & is_open
    return jnp.concatenate([jnp.ones((1,), col.dtype), 1.0 + jnp.where(use, col, 0.0)])


def amended_macro_distributions(q_values, apam, ranks, subtask, is_open, active):
    """Every AUV's amended macro distribution, ``(N_u, 1 + N_m)``.

    ``p = softmax(Q)`` (masked logits give closed targets probability 0), scaled by
    :func:`macro_amendment_factors` while ``active`` and renormalised.

    Args:
      q_values: ``(N_u, 1 + N_m)``; apam: ``(N_u, N_m, N_m)`` keyed by rank;
      ranks: ``(N_m,)``; subtask: ``(N_u,)`` targets salvaged so far; is_open: ``(N_m,)``;
      active: scalar bool, the amendment is on (past ``amend_after`` episodes).
    """
    p = jax.nn.softmax(q_values, axis=-1)
    by_tgt = apam_by_target(apam, ranks)
    factors = jax.vmap(macro_amendment_factors, in_axes=(0, 0, None))(by_tgt, subtask, is_open)
    amended = p * jnp.where(active, factors, 1.0)
    return amended / jnp.sum(amended, axis=-1, keepdims=True)


def episode_score(tcr, subtask_reward, params):
    """The episode's team cumulative reward and ``(N_u, N_m)`` subtask rewards divided by its
    largest task reward ``N_u * sum(e0)``, so that episodes of different random scenarios
    compare in the TSM (Eq. 19) on one scale."""
    scale = subtask_reward.shape[-2] * jnp.sum(params.scenario.target_emergency)
    scale = jnp.maximum(scale, 1e-6)
    return tcr / scale, subtask_reward / scale


def observe_finished(cfg: AmendmentConfig, state: AmendmentState, tcrs,
                     sequences: TaskSequences, params, done):
    """Feed every episode of a batch that ``done`` marks (leading axis ``E``) to the
    amendment (Eqs. 19-31), in env-index order; the others leave it untouched.

    ``tcrs``: ``(E,)`` team cumulative rewards; ``sequences``: the episodes'
    :class:`~apaa_jax.amendment.sequences.TaskSequences`. Sequences are stored in rank space
    (``cfg.key``) and scores normalised by :func:`episode_score`.
    """

    def body(s, ep):
        tcr, seqs, p, d = ep
        ranks = target_ranks(p.scenario, cfg.key)
        seq = sequences_to_ranks(seqs.seq, ranks)
        tcr, sr = episode_score(tcr, seqs.subtask_reward, p)
        return jax.lax.cond(d, lambda: observe_episode(cfg, s, seq, tcr, sr), lambda: s), None

    state, _ = jax.lax.scan(body, state, (tcrs, sequences, params, done))
    return state
