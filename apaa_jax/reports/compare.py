"""The ``compare`` report: Tables 9-10, convergence, the allocators and the optimality gap
beside the paper's values, computed from the runs in memory (:func:`compare_statistics`) and
written as ``report.md`` (:func:`render_report`)."""

from __future__ import annotations

import types

import numpy as np

from apaa_jax.analysis.convergence import definition
from apaa_jax.analysis.curves import episodes_to_fraction, final_level
from apaa_jax.analysis.intervals import format_mean_sd, format_stat, summarize
from apaa_jax.analysis.intervals import note as interval_note
from apaa_jax.analysis.ratios import format_share
from apaa_jax.analysis.windows import (
    evaluations_label,
    final_label,
    final_window,
    plural,
    smoothing_window,
)
from apaa_jax.reports.training import last_evals

ORDER = ("ddqn", "per", "ppo", "apaa")
"""Algorithms in the paper's order (Tables 9-10)."""
NAMES = {"ddqn": "DDQN", "per": "PER", "ppo": "PPO-Clip", "apaa": "APAA"}

PAPER_TABLE9_HOURS = {"ddqn": 2.75, "per": 3.77, "ppo": 0.74, "apaa": 0.5}
"""Table 9: convergence time in hours (MATLAB 2018b, i7-10700)."""

PAPER_TABLE10 = {
    "ddqn": {"task_reward": 105, "collisions": 3, "energy_used": 560, "time": 84},
    "per": {"task_reward": 110, "collisions": 2, "energy_used": 650, "time": 75},
    "ppo": {"task_reward": 82, "collisions": 4, "energy_used": 1350, "time": 111},
    "apaa": {"task_reward": 117, "collisions": 0, "energy_used": 337, "time": 12},
}
"""Table 10: performance after 5000 episodes."""

TABLE10_COLUMNS = (("task_reward", "task reward", True), ("collisions", "collisions", False),
                   ("energy_used", "energy [J]", False), ("time", "time [s]", False))
"""(metric, label, higher is better)."""


PAPER_EPISODES = 5000
"""Episodes per run behind the paper's Table 9 hours (Table 4)."""


def _Settings(settings: dict):
    """``settings`` with attribute access, as the report reads them."""
    return types.SimpleNamespace(**{**settings, "set": settings.get("set") or []})


def compare_statistics(results: dict, bounds: dict) -> dict:
    """Table 10, convergence and windows of ``{algo: RunResult}`` (in the paper's order)
    trained with the same settings; ``bounds`` is ``{metric: (low, high)}`` of the scenario.

    Returns ``{"table10", "convergence", "best_algo", "best_final_tcr", "eval_tcr",
    "windows", "greedy_eval", "curves"}``; ``curves[metric][algo]`` is ``(episodes, (S, T))``
    for the figures."""
    algos = list(results)
    n_episodes = len(results[algos[0]].curves("tcr")[0])
    last = final_window(n_episodes)
    window = smoothing_window(n_episodes)
    curves = {c: {a: results[a].curves(c) for a in algos}
              for c in ("tcr", "task_reward", "energy_used", "collisions")}
    ge = {a: last_evals(results[a].evaluations, bounds=bounds) for a in algos}
    table10 = {a: {col: ge[a]["metrics"][col] for col, _, _ in TABLE10_COLUMNS} for a in algos}
    ep_tcr = {a: curves["tcr"][a] for a in algos}
    finals = {a: final_level(c, last) for a, (_, c) in ep_tcr.items()}
    best_algo = max(algos, key=lambda a: finals[a].mean())
    best_final = float(finals[best_algo].mean())
    conv = {}
    span = (1.0, float(n_episodes))
    for a, (ep, c) in ep_tcr.items():
        reach = episodes_to_fraction(ep, c, 0.9, last=last, window=window, target=best_final)
        own = episodes_to_fraction(ep, c, 0.9, last=last, window=window)
        conv[a] = {"final_tcr": summarize(finals[a], *bounds["tcr"]),
                   "to_90pct_best": summarize(reach[np.isfinite(reach)], *span),
                   "reached": int(np.isfinite(reach).sum()),
                   "to_90pct_own": summarize(own[np.isfinite(own)], *span),
                   "reached_own": int(np.isfinite(own).sum()),
                   "auc": summarize(c.mean(axis=1), *bounds["tcr"])}
    windows = {"final_episodes": last, "smoothing_episodes": window, "episodes": n_episodes,
               "evaluations": {a: ge[a]["evaluations"] for a in algos},
               "evaluation_episodes": {a: ge[a]["episodes"] for a in algos},
               "convergence_definition": definition(0.9, window, last,
                                                     "the target level")}
    return {"table10": table10, "convergence": conv, "best_algo": best_algo,
            "best_final_tcr": best_final,
            "eval_tcr": {a: ge[a]["metrics"]["tcr"]["mean"] for a in algos},
            "windows": windows, "greedy_eval": ge, "curves": curves}


