"""The generalist's DDQN and APAA pieces: the large-margin loss, masked epsilon-greedy, the
macro amendment (hand-computed), the amendment's update from episodes that end at different
steps, and tiny runs of every learner/interface pair."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apaa_jax.amendment.keys import target_ranks
from apaa_jax.amendment.macro import (
    amended_macro_distributions,
    episode_score,
    macro_amendment_factors,
    observe_finished,
)
from apaa_jax.amendment.sequences import TaskSequences, init_sequences, record_step
from apaa_jax.amendment.state import AmendmentConfig, init_amendment, observe_episode
from apaa_jax.env.entities import entity_observation
from apaa_jax.env.environment import reset, step
from apaa_jax.env.observation import agent_view
from apaa_jax.learners.attention import NEG_INF
from apaa_jax.learners.losses import large_margin_loss
from apaa_jax.play.evaluation import evaluate_batch, evaluation_scenarios, per_scenario
from apaa_jax.training.config import TrainConfig
from apaa_jax.training.generalist import make_generalist_train, size_template
from apaa_jax.training.generalist_learners import epsilon_greedy_masked
from tests.trees import assert_trees_close


def test_large_margin_loss_hand_computed():
    q = jnp.array([1.0, 2.0, 1.5, 9.0])
    valid = jnp.array([True, True, True, False])
    # expert 0: max(1 + 0, 2 + .8, 1.5 + .8) - 1 = 1.8 (the invalid 9 is ignored).
    assert float(large_margin_loss(q, 0, valid, 0.8)) == pytest.approx(1.8)
    # expert 1 leads by 0.5 < margin: max(1.8, 2, 2.3) - 2 = 0.3.
    assert float(large_margin_loss(q, 1, valid, 0.8)) == pytest.approx(0.3)
    # a lead of at least the margin costs nothing.
    assert float(large_margin_loss(jnp.array([3.0, 2.0, 1.0]), 0, jnp.ones(3, bool), 0.8)) == 0.0


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), eps=st.sampled_from([0.0, 0.3, 1.0]))
def test_masked_epsilon_greedy_never_picks_a_masked_choice(seed, eps):
    key = jax.random.PRNGKey(seed)
    k1, k2, k3 = jax.random.split(key, 3)
    valid = jax.random.bernoulli(k1, 0.5, (64, 7)).at[:, 0].set(True)
    pref = jax.random.normal(k2, (64, 7)) * 3.0
    pref = jnp.where(valid, pref, pref + 100.0)  # masked choices look best, and must lose
    a = np.asarray(epsilon_greedy_masked(k3, pref, valid, eps))
    assert np.asarray(valid)[np.arange(64), a].all()
    if eps == 0.0:
        best = np.argmax(np.where(np.asarray(valid), np.asarray(pref), -np.inf), axis=-1)
        np.testing.assert_array_equal(a, best)


def test_masked_epsilon_greedy_explores_uniformly_over_the_open_choices():
    valid = jnp.broadcast_to(jnp.array([True, False, True, True, False]), (20_000, 5))
    a = np.asarray(epsilon_greedy_masked(jax.random.PRNGKey(0), jnp.zeros((20_000, 5)), valid, 1.0))
    freq = np.bincount(a, minlength=5) / a.size
    np.testing.assert_allclose(freq, [1 / 3, 0, 1 / 3, 1 / 3, 0], atol=0.015)


def test_macro_amendment_hand_computed():
    # One AUV, three targets; APAM rows keyed by rank, ranks = [2, 0, 1] (target -> rank).
    apam = jnp.array([[[0.5, 0.1, 0.0], [0.25, 0.9, 0.0], [0.25, 0.0, 0.0]]])
    ranks = jnp.array([2, 0, 1])
    by_tgt = apam[0][ranks]  # row t = target t's rank row
    is_open = jnp.array([True, True, False])
    # subtask 0: target t's factor is 1 + APAM[rank(t), 0]; target 2 is closed.
    np.testing.assert_allclose(macro_amendment_factors(by_tgt, 0, is_open),
                               [1.0, 1.25, 1.5, 1.0])
    np.testing.assert_allclose(macro_amendment_factors(by_tgt, 1, is_open), [1.0, 1.0, 1.1, 1.0])
    np.testing.assert_allclose(macro_amendment_factors(by_tgt, 3, is_open), [1.0] * 4)
    q = jnp.array([[0.0, jnp.log(2.0), 0.0, NEG_INF]])
    # softmax: [1, 2, 1, 0] / 4; amended: [1, 2.5, 1.5, 0] / 5.
    p = amended_macro_distributions(q, apam, ranks, jnp.array([0]), is_open, jnp.asarray(True))
    np.testing.assert_allclose(p, [[0.2, 0.5, 0.3, 0.0]], atol=1e-6)
    off = amended_macro_distributions(q, apam, ranks, jnp.array([0]), is_open, jnp.asarray(False))
    np.testing.assert_allclose(off, [[0.25, 0.5, 0.25, 0.0]], atol=1e-6)
    # The last subtask (j = N_m - 1) reads the last column (all zero here: no change).
    np.testing.assert_allclose(macro_amendment_factors(by_tgt, 2, is_open), [1.0] * 4)
    # Two AUVs, each renormalised on its own row: the second at subtask 1 with
    # softmax [1, 1, 3, 0] / 5 and factors [1, 1, 1.1, 1] gets [1, 1, 3.3, 0] / 5.3.
    q2 = jnp.concatenate([q, jnp.array([[0.0, 0.0, jnp.log(3.0), NEG_INF]])])
    p2 = amended_macro_distributions(q2, jnp.concatenate([apam, apam]), ranks,
                                     jnp.array([0, 1]), is_open, jnp.asarray(True))
    np.testing.assert_allclose(p2, [[0.2, 0.5, 0.3, 0.0], np.array([1, 1, 3.3, 0]) / 5.3],
                               atol=1e-6)


def test_episode_score_divides_by_the_largest_task_reward():
    """TCR and subtask rewards over ``N_u * sum(e0)``, here 2 x 0.4 = 0.8 (a sum of
    emergencies below one is divided by too)."""
    params = size_template(2, 3)
    params = params.replace(scenario=params.scenario.replace(
        target_emergency=jnp.array([0.1, 0.2, 0.1], jnp.float32)))
    tcr, sr = episode_score(jnp.float32(2.0), jnp.array([[0.4, 0.8, 0.0], [1.6, 0.0, 0.0]]),
                            params)
    assert float(tcr) == pytest.approx(2.5)
    np.testing.assert_allclose(sr, [[0.5, 1.0, 0.0], [2.0, 0.0, 0.0]], rtol=1e-6)


def test_observe_finished_takes_exactly_the_episodes_that_ended():
    """Masked, batched update == the paper's per-episode update looped over the ended ones."""
    cfg = AmendmentConfig(key="emergency")
    template = size_template(2, 3)
    batch = evaluation_scenarios(template, 4, 3)
    _, state = jax.jit(jax.vmap(reset, in_axes=(None, 0)), static_argnums=0)(None, batch)
    state = jax.jit(lambda s, b: jax.vmap(step, in_axes=(None, 0, 0, 0))(
        None, s, jnp.ones((4, 2), jnp.int32), b)[1])(state, batch)
    seqs = TaskSequences(
        seq=jnp.array([[[0, 1, -1], [2, -1, -1]], [[1, -1, -1], [0, 2, -1]],
                       [[2, 0, 1], [-1, -1, -1]], [[0, -1, -1], [1, 2, -1]]]),
        count=jnp.zeros((4, 2), jnp.int32),
        subtask_reward=jnp.arange(24, dtype=jnp.float32).reshape(4, 2, 3),
        since=jnp.zeros((4, 2), jnp.float32))
    done = jnp.array([True, False, True, True])
    got = jax.jit(lambda a, t, q, b, d: observe_finished(cfg, a, t, q, b, d))(
        init_amendment(cfg, 2, 3), state.metrics.tcr, seqs, batch, done)
    observe = jax.jit(lambda a, q, t, r: observe_episode(cfg, a, q, t, r))
    ref = init_amendment(cfg, 2, 3)
    from apaa_jax.amendment.keys import sequences_to_ranks, target_ranks

    for i in (0, 2, 3):
        fs, q = jax.tree.map(lambda x, i=i: x[i], (state, seqs))
        p = jax.tree.map(lambda x, i=i: x[i], batch)
        tcr, sr = episode_score(fs.metrics.tcr, q.subtask_reward, p)
        scale = 2 * float(jnp.sum(p.scenario.target_emergency))
        assert float(tcr) == pytest.approx(float(fs.metrics.tcr) / scale, rel=1e-6)
        seq = sequences_to_ranks(q.seq, target_ranks(p.scenario, "emergency"))
        ref = observe(ref, seq, tcr, sr)
    # One batched, masked program against a loop of per-episode ones: floats to the
    # cross-program tolerance, the integer leaves (sequences, counts) exactly.
    assert_trees_close(got, ref)
    assert int(got.changes) == 3


