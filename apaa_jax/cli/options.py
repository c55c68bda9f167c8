"""Where each setting of a command came from, and the conflicts between sources.

A config field can be set by a flag (``--episodes``), a ``--config FILE`` (TOML or JSON), a
``--preset`` and ``--set NAME=VALUE``.
:func:`train_config` builds the :class:`~apaa_jax.training.config.TrainConfig` of a command
and refuses (exit 2, naming both sources) a flag and a ``--set`` or preset of the same field,
a ``--set`` of a field the command itself decides, and episodes that ``--envs`` does not
divide. ``run.py`` records which options were typed (:func:`explicit_options`), so that a
default never counts as a choice.
"""

from __future__ import annotations

import argparse
import copy
import shlex
import sys
from pathlib import Path

from apaa_jax.cli.common import UsageError
from apaa_jax.training.rundir import trainer_of

FLAG_FIELDS = {"algo": "algo", "episodes": "episodes", "envs": "num_envs", "seeds": "num_seeds",
               "seed": "seed", "log": "log"}
"""Option dest -> the :class:`TrainConfig` field it sets."""
FLAG_CHANGES_ON_RESUME = frozenset({"log"})
"""Fields whose flag may change them on ``--resume`` (the others need ``--set``, so that a flag
typed again by habit never silently changes a run)."""


def explicit_options(parser: argparse.ArgumentParser, argv: list[str]) -> set[str]:
    """The dests of the options ``argv`` actually gives (defaults left out)."""
    quiet = copy.deepcopy(parser)
    for action in _all_actions(quiet):
        if action.dest != "command":
            action.default = argparse.SUPPRESS
    return set(vars(quiet.parse_args(argv))) - {"command"}


def _all_actions(parser):
    for action in parser._actions:  # noqa: SLF001
        yield action
        if isinstance(action, argparse._SubParsersAction):  # noqa: SLF001
            for sub in action.choices.values():
                yield from _all_actions(sub)


def given(args, dest: str) -> bool:
    """Was ``--dest`` typed (not just its default)?"""
    return dest in getattr(args, "_explicit", set())


def flag_text(args, dest: str) -> str:
    """``"--episodes 10"`` as the user gave it."""
    value = getattr(args, dest)
    return f"--{dest.replace('_', '-')} {value}"


def config_file_sets(path) -> list[tuple[str, str, str]]:
    """``[(field, raw value, source), ...]`` of a ``--config FILE``: a TOML (``.toml``) or
    JSON table of config fields, each value given as ``--set`` would (the config checks
    names and values, with the same errors)."""
    if not path:
        return []
    path = Path(path)
    try:
        text = path.read_bytes()
    except OSError as err:
        raise UsageError(f"--config '{path}' cannot be read: {err.strerror or err}") from None
    try:
        if path.suffix.lower() == ".json":
            import json

            data = json.loads(text)
        else:
            try:
                import tomllib
            except ImportError:  # Python 3.10
                raise UsageError(f"--config '{path}': TOML files need Python 3.11 or newer; "
                                 "give the table as JSON (a .json file)") from None
            data = tomllib.loads(text.decode())
    except ValueError as err:  # JSONDecodeError and TOMLDecodeError are ValueErrors
        kind = "JSON" if path.suffix.lower() == ".json" else "TOML"
        raise UsageError(f"--config '{path}' is not valid {kind}: {err}") from None
    if not isinstance(data, dict):
        raise UsageError(f"--config '{path}' must hold a table of config fields, got "
                         f"{type(data).__name__}")
    out = []
    for name, value in data.items():
        raw = str(value).lower() if isinstance(value, bool) else str(value)
        out.append((str(name), raw, f"--config {path} ({name}={raw})"))
    return out


def _config_file(args) -> list[tuple[str, str, str]]:
    return config_file_sets(getattr(args, "config", None))


def parse_sets(items) -> list[tuple[str, str, str]]:
    """``[(field, raw value, "--set field=value"), ...]`` of ``--set`` items (the config
    checks names and values)."""
    out = []
    for item in items or []:
        name, _, raw = item.partition("=")
        out.append((name.strip(), raw, f"--set {item}"))
    return out


