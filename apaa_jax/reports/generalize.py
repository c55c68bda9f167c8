"""The ``generalize`` report: every learner and allocator on the same held-out random
scenarios (and the paper scenario), summarised with intervals over scenarios, the optimality
gap against the best plans found, the table and the figure."""

from __future__ import annotations

import time
import types

import jax
import jax.numpy as jnp
import numpy as np

from apaa_jax.analysis.intervals import describe, feasible_range, format_stat, summarize
from apaa_jax.analysis.intervals import note as interval_note
from apaa_jax.analysis.ratios import format_share
from apaa_jax.analysis.windows import plural
from apaa_jax.planning.gaps import gap_cells, yardstick
from apaa_jax.play.evaluation import per_scenario
from apaa_jax.policies import ALLOCATORS

ORDER = ("ddqn", "per", "ppo", "apaa")
"""Learners in the paper's order."""

METRICS = (("salvage_rate", "salvage rate", True, 3), ("task_fraction", "task reward / max", True, 3),
           ("energy_used", "energy [J]", False, 0), ("collisions", "collisions", False, 2),
           ("time", "time [s]", False, 1))
"""(key, label, higher is better, digits) of the report's columns."""


MAX_PLAN_CHILDREN = 4_000_000
"""Largest ``17^N_u * width`` the generalize report's planner runs."""


def per_episode(metrics, params_batch) -> dict:
    """Per-scenario metrics as NumPy arrays, with the two normalised ones."""
    return per_scenario(metrics, params_batch)


def bounds_of(batch) -> dict:
    """``{metric: (low, high)}`` over a batch of scenarios (the loosest scenario's bound)."""
    from apaa_jax.play.evaluation import max_task_reward

    top = float(np.max(np.asarray(max_task_reward(batch))))
    horizon = float(np.max(np.asarray(batch.max_steps * np.asarray(batch.dt))))
    n_m = int(batch.scenario.target_pos.shape[-2])
    return {k: feasible_range(k, max_task_reward=top, horizon=horizon, num_targets=n_m)
            for k in ("salvage_rate", "task_fraction", "task_reward", "tcr", "energy_used",
                      "collisions", "time")}


def summarise(per_seed: list[dict], first: int = 0, bounds: dict | None = None) -> dict:
    """Per metric: the mean over scenarios of the seed-averaged value of each scenario, with
    an interval over scenarios (over seeds where there is one scenario) inside what is
    possible (:func:`apaa_jax.analysis.intervals.summarize`: ``mean``, ``sd``, ``n``, ``lo``,
    ``hi``, ``method``); ``seed_sd``: the sd over seeds of each seed's mean (``None``, JSON
    ``null``, for one seed, e.g. a deterministic allocator: the sd of one sample is undefined,
    not 0); ``first_k``: TCR and task reward averaged over the first ``first`` scenarios
    (those the planner solved)."""
    out = {}
    bounds = bounds or {}
    if first:
        out["first_k"] = {k: float(np.mean([d[k][:first] for d in per_seed]))
                          for k in ("tcr", "task_reward")}
    for k in per_seed[0]:
        x = np.stack([d[k] for d in per_seed])  # (S, B)
        by_scenario = x.mean(axis=0)
        samples, over = (by_scenario, "scenarios") if by_scenario.size > 1 else (
            x.mean(axis=1), "seeds" if x.shape[0] > 1 else "runs")
        # summarize's mean is the mean over scenarios (of the seeds' means with one), clipped
        # to what is possible and inside its own interval.
        stat = summarize(samples, *bounds.get(k, (-np.inf, np.inf)))
        out[k] = {**stat, "over": over,
                  "seed_sd": float(x.mean(axis=1).std()) if x.shape[0] > 1 else None}
    return out


def plans_of(sets: dict, width: int, count: dict, progress: bool = False) -> dict:
    """Per scenario set, the mean of the best plans (:func:`~apaa_jax.planning.gaps.yardstick`)
    on its first ``count[set]`` scenarios."""
    plans = {}
    for set_name, batch in sets.items():
        refs = [yardstick(jax.tree.map(lambda x, i=i: x[i], batch), width, progress=progress)
                for i in range(count[set_name])]
        plans[set_name] = {"width": width, "scenarios": len(refs),
                           "tcr": float(np.mean([r["tcr"] for r in refs])),
                           "task_reward": float(np.mean([r["task_reward"] for r in refs])),
                           "search_s": float(sum(r["search_s"] for r in refs))}
    return plans


