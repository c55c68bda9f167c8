"""The ``--policy`` name table: classical allocators, the shipped generalist and trained runs.

A *policy spec* is what the CLI's ``--policy`` takes: the name of a classical allocator
(``random``, ``random-macro``, ``heading``, ``greedy``, ``assign``, ``coalition``),
``learned`` (the pretrained generalist shipped inside the package), ``learned-search`` (the
same network improved by rollouts of itself at every decision) or ``run:DIR`` (a run directory written by
``train``). The table sits above training because two of its entries are trained artifacts
loaded with the trainer's checkpoint code; the allocators themselves
(:mod:`apaa_jax.policies`) know nothing of training.
"""

from __future__ import annotations

from pathlib import Path

from apaa_jax.policies import CLASSICAL
from apaa_jax.training.config import SEARCH_BUDGET
from apaa_jax.training.rundir import RunDirError
from apaa_jax.training.runs import policy_from_run

PRETRAINED_DIR = Path(__file__).resolve().parent / "pretrained" / "generalist"
"""The shipped generalist: ``config.json`` and ``params.msgpack`` of a ``train --preset
generalist`` run (``docs/generalization.md`` has the command and its held-out results)."""

_PRETRAINED = {}


def pretrained_policy():
    """The shipped generalist's greedy policy (loaded once)."""
    if "policy" not in _PRETRAINED:
        if not (PRETRAINED_DIR / "params.msgpack").exists():
            raise RunDirError(f"the pretrained generalist is missing from '{PRETRAINED_DIR}'")
        _PRETRAINED["policy"] = policy_from_run(PRETRAINED_DIR)
    return _PRETRAINED["policy"]


def learned_policy(key, state, params):
    """The pretrained attention generalist, greedy: any fleet size, any number of targets.
    The weights load on first use, so importing this table reads no file."""
    return pretrained_policy()(key, state, params)


def learned_search_policy(budget: int = SEARCH_BUDGET):
    """``learned-search``: the shipped generalist improved at every decision by rollouts of
    itself (:func:`apaa_jax.training.generalist.search_policy`), ``budget`` candidates per
    AUV; never worse than ``learned`` from any state, and ``budget = 1`` is ``learned``."""
    from apaa_jax.training.generalist import search_policy
    from apaa_jax.training.generalist_loop import load_generalist

    if "weights" not in _PRETRAINED:
        if not (PRETRAINED_DIR / "params.msgpack").exists():
            raise RunDirError(f"the pretrained generalist is missing from '{PRETRAINED_DIR}'")
        _PRETRAINED["weights"] = load_generalist(PRETRAINED_DIR)
    _, network, net_params = _PRETRAINED["weights"]
    return search_policy(network, net_params, budget)


POLICIES = {**CLASSICAL, "learned": learned_policy,
            "learned-search": lambda key, state, params: learned_search_policy()(key, state,
                                                                                 params)}
"""Name -> policy, as the CLI's ``--policy`` spells them."""


def policy_from_spec(spec: str, *, search_budget: int | None = None):
    """The policy a ``--policy`` spec names (see the module docstring); ``search_budget``
    sets ``learned-search``'s candidates per AUV (default :data:`SEARCH_BUDGET`)."""
    if spec.startswith("run:"):
        return policy_from_run(spec[len("run:"):])
    if spec == "learned-search":
        return learned_search_policy(SEARCH_BUDGET if search_budget is None else search_budget)
    if spec in POLICIES:
        return POLICIES[spec]
    raise ValueError(f"--policy must be one of {sorted(POLICIES)} or run:DIR, got {spec!r}")
