"""Run directories, the same for every trainer: what ``config.json`` records, the checks
before a run starts or resumes, and which trainer a stored run belongs to.

``config.json`` holds ``{"trainer", "config", "scenario", ...}``: the trainer (``paper``, the
paper-network trainer of :mod:`~apaa_jax.training.loop`, or ``generalist``, the attention
trainer of :mod:`~apaa_jax.training.generalist_loop`), every setting and the scenario, so a
resume needs nothing else.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from apaa_jax.training.checkpoint import CheckpointError
from apaa_jax.training.config import TrainConfig, flatten
from apaa_jax.training.resume import config_differences

TRAINERS = ("paper", "generalist")
"""The values of ``config.json``'s ``"trainer"``."""


class RunDirError(RuntimeError):
    """The run directory cannot be used as asked (exists, or holds nothing to resume)."""


def trainer_of(stored: dict) -> str:
    """The trainer of a stored ``config.json`` record. Records written before runs named
    their trainer are told apart by their network (``attention``: the generalist)."""
    if "trainer" in stored:
        return stored["trainer"]
    config = stored.get("config") or {}
    return "generalist" if config.get("network") == "attention" else "paper"


def read_record(out: Path) -> dict:
    """The stored ``config.json`` of ``out``; an error names the file and what is wrong."""
    path = out / "config.json"
    if not path.exists():
        raise RunDirError(f"'{out}' holds no config.json (not a training run directory)")
    try:
        stored = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise RunDirError(f"'{path}' is not a run config ({err})") from None
    missing = [k for k in ("config", "scenario") if not isinstance(stored, dict) or k not in stored]
    if missing:
        raise RunDirError(f"'{path}' is not a run config (no {' or '.join(missing)})")
    return stored


def prepare(out: Path, record: dict, *, resume: bool, overwrite: bool, resumable,
            own_files: tuple, placement=None) -> dict:
    """Check ``out`` for a run described by ``record`` and return the record the run goes on
    with.

    - ``resume``: ``out`` must hold a run of the same trainer, config (but for the fields in
      ``resumable``), scenario and, where the record has one, seed layout; every difference
      is listed at once. The stored record is returned with the resumable fields brought up
      to date; the caller writes it once the checkpoint has been restored.
    - otherwise ``out`` must be empty unless ``overwrite``; the run's own files
      (``own_files``, ``checkpoints/``, ``tensorboard/``) are removed and ``record`` is
      written. Nothing else in ``out`` is touched.

    With a ``placement`` of several processes, every process checks and only the writer
    changes ``out`` (after a barrier)."""
    if resume:
        if not (out / "config.json").exists():
            raise RunDirError(f"--resume: '{out}' holds no config.json, so there is no run to resume")
        stored = json.loads((out / "config.json").read_text())
        problems = []
        if trainer_of(stored) != record["trainer"]:
            problems.append(f"it is a {trainer_of(stored)} run, not a {record['trainer']} run")
        problems += config_differences(stored.get("config", {}), record["config"], resumable)
        if stored.get("scenario") != record["scenario"]:
            problems.append("the scenario differs from the one the run used")
        if "layout" in record and stored.get("layout") != record["layout"]:
            problems.append(f"the seed layout {record['layout']} differs from the run's "
                            f"{stored.get('layout')} (same seed_block, seeds and processes)")
        if problems:
            raise CheckpointError(f"--resume: the run in '{out}' was made with other settings: "
                                  + "; ".join(problems)
                                  + "; resume with the same settings or start a new run")
        merged, asked = flatten(stored["config"]), flatten(record["config"])
        for name in (*resumable, "per_beta_episodes"):  # the latter only when pinned
            if name in asked:
                merged[name] = asked[name]
        stored["config"] = TrainConfig.from_dict(merged).to_dict()
        stored["trainer"] = record["trainer"]
        return stored
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise RunDirError(
            f"'{out}' already holds results; pass --resume to continue that run or "
            "--overwrite to replace it"
        )
    if placement is not None:
        placement.sync("apaa_jax:prepare")
        if not placement.is_writer:
            return record
    if out.exists():
        for name in own_files:
            (out / name).unlink(missing_ok=True)
        shutil.rmtree(out / "checkpoints", ignore_errors=True)
        shutil.rmtree(out / "tensorboard", ignore_errors=True)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(record, indent=1))
    return record
