"""One training run and its reports: what ``train`` does, for either trainer."""

from __future__ import annotations

from apaa_jax.reports.training import write_generalist_reports, write_run_reports
from apaa_jax.training.host import run
from apaa_jax.training.runs import program_for


def train_and_report(config, params, out, scenario_label: str, *, resume=False,
                     overwrite=False, progress=True, quiet=False, placement=None,
                     max_wall_s: float | None = None):
    """Train ``config`` into ``out`` in the one host loop (:func:`apaa_jax.training.host.run`,
    the program :func:`~apaa_jax.training.runs.program_for` picks), then write its reports
    (:func:`~apaa_jax.reports.training.write_run_reports`, or
    :func:`~apaa_jax.reports.training.write_generalist_reports`); returns the
    :class:`~apaa_jax.training.result.RunResult` (with the full summary). In a multi-process
    run (``placement``) only the writing process reports. A run stopped by ``max_wall_s``
    is returned unreported: its reports come when a resume finishes it."""
    say = (lambda *a: None) if quiet else print
    program = program_for(config, params, placement, meta={"scenario": str(scenario_label)})
    result = run(program, out, resume=resume, overwrite=overwrite, progress=progress, log=say,
                 max_wall_s=max_wall_s)
    if (placement is not None and not placement.is_writer) or result.summary.get("stopped"):
        return result
    if result.trainer == "generalist":
        return write_generalist_reports(result, say)
    return write_run_reports(result, scenario_label, say)
