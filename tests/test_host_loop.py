"""The one host loop (:mod:`apaa_jax.training.host`): the paper learners give the numbers of
the trainer before it, chunk boundaries and resume positions by hand, the shared pure pieces
of the learners, and done handling in bootstrapped targets (DDQN and PPO, both trainers)."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from apaa_jax.env import load_scenario
from apaa_jax.learners.ppo import gae_advantages
from apaa_jax.learners.schedules import decayed_epsilon, periodic_target, step_discounts
from apaa_jax.training.config import TrainConfig
from apaa_jax.training.generalist_learners import DQNLearner, PPOLearner
from apaa_jax.training.loop import PaperProgram, run_training
from apaa_jax.training.provenance import provenance
from apaa_jax.workflows.reproduce import setup_differences
from tests.tiny import tiny_scenario

GOLDEN = Path(__file__).parent / "data" / "paper_golden.json"


def test_paper_learners_give_the_numbers_of_the_trainer_before_the_unified_loop(tmp_path):
    """Each paper learner's short run (2 seeds, 16 episodes, evaluations at 8 and 16) writes
    byte for byte the ``metrics.csv`` and ``eval.csv`` that the trainer before the unified
    host loop wrote (``tests/data/make_paper_golden.py`` at 003ab51), on the setup that
    recorded them: this CPU and the suite's cheap compiler tier (the record's provenance; at
    these sizes the default tier wrote the same bytes). Another CPU may round differently
    (docs/reproducibility.md): there the bits are not this test's to judge."""
    golden = json.loads(GOLDEN.read_text())
    differs = setup_differences(golden["provenance"], provenance())
    if differs:
        pytest.skip("recorded on another setup: " + "; ".join(differs))
    params = load_scenario(tiny_scenario(tmp_path / "tiny.json"))
    assert sorted(golden["runs"]) == ["apaa", "ddqn", "per", "ppo"]
    for algo, rec in golden["runs"].items():
        run_training(TrainConfig(**rec["config"]), params, tmp_path / algo, progress=False,
                     log=lambda *a: None)
        for name in ("metrics.csv", "eval.csv"):
            assert (tmp_path / algo / name).read_text() == rec[name], (algo, name)


@pytest.fixture(scope="module")
def tiny_params(tmp_path_factory):
    return load_scenario(tiny_scenario(tmp_path_factory.mktemp("s") / "tiny.json"))


def test_paper_chunks_by_hand(tiny_params):
    # 10 iterations (episodes 40, E = 4) in chunks of K = 4: 4, 4, 2.
    p = PaperProgram(TrainConfig(episodes=40, num_envs=4, iters_per_call=4), tiny_params)
    assert p.total() == 10 and p.per_iteration() == 4
    assert p.schedule(0) == [("learn", 4), ("learn", 4), ("learn", 2)]
    # Episodes not a multiple of E: ceil(41 / 4) = 11 iterations.
    p = PaperProgram(TrainConfig(episodes=41, num_envs=4, iters_per_call=4), tiny_params)
    assert p.total() == 11 and p.schedule(0)[-1] == ("learn", 3)
    # A resumed, extended run continues in chunks of K from where it stopped (10 -> 20).
    p = PaperProgram(TrainConfig(episodes=80, num_envs=4, iters_per_call=4), tiny_params)
    assert p.schedule(10) == [("learn", 4), ("learn", 4), ("learn", 2)]
    assert p.schedule(20) == []
    # eval_every / E picks K when iters_per_call is 0: 250 / 4 -> 62.
    assert PaperProgram(TrainConfig(num_envs=4), tiny_params).chunk_length() == 62


def test_calls_per_chunk_by_hand():
    """With the progress bar on, a chunk of ``k`` iterations runs as ``k / d`` calls of one
    ``d``-iteration program: about 10 calls, never calls of 1 iteration, one call where ``k``
    has no divisor; a shorter last chunk keeps the usual call length where it divides it."""
    from apaa_jax.training.host import call_length

    assert call_length(250) == 25  # the main job: 10 calls of 25 episodes (E = 1)
    assert call_length(62) == 2  # E = 4: 31 calls of 2 (nearer 10 by ratio than 2 of 31)
    assert call_length(25) == 5 and call_length(4) == 2 and call_length(100) == 10
    assert call_length(7) == 7 and call_length(2) == 2 and call_length(1) == 1
    assert call_length(100, usual=250) == 25 and call_length(25, usual=250) == 25
    assert call_length(30, usual=250) == 3  # 25 does not divide 30: its own program
    for k in range(1, 300):
        d = call_length(k)
        assert k % d == 0 and (d >= 2 or k == 1)


def test_paper_resume_keeps_the_rows_an_uninterrupted_run_has(tiny_params):
    # Checkpoint at iteration 4 (episode 16) of E = 4, K = 2, eval_every 8: the evaluation at
    # episode 16 is one an uninterrupted run makes too (16 // 8 > 8 // 8), so it stays.
    p = PaperProgram(TrainConfig(episodes=40, num_envs=4, iters_per_call=2, eval_every=8),
                     tiny_params)
    keep_m, keep_e = p.keep("metrics.csv", 4), p.keep("eval.csv", 4)
    assert keep_m({"episode": "16"}) and not keep_m({"episode": "17"})
    assert keep_e({"episode": "16"}) and keep_e({"episode": "8"})
    # At iteration 3 (episode 12), not a chunk end of an uninterrupted run (K = 2): an
    # evaluation logged at 12 was a shorter run's final one and goes.
    keep_e = p.keep("eval.csv", 3)
    assert keep_e({"episode": "8"}) and not keep_e({"episode": "12"})


