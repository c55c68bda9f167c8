"""``generalize``: train every learner on random scenarios, then evaluate every learner and
every classical allocator on the same held-out random scenarios and on the paper scenario.

    python experiments/run.py generalize --episodes 5000 --seeds 3 --out DIR
        [--algos ddqn per ppo apaa] [--heldout 1000] [--sizes 3x5 2x3 8x12]

For each size ``NuxNm`` (default only the paper's 3x5) the learners train with
``random_scenarios`` (a new scenario at every episode reset) in ``DIR/<size>/<algo>/``; the
held-out set is :func:`apaa_jax.training.evaluation.heldout_keys` (a key chain training never
uses), the same for every method. Writes ``generalize.json``, ``report.md`` and
``generalization.png``; an interrupted run resumes its learners from their checkpoints.
"""

from __future__ import annotations

import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from apaa_jax.analysis.intervals import describe, feasible_range, format_stat, summarize
from apaa_jax.analysis.intervals import note as interval_note
from apaa_jax.analysis.ratios import format_share
from apaa_jax.analysis.windows import plural
from apaa_jax.env.scenarios import RandomScenarioConfig, paper_params, random_params
from apaa_jax.policies import ALLOCATORS
from apaa_jax.training import interrupt
from apaa_jax.training.evaluation import (
    agent_policy,
    evaluate_batch,
    heldout_keys,
    per_scenario,
    scenario_batch,
)
from apaa_jax.training.progress import Bar
from apaa_jax.training.runs import policy_from_spec
from experiments.common import UsageError, write_json
from experiments.compare_cmd import ORDER, _prepare, config_for, train_all
from experiments.plan_cmd import gap_cells, yardstick

METRICS = (("salvage_rate", "salvage rate", True, 3), ("task_fraction", "task reward / max", True, 3),
           ("energy_used", "energy [J]", False, 0), ("collisions", "collisions", False, 2),
           ("time", "time [s]", False, 1))
"""(key, label, higher is better, digits) of the report's columns."""


MAX_PLAN_CHILDREN = 4_000_000
"""Largest ``17^N_u * width`` the generalize report's planner runs."""


def parse_size(text: str) -> tuple[int, int]:
    try:
        n_u, n_m = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise UsageError(f"--sizes entries must look like 3x5 (AUVs x targets), got '{text}'") from None
    if not (1 <= n_u <= 16 and 1 <= n_m <= 24):
        raise UsageError(f"--sizes '{text}': AUVs must be in 1..16 and targets in 1..24")
    return n_u, n_m


def _settings(args) -> dict:
    return {"command": "generalize", "episodes": args.episodes, "envs": args.envs,
            "seeds": args.seeds, "seed": args.seed, "algos": list(args.algos),
            "heldout": args.heldout, "sizes": list(args.sizes), "set": args.set or [],
            "plan_width": args.plan_width, "plan_scenarios": args.plan_scenarios}


def _per_episode(metrics, params_batch) -> dict:
    """Per-scenario metrics as NumPy arrays, with the two normalised ones."""
    return per_scenario(metrics, params_batch)


def _bounds(batch) -> dict:
    """``{metric: (low, high)}`` over a batch of scenarios (the loosest scenario's bound)."""
    from apaa_jax.training.evaluation import max_task_reward

    top = float(np.max(np.asarray(max_task_reward(batch))))
    horizon = float(np.max(np.asarray(batch.max_steps * np.asarray(batch.dt))))
    n_m = int(batch.scenario.target_pos.shape[-2])
    return {k: feasible_range(k, max_task_reward=top, horizon=horizon, num_targets=n_m)
            for k in ("salvage_rate", "task_fraction", "task_reward", "tcr", "energy_used",
                      "collisions", "time")}


def _summarise(per_seed: list[dict], first: int = 0, bounds: dict | None = None) -> dict:
    """Per metric: the mean over scenarios of the seed-averaged value of each scenario, with
    an interval over scenarios (over seeds where there is one scenario) inside what is
    possible (:func:`apaa_jax.analysis.intervals.summarize`: ``mean``, ``sd``, ``n``, ``lo``,
    ``hi``, ``method``); ``seed_sd``: the sd over seeds of each seed's mean; ``first_k``: TCR
    and task reward averaged over the first ``first`` scenarios (those the planner solved)."""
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
        stat = summarize(samples, *bounds.get(k, (-np.inf, np.inf)))
        stat["mean"] = float(by_scenario.mean())
        out[k] = {**stat, "over": over,
                  "seed_sd": float(x.mean(axis=1).std()) if x.shape[0] > 1 else 0.0}
    return out