TINY_Q = dict(network="attention", sizes="2x3", num_envs=8, rollout_steps=16,
              attention_dim=16, attention_heads=2, lr=1e-3, batch_size=64, buffer_size=2048,
              target_period=20, eps0=0.5, eps_decay=0.9, eps_min=0.05, updates_per_round=3)


def _task_fractions(train, *net_params):
    """Held-out task reward / max of each parameter set, one compiled evaluation for all."""
    batch = evaluation_scenarios(train.templates[0], 32, 11)
    run = jax.jit(lambda p: evaluate_batch(train.policy(p), batch))
    return [float(np.mean(per_scenario(run(p), batch)["task_fraction"])) for p in net_params]


@pytest.mark.parametrize("algo", ["ddqn", "apaa"])
def test_tiny_macro_q_run_improves_on_its_initial_policy(algo, compile_cache):
    """A warm start of 10 iterations (DAgger data, TD + large-margin loss) lifts held-out task
    reward of the greedy Q policy well above the untrained network's."""
    config = TrainConfig(**TINY_Q, algo=algo, interface="macro", apaa_key="emergency",
                         amend_after=2)
    train = make_generalist_train(config)
    gs = jax.jit(train.init)(jax.random.PRNGKey(0))
    after, logs = jax.jit(lambda s: train.chunk(s, 10, "imitation"))(gs)
    before, trained = _task_fractions(train, gs.params, after.params)
    assert trained > before + 0.1, (before, trained)
    assert np.asarray(logs["imitation_loss"])[-1] < np.asarray(logs["imitation_loss"])[0]
    np.testing.assert_allclose(np.asarray(logs["epsilon"])[:3], [0.5, 0.45, 0.405], rtol=1e-6)
    if algo == "apaa":
        sizes = after.learner.sizes[0]
        assert int(sizes.episodes) >= 3 and int(sizes.amend.changes) >= 3


