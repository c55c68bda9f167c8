"""``eval`` and ``plot``: the greedy evaluation and the learning curves of a run directory."""

from __future__ import annotations

import json
from pathlib import Path

from apaa_jax.analysis.windows import check_window
from apaa_jax.cli.common import UsageError, check_new_file
from apaa_jax.reports import training as reports
from apaa_jax.training import metrics_log


def load_cli_run(run_dir):
    """:func:`apaa_jax.load_run` of ``--run``, refusing a folder that is no run."""
    from apaa_jax.training.runs import load_run

    if not (Path(run_dir) / "config.json").exists():
        raise UsageError(f"--run '{run_dir}' holds no config.json (not a training run directory)")
    return load_run(run_dir)


def run_eval(args) -> dict:
    from apaa_jax.progress import Bar

    run = Path(args.run)
    result = load_cli_run(run)
    config = result.config
    if not getattr(args, "overwrite", False):
        for name in reports.EVAL_FILES:
            check_new_file(run / name, False)
    steps = 2 + hasattr(result.train.agent, "plain_greedy")  # programs, then files
    bar = Bar(steps, unit="step", desc=f"eval {config.algo}",
              enabled=not getattr(args, "no_progress", True))
    ev = reports.greedy_evaluation(result, bar.advance)
    out = reports.write_evaluation(result, ev, run)
    bar.advance(1)
    bar.close()
    print("\n".join(reports.eval_table(
        f"{config.algo.upper()} {ev['label']} of each seed on the run's scenario, after "
        f"{ev['episodes']} episodes:", ev["metrics"], config.num_seeds)))
    if ev["plain"] is not None:
        print("\n".join(reports.eval_table("plain Q argmax (no amendment) of each seed:",
                                           ev["plain"], config.num_seeds)))
    print(f"wrote {run}/eval_best.png (seed {ev['best_seed']}), eval_best_trajectory.json, "
          "eval_summary.json")
    return out


def _plot_path(run: Path, args, default: str) -> Path:
    """Where ``plot`` writes: ``--out``, else ``default``, else ``<stem>-w<window><ext>`` if
    ``default`` exists; an existing file is replaced only with ``--overwrite``."""
    overwrite = getattr(args, "overwrite", False)
    if getattr(args, "out", None):
        return check_new_file(args.out, overwrite)
    path = run / default
    if path.exists() and not overwrite:
        path = path.with_name(f"{path.stem}-w{args.window}{path.suffix}")
    return check_new_file(path, overwrite)


def run_plot(args) -> Path:
    from apaa_jax.analysis.curves import seed_curves
    from apaa_jax.reports.plots import plot_learning_curves

    run = Path(args.run)
    if (run / "curve.csv").exists():
        path = reports.plot_generalist_run(run, _plot_path(run, args, "learning_curve.png"))
        print(f"wrote {path}")
        return path
    if not (run / "metrics.csv").exists():
        raise UsageError(f"--run '{run}' holds no metrics.csv")
    metrics = metrics_log.read_csv(run / "metrics.csv")
    episodes, curves = seed_curves(metrics, "tcr")
    try:
        window = check_window(args.window, len(episodes))
    except ValueError as err:
        raise UsageError(str(err)) from None
    evals = metrics_log.read_csv(run / "eval.csv") if (run / "eval.csv").exists() else None
    path = _plot_path(run, args, "learning_curves.png")
    stored = json.loads((run / "config.json").read_text()) if (run / "config.json").exists() else {}
    algo = stored.get("config", {}).get("algo", "?")
    scenario = stored.get("meta", {}).get("scenario", "the run's scenario")
    plot_learning_curves(metrics, path, window=window, evals=evals,
                         title=reports.learning_title(algo, scenario, curves.shape[0], window))
    print(f"wrote {path}")
    return path
