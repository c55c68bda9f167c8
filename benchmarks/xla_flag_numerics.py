"""Whether an XLA flag changes training results: a hash of every number a short run makes.

    python benchmarks/xla_flag_numerics.py [--flags --xla_cpu_experimental_ynn_fusion_type=dot]
        [--episodes 120] [--seeds 2] [--out benchmarks/results/xla_flag_numerics.json]

For each learner, one ``make_train`` chunk of ``--episodes`` iterations (E = 1) over
``--seeds`` seeds on the paper scenario, run twice in child processes: with ``XLA_FLAGS`` as
given to this script, and with ``--flags`` appended. Each child hashes (SHA-256) every leaf
of the final agent state and of the chunk's outputs, and reports the last episode's TCR per
seed. Equal hashes mean bit-identical training under the flag; XLA reads its flags once per
process, hence the children.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

from bench_env import NO_YNN_REDUCE

from apaa_jax.reports.files import write_json

ALGOS = ("ddqn", "apaa", "per", "ppo")

CHILD = """
import hashlib, json, sys
import jax, numpy as np
from apaa_jax.env import paper_params
from apaa_jax.training.config import TrainConfig
from apaa_jax.training.make_train import make_train, seed_keys
episodes, seeds, algos = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3:]
out = {}
for algo in algos:
    cfg = TrainConfig(algo=algo, num_seeds=seeds, episodes=episodes)
    train = make_train(cfg, paper_params())
    rs = jax.jit(jax.vmap(train.init))(seed_keys(cfg))
    rs, o = jax.jit(jax.vmap(lambda r: train.chunk(r, episodes)))(rs)
    leaves = jax.tree.leaves((rs.agent, o))
    digest = hashlib.sha256(b"".join(np.asarray(x).tobytes() for x in leaves)).hexdigest()
    out[algo] = {"sha256": digest,
                 "last_tcr": np.asarray(o["metrics"].tcr)[:, -1].tolist()}
print(json.dumps(out))
"""


def run_child(xla_flags: str, episodes: int, seeds: int) -> dict:
    env = dict(os.environ, XLA_FLAGS=xla_flags)
    res = subprocess.run([sys.executable, "-c", CHILD, str(episodes), str(seeds), *ALGOS], env=env,
                         check=True, capture_output=True, text=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flags", default=NO_YNN_REDUCE)
    ap.add_argument("--episodes", type=int, default=120)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--out", default="benchmarks/results/xla_flag_numerics.json")
    args = ap.parse_args(argv)
    base_flags = os.environ.get("XLA_FLAGS", "")
    runs = {"default": run_child(base_flags, args.episodes, args.seeds),
            "flagged": run_child(f"{base_flags} {args.flags}".strip(), args.episodes, args.seeds)}
    rows = []
    print(f"{'algo':>5} {'bit-identical':>13}  last-episode TCR per seed (default | flagged)")
    for algo in ALGOS:
        a, b = runs["default"][algo], runs["flagged"][algo]
        same = a["sha256"] == b["sha256"]
        rows.append({"algo": algo, "bit_identical": same, "default": a, "flagged": b})
        print(f"{algo:>5} {str(same):>13}  {a['last_tcr']} | {b['last_tcr']}")
    result = {"command": "python benchmarks/xla_flag_numerics.py", "flags": args.flags,
              "base_xla_flags": base_flags, "episodes": args.episodes, "seeds": args.seeds,
              "rows": rows}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_json(out, result)
    print(f"wrote {out}")
    return result


if __name__ == "__main__":
    main()
