"""The JaxMARL and gymnax adapters (docs/ecosystem.md), checked with each library's own
``LogWrapper`` against the native environment.

Each test rolls out a batch of envs under ``jit(vmap(scan))`` for longer than an episode, so
the adapters auto-reset several times, with an epsilon-greedy policy on the observations:
the greedy envs salvage both targets (termination), the random ones hit the time limit
(truncation). The native env is then replayed with the same actions, reset by hand when an
episode ends, and the episode returns the wrappers logged must equal its TCR.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from apaa_jax.env import NUM_ACTIONS, EnvParams, load_scenario, make_scenario, obs_dim, reset, step
from apaa_jax.env.actions import DIRECTIONS
from tests.tiny import tiny_scenario

jaxmarl_baselines = pytest.importorskip("jaxmarl.wrappers.baselines")
gymnax_purerl = pytest.importorskip("gymnax.wrappers.purerl")

from apaa_jax.adapters.gymnax import (  # noqa: E402
    MAX_FLAT_ACTIONS,
    METRICS,
    AUVSalvageGymnax,
    GymnaxEnvParams,
    JointDiscrete,
    check_flat_actions,
    flat_to_joint,
    joint_to_flat,
    max_flat_auvs,
)
from apaa_jax.adapters.jaxmarl import AUVSalvageMARL  # noqa: E402

STEPS = 48  # 20-step episodes: at least two auto-resets per env
EPSILON = jnp.array([0.0, 0.2, 0.6, 1.0])  # one env per entry


@pytest.fixture(scope="module")
def params(tmp_path_factory):
    return load_scenario(tiny_scenario(tmp_path_factory.mktemp("adapters") / "tiny.json"))


def greedy_actions(obs, n_u, n_m):
    """Full speed towards the nearest open target, read from the observations alone."""
    own = obs[:, :2]
    start = 6 + 4 * (n_u - 1)
    tgt = obs[:, start:start + 5 * n_m].reshape(obs.shape[0], n_m, 5)
    is_open = (tgt[..., 4] == 0) & (tgt[..., 2] > 0)
    d = tgt[..., :2] - own[:, None]
    nearest = jnp.argmin(jnp.where(is_open, jnp.linalg.norm(d, axis=-1), jnp.inf), axis=1)
    heading = d[jnp.arange(obs.shape[0]), nearest]
    return (1 + jnp.argmax(heading @ jnp.asarray(DIRECTIONS).T, axis=1)).astype(jnp.int32)


def eps_greedy(key, obs, eps, n_u, n_m):
    k1, k2 = jax.random.split(key)
    rand = jax.random.randint(k1, (n_u,), 0, NUM_ACTIONS, jnp.int32)
    return jnp.where(jax.random.uniform(k2, (n_u,)) < eps, rand, greedy_actions(obs, n_u, n_m))


def native_episodes(params, actions):
    """The native env on ``actions`` ``(T, N_u)`` with a hand reset after each episode:
    per step, whether it ended an episode, the episode's metrics so far and its length."""
    _, s0 = reset(jax.random.PRNGKey(0), params)

    def body(s, a):
        _, s2, _, done, info = step(jax.random.PRNGKey(0), s, a, params)
        out = (done, info["terminated"], s2.metrics, s2.t)
        return jax.tree.map(lambda r, x: jnp.where(done, r, x), s0, s2), out

    return jax.lax.scan(body, s0, actions)[1]


def running_return(rewards, ended):
    """``(E, T)`` return of the current episode after each step, restarting after an end."""
    rewards, ended = np.asarray(rewards), np.asarray(ended)
    out, acc = np.zeros_like(rewards), np.zeros(rewards.shape[0], rewards.dtype)
    for t in range(rewards.shape[1]):
        acc = acc + rewards[:, t]
        out[:, t] = acc
        acc = np.where(ended[:, t], 0.0, acc)
    return out


