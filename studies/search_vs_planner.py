"""learned-search against coalition and the width-W task planner, scenario by scenario.

    python studies/search_vs_planner.py --scenarios 5 --width 256 --budget 3 \
        --out docs/generalization/search_vs_planner.json

The first ``--scenarios`` of ``evaluate``'s held-out chain (``--scenario-seed 2026``: scenario
``i`` from ``fold_in(PRNGKey(2026), i)``) at 3x5: for each, the task reward of ``coalition``,
``learned``, ``learned-search`` (``--budget`` candidates per AUV) and the beam-search plan of
width ``--width`` with the task objective, and the wall seconds per episode of the search
policy and of the planner, each after its compile (the first scenario's call compiles and
is timed apart).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import numpy as np

from apaa_jax.named_policies import POLICIES, policy_from_spec
from apaa_jax.planning.gaps import best_plan
from apaa_jax.play.evaluation import evaluation_scenarios
from apaa_jax.play.rollout import rollout
from apaa_jax.training.generalist import size_template
from apaa_jax.training.provenance import provenance


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", type=int, default=5)
    ap.add_argument("--width", type=int, default=256)
    ap.add_argument("--budget", type=int, default=3)
    ap.add_argument("--scenario-seed", type=int, default=2026)
    ap.add_argument("--out", default="docs/generalization/search_vs_planner.json")
    args = ap.parse_args()
    batch = evaluation_scenarios(size_template(3, 5), args.scenarios, args.scenario_seed)
    search = policy_from_spec("learned-search", search_budget=args.budget)
    play = {name: jax.jit(lambda p, pol=pol: rollout(jax.random.PRNGKey(0), p, pol)[1].metrics)
            for name, pol in (("coalition", POLICIES["coalition"]),
                              ("learned", POLICIES["learned"]), ("learned-search", search))}
    rows = []
    for i in range(args.scenarios):
        p = jax.tree.map(lambda x, i=i: x[i], batch)
        row = {"scenario": i}
        for name, fn in play.items():
            t0 = time.perf_counter()
            m = jax.block_until_ready(fn(p))
            row[name] = float(m.task_reward)
            row[f"{name}_s"] = time.perf_counter() - t0
        plan = best_plan(p, args.width, "task")
        row["planner"] = float(plan["metrics"]["task_reward"])
        row["planner_s"] = plan["search_s"]
        row["best_of_coalition_planner"] = max(row["coalition"], row["planner"])
        rows.append(row)
        print(json.dumps({k: round(v, 3) if isinstance(v, float) else v
                          for k, v in row.items()}), flush=True)
    timed = rows[1:] if len(rows) > 1 else rows  # the first call of each compiles
    out = {"command": "python studies/search_vs_planner.py " + " ".join(
               f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items()),
           "cpu": provenance()["cpu_model"], "jax": jax.__version__, "rows": rows,
           "mean": {k: float(np.mean([r[k] for r in rows]))
                    for k in ("coalition", "learned", "learned-search", "planner",
                              "best_of_coalition_planner")},
           "wall_s_per_episode_after_compile": {
               k: float(np.mean([r[f"{k}_s"] for r in timed]))
               for k in ("learned-search", "planner", "coalition", "learned")},
           "timed_scenarios": [r["scenario"] for r in timed]}
    out["search_over_planner_wall"] = (out["wall_s_per_episode_after_compile"]["learned-search"]
                                      / out["wall_s_per_episode_after_compile"]["planner"])
    Path(args.out).write_text(json.dumps(out, indent=1))
    print(json.dumps(out["mean"]), json.dumps(out["wall_s_per_episode_after_compile"]))


if __name__ == "__main__":
    main()
