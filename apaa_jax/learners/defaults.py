"""The learners' hyperparameter defaults (docs/training.md): the one place each is stated.

Kept free of JAX so that :class:`~apaa_jax.training.config.TrainConfig` (and ``--help``) can
take its defaults from here; the learners (:mod:`apaa_jax.learners.ppo`,
:mod:`apaa_jax.learners.prioritized`, :mod:`apaa_jax.learners.ddqn`) take theirs from here
too. Each ``*_FIELDS`` mapping names the ``TrainConfig`` field of every learner field.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """PPO-Clip's hyperparameters (docs/training.md)."""

    lam: float = 0.95
    """GAE ``lambda``."""
    clip: float = 0.2
    """Clip range of the probability ratio."""
    epochs: int = 4
    """Passes over each iteration's data."""
    minibatches: int = 4
    """Minibatches per epoch (the paper is silent; 4)."""
    ent_coef: float = 0.01
    """Entropy bonus coefficient."""
    vf_coef: float = 0.5
    """Value-loss coefficient (the paper is silent; the usual 0.5)."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip (the paper is silent; the usual 0.5)."""


PPO_FIELDS = {
    "ppo_lambda": "lam",
    "ppo_clip": "clip",
    "ppo_epochs": "epochs",
    "ppo_minibatches": "minibatches",
    "ppo_ent_coef": "ent_coef",
    "ppo_vf_coef": "vf_coef",
    "ppo_max_grad_norm": "max_grad_norm",
}
"""``TrainConfig`` field -> :class:`PPOConfig` field."""


@dataclasses.dataclass(frozen=True)
class PERConfig:
    """Proportional prioritized replay (Schaul et al., 2016; docs/training.md)."""

    alpha: float = 0.6
    """Priority exponent."""
    beta0: float = 0.4
    """Importance-sampling exponent at the start, annealed linearly."""
    beta1: float = 1.0
    """Importance-sampling exponent at the end of the run."""
    eps: float = 1e-6
    """Added to ``|td|`` so that no stored transition has zero priority."""


PER_FIELDS = {
    "per_alpha": "alpha",
    "per_beta0": "beta0",
    "per_beta1": "beta1",
    "per_eps": "eps",
}
"""``TrainConfig`` field -> :class:`PERConfig` field."""

EPS_MIN = 0.0
"""Floor of the exploration rate; 0 is the paper's schedule (Eq. 34)."""