@pytest.mark.parametrize("algo", ["ddqn", "apaa"])
def test_tiny_motion_q_run_improves_its_training_reward(algo, compile_cache):
    """DDQN/APAA on the attention network with motion actions raise their training reward."""
    config = TrainConfig(**TINY_Q, algo=algo, interface="motion", apaa_key="emergency",
                         amend_after=2)
    train = make_generalist_train(config)
    gs = jax.jit(train.init)(jax.random.PRNGKey(0))
    _, logs = jax.jit(lambda s: train.chunk(s, 12))(gs)
    reward = np.asarray(logs["reward"])
    assert reward[-3:].mean() > reward[:3].mean(), reward


def test_attention_apaa_needs_a_rank_key():
    with pytest.raises(ValueError, match="config field 'apaa_key' must be 'emergency' or 'weight'"):
        TrainConfig(network="attention", algo="apaa", apaa_key="index")
    with pytest.raises(ValueError, match="config field 'eps_min'"):
        TrainConfig(eps_min=0.9, eps0=0.5)


def test_amended_policy_with_an_empty_apam_is_the_plain_network():
    """Amended factors are 1 + APAM: with nothing learned the amended greedy choice is the
    network's own argmax on every held-out scenario, for both interfaces' bookkeeping."""
    from apaa_jax.training.generalist_loop import _fractions, amended_heldout

    config = TrainConfig(**TINY_Q, algo="apaa", interface="macro", apaa_key="emergency",
                         amend_after=0)
    train = make_generalist_train(config)
    gs = jax.jit(train.init)(jax.random.PRNGKey(0))
    batch = evaluation_scenarios(train.templates[0], 8, 4)
    # amended_heldout reads a run's seed-batched final state: one seed here.
    amended = amended_heldout(train, jax.tree.map(lambda x: x[None], gs), {"2x3": batch})["2x3"]
    plain = jax.jit(lambda b: evaluate_batch(train.policy(gs.params), b))(batch)
    # Two programs (the amended policy's and the plain network's) play the same actions: the
    # salvage rate (from integer salvages) agrees exactly, the task fraction to the
    # cross-program tolerance.
    ref = _fractions(plain, batch)
    assert amended["salvage_rate"] == ref["salvage_rate"]
    assert_trees_close(amended, ref)


def _apaa_size(amend_after=4, momentum=True):
    config = TrainConfig(**TINY_Q, algo="apaa", interface="macro", apaa_key="emergency",
                         amend_after=amend_after, apaa_momentum=momentum)
    train = make_generalist_train(config)
    gs = jax.jit(train.init)(jax.random.PRNGKey(0))
    return config, train, gs


