"""Training throughput: episodes/s and env-steps/s for E x S, compile time apart.

    python benchmarks/bench_train.py                  # full sizes (several minutes)
    python benchmarks/bench_train.py --quick          # small sizes (a smoke run)

Three parts, all in one run so ratios compare like with like:

1. ``grid``: for each algorithm in ``--algos``, ``E`` in ``--envs`` and ``S`` in ``--seeds``,
   one compiled chunk of iterations from a fresh start (100-step episodes: the slowest phase
   of training), timed after its compile. Ratios are to the first algorithm's ``E = 1, S = 1``
   row, and each row's cost relative to the first algorithm at the same ``E`` and ``S``.
2. ``protocol``: for every algorithm, the paper protocol (``--protocol-episodes`` at
   ``E = 1``, one seed) through the real host loop (CSV logs and checkpoints included), wall
   time including compile, next to the paper's Table 9 hours.
3. ``sweep``: for each ``S`` in ``--sweep-seeds``, ``S`` seeds of the protocol in one process
   through the host loop for ``--sweep-episodes`` episodes: seed-episodes per second (compile
   excluded), and the full protocol extrapolated linearly. Each ``S`` runs at every seed block
   of ``--sweep-blocks`` (``0`` = ``S``: all seeds in one vmapped program, the layout before
   canonical seed blocks), so ``cost_vs_one_block`` is the price of the canonical layout.

Writes ``--out`` (JSON) and prints a table.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

from apaa_jax.env import paper_params
from apaa_jax.training.config import TrainConfig
from apaa_jax.training.loop import run_training
from apaa_jax.training.make_train import make_train, seed_keys

PAPER_TABLE9_HOURS = {"ddqn": 2.75, "per": 3.77, "ppo": 0.74, "apaa": 0.5}
"""Training time per run in the paper's Table 9 (MATLAB, one CPU) [h]."""


