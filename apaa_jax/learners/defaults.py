"""The learners' hyperparameter defaults (docs/training.md): the one place each is stated.

Kept free of JAX so that :class:`~apaa_jax.training.config.TrainConfig` (and ``--help``) can
hold them as its ``dqn``, ``per`` and ``ppo`` sections; the learners
(:mod:`apaa_jax.learners.ppo`, :mod:`apaa_jax.learners.prioritized`,
:mod:`apaa_jax.learners.ddqn`) read the same sections.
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
    """Priority = ``|td| + eps``, so that no stored transition has zero priority."""
    beta_episodes: int = 0
    """Episodes over which ``beta`` anneals from ``beta0`` to ``beta1`` (0: the run's
    ``episodes``). Set it to extend a PER run by ``--resume`` with the schedule it started
    with (docs/training.md)."""


EPS_MIN = 0.0
"""Floor of the exploration rate; 0 is the paper's schedule (Eq. 34)."""


@dataclasses.dataclass(frozen=True)
class DQNConfig:
    """Double DQN's replay, target and exploration settings (Tables 3-4, docs/training.md);
    PER and APAA are DDQN too and read them."""

    batch_size: int = 300
    """Transitions per update (Table 3: batch 300)."""
    buffer_size: int = 100_000
    """Replay capacity in transitions (docs/training.md)."""
    target_period: int = 100
    """Copy the online network to the target network every this many updates."""
    updates_per_round: int = 3
    """``G``: double-Q updates per round, each on its own batch (1 = paper-literal)."""
    eps0: float = 0.8
    """Initial exploration rate ``eps(0)`` (Table 4)."""
    eps_decay: float = 0.995
    """``beta`` of Eq. 34: ``eps <- beta * eps`` after each training round (Table 4)."""
    eps_min: float = EPS_MIN
    """Floor of the exploration rate: ``eps = max(eps_min, eps0 * eps_decay^n)``. 0 is the
    paper's schedule (Eq. 34)."""
