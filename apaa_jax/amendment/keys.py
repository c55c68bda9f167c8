"""What the rows of the task sequence matrix are keyed by.

The paper keys the TSM and the APAM by target *index* (Sec. 5.1). Within one scenario an index
is one physical target, so the matrix learns a plan. Across random scenarios index ``j`` is a
different target every episode and the matrix means nothing. Keying by *rank* instead (the
target's place when the targets are sorted by their initial emergency, or by their initial
weight) gives every row a meaning that carries over: "after its most urgent target, this AUV
tends to take the third most urgent one". ``docs/apaa.md`` has the measurements.
"""

from __future__ import annotations

import jax.numpy as jnp

from apaa_jax.amendment.config import AMEND_KEYS


def target_ranks(scenario, key: str):
    """``(..., N_m)`` int32 rank of every target under ``key`` (0 = first)."""
    if key not in AMEND_KEYS:
        raise ValueError(f"amend key must be one of {AMEND_KEYS}, got {key!r}")
    n_m = scenario.target_pos.shape[-2]
    if key == "index":
        return jnp.broadcast_to(jnp.arange(n_m, dtype=jnp.int32), scenario.target_weight.shape)
    values = scenario.target_emergency if key == "emergency" else scenario.target_weight
    order = jnp.argsort(-values, axis=-1, stable=True)  # rank -> target
    return jnp.argsort(order, axis=-1, stable=True).astype(jnp.int32)  # target -> rank


def sequences_to_ranks(seq, ranks):
    """Task sequences of target indices (``-1`` padded, ``(..., N_u, N_m)``) as ranks, with
    ``ranks`` ``(..., N_m)`` of the same episodes."""
    idx = jnp.clip(seq, 0, None)
    table = jnp.broadcast_to(jnp.expand_dims(ranks, -2), seq.shape)
    mapped = jnp.take_along_axis(table, idx, axis=-1)
    return jnp.where(seq >= 0, mapped, -1).astype(jnp.int32)


def apam_by_target(apam, ranks):
    """``(N_u, N_m, N_m)`` APAM whose rows are ranks, re-indexed so row ``t`` is target
    ``t``'s rank row (``ranks`` ``(N_m,)``)."""
    return apam[:, ranks, :]
