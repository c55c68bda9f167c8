"""Canonical seed blocks: the layout's arithmetic, the block program against per-block calls,
and seed ``s`` giving the same numbers alone, in any sweep and at any thread count."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apaa_jax.training.config import TrainConfig
from apaa_jax.training.loop import run_training
from apaa_jax.training.runs import load_run
from apaa_jax.training.seed_blocks import BlockedProgram, SeedLayout, blocked
from apaa_jax.workflows.sweep import split_seeds


def test_layout_by_hand():
    # Seeds 5..8 in blocks of 4 touch blocks [4, 8) and [8, 12): 8 seeds computed, the asked
    # ones at lanes 1..4.
    lay = SeedLayout(offset=5, count=4, block=4)
    assert (lay.start, lay.padded, lay.blocks, lay.lanes) == (4, 8, 2, slice(1, 5))
    assert lay.indices().tolist() == list(range(4, 12))
    # Three seeds on two processes, blocks of 1: padded to 4 so each process holds 2.
    lay = SeedLayout(offset=0, count=3, block=1, groups=2)
    assert (lay.start, lay.padded, lay.lanes) == (0, 4, slice(0, 3))
    # Blocks of 1: exactly the asked seeds.
    lay = SeedLayout(offset=7, count=1, block=1)
    assert (lay.start, lay.padded, lay.lanes) == (7, 1, slice(0, 1))
    assert SeedLayout.from_dict(lay.to_dict()) == lay


@settings(max_examples=200, deadline=None)
@given(offset=st.integers(0, 50), count=st.integers(1, 40), block=st.integers(1, 9),
       groups=st.integers(1, 4))
def test_layout_covers_whole_blocks(offset, count, block, groups):
    lay = SeedLayout(offset=offset, count=count, block=block, groups=groups)
    idx = lay.indices()
    assert lay.start % block == 0 and lay.padded % (block * groups) == 0
    assert idx[lay.lanes].tolist() == list(range(offset, offset + count))
    # No more padding than the last block and the processes' share need.
    assert lay.padded - (offset + count - lay.start) < block * groups
    # Each computed block is a canonical one: it starts at a multiple of the block size.
    assert all(b[0] % block == 0 for b in idx.reshape(-1, block))


@settings(max_examples=200, deadline=None)
@given(seeds=st.integers(1, 40), workers=st.integers(1, 6), block=st.integers(1, 8))
def test_split_seeds_on_block_boundaries(seeds, workers, block):
    shares = split_seeds(seeds, workers, block)
    assert sum(n for _, n in shares) == seeds and len(shares) <= workers
    assert [o for o, _ in shares] == [sum(n for _, n in shares[:i]) for i in range(len(shares))]
    assert all(o % block == 0 for o, _ in shares)
    assert all(n % block == 0 for _, n in shares[:-1])


def _toy(x):
    """A seed's little program: matmuls, a reduction and a transcendental."""
    w = jnp.outer(x, x) + jnp.eye(x.shape[0])
    return {"y": jnp.tanh(w @ x).sum(), "z": jnp.cumsum(jnp.exp(-x * x))}


@pytest.mark.parametrize("threads", [1, 3])
def test_blocked_program_is_the_block_calls_in_order(threads):
    x = jax.random.normal(jax.random.PRNGKey(0), (6, 5))
    one = jax.jit(jax.vmap(_toy))
    want = jax.tree.map(lambda *p: np.concatenate(p), *[one(x[i:i + 2]) for i in range(0, 6, 2)])
    got = blocked(_toy, 2, threads)(x)
    for k in want:
        np.testing.assert_array_equal(np.asarray(got[k]), want[k])
    compiled = BlockedProgram(one, 2, threads).lower(x).compile()
    np.testing.assert_array_equal(np.asarray(compiled(x)["y"]), want["y"])


def test_blocked_program_refuses_a_partial_block():
    with pytest.raises(ValueError, match="whole number of seed blocks of 4"):
        blocked(_toy, 4)(jnp.ones((6, 3)))


