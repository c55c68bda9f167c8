"""Whole episodes (:mod:`apaa_jax.play.rollout`) against a Python loop of ``reset`` and
``step`` with the key chain written out by hand, and the ``--policy`` name table
(:mod:`apaa_jax.named_policies`) with its loaders replaced by recorders. Small sizes (2 AUVs,
3 targets, 6 steps): every program here compiles in about a second."""

from __future__ import annotations

from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import apaa_jax.named_policies as named
from apaa_jax.env.environment import reset, step
from apaa_jax.play.rollout import play, replay, rollout
from apaa_jax.policies import CLASSICAL
from apaa_jax.training.config import SEARCH_BUDGET
from apaa_jax.training.generalist import size_template
from apaa_jax.training.rundir import RunDirError

STEPS = 6


@pytest.fixture(scope="module")
def params():
    return size_template(2, 3, max_steps=STEPS)


def _key_policy(key, state, params):
    """Actions drawn from the key (0..16), so a wrong key gives other actions, and shifted by
    the scenario's step limit, so a policy that is not handed the scenario fails."""
    drawn = jax.random.randint(key, (state.auv_pos.shape[0],), 0, 17)
    return ((drawn + params.max_steps) % 17).astype(jnp.int32)


def _looped(key, params, num_steps):
    """The rollout by hand: reset with the second half of the first split, then step ``t``
    takes key ``split(key, num_steps)[t]``, whose first half picks the actions."""
    key, reset_key = jax.random.split(key)
    _, state = reset(reset_key, params)
    actions, rewards, dones, valid = [], [], [], []
    for k in jax.random.split(key, num_steps):
        k_act, k_step = jax.random.split(k)
        a = _key_policy(k_act, state, params)
        _, state, r, d, info = step(k_step, state, a, params)
        actions.append(np.asarray(a))
        rewards.append(np.asarray(r))
        dones.append(bool(d))
        valid.append(bool(info["valid"]))
    return state, np.stack(actions), np.stack(rewards), dones, valid


def test_rollout_is_the_loop_of_steps_with_its_key_chain(params):
    key = jax.random.PRNGKey(11)
    s0, final, traj = jax.jit(rollout, static_argnums=(2, 3))(key, params, _key_policy, 4)
    state, actions, rewards, dones, valid = _looped(key, params, 4)
    np.testing.assert_array_equal(np.asarray(traj.actions), actions)
    np.testing.assert_allclose(np.asarray(traj.reward), rewards, rtol=1e-5, atol=1e-5)
    assert np.asarray(traj.done).tolist() == dones
    assert np.asarray(traj.valid).tolist() == valid
    assert int(final.t) == int(state.t) == 4
    np.testing.assert_allclose(np.asarray(final.auv_pos), np.asarray(state.auv_pos), rtol=1e-5)
    # The trajectory's states are the states after each step; the last is the final one.
    np.testing.assert_array_equal(np.asarray(traj.state.t), [1, 2, 3, 4])
    np.testing.assert_array_equal(np.asarray(traj.state.auv_pos[-1]), np.asarray(final.auv_pos))
    # The initial state is reset's, before any step.
    assert int(s0.t) == 0
    np.testing.assert_array_equal(np.asarray(s0.auv_pos), np.asarray(params.scenario.auv_pos))


def test_rollout_runs_max_steps_by_default_and_play_is_it_compiled(params):
    key = jax.random.PRNGKey(5)
    _, final, traj = play(key, params, _key_policy)
    assert traj.actions.shape == (STEPS, 2)
    assert traj.reward.shape == (STEPS, 2)
    want, actions, _, _, _ = _looped(key, params, STEPS)
    assert int(final.t) == int(want.t)
    np.testing.assert_array_equal(np.asarray(traj.actions), actions)


def test_replay_steps_the_given_actions_from_reset(params):
    actions = np.array([[3, 9], [16, 0], [1, 1]], np.int64)  # int64 in, int32 stepped
    s0, final, traj = replay(params, actions)
    _, state = reset(None, params)
    assert int(s0.t) == 0
    rewards = []
    for a in actions:
        _, state, r, _, _ = step(None, state, jnp.asarray(a, jnp.int32), params)
        rewards.append(np.asarray(r))
    assert traj.actions.dtype == jnp.int32
    np.testing.assert_array_equal(np.asarray(traj.actions), actions)
    np.testing.assert_allclose(np.asarray(traj.reward), np.stack(rewards), rtol=1e-5, atol=1e-5)
    assert int(final.t) == 3
    np.testing.assert_allclose(np.asarray(final.auv_pos), np.asarray(state.auv_pos), rtol=1e-5)
    np.testing.assert_array_equal(np.asarray(traj.valid), [True, True, True])
    # The trajectory's states are the states after each step.
    np.testing.assert_array_equal(np.asarray(traj.state.t), [1, 2, 3])
    np.testing.assert_array_equal(np.asarray(traj.state.auv_pos[-1]), np.asarray(final.auv_pos))
    # Integer-valued floats (as a JSON reader may hand them over) are the same actions.
    _, _, as_floats = replay(params, actions.astype(np.float32))
    assert as_floats.actions.dtype == jnp.int32
    np.testing.assert_array_equal(np.asarray(as_floats.reward), np.asarray(traj.reward))


