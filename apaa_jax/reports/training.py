"""The reports of one training run, written from its :class:`~apaa_jax.training.result.RunResult`:
``learning_curves.png``, the statistics of ``summary.json``, the APAA tables, and the greedy
evaluation of every seed (``eval``).

Every window, count and label comes from the run itself (:mod:`apaa_jax.analysis.windows`),
every interval stays inside what an episode can produce (:mod:`apaa_jax.analysis.intervals`).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from apaa_jax.analysis.convergence import definition
from apaa_jax.analysis.curves import episodes_to_fraction, final_level, seed_curves
from apaa_jax.analysis.intervals import (
    describe,
    feasible_range,
    format_mean_sd,
    format_stat,
    summarize,
)
from apaa_jax.analysis.windows import (
    LAST_EVALUATIONS,
    evaluations_label,
    final_label,
    final_window,
    plural,
    smoothing_label,
    smoothing_window,
)
from apaa_jax.env.trajectory import METRIC_NAMES
from apaa_jax.reports.files import write_json

REPORTED = ("task_reward", "collisions", "energy_used", "time", "salvaged")
"""Metrics of the terminal tables, after TCR."""

EVAL_FILES = ("eval_summary.json", "eval_best_trajectory.json", "eval_best.png")
"""What :func:`write_evaluation` writes into the run directory."""


def metric_bounds(params) -> dict:
    """``{metric: (low, high)}``: what an episode on ``params`` can produce."""
    from apaa_jax.play.evaluation import max_task_reward

    bounds = dict(max_task_reward=float(np.asarray(max_task_reward(params))),
                  horizon=float(np.asarray(params.max_steps * params.dt)),
                  num_targets=int(params.num_targets))
    return {m: feasible_range(m, **bounds) for m in METRIC_NAMES}


def per_seed_last(evals: dict, column: str, count: int = LAST_EVALUATIONS) -> np.ndarray:
    """Per seed, the mean of its last ``count`` greedy evaluations of ``column`` (all it
    has, if fewer): what :func:`last_evals` summarises over seeds."""
    _, values = seed_curves(evals, column)
    return np.array([float(np.mean(row[-count:])) for row in values])


def last_evals(evals: dict, count: int = LAST_EVALUATIONS, bounds: dict | None = None) -> dict:
    """Greedy evaluations summarised as Table 10 does: per seed the mean of its last
    ``count`` evaluations (all it has, if fewer), then over seeds.

    Returns ``{"evaluations": k, "episodes": [...], "seeds": S, "label": "...",
    "metrics": {metric: {"mean", "sd", "n", "lo", "hi", "method", "level"}}}``; ``k`` and
    ``episodes`` are the ones actually averaged, and each interval lies inside ``bounds``."""
    seeds = np.unique(evals["seed"])
    per_seed = {c: list(per_seed_last(evals, c, count)) for c in METRIC_NAMES}
    episodes = seed_curves(evals, METRIC_NAMES[0])[0]  # every seed: the same episodes
    used = episodes[-count:]
    k = len(used)
    bounds = bounds or {}
    return {"evaluations": k, "episodes": [int(e) for e in used], "seeds": len(seeds),
            "label": f"per seed, the mean of {evaluations_label(k, used)}; then over "
                     f"{plural(len(seeds), 'seed')}",
            "metrics": {c: summarize(per_seed[c], *bounds.get(c, (-np.inf, np.inf)))
                        for c in METRIC_NAMES}}


def run_statistics(result) -> dict:
    """``summary.json``'s statistics of a run: ``final_tcr`` (per seed, the mean TCR of the
    final window), ``convergence`` (episodes to 90 % of the way to the seed's own final
    level) and ``greedy_eval`` (:func:`last_evals`)."""
    episodes, curves = result.curves("tcr")
    S = curves.shape[0]
    last = final_window(len(episodes))
    window = smoothing_window(len(episodes))
    bounds = metric_bounds(result.env_params)
    out = {"final_tcr": {**summarize(final_level(curves, last), *bounds["tcr"]),
                         "window": last,
                         "label": f"per seed, the mean TCR of {final_label(last)}"}}
    to90 = episodes_to_fraction(episodes, curves, 0.9, last=last, window=window)
    reached = np.isfinite(to90)
    out["convergence"] = {
        "definition": definition(0.9, window, last), "fraction": 0.9, "window": window,
        "last": last, "per_seed": [float(x) if np.isfinite(x) else None for x in to90],
        "reached": int(reached.sum()), "seeds": S,
        **summarize(to90[reached], 1, float(episodes[-1]))}
    out["greedy_eval"] = last_evals(result.evaluations, bounds=bounds)
    return out


def learning_title(algo: str, scenario_label: str, seeds: int, window: int) -> str:
    """Title of ``learning_curves.png``: the learner, the scenario, seeds and smoothing."""
    band = "seed min-max band" if seeds > 1 else "one seed, no band"
    return (f"{algo.upper()} on '{scenario_label}', {plural(seeds, 'seed')}: "
            f"{smoothing_label(window)} of the training episodes ({band}); "
            "points: greedy evaluations")


def eval_summary_line(summary: dict) -> str:
    """``"task_reward 112.30 ± 1.20 | collisions ..."``: a greedy-evaluation summary."""
    return "  " + " | ".join(f"{c} {format_mean_sd(summary['metrics'][c], 2)}"
                             for c in REPORTED)


RUN_FILES = ("config.json", "metrics.csv", "eval.csv", "timing.json", "summary.json",
             "learning_curves.png", "checkpoints/", "tensorboard/")
"""What a finished ``train`` run directory holds (``tensorboard/`` with ``--log
tensorboard``), in the order the "wrote" line lists them."""


def written_files(out) -> list[str]:
    """The names of :data:`RUN_FILES` that ``out`` holds."""
    return [name for name in RUN_FILES if (Path(out) / name.rstrip("/")).exists()]


def listed(names) -> str:
    """``"a, b and c"``."""
    names = list(names)
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def write_run_reports(result, scenario_label: str, say=print):
    """``learning_curves.png``, ``summary.json`` (the run's summary and
    :func:`run_statistics`) and, for APAA, the TSM/APAM tables (Tables 1 and 2) of a finished
    run, into its directory; ``say`` prints the lines a user reads. Returns the result with
    the full summary."""
    from apaa_jax.reports.plots import plot_learning_curves

    out = Path(result.out_dir)
    config = result.config
    episodes, curves = result.curves("tcr")
    S = curves.shape[0]
    window = smoothing_window(len(episodes))
    last = final_window(len(episodes))
    plot_learning_curves(result.metrics, out / "learning_curves.png", window=window,
                         evals=result.evaluations,
                         title=learning_title(config.algo, scenario_label, S, window))
    summary = {**result.summary, **run_statistics(result)}
    write_json(out / "summary.json", summary)
    say(f"trained {summary['episodes']} episodes x {plural(summary['seeds'], 'seed')} in "
        f"{summary['wall_s']:.1f} s (compile {summary['compile_s']:.1f} s)")
    conv = summary["convergence"]
    say(f"mean TCR of {final_label(last)}: {format_stat(summary['final_tcr'], 2)} "
        f"({describe(summary['final_tcr']['method'], S)})")
    # The definition is long: summary.json holds it, docs/training.md states it.
    say(f"convergence to {conv['fraction'] * 100:g} % of the way to the final level (defined "
        "in summary.json, docs/training.md): "
        + (f"episode {format_stat(conv, 0)} in {conv['reached']} of {plural(S, 'seed')}"
           if conv["reached"] else "never"))
    say(f"greedy evaluation ({summary['greedy_eval']['label']}"
        + ("; mean ± sd):" if S > 1 else "):"))
    say(eval_summary_line(summary["greedy_eval"]))
    say(f"wrote {out}/{listed(written_files(out))}")
    if config.algo == "apaa":
        from apaa_jax.reports.apaa_tables import write_tables

        write_tables(result.state.agent.amend, out)
        say(f"wrote {out}/tsm.md, tsm.csv (Table 1) and apam.md, apam.csv (Table 2)")
    return dataclasses.replace(result, summary=summary)


_EPISODE_PROGRAMS: dict = {}
"""``id(train) -> (train, {(plain, with_terms): jitted program})`` for the newest trainers:
a report made again in the process (``compare --resume``, ``eval`` of a run trained in the
same process) reuses the traced program. The entry holds the trainer, so its id stays its own."""
EPISODE_PROGRAM_TRAINERS = 8
"""How many trainers' evaluation programs :data:`_EPISODE_PROGRAMS` keeps."""


