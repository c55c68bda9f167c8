"""The ``study`` report: one config field swept over several values, each value trained with
the same seeds, summarised per value (:func:`study_statistics`) and written as ``report.md``
(:func:`render_report`).

Per value and seed it reads four numbers off the run, each the one every other report uses:

- final TCR: :func:`~apaa_jax.analysis.curves.final_level` of the TCR training curve;
- final task reward: the same of the task-reward training curve;
- greedy-evaluation task reward: the mean of the seed's last greedy evaluations, as Table 10
  (:func:`~apaa_jax.reports.training.last_evals`);
- convergence episode: :func:`~apaa_jax.analysis.curves.episodes_to_settle` of the TCR curve
  (NaN, "never", where it has not settled).

Every window comes from the run's length (:mod:`apaa_jax.analysis.windows`) and every
interval stays inside what an episode can produce (:mod:`apaa_jax.analysis.intervals`).
"""

from __future__ import annotations

import shlex
import types

import numpy as np

from apaa_jax.analysis.convergence import settle_definition
from apaa_jax.analysis.curves import SETTLE_BAND, episodes_to_settle, final_level
from apaa_jax.analysis.intervals import format_stat, summarize
from apaa_jax.analysis.intervals import note as interval_note
from apaa_jax.analysis.windows import (
    evaluations_label,
    final_label,
    final_window,
    plural,
    smoothing_label,
    smoothing_window,
)
from apaa_jax.reports.training import last_evals, per_seed_last

QUANTITIES = (("final_tcr", "final TCR"), ("final_task_reward", "final task reward"),
              ("eval_tcr", "greedy-eval TCR"), ("eval_task_reward", "greedy-eval task reward"),
              ("eval_collisions", "greedy-eval collisions"),
              ("convergence", "convergence episode"))
"""Per-value quantities of ``study.json``, in the report's column order: (key, label)."""

TCR_DIGITS = 1
"""Decimals of rewards in the report."""
EPISODE_DIGITS = 0
"""Decimals of episode numbers in the report."""


def _per_seed(x) -> list:
    """JSON-ready per-seed values: NaN (never reached) becomes None."""
    return [float(v) if np.isfinite(v) else None for v in np.asarray(x, float)]


def study_statistics(values, results: dict, bounds: dict, references: dict | None = None) -> dict:
    """Per-value statistics of a study.

    ``values``: the value labels in sweep order; ``results``: ``{label: run}``, each run
    anything with ``curves(column) -> (episodes, (S, T))`` and ``evaluations`` (the columns
    of ``eval.csv``), e.g. a :class:`~apaa_jax.training.result.RunResult`, every run of the
    same length; ``bounds``: ``{metric: (low, high)}`` of the scenario
    (:func:`~apaa_jax.reports.training.metric_bounds`); ``references``: ``{name: {"tcr",
    "task_reward"}}`` of reference policies, passed through.

    Returns ``{"values", "per_value": {label: {quantity: {"per_seed": [...], **summary}}},
    "best_value", "windows", "definitions", "references"}``; ``convergence`` also holds
    ``converged`` (seeds that settled) and ``seeds``.
    """
    values = list(values)
    n_episodes = len(results[values[0]].curves("tcr")[0])
    last = final_window(n_episodes)
    window = smoothing_window(n_episodes)
    per_value = {}
    eval_info = None
    for v in values:
        run = results[v]
        episodes, tcr = run.curves("tcr")
        if len(episodes) != n_episodes:
            raise ValueError(f"value {v!r} ran {len(episodes)} episodes, the first value "
                             f"{n_episodes}: a study compares runs of one length")
        _, task = run.curves("task_reward")
        ev = last_evals(run.evaluations, bounds=bounds)
        eval_info = eval_info or ev
        settle = episodes_to_settle(episodes, tcr, band=SETTLE_BAND, last=last, window=window)
        converged = np.isfinite(settle)
        finals = {"final_tcr": (final_level(tcr, last), bounds["tcr"]),
                  "final_task_reward": (final_level(task, last), bounds["task_reward"]),
                  "eval_tcr": (per_seed_last(run.evaluations, "tcr"), bounds["tcr"]),
                  "eval_task_reward": (per_seed_last(run.evaluations, "task_reward"),
                                       bounds["task_reward"]),
                  "eval_collisions": (per_seed_last(run.evaluations, "collisions"),
                                      bounds["collisions"])}
        row = {k: {"per_seed": _per_seed(x), **summarize(x, *b)} for k, (x, b) in finals.items()}
        # Only the seeds that settled have an episode; the count beside it says how many.
        row["convergence"] = {"per_seed": _per_seed(settle),
                              **summarize(settle[converged], float(episodes[0]),
                                          float(episodes[-1])),
                              "converged": int(converged.sum()), "seeds": int(tcr.shape[0])}
        per_value[v] = row
    best = max(values, key=lambda v: per_value[v]["final_tcr"]["mean"])
    windows = {"episodes": n_episodes, "final_episodes": last, "smoothing_episodes": window,
               "evaluations": eval_info["evaluations"],
               "evaluation_episodes": eval_info["episodes"], "settle_band": SETTLE_BAND}
    definitions = {
        "final_tcr": f"per seed, the mean TCR of {final_label(last)} of training",
        "final_task_reward": f"per seed, the mean task reward of {final_label(last)} of training",
        "eval_task_reward": "per seed, the mean task reward of "
                            + evaluations_label(eval_info["evaluations"], eval_info["episodes"])
                            + " (eps = 0)",
        "eval_tcr": "the same of TCR",
        "eval_collisions": "the same of collisions",
        "convergence": settle_definition(SETTLE_BAND, window, last),
    }
    return {"values": values, "per_value": per_value, "best_value": best, "windows": windows,
            "definitions": definitions, "references": dict(references or {})}