OWNED = {"algo": "--algos", "random_scenarios": "generalize (it trains on random scenarios)"}
"""Config fields ``generalize`` sets itself (no ``--set`` may)."""


def _evaluate_size(args, n_u: int, n_m: int, out: Path) -> dict:
    from experiments.train_cmd import load_run

    size = f"{n_u}x{n_m}"
    template = random_params(jax.random.PRNGKey(args.seed),
                             RandomScenarioConfig(num_auvs=n_u, num_targets=n_m))
    heldout = scenario_batch(template, heldout_keys(args.heldout))
    paper = paper_params() if (n_u, n_m) == (3, 5) else None
    sets = {"heldout": heldout}
    if paper is not None:
        sets["paper"] = jax.tree.map(lambda x: jnp.asarray(x)[None], paper)
    results = {name: {} for name in sets}
    training = {}
    # The planner expands 17^N_u joint actions per beam state: past a few million children
    # per step it would take hours, so larger sizes get no yardstick.
    plan_ok = bool(args.plan_width) and 17**n_u * args.plan_width <= MAX_PLAN_CHILDREN
    if args.plan_width and not plan_ok:
        print(f"[{size}] no planner: 17^{n_u} x width {args.plan_width} children per step is "
              f"past {MAX_PLAN_CHILDREN:,}", flush=True)
    plan_k = {"heldout": min(args.plan_scenarios, args.heldout) if plan_ok else 0,
              "paper": 1 if plan_ok else 0}
    plans = {}
    if args.plan_width:
        for set_name, batch in sets.items():
            refs = [yardstick(jax.tree.map(lambda x, i=i: x[i], batch), args.plan_width,
                              progress=not args.no_progress)
                    for i in range(plan_k[set_name])]
            plans[set_name] = {"width": args.plan_width, "scenarios": len(refs),
                               "tcr": float(np.mean([r["tcr"] for r in refs])),
                               "task_reward": float(np.mean([r["task_reward"] for r in refs])),
                               "search_s": float(sum(r["search_s"] for r in refs))}
            print(f"[{size}] best plans (W={args.plan_width}) on {len(refs)} {set_name} "
                  f"scenario(s): TCR {plans[set_name]['tcr']:.1f}, task reward "
                  f"{plans[set_name]['task_reward']:.1f}", flush=True)
    summaries = train_all(args.algos, args, template, out, label=f"random {size}",
                          random_scenarios=True, owned=OWNED, where=f"{size} ")
    methods = list(args.algos) + _baselines(args)
    bar = Bar(len(methods) * len(sets), unit="eval", desc=f"[{size}] held-out evaluation",
              enabled=not args.no_progress)
    bounds = {name: _bounds(batch) for name, batch in sets.items()}
    for algo in args.algos:
        if interrupt.requested():
            interrupt.stop_here(args.episodes, args.episodes,
                                where=f"{size}: training done, evaluating")
        summary = summaries[algo]
        training[algo] = {"wall_s": summary["wall_s"], "compile_s": summary["compile_s"]}
        config, _, train, rs = load_run(out / algo)
        variants = {algo: None}
        if hasattr(train.agent, "plain_greedy"):
            variants[f"{algo}-plain"] = train.agent.plain_greedy
        for label, greedy in variants.items():
            for set_name, batch in sets.items():
                def one_seed(agent_state, batch=batch, greedy=greedy, agent=train.agent):
                    return evaluate_batch(agent_policy(agent, agent_state, greedy), batch)

                metrics = jax.jit(jax.vmap(one_seed))(rs.agent)
                per_seed = [_per_episode(jax.tree.map(lambda x, s=s: x[s], metrics), batch)
                            for s in range(config.num_seeds)]
                results[set_name][label] = _summarise(per_seed, plan_k[set_name],
                                                      bounds[set_name])
        bar.advance(len(sets))
        print(f"[{size} {algo}] held-out salvage rate "
              f"{results['heldout'][algo]['salvage_rate']['mean']:.3f}", flush=True)
    # The floor (random, heading), the classical allocators, and any --policy (e.g. learned).
    for name in _baselines(args):
        if interrupt.requested():
            interrupt.stop_here(args.episodes, args.episodes,
                                where=f"{size}: training done, evaluating")
        policy = policy_from_spec(name)
        for set_name, batch in sets.items():
            t0 = time.perf_counter()
            metrics = jax.jit(lambda b, pol=policy: evaluate_batch(pol, b))(batch)
            results[set_name][name] = _summarise([_per_episode(metrics, batch)], plan_k[set_name],
                                                 bounds[set_name])
            results[set_name][name]["eval_s"] = time.perf_counter() - t0
            bar.advance(1)
    bar.close()
    return {"size": size, "num_auvs": n_u, "num_targets": n_m, "results": results,
            "training": training, "plans": plans}


