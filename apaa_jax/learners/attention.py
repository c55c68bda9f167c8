"""A permutation-invariant actor-critic over AUVs and targets, for fleets of any size.

The layout follows the multi-vehicle routing networks of Jumanji: entities are embedded one
row at a time, so the same weights read any number of them; attention mixes them; masks hide
padding and closed targets. For each AUV ``i`` (all AUVs share the weights):

1. embed its own state ``a_i``, every target as it sees it ``h_ij`` and every AUV as it sees
   it ``o_ik``;
2. *target context*: each target pools (mean and max over the real AUVs) what every AUV's
   ``h_kj`` says about it, so ``i`` learns whether another AUV is closer or stronger there;
3. *self-attention over AUVs*: ``a_i`` attends over ``o_ik + W a_k`` (egocentric keys);
4. *AUV -> target cross-attention*: ``a_i`` attends over its open targets;
5. heads: one logit per target (``macro``: pursue target ``j``) plus a stay logit, or the 17
   motion logits (``motion``), and a value per AUV.

Permuting the targets permutes the target logits and nothing else; permuting the AUVs
permutes every per-AUV output. ``tests/test_attention.py`` checks both.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from apaa_jax.env.actions import NUM_ACTIONS
from apaa_jax.env.entities import EntityObs

INTERFACES = ("macro", "motion")
"""``macro``: each AUV picks a target or stays; ``motion``: the paper's 17 motion actions."""

NEG_INF = -1e9
"""Logit of a masked choice: far below any real logit, finite so softmax stays exact."""


class _Block(nn.Module):
    """Two ``Dense + gelu`` layers."""

    dim: int

    @nn.compact
    def __call__(self, x):
        x = nn.gelu(nn.Dense(self.dim)(x))
        return nn.gelu(nn.Dense(self.dim)(x))


def masked_attention(q, k, v, mask):
    """Multi-head attention of each query over its own keys.

    Args:
      q: ``(Q, H, d)`` one query per row.
      k, v: ``(Q, K, H, d)`` the keys and values row ``q`` attends over.
      mask: ``(Q, K)`` bool, keys that may be attended.

    Returns:
      ``(Q, H, d)``; a row with no key allowed gets zeros.
    """
    logits = jnp.einsum("qhd,qkhd->qhk", q, k) / jnp.sqrt(q.shape[-1]).astype(q.dtype)
    logits = jnp.where(mask[:, None, :], logits, NEG_INF)
    w = jax.nn.softmax(logits, axis=-1) * mask[:, None, :]
    return jnp.einsum("qhk,qkhd->qhd", w, v)


class AllocationNet(nn.Module):
    """``EntityObs -> (logits, value)`` for one episode; ``jax.vmap`` for batches.

    ``logits`` is ``(N_u, 1 + N_m)`` for ``macro`` (column 0 = stay) with closed and padded
    targets at :data:`NEG_INF`, or ``(N_u, 17)`` for ``motion``. ``value`` is ``(N_u,)``.
    """

    dim: int
    """Embedding width (``TrainConfig.generalist.attention_dim``)."""
    heads: int
    """Attention heads (``TrainConfig.generalist.attention_heads``)."""
    interface: str = "macro"
    num_motion_actions: int = NUM_ACTIONS

    @nn.compact
    def __call__(self, obs: EntityObs):
        if self.interface not in INTERFACES:
            raise ValueError(f"interface must be one of {INTERFACES}, got {self.interface!r}")
        d, nh = self.dim, self.heads
        dh = d // nh
        auv_mask, tgt_mask = obs.auv_mask, obs.target_mask
        n_u, n_m = obs.auv.shape[0], obs.target.shape[1]

        a = _Block(d, name="embed_auv")(obs.auv)  # (U, D)
        h = _Block(d, name="embed_target")(obs.target)  # (U, M, D)
        o = _Block(d, name="embed_other")(obs.other)  # (U, U, D)

        # 2. Target context from every real AUV's view of the target.
        w = auv_mask.astype(h.dtype)[:, None, None]
        count = jnp.maximum(jnp.sum(auv_mask), 1).astype(h.dtype)
        mean = jnp.sum(h * w, axis=0) / count  # (M, D)
        peak = jnp.max(jnp.where(w > 0, h, NEG_INF), axis=0)
        peak = jnp.where(jnp.any(auv_mask), peak, 0.0)
        ctx = nn.Dense(d, name="target_context")(jnp.concatenate([mean, peak], axis=-1))
        h = h + _Block(d, name="mix_target")(
            jnp.concatenate([h, jnp.broadcast_to(ctx[None], h.shape),
                             jnp.broadcast_to(a[:, None, :], h.shape)], axis=-1))

        # 3. Self-attention over AUVs with egocentric keys.
        kv_in = o + nn.Dense(d, name="other_state")(a)[None, :, :]  # (U, U, D)
        q = nn.Dense(d, name="auv_q")(a).reshape(n_u, nh, dh)
        k = nn.Dense(d, name="auv_k")(kv_in).reshape(n_u, n_u, nh, dh)
        v = nn.Dense(d, name="auv_v")(kv_in).reshape(n_u, n_u, nh, dh)
        pair_mask = jnp.broadcast_to(auv_mask[None, :], (n_u, n_u))
        a = a + nn.Dense(d, name="auv_out")(masked_attention(q, k, v, pair_mask).reshape(n_u, d))
        a = a + _Block(d, name="auv_ff")(a)

        # 4. AUV -> target cross-attention over open targets.
        q = nn.Dense(d, name="tgt_q")(a).reshape(n_u, nh, dh)
        k = nn.Dense(d, name="tgt_k")(h).reshape(n_u, n_m, nh, dh)
        v = nn.Dense(d, name="tgt_v")(h).reshape(n_u, n_m, nh, dh)
        open_mask = jnp.broadcast_to(tgt_mask[None, :], (n_u, n_m))
        a = a + nn.Dense(d, name="tgt_out")(masked_attention(q, k, v, open_mask).reshape(n_u, d))
        a = a + _Block(d, name="tgt_ff")(a)

        # 5. Heads.
        value = nn.Dense(1, name="value")(_Block(d, name="value_ff")(a))[:, 0]
        if self.interface == "motion":
            logits = nn.Dense(self.num_motion_actions, name="motion")(_Block(d, name="motion_ff")(a))
        else:
            pair = _Block(d, name="pair_ff")(
                jnp.concatenate([h, jnp.broadcast_to(a[:, None, :], h.shape)], axis=-1))
            tgt_logits = nn.Dense(1, name="target_logit")(pair)[..., 0]  # (U, M)
            tgt_logits = jnp.where(open_mask, tgt_logits, NEG_INF)
            stay = nn.Dense(1, name="stay_logit")(a)  # (U, 1)
            logits = jnp.concatenate([stay, tgt_logits], axis=-1)
        return logits, value
