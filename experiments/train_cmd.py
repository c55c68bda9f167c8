"""``train``, ``eval`` and ``plot``: one learner, S seeds vmapped, into a run directory."""

from __future__ import annotations

import json
from pathlib import Path

import jax
import numpy as np

from apaa_jax.analysis.convergence import definition
from apaa_jax.analysis.intervals import (
    describe,
    feasible_range,
    format_mean_sd,
    format_stat,
    summarize,
)
from apaa_jax.analysis.windows import (
    LAST_EVALUATIONS,
    check_window,
    evaluations_label,
    final_label,
    final_window,
    plural,
    smoothing_label,
    smoothing_window,
)
from apaa_jax.env.scenario_io import params_from_dict
from apaa_jax.env.trajectory import METRIC_NAMES, metrics_to_dict, trajectory_to_dict
from apaa_jax.training import metrics_log
from apaa_jax.training.config import TrainConfig
from apaa_jax.training.loop import run_training
from apaa_jax.training.rollout import rollout
from apaa_jax.training.runs import load_train_run
from experiments import options
from experiments.analysis import episodes_to_fraction, final_level, seed_curves
from experiments.apaa_tables import write_tables
from experiments.common import (
    UsageError,
    check_new_file,
    default_run_dir,
    scenario_from_args,
    write_json,
)
from experiments.plan_cmd import metrics_title
from experiments.plots import plot_generalist_curve, plot_learning_curves, plot_trajectory

REPORTED = ("task_reward", "collisions", "energy_used", "time", "salvaged")


def config_from_args(args) -> TrainConfig:
    """The config of ``train``'s options; ``--scenario random`` trains on a new random
    scenario every episode (``random_scenarios``; ``--set random_scenarios=false`` keeps the
    one drawn from ``--seed``). Conflicting options are refused (:mod:`experiments.options`)."""
    return options.train_config(args)


def metric_bounds(params) -> dict:
    """``{metric: (low, high)}``: what an episode on ``params`` can produce."""
    from apaa_jax.training.evaluation import max_task_reward

    bounds = dict(max_task_reward=float(np.asarray(max_task_reward(params))),
                  horizon=float(np.asarray(params.max_steps * params.dt)),
                  num_targets=int(params.num_targets))
    return {m: feasible_range(m, **bounds) for m in METRIC_NAMES}


def last_evals(evals: dict, count: int = LAST_EVALUATIONS, bounds: dict | None = None) -> dict:
    """Greedy evaluations summarised as Table 10 does: per seed the mean of its last
    ``count`` evaluations (all it has, if fewer), then over seeds.

    Returns ``{"evaluations": k, "episodes": [...], "seeds": S, "label": "...",
    "metrics": {metric: {"mean", "sd", "n", "lo", "hi", "method", "level"}}}``; ``k`` and
    ``episodes`` are the ones actually averaged, and each interval lies inside ``bounds``."""
    seeds = np.unique(evals["seed"])
    per_seed = {c: [] for c in METRIC_NAMES}
    used = None
    for s in seeds:
        sel = evals["seed"] == s
        order = np.argsort(evals["episode"][sel])
        eps = evals["episode"][sel][order][-count:]
        used = eps if used is None or len(eps) < len(used) else used
        for c in METRIC_NAMES:
            per_seed[c].append(float(np.mean(evals[c][sel][order][-count:])))
    k = len(used)
    bounds = bounds or {}
    return {"evaluations": k, "episodes": [int(e) for e in used], "seeds": len(seeds),
            "label": f"per seed, the mean of {evaluations_label(k, used)}; then over "
                     f"{plural(len(seeds), 'seed')}",
            "metrics": {c: summarize(per_seed[c], *bounds.get(c, (-np.inf, np.inf)))
                        for c in METRIC_NAMES}}


def _print_eval_table(title: str, summary: dict) -> None:
    print(title)
    print("  " + " | ".join(f"{c} {format_mean_sd(summary['metrics'][c], 2)}" for c in REPORTED))


def run_train(args) -> dict:
    if args.resume:
        config, params, label = resume_settings(args)
    else:
        config = config_from_args(args)
        params = scenario_from_args(args)
        label = args.scenario
    if config.network == "attention":
        return _train_generalist(config, params, args)
    out = Path(args.out) if args.out else default_run_dir(config.algo)
    args.out = str(out)  # the resume command printed on Ctrl-C names it
    return train_and_report(config, params, out, scenario_label=label,
                            resume=args.resume, overwrite=args.overwrite,
                            progress=not args.no_progress)


