"""Training throughput: episodes/s and env-steps/s for E x S, compile time apart.

    python benchmarks/bench_train.py                  # full sizes (several minutes)
    python benchmarks/bench_train.py --quick          # small sizes (a smoke run)

Four parts, all in one run so ratios compare like with like:

0. ``update_floor``: for each ``S`` in ``--seeds``, the DDQN update alone (batch 300 on the
   2x64 tanh network, gradient, Adam and the target copy, on one fixed batch: no collection,
   no pool, no sampling), vmapped over ``S`` seeds in one ``lax.scan``: the floor of a
   seed-episode is ``G`` (``updates_per_round``) of these.
1. ``grid``: for each algorithm in ``--algos``, ``E`` in ``--envs`` and ``S`` in ``--seeds``,
   one compiled chunk of iterations from a fresh start (100-step episodes: the slowest phase
   of training), timed after its compile. Ratios are to the first algorithm's ``E = 1, S = 1``
   row, and each row's cost relative to the first algorithm at the same ``E`` and ``S``. At
   ``E = 1``, ``ratio_to_floor`` is the row's time per seed-episode over ``G`` floors at the
   same ``S`` (one program on the same cores).
2. ``protocol``: for every algorithm, the paper protocol (``--protocol-episodes`` at
   ``E = 1``, one seed) through the real host loop (CSV logs and checkpoints included), wall
   time including compile, next to the paper's Table 9 hours.
3. ``sweep``: for each ``S`` in ``--sweep-seeds``, ``S`` seeds of the protocol in one process
   through the host loop for ``--sweep-episodes`` episodes: seed-episodes per second (compile
   excluded), and the full protocol extrapolated linearly. Each ``S`` runs at every seed block
   of ``--sweep-blocks`` (``0`` = ``S``: all seeds in one vmapped program, the layout before
   canonical seed blocks), so ``cost_vs_one_block`` is the price of the canonical layout.
   ``--sweep-workers W`` adds, for the largest ``S``, ``python experiments/run.py sweep
   --workers W`` (pinned single-core processes, compile included). Both extrapolate to the
   full ``S``-seed protocol and to a 64-seed one (``--target-seeds``); episodes grow shorter
   as a run learns, so an extrapolation from the first episodes is an upper bound.

Writes ``--out`` (JSON) and prints a table.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from apaa_jax.env import paper_params
from apaa_jax.learners import replay_buffer as rb
from apaa_jax.training.config import TrainConfig
from apaa_jax.training.loop import run_training
from apaa_jax.training.make_train import make_train, seed_keys

PAPER_TABLE9_HOURS = {"ddqn": 2.75, "per": 3.77, "ppo": 0.74, "apaa": 0.5}
"""Training time per run in the paper's Table 9 (MATLAB, one CPU) [h]."""


def bench_chunk(config: TrainConfig, iterations: int) -> dict:
    train = make_train(config, paper_params())
    # Copied leaf by leaf: a fresh state's target network is its online network, one buffer
    # that a donation may not pass twice.
    rs = jax.tree.map(jnp.copy, jax.vmap(train.init)(seed_keys(config)))
    # The state is donated: at 64 seeds in one program the pools are gigabytes, which the call
    # would otherwise copy into its output, and this times one call.
    fn = jax.jit(jax.vmap(lambda r: train.chunk(r, iterations)), donate_argnums=0)
    t0 = time.perf_counter()
    compiled = fn.lower(rs).compile()
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    _, out = compiled(rs)
    jax.block_until_ready(out)
    run_s = time.perf_counter() - t0
    episodes = iterations * config.num_envs * config.num_seeds
    steps = float(np.asarray(out["metrics"].time).sum())
    updates = (iterations * config.rounds_per_iteration * config.dqn.updates_per_round
               * config.num_seeds)
    return {"envs": config.num_envs, "seeds": config.num_seeds, "iterations": iterations,
            "compile_s": compile_s, "run_s": run_s, "episodes_per_s": episodes / run_s,
            "env_steps_per_s": steps / run_s, "updates_per_s": updates / run_s}