def test_amendment_starts_in_episode_m_plus_one_and_momentum_in_even_episodes():
    """The size's ``episodes`` counts the episodes that ended; the next one is number
    ``episodes + 1`` (1-based), amended once that exceeds ``amend_after`` (Algorithm 1 line
    8), with ``APAM + d`` in even episodes and ``APAM`` in odd ones (Eq. 32)."""
    config, train, gs = _apaa_size(amend_after=4)
    n_u, n_m, E = 2, 3, config.num_envs
    size = gs.learner.sizes[0]
    apam = jnp.linspace(0.1, 0.6, n_u * n_m * n_m).reshape(n_u, n_m, n_m)  # keyed by rank
    d = jnp.full((n_u, n_m, n_m), 0.3)
    size = size.replace(amend=size.amend.replace(apam=apam, momentum=d))
    envs = gs.envs[0]
    obs = jax.vmap(entity_observation)(envs.state, envs.params)
    view = jax.vmap(agent_view)(envs.state, obs)
    q = jax.random.normal(jax.random.PRNGKey(5), (E, n_u, 1 + n_m))
    ranks = jax.vmap(lambda p: target_ranks(p.scenario, "emergency"))(envs.params)

    def direct(table, active):
        return jax.vmap(lambda q1, v, r: amended_macro_distributions(
            q1, table, r, v.salvages, v.target_open, active))(q, view, ranks)

    amended = jax.jit(lambda s: train.learner.amended(s, q, view, envs.params))
    at = {n: np.asarray(amended(size.replace(episodes=jnp.asarray(n - 1, jnp.int32))))
          for n in (4, 5, 6)}  # episode numbers
    np.testing.assert_allclose(at[4], direct(apam, False), rtol=1e-6)  # episode M: none
    np.testing.assert_allclose(at[5], direct(apam, True), rtol=1e-6)  # M + 1, odd: APAM
    np.testing.assert_allclose(at[6], direct(jnp.clip(apam + d, 0, 1), True), rtol=1e-6)
    assert not np.allclose(at[4], at[5]) and not np.allclose(at[5], at[6])
    # Without momentum an even episode uses the APAM alone.
    _, train_nm, _ = _apaa_size(amend_after=4, momentum=False)
    no_momentum = jax.jit(lambda s: train_nm.learner.amended(s, q, view, envs.params))
    np.testing.assert_allclose(np.asarray(no_momentum(size.replace(
        episodes=jnp.asarray(5, jnp.int32)))), direct(apam, True), rtol=1e-6)


def test_only_the_episodes_that_end_restart_their_task_sequences():
    """``observe`` extends every episode's task sequences by the step, then restarts those of
    the episodes that ended, and only those; the size's episode count goes up by how many."""
    config, train, gs = _apaa_size()
    size, envs = gs.learner.sizes[0], gs.envs[0]
    E = config.num_envs
    # A step that salvages something in some episodes: give every AUV the coalition plan.
    from apaa_jax.policies.coalition import coalition_policy

    def advance(state, params):
        return step(None, state, coalition_policy(None, state, params), params)

    states = envs.state
    for _ in range(12):
        _, states, reward, _, info = jax.jit(jax.vmap(advance))(states, envs.params)
    seqs = jax.vmap(record_step)(size.sequences, info["salvagers"], reward, info["valid"])
    done = jnp.arange(E) % 3 == 0
    new = jax.jit(lambda s, st, r, i, dn: train.learner.observe(s, st, r, i, envs.params, dn))(
        size, states, reward, info, done)
    fresh = init_sequences(2, 3)
    for e in range(E):
        got = jax.tree.map(lambda x, e=e: np.asarray(x[e]), new.sequences)
        want = fresh if bool(done[e]) else jax.tree.map(lambda x, e=e: x[e], seqs)
        for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want)):
            np.testing.assert_array_equal(a, np.asarray(b), err_msg=f"episode {e}")
    assert int(new.episodes) == int(size.episodes) + int(jnp.sum(done)) == 3


# ------------------------------------------------- targets and losses on hand-computed arrays
def _rec(**fields):
    from types import SimpleNamespace

    return SimpleNamespace(**fields)


