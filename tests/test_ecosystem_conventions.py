"""The adapters under the ecosystem's own conventions, pinned here rather than copied.

The trainers people run on the adapters are JaxMARL's baselines (``baselines/IPPO/
ippo_ff_mpe.py``, ``baselines/MAPPO/mappo_rnn_mpe.py``) and PureJaxRL's ``purejaxrl/ppo.py``
(docs/ecosystem.md). Their code is not copied into these tests; the conventions they rely on
are stated and checked instead:

- JaxMARL's baselines batchify a dict of per-agent arrays by stacking the agents and
  reshaping to ``(num_actors, -1)``, ``num_actors = num_agents * num_envs``; they unbatchify
  the sampled ``(num_actors,)`` actions with ``reshape((num_agents, num_envs, -1))``, so each
  agent's actions arrive as ``(num_envs, 1)``: a ``(1,)`` action per env. They reshape every
  info entry to ``(num_actors,)``.
- A gymnax-0.x client (PureJaxRL's wrappers) unpacks five values from ``step``: gymnax's own
  ``LegacyStepAPIWrapper`` gives them. gymnax's ``FlattenObservationWrapper`` and
  ``LogWrapper`` wrap the env unchanged; a single-head trainer reads
  ``action_space(params).n``; ``gymnax.experimental.RolloutWrapper`` reads
  ``params.max_steps_in_episode``.

Each test here failed on the adapters before issue 35's fix (the ``(1,)`` actions broke the
MARL step; there was no ``flat_actions`` and no ``max_steps_in_episode``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from apaa_jax.env import NUM_ACTIONS, EnvParams, load_scenario, make_scenario, obs_dim
from tests.tiny import tiny_scenario
from tests.trees import CROSS_PROGRAM_ATOL, CROSS_PROGRAM_RTOL

jaxmarl_baselines = pytest.importorskip("jaxmarl.wrappers.baselines")
gymnax_wrappers = pytest.importorskip("gymnax.wrappers")
gymnax_spaces = pytest.importorskip("gymnax.environments.spaces")
gymnax_rollout = pytest.importorskip("gymnax.experimental.rollout")

from apaa_jax.adapters import gymnax as gymnax_adapter  # noqa: E402
from apaa_jax.adapters.gymnax import AUVSalvageGymnax  # noqa: E402
from apaa_jax.adapters.jaxmarl import AUVSalvageMARL  # noqa: E402

NUM_ENVS = 3  # JaxMARL's num_envs
STEPS = 45  # 20-step episodes: every env auto-resets at least twice
ROLLOUT_STEPS = 12  # the max_steps_in_episode a RolloutWrapper is given


@pytest.fixture(scope="module")
def params(tmp_path_factory):
    """Two AUVs, two targets, 20 steps: 17 ** 2 = 289 flat actions."""
    return load_scenario(tiny_scenario(tmp_path_factory.mktemp("conventions") / "tiny.json"))


# ------------------------------------------------------------------------------ JaxMARL


def jaxmarl_batchify(x: dict, agents, num_actors):
    """JaxMARL's batchify: stack the agents, then ``(num_actors, -1)``."""
    return jnp.stack([x[a] for a in agents]).reshape((num_actors, -1))


def jaxmarl_unbatchify(x, agents, num_envs, num_agents):
    """JaxMARL's unbatchify: ``(num_actors,)`` -> ``(num_agents, num_envs, -1)`` -> dict."""
    x = x.reshape((num_agents, num_envs, -1))
    return {a: x[i] for i, a in enumerate(agents)}


@pytest.fixture(scope="module")
def marl_steps(params):
    """The same random actions stepped twice per step, once in JaxMARL's unbatchified
    ``(num_envs, 1)`` form and once as ``(num_envs,)`` scalars, through ``MPELogWrapper``
    (the IPPO baseline's wrapper) under ``vmap`` over envs and ``scan`` over steps."""
    env = jaxmarl_baselines.MPELogWrapper(AUVSalvageMARL(params))
    n_agents = env.num_agents
    num_actors = n_agents * NUM_ENVS

    def run(key):
        obs, state = jax.vmap(env.reset)(jax.random.split(key, NUM_ENVS))

        def body(carry, key):
            obs, s_unb, s_sca = carry
            k_act, k_step = jax.random.split(key)
            obs_batch = jaxmarl_batchify(obs, env.agents, num_actors)
            action = jax.random.randint(k_act, (num_actors,), 0, NUM_ACTIONS, jnp.int32)
            unb = jaxmarl_unbatchify(action, env.agents, NUM_ENVS, n_agents)
            scalar = {a: v[:, 0] for a, v in unb.items()}
            keys = jax.random.split(k_step, NUM_ENVS)
            out_unb = jax.vmap(env.step)(keys, s_unb, unb)
            out_sca = jax.vmap(env.step)(keys, s_sca, scalar)
            obs2, s_unb, rew, done, info = out_unb
            info = jax.tree.map(lambda x: x.reshape((num_actors,)), info)
            rec = {"obs_batch": obs_batch, "action_shape": jnp.zeros(unb["auv_0"].shape),
                   "reward": jaxmarl_batchify(rew, env.agents, num_actors).squeeze(),
                   "done": jaxmarl_batchify(done, env.agents, num_actors).squeeze(),
                   "info": info}
            diff = jax.tree.map(lambda u, s: jnp.max(jnp.abs(jnp.asarray(u, jnp.float32)
                                                             - jnp.asarray(s, jnp.float32))),
                                out_unb[2:], out_sca[2:])
            return (obs2, s_unb, out_sca[1]), (rec, diff, out_unb[0], out_sca[0])

        return jax.lax.scan(body, (obs, state, state), jax.random.split(key, STEPS))[1]

    return env, jax.jit(run)(jax.random.PRNGKey(3))


