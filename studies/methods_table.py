"""Every method on the same held-out 3x5 scenarios, the task planner at several widths included.

    python studies/methods_table.py --scenarios 6 --widths 16 64 256 \
        --out docs/generalization/methods_subset.json

The first ``--scenarios`` of ``evaluate``'s held-out chain (``--scenario-seed 2026``: scenario
``i`` from ``fold_in(PRNGKey(2026), i)``, the scenarios ``evaluate --scenarios N`` starts
with) at 3x5. Each of ``random``, ``random-macro``, ``heading``, the allocators, ``learned``
and ``learned-search`` (``--budget``) plays each scenario once, and the beam-search planner
(task objective) plans each at every width of ``--widths``; its plan is replayed, so its
metrics are the replayed episode's. Per method: the mean task reward / max, salvage rate,
energy, collisions and task reward, and the wall seconds per episode after compile (every
method's first scenario compiles; it is timed apart and left out of the mean).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import numpy as np

from apaa_jax.named_policies import policy_from_spec
from apaa_jax.planning.gaps import best_plan
from apaa_jax.play.evaluation import evaluation_scenarios, max_task_reward
from apaa_jax.play.rollout import rollout
from apaa_jax.policies import CLASSICAL
from apaa_jax.training.generalist import size_template
from apaa_jax.training.provenance import provenance

FIELDS = ("task_fraction", "salvage_rate", "energy", "collisions", "task_reward")



def _row(metrics, params, wall_s: float) -> dict:
    return {"task_fraction": float(metrics["task_reward"]) / float(max_task_reward(params)),
            "salvage_rate": float(metrics["salvaged"]) / params.scenario.target_pos.shape[-2],
            "energy": float(metrics["energy_used"]), "collisions": float(metrics["collisions"]),
            "task_reward": float(metrics["task_reward"]), "wall_s": wall_s}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", type=int, default=6)
    ap.add_argument("--widths", type=int, nargs="+", default=[16, 64, 256])
    ap.add_argument("--budget", type=int, default=3)
    ap.add_argument("--scenario-seed", type=int, default=2026)
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    batch = evaluation_scenarios(size_template(3, 5), args.scenarios, args.scenario_seed)
    names = [*CLASSICAL, "learned", "learned-search"]
    policies = {name: policy_from_spec(name, search_budget=args.budget) for name in names}
    play = {name: jax.jit(lambda p, pol=pol: rollout(jax.random.PRNGKey(0), p, pol)[1].metrics)
            for name, pol in policies.items()}
    per = {name: [] for name in [*names, *(f"planner W={w}" for w in args.widths)]}
    for i in range(args.scenarios):
        p = jax.tree.map(lambda x, i=i: x[i], batch)
        for name, fn in play.items():
            t0 = time.perf_counter()
            m = jax.device_get(jax.block_until_ready(fn(p)))
            per[name].append(_row({k: getattr(m, k) for k in
                                   ("task_reward", "salvaged", "energy_used", "collisions")},
                                  p, time.perf_counter() - t0))
        for w in args.widths:
            plan = best_plan(p, w, "task")
            per[f"planner W={w}"].append(_row(plan["metrics"], p, plan["search_s"]))
        print(i, {k: round(v[-1]["task_fraction"], 3) for k, v in per.items()}, flush=True)
    timed = slice(1, None) if args.scenarios > 1 else slice(None)
    summary = {name: {**{f: float(np.mean([r[f] for r in rows])) for f in FIELDS},
                      "wall_s_per_episode": float(np.mean([r["wall_s"] for r in rows[timed]]))}
               for name, rows in per.items()}
    best = [max(per["coalition"][i]["task_reward"], per[f"planner W={max(args.widths)}"][i]
                ["task_reward"]) for i in range(args.scenarios)]
    out = {"command": "python studies/methods_table.py " + " ".join(
               f"--{k.replace('_', '-')} {' '.join(map(str, v)) if isinstance(v, list) else v}"
               for k, v in vars(args).items()),
           "cpu": provenance()["cpu_model"], "jax": jax.__version__, "scenarios": args.scenarios,
           "timed_scenarios": list(range(args.scenarios))[timed], "summary": summary,
           "best_of_coalition_and_widest_planner_task_reward": float(np.mean(best)),
           "per_scenario": per}
    Path(args.out).write_text(json.dumps(out, indent=1))
    for name, s in summary.items():
        print(f"{name:>16}: " + "  ".join(f"{f} {s[f]:.3f}" for f in FIELDS)
              + f"  wall {s['wall_s_per_episode']:.3f} s")


if __name__ == "__main__":
    main()