def regenerate_command(settings: dict) -> str:
    """The ``run.py study`` command line that writes this study again (``--out DIR``)."""
    s = types.SimpleNamespace(**settings)
    extra = "".join(f" --set {shlex.quote(x)}" for x in (s.set or []))
    if s.scenario == "random":  # the size of the one random scenario
        extra = f" --auvs {s.auvs} --targets {s.targets}" + extra
    return (f"python experiments/run.py study --algo {s.algo} --param {s.param} --values "
            + " ".join(shlex.quote(v) for v in s.values)
            + f" --scenario {shlex.quote(s.scenario)} --seed {s.seed} --seeds {s.seeds} "
            f"--episodes {s.episodes} --envs {s.envs} --out DIR" + extra)


def _cell(stat: dict, digits: int = TCR_DIGITS) -> str:
    return format_stat(stat, digits)


def render_report(settings: dict, stats: dict) -> str:
    """``report.md`` of a study: ``settings`` as the command records them (``param``,
    ``values``, ``algo``, ``scenario``, ``seed``, ``seeds``, ``episodes``, ``envs``,
    ``set``), ``stats`` from :func:`study_statistics`."""
    s = types.SimpleNamespace(**{**settings, "set": settings.get("set") or []})
    w, d, pv = stats["windows"], stats["definitions"], stats["per_value"]
    S = s.seeds
    every = [pv[v][k] for v in stats["values"] for k, _ in QUANTITIES]
    lines = [
        f"# Study of `{s.param}`: {s.algo.upper()} on the '{s.scenario}' scenario",
        "",
        f"{len(stats['values'])} values of `{s.param}`, each trained with the same "
        f"{plural(S, 'seed')} (base seed {s.seed}) x {s.episodes} episodes, E = {s.envs} "
        "episodes per iteration"
        + (f", overrides {list(s.set)} for every value" if s.set else "") + ". "
        "Every number below was produced by this study.",
        "",
        "Regenerate with:",
        "",
        "```bash",
        regenerate_command(settings),
        "```",
        "",
        "## Results",
        "",
        "Definitions (windows from the run's length, "
        f"{w['episodes']} episodes per seed; curves read with the "
        f"{smoothing_label(w['smoothing_episodes'])}):",
        "",
        f"- **final TCR**: {d['final_tcr']}.",
        f"- **final task reward**: {d['final_task_reward']}.",
        f"- **greedy-eval task reward**: {d['eval_task_reward']}; **greedy-eval TCR** and "
        "**collisions**: the same of TCR and collisions.",
        f"- **convergence episode**: {d['convergence']}. The episode is averaged over the "
        f"seeds that converged; (k/{S}) says how many did.",
        "",
        "Each cell: mean over seeds [interval]. " + interval_note(every),
        "",
        f"| {s.param} | final TCR | final task reward | greedy-eval TCR | greedy-eval task "
        f"reward | greedy-eval collisions | convergence episode (seeds converged/{S}) |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for v in stats["values"]:
        r = pv[v]
        best = " (best final TCR)" if v == stats["best_value"] and len(pv) > 1 else ""
        conv = r["convergence"]
        lines.append(f"| {v}{best} | {_cell(r['final_tcr'])} | {_cell(r['final_task_reward'])} | "
                     f"{_cell(r['eval_tcr'])} | {_cell(r['eval_task_reward'])} | "
                     f"{_cell(r['eval_collisions'], 2)} | "
                     f"{format_stat(conv, EPISODE_DIGITS, False)} "
                     f"({conv['converged']}/{conv['seeds']}) |")
    refs = stats.get("references") or {}
    for name, m in refs.items():
        tcr, task = f"{m['tcr']:.{TCR_DIGITS}f}", f"{m['task_reward']:.{TCR_DIGITS}f}"
        coll = f"{m['collisions']:.2f}" if "collisions" in m else "—"
        lines.append(f"| reference: {name} | {tcr} | {task} | {tcr} | {task} | {coll} | — |")
    if refs:
        how = "; ".join(m["how"] for m in refs.values() if m.get("how"))
        lines += ["", "Reference rows are policies that do not learn, played on the same "
                  "scenario: their TCR and task reward of an episode stand in every reward "
                  "column." + (f" {how}." if how else "")]
    lines += ["", "## Figure", "", "![study](study.png)", "",
              f"`study.png`: final TCR, greedy-eval task reward and convergence episode "
              f"against `{s.param}`, with the intervals above as error bars and the reference "
              "policies as horizontal lines.", ""]
    return "\n".join(lines)
