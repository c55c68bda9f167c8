"""``learned-search`` with its AUV loop compiled (``lax.fori_loop``) against the unrolled
Python loop it replaced (``planning/improve.py`` at commit 0400f4e, read with ``git show``):
the same task reward per scenario, and the seconds to build and play one evaluation.

    python benchmarks/bench_search_loop.py --scenarios 8 --out docs/generalization/search_loop.json

Prints a table and writes JSON; the comparison is a ratio within the same run.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OLD_COMMIT = "0400f4e"
SIZES = ((2, 3), (3, 5), (4, 8))


def _old_module():
    src = subprocess.run(["git", "show", f"{OLD_COMMIT}:apaa_jax/planning/improve.py"], cwd=ROOT,
                         capture_output=True, text=True, check=True).stdout
    path = Path(tempfile.mkdtemp()) / "improve_unrolled.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("improve_unrolled", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", type=int, default=8)
    ap.add_argument("--budget", type=int, default=3)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)

    import jax
    import numpy as np

    from apaa_jax.env.entities import entity_observation
    from apaa_jax.named_policies import PRETRAINED_DIRS
    from apaa_jax.planning import improve as new
    from apaa_jax.play.evaluation import evaluate_batch, evaluation_scenarios
    from apaa_jax.training.generalist import network_policy, size_template
    from apaa_jax.training.generalist_loop import load_generalist

    old = _old_module()
    _, network, net = load_generalist(PRETRAINED_DIRS["learned"])

    def policy(mod):
        def candidates(s, p):
            return mod.top_candidates(network.apply(net, entity_observation(s, p))[0],
                                      args.budget)
        return mod.improved_policy(candidates, network_policy(network, net, "macro"))

    rows = []
    for n_u, n_m in SIZES:
        batch = evaluation_scenarios(size_template(n_u, n_m), args.scenarios, args.seed)
        row = {"size": f"{n_u}x{n_m}"}
        rewards = {}
        for name, mod in (("unrolled", old), ("fori_loop", new)):
            t = time.perf_counter()
            m = jax.jit(lambda b, mod=mod: evaluate_batch(policy(mod), b))(batch)
            rewards[name] = np.asarray(m.task_reward)
            row[f"{name}_s"] = round(time.perf_counter() - t, 2)
        row["bit_equal"] = bool(np.array_equal(rewards["unrolled"], rewards["fori_loop"]))
        row["max_abs_diff"] = float(np.max(np.abs(rewards["unrolled"] - rewards["fori_loop"])))
        row["speedup"] = round(row["unrolled_s"] / row["fori_loop_s"], 2)
        rows.append(row)
        print(f"{row['size']:>5} | unrolled {row['unrolled_s']:6.1f} s | fori_loop "
              f"{row['fori_loop_s']:6.1f} s | x{row['speedup']:.2f} | bit-equal {row['bit_equal']}",
              flush=True)
    out = {"command": "python benchmarks/bench_search_loop.py " + " ".join(argv or sys.argv[1:]),
           "machine": platform.processor() or platform.machine(), "jax": jax.__version__,
           "scenarios": args.scenarios, "budget": args.budget, "seed": args.seed,
           "old_commit": OLD_COMMIT, "rows": rows,
           "note": "seconds to build (trace + compile) and play one evaluation of the batch, "
                   "XLA's default optimisation; the same task reward per scenario is exact"}
    if args.out:
        args.out.write_text(json.dumps(out, indent=1) + "\n")
    return 0 if all(r["bit_equal"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