def test_ppo_targets_cut_the_bootstrap_at_episode_ends_by_hand():
    """GAE per (env, AUV) with gamma 0.5, lambda 0.8 (gamma * lambda = 0.4), T = 3, E = 2:
    env 0 ends at step 1, so step 1 bootstraps nothing and step 2 (a new episode, cut off)
    bootstraps the last value; AUV 1 has twice AUV 0's rewards and values, so its targets are
    twice AUV 0's (the AUVs do not mix)."""
    from apaa_jax.training.generalist_learners import PPOLearner

    config = TrainConfig(algo="ppo", network="attention", gamma=0.5, ppo_lambda=0.8)
    learner = PPOLearner(config=config, network=None, optimizer=None)
    r = np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 1.0]])  # (T, E) of AUV 0
    v = np.array([[0.5, 0.0], [1.0, 0.0], [2.0, 0.0]])
    last = np.array([4.0, 2.0])
    done = np.array([[False, False], [True, False], [False, False]])
    two = lambda x: jnp.stack([x, 2 * x], axis=-1)  # noqa: E731  (..., U = 2)
    rec = _rec(reward=two(r), done=jnp.asarray(done), aux={"value": two(v)})
    adv, ret = learner._targets(rec, two(last))
    # env 0: A2 = 3 + 0.5*4 - 2 = 3; A1 = 2 + 0 - 1 = 1 (ended); A0 = (1 + 0.5*1 - 0.5)
    # + 0.4*1 = 1.4. env 1: A2 = 1 + 0.5*2 = 2; A1 = 0 + 0.4*2 = 0.8; A0 = 0.4*0.8 = 0.32.
    want = np.array([[1.4, 0.32], [1.0, 0.8], [3.0, 2.0]])
    np.testing.assert_allclose(adv, two(want), rtol=1e-6)
    np.testing.assert_allclose(ret, two(want + v), rtol=1e-6)


def test_dqn_rows_store_a_zero_discount_after_a_step_that_ended_its_episode():
    """``transitions`` flattens (T, E) step-major, keeps every field in its row, and stores
    gamma, or 0 after a step whose episode ended."""
    from apaa_jax.training.generalist_learners import DQNLearner

    config = TrainConfig(algo="ddqn", network="attention", gamma=0.9)
    learner = DQNLearner(config=config, network=None, optimizer=None)
    T, E = 2, 3  # two AUVs per row
    tag = (10 * np.arange(T)[:, None] + np.arange(E)[None, :]).astype(np.int32)  # (T, E)
    per_auv = lambda x: np.stack([x, x + 100], axis=-1)  # noqa: E731
    done = np.array([[False, True, False], [True, False, False]])
    rec = _rec(obs={"x": jnp.asarray(tag, jnp.float32)}, action=jnp.asarray(per_auv(tag)),
               reward=jnp.asarray(per_auv(tag) * 0.5), next_obs={"x": jnp.asarray(-tag, float)},
               done=jnp.asarray(done), teacher=jnp.asarray(per_auv(tag) + 1))
    rows = learner.transitions(rec)
    order = [0, 1, 2, 10, 11, 12]
    np.testing.assert_allclose(rows.discount, [0.9, 0.0, 0.9, 0.0, 0.9, 0.9], rtol=1e-6)
    np.testing.assert_array_equal(rows.action, per_auv(np.array(order)))
    np.testing.assert_allclose(rows.reward, per_auv(np.array(order)) * 0.5)
    np.testing.assert_array_equal(rows.teacher, per_auv(np.array(order)) + 1)
    np.testing.assert_array_equal(rows.obs["x"], order)
    np.testing.assert_array_equal(rows.next_obs["x"], -np.array(order))


def test_dqn_loss_by_hand_discounts_masks_and_margin():
    """The generalist DDQN loss on two rows of two AUVs (a fake network reads the Q-values
    from the observation, scaled by its parameter): TD target ``r + discount *
    Q_target(s', argmax Q_online(s'))``, 0.5 TD^2 and the large-margin term averaged over the
    real AUVs only (row 1's AUV 1 is padding)."""
    from flax import struct

    from apaa_jax.training.generalist_learners import DQNLearner, EntityTransition

    @struct.dataclass
    class Obs:
        q: jnp.ndarray
        auv_mask: jnp.ndarray

    class Net:
        @staticmethod
        def apply(params, obs):
            return obs.q * params, None

    config = TrainConfig(algo="ddqn", network="attention", imitation_margin=0.8)
    learner = DQNLearner(config=config, network=Net(), optimizer=None)
    batch = EntityTransition(
        obs=Obs(q=jnp.array([[[1.0, 2.0], [3.0, 4.0]], [[2.0, 0.0], [9.0, 9.0]]]),
                auv_mask=jnp.array([[True, True], [True, False]])),
        action=jnp.array([[0, 1], [1, 0]]), reward=jnp.array([[1.0, 1.0], [3.0, 7.0]]),
        next_obs=Obs(q=jnp.array([[[0.0, 1.0], [5.0, 2.0]], [[3.0, 1.0], [1.0, 1.0]]]),
                     auv_mask=jnp.ones((2, 2), bool)),
        discount=jnp.array([0.5, 0.0]), teacher=jnp.array([[0, 0], [1, 0]]))
    online, target = jnp.float32(1.0), jnp.float32(2.0)
    # Row 0: AUV 0 td = 1 + 0.5 * 2*1 - 1 = 1; AUV 1 td = 1 + 0.5 * 2*5 - 4 = 2.
    # Row 1 (terminal): AUV 0 td = 3 - 0 = 3. TD loss (0.5 + 2 + 4.5) / 3.
    # Margins: max(1, 2.8) - 1 = 1.8; max(3, 4.8) - 3 = 1.8; max(2.8, 0) - 0 = 2.8.
    total, parts = learner._loss(online, target, [batch], imitation=False)
    assert float(parts["td_loss"]) == pytest.approx(7.0 / 3.0, rel=1e-6)
    assert float(parts["imitation_loss"]) == pytest.approx(6.4 / 3.0, rel=1e-6)
    assert float(total) == pytest.approx(7.0 / 3.0, rel=1e-6)
    total_bc, _ = learner._loss(online, target, [batch], imitation=True)
    assert float(total_bc) == pytest.approx(13.4 / 3.0, rel=1e-6)
    # Two sizes' minibatches: one mean over all their real AUVs, not a mean of means.
    _, both = learner._loss(online, target, [batch, jax.tree.map(lambda x: x[:1], batch)],
                            imitation=False)
    assert float(both["td_loss"]) == pytest.approx(9.5 / 5.0, rel=1e-6)


