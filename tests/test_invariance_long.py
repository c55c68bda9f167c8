"""Seed-level invariance at real run lengths, on the paper scenario, bit for bit; and the main
job with its progress bar on and off.

One long test per learner (DDQN and APAA 1000 episodes, PER and PPO 500): three runs of one
learner, compared on every ``metrics.csv`` and ``eval.csv`` number of the seeds they share:

- ``sweep``: seeds 0-1 together;
- ``alone``: seed 1 alone;
- ``extended``: seed 1 alone, trained to half the length, then extended by a resume (PER's
  beta horizon fixed to the full length from the start, as docs/training.md asks).

The multi-process path (a two-worker ``sweep`` extended by ``sweep --resume``) is checked at
test size by ``test_sweep.py``: at real length it doubled DDQN's test (94 s against 46 s in
fresh-clone suite runs, 2026-12-24, AMD EPYC) for what the lone seed here already shows, so
every learner here extends in one process. Short chaotic runs agree by luck more often than long ones;
at these lengths a one-ulp difference has had time to grow into a different run (it did, at
episode 57 to 211, before seed blocks). Every run evaluates every 250 episodes, so the three
share one compiled chunk: a test of this file costs its episodes and two compiles. Another
chunk length is the progress-bar test below (25 against 250 episodes a call) and the
``eval-period`` cell of ``benchmarks/bench_reproducibility.py``.

Built as users build them: under the suite's cheap compile tier (tests/conftest.py) DDQN's
seed 1 parted from its sweep twin at episode 671 (2026-12-24, AMD EPYC, with the sweep at
seeds 0-2 and the lone run at 500 episodes a chunk), so the invariance is stated for XLA's
default optimisation, the one users get.
"""

from __future__ import annotations

import csv
import os

import jax
import numpy as np
import pytest

from apaa_jax.env import paper_params
from apaa_jax.training.config import TrainConfig
from apaa_jax.training.loop import run_training
from tests.conftest import CHEAP_XLA_FLAGS

LENGTH = {"ddqn": 1000, "apaa": 1000, "per": 500, "ppo": 500}


def _rows(path, seed_shift=0):
    """``{(seed, episode): row}`` of a log, the seed column shifted to global seed indices."""
    with open(path, newline="") as f:
        return {(int(r["seed"]) + seed_shift, int(r["episode"])): r for r in csv.DictReader(f)}


def _assert_shared_rows_equal(a: dict, b: dict, expect: int):
    shared = sorted(set(a) & set(b))
    assert len(shared) == expect, (len(shared), expect)
    for k in shared:
        ra, rb = dict(a[k]), dict(b[k])
        ra.pop("seed"), rb.pop("seed")
        assert ra == rb, (k, ra, rb)


def _train(out, algo, episodes, **changes):
    cfg = TrainConfig(algo=algo, episodes=episodes, **changes)
    run_training(cfg, paper_params(), out, progress=False, log=lambda *a: None)
    return out


@pytest.mark.full_optimization
@pytest.mark.parametrize("algo", list(LENGTH))
def test_seed_is_the_same_run_alone_in_sweeps_and_extended(tmp_path, algo):
    # Built as users build it: no cheap tier here.
    assert not jax.config.read("jax_disable_most_optimizations")
    assert CHEAP_XLA_FLAGS not in os.environ.get("XLA_FLAGS", "")
    n = LENGTH[algo]
    sweep = _train(tmp_path / "sweep", algo, n, num_seeds=2, eval_every=250)
    alone = _train(tmp_path / "alone", algo, n, num_seeds=1, seed_offset=1, eval_every=250)
    ext = tmp_path / "ext"
    # PER anneals beta over per_beta_episodes (0: the run's episodes): a run meant to be
    # extended to n fixes that horizon from its start (other learners ignore the field).
    _train(ext, algo, n // 2, num_seeds=1, seed_offset=1, eval_every=250, per_beta_episodes=n)
    cfg = TrainConfig(algo=algo, episodes=n, num_seeds=1, seed_offset=1, eval_every=250,
                      per_beta_episodes=n)
    run_training(cfg, paper_params(), ext, resume=True, progress=False, log=lambda *a: None)

    # The logs' seed column is the run's own seed index (0 for a run's first seed).
    runs = (("sweep", sweep, 0), ("alone", alone, 1), ("ext", ext, 1))
    train = {name: _rows(d / "metrics.csv", off) for name, d, off in runs}
    evals = {name: _rows(d / "eval.csv", off) for name, d, off in runs}
    _assert_shared_rows_equal(train["sweep"], train["alone"], n)
    _assert_shared_rows_equal(train["sweep"], train["ext"], n)
    _assert_shared_rows_equal(evals["sweep"], evals["alone"], n // 250)
    _assert_shared_rows_equal(evals["sweep"], evals["ext"], n // 250)


@pytest.mark.full_optimization
def test_the_main_jobs_progress_bar_changes_no_number(tmp_path):
    """The main job's learner as users run it (APAA, paper scenario, E = 1, K = 250): with
    the progress bar on, each chunk runs as 10 calls of a 25-iteration program; every log
    row, every evaluation and the final state are bit for bit those of one call per chunk
    (the bar off). 500 episodes: two chunks, each with its evaluation and checkpoint."""
    from apaa_jax.training.loop import programs

    assert not jax.config.read("jax_disable_most_optimizations")
    cfg = TrainConfig(algo="apaa", episodes=500)
    quiet = {"log": lambda *a: None}
    off = run_training(cfg, paper_params(), tmp_path / "off", progress=False, **quiet)
    on = run_training(cfg, paper_params(), tmp_path / "on", progress=True, **quiet)
    assert {k for _, k in programs(cfg, paper_params())["chunks"]} == {250, 25}
    for name in ("metrics.csv", "eval.csv"):
        assert (tmp_path / "on" / name).read_bytes() == (tmp_path / "off" / name).read_bytes()
    for a, b in zip(jax.tree.leaves(on.state), jax.tree.leaves(off.state)):
        assert np.array_equal(np.asarray(a), np.asarray(b))
