"""``train``: one learner, S seeds vmapped, into a run directory (and its reports)."""

from __future__ import annotations

from pathlib import Path

from apaa_jax.cli import options
from apaa_jax.cli.common import UsageError, default_run_dir, scenario_from_args
from apaa_jax.workflows.train import train_and_report


def config_from_args(args):
    """The config of ``train``'s options; ``--scenario random`` trains on a new random
    scenario every episode (``random_scenarios``; ``--set random_scenarios=false`` keeps the
    one drawn from ``--seed``). Conflicting options are refused (:mod:`apaa_jax.cli.options`)."""
    return options.train_config(args)


def run_train(args):
    if args.resume:
        config, params, label = options.resume_settings(args, scenario_from_args)
    else:
        config = config_from_args(args)
        params = scenario_from_args(args)
        label = args.scenario
    if config.log == "tensorboard":
        from apaa_jax.env.extras import MissingExtra
        from apaa_jax.training.tensorboard import check_available

        try:
            check_available()
        except MissingExtra as err:
            raise UsageError(str(err)) from None
    generalist = config.network == "attention"
    out = Path(args.out) if args.out else default_run_dir(
        "generalist" if generalist else config.algo)
    args.out = str(out)  # the resume command printed on Ctrl-C names it
    limit = getattr(args, "max_minutes", None)
    result = train_and_report(config, params, out, scenario_label=label, resume=args.resume,
                              overwrite=args.overwrite, progress=not args.no_progress,
                              max_wall_s=None if limit is None else 60.0 * limit)
    if result.summary.get("stopped"):
        unit, total = (("iteration", config.generalist.iterations) if generalist
                       else ("episode", config.paper.episodes))
        print(f"stopped at {unit} {result.summary[unit + 's']} of {total} (past "
              f"--max-minutes {limit:g}); resume with: "
              f"{options.command_line(['train', '--out', str(out), '--resume'])}")
    return result