def test_env_steps_and_episodes_count_every_size():
    """Three sizes in one run: every iteration rolls out each size with its own key and adds
    ``rollout_steps * num_envs`` steps per size, and the logged episodes are the episodes
    that ended in any size."""
    config = TrainConfig(**dict(TINY_Q, sizes="2x3,3x4,2x2", num_envs=4, rollout_steps=30,
                                batch_size=8, updates_per_round=1), algo="ddqn",
                         interface="macro")
    train = make_generalist_train(config)
    assert train.sizes == ((2, 3), (3, 4), (2, 2))
    gs = jax.jit(train.init)(jax.random.PRNGKey(0))
    after, logs = jax.jit(lambda s: train.chunk(s, 2, "imitation"))(gs)
    assert int(after.env_steps) == 2 * 30 * 4 * 3 and int(after.iteration) == 2
    assert len(after.envs) == 3
    # Episodes of the paper's 2 s steps end within max_steps; count them from the states.
    ended = np.asarray(logs["episodes"])
    assert ended.shape == (2,) and ended.sum() > 0
    # The finished episodes' fractions are fractions: of the targets, and of the largest
    # task reward (N_u times the summed emergencies).
    for name in ("salvage_rate", "task_fraction"):
        v = np.asarray(logs[name])[ended > 0]
        assert ((v >= 0) & (v <= 1)).all() and v.max() > 0, (name, v)
    for envs, (n_u, n_m) in zip(after.envs, train.sizes):
        assert envs.state.auv_pos.shape == (4, n_u, 2) and envs.params.num_targets == n_m