def plan_gaps(plan: dict, learners: dict, allocators: dict) -> dict:
    """``plan`` with ``gaps`` and ``share_notes`` of every learner (``{algo: (TCR, task
    reward)}``) and allocator (``{name: metrics}``) against the best plans found."""
    from apaa_jax.analysis.gaps import gap_cells

    cells = {a: gap_cells(tcr, task, plan) for a, (tcr, task) in learners.items()}
    cells.update({n: gap_cells(m["tcr"], m["task_reward"], plan) for n, m in allocators.items()})
    return {**plan, "gaps": {n: [c["share"] for c in v] for n, v in cells.items()},
            "share_notes": {n: [c["note"] for c in v] for n, v in cells.items()}}


def _rank(values: dict, higher: bool) -> list[str]:
    return sorted(values, key=lambda a: -values[a] if higher else values[a])


def render_report(settings: dict, r: dict) -> str:
    """``report.md`` of a comparison: ``settings`` as ``compare.json`` holds them, ``r`` the
    results of :func:`compare_statistics` and the allocators and plan."""
    args = _Settings(settings)
    algos, t9, t10, conv = r["algos"], r["table9"], r["table10"], r["convergence"]
    w = r["windows"]
    S = args.seeds
    extra = "".join(f" --set {x}" for x in (args.set or []))
    if list(args.algos) != list(ORDER):
        extra = " --algos " + " ".join(args.algos) + extra
    ev_counts = sorted(set(w["evaluations"].values()))
    ev_label = evaluations_label(ev_counts[0], w["evaluation_episodes"][algos[0]])
    lines = [
        f"# {' vs '.join(NAMES[a] for a in algos)} on the '{args.scenario}' scenario",
        "",
        f"{plural(S, 'seed')} x {args.episodes} episodes per algorithm, E = {args.envs} "
        f"episodes per iteration, base seed {args.seed}"
        + (f", overrides {args.set}" if args.set else "") + ".",
        "Every number below was produced by this run; the paper's values stand beside them.",
        "",
        "Regenerate with:",
        "",
        "```bash",
        f"python experiments/run.py compare --scenario {args.scenario} --seeds {S} "
        f"--episodes {args.episodes} --envs {args.envs} --seed {args.seed} "
        f"--plan-width {args.plan_width} --out DIR" + extra,
        "```",
        "",
        "## Table 10: greedy evaluation after training",
        "",
        f"Mean ± sd over {plural(S, 'seed')} of each seed's mean over {ev_label}.",
        "",
        "| algorithm | " + " | ".join(f"{lab} (ours)" + " | " + f"{lab} (paper)" for _, lab, _ in TABLE10_COLUMNS) + " |",
        "|---|" + "---:|---:|" * len(TABLE10_COLUMNS),
    ]
    for a in algos:
        cells = []
        for col, _, _ in TABLE10_COLUMNS:
            cells += [format_mean_sd(t10[a][col]), str(PAPER_TABLE10[a][col])]
        lines.append(f"| {a.upper()} | " + " | ".join(cells) + " |")
    equal = args.episodes == PAPER_EPISODES
    lines += ["", "## Table 9: wall time to train", "",
              "All seeds of an algorithm train in one process on this machine's CPU, in seed "
              "blocks (one compiled XLA program per block, blocks side by side on the cores); "
              "the paper trained one run at a time in MATLAB.", ""]
    if equal:
        lines += ["| algorithm | wall [s] | of which compile [s] | per seed [s] | paper [h] | "
                  "paper / ours per seed |", "|---|---:|---:|---:|---:|---:|"]
    else:
        lines += ["The paper's hours are for runs of its full length (Table 4), this run "
                  f"trained {args.episodes} episodes per seed: not the same work, so no speed "
                  "ratio is shown.", "",
                  "| algorithm | wall [s] | of which compile [s] | per seed [s] | paper [h] |",
                  "|---|---:|---:|---:|---:|"]
    for a in algos:
        wall, c = t9[a]["wall_s"], t9[a]["compile_s"]
        per_seed = wall / S
        row = f"| {a.upper()} | {wall:.1f} | {c:.1f} | {per_seed:.1f} | {PAPER_TABLE9_HOURS[a]} |"
        if equal:
            row += f" {PAPER_TABLE9_HOURS[a] * 3600 / per_seed:,.0f}x |"
        lines.append(row)
    conv_stats = [conv[a][k] for a in algos for k in ("final_tcr", "auc")]
    lines += ["", "## Convergence", "",
              f"Final TCR = per seed, the mean TCR of {final_label(w['final_episodes'])} of "
              f"{w['episodes']}. 'To 90 %' = {definition(0.9, w['smoothing_episodes'], w['final_episodes'], 'the target level')}. "
              f"The target is the best algorithm's final TCR ({r['best_algo'].upper()}, "
              f"{r['best_final_tcr']:.1f}) or the algorithm's own final TCR. AUC = mean TCR "
              "over all episodes. Episode counts are over the seeds that reach the level. "
              + interval_note(conv_stats), "",
              "| algorithm | final TCR | to 90 % of best (seeds reaching) | to 90 % of own final "
              "(seeds reaching) | AUC |",
              "|---|---:|---:|---:|---:|"]
    for a in algos:
        c = conv[a]
        lines.append(f"| {a.upper()} | {format_stat(c['final_tcr'])} | "
                     f"{format_stat(c['to_90pct_best'], 0, False)} ({c['reached']}/{S}) | "
                     f"{format_stat(c['to_90pct_own'], 0, False)} ({c['reached_own']}/{S}) | "
                     f"{format_stat(c['auc'])} |")
    lines += ["", "## Classical allocators and the best plan", "",
              "One episode of each allocator (deterministic) on the same scenario; learners as in "
              f"Table 10 (TCR likewise from {ev_label})."]
    plan = r.get("plan")
    if plan:
        lines += [f"Optimality gap: the share of the best plan's TCR ({plan['tcr']:.1f}) and task "
                  f"reward ({plan['task_reward']:.1f}) each method reaches; beam search of width "
                  f"{plan['width']}, one search per objective ({plan['search_s']:.0f} s), so these "
                  "are shares of the best plan found, not of a proven optimum. A share is shown "
                  "only where the plan's value is positive; '(above plan)' marks a method that "
                  "beat the plan found, '(below 0)' a negative value."]
    lines += ["", "| method | TCR | task reward | energy [J] | collisions | time [s] |"
              + (" share of plan TCR | share of plan task reward |" if plan else ""),
              "|---|---:|---:|---:|---:|---:|" + ("---:|---:|" if plan else "")]
    notes = []
    for name in [*algos, *r["allocators"]]:
        if name in algos:
            row = (f"| {name.upper()} | {r['eval_tcr'][name]:.1f} | " + " | ".join(
                f"{t10[name][c]['mean']:.1f}" for c in ("task_reward", "energy_used", "collisions", "time")) + " |")
        else:
            m = r["allocators"][name]
            row = (f"| {name} | {m['tcr']:.1f} | " + " | ".join(
                f"{m[c]:.1f}" for c in ("task_reward", "energy_used", "collisions", "time")) + " |")
        if plan:
            cells = [{"share": v, "note": n} for v, n in zip(plan["gaps"][name],
                                                             plan["share_notes"][name])]
            row += f" {format_share(cells[0])} | {format_share(cells[1])} |"
            notes += [f"{name}: {c['note']}" for c in cells if c["note"] and c["share"] is None]
        lines.append(row)
    if notes:
        lines += ["", "No share: " + "; ".join(sorted(set(notes))) + "."]
    lines += ["", "## Figures", "",
              "![Fig. 7](fig7_tcr.png)", "", "![Fig. 8](fig8_task_reward.png)", "",
              "![Fig. 9](fig9_energy_collisions.png)", "", "![Fig. 10](fig10_trajectories.png)", "",
              "## Where we agree with the paper and where we don't", ""]
    if not equal:
        lines += [f"These orderings come from {args.episodes} training episodes per seed, the "
                  "paper's from runs of its full length (Table 4), so they say little about "
                  "the paper's claims.", ""]
    lines += agreement(algos, t10, t9, conv)
    return "\n".join(lines) + "\n"