def test_jaxmarl_unbatchified_actions_step_like_scalars(params, marl_steps):
    env, (rec, diff, obs_unb, obs_sca) = marl_steps
    num_actors = env.num_agents * NUM_ENVS
    # The convention itself: one (1,) action per agent and env.
    assert rec["action_shape"].shape == (STEPS, NUM_ENVS, 1)
    assert rec["obs_batch"].shape == (STEPS, num_actors, obs_dim(2, 2))
    assert rec["reward"].shape == rec["done"].shape == (STEPS, num_actors)
    assert all(v.shape == (STEPS, num_actors) for v in rec["info"].values())
    # (1,)-shaped and scalar actions give the same steps: rewards, dones, infos, observations.
    # Two copies of the step in one program, which XLA may fuse apart: floats within the
    # cross-program tolerance (docs/testing.md); a wrong action moves them by far more.
    for leaf in jax.tree.leaves(diff):
        assert float(np.max(leaf)) <= CROSS_PROGRAM_ATOL
    for a in env.agents:
        np.testing.assert_allclose(obs_unb[a], obs_sca[a], rtol=CROSS_PROGRAM_RTOL,
                                   atol=CROSS_PROGRAM_ATOL)
    # Every env ended episodes (the auto-reset path ran with (1,) actions too).
    ended = np.asarray(rec["info"]["returned_episode"]).reshape(STEPS, NUM_ENVS, -1)
    assert ended.sum(axis=0).min() >= 2


def test_jaxmarl_rejects_a_non_scalar_agent_action(params):
    env = AUVSalvageMARL(params)
    _, state = env.reset(jax.random.PRNGKey(0))
    for agent, shape in (("auv_0", (2,)), ("auv_1", (1, 1))):
        bad = {"auv_0": jnp.zeros((), jnp.int32), "auv_1": jnp.zeros((), jnp.int32)}
        bad[agent] = jnp.zeros(shape, jnp.int32)
        with pytest.raises(ValueError) as err:
            jax.eval_shape(env.step_env, jax.random.PRNGKey(0), state, bad)
        assert str(err.value) == (
            f"actions[{agent!r}] has shape {shape}: one agent's action must be a scalar in "
            "0..16, of shape () or (1,) (JaxMARL's unbatchify gives (1,) per env)")
    with pytest.raises(ValueError) as err:
        jax.eval_shape(env.step_env, jax.random.PRNGKey(0), state, {"auv_0": jnp.int32(0)})
    assert str(err.value) == ("actions lacks agents ['auv_1']: it must have one action for each "
                              "of ['auv_0', 'auv_1']")


# ------------------------------------------------------------------------------- gymnax