def evaluate_learner(result, sets: dict, first: dict, bounds: dict) -> dict:
    """``{variant: {set: summary}}`` of every seed of a trained run (APAA also as
    ``<algo>-plain``, the plain Q argmax) on each scenario set, from the run's final state."""
    from apaa_jax.play.evaluation import agent_policy, evaluate_batch

    train, algo = result.train, result.config.algo
    variants = {algo: None}
    if hasattr(train.agent, "plain_greedy"):
        variants[f"{algo}-plain"] = train.agent.plain_greedy
    out = {}
    for label, greedy in variants.items():
        out[label] = {}
        for set_name, batch in sets.items():
            def one_seed(agent_state, batch=batch, greedy=greedy, agent=train.agent):
                return evaluate_batch(agent_policy(agent, agent_state, greedy), batch)

            metrics = jax.jit(jax.vmap(one_seed))(result.state.agent)
            per_seed = [per_episode(jax.tree.map(lambda x, s=s: x[s], metrics), batch)
                        for s in range(result.config.num_seeds)]
            out[label][set_name] = summarise(per_seed, first[set_name], bounds[set_name])
    return out


def evaluate_baseline(policy, sets: dict, first: dict, bounds: dict) -> dict:
    """``{set: summary}`` of a policy that is not trained here (one run) on each scenario set, with its
    evaluation time ``eval_s``."""
    from apaa_jax.play.evaluation import evaluate_jit

    out = {}
    for set_name, batch in sets.items():
        t0 = time.perf_counter()
        metrics = evaluate_jit(policy, batch)
        out[set_name] = summarise([per_episode(metrics, batch)], first[set_name],
                                  bounds[set_name])
        out[set_name]["eval_s"] = time.perf_counter() - t0
    return out


def scenario_sets(template, heldout_count: int, paper=None) -> dict:
    """``{"heldout": batch, ("paper": batch of one)}``: the held-out scenarios shaped like
    ``template`` (a key chain training never uses) and, at the paper's size, its scenario."""
    from apaa_jax.play.evaluation import heldout_keys, scenario_batch

    sets = {"heldout": scenario_batch(template, heldout_keys(heldout_count))}
    if paper is not None:
        sets["paper"] = jax.tree.map(lambda x: jnp.asarray(x)[None], paper)
    return sets


FLOOR = ("random", "random-macro", "heading")
"""Policies every generalization table shows as the floor."""


def baselines(policies=None) -> list[str]:
    """The floor, the allocators and any extra ``--policy``, in table order."""
    extra = [p for p in (policies or []) if p not in (*FLOOR, *ALLOCATORS)]
    return [*FLOOR, *ALLOCATORS, *extra]


def methods_of(block: dict) -> list[str]:
    """Learners first, then the others, as a table lists them."""
    learned = [k for k in block if k.split("-")[0] in ORDER]
    return learned + [k for k in block if k not in learned]


