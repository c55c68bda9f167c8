"""What ``compare`` and ``generalize`` share: a results folder tied to its settings, and
training every learner into it (resumed where a run already exists)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from apaa_jax.analysis.windows import plural
from apaa_jax.cli import options
from apaa_jax.cli.common import UsageError
from apaa_jax.training import interrupt
from apaa_jax.workflows.train import train_and_report


def prepare(out: Path, settings: dict, overwrite: bool, record_name: str = "compare.json") -> None:
    """Create ``out`` for ``settings``: the same settings resume it, other ones are refused
    unless ``overwrite`` (which replaces it)."""
    record = out / record_name
    if record.exists():
        old = json.loads(record.read_text())
        if old != settings and not overwrite:
            diff = sorted(k for k in settings if old.get(k) != settings[k])
            raise UsageError(
                f"'{out}' holds a {old.get('command', 'compare')} run with other settings "
                f"({', '.join(diff)}); pass "
                "--overwrite to replace it, or the same settings to resume it"
            )
        if old != settings:
            shutil.rmtree(out)
    elif out.exists() and any(out.iterdir()) and not overwrite:
        raise UsageError(f"'{out}' already holds results; pass --overwrite to replace them")
    elif out.exists() and overwrite:
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    record.write_text(json.dumps(settings, indent=1))


def config_for(algo: str, args, owned: dict, random_scenarios: bool = False):
    """The config a suite trains ``algo`` with (``owned``: the fields the command sets)."""
    return options.train_config(args, algo=algo, owned=owned, random_scenarios=random_scenarios)


def _train_one(algo: str, args, params, out: Path, label: str, random_scenarios: bool,
               owned: dict):
    from apaa_jax.training.checkpoint import Checkpointer

    config = config_for(algo, args, owned, random_scenarios)
    run = out / algo
    resume = (run / "config.json").exists()
    if resume:
        ck = Checkpointer(run / "checkpoints", keep=config.keep_checkpoints)
        done = ck.latest_step()
        ck.close()
        if done is None:  # interrupted before the first checkpoint: start it again
            shutil.rmtree(run)
            resume = False
    return train_and_report(config, params, run, label, resume=resume,
                            progress=not args.no_progress, quiet=True)


def train_all(algos, args, params, out: Path, label: str, owned: dict,
              random_scenarios: bool = False, where: str = "") -> dict:
    """Train (or resume) every algorithm into ``out/<algo>``; ``{algo: RunResult}``. A Ctrl-C
    names the one it stopped in."""
    results = {}
    for i, algo in enumerate(algos):
        print(f"[{where}{algo}] training {plural(args.seeds, 'seed')} x {args.episodes} "
              "episodes ...", flush=True)
        try:
            results[algo] = _train_one(algo, args, params, out, label, random_scenarios, owned)
        except interrupt.Interrupted as err:
            err.where = f"{where}{algo}, algorithm {i + 1} of {len(algos)}"
            raise
        s = results[algo].summary
        print(f"[{where}{algo}] done in {s['wall_s']:.1f} s (compile {s['compile_s']:.1f} s)",
              flush=True)
    return results


def checkpoint_here(args, what: str) -> None:
    """After training, between report steps: stop on Ctrl-C (the command's next run redoes
    only the report, every learner is trained and checkpointed)."""
    if interrupt.requested():
        interrupt.stop_here(args.episodes, args.episodes, where=f"training done; {what}")
