"""The automatic policy amendment matrix (Sec. 5.2, Eqs. 20-32; docs/apaa.md).

For AUV ``m`` every matrix is ``N_m x N_m`` with entry ``[i, j]`` = "picks target ``i`` as its
``j``-th target". Each function works on one AUV's slice of the TSM; :func:`compute_apam`
vmaps them over AUVs.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from apaa_jax.amendment.config import TERMS
from apaa_jax.amendment.tsm import TSM, choose_row, mean_reward, write_row


def position_onehot(seq, filled, num_targets: int):
    """``(N, N_m) -> (N, N_m, N_m)``: ``[k, i, j] = 1`` if row k (filled) has target i at j."""
    hit = seq[:, None, :] == jnp.arange(num_targets)[None, :, None]
    return (hit & filled[:, None, None]).astype(jnp.float32)


def weighted_counts(onehot, weights):
    """``M[i, j] = sum_k onehot[k, i, j] * weights[k, j]`` (Eqs. 21, 23, 26, 28).

    ``weights`` is ``(N,)`` (one weight per row) or ``(N, N_m)`` (one per row and position).
    """
    w = weights[:, None] if weights.ndim == 1 else weights
    return jnp.sum(onehot * w[:, None, :], axis=0)


def column_normalize(m):
    """Eq. 22: each column divided by its sum; an all-zero column stays zero."""
    total = jnp.sum(m, axis=0, keepdims=True)
    return jnp.where(total > 0, m / jnp.where(total > 0, total, 1.0), 0.0)


def range_weights(values, min_r, max_r, clip: bool):
    """Eq. 20 (``clip=False``) and Eq. 27 (``clip=True``): ``(v - MIN_R) / (MAX_R - MIN_R)``.

    Both are 1 where ``MAX_R == MIN_R`` (docs/apaa.md).
    """
    span = max_r - min_r
    w = (values - min_r) / jnp.where(span > 0, span, 1.0)
    w = jnp.clip(w, 0.0, 1.0) if clip else w
    return jnp.where(span > 0, w, 1.0)


def entropy(seq, filled, num_targets: int):
    """Eqs. 23-24: ``ie = -sum C' ln C'`` of one AUV's counts (``0 ln 0 = 0``)."""
    c = column_normalize(weighted_counts(position_onehot(seq, filled, num_targets),
                                         jnp.ones(seq.shape[0], jnp.float32)))
    return -jnp.sum(jnp.where(c > 0, c * jnp.log(jnp.where(c > 0, c, 1.0)), 0.0))


def entropy_weight(er_old, er_new, ie_old, ie_new, clip: float = 10.0):
    """Eq. 25: ``w_e = exp(clip((er_new - er_old) * (ie_new - ie_old), -clip, clip))``."""
    return jnp.exp(jnp.clip((er_new - er_old) * (ie_new - ie_old), -clip, clip))


def sr_mix_weight(v_sr, seq, filled, eta):
    """Eq. 29 per position j: ``w1_j = min(eta, arctan(var(V_SR[:, j])) / pi)``.

    Population variance over the filled rows whose column j holds a target; 0 with fewer than
    two such rows.
    """
    present = (seq >= 0) & filled[:, None]  # (N, N_m)
    n = jnp.sum(present, axis=0)
    nz = jnp.maximum(n, 1)
    mean = jnp.sum(jnp.where(present, v_sr, 0.0), axis=0) / nz
    var = jnp.sum(jnp.where(present, (v_sr - mean) ** 2, 0.0), axis=0) / nz
    w1 = jnp.minimum(eta, jnp.arctan(var) / jnp.pi)
    return jnp.where(n >= 2, w1, 0.0)


def auv_matrices(seq, v_sr, w_e, v_r, filled, min_r, max_r, eta):
    """``(P_tcr, P_e, P_sr, w1)`` of one AUV (Eqs. 20-29)."""
    n_m = seq.shape[-1]
    onehot = position_onehot(seq, filled, n_m)
    p_tcr = column_normalize(weighted_counts(onehot, range_weights(v_r, min_r, max_r, clip=False)))
    p_e = column_normalize(weighted_counts(onehot, w_e))
    p_sr = column_normalize(weighted_counts(onehot, range_weights(v_sr, min_r, max_r, clip=True)))
    return p_tcr, p_e, p_sr, sr_mix_weight(v_sr, seq, filled, eta)