def _episodes_program(train, plain: bool, with_terms: bool):
    """``jit(vmap(one))`` over seeds: ``one(agent_state)`` plays the greedy (``plain``: the
    plain argmax's) episode on the trainer's scenario and returns ``(initial state, final
    state, trajectory, reward terms or None)``."""
    import jax

    from apaa_jax.analysis.terms import reward_terms
    from apaa_jax.play.evaluation import agent_policy
    from apaa_jax.play.rollout import rollout

    entry = _EPISODE_PROGRAMS.pop(id(train), None)
    if entry is None or entry[0] is not train:
        entry = (train, {})
    _EPISODE_PROGRAMS[id(train)] = entry  # newest last
    while len(_EPISODE_PROGRAMS) > EPISODE_PROGRAM_TRAINERS:
        _EPISODE_PROGRAMS.pop(next(iter(_EPISODE_PROGRAMS)))
    programs = entry[1]
    if (plain, with_terms) not in programs:
        params = train.env_params
        greedy = train.agent.plain_greedy if plain else None

        def one(agent_state):
            policy = agent_policy(train.agent, agent_state, greedy)
            s0, sf, traj = rollout(jax.random.PRNGKey(0), params, policy)
            return s0, sf, traj, reward_terms(params, traj.actions) if with_terms else None

        programs[(plain, with_terms)] = jax.jit(jax.vmap(one))
    return programs[(plain, with_terms)]


