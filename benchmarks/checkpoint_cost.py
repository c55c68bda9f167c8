"""What a sweep worker's checkpoints cost: one worker's share of a sweep, timed save by save.

    python benchmarks/checkpoint_cost.py [--seeds 32] [--episodes 1000]
                                         [--out benchmarks/results/checkpoint_cost.json]

Trains ``--seeds`` DDQN seeds of the paper protocol in this process, pinned to one core with
XLA on one thread (as a ``sweep`` worker runs), and times every
:meth:`~apaa_jax.training.checkpoint.Checkpointer.save` of the run (one per chunk of
``eval_every`` episodes: the whole state, replay pools included).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=32)
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--out", default="benchmarks/results/checkpoint_cost.json")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    from apaa_jax.training.numerics import SINGLE_THREAD_FLAGS

    os.environ["XLA_FLAGS"] = " ".join([os.environ.get("XLA_FLAGS", ""), *SINGLE_THREAD_FLAGS])
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    from apaa_jax.cli.run import main as cli
    from apaa_jax.training import checkpoint

    spent, save = [], checkpoint.Checkpointer.save

    def timed(self, step, state):
        t0 = time.perf_counter()
        save(self, step, state)
        spent.append(time.perf_counter() - t0)

    checkpoint.Checkpointer.save = timed
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        cli(["train", "--algo", "ddqn", "--seeds", str(args.seeds), "--episodes",
             str(args.episodes), "--out", str(Path(tmp) / "run"), "--no-progress"])
        wall = time.perf_counter() - t0
        size = sum(f.stat().st_size for f in (Path(tmp) / "run" / "checkpoints").rglob("*")
                   if f.is_file())
    from apaa_jax.training.provenance import provenance

    out = {"benchmark": "checkpoint_cost", "seeds": args.seeds, "episodes": args.episodes,
           "cpu_model": provenance()["cpu_model"], "wall_s": wall, "saves": len(spent), "save_s": spent,
           "save_s_total": sum(spent), "save_s_mean": sum(spent) / max(len(spent), 1),
           "checkpoint_bytes_on_disk": size}
    print(f"{len(spent)} saves of {args.seeds} seeds: {out['save_s_mean']:.2f} s each, "
          f"{sum(spent):.1f} s of a {wall:.1f} s run")
    Path(args.out).write_text(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
