"""Per-episode logs of each paper learner's short run, as the trainer before the unified
host loop wrote them (commit 003ab51): the test that the unified loop changed no number.

Written in a checkout of 003ab51 with the test suite's cheap compiler tier (tests/conftest.py),
so the test compares in the suite's own process::

    JAX_DISABLE_MOST_OPTIMIZATIONS=1 XLA_FLAGS=--xla_cpu_use_fusion_emitters=false \
        python make_paper_golden.py tests/data/paper_golden.json
"""
import json
import sys
import tempfile
from pathlib import Path

from apaa_jax.env import load_scenario
from apaa_jax.training.config import TrainConfig
from apaa_jax.training.loop import run_training
from apaa_jax.training.provenance import provenance
from tests.tiny import tiny_scenario

out = {"made_by": "tests/data/paper_golden.json: python tests/make_paper_golden.py at 003ab51",
       "provenance": provenance(), "runs": {}}
with tempfile.TemporaryDirectory() as d:
    params = load_scenario(tiny_scenario(Path(d) / "tiny.json"))
    for algo in ("ddqn", "per", "ppo", "apaa"):
        cfg = TrainConfig(algo=algo, episodes=16, num_envs=4, num_seeds=2, eval_every=8,
                          batch_size=16, buffer_size=256, hidden=16, amend_after=2)
        r = run_training(cfg, params, Path(d) / algo, progress=False, log=lambda *a: None)
        out["runs"][algo] = {"config": cfg.to_dict(),
                             "metrics.csv": (Path(d) / algo / "metrics.csv").read_text(),
                             "eval.csv": (Path(d) / algo / "eval.csv").read_text()}
Path(sys.argv[1]).write_text(json.dumps(out, indent=1))
