"""Environment steps per second (one step = every AUV moves once), random actions.

    python benchmarks/bench_env.py [--sizes 1 4096] [--steps 100] [--out benchmarks/results/env.json]

Each size runs a ``lax.scan`` of ``--steps`` steps over ``E`` vmapped paper-scenario episodes
after one compile (timed apart). The single-env figure is also the baseline the batched ones
are compared with, in the same run.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import jax

from apaa_jax.env import NUM_ACTIONS, paper_params, reset, step


def make_run(params, num_envs: int, num_steps: int):
    def run(key):
        _, state = jax.vmap(lambda k: reset(k, params))(jax.random.split(key, num_envs))

        def body(s, k):
            a = jax.random.randint(k, (num_envs, params.num_auvs), 0, NUM_ACTIONS)
            _, s, r, _, _ = jax.vmap(lambda st, ac: step(None, st, ac, params))(s, a)
            return s, r.sum()

        s, r = jax.lax.scan(body, state, jax.random.split(key, num_steps))
        return s.metrics.tcr.sum() + r.sum()

    return jax.jit(run)


def bench(num_envs: int, num_steps: int, repeats: int) -> dict:
    run = make_run(paper_params(), num_envs, num_steps)
    t0 = time.perf_counter()
    run(jax.random.PRNGKey(0)).block_until_ready()
    compile_s = time.perf_counter() - t0
    best = float("inf")
    for r in range(repeats):
        t0 = time.perf_counter()
        run(jax.random.PRNGKey(r + 1)).block_until_ready()
        best = min(best, time.perf_counter() - t0)
    return {"envs": num_envs, "steps": num_steps, "compile_s": compile_s, "run_s": best,
            "env_steps_per_s": num_envs * num_steps / best}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 4096])
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default="benchmarks/results/env.json")
    args = ap.parse_args()
    rows = [bench(e, args.steps, args.repeats) for e in args.sizes]
    base = rows[0]["env_steps_per_s"]
    print(f"{'E':>7} {'compile s':>10} {'run s':>9} {'env-steps/s':>13} {'x E=' + str(rows[0]['envs']):>8}")
    for r in rows:
        r["ratio_to_first"] = r["env_steps_per_s"] / base
        print(f"{r['envs']:>7} {r['compile_s']:>10.2f} {r['run_s']:>9.4f} {r['env_steps_per_s']:>13,.0f}"
              f" {r['ratio_to_first']:>8.1f}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"machine": platform.platform(), "jax": jax.__version__,
                               "devices": str(jax.devices()), "rows": rows}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
