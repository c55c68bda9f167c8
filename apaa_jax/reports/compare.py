"""The ``compare`` report: Tables 9-10, convergence, the allocators and the optimality gap
beside the paper's values, computed from the runs in memory (:func:`compare_statistics`) and
written as ``report.md`` (:func:`render_report`)."""

from __future__ import annotations

import types

import numpy as np

from apaa_jax.analysis.convergence import definition, settle_definition
from apaa_jax.analysis.curves import (
    SETTLE_BAND,
    episodes_to_fraction,
    episodes_to_settle,
    final_level,
    wall_at,
)
from apaa_jax.analysis.intervals import format_mean_sd, format_stat, summarize
from apaa_jax.analysis.intervals import note as interval_note
from apaa_jax.analysis.ratios import format_share
from apaa_jax.analysis.terms import TERM_LABELS, TERMS, as_floats, gap_by_term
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
TABLES_EPISODE = 50
"""The paper shows its Tables 1-2 (TSM and APAM) after this many iterations."""


def _Settings(settings: dict):
    """``settings`` with attribute access, as the report reads them."""
    return types.SimpleNamespace(**{**settings, "set": settings.get("set") or []})


def compare_statistics(results: dict, bounds: dict) -> dict:
    """Table 10, convergence and windows of ``{algo: RunResult}`` (in the paper's order)
    trained with the same settings; ``bounds`` is ``{metric: (low, high)}`` of the scenario.

    Returns ``{"table10", "convergence", "table9", "best_algo", "best_final_tcr", "eval_tcr",
    "windows", "greedy_eval", "curves"}`` (``table9``: convergence time, the paper's Table 9); ``curves[metric][algo]`` is ``(episodes, (S, T))``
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
    table9 = {}
    for a, (ep, c) in ep_tcr.items():
        settle = episodes_to_settle(ep, c, SETTLE_BAND, last=last, window=window)
        s = results[a].summary
        line = s.get("timeline") or {}
        wall = (wall_at(settle, line["episode"], line["wall_s"]) if line.get("episode")
                else np.full_like(settle, np.nan))
        ok = np.isfinite(settle)
        table9[a] = {"wall_s": s["wall_s"], "compile_s": s["compile_s"],
                     "timeline": bool(line.get("episode")),
                     "settled": int(ok.sum()),
                     "settle_episode": summarize(settle[ok], *span),
                     "settle_wall_s": summarize(wall[ok & np.isfinite(wall)], 0.0, s["wall_s"]),
                     "per_seed_episode": [None if not np.isfinite(x) else int(x) for x in settle],
                     "per_seed_wall_s": [None if not np.isfinite(x) else float(x) for x in wall]}
    windows = {"final_episodes": last, "smoothing_episodes": window, "episodes": n_episodes,
               "evaluations": {a: ge[a]["evaluations"] for a in algos},
               "evaluation_episodes": {a: ge[a]["episodes"] for a in algos},
               "convergence_definition": definition(0.9, window, last,
                                                     "the target level"),
               "settle_band": SETTLE_BAND,
               "settle_definition": settle_definition(SETTLE_BAND, window, last)}
    return {"table10": table10, "convergence": conv, "table9": table9, "best_algo": best_algo,
            "best_final_tcr": best_final,
            "eval_tcr": {a: ge[a]["metrics"]["tcr"]["mean"] for a in algos},
            "windows": windows, "greedy_eval": ge, "curves": curves}


AMENDMENT_METRICS = ("tcr", "task_reward", "energy_used", "collisions", "time")
"""Metrics of the amended-vs-plain table."""


def amendment_statistics(ev: dict, bounds: dict) -> dict:
    """APAA's policy with and without the amendment at test time, from one greedy
    evaluation of every seed's final state (``ev`` from
    :func:`~apaa_jax.reports.training.greedy_evaluation`): per metric, the summaries over
    seeds of each and of the per-seed difference amended - plain."""
    out = {"amended": {}, "plain": {}, "difference": {}, "episode": ev["episodes"]}
    for m in AMENDMENT_METRICS:
        a = np.asarray(getattr(ev["metrics"], m), float)
        p = np.asarray(getattr(ev["plain"], m), float)
        lo, hi = bounds.get(m, (-np.inf, np.inf))
        out["amended"][m] = summarize(a, lo, hi)
        out["plain"][m] = summarize(p, lo, hi)
        out["difference"][m] = summarize(a - p, lo - hi, hi - lo)
    return out


def _term_bounds(t: str, bounds: dict) -> tuple[float, float]:
    """The completion term is the task reward; the other three are penalties (<= 0)."""
    return bounds["task_reward"] if t == "r_c" else (-np.inf, 0.0)


def term_statistics(evals: dict, allocators: dict, plan: dict | None, bounds: dict) -> dict:
    """Where each method's TCR comes from (:mod:`apaa_jax.analysis.terms`).

    ``evals``: ``{algo: greedy_evaluation(..., with_terms=True)}``; ``allocators``: ``{name:
    terms of its one episode}``; ``plan``: ``{objective: terms of the plan}`` or None.
    Returns ``learners`` (``{row: {term or "tcr": summary over seeds}}``, APAA's plain
    argmax as row ``apaa_plain``), ``allocators`` and ``plans`` (``{name: {term or "tcr":
    float}}``), and, with a plan and APAA, ``gap``: per term the summary over seeds of the
    best TCR plan's total minus amended APAA's (``total`` is the TCR gap)."""
    def floats(terms):
        row = as_floats(terms)
        return {**row, "tcr": sum(row.values())}

    def summaries(terms):
        row = {t: summarize(np.asarray(terms[t], float), *_term_bounds(t, bounds)) for t in TERMS}
        row["tcr"] = summarize(sum(np.asarray(terms[t], float) for t in TERMS), *bounds["tcr"])
        return row

    learners = {}
    for a, ev in evals.items():
        learners[a] = summaries(ev["terms"])
        if ev.get("plain_terms") is not None:
            learners[f"{a}_plain"] = summaries(ev["plain_terms"])
    out = {"learners": learners, "allocators": {n: floats(t) for n, t in allocators.items()},
           "plans": {o: floats(t) for o, t in (plan or {}).items()}, "gap": None}
    if plan and "apaa" in evals:
        gap = gap_by_term(evals["apaa"]["terms"], plan["tcr"])
        out["gap"] = {k: summarize(v) for k, v in gap.items()}
    return out


def plan_gaps(plan: dict, learners: dict, allocators: dict) -> dict:
    """``plan`` with ``gaps`` and ``share_notes`` of every learner (``{algo: (TCR, task
    reward)}``) and allocator (``{name: metrics}``) against the best plans found."""
    from apaa_jax.planning.gaps import gap_cells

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
    apaa = r.get("apaa")
    if apaa:
        cells = []
        for col, _, _ in TABLE10_COLUMNS:
            cells += [format_mean_sd(apaa["plain"][col]), "-"]
        lines.append("| APAA plain argmax | " + " | ".join(cells) + " |")
        lines += ["", f"APAA is evaluated as it acts, with the amendment (Eq. 33). The plain "
                  "argmax row plays the same networks without it, once per seed at the final "
                  f"state (episode {apaa['episode']}), so its window differs from the rows above; "
                  "the next table compares the two on equal terms."]
    lines += _table9(args, algos, t9, w)
    if apaa:
        lines += _amendment_section(apaa, S)
    equal = args.episodes == PAPER_EPISODES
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
    if r.get("terms"):
        lines += _terms_section(r["terms"], algos, plan, apaa, S)
    if apaa and apaa.get("tables"):
        lines += _tables_section(apaa["tables"], S)
    lines += ["", "## Figures", "",
              "![Fig. 7](fig7_tcr.png)", "",
              *(["Against training wall time (Sec. 7 compares the methods at equal time; "
                 "every seed of an algorithm trained at once, so the clock is the whole "
                 "run's):", "", "![Fig. 7 against wall time](fig7_tcr_wall.png)", ""]
                if all(t9[a].get("timeline", True) for a in algos) else []),
              "![Fig. 8](fig8_task_reward.png)", "",
              "![Fig. 9](fig9_energy_collisions.png)", "", "![Fig. 10](fig10_trajectories.png)", "",
              "## Where we agree with the paper and where we don't", ""]
    if not equal:
        lines += [f"These orderings come from {args.episodes} training episodes per seed, the "
                  "paper's from runs of its full length (Table 4), so they say little about "
                  "the paper's claims.", ""]
    lines += agreement(algos, t10, t9, conv)
    return "\n".join(lines) + "\n"


def _table9(args, algos, t9, w) -> list[str]:
    """Table 9 as the paper titles it: convergence time, with the criterion beside it."""
    S = args.seeds
    lines = ["", "## Table 9: convergence time", "",
             f"Converged at = per seed, the {w['settle_definition']}. Wall time to it = the "
             "run's wall clock (compile included) when that episode finished, read off the "
             "time recorded after every compiled chunk (linear within a chunk). All "
             f"{plural(S, 'seed')} of an algorithm train together in one process on this "
             "machine's CPU (in seed blocks, side by side on the cores), so it is the time of "
             f"the whole {plural(S, 'seed')} run, not of one. The paper trained one run at a "
             "time in MATLAB on an i7-10700, so its hours and our seconds measure different "
             "work and no speed ratio is shown. Mean [interval] over the seeds that "
             "converged.", "",
             "| algorithm | converged at episode (seeds) | wall time to it [s] | total wall [s] "
             "| of which compile [s] | paper convergence time [h] |",
             "|---|---:|---:|---:|---:|---:|"]
    for a in algos:
        t = t9[a]
        wall = (format_stat(t["settle_wall_s"], 0) if t.get("timeline", True)
                else "not recorded")
        lines.append(f"| {a.upper()} | {format_stat(t['settle_episode'], 0)} "
                     f"({t['settled']}/{S}) | {wall} | "
                     f"{t['wall_s']:.1f} | {t['compile_s']:.1f} | {PAPER_TABLE9_HOURS[a]} |")
    if not all(t9[a].get("timeline", True) for a in algos):
        lines += ["", "'not recorded': the run was trained before runs recorded their wall "
                  "time after every chunk (`timing.json`'s timeline), so only its episodes "
                  "and its total time are known."]
    if args.episodes != PAPER_EPISODES:
        lines += ["", f"This run trained {args.episodes} episodes per seed, the paper runs of "
                  "its full length (Table 4): the convergence episodes are of curves of other "
                  "lengths."]
    return lines


def _terms_section(terms: dict, algos, plan, apaa, S: int) -> list[str]:
    """Each method's TCR split into its reward terms, and what APAA's gap to the plan is."""
    head = " | ".join(["TCR", *(TERM_LABELS[t] for t in TERMS)])
    episode = f" (episode {apaa['episode']})" if apaa else ""
    lines = ["", "## Where the TCR goes: its four reward terms", "",
             "Team totals over the episode of each reward term (Eqs. 14-17); they add up to "
             "the TCR (Eq. 18). The completion term is the task reward. Learners: one greedy "
             f"episode of every seed's final state{episode}, mean [interval] over "
             f"{plural(S, 'seed')} (a single episode, so not Table 10's window); plans and "
             "allocators: their one deterministic episode. "
             + interval_note([v for row in terms["learners"].values() for v in row.values()]),
             "", f"| method | {head} |", "|---|" + "---:|" * (len(TERMS) + 1)]
    names = {a: ("APAA amended" if a == "apaa" else a.upper()) for a in algos}
    names.update({f"{a}_plain": f"{a.upper()} plain argmax" for a in algos})
    for o, row in terms["plans"].items():
        label = "TCR" if o == "tcr" else "task reward"
        lines.append(f"| best {label} plan (beam width {plan['width']}) | "
                     + " | ".join(f"{row[k]:.1f}" for k in ("tcr", *TERMS)) + " |")
    for name, row in terms["learners"].items():
        lines.append(f"| {names[name]} | "
                     + " | ".join(format_stat(row[k]) for k in ("tcr", *TERMS)) + " |")
    for name, row in terms["allocators"].items():
        lines.append(f"| {name} | " + " | ".join(f"{row[k]:.1f}" for k in ("tcr", *TERMS)) + " |")
    gap = terms.get("gap")
    if gap:
        plan_row, apaa_row = terms["plans"]["tcr"], terms["learners"]["apaa"]
        lines += ["", "APAA's gap to the best TCR plan: per seed, the plan's total of each term "
                  "minus amended APAA's, mean [interval] over seeds. A positive gap is a term "
                  "where the plan does better; a negative one, where APAA does.", "",
                  "| term | best TCR plan | APAA amended | plan - APAA |", "|---|---:|---:|---:|"]
        for k in ("tcr", *TERMS):
            label = "TCR (all terms)" if k == "tcr" else TERM_LABELS[k]
            lines.append(f"| {label} | {plan_row[k]:.1f} | {format_stat(apaa_row[k])} | "
                         f"{format_stat(gap['total' if k == 'tcr' else k])} |")
        worst = max(TERMS, key=lambda t: gap[t]["mean"])
        better = [TERM_LABELS[t] for t in TERMS if gap[t]["mean"] < 0]
        lines += ["", f"The plan gains most on the {TERM_LABELS[worst]} term "
                  f"({gap[worst]['mean']:.1f}, against a TCR gap of {gap['total']['mean']:.1f})"
                  + (f"; APAA does better on {', '.join(better)}." if better else ".")]
    return lines


def _amendment_section(apaa: dict, S: int) -> list[str]:
    """Amended against plain argmax, the same networks, at the final state."""
    lines = ["", "## APAA with and without the amendment at test time", "",
             f"One greedy episode of every seed's final state (episode {apaa['episode']}) with "
             "the amended action choice (Eq. 33) and with the plain Q argmax of the same "
             f"networks. Mean [interval] over {plural(S, 'seed')}; the difference is per "
             "seed, amended - plain. "
             + interval_note([apaa["amended"][m] for m in AMENDMENT_METRICS]), "",
             "| metric | amended | plain argmax | amended - plain |", "|---|---:|---:|---:|"]
    names = {"tcr": "TCR", "task_reward": "task reward", "energy_used": "energy [J]",
             "collisions": "collisions", "time": "time [s]"}
    for m in AMENDMENT_METRICS:
        lines.append(f"| {names[m]} | {format_stat(apaa['amended'][m])} | "
                     f"{format_stat(apaa['plain'][m])} | {format_stat(apaa['difference'][m])} |")
    return lines


def _tables_section(t: dict, S: int) -> list[str]:
    """Tables 1-2 after the paper's episode and at the end (seed 0 shown, every seed linked)."""
    ep = t["episode"]
    early, final = t["seeds"]["early"], t["seeds"]["final"]
    lines = ["", f"## Tables 1 and 2: APAA's TSM and APAM after episode {ep} and at the end", "",
             f"The paper shows them after {ep} iterations. The state after episode {ep} is "
             "recomputed with the run's own program from the same keys"
             + (" (its recomputed episodes' metrics equal the run's logged ones)."
                if t["matches_run"] else
                " - WARNING: its recomputed episodes' metrics differ from the run's logged "
                "ones, so this is not the run's own state."),
             "Different sequences among the filled rows, per seed: "
             f"after episode {ep}: {', '.join(map(str, early['distinct']))} "
             f"(of {', '.join(map(str, early['filled']))} filled); at the end: "
             f"{', '.join(map(str, final['distinct']))} (of "
             f"{', '.join(map(str, final['filled']))}).", "",
             f"Every seed: [tsm_ep{ep}.md](tsm_ep{ep}.md), [apam_ep{ep}.md](apam_ep{ep}.md), "
             "[tsm_final.md](tsm_final.md), [apam_final.md](apam_final.md) (CSV beside them).",
             "", f"### Seed 0 after episode {ep}: the 10 rows of highest V_R", "",
             *t["seed0_early"], "", "### Seed 0 at the end: the 10 rows of highest V_R", "",
             *t["seed0_final"]]
    return lines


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
    paper_fastest = _rank({a: PAPER_TABLE9_HOURS[a] for a in algos}, higher=False)
    timed = all(t9[a].get("timeline", True) for a in algos)
    key, unit = ("settle_wall_s", "wall time") if timed else ("settle_episode", "episodes")
    settle = {a: t9[a][key]["mean"] for a in algos
              if t9[a].get("settled") and np.isfinite(t9[a][key]["mean"])}
    if settle:
        fastest = _rank(settle, higher=False)
        out.append(f"- **convergence time (Table 9, by {unit})**: quickest to converge here is "
                   f"{fastest[0].upper()}, in the paper {paper_fastest[0].upper()} "
                   f"({'agrees' if fastest[0] == paper_fastest[0] else 'differs'}); our order "
                   f"{' < '.join(x.upper() for x in fastest)}, the paper's "
                   f"{' < '.join(x.upper() for x in paper_fastest)}. Wall times here include "
                   "every seed at once and depend on episode lengths (a policy that finishes "
                   "early plays fewer steps).")
    else:
        out.append("- **convergence time (Table 9)**: no algorithm's curve settled in this run.")
    return out