def greedy_evaluation(result, advance=None, with_plain_trajectory: bool = False,
                      with_terms: bool = False) -> dict:
    """One greedy (``eps = 0``) episode of every seed on the run's scenario, and the best
    seed's trajectory.

    Returns ``{"metrics": per-seed EpisodeMetrics, "plain": the plain Q argmax's (APAA) or
    None, "best_seed", "episodes", "label", "trajectory": trajectory dict of the best
    seed}``, and with ``with_plain_trajectory`` (APAA) also ``plain_best_seed`` and
    ``plain_trajectory``, the plain argmax's best seed; with ``with_terms``, ``terms`` (and
    for APAA ``plain_terms``): every seed's team totals of the four reward terms of the same
    episode (:func:`apaa_jax.analysis.terms.reward_terms`, ``{term: (S,) array}``).

    Each policy's episodes are one compiled program over the seeds (final metrics, every
    step's state and, with ``with_terms``, the terms), so the metrics, the trajectory drawn
    and the terms come from the same episode. ``advance(1)`` is called after each program
    (a progress bar): once, and once more for APAA's plain argmax."""
    import jax

    from apaa_jax.env.trajectory import trajectory_to_dict

    step = advance or (lambda n: None)
    train, rs = result.train, result.state

    def episodes(plain=False):
        out = _episodes_program(train, plain, with_terms)(rs.agent)
        step(1)
        return out

    def best_of(s0, sf, traj):
        best = int(np.argmax(np.asarray(sf.metrics.tcr)))
        pick = (lambda tree: jax.tree.map(lambda x: x[best], tree))  # noqa: E731
        return best, trajectory_to_dict(pick(s0), pick(traj), pick(sf))

    s0, sf, traj, terms = episodes()
    best, trajectory = best_of(s0, sf, traj)
    label = ("policy (amended argmax, eps = 0)" if result.config.algo == "apaa"
             else "greedy policy (eps = 0)")
    out = {"metrics": sf.metrics, "plain": None, "best_seed": best,
           "episodes": int(np.asarray(rs.episodes)[0]), "label": label,
           "trajectory": trajectory}
    if with_terms:
        out["terms"] = {t: np.asarray(v) for t, v in terms.items()}
    if hasattr(train.agent, "plain_greedy"):
        p0, pf, ptraj, pterms = episodes(plain=True)
        out["plain"] = pf.metrics
        if with_plain_trajectory:
            out["plain_best_seed"], out["plain_trajectory"] = best_of(p0, pf, ptraj)
        if with_terms:
            out["plain_terms"] = {t: np.asarray(v) for t, v in pterms.items()}
    return out


def eval_table(title: str, metrics, num_seeds: int) -> list[str]:
    """Lines of a per-seed table (TCR and :data:`REPORTED`) with the mean over seeds."""
    m = {k: np.asarray(getattr(metrics, k)) for k in METRIC_NAMES}
    lines = [title, f"{'seed':>6} " + " ".join(f"{c:>12}" for c in ("tcr", *REPORTED))]
    for s in range(num_seeds):
        lines.append(f"{s:>6} " + " ".join(f"{m[c][s]:>12.2f}" for c in ("tcr", *REPORTED)))
    lines.append(f"{'mean':>6} " + " ".join(f"{m[c].mean():>12.2f}" for c in ("tcr", *REPORTED)))
    return lines