def check_against_native(params, actions, ended, returns, lengths, infos):
    """``ended``, ``lengths`` ``(E, T)``, ``returns`` ``(E, T)`` team return of the episode
    each step ended (as the wrapper logged it), ``infos`` the adapter's metrics ``(E, T)``."""
    done, terminated, metrics, t = jax.jit(jax.vmap(native_episodes, in_axes=(None, 0)))(
        params, actions)
    np.testing.assert_array_equal(ended, done)
    assert np.asarray(done).sum(axis=1).min() >= 2  # every env auto-reset at least twice
    # Both kinds of ending occur: the tests cover termination and truncation.
    assert np.asarray(terminated).any() and (np.asarray(done) & ~np.asarray(terminated)).any()
    done = np.asarray(done)
    np.testing.assert_allclose(np.asarray(returns)[done], np.asarray(metrics.tcr)[done],
                               rtol=1e-5, atol=1e-4)
    np.testing.assert_array_equal(np.asarray(lengths)[done], np.asarray(t)[done])
    for m in METRICS:
        np.testing.assert_allclose(infos[m], getattr(metrics, m), rtol=1e-5, atol=1e-4)


# ------------------------------------------------------------------------------ JaxMARL


@pytest.fixture(scope="module")
def marl_rollout(params):
    env = jaxmarl_baselines.LogWrapper(AUVSalvageMARL(params))
    n_u, n_m = params.num_auvs, params.num_targets

    def one_env(key, eps):
        obs, state = env.reset(key)

        def body(carry, key):
            obs, state = carry
            k_act, k_step = jax.random.split(key)
            joint = eps_greedy(k_act, jnp.stack([obs[a] for a in env.agents]), eps, n_u, n_m)
            actions = {a: joint[i] for i, a in enumerate(env.agents)}
            obs, state, rew, dones, info = env.step(k_step, state, actions)
            return (obs, state), (joint, rew, dones, info)

        return jax.lax.scan(body, (obs, state), jax.random.split(key, STEPS))[1]

    keys = jax.random.split(jax.random.PRNGKey(1), EPSILON.shape[0])
    return env, jax.jit(jax.vmap(one_env))(keys, EPSILON)


def test_jaxmarl_interface(params):
    env = AUVSalvageMARL(params)
    assert env.agents == ["auv_0", "auv_1"] and env.num_agents == 2
    obs, state = env.reset(jax.random.PRNGKey(0))
    for a in env.agents:
        space = env.observation_space(a)
        assert type(space).__name__ == "Box" and space.shape == (obs_dim(2, 2),)
        assert obs[a].shape == space.shape and bool(space.contains(obs[a]))
        assert type(env.action_space(a)).__name__ == "Discrete"
        assert env.action_space(a).n == NUM_ACTIONS == 17
    avail = env.get_avail_actions(state)
    assert all(bool(avail[a].all()) and avail[a].shape == (NUM_ACTIONS,) for a in env.agents)
    # A separately compiled observation may round an ulp differently from reset's.
    np.testing.assert_allclose(jax.jit(env.get_obs)(state)["auv_1"], obs["auv_1"], rtol=0,
                               atol=1e-6)
    with pytest.raises(ValueError, match="individual"):
        AUVSalvageMARL(params, reward="shared")


def test_jaxmarl_logwrapper_returns_equal_native_tcr(params, marl_rollout):
    env, (joint, rew, dones, info) = marl_rollout
    assert joint.shape == (EPSILON.shape[0], STEPS, 2)
    assert set(dones) == {"__all__", "auv_0", "auv_1"}
    for a in env.agents:
        np.testing.assert_array_equal(dones[a], dones["__all__"])
    # Infos are per agent (JaxMARL's baselines reshape them to one value per actor).
    assert all(v.shape == (EPSILON.shape[0], STEPS, 2) for v in info.values())
    ended = info["returned_episode"][..., 0]
    np.testing.assert_array_equal(ended, dones["__all__"])
    # Individual rewards: the agents' returns sum to the team's.
    team_return = info["returned_episode_returns"].sum(-1)
    np.testing.assert_allclose(running_return(rew["auv_0"] + rew["auv_1"], ended),
                               info["tcr"][..., 0], rtol=1e-5, atol=1e-4)
    check_against_native(params, joint, ended, team_return,
                         info["returned_episode_lengths"][..., 0],
                         {m: info[m][..., 0] for m in METRICS})
    term, trunc = np.asarray(info["terminated"][..., 0]), np.asarray(info["truncated"][..., 0])
    np.testing.assert_array_equal(term | trunc, ended)
    assert not (term & trunc).any()


def test_jaxmarl_team_reward_gives_everyone_the_sum(params):
    ind, team = AUVSalvageMARL(params), AUVSalvageMARL(params, reward="team")
    key = jax.random.PRNGKey(0)
    _, s = ind.reset(key)
    actions = {"auv_0": jnp.int32(2), "auv_1": jnp.int32(6)}
    r_ind, r_team = jax.jit(lambda s: (ind.step_env(key, s, actions)[2],
                                       team.step_env(key, s, actions)[2]))(s)
    total = float(r_ind["auv_0"] + r_ind["auv_1"])
    assert float(r_team["auv_0"]) == float(r_team["auv_1"]) == pytest.approx(total)