def resume_settings(args):
    """``(config, env_params, scenario label)`` of ``train --out DIR --resume``: the run's
    ``config.json``, with the changes it allows (``--set episodes=N``); options given again
    that differ from it are all listed and refused."""
    from apaa_jax.env.scenario_io import params_to_dict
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
    options.check_conflicts(args)
    generalist = stored.get("trainer") == "generalist"
    base = TrainConfig.from_dict(stored["config"])
    given = {}
    for dest, field in options.FLAG_FIELDS.items():
        if options.given(args, dest):
            given[field] = (getattr(args, dest), options.flag_text(args, dest), False)
    if args.preset:
        for item in options.preset_items(args.preset):
            name = item.split("=", 1)[0]
            value = getattr(base.with_overrides([item]), name)
            given[name] = (value, f"--preset {args.preset} ({item})", False)
    for name, _, text in options.parse_sets(args.set):
        try:
            value = getattr(base.with_overrides([text[len("--set "):]]), name)
        except ValueError as err:
            raise UsageError(str(err)) from None
        given[name] = (value, text, True)
    problems = []
    try:
        merged = reconcile(stored["config"], given,
                           RESUMABLE_GENERALIST if generalist else RESUMABLE, str(args.out))
    except ResumeConflict as err:
        problems, merged = err.problems, None
    if any(options.given(args, d) for d in ("scenario", "auvs", "targets")):
        if params_to_dict(scenario_from_args(args)) != stored["scenario"]:
            problems.append(f"--scenario {args.scenario} differs from the scenario the run used")
    if problems:
        raise ResumeConflict(str(args.out), problems)
    label = stored.get("meta", {}).get("scenario", "the run's scenario")
    return TrainConfig.from_dict(merged), params_from_dict(stored["scenario"]), label


def train_and_report(config, params, out: Path, scenario_label: str, *, resume=False,
                     overwrite=False, progress=True, quiet=False, placement=None) -> dict:
    """Train into ``out``, then write the learning curves, ``summary.json`` and (APAA) the
    TSM/APAM tables; returns the summary. In a multi-process run (``placement``) only the
    writing process reports."""
    say = (lambda *a: None) if quiet else print
    summary = run_training(config, params, out, resume=resume, overwrite=overwrite,
                           progress=progress, log=say, placement=placement,
                           meta={"scenario": str(scenario_label)})
    if placement is not None and not placement.is_writer:
        if config.algo == "apaa":
            load_run(out)  # the checkpoint restore is collective in a multi-process run
        return summary
    return report_run(config, params, out, scenario_label, summary, quiet=quiet)


def report_run(config, params, out: Path, scenario_label: str, summary: dict, *,
               quiet: bool = False) -> dict:
    """The reports of a finished run directory: ``learning_curves.png``, the statistics in
    ``summary.json`` (named fields; windows and counts from the run itself) and, for APAA,
    the TSM/APAM tables. Returns the summary."""
    say = (lambda *a: None) if quiet else print
    metrics = metrics_log.read_csv(out / "metrics.csv")
    evals = metrics_log.read_csv(out / "eval.csv")
    episodes, curves = seed_curves(metrics, "tcr")
    S = curves.shape[0]
    last = final_window(len(episodes))
    window = smoothing_window(len(episodes))
    plot_learning_curves(metrics, out / "learning_curves.png", window=window, evals=evals,
                         title=learning_title(config.algo, scenario_label, S, window))
    bounds = metric_bounds(params)
    final = final_level(curves, last)
    summary["final_tcr"] = {**summarize(final, *bounds["tcr"]), "window": last,
                            "label": f"per seed, the mean TCR of {final_label(last)}"}
    to90 = episodes_to_fraction(episodes, curves, 0.9, last=last, window=window)
    reached = np.isfinite(to90)
    summary["convergence"] = {
        "definition": definition(0.9, window, last), "fraction": 0.9, "window": window,
        "last": last, "per_seed": [float(x) if np.isfinite(x) else None for x in to90],
        "reached": int(reached.sum()), "seeds": S,
        **summarize(to90[reached], 1, float(episodes[-1]))}
    summary["greedy_eval"] = last_evals(evals, bounds=bounds)
    write_json(out / "summary.json", summary)
    say(f"trained {summary['episodes']} episodes x {plural(summary['seeds'], 'seed')} in "
        f"{summary['wall_s']:.1f} s (compile {summary['compile_s']:.1f} s)")
    conv = summary["convergence"]
    say(f"mean TCR of {final_label(last)}: {format_stat(summary['final_tcr'], 2)} "
        f"({describe(summary['final_tcr']['method'], S)})")
    say(f"convergence ({conv['definition']}): "
        + (f"episode {format_stat(conv, 0)} in {conv['reached']} of {plural(S, 'seed')}"
           if conv["reached"] else "never"))
    if not quiet:
        _print_eval_table(f"greedy evaluation ({summary['greedy_eval']['label']}; mean ± sd):",
                          summary["greedy_eval"])
    say(f"wrote {out}/metrics.csv, eval.csv, summary.json and learning_curves.png")
    if config.algo == "apaa":
        _, _, _, rs = load_run(out)
        write_tables(rs.agent.amend, out)
        say(f"wrote {out}/tsm.md, tsm.csv (Table 1) and apam.md, apam.csv (Table 2)")
    return summary