def test_ppo_loss_by_hand_clips_masks_and_takes_one_mean_over_sizes():
    """The generalist PPO loss on hand-made logits (a stand-in network returns them): every
    AUV's logits are ``[0, 0]``, so ``log pi(a) = log 1/2`` and the old log-probabilities
    set each ratio. With clip 0.2 the surrogates are ``min(rho A, clip(rho) A)``:
    ``(2, +1) -> 1.2``, ``(1/2, +1) -> 0.5``, ``(3, -1) -> -3``, ``(1/2, -1) -> -0.8``,
    ``(1, 3) -> 3`` (not symmetric in ``rho -> 1/rho``: new and old are not interchangeable), and a padding AUV (ratio 10) counts for nothing. The two sizes' AUV-steps
    make one mean (5 real ones)."""
    from collections import namedtuple

    from apaa_jax.training.generalist_learners import PPOLearner

    Obs = namedtuple("Obs", "logits value auv_mask")

    class StandIn:
        @staticmethod
        def apply(params, obs):
            return obs.logits, obs.value

    config = TrainConfig(algo="ppo", network="attention", ppo_clip=0.2, ppo_vf_coef=0.5,
                         ppo_ent_coef=0.01)
    learner = PPOLearner(config=config, network=StandIn(), optimizer=None)
    half = np.log(0.5)

    def batch(ratio, adv, value, ret, mask):
        n = len(ratio)
        return {"obs": Obs(jnp.zeros((1, n, 2)), jnp.asarray([value], jnp.float32),
                           jnp.asarray([mask])),
                "action": jnp.zeros((1, n), jnp.int32),
                "logp": jnp.asarray([half - np.log(ratio)], jnp.float32),
                "adv": jnp.asarray([adv], jnp.float32), "ret": jnp.asarray([ret], jnp.float32),
                "teacher": jnp.ones((1, n), jnp.int32)}

    batches = [batch([2.0, 0.5, 3.0], [1.0, 1.0, -1.0], [1.0, 2.0, 3.0], [0.0, 2.0, 5.0],
                     [True, True, True]),
               batch([0.5, 1.0, 10.0], [-1.0, 3.0, 5.0], [0.0, 1.0, 100.0], [1.0, 1.0, 0.0],
                     [True, True, False])]
    total, m = learner._loss(None, batches, imitation=False)  # noqa: SLF001
    pg = -(1.2 + 0.5 - 3.0 - 0.8 + 3.0) / 5
    vf = 0.5 * (1.0 + 0.0 + 4.0 + 1.0 + 0.0) / 5
    np.testing.assert_allclose(m["policy_loss"], pg, rtol=1e-5)
    np.testing.assert_allclose(m["value_loss"], vf, rtol=1e-6)
    np.testing.assert_allclose(m["entropy"], np.log(2.0), rtol=1e-6)
    np.testing.assert_allclose(m["imitation_loss"], np.log(2.0), rtol=1e-6)
    np.testing.assert_allclose(total, pg + 0.5 * vf - 0.01 * np.log(2.0), rtol=1e-5)
    # A distillation phase: the teacher's cross-entropy and the value, no surrogate.
    total, _ = learner._loss(None, batches, imitation=True)  # noqa: SLF001
    np.testing.assert_allclose(total, np.log(2.0) + 0.5 * vf, rtol=1e-6)


def test_dqn_target_follows_every_period_updates_counted_from_one():
    """One iteration makes ``updates_per_round = 3`` gradient updates, numbered 1, 2, 3
    (the target starts as the initial network). With ``target_period`` 2 the target is the
    network after update 2: neither the iteration's last network (a count from 0 syncs after
    updates 1 and 3) nor the initial one (no sync)."""
    config = TrainConfig(**dict(TINY_Q, target_period=2, updates_per_round=3),
                         algo="ddqn", interface="macro")
    train = make_generalist_train(config)
    gs = jax.jit(train.init)(jax.random.PRNGKey(0))
    after, _ = jax.jit(lambda s: train.chunk(s, 1, "learn"))(gs)
    assert int(after.learner.shared.updates) == 3
    target = jax.tree.leaves(after.learner.shared.target_params)
    assert not all(np.array_equal(t, p) for t, p in zip(target, jax.tree.leaves(after.params)))
    assert not all(np.array_equal(t, p) for t, p in zip(target, jax.tree.leaves(gs.params)))


def test_each_size_samples_its_minibatch_with_its_own_key():
    """Two pools holding the same 64 rows: each size's minibatch is the uniform sample of
    its own split key, so the two differ (one key for both would draw the same rows)."""
    from apaa_jax.learners import replay_buffer as rb
    from apaa_jax.training.generalist_learners import sample_per_size

    rows = jnp.arange(64, dtype=jnp.int32)
    zero = jnp.zeros((), jnp.float32)
    example = rb.Transition(obs=rows[0], action=rows[0], reward=zero, next_obs=rows[0],
                            discount=zero)
    pool = rb.add_masked(rb.init_buffer(example, 64), rb.Transition(
        obs=rows, action=rows, reward=rows * 0.0, next_obs=rows, discount=rows * 0.0),
        jnp.ones(64, bool))
    key = jax.random.PRNGKey(3)
    a, b = sample_per_size([pool, pool], key, 16)
    ka, kb = jax.random.split(key, 2)
    np.testing.assert_array_equal(a.action, rb.sample_uniform(pool, ka, 16).action)
    np.testing.assert_array_equal(b.action, rb.sample_uniform(pool, kb, 16).action)
    assert not np.array_equal(a.action, b.action)


def test_log_softmax_at_picks_each_row_s_action_from_its_own_distribution():
    from apaa_jax.training.generalist_learners import _log_softmax_at

    # Rows of a (2, 2, 3) batch, as (steps, AUVs, choices): a uniform row -> log(1/3); logits
    # 1, 2, 3 at action 2 -> 3 - logsumexp; at action 0 -> 1 - logsumexp; logits 0, ln 3, 0
    # at action 1 -> log(3/5).
    lse = np.log(np.e + np.e**2 + np.e**3)
    logits = jnp.array([[[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]],
                        [[1.0, 2.0, 3.0], [0.0, np.log(3.0), 0.0]]])
    got = np.asarray(_log_softmax_at(logits, jnp.array([[1, 2], [0, 1]])))
    want = [[np.log(1 / 3), 3.0 - lse], [1.0 - lse, np.log(3 / 5)]]
    np.testing.assert_allclose(got, want, rtol=1e-6)