def bench_chunk(config: TrainConfig, iterations: int) -> dict:
    train = make_train(config, paper_params())
    rs = jax.vmap(train.init)(seed_keys(config))
    fn = jax.jit(jax.vmap(lambda r: train.chunk(r, iterations)))
    t0 = time.perf_counter()
    compiled = fn.lower(rs).compile()
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    _, out = compiled(rs)
    jax.block_until_ready(out)
    run_s = time.perf_counter() - t0
    episodes = iterations * config.num_envs * config.num_seeds
    steps = float(np.asarray(out["metrics"].time).sum())
    updates = iterations * config.rounds_per_iteration * config.updates_per_round * config.num_seeds
    return {"envs": config.num_envs, "seeds": config.num_seeds, "iterations": iterations,
            "compile_s": compile_s, "run_s": run_s, "episodes_per_s": episodes / run_s,
            "env_steps_per_s": steps / run_s, "updates_per_s": updates / run_s}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--algos", nargs="+", default=["ddqn", "per", "ppo", "apaa", "apaa_overhead"],
                    help="apaa_overhead = APAA whose amendment is computed but never applied "
                    "(amend_after huge): the same trajectories as ddqn, so its cost ratio to ddqn "
                    "is the price of the TSM/APAM work alone")
    ap.add_argument("--envs", type=int, nargs="+", default=[1, 64, 1024])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 8])
    ap.add_argument("--episodes-per-cell", type=int, default=2048,
                    help="episodes per seed timed in each grid cell (at least one iteration)")
    ap.add_argument("--protocol-episodes", type=int, default=5000)
    ap.add_argument("--protocol-algos", nargs="+", default=["ddqn", "per", "ppo", "apaa"])
    ap.add_argument("--sweep-algo", default="ddqn")
    ap.add_argument("--sweep-seeds", type=int, nargs="+", default=[1, 8, 64])
    ap.add_argument("--sweep-episodes", type=int, default=300)
    ap.add_argument("--sweep-blocks", type=int, nargs="+", default=[1, 0],
                    help="seed_block values per sweep size; 0 = S (one block of every seed)")
    ap.add_argument("--quick", action="store_true", help="tiny sizes, for tests")
    ap.add_argument("--out", default="benchmarks/results/train.json")
    args = ap.parse_args(argv)
    if args.quick:
        # One E and a sweep as long as the protocol run: the sweep's S = 1 run is then the
        # protocol's program, compiled once (the smoke test pays for compiles, not runs).
        args.envs, args.seeds = [1], [1]
        args.episodes_per_cell, args.protocol_episodes = 8, 20
        args.sweep_seeds, args.sweep_episodes = [1, 2], 20
        args.sweep_blocks = [1, 0]
        args.protocol_algos = [a for a in args.protocol_algos if a in args.algos] or args.algos[:1]

    grid = []
    for algo in args.algos:
        for s in args.seeds:
            for e in args.envs:
                extra = {"algo": "apaa", "amend_after": 10**9} if algo == "apaa_overhead" else {"algo": algo}
                cfg = TrainConfig(num_envs=e, num_seeds=s, **extra)
                iters = max(1, args.episodes_per_cell // e)
                grid.append({"algo": algo, **bench_chunk(cfg, iters)})
                r = grid[-1]
                print(f"{algo:>5} E={e:>5} S={s:>3}: {r['episodes_per_s']:>9.1f} episodes/s "
                      f"{r['env_steps_per_s']:>11,.0f} env-steps/s  compile {r['compile_s']:.1f} s",
                      flush=True)
    base = grid[0]["episodes_per_s"]
    first = {(r["envs"], r["seeds"]): r for r in grid if r["algo"] == args.algos[0]}
    for r in grid:
        r["ratio_to_first_E1_S1"] = r["episodes_per_s"] / base
        ref = first[(r["envs"], r["seeds"])]
        r["cost_vs_" + args.algos[0]] = ref["episodes_per_s"] / r["episodes_per_s"]

    quiet = lambda *_: None  # noqa: E731
    protocol, sweep = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for algo in args.protocol_algos:
            cfg = TrainConfig(algo=algo, episodes=args.protocol_episodes)
            t0 = time.perf_counter()
            summ = run_training(cfg, paper_params(), Path(tmp) / f"protocol-{algo}", progress=False,
                                log=quiet).summary
            wall = time.perf_counter() - t0
            hours = PAPER_TABLE9_HOURS.get(algo)
            protocol.append({"algo": algo, "episodes": args.protocol_episodes, "wall_s": wall,
                             "compile_s": summ["compile_s"], "paper_table9_h": hours,
                             "speedup_vs_paper": hours * 3600 / wall if hours else None})
            print(f"protocol {algo}: {wall:.1f} s (paper {hours} h)", flush=True)
        for n in args.sweep_seeds:
            for block in dict.fromkeys(b or n for b in args.sweep_blocks):
                cfg = TrainConfig(algo=args.sweep_algo, episodes=args.sweep_episodes, num_seeds=n,
                                  seed_block=block)
                t0 = time.perf_counter()
                summ = run_training(cfg, paper_params(), Path(tmp) / f"sweep-{n}-{block}",
                                    progress=False, log=quiet).summary
                wall = time.perf_counter() - t0
                run_part = wall - summ["compile_s"]
                sweep.append({"algo": args.sweep_algo, "seeds": n, "seed_block": block,
                              "episodes_run": args.sweep_episodes, "wall_s": wall,
                              "compile_s": summ["compile_s"],
                              "seed_episodes_per_s": n * args.sweep_episodes / run_part,
                              "extrapolated_full_protocol_s": summ["compile_s"]
                              + run_part * args.protocol_episodes / args.sweep_episodes})
                print(f"sweep S={n} seed_block={block}: "
                      f"{sweep[-1]['seed_episodes_per_s']:.0f} seed-episodes/s", flush=True)
    first = sweep[0]["seed_episodes_per_s"]
    one_block = {r["seeds"]: r["seed_episodes_per_s"] for r in sweep if r["seed_block"] == r["seeds"]}
    for r in sweep:
        r["ratio_to_S1"] = r["seed_episodes_per_s"] / first
        if r["seeds"] in one_block:
            r["cost_vs_one_block"] = one_block[r["seeds"]] / r["seed_episodes_per_s"]

    print()
    cost = "cost_vs_" + args.algos[0]
    print(f"{'algo':>5} {'E':>6} {'S':>4} {'episodes/s':>11} {'env-steps/s':>12} {'updates/s':>10} "
          f"{'compile s':>10} {'x first':>8} {'cost/' + args.algos[0]:>10}")
    for r in grid:
        print(f"{r['algo']:>5} {r['envs']:>6} {r['seeds']:>4} {r['episodes_per_s']:>11.1f} "
              f"{r['env_steps_per_s']:>12,.0f} {r['updates_per_s']:>10,.0f} {r['compile_s']:>10.1f} "
              f"{r['ratio_to_first_E1_S1']:>8.1f} {r[cost]:>10.2f}")
    print(f"\npaper protocol ({args.protocol_episodes} episodes, E=1, one seed; Table 9):")
    print(f"{'algo':>5} {'wall s':>8} {'compile s':>10} {'paper h':>8} {'x paper':>8}")
    for r in protocol:
        print(f"{r['algo']:>5} {r['wall_s']:>8.1f} {r['compile_s']:>10.1f} "
              f"{r['paper_table9_h'] or float('nan'):>8.2f} {r['speedup_vs_paper'] or float('nan'):>8.0f}")
    print(f"\nsweep throughput ({args.sweep_algo}, E=1, one process; B = seed block):")
    print(f"{'S':>4} {'B':>4} {'seed-episodes/s':>16} {'x first':>8} {'cost/B=S':>9} "
          f"{'full protocol (extrap.)':>24}")
    for r in sweep:
        print(f"{r['seeds']:>4} {r['seed_block']:>4} {r['seed_episodes_per_s']:>16.0f} "
              f"{r['ratio_to_S1']:>8.2f} {r.get('cost_vs_one_block', float('nan')):>9.2f} "
              f"{r['extrapolated_full_protocol_s'] / 60:>20.1f} min")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    result = {"machine": platform.platform(), "jax": jax.__version__,
              "cpus": __import__("os").cpu_count(), "grid": grid, "protocol": protocol,
              "sweep": sweep}
    out.write_text(json.dumps(result, indent=1))
    print(f"wrote {out}")
    return result


if __name__ == "__main__":
    main()
