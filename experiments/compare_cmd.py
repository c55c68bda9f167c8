"""``compare``: DDQN, PER, PPO-Clip and APAA on one scenario, and the paper's Figs. 7-10 and
Tables 9-10 with seeds and confidence intervals."""

from __future__ import annotations

import json
import shutil
import types
from pathlib import Path

import jax
import numpy as np

from apaa_jax.env.trajectory import metrics_to_dict
from apaa_jax.policies import ALLOCATORS
from apaa_jax.training import metrics_log
from apaa_jax.training.checkpoint import Checkpointer
from apaa_jax.training.config import ALGOS, TrainConfig
from apaa_jax.training.rollout import rollout
from apaa_jax.training.runs import policy_from_spec
from experiments.analysis import ci95, episodes_to_fraction, final_level, seed_curves
from experiments.common import UsageError, scenario_from_args, write_json
from experiments.plan_cmd import gap_cells, yardstick
from experiments.plots import plot_comparison
from experiments.train_cmd import last_evals, run_eval, train_and_report

ORDER = ("ddqn", "per", "ppo", "apaa")
"""Algorithms in the paper's order (Tables 9-10)."""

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


def _settings(args) -> dict:
    return {"scenario": args.scenario, "seed": args.seed, "episodes": args.episodes,
            "envs": args.envs, "seeds": args.seeds, "algos": list(args.algos), "set": args.set or [],
            "plan_width": args.plan_width}


def _prepare(out: Path, settings: dict, overwrite: bool) -> None:
    record = out / "compare.json"
    if record.exists():
        old = json.loads(record.read_text())
        if old != settings and not overwrite:
            diff = sorted(k for k in settings if old.get(k) != settings[k])
            raise UsageError(
                f"'{out}' holds a comparison with other settings ({', '.join(diff)}); pass "
                "--overwrite to replace it, or the same settings to resume it"
            )
        if old != settings:
            shutil.rmtree(out)
    elif out.exists() and any(out.iterdir()) and not overwrite:
        raise UsageError(f"'{out}' already holds results; pass --overwrite to replace them")
    elif out.exists() and overwrite:
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    record.write_text(json.dumps(settings, indent=1))


def _train_one(algo: str, args, params, out: Path) -> dict:
    config = TrainConfig(algo=algo, episodes=args.episodes, num_envs=args.envs,
                         num_seeds=args.seeds, seed=args.seed).with_overrides(args.set or [])
    run = out / algo
    resume = (run / "config.json").exists()
    if resume:
        ck = Checkpointer(run / "checkpoints", keep=config.keep_checkpoints)
        done = ck.latest_step()
        ck.close()
        if done is None:  # interrupted before the first checkpoint: start it again
            shutil.rmtree(run)
            resume = False
    return train_and_report(config, params, run, args.scenario, resume=resume,
                            progress=not args.no_progress, quiet=True)


def _mean_ci(x: np.ndarray) -> tuple[float, float]:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return float("nan"), float("nan")
    return float(x.mean()), float(ci95(x[:, None])[0]) if x.size > 1 else 0.0


def _fmt(m: float, h: float, digits: int = 1) -> str:
    if not np.isfinite(m):
        return "never"
    return f"{m:.{digits}f} ± {h:.{digits}f}"


