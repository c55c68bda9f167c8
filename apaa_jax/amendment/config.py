"""APAA's constants (Table 5, docs/apaa.md): the one place their defaults are stated.

Kept free of JAX so that :class:`~apaa_jax.training.config.TrainConfig` (and ``--help``) can
hold it as its ``amendment`` section without importing an accelerator stack.
"""

from __future__ import annotations

import dataclasses

TERMS = ("tcr", "tcr+e", "tcr+sr", "tcr+e+sr")
"""Which of the three indicators enter the APAM (ablations; ``tcr+e+sr`` is Eq. 30)."""
AMEND_KEYS = ("index", "emergency", "weight")
"""``index``: the paper's; ``emergency``/``weight``: rank by initial ``e0`` / ``w0``,
largest first, ties to the lower index (:mod:`apaa_jax.amendment.keys`)."""


@dataclasses.dataclass(frozen=True)
class AmendmentConfig:
    """APAA's constants (Table 5, docs/apaa.md)."""

    tsm_size: int = 15
    """``N``: rows of the task sequence matrix (Eq. 19, Table 5)."""
    tsm_unique: bool = True
    """Admit an episode only if no row holds its task sequences yet (Eq. 19's "when a new
    task sequence emerges"); False lets a repeat fill a row, as runs did before this field
    existed (docs/apaa.md)."""
    eta: float = 0.1
    """Cap of the ``P_sr`` weight ``w1`` (Eq. 29, Table 5)."""
    w2: float = 0.9
    """Momentum decay when the TSM is unchanged (Eq. 31, Table 5)."""
    w3: float = 0.7
    """Momentum update factor when the TSM changed (Eq. 31, Table 5)."""
    amend_after: int = 50
    """``M``: amendment starts in episode ``M + 1`` (Algorithm 1 line 8)."""
    terms: str = "tcr+e+sr"
    """Indicators in the APAM: ``tcr``, ``tcr+e``, ``tcr+sr`` or ``tcr+e+sr`` (Eq. 30; the
    others are ablations)."""
    momentum: bool = True
    """Add the momentum ``d`` in even episodes (Eq. 32); False for the ablation."""
    renormalize: bool = True
    """Renormalise Eq. 30's weights over the defined indicators (docs/apaa.md)."""
    entropy_clip: float = 10.0
    """Clip of the exponent of ``w_e`` (Eq. 25)."""
    key: str = "index"
    """What the TSM and APAM rows are keyed by: ``index`` (the paper's target index,
    Sec. 5.1), or the target's rank by initial ``emergency`` or by initial ``weight`` (largest
    first), which means the same thing in every scenario (:mod:`apaa_jax.amendment.keys`)."""
