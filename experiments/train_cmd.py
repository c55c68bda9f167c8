"""``train``, ``eval`` and ``plot``: one learner, S seeds vmapped, into a run directory."""

from __future__ import annotations

import json
from pathlib import Path

import jax
import numpy as np

from apaa_jax.env.scenario_io import params_from_dict
from apaa_jax.env.trajectory import METRIC_NAMES, metrics_to_dict, trajectory_to_dict
from apaa_jax.training import metrics_log
from apaa_jax.training.config import TrainConfig
from apaa_jax.training.loop import run_training
from apaa_jax.training.rollout import rollout
from apaa_jax.training.runs import load_train_run
from experiments.analysis import episodes_to_fraction, final_level, seed_curves
from experiments.apaa_tables import write_tables
from experiments.common import UsageError, default_run_dir, scenario_from_args, write_json
from experiments.plots import plot_generalist_curve, plot_learning_curves, plot_trajectory

REPORTED = ("task_reward", "collisions", "energy_used", "time", "salvaged")


def config_from_args(args) -> TrainConfig:
    """The config of ``train``'s options; ``--scenario random`` trains on a new random
    scenario every episode (``random_scenarios``; ``--set random_scenarios=false`` keeps the
    one drawn from ``--seed``)."""
    from apaa_jax.training.presets import preset_overrides

    base = TrainConfig(algo=args.algo, episodes=args.episodes, num_envs=args.envs,
                       num_seeds=args.seeds, seed=args.seed,
                       random_scenarios=getattr(args, "scenario", None) == "random")
    preset = getattr(args, "preset", None)
    return base.with_overrides([*(preset_overrides(preset) if preset else []), *(args.set or [])])


def last_evals(evals: dict, count: int = 4) -> dict:
    """Per metric: mean over seeds of each seed's mean over its last ``count`` evaluations
    (SPEC section 7), and the sd over seeds."""
    out = {}
    for col in METRIC_NAMES:
        per_seed = []
        for s in np.unique(evals["seed"]):
            sel = evals["seed"] == s
            order = np.argsort(evals["episode"][sel])
            per_seed.append(np.mean(evals[col][sel][order][-count:]))
        out[col] = (float(np.mean(per_seed)), float(np.std(per_seed)))
    return out


def _print_eval_table(title: str, summary: dict) -> None:
    print(title)
    print("  " + " | ".join(f"{c} {summary[c][0]:.2f} ± {summary[c][1]:.2f}" for c in REPORTED))


def run_train(args) -> dict:
    config = config_from_args(args)
    params = scenario_from_args(args)
    if config.network == "attention":
        return _train_generalist(config, params, args)
    out = Path(args.out) if args.out else default_run_dir(config.algo)
    return train_and_report(config, params, out, scenario_label=args.scenario,
                            resume=args.resume, overwrite=args.overwrite,
                            progress=not args.no_progress)