def plot_generalization(size_result: dict, path) -> None:
    import matplotlib.pyplot as plt

    sets = list(size_result["results"])
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    for ax, (key, label) in zip(axes, (("salvage_rate", "salvage rate"),
                                        ("task_fraction", "task reward / maximum"))):
        methods = methods_of(size_result["results"]["heldout"])
        width = 0.8 / len(sets)
        for i, s in enumerate(sets):
            block = size_result["results"][s]
            ms = [m for m in methods if m in block]
            xs = np.array([methods.index(m) for m in ms]) + (i - (len(sets) - 1) / 2) * width
            means = np.array([block[m][key]["mean"] for m in ms])
            lo = np.array([block[m][key]["lo"] for m in ms])
            hi = np.array([block[m][key]["hi"] for m in ms])
            # Intervals were clipped to [0, 1] (both metrics are fractions) when summarised.
            ax.bar(xs, means, width, yerr=[means - lo, hi - means], capsize=3, label=s)
        ax.set_xticks(range(len(methods)))
        ax.set_xticklabels(methods, rotation=30, ha="right", fontsize=8)
        ax.set_ylabel(label)
        ax.set_ylim(0, 1.05)
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=8)
    kinds = []
    for set_name, block in size_result["results"].items():
        used = sorted({describe(v["salvage_rate"]["method"], v["salvage_rate"]["n"],
                                v["salvage_rate"]["over"], short=True) for v in block.values()})
        kinds.append(f"{set_name}: " + ", ".join(used))
    fig.suptitle(f"{size_result['size']} scenarios, greedy policies: mean and interval, "
                 "clipped to [0, 1] (" + "; ".join(kinds) + ")", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def cell(stat: dict, digits: int, key: str = "") -> str:
    """``"0.812 [0.790, 0.834]"``: the mean and its interval (already inside what is
    possible); the table's note says which kind of interval."""
    del key
    return format_stat(stat, digits)


def render_report(settings: dict, per_size: list[dict]) -> str:
    """``report.md`` of ``generalize``: ``settings`` as ``compare.json`` holds them (and
    ``policy``), ``per_size`` the results of :func:`evaluate_size` per size."""
    args = types.SimpleNamespace(**{"policy": None, **settings})
    lines = [
        "# Generalization to held-out random scenarios",
        "",
        f"Each learner trained {plural(args.seeds, 'seed')} x {args.episodes} episodes (E = {args.envs}) "
        "on random scenarios (the ranges of Sec. 6.1), a new one at every episode reset; then every "
        f"learner (greedy, eps = 0) and every allocator played the same {args.heldout} held-out "
        "random scenarios (a key chain training never uses) and the paper scenario.",
        "Each cell: the mean and its interval [lo, hi], over scenarios of the seed-averaged "
        "value (on the one paper scenario: over seeds), clipped to what is possible; each "
        "table's note says which interval. `-plain` = the APAA networks' plain Q argmax, without "
        "the amendment. `random` and `heading` are the floor; `learned` is the shipped "
        "generalist.",
        "",
        "```bash",
        f"python experiments/run.py generalize --episodes {args.episodes} --seeds {args.seeds} "
        f"--envs {args.envs} --seed {args.seed} --heldout {args.heldout} "
        f"--sizes {' '.join(args.sizes)} --plan-width {args.plan_width} "
        f"--plan-scenarios {args.plan_scenarios} --out DIR"
        + (f" --algos {' '.join(args.algos)}" if list(args.algos) != list(ORDER) else "")
        + "".join(f" --set {x}" for x in (args.set or []))
        + "".join(f" --policy {x}" for x in (getattr(args, "policy", None) or [])),
        "```",
    ]
    for block in per_size:
        for set_name, res in block["results"].items():
            title = (f"{args.heldout} held-out {block['size']} scenarios" if set_name == "heldout"
                     else "the paper scenario")
            lines += ["", f"## {title}", "",
                      "| method | " + " | ".join(lab for _, lab, _, _ in METRICS) + " |",
                      "|---|" + "---:|" * len(METRICS)]
            ref = block["plans"].get(set_name)
            gap_head = " | share of plan TCR | share of plan task reward" if ref else ""
            if ref:
                lines[-2] = lines[-2][:-2] + gap_head + " |"
            lines[-1] += "---:|---:|" if ref else ""
            for m in methods_of(res):
                row = f"| {m} | " + " | ".join(cell(res[m][k], d, k) for k, _, _, d in METRICS) + " |"
                if ref:
                    g_tcr, g_task = gap_cells(res[m]["first_k"]["tcr"], res[m]["first_k"]["task_reward"], ref)
                    row += f" {format_share(g_tcr)} | {format_share(g_task)} |"
                lines.append(row)
            for over in sorted({res[m]["salvage_rate"]["over"] for m in res}):
                lines += ["", interval_note([res[m][k] for m in res for k, _, _, _ in METRICS
                                             if res[m][k]["over"] == over], of=over)]
            if ref:
                first = ("the one scenario" if ref["scenarios"] == 1
                         else f"the first {ref['scenarios']} scenarios")
                lines += ["", f"Optimality gap: shares of the best plans found by beam search "
                          f"(`plan`, width {ref['width']}, one search per objective) on "
                          f"{first} of this set: mean plan TCR "
                          f"{ref['tcr']:.1f}, task reward {ref['task_reward']:.1f} "
                          f"({ref['search_s']:.0f} s of search). Ratios of means over those scenarios."]
        if block["training"]:
            lines += ["", f"Training cost ({block['size']}): " + ", ".join(
                f"{a.upper()} {t['wall_s']:.0f} s (compile {t['compile_s']:.0f} s)"
                for a, t in block["training"].items()) + f" for {plural(args.seeds, 'seed')} together."]
    if len(per_size) > 1:
        methods = methods_of(per_size[0]["results"]["heldout"])
        lines += ["", "## Salvage rate by scenario size (held-out)", "",
                  "| method | " + " | ".join(b["size"] for b in per_size) + " |",
                  "|---|" + "---:|" * len(per_size)]
        for m in methods:
            lines.append(f"| {m} | " + " | ".join(
                cell(b["results"]["heldout"][m]["salvage_rate"], 3, "salvage_rate")
                if m in b["results"]["heldout"]
                else "—" for b in per_size) + " |")
    lines += ["", "![held-out and paper scenario](generalization.png)", ""]
    return "\n".join(lines)