def learning_title(algo: str, scenario_label: str, seeds: int, window: int) -> str:
    """Title of ``learning_curves.png``: the learner, the scenario, seeds and smoothing."""
    band = "seed min-max band" if seeds > 1 else "one seed, no band"
    return (f"{algo.upper()} on '{scenario_label}', {plural(seeds, 'seed')}: "
            f"{smoothing_label(window)} of the training episodes ({band}); "
            "points: greedy evaluations")


def _train_generalist(config, params, args) -> dict:
    """``train`` with ``network=attention``: the generalist trainer on random scenarios."""
    from apaa_jax.training.generalist_loop import run_generalist

    if config.num_seeds != 1:
        raise UsageError("network=attention trains one seed per run (--seeds 1)")
    out = Path(args.out) if args.out else default_run_dir("generalist")
    args.out = str(out)  # the resume command printed on Ctrl-C names it
    limit = getattr(args, "max_minutes", None)
    summary = run_generalist(config, params, out, resume=args.resume, overwrite=args.overwrite,
                             progress=not args.no_progress,
                             max_wall_s=None if limit is None else 60.0 * limit)
    path = plot_generalist_run(out)
    final = summary["final"]
    held = ", ".join(f"{k[len('heldout_'):-len('_task_fraction')]} {v:.3f}"
                     for k, v in final.items() if k.endswith("_task_fraction") and
                     k.startswith("heldout_"))
    print(f"trained {summary['iterations']} iterations, {summary['env_steps']:.3g} env steps in "
          f"{summary['wall_s']:.0f} s (compile {summary['compile_s']:.0f} s)"
          + (f"; stopped: {summary['stopped']}" if summary.get("stopped") else ""))
    print(f"held-out task reward / max (greedy) by size: {held}")
    print(f"wrote {out}/config.json, curve.csv, params.msgpack, summary.json and {path.name}; "
          f"use it with --policy run:{out}")
    return summary


def plot_generalist_run(run: Path, path: Path | None = None) -> Path:
    """``learning_curve.png`` (or ``path``) of a generalist run (references computed if
    missing)."""
    from apaa_jax.training.generalist import make_generalist_train
    from apaa_jax.training.generalist_loop import heldout_batches, reference_metrics

    ref_path = run / "references.json"
    if not ref_path.exists():
        stored = json.loads((run / "config.json").read_text())
        config = TrainConfig.from_dict(stored["config"])
        train = make_generalist_train(config, params_from_dict(stored["scenario"]))
        write_json(ref_path, reference_metrics(heldout_batches(train, config.eval_scenarios)))
    references = json.loads(ref_path.read_text())
    algo = json.loads((run / "config.json").read_text())["config"].get("algo", "ppo")
    path = run / "learning_curve.png" if path is None else path
    plot_generalist_curve(metrics_log.read_csv(run / "curve.csv"), references, path,
                          learner=algo.upper())
    return path