def mixed_radix_digits(flat, num_auvs):
    """The issue's encoding, written out: AUV ``i`` is digit ``i`` in base 17, AUV 0 lowest."""
    return jnp.stack([(flat // NUM_ACTIONS ** i) % NUM_ACTIONS for i in range(num_auvs)], -1)


@pytest.fixture(scope="module")
def flat_rollout(params):
    """gymnax's own wrappers around ``flat_actions=True``, in a 0.x client's order:
    ``LegacyStepAPIWrapper(LogWrapper(FlattenObservationWrapper(env)))``, beside the joint
    adapter stepped with the decoded actions."""
    base = AUVSalvageGymnax(params, flat_actions=True)
    env = gymnax_wrappers.LegacyStepAPIWrapper(
        gymnax_wrappers.LogWrapper(gymnax_wrappers.FlattenObservationWrapper(base)))
    joint_env = AUVSalvageGymnax(params)
    env_params = base.default_params
    space = env.action_space(env_params)

    def one_env(key):
        obs, state = env.reset(key, env_params)
        jobs, jstate = joint_env.reset(key, env_params)

        def body(carry, key):
            obs, state, jstate = carry
            k_act, k_step = jax.random.split(key)
            action = space.sample(k_act)
            out = env.step(k_step, state, action, env_params)
            obs2, state, reward, done, info = out  # five values: the 0.x API
            jout = joint_env.step(k_step, jstate, mixed_radix_digits(action, 2), env_params)
            return (obs2, state, jout[1]), (action, reward, done, info, jout[0], jout[2], obs2)

        return obs, jax.lax.scan(body, (obs, state, jstate), jax.random.split(key, STEPS))[1]

    keys = jax.random.split(jax.random.PRNGKey(4), NUM_ENVS)
    return env, env_params, jax.jit(jax.vmap(one_env))(keys)


def test_gymnax_wrappers_run_flat_actions_unchanged(params, flat_rollout):
    env, env_params, (obs0, (action, reward, done, info, jobs, jreward, obs)) = flat_rollout
    n_flat = NUM_ACTIONS ** 2
    space = env.action_space(env_params)
    assert isinstance(space, gymnax_spaces.Discrete) and space.n == n_flat
    assert type(space.n) is int and env.num_actions == n_flat  # a head's size
    flat_dim = 2 * obs_dim(2, 2)
    assert env.observation_space(env_params).shape == (flat_dim,)
    assert obs0.shape == (NUM_ENVS, flat_dim) and obs.shape == (NUM_ENVS, STEPS, flat_dim)
    assert action.shape == (NUM_ENVS, STEPS) and action.dtype == jnp.int32
    assert int(action.max()) < n_flat and len(np.unique(action)) > STEPS
    # done merges gymnax's two flags, which stay in info with the final observation.
    np.testing.assert_array_equal(done, np.asarray(info["terminated"]) | info["truncated"])
    np.testing.assert_array_equal(done, info["returned_episode"])
    assert info["final_observation"].shape == (NUM_ENVS, STEPS, flat_dim)
    assert np.asarray(done).sum(axis=1).min() >= 2
    # The flat action is the joint action in mixed radix 17, AUV 0 the lowest digit.
    # (The wrapped and the joint step are two copies in one program: within the tolerance.)
    np.testing.assert_allclose(reward, jreward, rtol=CROSS_PROGRAM_RTOL, atol=CROSS_PROGRAM_ATOL)
    np.testing.assert_allclose(obs, jobs.reshape(NUM_ENVS, STEPS, flat_dim),
                               rtol=CROSS_PROGRAM_RTOL, atol=CROSS_PROGRAM_ATOL)
    # LogWrapper's returns are the episodes' TCR.
    ended = np.asarray(done)
    np.testing.assert_allclose(np.asarray(info["returned_episode_returns"])[ended],
                               np.asarray(info["tcr"])[ended], rtol=1e-5, atol=1e-4)


def test_rollout_wrapper_reads_max_steps_in_episode(params):
    env = AUVSalvageGymnax(params)
    assert env.default_params.max_steps_in_episode == params.max_steps == 20
    rollout = gymnax_rollout.RolloutWrapper(
        env=env, env_params={"max_steps_in_episode": ROLLOUT_STEPS})
    assert rollout.num_env_steps == ROLLOUT_STEPS == rollout.env_params.max_steps
    _, action, reward, _, done, cum_return = jax.device_get(
        rollout.batch_rollout(jax.random.split(jax.random.PRNGKey(5), 2), None))
    assert action.shape == (2, ROLLOUT_STEPS, 2)
    # A random team salvages nothing in 12 steps: each rollout is one truncated episode.
    assert done[:, -1].all() and not done[:, :-1].any()
    np.testing.assert_allclose(cum_return[:, 0], reward.sum(axis=1), rtol=1e-5, atol=1e-4)


def test_flat_actions_limit_and_checks(params):
    paper_like = EnvParams(scenario=make_scenario(
        auv_pos=[[1, 1], [2, 2], [3, 3]], auv_speed=[1] * 3, auv_power=[3] * 3,
        auv_energy=[600] * 3, target_pos=[[5, 5]], target_weight=[2], target_emergency=[8],
        eddy_center=[[5, 5]], eddy_strength=[1.0]))
    assert AUVSalvageGymnax(paper_like, flat_actions=True).action_space().n == 4913
    four = EnvParams(scenario=make_scenario(
        auv_pos=[[1, 1], [2, 2], [3, 3], [4, 4]], auv_speed=[1] * 4, auv_power=[3] * 4,
        auv_energy=[600] * 4, target_pos=[[5, 5]], target_weight=[2], target_emergency=[8],
        eddy_center=[[5, 5]], eddy_strength=[1.0]))
    assert 17 ** 3 <= gymnax_adapter.MAX_FLAT_ACTIONS < 17 ** 4
    with pytest.raises(ValueError, match=r"num_auvs = 4 gives 83521 .*5000.*AUVSalvageMARL"):
        AUVSalvageGymnax(four, flat_actions=True)
    with pytest.raises(TypeError, match="flat_actions must be True or False"):
        AUVSalvageGymnax(params, flat_actions=1)
    flat, joint = AUVSalvageGymnax(params, flat_actions=True), AUVSalvageGymnax(params)
    _, state = joint.reset(jax.random.PRNGKey(0))
    key = jax.random.PRNGKey(0)
    with pytest.raises(ValueError, match=r"flat_actions=True it must be one integer in 0\.\.288"):
        jax.eval_shape(flat.step_env, key, state, jnp.zeros((2,), jnp.int32), params)
    with pytest.raises(ValueError, match=r"joint action must have shape \(2,\)"):
        jax.eval_shape(joint.step_env, key, state, jnp.int32(0), params)
    with pytest.raises(ValueError, match="max_steps_in_episode must be a positive Python int"):
        joint.default_params.replace(max_steps_in_episode=0)
