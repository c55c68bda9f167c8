"""Helpers shared by the CLI's commands: run directories and JSON files."""

from __future__ import annotations

import json
import time
from pathlib import Path

from apaa_jax.reports.files import write_json  # noqa: F401 (the commands write with it)


class UsageError(Exception):
    """A bad command-line argument or input file; the CLI prints it and exits with status 2."""


def default_run_dir(kind: str) -> Path:
    """``runs/<kind>-YYYYmmdd-HHMMSS`` (a fresh name, so defaults never overwrite)."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    path = Path("runs") / f"{kind}-{stamp}"
    k = 1
    while path.exists():
        k += 1
        path = Path("runs") / f"{kind}-{stamp}-{k}"
    return path


def prepare_out_dir(path, overwrite: bool) -> Path:
    """Create ``path``; refuse a non-empty existing directory unless ``overwrite``."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UsageError(f"--out '{path}' exists and is not a directory")
    if path.is_dir() and any(path.iterdir()) and not overwrite:
        raise UsageError(
            f"--out '{path}' already holds results; pass --overwrite to replace them "
            "or choose another directory"
        )
    path.mkdir(parents=True, exist_ok=True)
    return path


def check_new_file(path, overwrite: bool, create: bool = True) -> Path:
    """Refuse to replace an existing file unless ``overwrite``; create its parent directory
    (``create=False``: only check, for a command whose inputs can still fail after this;
    it creates the folder when it writes)."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise UsageError(f"'{path}' exists; pass --overwrite to replace it")
    if path.exists() and path.is_dir():
        raise UsageError(f"'{path}' is a directory; name a file")
    if create:
        path.parent.mkdir(parents=True, exist_ok=True)
    return path


def read_json(path, what: str):
    """Read a JSON file; errors name the file and what it was meant to be."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise UsageError(f"{what} file '{path}' does not exist") from None
    except json.JSONDecodeError as err:
        raise UsageError(f"{what} file '{path}' is not valid JSON: {err}") from None


def policies_from_specs(specs, search_budget: int | None = None, sizes=()) -> dict:
    """Each ``--policy`` spec resolved to its policy (spec -> policy), before the command
    creates or replaces anything: a name outside the table, a ``run:DIR`` that cannot be
    read, or one trained on another size than one of ``sizes`` (``[(AUVs, targets), ...]``,
    the scenarios the command will play) is a usage error that names the allowed values and
    leaves ``--out`` untouched."""
    from apaa_jax.named_policies import policy_from_spec
    from apaa_jax.training.runs import check_policy_size

    policies = {}
    for spec in specs or []:
        try:
            policies[spec] = policy_from_spec(spec, search_budget=search_budget)
            for n_u, n_m in sizes:
                check_policy_size(policies[spec], n_u, n_m)
        except (ValueError, RuntimeError) as err:
            raise UsageError(f"--policy {spec}: {err}" if spec.startswith("run:")
                             else str(err)) from None
    return policies


def scenario_from_args(args):
    """The ``EnvParams`` of ``--scenario`` (with ``--auvs``/``--targets`` for 'random')."""
    from apaa_jax.env.scenario_io import resolve_scenario
    from apaa_jax.env.scenarios import RandomScenarioConfig

    n_u, n_m = getattr(args, "auvs", 3), getattr(args, "targets", 5)
    if not 1 <= n_u <= 16:
        raise UsageError(f"--auvs must be in 1..16, got {n_u}")
    if not 1 <= n_m <= 24:
        raise UsageError(f"--targets must be in 1..24, got {n_m}")
    if args.scenario != "random" and (n_u, n_m) != (3, 5):
        raise UsageError("--auvs and --targets size a random scenario; use --scenario random")
    return resolve_scenario(args.scenario, args.seed,
                            RandomScenarioConfig(num_auvs=n_u, num_targets=n_m))