def load_run(run_dir):
    """``(config, env_params, train, runner_state)`` of the newest checkpoint in ``run_dir``."""
    if not (Path(run_dir) / "config.json").exists():
        raise UsageError(f"--run '{run_dir}' holds no config.json (not a training run directory)")
    return load_train_run(run_dir)


def _eval_table(title, metrics, num_seeds):
    m = {k: np.asarray(getattr(metrics, k)) for k in METRIC_NAMES}
    print(title)
    print(f"{'seed':>6} " + " ".join(f"{c:>12}" for c in ("tcr", *REPORTED)))
    for s in range(num_seeds):
        print(f"{s:>6} " + " ".join(f"{m[c][s]:>12.2f}" for c in ("tcr", *REPORTED)))
    print(f"{'mean':>6} " + " ".join(f"{m[c].mean():>12.2f}" for c in ("tcr", *REPORTED)))
    return m


EVAL_FILES = ("eval_summary.json", "eval_best_trajectory.json", "eval_best.png")
"""What ``eval`` writes into the run directory."""


def run_eval(args) -> dict:
    from apaa_jax.training.progress import Bar

    run = Path(args.run)
    config, params, train, rs = load_run(run)
    if not getattr(args, "overwrite", False):
        for name in EVAL_FILES:
            check_new_file(run / name, False)
    steps = 3 + hasattr(train.agent, "plain_greedy")
    bar = Bar(steps, unit="step", desc=f"eval {config.algo}",
              enabled=not getattr(args, "no_progress", True))
    finals = jax.jit(jax.vmap(train.evaluate))(rs.agent)
    bar.advance(1)
    episodes = int(np.asarray(rs.episodes)[0])
    label = ("policy (amended argmax, eps = 0)" if config.algo == "apaa"
             else "greedy policy (eps = 0)")
    result = {}
    plain = None
    if hasattr(train.agent, "plain_greedy"):
        plain = jax.jit(jax.vmap(lambda a: train.evaluate(a, train.agent.plain_greedy)))(rs.agent)
        bar.advance(1)
    best = int(np.argmax(np.asarray(finals.metrics.tcr)))
    agent_state = jax.tree.map(lambda x: x[best], rs.agent)

    def policy(key, state, p):
        from apaa_jax.env.observation import observe

        return train.agent.greedy(agent_state, observe(state, p), state, p)

    s0, sf, traj = jax.jit(lambda k: rollout(k, params, policy))(jax.random.PRNGKey(0))
    bar.advance(1)
    data = trajectory_to_dict(s0, traj, sf)
    write_json(run / "eval_best_trajectory.json", data)
    scenario = json.loads((run / "config.json").read_text()).get("meta", {}).get("scenario")
    where = f" on '{scenario}'" if scenario else ""
    plot_trajectory(params, data, run / "eval_best.png",
                    title=f"{config.algo.upper()} {label}, best of "
                          f"{plural(config.num_seeds, 'seed')} (seed {best}) after {episodes} "
                          f"episodes{where}:\n{metrics_title(data['metrics'], params.num_targets)}")
    bar.advance(1)
    bar.close()
    _eval_table(f"{config.algo.upper()} {label} of each seed on the run's scenario, after "
                f"{episodes} episodes:",
                finals.metrics, config.num_seeds)
    if plain is not None:
        _eval_table("plain Q argmax (no amendment) of each seed:", plain.metrics, config.num_seeds)
        result["plain_q_argmax"] = [metrics_to_dict(jax.tree.map(lambda x, s=s: x[s], plain.metrics))
                                    for s in range(config.num_seeds)]
    result["per_seed"] = [metrics_to_dict(jax.tree.map(lambda x, s=s: x[s], finals.metrics))
                          for s in range(config.num_seeds)]
    result["best_seed"] = best
    result["episodes"] = episodes
    write_json(run / "eval_summary.json", result)
    print(f"wrote {run}/eval_best.png (seed {best}), eval_best_trajectory.json, eval_summary.json")
    return result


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
    run = Path(args.run)
    if (run / "curve.csv").exists():
        path = plot_generalist_run(run, _plot_path(run, args, "learning_curve.png"))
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
                         title=learning_title(algo, scenario, curves.shape[0], window))
    print(f"wrote {path}")
    return path