def run_generalize(args) -> dict:
    algos = [a for a in ORDER if a in args.algos]
    if not algos or set(args.algos) - set(ORDER):
        raise UsageError(f"--algos must name some of {list(ORDER)}, got {args.algos}")
    args.algos = algos
    if args.heldout < 2:
        raise UsageError(f"--heldout must be >= 2 scenarios, got {args.heldout}")
    sizes = [parse_size(s) for s in args.sizes]
    for a in algos:  # a bad or conflicting option fails here, before anything is written
        config_for(a, args, random_scenarios=True, owned=OWNED)
    out = Path(args.out)
    _prepare(out, _settings(args), args.overwrite)
    per_size = [_evaluate_size(args, n_u, n_m, out / f"{n_u}x{n_m}") for n_u, n_m in sizes]
    result = {"settings": _settings(args), "sizes": per_size}
    write_json(out / "generalize.json", result)
    plot_generalization(per_size[0], out / "generalization.png")
    (out / "report.md").write_text(render_report(args, per_size))
    print(f"wrote {out}/report.md, generalization.png and generalize.json")
    return result


FLOOR = ("random", "heading")
"""Policies every generalization table shows as the floor."""


def _baselines(args) -> list[str]:
    extra = [p for p in (getattr(args, "policy", None) or []) if p not in (*FLOOR, *ALLOCATORS)]
    return [*FLOOR, *ALLOCATORS, *extra]


def _methods(block: dict) -> list[str]:
    learned = [k for k in block if k.split("-")[0] in ORDER]
    return learned + [k for k in block if k not in learned]


def plot_generalization(size_result: dict, path) -> None:
    import matplotlib.pyplot as plt

    sets = list(size_result["results"])
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    for ax, (key, label) in zip(axes, (("salvage_rate", "salvage rate"),
                                        ("task_fraction", "task reward / maximum"))):
        methods = _methods(size_result["results"]["heldout"])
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


def _cell(stat: dict, digits: int, key: str = "") -> str:
    """``"0.812 [0.790, 0.834]"``: the mean and its interval (already inside what is
    possible); the table's note says which kind of interval."""
    del key
    return format_stat(stat, digits)


def render_report(args, per_size: list[dict]) -> str:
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
        f"--envs {args.envs} --heldout {args.heldout} --sizes {' '.join(args.sizes)} --out DIR"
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
            for m in _methods(res):
                row = f"| {m} | " + " | ".join(_cell(res[m][k], d, k) for k, _, _, d in METRICS) + " |"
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
        methods = _methods(per_size[0]["results"]["heldout"])
        lines += ["", "## Salvage rate by scenario size (held-out)", "",
                  "| method | " + " | ".join(b["size"] for b in per_size) + " |",
                  "|---|" + "---:|" * len(per_size)]
        for m in methods:
            lines.append(f"| {m} | " + " | ".join(
                _cell(b["results"]["heldout"][m]["salvage_rate"], 3, "salvage_rate")
                if m in b["results"]["heldout"]
                else "—" for b in per_size) + " |")
    lines += ["", "![held-out and paper scenario](generalization.png)", ""]
    return "\n".join(lines)
