"""The floor on one scenario: the uniform random policy over many episodes.

    python benchmarks/random_floor.py --scenario paper --episodes 1000 \
        --out docs/results/random_floor.json

Episode ``i`` uses ``fold_in(PRNGKey(--seed), i)``. Writes the mean of every episode metric
with its 95 % interval, clipped to what is possible (``apaa_jax.analysis.intervals``), and
prints them. The allocators are deterministic and need one episode; the random policy does
not, so the results pages quote this file for their ``random`` row.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax
import numpy as np

from apaa_jax.analysis.intervals import feasible_range, summarize
from apaa_jax.env.scenario_io import resolve_scenario
from apaa_jax.env.trajectory import METRIC_NAMES
from apaa_jax.play.evaluation import max_task_reward
from apaa_jax.play.rollout import rollout
from apaa_jax.policies import random_policy
from apaa_jax.reports.files import write_json


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper", help="'paper', 'paper-eddies-K' (its eddies "
                    "redrawn, docs/model.md) or a scenario JSON file")
    ap.add_argument("--episodes", type=int, default=1000, help="episodes to play (>= 1)")
    ap.add_argument("--seed", type=int, default=0, help="base key of the episode keys")
    ap.add_argument("--out", default=None, help="JSON file to write (optional)")
    args = ap.parse_args(argv)
    if args.episodes < 1:
        ap.error(f"--episodes must be >= 1, got {args.episodes}")
    params = resolve_scenario(args.scenario)
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(args.seed), i))(
        np.arange(args.episodes))
    play = jax.jit(jax.vmap(lambda k: rollout(k, params, random_policy)[1].metrics))
    metrics = play(keys)
    bounds = {"max_task_reward": float(max_task_reward(params)),
              "horizon": float(params.max_steps * params.dt), "num_targets": params.num_targets}
    stats = {}
    for name in METRIC_NAMES:
        low, high = feasible_range(name, **bounds)
        stats[name] = summarize(np.asarray(getattr(metrics, name)), low, high)
        s = stats[name]
        print(f"{name:>12}: {s['mean']:10.2f}  [{s['lo']:.2f}, {s['hi']:.2f}]  n={s['n']}")
    result = {"settings": {"command": "random_floor", **vars(args)}, "policy": "random",
              "metrics": stats}
    if args.out:
        out = Path(args.out)
        if out.exists():
            raise SystemExit(f"{out} exists; remove it first")
        out.parent.mkdir(parents=True, exist_ok=True)
        write_json(out, result)
        print(f"wrote {out}")
    return result


if __name__ == "__main__":
    main()
