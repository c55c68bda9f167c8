"""Where the training loop's randomness comes from (``apaa_jax.training.make_train``).

The runner key is split every iteration into the next runner key, the collection key and
the learning key, and never reused (``RunnerState.key``). These tests check it through what
the loop does: at ``eps = 1`` every action is a fresh uniform draw, so a key reused across
steps, environments or iterations shows up as repeated actions or repeated episodes, and
the learning step is compared with ``learn`` called on each candidate key.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from apaa_jax.env import EnvParams, make_scenario
from apaa_jax.training.config import TrainConfig
from apaa_jax.training.make_train import make_train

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
    # The episodes of the iteration are those of the collection key...
    assert _leaves_equal(out["metrics"], batch.final_state.metrics)
    # ... and the learner is that batch learned with the learning key, not the collection
    # key (nor the runner key); learn does depend on its key, so the three differ.
    learned = compiled["learn"](rs0.agent, k_learn, batch)
    assert _leaves_equal(rs1.agent, learned)
    for k in (k_collect, rs0.key, key):
        assert not _leaves_equal(rs1.agent.params, compiled["learn"](rs0.agent, k, batch).params)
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
