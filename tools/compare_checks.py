"""Three checks that docs/results.md states about a ``compare`` run, from its run folders.

    python tools/compare_checks.py DIR [--out docs/results/compare_checks.json]

``DIR`` is the ``--out`` folder of ``python experiments/run.py compare`` (its ``ddqn``,
``per``, ``ppo`` and ``apaa`` run folders). Curves are the seed mean of each episode's TCR,
smoothed by the 50-episode trailing mean of the report's figures.

1. ``per_over_ddqn``: the share of episodes, up to 2000 and after, where PER's curve is above
   DDQN's (the paper says PER's advantage shows after 2000 iterations).
2. ``apaa_at_equal_wall_time``: on a grid of 400 wall-clock points across APAA's run, where
   APAA's curve (against the run's wall clock, as in Fig. 7 against wall time) is above every
   other learner's; the grid points where it is not are listed.
3. ``apaa_eval``: per seed, the mean of APAA's last 4 greedy evaluations (TCR, task reward,
   collisions): median, least and largest, and how many seeds had no collision.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from apaa_jax.analysis.curves import moving_average, seed_curves, wall_at  # noqa: E402
from apaa_jax.training.metrics_log import read_csv  # noqa: E402

WINDOW = 50
"""Episodes of the trailing mean, as in the report's figures."""
SPLIT = 2000
"""The paper's 'after 2000 iterations'."""
GRID = 400
"""Wall-clock points of the equal-time check."""
LAST_EVALS = 4
"""Greedy evaluations per seed averaged, as in Table 10."""


def curve(run: Path):
    episodes, curves = seed_curves(read_csv(run / "metrics.csv"), "tcr")
    return episodes, moving_average(curves.mean(axis=0), WINDOW)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", type=Path)
    ap.add_argument("--out", default="docs/results/compare_checks.json")
    args = ap.parse_args(argv)
    runs = {a: args.dir / a for a in ("ddqn", "per", "ppo", "apaa")}
    curves = {a: curve(p) for a, p in runs.items()}

    ep, per = curves["per"]
    _, ddqn = curves["ddqn"]
    early, late = ep <= SPLIT, ep > SPLIT
    per_over = {"early_share": float(np.mean(per[early] > ddqn[early])),
                "late_share": float(np.mean(per[late] > ddqn[late])), "split_episode": SPLIT}

    walls = {}
    for a, p in runs.items():
        t = json.loads((p / "summary.json").read_text())["timeline"]
        walls[a] = wall_at(curves[a][0], t["episode"], t["wall_s"])
    grid = np.linspace(walls["apaa"][0], walls["apaa"][-1], GRID)
    at = {a: np.interp(grid, walls[a], curves[a][1], right=np.nan) for a in runs}
    others = np.nanmax(np.stack([at[a] for a in runs if a != "apaa"]), axis=0)
    below = [float(w) for w, x, y in zip(grid, at["apaa"], others) if not x > y]
    equal_time = {"grid_points": GRID, "apaa_above_all": GRID - len(below),
                  "not_above_at_wall_s": below}

    ev = read_csv(runs["apaa"] / "eval.csv")
    per_seed = {}
    for col in ("tcr", "task_reward", "collisions"):
        eps, c = seed_curves(ev, col)
        per_seed[col] = c[:, -LAST_EVALS:].mean(axis=1)
    apaa_eval = {col: {"median": float(np.median(v)), "min": float(v.min()), "max": float(v.max()),
                       "per_seed": [float(x) for x in v]} for col, v in per_seed.items()}
    apaa_eval["seeds_without_collision"] = int(np.sum(per_seed["collisions"] == 0))
    apaa_eval["seeds"] = int(len(per_seed["tcr"]))

    out = {"command": f"python tools/compare_checks.py DIR --out {args.out}",
           "source": "the --out folder of the compare run of docs/results/compare_results.json",
           "per_over_ddqn": per_over, "apaa_at_equal_wall_time": equal_time,
           "apaa_eval": apaa_eval}
    Path(args.out).write_text(json.dumps(out, indent=1))
    print(json.dumps({k: v for k, v in out.items() if k != "apaa_eval"}, indent=1))
    print({c: (round(v["median"], 1), round(v["min"], 1), round(v["max"], 1))
           for c, v in apaa_eval.items() if isinstance(v, dict)},
          apaa_eval["seeds_without_collision"])
    return out


if __name__ == "__main__":
    main()