# ------------------------------------------------------------------------------- gymnax


@pytest.fixture(scope="module")
def gymnax_rollout(params):
    env = gymnax_purerl.LogWrapper(AUVSalvageGymnax(params))
    n_u, n_m = params.num_auvs, params.num_targets

    def one_env(key, eps):
        obs, state = env.reset(key, params)

        def body(carry, key):
            obs, state = carry
            k_act, k_step = jax.random.split(key)
            joint = eps_greedy(k_act, obs, eps, n_u, n_m)
            obs, state, rew, term, trunc, info = env.step(k_step, state, joint, params)
            return (obs, state), (joint, rew, term, trunc, info)

        return jax.lax.scan(body, (obs, state), jax.random.split(key, STEPS))[1]

    keys = jax.random.split(jax.random.PRNGKey(2), EPSILON.shape[0])
    return jax.jit(jax.vmap(one_env))(keys, EPSILON)


def test_gymnax_interface(params):
    env = AUVSalvageGymnax(params)
    # The given params, as the subclass that adds gymnax's max_steps_in_episode.
    assert isinstance(env.default_params, GymnaxEnvParams) and env.num_actions == NUM_ACTIONS
    same = [bool(jnp.all(a == b)) for a, b in zip(jax.tree.leaves(env.default_params),
                                                  jax.tree.leaves(params), strict=True)]
    assert all(same)
    assert env.default_params.max_steps_in_episode == params.max_steps
    assert GymnaxEnvParams.of(env.default_params) is env.default_params
    obs, state = env.reset(jax.random.PRNGKey(0))
    space = env.observation_space(params)
    assert type(space).__name__ == "Box" and space.shape == (2, obs_dim(2, 2)) == obs.shape
    act = env.action_space(params)
    assert isinstance(act, JointDiscrete) and act.shape == (2,)
    samples = jax.vmap(act.sample)(jax.random.split(jax.random.PRNGKey(0), 400))
    assert samples.dtype == jnp.int32 and set(np.unique(samples)) == set(range(NUM_ACTIONS))
    assert bool(act.contains(jnp.array([0, 16]))) and not bool(act.contains(jnp.array([0, 17])))
    np.testing.assert_allclose(jax.jit(env.get_obs)(state), obs, rtol=0, atol=1e-6)


def test_gymnax_logwrapper_returns_equal_native_tcr(params, gymnax_rollout):
    joint, rew, term, trunc, info = gymnax_rollout
    assert joint.shape == (EPSILON.shape[0], STEPS, 2) and rew.shape == joint.shape[:2]
    ended = info["returned_episode"]
    np.testing.assert_array_equal(ended, np.asarray(term) | np.asarray(trunc))
    assert not (np.asarray(term) & np.asarray(trunc)).any()
    np.testing.assert_allclose(running_return(rew, ended), info["tcr"], rtol=1e-5, atol=1e-4)
    check_against_native(params, joint, ended, info["returned_episode_returns"],
                         info["returned_episode_lengths"], {m: info[m] for m in METRICS})