def test_replay_of_a_rollouts_actions_reproduces_it(params):
    _, final, traj = play(jax.random.PRNGKey(2), params, _key_policy)
    _, again, traj2 = replay(params, traj.actions)
    np.testing.assert_allclose(np.asarray(traj2.reward), np.asarray(traj.reward),
                               rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(np.asarray(traj2.done), np.asarray(traj.done))
    assert int(again.t) == int(final.t)


# ---- the name table -------------------------------------------------------------------


def test_every_classical_name_is_its_allocator_and_learned_names_are_listed():
    for name, fn in CLASSICAL.items():
        assert named.policy_from_spec(name) is fn
    assert named.policy_from_spec("learned") is named.learned_policy
    assert named.policy_from_spec("learned-v1") is named.learned_v1_policy
    assert sorted(named.POLICIES) == sorted([*CLASSICAL, "learned", "learned-v1",
                                             "learned-search"])


def test_an_unknown_spec_names_every_choice():
    with pytest.raises(ValueError) as err:
        named.policy_from_spec("nosuch")
    assert str(err.value) == (f"--policy must be one of {sorted(named.POLICIES)} or run:DIR, "
                              "got 'nosuch'")


def test_run_specs_load_the_directory_after_the_prefix(monkeypatch):
    seen = []
    monkeypatch.setattr(named, "policy_from_run", lambda d: seen.append(d) or "the run")
    assert named.policy_from_spec("run:runs/a:b") == "the run"
    assert seen == ["runs/a:b"]


def test_learned_search_takes_its_budget_or_the_default(monkeypatch):
    seen = []
    monkeypatch.setattr(named, "learned_search_policy", lambda b: seen.append(b) or b)
    assert named.policy_from_spec("learned-search") == SEARCH_BUDGET
    assert named.policy_from_spec("learned-search", search_budget=SEARCH_BUDGET + 2) == (
        SEARCH_BUDGET + 2)
    assert seen == [SEARCH_BUDGET, SEARCH_BUDGET + 2]


def test_the_shipped_weights_are_loaded_once_by_name(monkeypatch, tmp_path):
    import apaa_jax.training.generalist_loop as loop

    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "params.msgpack").write_bytes(b"")
    (tmp_path / "empty").mkdir()
    monkeypatch.setattr(named, "PRETRAINED_DIRS", {n: tmp_path / n for n in ("a", "b", "empty")})
    monkeypatch.setattr(named, "_PRETRAINED", {})
    loads = []
    monkeypatch.setattr(loop, "load_generalist", lambda folder: loads.append(folder) or folder.name)
    assert named._weights("a") == "a"
    assert named._weights("a") == "a"
    assert named._weights("b") == "b"
    assert loads == [tmp_path / "a", tmp_path / "b"]
    with pytest.raises(RunDirError) as err:
        named._weights("empty")
    assert str(err.value) == (f"the pretrained generalist 'empty' is missing from "
                              f"'{tmp_path / 'empty'}'")


def test_the_pretrained_policies_are_wired_to_their_weights(monkeypatch):
    import apaa_jax.training.generalist as gen

    config = SimpleNamespace(interface="the interface")
    monkeypatch.setattr(named, "_weights", lambda name: (config, f"net {name}", f"w {name}"))
    monkeypatch.setattr(gen, "network_policy",
                        lambda net, w, interface: lambda k, s, p: (net, w, interface, k, s, p))
    monkeypatch.setattr(gen, "search_policy", lambda net, w, budget: (net, w, budget))
    assert named.learned_policy(1, 2, 3) == ("net learned", "w learned", "the interface", 1, 2, 3)
    assert named.learned_v1_policy(1, 2, 3) == ("net learned-v1", "w learned-v1",
                                                 "the interface", 1, 2, 3)
    assert named.pretrained_policy()(0, 0, 0)[0] == "net learned"
    assert named.learned_search_policy() == ("net learned", "w learned", SEARCH_BUDGET)
    assert named.learned_search_policy(4, "learned-v1") == ("net learned-v1", "w learned-v1", 4)
    # The table's learned-search entry plays the default budget's search policy.
    monkeypatch.setattr(named, "learned_search_policy",
                        lambda budget=SEARCH_BUDGET: lambda k, s, p: (budget, k, s, p))
    assert named.POLICIES["learned-search"](1, 2, 3) == (SEARCH_BUDGET, 1, 2, 3)


def test_the_shipped_folders_are_inside_the_package():
    assert named.PRETRAINED_DIR == named.PRETRAINED_DIRS["learned"]
    for name, sub in (("learned", "generalist"), ("learned-v1", "generalist_v1")):
        folder = named.PRETRAINED_DIRS[name]
        assert folder.parent.name == "pretrained" and folder.name == sub
        assert (folder / "params.msgpack").exists() and (folder / "config.json").exists()