TINY = dict(algo="ddqn", episodes=8, num_envs=2, buffer_size=500, batch_size=16, eval_every=4)


def _train(tmp_path, name, **changes):
    cfg = TrainConfig(**{**TINY, **changes})
    return run_training(cfg, _params(), tmp_path / name, progress=False, log=lambda *a: None)


def _params():
    from apaa_jax.env import paper_params

    return paper_params()


def _seed_rows(result, seed):
    """Seed ``seed``'s (position's) training and evaluation columns, without the seed column."""
    pick = lambda cols: {k: v[cols["seed"] == seed] for k, v in cols.items() if k != "seed"}  # noqa: E731
    return pick(result.metrics), pick(result.evaluations)


def _assert_same(a, b):
    for part_a, part_b in zip(a, b):
        assert part_a.keys() == part_b.keys()
        for k in part_a:
            np.testing.assert_array_equal(part_a[k], part_b[k], err_msg=k)


@pytest.mark.parametrize("block", [1, 2])
def test_a_seed_is_the_same_run_alone_and_in_sweeps(tmp_path, block):
    """Seed 3 of seeds 0-3, of seeds 2-4 (threaded) and alone: bit-equal metrics and
    evaluations; the result and ``load_run`` hold the asked seeds only."""
    full = _train(tmp_path, "full", num_seeds=4, seed_block=block)
    part = _train(tmp_path, "part", num_seeds=3, seed_offset=2, seed_block=block, seed_threads=2)
    alone = _train(tmp_path, "alone", num_seeds=1, seed_offset=3, seed_block=block,
                   seed_threads=1)
    _assert_same(_seed_rows(full, 3), _seed_rows(alone, 0))
    _assert_same(_seed_rows(full, 3), _seed_rows(part, 1))
    _assert_same(_seed_rows(full, 2), _seed_rows(part, 0))
    assert alone.state.episodes.shape == (1,) and part.state.episodes.shape == (3,)
    record = json.loads((tmp_path / "alone" / "config.json").read_text())["layout"]
    assert record == {"seed_block": block, "first_seed": 3, "seeds": 1,
                      "computed_seeds": [3 // block * block, 4], "processes": 1}
    loaded = load_run(tmp_path / "part")
    assert loaded.state.episodes.shape == (3,)
    np.testing.assert_array_equal(jax.tree.leaves(loaded.state.agent)[0],
                                  jax.tree.leaves(part.state.agent)[0])
    # Another seed is another run.
    assert not np.array_equal(_seed_rows(full, 0)[0]["tcr"], _seed_rows(full, 3)[0]["tcr"])


def test_resume_refuses_another_seed_block(tmp_path):
    _train(tmp_path, "r", num_seeds=1, seed_block=1)
    cfg = TrainConfig(**{**TINY, "num_seeds": 1, "seed_block": 2})
    with pytest.raises(Exception, match="seed_block"):
        run_training(cfg, _params(), tmp_path / "r", resume=True, progress=False,
                     log=lambda *a: None)


def test_per_beta_horizon_by_hand():
    from apaa_jax.learners.ddqn import make_ddqn

    # ceil(10 / 4) = 3 iterations x 4 rounds (E / L) x G = 3 updates = 36; a 6-episode
    # horizon is ceil(6 / 4) = 2 iterations: 24.
    cfg = TrainConfig(algo="per", episodes=10, num_envs=4, updates_per_round=3)
    assert make_ddqn(cfg, 8, 17).total_updates == 36
    cfg = TrainConfig(algo="per", episodes=10, num_envs=4, updates_per_round=3,
                      per_beta_episodes=6)
    assert make_ddqn(cfg, 8, 17).total_updates == 24


def test_extending_per_needs_its_beta_horizon_pinned():
    from apaa_jax.training.resume import ResumeConflict, config_differences, reconcile

    stored = TrainConfig(algo="per", episodes=250).flat()
    longer = {**stored, "episodes": 500}
    assert any("--set per_beta_episodes=250" in p for p in config_differences(stored, longer))
    assert config_differences(stored, {**longer, "per_beta_episodes": 250}) == []
    assert any("per_beta_episodes" in p for p in config_differences(
        stored, {**stored, "per_beta_episodes": 400}))
    with pytest.raises(ResumeConflict, match="per_beta_episodes=250"):
        reconcile(stored, {"episodes": (500, "--set episodes=500", True)})
    merged = reconcile(stored, {"episodes": (500, "--set episodes=500", True),
                                "per_beta_episodes": (250, "--set per_beta_episodes=250", True)})
    assert merged["episodes"] == 500 and merged["per_beta_episodes"] == 250
    # DDQN has no run-length schedule: episodes alone may change.
    ddqn = TrainConfig(algo="ddqn", episodes=250).flat()
    assert config_differences(ddqn, {**ddqn, "episodes": 500}) == []


def test_a_field_added_since_the_run_reads_as_its_default():
    from apaa_jax.training.resume import config_differences

    asked = TrainConfig(algo="apaa", episodes=250).flat()
    older = {k: v for k, v in asked.items() if k not in ("tsm_unique", "per_beta_episodes")}
    # per_beta_episodes arrived with the behaviour runs had (0: the run's length) as its
    # default; tsm_unique arrived as False, and its default is True since.
    was = TrainConfig.from_dict(older)
    assert was.per.beta_episodes == 0 and was.amendment.tsm_unique is False and asked["tsm_unique"]
    assert config_differences(older, {**asked, "tsm_unique": False}) == []
    assert config_differences(older, asked) == [
        "config field 'tsm_unique' is True but the run used False"]


def test_resume_warns_when_the_setup_changed(tmp_path):
    """config.json records the setup; a resume on another one goes on but says what changed."""
    _train(tmp_path, "w", num_seeds=1, episodes=4)
    path = tmp_path / "w" / "config.json"
    record = json.loads(path.read_text())
    assert {"jax", "jaxlib", "xla_flags", "cpu_model"} <= set(record["provenance"])
    record["provenance"]["jaxlib"] = "0.0.1"
    path.write_text(json.dumps(record))
    said = []
    cfg = TrainConfig(**{**TINY, "num_seeds": 1, "episodes": 8})
    run_training(cfg, _params(), tmp_path / "w", resume=True, progress=False, log=said.append)
    warning = [s for s in said if s.startswith("warning")]
    assert len(warning) == 1 and "jaxlib" in warning[0] and "0.0.1" in warning[0]
    # The record keeps the setup the run started on; the warning is not stored.
    stored = json.loads(path.read_text())
    assert stored["provenance"]["jaxlib"] == "0.0.1" and "provenance_differences" not in stored


def test_auto_threads_by_hand(monkeypatch):
    from apaa_jax.training import seed_blocks

    assert seed_blocks.auto_threads(3, 5) == 3  # as asked
    assert seed_blocks.auto_threads(8, 2) == 2  # at most one per block
    assert seed_blocks.auto_threads(1, 1) == 1
    monkeypatch.setattr(seed_blocks.os, "sched_getaffinity", lambda pid: {0, 1, 2}, raising=False)
    assert seed_blocks.auto_threads(0, 10) == 3  # the cores this process may run on
    assert seed_blocks.auto_threads(0, 2) == 2
    monkeypatch.delattr(seed_blocks.os, "sched_getaffinity")  # no affinity: the CPU count
    monkeypatch.setattr(seed_blocks.os, "cpu_count", lambda: 5)
    assert seed_blocks.auto_threads(0, 10) == 5
    monkeypatch.setattr(seed_blocks.os, "cpu_count", lambda: None)  # unknown: one
    assert seed_blocks.auto_threads(0, 10) == 1