def train_and_report(config, params, out: Path, scenario_label: str, *, resume=False,
                     overwrite=False, progress=True, quiet=False, placement=None) -> dict:
    """Train into ``out``, then write the learning curves, ``summary.json`` and (APAA) the
    TSM/APAM tables; returns the summary. In a multi-process run (``placement``) only the
    writing process reports."""
    say = (lambda *a: None) if quiet else print
    summary = run_training(config, params, out, resume=resume, overwrite=overwrite,
                           progress=progress, log=say, placement=placement)
    if placement is not None and not placement.is_writer:
        if config.algo == "apaa":
            load_run(out)  # the checkpoint restore is collective in a multi-process run
        return summary
    metrics = metrics_log.read_csv(out / "metrics.csv")
    evals = metrics_log.read_csv(out / "eval.csv")
    plot_learning_curves(metrics, out / "learning_curves.png",
                         title=f"{config.algo} on '{scenario_label}', {config.num_seeds} seed(s)",
                         evals=evals)
    episodes, curves = seed_curves(metrics, "tcr")
    last = min(500, max(1, len(episodes) // 2))
    summary["last_500_tcr"] = float(np.mean(final_level(curves, last)))
    to90 = episodes_to_fraction(episodes, curves, 0.9, last=last, window=min(50, last))
    summary["episode_to_90pct_of_final_tcr"] = {"per_seed": [float(x) for x in to90],
                                                 "mean": float(np.nanmean(to90)) if np.isfinite(to90).any() else None}
    summary["greedy_eval_last4"] = last_evals(evals)
    write_json(out / "summary.json", summary)
    say(f"trained {summary['episodes']} episodes x {summary['seeds']} seed(s) in "
        f"{summary['wall_s']:.1f} s (compile {summary['compile_s']:.1f} s)")
    say(f"mean TCR of the last {last} episodes: {summary['last_500_tcr']:.2f}; first episode at "
        f"90% of the final TCR (50-episode average): "
        f"{summary['episode_to_90pct_of_final_tcr']['mean']}")
    if not quiet:
        _print_eval_table("greedy evaluation (mean of the last 4 per seed, ± sd over seeds):",
                          summary["greedy_eval_last4"])
    say(f"wrote {out}/metrics.csv, eval.csv, summary.json and learning_curves.png")
    if config.algo == "apaa":
        _, _, _, rs = load_run(out)
        write_tables(rs.agent.amend, out)
        say(f"wrote {out}/tsm.md, tsm.csv (Table 1) and apam.md, apam.csv (Table 2)")
    return summary


def _train_generalist(config, params, args) -> dict:
    """``train`` with ``network=attention``: the generalist trainer on random scenarios."""
    from apaa_jax.training.generalist_loop import run_generalist

    if config.num_seeds != 1:
        raise UsageError("network=attention trains one seed per run (--seeds 1)")
    out = Path(args.out) if args.out else default_run_dir("generalist")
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


def plot_generalist_run(run: Path) -> Path:
    """``learning_curve.png`` of a generalist run (references computed if missing)."""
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
    path = run / "learning_curve.png"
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


def run_eval(args) -> dict:
    config, params, train, rs = load_run(args.run)
    finals = jax.jit(jax.vmap(train.evaluate))(rs.agent)
    episodes = int(np.asarray(rs.episodes)[0])
    label = "APAA policy (amended argmax, eps = 0)" if config.algo == "apaa" else "greedy policy (eps = 0)"
    m = _eval_table(f"{label} of each seed on the run's scenario, after {episodes} episodes:",
                    finals.metrics, config.num_seeds)
    result = {}
    if hasattr(train.agent, "plain_greedy"):
        plain = jax.jit(jax.vmap(lambda a: train.evaluate(a, train.agent.plain_greedy)))(rs.agent)
        _eval_table("plain Q argmax (no amendment) of each seed:", plain.metrics, config.num_seeds)
        result["plain_q_argmax"] = [metrics_to_dict(jax.tree.map(lambda x, s=s: x[s], plain.metrics))
                                    for s in range(config.num_seeds)]
    best = int(np.argmax(m["tcr"]))
    agent_state = jax.tree.map(lambda x: x[best], rs.agent)

    def policy(key, state, p):
        from apaa_jax.env.observation import observe

        return train.agent.greedy(agent_state, observe(state, p), state, p)

    s0, sf, traj = jax.jit(lambda k: rollout(k, params, policy))(jax.random.PRNGKey(0))
    data = trajectory_to_dict(s0, traj, sf)
    run = Path(args.run)
    write_json(run / "eval_best_trajectory.json", data)
    plot_trajectory(params, data, run / "eval_best.png",
                    title=f"{config.algo}, best seed {best}: task reward "
                          f"{data['metrics']['task_reward']:.1f}, TCR {data['metrics']['tcr']:.1f}")
    result["per_seed"] = [metrics_to_dict(jax.tree.map(lambda x, s=s: x[s], finals.metrics))
                          for s in range(config.num_seeds)]
    result["best_seed"] = best
    write_json(run / "eval_summary.json", result)
    print(f"wrote {run}/eval_best.png (seed {best}), eval_best_trajectory.json, eval_summary.json")
    return result


def run_plot(args) -> Path:
    run = Path(args.run)
    if (run / "curve.csv").exists():
        path = plot_generalist_run(run)
        print(f"wrote {path}")
        return path
    if not (run / "metrics.csv").exists():
        raise UsageError(f"--run '{run}' holds no metrics.csv")
    metrics = metrics_log.read_csv(run / "metrics.csv")
    evals = metrics_log.read_csv(run / "eval.csv") if (run / "eval.csv").exists() else None
    path = run / "learning_curves.png"
    plot_learning_curves(metrics, path, window=args.window, evals=evals)
    print(f"wrote {path}")
    return path