def check_conflicts(args, owned: dict | None = None) -> dict:
    """Refuse a flag and a ``--set`` (or ``--preset``) of the same field, a ``--set`` of a
    field the command decides (``owned``: field -> the option that decides it), and one
    field set twice; every conflict is listed. Returns ``{field: "--set ..."}``."""

    owned = dict(owned or {})
    sources = {field: flag_text(args, dest) for dest, field in FLAG_FIELDS.items()
               if hasattr(args, dest) and given(args, dest)}
    problems = []
    preset = getattr(args, "preset", None)
    from_file = {name: text for name, _, text in _config_file(args)}
    if preset:
        for name, _, _ in parse_sets(preset_items(preset)):
            if name in from_file:
                problems.append(f"{from_file[name]} and --preset {preset} (which sets {name}) "
                                f"both set '{name}'; drop one")
            if name in sources:
                problems.append(f"{sources[name]} and --preset {preset} (which sets {name}) "
                                f"both set '{name}'; drop one, or override the preset with "
                                f"--set {name}=...")
    seen = {}
    for name, _, text in [*_config_file(args), *parse_sets(getattr(args, "set", None))]:
        if name in owned:
            problems.append(f"{text} conflicts with {owned[name]}, which sets '{name}' for "
                            "this command")
        elif name in sources:
            problems.append(f"{sources[name]} and {text} both set '{name}'; give one of them")
        elif name in seen:
            problems.append(f"{seen[name]} and {text} both set '{name}'; give one of them")
        seen[name] = text
    if problems:
        raise UsageError("conflicting options: " + "; ".join(problems))
    return seen


def preset_items(name: str) -> list[str]:
    """The ``--set`` strings of ``--preset name``; an unknown name is a usage error."""
    from apaa_jax.training.presets import preset_overrides

    try:
        return preset_overrides(name)
    except ValueError as err:
        raise UsageError(str(err)) from None


def train_config(args, *, algo: str | None = None, owned: dict | None = None,
                 extra_sets=(), check_multiple: bool = True,
                 random_scenarios: bool | None = None):
    """The :class:`TrainConfig` of a command's options, after :func:`check_conflicts`.

    ``algo`` overrides ``--algo`` (``compare`` trains each algorithm of ``--algos``);
    ``owned`` lists the fields the command decides itself; ``extra_sets`` are ``--set``
    strings the command adds first; ``random_scenarios`` (default: ``--scenario random``)
    trains on a new random scenario every episode. Episodes that ``num_envs`` does not
    divide are refused (``check_multiple``).
    """
    from apaa_jax.training.config import TrainConfig

    sets = check_conflicts(args, owned)
    values = {field: getattr(args, dest) for dest, field in FLAG_FIELDS.items()
              if hasattr(args, dest)}
    if algo is not None:
        values["algo"] = algo
    values["random_scenarios"] = (getattr(args, "scenario", None) == "random"
                                  if random_scenarios is None else random_scenarios)
    preset = getattr(args, "preset", None)
    from_file = [f"{name}={raw}" for name, raw, _ in _config_file(args)]
    try:
        config = TrainConfig(**values).with_overrides(
            [*extra_sets, *from_file, *(preset_items(preset) if preset else []),
             *(getattr(args, "set", None) or [])])
    except ValueError as err:
        raise UsageError(str(err)) from None
    if check_multiple and config.network == "mlp":
        check_episodes_multiple(config, field_source(args, "episodes", sets),
                                field_source(args, "num_envs", sets))
    return config


def field_source(args, field: str, sets: dict | None = None) -> str:
    """How ``field`` got its value: the ``--set``, the flag, or the flag's default."""
    if sets and field in sets:
        return sets[field]
    for dest, f in FLAG_FIELDS.items():
        if f == field and hasattr(args, dest):
            text = flag_text(args, dest)
            return text if given(args, dest) else f"{text} (the default)"
    return f"{field} (the default)"