def test_shared_pieces_by_hand():
    params = {"w": jnp.array([1.0, 2.0])}
    target = {"w": jnp.array([0.0, 0.0])}
    # Copied at update 100 and 200 of period 100, kept at 99 and 101.
    for updates, copied in ((99, False), (100, True), (101, False), (200, True)):
        got = periodic_target(params, target, jnp.int32(updates), 100)["w"]
        np.testing.assert_array_equal(got, params["w"] if copied else target["w"])
    # 0.8 * 0.5 = 0.4 above the floor 0.3; 0.4 * 0.5 = 0.2 below it -> 0.3.
    assert float(decayed_epsilon(jnp.float32(0.8), 0.5, 0.3)) == pytest.approx(0.4)
    assert float(decayed_epsilon(jnp.float32(0.4), 0.5, 0.3)) == pytest.approx(0.3)
    np.testing.assert_allclose(step_discounts(0.9, jnp.array([False, True, False])),
                               [0.9, 0.0, 0.9])


GEN = dict(network="attention", interface="macro", sizes="2x3", gamma=0.9, ppo_lambda=0.5)


def test_generalist_ppo_targets_cut_the_bootstrap_at_episode_ends():
    """GAE by hand, T = 3, one env, one AUV: rewards 1, 2, 3, values 0.5, last value 10,
    the episode ends at step 1 (the next row is a new scenario), gamma 0.9, lambda 0.5.
    deltas: 1 + 0.9 * 0.5 - 0.5 = 0.95; 2 + 0 - 0.5 = 1.5; 3 + 0.9 * 10 - 0.5 = 11.5.
    A_2 = 11.5; A_1 = 1.5 (cut); A_0 = 0.95 + 0.9 * 0.5 * 1.5 = 1.625; returns A + V."""
    learner = PPOLearner(config=TrainConfig(algo="ppo", **GEN), network=None, optimizer=None)
    rec = SimpleNamespace(reward=jnp.array([1.0, 2.0, 3.0]).reshape(3, 1, 1),
                          aux={"value": jnp.full((3, 1, 1), 0.5)},
                          done=jnp.array([False, True, False]).reshape(3, 1))
    adv, ret = learner._targets(rec, jnp.full((1, 1), 10.0))
    np.testing.assert_allclose(adv[:, 0, 0], [1.625, 1.5, 11.5], rtol=1e-6)
    np.testing.assert_allclose(ret[:, 0, 0], [2.125, 2.0, 12.0], rtol=1e-6)


def test_generalist_dqn_rows_have_no_discount_after_an_episode_end():
    """Pool rows of a rollout (T = 2, E = 2) in time-major order: the discount is gamma = 0.9
    but 0 after the step that ended env 1's episode at t = 0 and env 0's at t = 1."""
    learner = DQNLearner(config=TrainConfig(algo="ddqn", **GEN), network=None, optimizer=None)
    z = jnp.zeros((2, 2, 3))
    rec = SimpleNamespace(obs=z, next_obs=z, action=z.astype(jnp.int32), reward=z,
                          teacher=z.astype(jnp.int32),
                          done=jnp.array([[False, True], [True, False]]))
    rows = learner.transitions(rec)
    np.testing.assert_allclose(rows.discount, [0.9, 0.0, 0.0, 0.9])
    assert rows.action.shape == (4, 3)


def test_paper_gae_cuts_at_the_episode_end_and_ignores_rows_past_it():
    """The paper trainer's episodes are synchronous: rows past an episode's end are invalid.
    T = 3, the episode ends at t = 1 (discount 0), row 2 invalid: A_1 = 2 - 0.5 = 1.5,
    A_0 = (1 + 0.9 * 0.5 - 0.5) + 0.9 * 0.5 * 1.5 = 1.625, row 2 contributes nothing."""
    r = jnp.array([1.0, 2.0, 3.0])
    v = jnp.full(3, 0.5)
    nv = jnp.array([0.5, 0.5, 10.0])
    disc = jnp.array([0.9, 0.0, 0.9])
    adv, ret = gae_advantages(r, v, nv, disc, jnp.array([True, True, False]), 0.5)
    np.testing.assert_allclose(adv[:2], [1.625, 1.5], rtol=1e-6)
    np.testing.assert_allclose(ret[:2], [2.125, 2.0], rtol=1e-6)
    assert float(jnp.abs(adv[2])) == 0.0


def test_vmapped_discounts_equal_looped():
    done = jax.random.bernoulli(jax.random.PRNGKey(0), 0.3, (5, 4))
    looped = np.stack([np.asarray(step_discounts(0.99, d)) for d in done])
    np.testing.assert_array_equal(np.asarray(jax.vmap(lambda d: step_discounts(0.99, d))(done)),
                                  looped)