def bench_update_floor(config: TrainConfig, rounds: int) -> dict:
    """``rounds x G`` DDQN updates on one fixed batch, vmapped over the config's seeds."""
    train = make_train(config, paper_params())
    dqn = train.agent
    learner = dqn.learner
    rs = jax.jit(jax.vmap(train.init))(seed_keys(config))
    batch = jax.jit(jax.vmap(lambda r: train.collect(r.agent, r.key, r.episodes)))(rs)
    pool = jax.jit(jax.vmap(dqn.store))(rs.agent, batch)
    n = rounds * learner.updates_per_round

    def updates(state):
        idx = rb.sample_indices(state.buffer, jax.random.PRNGKey(3), learner.batch_size)
        return jax.lax.scan(lambda s, _: (learner.update_on(s, idx), None), state, None,
                            length=n)[0]

    # Donated and chained (each call gets the last one's state), as in bench_chunk.
    pool = jax.tree.map(jnp.copy, pool)
    fn = jax.jit(jax.vmap(updates), donate_argnums=0).lower(pool).compile()
    pool = jax.block_until_ready(fn(pool))
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        pool = jax.block_until_ready(fn(pool))
        best = min(best, time.perf_counter() - t0)
    per_update = best / (n * config.num_seeds)
    return {"seeds": config.num_seeds, "updates_per_seed": n, "run_s": best,
            "ms_per_seed_update": per_update * 1e3,
            "ms_per_seed_episode": per_update * learner.updates_per_round * 1e3,
            "updates_per_round": learner.updates_per_round}


