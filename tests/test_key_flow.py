"""Where the training loop's randomness comes from (``apaa_jax.training.make_train``).

The runner key is split every iteration into the next runner key, the collection key and
the learning key, and never reused (``RunnerState.key``). These tests check it through what
the loop does: at ``eps = 1`` every action is a fresh uniform draw, so a key reused across
steps, environments or iterations shows up as repeated actions or repeated episodes, and
the learning step is compared with ``learn`` called on each candidate key.

The fused ``iteration`` and ``learn`` compiled on its own are two XLA programs, fused and
contracted each in its own way (on AVX2-only CPUs they differ in the last bits), so they are
compared within ``tests.trees``' cross-program tolerance, and each wrong key is checked to
land far outside it: the tolerance cannot hide a wrong key.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from apaa_jax.env import EnvParams, make_scenario, reset
from apaa_jax.env.observation import agent_view
from apaa_jax.training.config import TrainConfig
from apaa_jax.training.make_train import make_train
from tests.trees import assert_trees_close, trees_close

E, N_U, T = 2, 2, 20


def _params():
    # Each AUV 2 m south of its own target, no eddies (tests/test_training.py's scenario).
    sc = make_scenario(auv_pos=[[3, 3], [7, 7]], auv_speed=[1, 1], auv_power=[3, 3],
                       auv_energy=[600, 600], target_pos=[[3, 5], [7, 5]], target_weight=[2, 2],
                       target_emergency=[8, 8], eddy_center=np.zeros((0, 2)),
                       eddy_strength=np.zeros((0,)))
    return EnvParams(scenario=sc, max_steps=T)


# eps stays 1 (eps_decay = 1): every action is uniform over the 17, whatever Q says.
CFG = TrainConfig(algo="ddqn", episodes=8, num_envs=E, eps0=1.0, eps_decay=1.0, hidden=8,
                  layers=1, batch_size=8, buffer_size=128, updates_per_round=1, target_period=50,
                  lr=1e-2)


@pytest.fixture(scope="module")
def train():
    return make_train(CFG, _params())


@pytest.fixture(scope="module")
def compiled(train):
    return {"collect": jax.jit(train.collect), "iteration": jax.jit(train.iteration),
            "learn": jax.jit(train.agent.learn)}


@pytest.fixture(scope="module")
def rs0(train):
    return train.init(jax.random.PRNGKey(3))


def _leaves_equal(a, b) -> bool:
    return all(np.array_equal(np.asarray(x), np.asarray(y))
               for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))


def _valid_actions(batch, env):
    valid = np.asarray(batch.valid[env])
    return np.asarray(batch.transitions.action[env])[valid]  # (steps, N_u)


def test_each_step_draws_its_own_actions(compiled, rs0):
    batch = compiled["collect"](rs0.agent, jax.random.PRNGKey(11), rs0.episodes)
    for env in range(E):
        acts = _valid_actions(batch, env)
        assert acts.shape[0] >= 10
        for auv in range(N_U):
            # 20 uniform draws over 17 actions: all alike has probability 17^-19; fewer than
            # 5 distinct values is below 1e-9.
            assert len(set(acts[:, auv].tolist())) >= 5, (env, auv, acts[:, auv])


def test_environments_and_auvs_draw_apart(compiled, rs0):
    batch = compiled["collect"](rs0.agent, jax.random.PRNGKey(11), rs0.episodes)
    a0, a1 = _valid_actions(batch, 0), _valid_actions(batch, 1)
    n = min(len(a0), len(a1))
    assert not np.array_equal(a0[:n], a1[:n])  # per-environment keys
    assert not np.array_equal(a0[:, 0], a0[:, 1])  # per-AUV draws
    # The collection is a function of its key: the same key replays it, another does not.
    again = compiled["collect"](rs0.agent, jax.random.PRNGKey(11), rs0.episodes)
    assert _leaves_equal(batch.transitions, again.transitions)
    other = compiled["collect"](rs0.agent, jax.random.PRNGKey(12), rs0.episodes)
    assert not np.array_equal(np.asarray(other.transitions.action),
                              np.asarray(batch.transitions.action))


def test_iteration_collects_and_learns_with_separate_keys(train, compiled, rs0):
    rs1, out = compiled["iteration"](rs0)
    key, k_collect, k_learn = jax.random.split(rs0.key, 3)
    batch = compiled["collect"](rs0.agent, k_collect, rs0.episodes)
    # The episodes of the iteration are those of the collection key (at eps = 1 the actions
    # are the key's draws, compared exactly; the metrics within the tolerance)...
    assert_trees_close(out["metrics"], batch.final_state.metrics)
    other = compiled["collect"](rs0.agent, k_learn, rs0.episodes)
    assert not trees_close(out["metrics"], other.final_state.metrics)
    # ... and the learner is that batch learned with the learning key, not the collection
    # key (nor the runner key, nor the next runner key); learn does depend on its key, so
    # each of those lands outside the tolerance.
    learned = compiled["learn"](rs0.agent, k_learn, batch)
    assert_trees_close(rs1.agent, learned)
    for k in (k_collect, rs0.key, key):
        assert not trees_close(rs1.agent.params, compiled["learn"](rs0.agent, k, batch).params)
    # The next runner key is the third part of the split, new and distinct from both.
    assert np.array_equal(np.asarray(rs1.key), np.asarray(key))
    keys = {tuple(np.asarray(k).tolist()) for k in (rs0.key, key, k_collect, k_learn)}
    assert len(keys) == 4
    assert int(rs1.episodes) == int(rs0.episodes) + E


def test_runner_key_advances_every_iteration(compiled, rs0):
    rs1, out1 = compiled["iteration"](rs0)
    rs2, out2 = compiled["iteration"](rs1)
    # At eps = 1 the two iterations' episodes differ only through their keys.
    for field in ("tcr", "energy_used"):
        assert not np.array_equal(np.asarray(getattr(out1["metrics"], field)),
                                  np.asarray(getattr(out2["metrics"], field)))
    assert not np.array_equal(np.asarray(rs1.key), np.asarray(rs0.key))
    assert not np.array_equal(np.asarray(rs2.key), np.asarray(rs1.key))
    np.testing.assert_array_equal(np.asarray(out2["epsilon"]), 1.0)
    assert int(rs2.episodes) == 2 * E


def test_init_splits_agent_and_runner_keys(train):
    key = jax.random.PRNGKey(5)
    rs = train.init(key)
    k_agent, k_run = jax.random.split(key)
    assert np.array_equal(np.asarray(rs.key), np.asarray(k_run))
    assert _leaves_equal(rs.agent.params, train.agent.init(k_agent).params)
    assert int(rs.episodes) == 0
    assert not _leaves_equal(train.init(jax.random.PRNGKey(6)).agent.params, rs.agent.params)
    assert float(jnp.asarray(rs.agent.epsilon)) == 1.0


def test_step_draws_come_from_the_per_step_keys(compiled, rs0):
    # The loop draws every step's numbers before it runs. Step t of env e must still use
    # split(fold_in(k_steps, t), E)[e] -> k_act, and the agent's draw from k_act: at eps = 1
    # the action is the uniform action of that draw.
    key = jax.random.PRNGKey(11)
    batch = compiled["collect"](rs0.agent, key, rs0.episodes)
    _, k_steps = jax.random.split(key)
    for env in range(E):
        acts = _valid_actions(batch, env)
        for t in range(acts.shape[0]):
            k = jax.random.split(jax.random.fold_in(k_steps, t), E)[env]
            k_act = jax.random.split(k)[0]
            _, k_action = jax.random.split(k_act)
            want = jax.random.randint(k_action, (N_U,), 0, 17, jnp.int32)
            np.testing.assert_array_equal(acts[t], np.asarray(want), err_msg=f"env {env} t {t}")


@pytest.mark.parametrize("algo", ["ddqn", "apaa", "ppo"])
def test_act_is_act_drawn_on_draw(algo):
    # act(key) and act_drawn(draw(key)) are one choice in two parts (agents.py); eps = 0.5
    # takes both branches of epsilon-greedy across the keys.
    cfg = TrainConfig(algo=algo, episodes=8, num_envs=E, eps0=0.5, hidden=8, layers=1,
                      batch_size=8, buffer_size=128)
    tr = make_train(cfg, _params())
    rs = tr.init(jax.random.PRNGKey(2))
    obs, state = reset(None, _params())
    view = agent_view(state, obs)
    episode = jnp.asarray(3, jnp.int32)
    act = jax.jit(lambda k: tr.agent.act(rs.agent, k, view, episode, _params()))
    drawn = jax.jit(lambda k: tr.agent.act_drawn(rs.agent, tr.agent.draw(k, N_U), view, episode,
                                                 _params()))
    seen = set()
    for i in range(12):
        k = jax.random.PRNGKey(100 + i)
        a, b = np.asarray(act(k)), np.asarray(drawn(k))
        np.testing.assert_array_equal(a, b)
        seen.update(a.tolist())
    assert len(seen) >= 3  # the keys matter


def test_round_samples_each_update_from_its_own_key():
    # train_round draws the G uniform batches of a round at once; each update must still
    # use its own key of split(key, G), in order, as the one-at-a-time update does.
    cfg = dataclasses.replace(CFG, updates_per_round=3)
    tr = make_train(cfg, _params())
    learner = tr.agent.learner
    rs = tr.init(jax.random.PRNGKey(4))
    batch = jax.jit(tr.collect)(rs.agent, jax.random.PRNGKey(9), rs.episodes)
    state = jax.jit(tr.agent.store)(rs.agent, batch)
    key = jax.random.PRNGKey(21)
    got = jax.jit(learner.train_round)(state, key)
    want = state
    update = jax.jit(learner.update)
    for k in jax.random.split(key, 3):
        want = update(want, k)
    want = want.replace(epsilon=jnp.maximum(want.epsilon * learner.eps_decay, learner.eps_min))
    # One scanned program against three calls of another: within the tolerance.
    assert_trees_close(got, want)
    # ... and the order matters: the same keys reversed give another state.
    other = state
    for k in jax.random.split(key, 3)[::-1]:
        other = update(other, k)
    assert not trees_close(got.params, other.params)