def run_compare(args) -> dict:
    algos = [a for a in ORDER if a in args.algos]
    unknown = sorted(set(args.algos) - set(ORDER))
    if unknown or not algos:
        raise UsageError(f"--algos must name some of {list(ORDER)}, got {args.algos}")
    missing = [a for a in algos if a not in ALGOS]
    if missing:
        raise UsageError(f"algorithms {missing} are not available in this build (have {list(ALGOS)})")
    params = scenario_from_args(args)
    out = Path(args.out)
    _prepare(out, _settings(args), args.overwrite)

    summaries, metrics, evals = {}, {}, {}
    for algo in algos:
        print(f"[{algo}] training {args.seeds} seed(s) x {args.episodes} episodes ...", flush=True)
        summaries[algo] = _train_one(algo, args, params, out)
        metrics[algo] = metrics_log.read_csv(out / algo / "metrics.csv")
        evals[algo] = metrics_log.read_csv(out / algo / "eval.csv")
        print(f"[{algo}] done in {summaries[algo]['wall_s']:.1f} s "
              f"(compile {summaries[algo]['compile_s']:.1f} s)", flush=True)

    # Figs. 7-9.
    curves = {c: {a: seed_curves(metrics[a], c) for a in algos}
              for c in ("tcr", "task_reward", "energy_used", "collisions")}
    plot_comparison([("team cumulative reward", curves["tcr"])], out / "fig7_tcr.png",
                    title="Fig. 7: team cumulative reward (mean, 95% CI over seeds)")
    plot_comparison([("task reward", curves["task_reward"])], out / "fig8_task_reward.png",
                    title="Fig. 8: task reward (mean, 95% CI over seeds)")
    plot_comparison([("(a) energy used [J]", curves["energy_used"]),
                     ("(b) collisions", curves["collisions"])], out / "fig9_energy_collisions.png",
                    title="Fig. 9: energy and collisions (mean, 95% CI over seeds)")
    # Fig. 10: APAA's (or the last algorithm's) trajectories after training.
    traj_algo = "apaa" if "apaa" in algos else algos[-1]
    run_eval(types.SimpleNamespace(run=str(out / traj_algo)))
    shutil.copy(out / traj_algo / "eval_best.png", out / "fig10_trajectories.png")

    # Table 10 (greedy evaluation, mean of the last 4 per seed) and convergence.
    last4 = {a: last_evals(evals[a]) for a in algos}
    table10 = {a: {col: last4[a][col] for col, _, _ in TABLE10_COLUMNS} for a in algos}
    ep_tcr = {a: curves["tcr"][a] for a in algos}
    last = min(500, max(1, len(ep_tcr[algos[0]][0]) // 2))
    finals = {a: final_level(c, last) for a, (_, c) in ep_tcr.items()}
    best_algo = max(algos, key=lambda a: finals[a].mean())
    best_final = float(finals[best_algo].mean())
    conv = {}
    for a, (ep, c) in ep_tcr.items():
        reach = episodes_to_fraction(ep, c, 0.9, last=last, window=min(50, last), target=best_final)
        own = episodes_to_fraction(ep, c, 0.9, last=last, window=min(50, last))
        conv[a] = {"final_tcr": _mean_ci(finals[a]), "to_90pct_best": _mean_ci(reach),
                   "reached": int(np.isfinite(reach).sum()), "to_90pct_own": _mean_ci(own),
                   "auc": _mean_ci(c.mean(axis=1))}
    # The classical allocators and the best plan found on the same scenario.
    allocators = {}
    for name in (*ALLOCATORS, *(getattr(args, "policy", None) or [])):
        final = jax.jit(lambda k, p, pol=policy_from_spec(name): rollout(k, p, pol)[1])(
            jax.random.PRNGKey(0), params)
        allocators[name] = metrics_to_dict(final.metrics)
    eval_tcr = {a: last4[a]["tcr"][0] for a in algos}
    plan = None
    if args.plan_width:
        print(f"[plan] beam search, width {args.plan_width}, both objectives ...", flush=True)
        plan = yardstick(params, args.plan_width)
        gaps = {a: gap_cells(eval_tcr[a], table10[a]["task_reward"][0], plan) for a in algos}
        gaps.update({n: gap_cells(m["tcr"], m["task_reward"], plan) for n, m in allocators.items()})
        plan["gaps"] = gaps
    result = {"algos": algos, "table9": {a: {"wall_s": summaries[a]["wall_s"],
                                             "compile_s": summaries[a]["compile_s"]} for a in algos},
              "table10": table10, "convergence": conv, "best_algo": best_algo,
              "best_final_tcr": best_final, "eval_tcr": eval_tcr, "allocators": allocators,
              "plan": plan}
    write_json(out / "compare_results.json", result)
    (out / "report.md").write_text(render_report(args, result))
    print(f"wrote {out}/report.md, fig7_tcr.png, fig8_task_reward.png, fig9_energy_collisions.png, "
          f"fig10_trajectories.png, compare_results.json")
    return result


def _rank(values: dict, higher: bool) -> list[str]:
    return sorted(values, key=lambda a: -values[a] if higher else values[a])


def render_report(args, r: dict) -> str:
    algos, t9, t10, conv = r["algos"], r["table9"], r["table10"], r["convergence"]
    S = args.seeds
    lines = [
        f"# DDQN vs PER vs PPO-Clip vs APAA on the '{args.scenario}' scenario",
        "",
        f"{S} seeds x {args.episodes} episodes per algorithm, E = {args.envs} episodes per "
        f"iteration, base seed {args.seed}" + (f", overrides {args.set}" if args.set else "") + ".",
        "Every number below was produced by this run; the paper's values stand beside them.",
        "",
        "Regenerate with:",
        "",
        "```bash",
        f"python experiments/run.py compare --scenario {args.scenario} --seeds {S} "
        f"--episodes {args.episodes} --envs {args.envs} --seed {args.seed} --out DIR"
        + "".join(f" --set {x}" for x in (args.set or [])),
        "```",
        "",
        "## Table 10: greedy evaluation after training",
        "",
        "Mean ± sd over seeds of each seed's mean over its last 4 greedy evaluations (SPEC 7).",
        "",
        "| algorithm | " + " | ".join(f"{lab} (ours)" + " | " + f"{lab} (paper)" for _, lab, _ in TABLE10_COLUMNS) + " |",
        "|---|" + "---:|---:|" * len(TABLE10_COLUMNS),
    ]
    for a in algos:
        cells = []
        for col, _, _ in TABLE10_COLUMNS:
            m, sd = t10[a][col]
            cells += [f"{m:.1f} ± {sd:.1f}", str(PAPER_TABLE10[a][col])]
        lines.append(f"| {a.upper()} | " + " | ".join(cells) + " |")
    lines += ["", "## Table 9: wall time to train", "",
              "All seeds of an algorithm train together as one vmapped XLA program on this "
              "machine's CPU; the paper trained one run at a time in MATLAB.", "",
              "| algorithm | wall [s] | of which compile [s] | per seed [s] | paper [h] | paper / ours per seed |",
              "|---|---:|---:|---:|---:|---:|"]
    for a in algos:
        w, c = t9[a]["wall_s"], t9[a]["compile_s"]
        per_seed = w / S
        lines.append(f"| {a.upper()} | {w:.1f} | {c:.1f} | {per_seed:.1f} | {PAPER_TABLE9_HOURS[a]} | "
                     f"{PAPER_TABLE9_HOURS[a] * 3600 / per_seed:,.0f}x |")
    lines += ["", "## Convergence", "",
              f"Final TCR = mean of the last 500 episodes. 'To 90 %' = first episode whose 50-episode "
              f"average has covered 90 % of the way from the curve's start to the target: the best "
              f"algorithm's final TCR ({r['best_algo'].upper()}, {r['best_final_tcr']:.1f}) or the "
              f"algorithm's own. AUC = mean TCR over all episodes. Mean ± 95 % CI over seeds.", "",
              "| algorithm | final TCR | to 90 % of best (seeds reaching) | to 90 % of own final | AUC |",
              "|---|---:|---:|---:|---:|"]
    for a in algos:
        c = conv[a]
        lines.append(f"| {a.upper()} | {_fmt(*c['final_tcr'])} | {_fmt(*c['to_90pct_best'], 0)} "
                     f"({c['reached']}/{S}) | {_fmt(*c['to_90pct_own'], 0)} | {_fmt(*c['auc'])} |")
    lines += ["", "## Classical allocators and the best plan", "",
              "One episode of each allocator (deterministic) on the same scenario; learners as in "
              "Table 10 (TCR likewise from the last 4 greedy evaluations)."]
    plan = r.get("plan")
    if plan:
        lines += [f"Optimality gap: the share of the best plan's TCR ({plan['tcr']:.1f}) and task "
                  f"reward ({plan['task_reward']:.1f}) each method reaches; beam search of width "
                  f"{plan['width']}, one search per objective ({plan['search_s']:.0f} s), so these "
                  "are shares of the best plan found, not of a proven optimum."]
    lines += ["", "| method | TCR | task reward | energy [J] | collisions | time [s] |"
              + (" share of plan TCR | share of plan task reward |" if plan else ""),
              "|---|---:|---:|---:|---:|---:|" + ("---:|---:|" if plan else "")]
    for a in algos:
        row = (f"| {a.upper()} | {r['eval_tcr'][a]:.1f} | " + " | ".join(
            f"{t10[a][c][0]:.1f}" for c in ("task_reward", "energy_used", "collisions", "time")) + " |")
        if plan:
            row += f" {plan['gaps'][a][0]:.2f} | {plan['gaps'][a][1]:.2f} |"
        lines.append(row)
    for n, m in r["allocators"].items():
        row = (f"| {n} | {m['tcr']:.1f} | " + " | ".join(
            f"{m[c]:.1f}" for c in ("task_reward", "energy_used", "collisions", "time")) + " |")
        if plan:
            row += f" {plan['gaps'][n][0]:.2f} | {plan['gaps'][n][1]:.2f} |"
        lines.append(row)
    lines += ["", "## Figures", "",
              "![Fig. 7](fig7_tcr.png)", "", "![Fig. 8](fig8_task_reward.png)", "",
              "![Fig. 9](fig9_energy_collisions.png)", "", "![Fig. 10](fig10_trajectories.png)", "",
              "## Where we agree with the paper and where we don't", ""]
    lines += agreement(algos, t10, t9, conv)
    return "\n".join(lines) + "\n"


def agreement(algos, t10, t9, conv) -> list[str]:
    """Plain statements comparing our orderings with the paper's."""
    out = []
    for col, label, higher in TABLE10_COLUMNS:
        ours = _rank({a: t10[a][col][0] for a in algos}, higher)
        paper = _rank({a: PAPER_TABLE10[a][col] for a in algos}, higher)
        verdict = "agrees" if ours[0] == paper[0] else "differs"
        out.append(f"- **{label}**: best here is {ours[0].upper()}, in the paper "
                   f"{paper[0].upper()} ({verdict}); our order {' > '.join(x.upper() for x in ours)} "
                   f"(best first), the paper's {' > '.join(x.upper() for x in paper)}.")
        for a in algos:
            m, _ = t10[a][col]
            p = PAPER_TABLE10[a][col]
            if p and abs(m - p) / abs(p) > 0.25:
                out.append(f"  - {a.upper()}: {m:.1f} here vs {p} in the paper "
                           f"({'higher' if m > p else 'lower'} by {abs(m - p) / abs(p):.0%}).")
    speed = _rank({a: conv[a]["to_90pct_best"][0] if np.isfinite(conv[a]["to_90pct_best"][0])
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