def write_evaluation(result, ev: dict, run=None) -> dict:
    """``eval_best_trajectory.json``, ``eval_best.png`` and ``eval_summary.json`` of
    :func:`greedy_evaluation` ``ev``, into ``run`` (default: the run's directory); returns
    the summary written."""
    import jax

    from apaa_jax.env.trajectory import metrics_to_dict
    from apaa_jax.reports.plots import plot_trajectory
    from apaa_jax.reports.text import metrics_title

    run = Path(result.out_dir if run is None else run)
    config, params, data = result.config, result.env_params, ev["trajectory"]
    write_json(run / "eval_best_trajectory.json", data)
    scenario = result.meta.get("scenario")
    where = f" on '{scenario}'" if scenario else ""
    plot_trajectory(params, data, run / "eval_best.png",
                    title=f"{config.algo.upper()} {ev['label']}, best of "
                          f"{plural(config.num_seeds, 'seed')} (seed {ev['best_seed']}) after "
                          f"{ev['episodes']} episodes{where}:\n"
                          f"{metrics_title(data['metrics'], params.num_targets)}")

    def per_seed(metrics):
        return [metrics_to_dict(jax.tree.map(lambda x, s=s: x[s], metrics))
                for s in range(config.num_seeds)]

    out = {}
    if ev["plain"] is not None:
        out["plain_q_argmax"] = per_seed(ev["plain"])
    out["per_seed"] = per_seed(ev["metrics"])
    out["best_seed"] = ev["best_seed"]
    out["episodes"] = ev["episodes"]
    write_json(run / "eval_summary.json", out)
    return out


def generalist_statistics(result) -> dict:
    """``summary.json``'s ``heldout`` of a generalist run: per training size and held-out
    metric, the interval over seeds of the final chunk's greedy value
    (:func:`apaa_jax.analysis.intervals.summarize`, inside ``[0, 1]``)."""
    curve = result.metrics
    last = curve["iteration"] == curve["iteration"].max()
    out = {}
    for column in curve:
        if column.startswith("heldout_"):
            size, metric = column[len("heldout_"):].split("_", 1)
            stat = summarize(np.asarray(curve[column])[last], 0.0, 1.0)
            out.setdefault(size, {})[metric] = {
                **stat, "label": "per seed, greedy on the "
                f"{result.config.generalist.eval_scenarios} "
                                 f"held-out {size} scenarios after the last chunk"}
    return {"heldout": out}


def write_generalist_reports(result, say=print):
    """``learning_curve.png`` and ``summary.json`` (the run's summary and
    :func:`generalist_statistics`) of a generalist run; returns the result with the full
    summary."""
    out = Path(result.out_dir)
    summary = {**result.summary, **generalist_statistics(result)}
    write_json(out / "summary.json", summary)
    path = plot_generalist_run(out, curve=result.metrics)
    S = result.num_seeds
    say(f"trained {summary['iterations']} iterations x {plural(S, 'seed')}, "
        f"{summary['env_steps']:.3g} env steps per seed in {summary['wall_s']:.0f} s (compile "
        f"{summary['compile_s']:.0f} s)")
    for size, stats in summary["heldout"].items():
        task = stats["task_fraction"]
        say(f"held-out {size} task reward / max (greedy): {format_stat(task, 3)} "
            f"({describe(task['method'], S)})")
    say(f"wrote {out}/config.json, curve.csv, params.msgpack, summary.json and {path.name}; "
        f"use it with --policy run:{out}")
    return dataclasses.replace(result, summary=summary)


def plot_generalist_run(run: Path, path: Path | None = None, curve: dict | None = None) -> Path:
    """``learning_curve.png`` (or ``path``) of a generalist run (its held-out references are
    computed and stored in ``references.json`` if missing)."""
    import json

    from apaa_jax.env.scenario_io import params_from_dict
    from apaa_jax.reports.plots import plot_generalist_curve
    from apaa_jax.training import metrics_log
    from apaa_jax.training.config import TrainConfig
    from apaa_jax.training.generalist import make_generalist_train
    from apaa_jax.training.generalist_loop import heldout_batches, reference_metrics

    run = Path(run)
    stored = json.loads((run / "config.json").read_text())
    ref_path = run / "references.json"
    if not ref_path.exists():
        config = TrainConfig.from_dict(stored["config"])
        train = make_generalist_train(config, params_from_dict(stored["scenario"]))
        batches = heldout_batches(train, config.generalist.eval_scenarios)
        write_json(ref_path, reference_metrics(batches))
    references = json.loads(ref_path.read_text())
    algo = stored["config"].get("algo", "ppo")
    path = run / "learning_curve.png" if path is None else path
    if curve is None:
        curve = metrics_log.read_csv(run / "curve.csv")
    plot_generalist_curve(curve, references, path, learner=algo.upper())
    return path