def combine(p_tcr, p_e, p_sr, w1, terms: str = "tcr+e+sr", renormalize: bool = True):
    """Eq. 30: ``APAM[:, j] = (w1_j P_sr + (1 - w1_j) P_tcr + P_e) / 2``, or an ablation.

    ``terms`` drops indicators (``tcr``: ``P_tcr``; ``tcr+e``: ``(P_tcr + P_e) / 2``;
    ``tcr+sr``: ``w1 P_sr + (1 - w1) P_tcr``). With ``renormalize`` the mixture weights are
    renormalised over the indicators whose column is defined (non-zero), so a defined APAM
    column always sums to 1; where every indicator is defined this is Eq. 30 exactly.
    """
    if terms not in TERMS:
        raise ValueError(f"config field 'apaa_terms' must be one of {list(TERMS)}, got {terms!r}")
    use_e = "e" in terms.split("+")
    use_sr = "sr" in terms.split("+")
    h = 0.5 if use_e else 1.0
    a_sr = (w1 * h) if use_sr else jnp.zeros_like(w1)
    a_tcr = ((1.0 - w1) * h) if use_sr else jnp.full_like(w1, h)
    a_e = jnp.full_like(w1, 1.0 - h)
    mix = a_sr * p_sr + a_tcr * p_tcr + a_e * p_e
    if not renormalize:
        return mix
    defined = lambda p: (jnp.sum(p, axis=0) > 0).astype(jnp.float32)  # noqa: E731
    mass = a_sr * defined(p_sr) + a_tcr * defined(p_tcr) + a_e * defined(p_e)
    return jnp.where(mass > 0, mix / jnp.where(mass > 0, mass, 1.0), 0.0)


def compute_apam(tsm: TSM, min_r, max_r, eta, terms="tcr+e+sr", renormalize=True):
    """``(N_u, N_m, N_m)`` APAM of every AUV from the TSM (Eqs. 20-30)."""

    def one(seq, v_sr, w_e):
        p_tcr, p_e, p_sr, w1 = auv_matrices(seq, v_sr, w_e, tsm.v_r, tsm.filled, min_r, max_r, eta)
        return combine(p_tcr, p_e, p_sr, w1, terms, renormalize)

    # TSM arrays are row-major (N, N_u, ...); vmap over the AUV axis.
    return jax.vmap(one, in_axes=(1, 1, 1))(tsm.seq, tsm.v_sr, tsm.w_e)


def update_momentum(d, apam_new, apam_old, changed, w2, w3):
    """Eq. 31: ``w3 d + (1 - w3)(APAM_new - APAM_old)`` if the TSM changed, else ``w2 d``."""
    return jnp.where(changed, w3 * d + (1.0 - w3) * (apam_new - apam_old), w2 * d)


def apam_for_episode(apam, d, episode, amend_after, momentum: bool = True):
    """The APAM used in 1-based episode ``episode`` (Eq. 32, Algorithm 1 line 10).

    ``APAM + d`` in even episodes, ``APAM`` in odd ones, clipped to ``[0, 1]``. Returns it with
    a flag that is False while ``episode <= M`` (no amendment yet).
    """
    predicted = jnp.where((episode % 2 == 0) & momentum, apam + d, apam)
    return jnp.clip(predicted, 0.0, 1.0), episode > amend_after


def insert_episode(tsm: TSM, seq, tcr, sr, entropy_clip: float = 10.0, unique: bool = False):
    """Eq. 19 with the new row's entropy weights (Eq. 25). Returns ``(tsm, changed)``.

    ``unique``: admit only sequences no row holds yet (:func:`~apaa_jax.amendment.tsm.choose_row`).

    ``seq``/``sr``: ``(N_u, N_m)`` of the episode. The entropy and mean reward before and
    after are those of the TSM without and with the new row; a first row gets ``w_e = 1``.
    """
    n_m = seq.shape[-1]
    row, changed = choose_row(tsm, tcr, seq, unique)
    first = ~jnp.any(tsm.filled)
    candidate = write_row(tsm, row, seq, tcr, sr, jnp.ones(seq.shape[0], jnp.float32))
    ent = jax.vmap(entropy, in_axes=(1, None, None))
    ie_old = ent(tsm.seq, tsm.filled, n_m)
    ie_new = ent(candidate.seq, candidate.filled, n_m)
    w_e = entropy_weight(mean_reward(tsm), mean_reward(candidate), ie_old, ie_new, entropy_clip)
    w_e = jnp.where(first, 1.0, w_e)
    new = write_row(tsm, row, seq, tcr, sr, w_e)
    tsm = jax.tree.map(lambda a, b: jnp.where(changed, a, b), new, tsm)
    return tsm, changed