def agreement(algos, t10, t9, conv) -> list[str]:
    """Plain statements comparing our orderings with the paper's."""
    out = []
    for col, label, higher in TABLE10_COLUMNS:
        ours = _rank({a: t10[a][col]["mean"] for a in algos}, higher)
        paper = _rank({a: PAPER_TABLE10[a][col] for a in algos}, higher)
        verdict = "agrees" if ours[0] == paper[0] else "differs"
        out.append(f"- **{label}**: best here is {ours[0].upper()}, in the paper "
                   f"{paper[0].upper()} ({verdict}); our order {' > '.join(x.upper() for x in ours)} "
                   f"(best first), the paper's {' > '.join(x.upper() for x in paper)}.")
        for a in algos:
            m = t10[a][col]["mean"]
            p = PAPER_TABLE10[a][col]
            if p and abs(m - p) / abs(p) > 0.25:
                out.append(f"  - {a.upper()}: {m:.1f} here vs {p} in the paper "
                           f"({'higher' if m > p else 'lower'} by {abs(m - p) / abs(p):.0%}).")
    speed = _rank({a: conv[a]["to_90pct_best"]["mean"] if conv[a]["reached"]
                   else np.inf for a in algos}, higher=False)
    out.append(f"- **convergence**: fastest to 90 % of the best final TCR is {speed[0].upper()}; "
               f"the paper finds APAA fastest (Fig. 7) "
               f"({'agrees' if speed[0] == 'apaa' else 'differs'}).")
    fastest = _rank({a: t9[a]["wall_s"] for a in algos}, higher=False)
    paper_fastest = _rank({a: PAPER_TABLE9_HOURS[a] for a in algos}, higher=False)
    out.append(f"- **training time**: quickest here is {fastest[0].upper()}, in the paper "
               f"{paper_fastest[0].upper()} "
               f"({'agrees' if fastest[0] == paper_fastest[0] else 'differs'}). Wall times here "
               "include every seed at once and depend on episode lengths (a policy that finishes "
               "early plays fewer steps).")
    return out
