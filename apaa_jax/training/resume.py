"""What a resumed run may change: the stored config against the one asked for.

A run directory's ``config.json`` holds every setting, so ``--resume`` needs nothing else.
Settings given again must match it; only the fields in :data:`RESUMABLE` (those that do not
alter what was already computed) may change. Every difference is listed at once.
"""

from __future__ import annotations

RESUMABLE = frozenset({"episodes", "keep_checkpoints", "checkpoint_interval_s", "log",
                       "seed_threads"})
"""Fields of the paper-network trainer that a resume may change (``episodes`` extends or
shortens the run; ``keep_checkpoints`` only prunes old checkpoints; ``log`` only adds or
stops TensorBoard event files; ``seed_threads`` only decides how many blocks run at once;
``checkpoint_interval_s`` only decides how often the state is saved)."""
RESUMABLE_GENERALIST = frozenset({"learn_iterations", "keep_checkpoints",
                                  "checkpoint_interval_s", "log", "seed_threads"})
"""The same for the generalist trainer (its length is ``learn_iterations``)."""


class ResumeConflict(ValueError):
    """Asked-for settings differ from the run's stored ones; ``problems`` lists them all."""

    def __init__(self, where: str, problems: list[str]):
        self.problems = list(problems)
        super().__init__(f"--resume: {len(problems)} setting(s) differ from the run in "
                         f"'{where}': " + "; ".join(problems))


def beta_horizon(config: dict) -> int:
    """Episodes over which PER's ``beta`` anneals: ``per_beta_episodes``, 0 meaning the run's."""
    return config.get("per_beta_episodes") or config.get("episodes")


def _pins_schedule(stored: dict, name: str, value) -> bool:
    """Setting ``per_beta_episodes`` to the horizon the run already anneals over changes no
    number: a resume may do it (and must, to extend a PER run)."""
    return name == "per_beta_episodes" and value == beta_horizon(stored)


def schedule_problems(stored: dict, merged: dict) -> list[str]:
    """PER anneals ``beta`` over the run's length: extending a PER run without pinning the
    horizon would change the schedule of the episodes already trained, so it is refused."""
    if merged.get("algo") != "per" or beta_horizon(stored) == beta_horizon(merged):
        return []
    old = beta_horizon(stored)
    return [f"PER anneals beta over per_beta_episodes (0: the run's episodes), {old} for this "
            f"run; changing episodes would change that schedule from the first episode on, so "
            f"keep it with --set per_beta_episodes={old}"]


def added_defaults() -> dict:
    """What a run stored before a field existed is read with: the field's behaviour before
    it existed (:data:`~apaa_jax.training.config.BEFORE_IT_EXISTED`), else its default, which
    then keeps that behaviour (docs/training.md); so an older run resumes unchanged."""
    from apaa_jax.training.config import BEFORE_IT_EXISTED, TrainConfig

    return {**TrainConfig().flat(), **BEFORE_IT_EXISTED}


def config_differences(stored: dict, requested: dict, allowed=RESUMABLE) -> list[str]:
    """One line per field outside ``allowed`` whose requested value differs from the stored
    one: ``"config field 'lr' is 0.002 but the run used 0.001"``; and PER's schedule
    (:func:`schedule_problems`). A field the stored config lacks (added since the run) is
    read as its default (:func:`added_defaults`). Both are record dicts, sectioned or flat
    (compared by short name)."""
    from apaa_jax.training.config import flatten

    stored, requested = {**added_defaults(), **flatten(stored)}, flatten(requested)
    out = []
    for name, value in requested.items():
        old = stored.get(name)
        if name not in allowed and old != value and not _pins_schedule(stored, name, value):
            out.append(f"config field '{name}' is {value!r} but the run used {old!r}")
    return out + schedule_problems(stored, requested)


def reconcile(stored: dict, given: dict, allowed=RESUMABLE, where: str = "the run") -> dict:
    """The config to resume with: ``stored`` updated by the allowed changes in ``given``.

    ``given`` maps a field to ``(value, source, changeable)``: ``source`` is how the user
    gave it (``"--episodes 10"``, ``"--set lr=0.1"``) and ``changeable`` whether that source
    may change a field (a ``--set``). A field whose value differs from ``stored`` is
    accepted only if it is in ``allowed`` and ``changeable``; otherwise it is one of the
    problems a :class:`ResumeConflict` lists, all of them at once. ``stored`` and the
    result are flat (:meth:`~apaa_jax.training.config.TrainConfig.flat`).
    """
    merged = dict(stored)
    problems = []
    for name, (value, source, changeable) in given.items():
        if name not in stored:
            problems.append(f"{source}: the run's config has no field '{name}'")
            continue
        if stored[name] == value:
            continue
        if (name in allowed or _pins_schedule(stored, name, value)) and changeable:
            merged[name] = value
        elif name in allowed:
            problems.append(f"{source} differs from the run's {name}={stored[name]!r} (to "
                            f"change it on resume, pass --set {name}={value})")
        else:
            problems.append(f"{source} differs from the run's {name}={stored[name]!r} (only "
                            f"{', '.join(sorted(allowed))} may change on resume)")
    problems += schedule_problems(stored, merged)
    if problems:
        raise ResumeConflict(where, problems)
    return merged
