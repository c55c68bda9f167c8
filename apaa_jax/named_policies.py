"""The ``--policy`` name table: classical allocators, the shipped generalist and trained runs.

A *policy spec* is what the CLI's ``--policy`` takes: the name of a classical allocator
(``random``, ``random-macro``, ``heading``, ``greedy``, ``assign``, ``coalition``),
``learned`` (the pretrained generalist shipped inside the package; ``learned-v1``, the first
weights shipped), ``learned-search`` (``learned`` improved by rollouts of itself at every
decision) or ``run:DIR`` (a run directory written by ``train``). The table sits above
training because some of its entries are trained artifacts loaded with the trainer's
checkpoint code; the allocators themselves
(:mod:`apaa_jax.policies`) know nothing of training.
"""

from __future__ import annotations

from pathlib import Path

from apaa_jax.policies import CLASSICAL
from apaa_jax.training.config import SEARCH_BUDGET
from apaa_jax.training.rundir import RunDirError
from apaa_jax.training.runs import policy_from_run

_PACKAGE = Path(__file__).resolve().parent
PRETRAINED_DIRS = {"learned": _PACKAGE / "pretrained" / "generalist",
                   "learned-v1": _PACKAGE / "pretrained" / "generalist_v1"}
"""The shipped generalists, each the ``config.json`` and ``params.msgpack`` of a ``train
--preset generalist`` run (``docs/generalization.md`` has the commands and their held-out
results): ``learned``, the network distilled from its own search (expert iteration), and
``learned-v1``, the first shipped weights (imitation and PPO), kept so that their numbers
stay reproducible."""
PRETRAINED_DIR = PRETRAINED_DIRS["learned"]
"""Where ``learned``'s weights live."""

_PRETRAINED = {}


def _weights(name: str):
    """``(config, network, params)`` of the shipped generalist ``name`` (loaded once)."""
    from apaa_jax.training.generalist_loop import load_generalist

    if name not in _PRETRAINED:
        folder = PRETRAINED_DIRS[name]
        if not (folder / "params.msgpack").exists():
            raise RunDirError(f"the pretrained generalist '{name}' is missing from '{folder}'")
        _PRETRAINED[name] = load_generalist(folder)
    return _PRETRAINED[name]


def pretrained_policy(name: str = "learned"):
    """The greedy policy of the shipped generalist ``name`` (loaded on first use, so
    importing this table reads no file)."""
    from apaa_jax.training.generalist import network_policy

    config, network, net_params = _weights(name)
    return network_policy(network, net_params, config.interface)


def learned_policy(key, state, params):
    """The shipped attention generalist, greedy: any fleet size, any number of targets."""
    return pretrained_policy("learned")(key, state, params)


def learned_v1_policy(key, state, params):
    """The first shipped generalist (imitation of coalition, then PPO), greedy."""
    return pretrained_policy("learned-v1")(key, state, params)


def learned_search_policy(budget: int = SEARCH_BUDGET, name: str = "learned"):
    """``learned-search``: the shipped generalist improved at every decision by rollouts of
    itself (:func:`apaa_jax.training.generalist.search_policy`), ``budget`` candidates per
    AUV; never worse than ``learned`` from any state, and ``budget = 1`` is ``learned``."""
    from apaa_jax.training.generalist import search_policy

    _, network, net_params = _weights(name)
    return search_policy(network, net_params, budget)


POLICIES = {**CLASSICAL, "learned": learned_policy, "learned-v1": learned_v1_policy,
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