def test_docs_examples_run():
    """The code blocks of docs/ecosystem.md and of the README's adapter section run as
    written."""
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    text = (root / "docs" / "ecosystem.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) == 3
    readme = (root / "README.md").read_text().split("## Ecosystem adapters", 1)[1]
    readme_blocks = re.findall(r"```python\n(.*?)```", readme.split("\n## ", 1)[0], flags=re.S)
    assert len(readme_blocks) == 1
    for code, where in [(b, "docs/ecosystem.md") for b in blocks] + [(readme_blocks[0], "README.md")]:
        exec(compile(code, where, "exec"), {"__name__": "docs_example"})


# ------------------------------------------- spaces, encodings and refusals, stated in full


def three_auv_params():
    """Three AUVs and one target: shapes other than the tiny scenario's two and two."""
    return EnvParams(scenario=make_scenario(
        auv_pos=[[1, 1], [2, 2], [3, 3]], auv_speed=[1] * 3, auv_power=[3] * 3,
        auv_energy=[600] * 3, target_pos=[[5, 5]], target_weight=[2], target_emergency=[8],
        eddy_center=[[5, 5]], eddy_strength=[1.0]))


def test_jaxmarl_spaces_avail_actions_and_joint_action(params):
    env = AUVSalvageMARL(params)
    assert env.num_actions == 17 and env.obs_dim == 22  # 6 + 4 * 1 + 5 * 2 + 2
    for a in env.agents:
        box = env.observation_space(a)
        assert box.shape == (22,) and box.dtype == jnp.float32
        assert box.low == -jnp.inf and box.high == jnp.inf
        assert env.action_space(a).n == 17 and env.action_space(a).dtype == jnp.int32
    _, state = env.reset(jax.random.PRNGKey(0))
    avail = env.get_avail_actions(state)
    assert list(avail) == ["auv_0", "auv_1"]
    for a in env.agents:  # every action, as a bool mask
        assert avail[a].dtype == jnp.bool_ and avail[a].tolist() == [True] * 17
    # () and (1,) scalars alike, into one int32 (N_u,) joint action.
    joint = env.joint_action({"auv_0": jnp.int32(3), "auv_1": jnp.array([5])})
    assert joint.dtype == jnp.int32 and joint.tolist() == [3, 5]
    joint = env.joint_action({"auv_0": jnp.array([16.0]), "auv_1": jnp.uint8(9)})
    assert joint.dtype == jnp.int32 and joint.tolist() == [16, 9]


def test_gymnax_params_refusals_in_full(params):
    with pytest.raises(TypeError) as err:
        GymnaxEnvParams.of({"max_steps": 20})
    assert str(err.value) == "params must be an apaa_jax.env.EnvParams, got dict"
    with pytest.raises(TypeError) as err:
        AUVSalvageGymnax(None)
    assert str(err.value) == "params must be an apaa_jax.env.EnvParams, got NoneType"
    gp = GymnaxEnvParams.of(params)
    assert gp.max_steps == 20
    one = gp.replace(max_steps_in_episode=1)  # the smallest time limit
    assert isinstance(one, GymnaxEnvParams) and one.max_steps == one.max_steps_in_episode == 1
    assert gp.replace(max_steps_in_episode=2).max_steps == 2
    assert gp.replace(max_steps=7).max_steps_in_episode == 7 and gp.max_steps == 20
    with pytest.raises(ValueError) as err:
        gp.replace(max_steps=5, max_steps_in_episode=5)
    assert str(err.value) == "give max_steps or max_steps_in_episode, not both (they are one field)"
    for bad in (0, -3, True, False, 2.0, "5", None):
        with pytest.raises(ValueError) as err:
            gp.replace(max_steps_in_episode=bad)
        assert str(err.value) == ("max_steps_in_episode must be a positive Python int (it is the "
                                  f"static field EnvParams.max_steps), got {bad!r}")


def test_flat_encoding_by_hand():
    # 3267 = 3 + 5 * 17 + 11 * 17 ** 2: AUV 0 is the lowest digit.
    joint = flat_to_joint(jnp.int32(3267), 3)
    assert joint.dtype == jnp.int32 and joint.tolist() == [3, 5, 11]
    batch = flat_to_joint(jnp.array([[0, 16], [17, 288]]), 2)
    assert batch.dtype == jnp.int32 and batch.tolist() == [[[0, 0], [16, 0]], [[0, 1], [16, 16]]]
    # A float flat action is cast to int32 first: 30 = 13 + 1 * 17.
    joint = flat_to_joint(jnp.float32(30.0), 2)
    assert joint.dtype == jnp.int32 and joint.tolist() == [13, 1]
    flat = joint_to_flat(jnp.array([3, 5, 11]))
    assert flat.dtype == jnp.int32 and int(flat) == 3267
    assert joint_to_flat(jnp.array([[16, 16], [0, 1], [13, 1]])).tolist() == [288, 17, 30]
    # A float joint action is cast to int32 first, as a flat one is.
    flat = joint_to_flat(jnp.array([3.0, 5.0, 11.0]))
    assert flat.dtype == jnp.int32 and int(flat) == 3267
    every = jnp.arange(17 ** 2)
    back = joint_to_flat(flat_to_joint(every, 2))
    assert back.dtype == jnp.int32 and back.tolist() == list(range(289))


def test_flat_action_limit_in_full():
    assert MAX_FLAT_ACTIONS == 5000 and max_flat_auvs() == 3
    assert (check_flat_actions(1), check_flat_actions(2), check_flat_actions(3)) == (17, 289, 4913)
    for n_u, count in ((4, 83521), (5, 1419857)):
        with pytest.raises(ValueError) as err:
            check_flat_actions(n_u)
        assert str(err.value) == (
            f"flat_actions=True offers one Discrete(17 ** num_auvs) action, and num_auvs = {n_u} "
            f"gives {count} joint actions, above MAX_FLAT_ACTIONS = 5000 (num_auvs <= 3) for a "
            "single categorical head. Use the MARL adapter, apaa_jax.adapters.jaxmarl."
            "AUVSalvageMARL (one Discrete(17) per AUV), or AUVSalvageGymnax(params) without "
            "flat_actions (a JointDiscrete (N_u,) multi-discrete action for a factorised head)")


def test_joint_discrete_space():
    space = JointDiscrete(NUM_ACTIONS, 3)
    assert space.shape == (3,) and space.dtype == jnp.int32 and space.num_categories == 17
    assert (space.low, space.high) == (0, 16)  # inclusive, gymnax's Box form
    sample = space.sample(jax.random.PRNGKey(0))
    assert sample.shape == (3,) and sample.dtype == jnp.int32
    assert bool(space.contains(jnp.array([0, 8, 16])))
    assert bool(space.contains(jnp.array([0.0, 8.0, 16.0])))  # integral floats are actions
    assert not bool(space.contains(jnp.array([0.0, 8.5, 16.0])))
    assert not bool(jax.jit(space.contains)(jnp.array([0.0, 8.5, 16.0])))
    assert not bool(space.contains(jnp.array([-1, 8, 16])))
    assert not bool(space.contains(jnp.array([0, 8, 17])))
    assert not bool(space.contains(jnp.array([0.0, 8.0, 17.0])))
    assert not bool(space.contains(jnp.array([0, 8])))  # the shape is part of the space
    assert not bool(space.contains(jnp.array([[0, 8, 16]])))
    assert not bool(space.contains(jnp.array(3)))
    # The env's check_actions refuses bool actions, so the space holds none (gymnax's Box
    # alone would compare them as 0 and 1).
    answer = space.contains(jnp.array([True, False, True]))
    assert answer.shape == () and answer.dtype == jnp.bool_ and not bool(answer)


def test_gymnax_spaces_and_obs_follow_the_params_given(params):
    env, three = AUVSalvageGymnax(params), three_auv_params()
    # Default params (None), the same ones given, and other ones with other shapes.
    for space, shape in ((env.observation_space(), (2, 22)),
                         (env.observation_space(params), (2, 22)),
                         (env.observation_space(three), (3, 21))):  # 6 + 4 * 2 + 5 + 2
        assert type(space).__name__ == "Box" and space.shape == shape
        assert space.low == -jnp.inf and space.high == jnp.inf and space.dtype == jnp.float32
    assert env.action_space().shape == (2,) and env.action_space(three).shape == (3,)
    flat = AUVSalvageGymnax(params, flat_actions=True)
    assert flat.action_space().n == 289 and flat.action_space(three).n == 4913
    _, state = env.reset(jax.random.PRNGKey(0))
    # The own position, 2 pos / region - 1, of the AUVs at (3, 3) and (7, 7).
    np.testing.assert_allclose(env.get_obs(state)[:, :2], [[-0.4, -0.4], [0.4, 0.4]],
                               rtol=0, atol=1e-6)
    np.testing.assert_allclose(env.get_obs(state, params.replace(region=20.0))[:, :2],
                               [[-0.7, -0.7], [-0.3, -0.3]], rtol=0, atol=1e-6)


def test_gymnax_joint_action_and_refusals_in_full(params):
    env, flat = AUVSalvageGymnax(params), AUVSalvageGymnax(params, flat_actions=True)
    for given in (jnp.array([3, 5]), jnp.array([3.0, 5.0]), jnp.array([3, 5], jnp.uint8)):
        joint = env.joint_action(given, params)
        assert joint.dtype == jnp.int32 and joint.tolist() == [3, 5]
    for given in (jnp.int32(88), jnp.array([88])):  # 88 = 3 + 5 * 17
        joint = flat.joint_action(given, params)
        assert joint.dtype == jnp.int32 and joint.tolist() == [3, 5]
    for action, n_u, p in ((jnp.int32(0), 2, params), (jnp.zeros((2,)), 3, three_auv_params())):
        with pytest.raises(ValueError) as err:
            env.joint_action(action, p)
        assert str(err.value) == (
            f"action has shape {action.shape}: the joint action must have shape ({n_u},), one "
            "action in 0..16 per AUV (or pass flat_actions=True for a single Discrete action)")
    with pytest.raises(ValueError) as err:
        flat.joint_action(jnp.zeros((2,), jnp.int32), params)
    assert str(err.value) == ("action has shape (2,): with flat_actions=True it must be one "
                              "integer in 0..288, of shape () or (1,)")


def test_require_names_the_given_pip_package(monkeypatch):
    import sys

    from apaa_jax.adapters import require
    from apaa_jax.env.extras import MissingExtra

    assert require("gymnax.environments.spaces", "gymnax") is sys.modules[
        "gymnax.environments.spaces"]
    monkeypatch.setitem(sys.modules, "apaa_absent_module", None)  # an import of it now fails
    with pytest.raises(MissingExtra) as caught:
        require("apaa_absent_module.sub", "apaa-absent-dist")
    err = caught.value  # the pip package given, not the module's top-level name
    assert (err.extra, err.name) == ("ecosystem", "apaa-absent-dist")
    assert str(err) == (
        "apaa_jax.adapters needs the 'apaa-absent-dist' package, which is not installed; install "
        "the 'ecosystem' extra: pip install -e \".[ecosystem]\" in the apaa_jax folder, or pip "
        "install \"jaxmarl>=0.2\" \"gymnax>=1.0\"")


@pytest.mark.parametrize("module, library", [("apaa_jax.adapters.jaxmarl", "jaxmarl"),
                                             ("apaa_jax.adapters.gymnax", "gymnax")])
def test_missing_library_names_the_extra(monkeypatch, module, library):
    import importlib
    import sys

    monkeypatch.delitem(sys.modules, module)
    for name in [m for m in sys.modules if m == library or m.startswith(library + ".")]:
        monkeypatch.setitem(sys.modules, name, None)  # an import of it now fails
    monkeypatch.setitem(sys.modules, library, None)
    from apaa_jax.env.extras import MissingExtra

    with pytest.raises(MissingExtra) as caught:
        importlib.import_module(module)
    err = caught.value  # an ImportError that says what to install, without a chained traceback
    assert isinstance(err, ImportError) and (err.extra, err.name) == ("ecosystem", library)
    assert str(err) == (
        f"apaa_jax.adapters needs the '{library}' package, which is not installed; install "
        "the 'ecosystem' extra: pip install -e \".[ecosystem]\" in the apaa_jax folder, or pip "
        "install \"jaxmarl>=0.2\" \"gymnax>=1.0\"")
    assert err.__cause__ is None and err.__suppress_context__


def test_gymnax_observe_and_the_end_flags_by_hand(params):
    env = AUVSalvageGymnax(params)
    key = jax.random.PRNGKey(0)
    obs, state = env.reset(key, params)
    action = jnp.zeros(params.num_auvs, jnp.int32)
    seen = env.observe(key, state, action, params)
    assert seen.shape == (params.num_auvs, obs_dim(params.num_auvs, params.num_targets))
    assert np.array_equal(np.asarray(seen), np.asarray(obs))  # the reset's own observation
    flags = lambda s: (bool(env.is_terminated(s, params)), bool(env.is_truncated(s, params)))  # noqa: E731
    ones, zeros = jnp.ones_like(state.completed), jnp.zeros_like(state.target_weight)
    assert flags(state) == (False, False)  # at reset every target is open
    assert flags(state.replace(t=jnp.int32(params.max_steps))) == (False, True)
    assert flags(state.replace(t=jnp.int32(params.max_steps - 1))) == (False, False)
    assert flags(state.replace(done=jnp.bool_(True), completed=ones)) == (True, False)
    assert flags(state.replace(done=jnp.bool_(True), target_weight=zeros)) == (True, False)
    # Every target closed but the episode not yet ended: not terminated (the env decides).
    assert flags(state.replace(completed=ones)) == (False, False)
    # Ended with a target open before the limit (every AUV out of energy): neither flag.
    assert flags(state.replace(done=jnp.bool_(True))) == (False, False)
    # Closed at the limit: terminated, not truncated (no bootstrap past a finished task).
    closed_late = state.replace(done=jnp.bool_(True), completed=ones,
                                t=jnp.int32(params.max_steps))
    assert flags(closed_late) == (True, False)