def check_episodes_multiple(config, episodes_source: str, envs_source: str) -> None:
    """Refuse episodes that ``num_envs`` does not divide (the last iteration would play more
    episodes than asked); the message names both sources and the nearest multiples."""
    n, e = config.paper.episodes, config.num_envs
    if n % e:
        lo, hi = (n // e) * e, (n // e + 1) * e
        near = f"{lo} or {hi}" if lo else f"{hi}"
        raise UsageError(f"{episodes_source} is not a multiple of {envs_source}: every "
                         f"iteration plays {e} episodes side by side, so {n} episodes would "
                         f"train {hi}; ask for {near} episodes, or another --envs")


_CHECKOUT = Path(__file__).resolve().parents[2]
SHIM = _CHECKOUT / "experiments" / "run.py"
"""The repository's documented entry point; an installed package without the repository runs
``python -m apaa_jax.cli.run`` instead."""


def launcher(relative: bool = True) -> list[str]:
    """How this interpreter runs the CLI: ``[python, experiments/run.py]`` in a checkout
    (relative to the current directory where it can be, for commands shown to the user),
    else ``[python, -m, apaa_jax.cli.run]``."""
    # Only this checkout's shim: beside an installed package (site-packages) another
    # project's `experiments/run.py` may stand.
    if not (SHIM.exists() and (_CHECKOUT / "pyproject.toml").exists()):
        return [sys.executable, "-m", "apaa_jax.cli.run"]
    if not relative:
        return [sys.executable, str(SHIM)]
    try:
        return [sys.executable, str(SHIM.relative_to(Path.cwd()))]
    except ValueError:
        return [sys.executable, str(SHIM)]


def command_line(argv: list[str]) -> str:
    """A shell command that runs the CLI with ``argv`` with this interpreter."""
    return shlex.join([*launcher(), *argv])


def resume_settings(args, scenario_from_args):
    """``(config, env_params, scenario label)`` of ``train --out DIR --resume``: the run's
    ``config.json``, with the changes it allows (``--set episodes=N``, ``--log``); options
    given again that differ from it are all listed and refused."""
    import json

    from apaa_jax.env.scenario_io import params_from_dict, params_to_dict
    from apaa_jax.training.config import TrainConfig, short_name
    from apaa_jax.training.resume import (
        RESUMABLE,
        RESUMABLE_GENERALIST,
        ResumeConflict,
        reconcile,
    )

    if not args.out:
        raise UsageError("--resume needs --out DIR, the run to continue")
    cfg_path = Path(args.out) / "config.json"
    if not cfg_path.exists():
        raise UsageError(f"--resume: '{args.out}' holds no config.json, so there is no run to "
                         "resume")
    stored = json.loads(cfg_path.read_text())
    check_conflicts(args)
    generalist = trainer_of(stored) == "generalist"
    base = TrainConfig.from_dict(stored["config"])
    given_ = {}
    for dest, field in FLAG_FIELDS.items():
        if given(args, dest):
            given_[field] = (getattr(args, dest), flag_text(args, dest),
                             field in FLAG_CHANGES_ON_RESUME)
    if args.preset:
        for item in preset_items(args.preset):
            name = short_name(item.split("=", 1)[0].strip())
            value = base.with_overrides([item]).get(name)
            given_[name] = (value, f"--preset {args.preset} ({item})", False)
    for name, raw, text in [*_config_file(args), *parse_sets(args.set)]:
        try:
            value = base.with_overrides([f"{name}={raw}"]).get(name)
            name = short_name(name)
        except ValueError as err:
            raise UsageError(str(err)) from None
        given_[name] = (value, text, True)
    problems = []
    try:
        # Against every field (defaults filled in): a run made before a field existed
        # still resumes, and may set the new field where it is resumable.
        merged = reconcile(base.flat(), given_,
                           RESUMABLE_GENERALIST if generalist else RESUMABLE, str(args.out))
    except ResumeConflict as err:
        problems, merged = err.problems, None
    if any(given(args, d) for d in ("scenario", "auvs", "targets")):
        if params_to_dict(scenario_from_args(args)) != stored["scenario"]:
            problems.append(f"--scenario {args.scenario} differs from the scenario the run used")
    if problems:
        raise ResumeConflict(str(args.out), problems)
    label = stored.get("meta", {}).get("scenario", "the run's scenario")
    return TrainConfig.from_dict(merged), params_from_dict(stored["scenario"]), label
