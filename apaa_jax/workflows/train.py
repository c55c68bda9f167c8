"""One training run and its reports: what ``train`` does."""

from __future__ import annotations

from apaa_jax.reports.training import write_generalist_reports, write_run_reports
from apaa_jax.training.generalist_loop import run_generalist
from apaa_jax.training.loop import run_training


def train_and_report(config, params, out, scenario_label: str, *, resume=False,
                     overwrite=False, progress=True, quiet=False, placement=None,
                     max_wall_s: float | None = None):
    """:func:`~apaa_jax.training.loop.run_training` into ``out``, then
    :func:`~apaa_jax.reports.training.write_run_reports`; returns the
    :class:`~apaa_jax.training.result.RunResult` (with the full summary). In a multi-process
    run (``placement``) only the writing process reports. A run stopped by ``max_wall_s``
    is returned unreported: its reports come when a resume finishes it."""
    say = (lambda *a: None) if quiet else print
    result = run_training(config, params, out, resume=resume, overwrite=overwrite,
                          progress=progress, log=say, placement=placement,
                          meta={"scenario": str(scenario_label)}, max_wall_s=max_wall_s)
    if (placement is not None and not placement.is_writer) or result.summary.get("stopped"):
        return result
    return write_run_reports(result, scenario_label, say)


def train_generalist_and_report(config, params, out, *, resume=False, overwrite=False,
                                progress=True, quiet=False, placement=None,
                                max_wall_s: float | None = None):
    """:func:`~apaa_jax.training.generalist_loop.run_generalist` into ``out``, then
    :func:`~apaa_jax.reports.training.write_generalist_reports` (unless stopped early or not
    the writing process); returns the :class:`~apaa_jax.training.result.RunResult`."""
    say = (lambda *a: None) if quiet else print
    result = run_generalist(config, params, out, resume=resume, overwrite=overwrite,
                            progress=progress, log=say, placement=placement,
                            max_wall_s=max_wall_s)
    if (placement is not None and not placement.is_writer) or result.summary.get("stopped"):
        return result
    return write_generalist_reports(result, say)