def bench_workers(algo: str, seeds: int, episodes: int, workers: int, tmp: Path) -> dict:
    """``experiments/run.py sweep --workers W`` as a user runs it; its ``summary.json``."""
    out = tmp / f"workers-{workers}-{seeds}"
    cmd = [sys.executable, str(Path(__file__).resolve().parent.parent / "experiments" / "run.py"),
           "sweep", "--algo", algo, "--seeds", str(seeds), "--workers", str(workers),
           "--episodes", str(episodes), "--out", str(out)]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    summ = json.loads((out / "summary.json").read_text())
    return {"wall_s": wall, "compile_s": summ["compile_s"], "run_s": wall - summ["compile_s"]}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--algos", nargs="+", default=["ddqn", "per", "ppo", "apaa", "apaa_overhead"],
                    help="apaa_overhead = APAA whose amendment is computed but never applied "
                    "(amend_after huge): the same trajectories as ddqn, so its cost ratio to ddqn "
                    "is the price of the TSM/APAM work alone")
    ap.add_argument("--envs", type=int, nargs="+", default=[1, 64, 1024])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 8])
    ap.add_argument("--episodes-per-cell", type=int, default=2048,
                    help="seed-episodes timed in each grid cell (at least one iteration per "
                    "seed)")
    ap.add_argument("--protocol-episodes", type=int, default=5000)
    ap.add_argument("--protocol-algos", nargs="+", default=["ddqn", "per", "ppo", "apaa"])
    ap.add_argument("--sweep-algo", default="ddqn")
    ap.add_argument("--sweep-seeds", type=int, nargs="+", default=[1, 8, 64])
    ap.add_argument("--sweep-episodes", type=int, default=300)
    ap.add_argument("--sweep-blocks", type=int, nargs="+", default=[1, 0],
                    help="seed_block values per sweep size; 0 = S (one block of every seed)")
    ap.add_argument("--sweep-workers", type=int, nargs="*", default=[2],
                    help="worker counts of 'sweep --workers W' for the largest --sweep-seeds")
    ap.add_argument("--target-seeds", type=int, default=64,
                    help="seeds of the sweep that the sweep rows extrapolate to")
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
        args.sweep_workers = []
        # One protocol run (the first learner): each is a whole training program to compile.
        args.protocol_algos = [a for a in args.protocol_algos if a in args.algos][:1] or args.algos[:1]

    floors = {}
    for s in args.seeds:
        rounds = max(2, args.episodes_per_cell // (4 * s))
        floors[s] = bench_update_floor(TrainConfig(num_seeds=s), rounds)
        print(f"update_floor S={s:>3}: {floors[s]['ms_per_seed_update']:.3f} ms per seed-update",
              flush=True)
    grid = []
    for algo in args.algos:
        for s in args.seeds:
            for e in args.envs:
                extra = {"algo": "apaa", "amend_after": 10**9} if algo == "apaa_overhead" else {"algo": algo}
                cfg = TrainConfig(num_envs=e, num_seeds=s, **extra)
                iters = max(1, args.episodes_per_cell // (e * s))
                grid.append({"algo": algo, **bench_chunk(cfg, iters)})
                r = grid[-1]
                if e == 1:
                    r["ms_per_seed_episode"] = 1e3 / r["episodes_per_s"]
                    r["ratio_to_floor"] = r["ms_per_seed_episode"] / floors[s]["ms_per_seed_episode"]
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
                              "workers": 1, "episodes_run": args.sweep_episodes, "wall_s": wall,
                              "compile_s": summ["compile_s"],
                              "seed_episodes_per_s": n * args.sweep_episodes / run_part,
                              "extrapolated_full_protocol_s": summ["compile_s"]
                              + run_part * args.protocol_episodes / args.sweep_episodes,
                              "extrapolated_target_sweep_s": summ["compile_s"]
                              + run_part * args.protocol_episodes / args.sweep_episodes
                              * args.target_seeds / n})
                print(f"sweep S={n} seed_block={block}: "
                      f"{sweep[-1]['seed_episodes_per_s']:.0f} seed-episodes/s", flush=True)
        n = max(args.sweep_seeds) if args.sweep_seeds else 0
        for w in args.sweep_workers if n else []:
            r = bench_workers(args.sweep_algo, n, args.sweep_episodes, w, Path(tmp))
            scale = args.protocol_episodes / args.sweep_episodes
            sweep.append({"algo": args.sweep_algo, "seeds": n, "seed_block": 1, "workers": w,
                          "episodes_run": args.sweep_episodes, "wall_s": r["wall_s"],
                          "compile_s": r["compile_s"],
                          "seed_episodes_per_s": n * args.sweep_episodes / r["run_s"],
                          "extrapolated_full_protocol_s": r["compile_s"] + r["run_s"] * scale,
                          "extrapolated_target_sweep_s": r["compile_s"]
                          + r["run_s"] * scale * args.target_seeds / n})
            print(f"sweep S={n} --workers {w}: {sweep[-1]['seed_episodes_per_s']:.0f} "
                  "seed-episodes/s", flush=True)
    first = sweep[0]["seed_episodes_per_s"]
    one_block = {r["seeds"]: r["seed_episodes_per_s"] for r in sweep if r["seed_block"] == r["seeds"]}
    for r in sweep:
        r["ratio_to_S1"] = r["seed_episodes_per_s"] / first
        if r["seeds"] in one_block and r["workers"] == 1:
            r["cost_vs_one_block"] = one_block[r["seeds"]] / r["seed_episodes_per_s"]

    print("\nupdate_floor (G = "
          f"{next(iter(floors.values()))['updates_per_round'] if floors else '?'} updates per "
          "seed-episode):")
    for f in floors.values():
        print(f"  S={f['seeds']:>3}: {f['ms_per_seed_update']:.3f} ms per seed-update, "
              f"{f['ms_per_seed_episode']:.3f} ms per seed-episode")
    print()
    cost = "cost_vs_" + args.algos[0]
    print(f"{'algo':>5} {'E':>6} {'S':>4} {'episodes/s':>11} {'env-steps/s':>12} {'updates/s':>10} "
          f"{'compile s':>10} {'x first':>8} {'cost/' + args.algos[0]:>10} {'/floor':>7}")
    for r in grid:
        print(f"{r['algo']:>5} {r['envs']:>6} {r['seeds']:>4} {r['episodes_per_s']:>11.1f} "
              f"{r['env_steps_per_s']:>12,.0f} {r['updates_per_s']:>10,.0f} {r['compile_s']:>10.1f} "
              f"{r['ratio_to_first_E1_S1']:>8.1f} {r[cost]:>10.2f} "
              f"{r.get('ratio_to_floor', float('nan')):>7.2f}")
    print(f"\npaper protocol ({args.protocol_episodes} episodes, E=1, one seed; Table 9):")
    print(f"{'algo':>5} {'wall s':>8} {'compile s':>10} {'paper h':>8} {'x paper':>8}")
    for r in protocol:
        print(f"{r['algo']:>5} {r['wall_s']:>8.1f} {r['compile_s']:>10.1f} "
              f"{r['paper_table9_h'] or float('nan'):>8.2f} {r['speedup_vs_paper'] or float('nan'):>8.0f}")
    print(f"\nsweep throughput ({args.sweep_algo}, E=1, one process; B = seed block):")
    print(f"{'S':>4} {'B':>4} {'W':>3} {'seed-episodes/s':>16} {'x first':>8} {'cost/B=S':>9} "
          f"{'full protocol (extrap.)':>24} {f'{args.target_seeds} seeds (extrap.)':>20}")
    for r in sweep:
        print(f"{r['seeds']:>4} {r['seed_block']:>4} {r['workers']:>3} "
              f"{r['seed_episodes_per_s']:>16.0f} "
              f"{r['ratio_to_S1']:>8.2f} {r.get('cost_vs_one_block', float('nan')):>9.2f} "
              f"{r['extrapolated_full_protocol_s'] / 60:>20.1f} min "
              f"{r['extrapolated_target_sweep_s'] / 60:>16.1f} min")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    result = {"machine": platform.platform(), "jax": jax.__version__,
              "cpus": __import__("os").cpu_count(), "update_floor": list(floors.values()),
              "grid": grid, "protocol": protocol,
              "sweep": sweep}
    out.write_text(json.dumps(result, indent=1))
    print(f"wrote {out}")
    return result


if __name__ == "__main__":
    main()