def test_advantages_are_standardized_over_the_real_steps_of_every_size():
    from apaa_jax.training.generalist_learners import ADVANTAGE_EPS, standardize_advantages

    # Two sizes: the real advantages are 1, 3 and 5 (mean 3, population sd sqrt(8/3)); the
    # padded 99 is neither counted nor kept.
    a, b = standardize_advantages([jnp.array([1.0, 3.0, 99.0]), jnp.array([5.0])],
                                  [jnp.array([True, True, False]), jnp.array([True])])
    sd = np.sqrt(8 / 3) + ADVANTAGE_EPS
    np.testing.assert_allclose(np.asarray(a), [-2 / sd, 0.0, 0.0], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(b), [2 / sd], rtol=1e-6)
    # eps is added to the sd: at an sd of 1e-8 it halves the result (and equal advantages
    # give zeros, not NaN).
    (c,) = standardize_advantages([jnp.array([0.0, 2e-8])], [jnp.array([True, True])])
    np.testing.assert_allclose(np.asarray(c), [-0.5, 0.5], rtol=1e-4)
    (d,) = standardize_advantages([jnp.array([4.0, 4.0])], [jnp.array([True, True])])
    assert np.all(np.asarray(d) == 0.0)


def test_an_apaa_run_s_summary_holds_its_final_state_s_amended_held_out_scores(tmp_path,
                                                                              compile_cache):
    """A finished generalist APAA run adds ``heldout_amended`` to its summary (in memory and
    in ``summary.json``): the amended greedy policy of the run's final state on the curve's
    held-out scenarios, as :func:`amended_heldout` computes it from that state."""
    import json

    from apaa_jax.env import paper_params
    from apaa_jax.training.generalist_loop import amended_heldout, heldout_batches, run_generalist

    config = TrainConfig(**TINY_Q, algo="apaa", interface="macro", apaa_key="emergency",
                         amend_after=0, learn_iterations=2, eval_scenarios=8, iters_per_call=2)
    out = tmp_path / "apaa"
    result = run_generalist(config, paper_params(), out, progress=False, log=lambda *a: None)
    stored = json.loads((out / "summary.json").read_text())["heldout_amended"]
    assert stored == result.summary["heldout_amended"] and set(stored) == {"2x3"}
    want = amended_heldout(result.train, result.state,
                           heldout_batches(result.train, config.generalist.eval_scenarios))
    assert stored == want


def test_finished_totals_by_hand_each_environment_its_own_emergencies():
    from types import SimpleNamespace

    from apaa_jax.training.generalist import finished_totals

    # Three environments of 2 AUVs and 2 targets; the first and last ended. Their summed
    # emergencies are 4 and 2 (the one still running has 10): task shares 4 / (2 * 4) and
    # 1 / (2 * 2); salvaged shares 1 / 2 and 2 / 2.
    done = jnp.array([True, False, True])
    metrics = SimpleNamespace(salvaged=jnp.array([1, 2, 2]),
                              task_reward=jnp.array([4.0, 7.0, 1.0]))
    params = SimpleNamespace(scenario=SimpleNamespace(
        target_emergency=jnp.array([[1.0, 3.0], [5.0, 5.0], [2.0, 0.0]])))
    template = SimpleNamespace(num_auvs=2, num_targets=2)
    got = {k: float(v) for k, v in finished_totals(done, metrics, params, template).items()}
    assert got == pytest.approx({"episodes": 2.0, "salvage_rate": 1.5, "task_fraction": 0.75})


def test_masked_epsilon_greedy_explores_row_by_row():
    # 2000 rows, two valid choices of three, the greedy one is choice 0: each row explores
    # on its own draw (probability 0.5) and then picks either valid choice, so about a
    # quarter of the rows (not all or none) take choice 2; the masked choice 1 never.
    rows = 2000
    preference = jnp.tile(jnp.array([1.0, 5.0, 0.0]), (rows, 1))
    valid = jnp.tile(jnp.array([True, False, True]), (rows, 1))
    a = np.asarray(epsilon_greedy_masked(jax.random.PRNGKey(7), preference, valid, 0.5))
    assert set(np.unique(a)) <= {0, 2}
    share = float(np.mean(a == 2))
    assert 0.2 < share < 0.3, share
