"""Every policy against forecast error: task/max and salvage as the forecast drifts from the truth.

    python studies/forecast_robustness.py --scenarios 500 --scenario-seed 2026 \
        --levels 0,0.05,0.1,0.2,0.4 --out docs/forecast/robustness.json \
        --figure docs/forecast/robustness.png

At each RMS level every policy decides on the same forecasts (scenario ``i``'s error drawn
from the ``--forecast-seed`` stream, :func:`apaa_jax.env.forecast.forecast_batch`) of the same
held-out random scenarios (scenario ``i`` from ``fold_in(PRNGKey(seed), i)``), and the truth
moves the AUVs and scores them. Level 0 is the perfect forecast. The JSON holds every policy's
means and 95 % intervals per level (as ``evaluate``), its loss of task/max from level 0 to
each level with a paired 95 % interval (the same scenarios at every level), the settings,
the wall time and the machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np
from scipy import stats

from apaa_jax.env.forecast import ForecastErrorConfig, forecast_batch
from apaa_jax.env.scenarios import RandomScenarioConfig, random_params
from apaa_jax.named_policies import policy_from_spec
from apaa_jax.play.evaluation import evaluate_policy, evaluation_scenarios, summarize_evaluation
from apaa_jax.training.provenance import provenance

POLICIES = ("learned-search", "learned", "coalition", "assign", "greedy", "heading",
            "random-macro", "random")
"""The default policies: the shipped learners, every classical allocator and the floors."""


def paired_loss(base: np.ndarray, other: np.ndarray) -> dict:
    """Mean of ``base - other`` over the same scenarios with a Student-t 95 % interval,
    clipped to what a difference of two fractions in ``[0, 1]`` can be, ``[-1, 1]``."""
    d = np.asarray(base, np.float64) - np.asarray(other, np.float64)
    mean = float(d.mean())
    if d.size < 2 or float(d.std(ddof=1)) == 0.0:
        return {"mean": mean, "lo": mean, "hi": mean}
    lo, hi = stats.t.interval(0.95, d.size - 1, loc=mean, scale=stats.sem(d))
    return {"mean": mean, "lo": max(float(lo), -1.0), "hi": min(float(hi), 1.0)}


def run_study(specs, levels, count, scenario_seed, forecast_seed, size, search_budget,
              length, progress=True) -> dict:
    """The study's result (what ``--out`` holds), computed in memory."""
    template = random_params(jax.random.PRNGKey(0),
                             RandomScenarioConfig(num_auvs=size[0], num_targets=size[1]))
    truth = evaluation_scenarios(template, count, scenario_seed)
    policies = {s: policy_from_spec(s, search_budget=search_budget) for s in specs}
    result = {"settings": {"policies": list(specs), "levels": list(levels), "scenarios": count,
                           "scenario_seed": scenario_seed, "forecast_seed": forecast_seed,
                           "auvs": size[0], "targets": size[1], "search_budget": search_budget,
                           "error": None},
              "policies": {s: {} for s in specs}, "ci95": {s: {} for s in specs},
              "loss": {s: {} for s in specs}, "wall_s": {s: {} for s in specs}}
    per_level = {}
    for level in levels:
        config = ForecastErrorConfig(rms=float(level), correlation_length=length).validate()
        result["settings"]["error"] = dataclasses.asdict(config) | {"rms": "per level"}
        batch = truth if config.is_perfect else forecast_batch(truth, config, forecast_seed)
        for spec, policy in policies.items():
            t0 = time.perf_counter()
            per = evaluate_policy(policy, batch)
            result["wall_s"][spec][str(level)] = time.perf_counter() - t0
            means, cis = summarize_evaluation(per, batch)
            result["policies"][spec][str(level)] = means
            result["ci95"][spec][str(level)] = cis
            per_level[(spec, level)] = per["task_fraction"]
            if progress:
                print(f"  rms {level:g}: {spec:>16} task/max {means['task_fraction']:.3f} "
                      f"salvage {means['salvage_rate']:.3f} "
                      f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    first = levels[0]
    for spec in specs:
        for level in levels:
            result["loss"][spec][str(level)] = paired_loss(per_level[(spec, first)],
                                                           per_level[(spec, level)])
    return result


def label(spec: str) -> str:
    """A policy's name in tables and figures: a ``run:DIR`` by its folder's name."""
    return spec.rstrip("/").rsplit("/", 1)[-1] if spec.startswith("run:") else spec


def markdown_table(result: dict) -> str:
    """Task/max [95 % interval] per policy and level, salvage at the largest level, and the
    loss from the first level to each (paired interval): the table of docs/forecast.md."""
    s = result["settings"]
    levels = [str(v) for v in s["levels"]]
    head = ["policy"] + [f"task/max at {float(v):g} m/s" for v in levels] + [
        f"salvage at {float(levels[-1]):g}"] + [f"loss 0 to {float(v):g}" for v in levels[1:]]
    lines = ["| " + " | ".join(head) + " |", "|---|" + "---:|" * (len(head) - 1)]
    for spec in s["policies"]:
        cells = []
        for v in levels:
            m, (lo, hi) = (result["policies"][spec][v]["task_fraction"],
                           result["ci95"][spec][v]["task_fraction"])
            cells.append(f"{m:.3f} [{lo:.3f}, {hi:.3f}]")
        cells.append(f"{result['policies'][spec][levels[-1]]['salvage_rate']:.3f}")
        for v in levels[1:]:
            d = result["loss"][spec][v]
            cells.append(f"{d['mean']:+.3f} [{d['lo']:+.3f}, {d['hi']:+.3f}]")
        lines.append(f"| {label(spec)} | " + " | ".join(cells) + " |")
    n = result["policies"][s["policies"][0]][levels[0]]["n"]
    lines.append("")
    lines.append(f"{n} held-out {s['auvs']}x{s['targets']} scenarios (seed {s['scenario_seed']}), "
                 f"forecast seed {s['forecast_seed']}, correlation length "
                 f"{s['error']['correlation_length']:g} m; CPU: "
                 f"{result['provenance'].get('cpu_model', '?')}.")
    return "\n".join(lines)


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    levels = result["settings"]["levels"]
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.2))
    for spec in result["settings"]["policies"]:
        for ax, field in zip(axes, ("task_fraction", "salvage_rate")):
            m = [result["policies"][spec][str(v)][field] for v in levels]
            ci = np.array([result["ci95"][spec][str(v)][field] for v in levels])
            ax.errorbar(levels, m, yerr=[np.subtract(m, ci[:, 0]), np.subtract(ci[:, 1], m)],
                        marker="o", capsize=3, label=label(spec))
    s = result["settings"]
    for ax, ylabel in zip(axes, ("task reward / max", "salvage rate")):
        ax.set_xlabel("forecast error, RMS speed [m/s]")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.suptitle(f"{s['scenarios']} held-out {s['auvs']}x{s['targets']} scenarios "
                 f"(seed {s['scenario_seed']}); decisions on the forecast, the truth moves "
                 f"the AUVs; 95 % intervals", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--policy", action="append", default=None,
                    help=f"a policy spec (repeatable; default: {', '.join(POLICIES)})")
    ap.add_argument("--levels", default="0,0.05,0.1,0.2,0.4",
                    help="comma-separated RMS errors [m/s], the first the reference")
    ap.add_argument("--scenarios", type=int, default=500)
    ap.add_argument("--scenario-seed", type=int, default=2026)
    ap.add_argument("--forecast-seed", type=int, default=0)
    ap.add_argument("--auvs", type=int, default=3)
    ap.add_argument("--targets", type=int, default=5)
    ap.add_argument("--search-budget", type=int, default=3)
    ap.add_argument("--correlation-length", type=float, default=2.0)
    ap.add_argument("--out", required=True)
    ap.add_argument("--figure", default=None)
    args = ap.parse_args()
    try:
        levels = [float(v) for v in args.levels.split(",")]
    except ValueError:
        ap.error(f"--levels must be comma-separated numbers, got {args.levels!r}")
    out = Path(args.out)
    if out.exists():
        ap.error(f"--out {out} exists; remove it first")
    t0 = time.perf_counter()
    try:
        result = run_study(args.policy or list(POLICIES), levels, args.scenarios,
                           args.scenario_seed, args.forecast_seed, (args.auvs, args.targets),
                           args.search_budget, args.correlation_length)
    except ValueError as err:
        ap.error(str(err))
    result["command"] = "python " + " ".join(sys.argv)
    result["total_wall_s"] = time.perf_counter() - t0
    result["provenance"] = provenance()
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1) + "\n")
    if args.figure:
        plot(result, Path(args.figure))
    print(f"wrote {out}" + (f" and {args.figure}" if args.figure else ""))


if __name__ == "__main__":
    main()
