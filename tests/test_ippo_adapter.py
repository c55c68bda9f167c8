"""Outside trainers learn on the adapters, each under one ``jax.jit``, in the ecosystem's own
conventions.

One small PPO (GAE cut at ``done``, PPO-clip with minibatch epochs, returns read from the
wrappers' infos), written independently of the project's own PPO learner and of the
trainers it imitates, drives two setups:

- **IPPO on the JaxMARL adapter**, in the shape of JaxMARL's IPPO baseline: ``LogWrapper``
  around the env, one actor-critic shared by every agent, and JaxMARL's batchify/unbatchify
  shapes. Observations are batchified to ``(num_actors, obs_dim)`` with ``num_actors =
  num_agents * num_envs``; the sampled ``(num_actors,)`` actions are unbatchified with
  ``reshape((num_agents, num_envs, -1))``, so every env gets a ``(1,)`` action per agent.
- **A single-head PPO on the gymnax adapter with ``flat_actions=True``**, in the shape of
  PureJaxRL's ``ppo.py``: gymnax's own ``FlattenObservationWrapper`` and ``LogWrapper``,
  ``LegacyStepAPIWrapper`` for the five-value step, and one categorical head of
  ``action_space(params).n = 17 ** N_u`` logits over the joint action.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from apaa_jax.env import load_scenario
from tests.tiny import tiny_scenario

jaxmarl_baselines = pytest.importorskip("jaxmarl.wrappers.baselines")
gymnax_wrappers = pytest.importorskip("gymnax.wrappers")
from apaa_jax.adapters.gymnax import AUVSalvageGymnax  # noqa: E402
from apaa_jax.adapters.jaxmarl import AUVSalvageMARL  # noqa: E402

NUM_ENVS, NUM_STEPS, NUM_UPDATES = 8, 20, 16  # 20-step episodes: one per env per update
EPOCHS, MINIBATCHES = 2, 2
GAMMA, LAM, CLIP, ENT_COEF, VF_COEF = 0.99, 0.95, 0.2, 0.01, 0.5
LR = 3e-3  # IPPO: a 17-logit head shared by the agents
FLAT_LR = 3e-2  # one head of 17 ** 2 = 289 logits needs larger steps to move in 16 updates
HIDDEN = 32
MAX_GRAD_NORM = 0.5
ADV_EPS = 1e-8
RETURN_GAIN = 10.0  # IPPO's team return must rise by at least this much (TCR units)
FLAT_RETURN_GAIN = 5.0  # the flat head's (9 to 25 over seeds 0-4 and six more)
ENTROPY_DROP = 0.1  # and the policy's entropy fall by at least this much (nats)


class ActorCritic(nn.Module):
    num_actions: int

    @nn.compact
    def __call__(self, x):
        a = nn.Dense(self.num_actions)(nn.tanh(nn.Dense(HIDDEN)(x)))
        v = nn.Dense(1)(nn.tanh(nn.Dense(HIDDEN)(x)))
        return a, v[..., 0]


def make_train(num_actions, obs_size, num_actors, reset, step, lr):
    """PPO over ``num_actors`` parallel actors, learning rate ``lr``.

    ``reset(key) -> (obs (A, D), env_state)``; ``step(key, env_state, action (A,)) -> (obs,
    env_state, reward (A,), done (A,), ended (E,), episode_return (E,))``, where ``ended``
    marks the envs whose episode ended on this step and ``episode_return`` is its team return.
    """
    net = ActorCritic(num_actions)
    tx = optax.chain(optax.clip_by_global_norm(MAX_GRAD_NORM), optax.adam(lr))

    def train(key):
        key, k_init, k_reset = jax.random.split(key, 3)
        params = net.init(k_init, jnp.zeros((obs_size,)))
        opt_state = tx.init(params)
        obs, env_state = reset(k_reset)

        def env_step(carry, key):
            params, obs, env_state = carry
            k_act, k_step = jax.random.split(key)
            logits, value = net.apply(params, obs)
            action = jax.random.categorical(k_act, logits)
            logp = jax.nn.log_softmax(logits)[jnp.arange(num_actors), action]
            obs2, env_state, rew, done, ended, ret = step(k_step, env_state, action)
            return (params, obs2, env_state), ((obs, action, logp, value, rew, done), (ended, ret))

        def loss_fn(params, x, action, logp_old, adv, target):
            logits, value = net.apply(params, x)
            logp_all = jax.nn.log_softmax(logits)
            logp = logp_all[jnp.arange(action.shape[0]), action]
            ratio = jnp.exp(logp - logp_old)
            adv = (adv - adv.mean()) / (adv.std() + ADV_EPS)
            pg = -jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - CLIP, 1 + CLIP) * adv).mean()
            vl = 0.5 * jnp.square(value - target).mean()
            ent = -(jnp.exp(logp_all) * logp_all).sum(-1).mean()
            return pg + VF_COEF * vl - ENT_COEF * ent, (vl, ent)

        def update(carry, key):
            params, opt_state, obs, env_state = carry
            k_roll, k_perm = jax.random.split(key)
            (params, obs, env_state), (traj, ep) = jax.lax.scan(
                env_step, (params, obs, env_state), jax.random.split(k_roll, NUM_STEPS))
            x, action, logp, value, rew, done = traj
            _, last_value = net.apply(params, obs)

            def gae_step(carry, t):
                gae, next_value = carry
                v, r, d = t
                delta = r + GAMMA * next_value * (1 - d) - v
                gae = delta + GAMMA * LAM * (1 - d) * gae
                return (gae, v), gae

            _, adv = jax.lax.scan(gae_step, (jnp.zeros_like(last_value), last_value),
                                  (value, rew, done.astype(jnp.float32)), reverse=True)
            target = adv + value
            flat = jax.tree.map(lambda z: z.reshape((-1,) + z.shape[2:]),
                                (x, action, logp, adv, target))

            def epoch(carry, key):
                params, opt_state = carry
                perm = jax.random.permutation(key, flat[0].shape[0]).reshape(MINIBATCHES, -1)

                def minibatch(carry, idx):
                    params, opt_state = carry
                    (loss, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(
                        params, *jax.tree.map(lambda z: z[idx], flat))
                    upd, opt_state = tx.update(grads, opt_state, params)
                    return (optax.apply_updates(params, upd), opt_state), (loss, *aux)

                return jax.lax.scan(minibatch, (params, opt_state), perm)

            (params, opt_state), (loss, vl, ent) = jax.lax.scan(
                epoch, (params, opt_state), jax.random.split(k_perm, EPOCHS))
            ended, ret = ep
            mean_return = jnp.sum(jnp.where(ended, ret, 0.0)) / jnp.maximum(ended.sum(), 1)
            metrics = {"loss": loss.mean(), "value_loss": vl.mean(), "entropy": ent.mean(),
                       "return": mean_return, "episodes": ended.sum()}
            return (params, opt_state, obs, env_state), metrics

        _, metrics = jax.lax.scan(update, (params, opt_state, obs, env_state),
                                  jax.random.split(key, NUM_UPDATES))
        return metrics

    return train


# --------------------------------------------------------------------- JaxMARL's shapes


def jaxmarl_batchify(x: dict, agents, num_actors):
    """JaxMARL's batchify: stack the agents, then ``(num_actors, -1)``."""
    return jnp.stack([x[a] for a in agents]).reshape((num_actors, -1))


def jaxmarl_unbatchify(x, agents, num_envs, num_agents):
    """JaxMARL's unbatchify: ``(num_actors,)`` -> ``(num_agents, num_envs, -1)``, so each
    agent's actions are ``(num_envs, 1)``."""
    x = x.reshape((num_agents, num_envs, -1))
    return {a: x[i] for i, a in enumerate(agents)}


def ippo_train(params):
    env = jaxmarl_baselines.LogWrapper(AUVSalvageMARL(params))
    agents, n = env.agents, env.num_agents
    num_actors = n * NUM_ENVS

    def reset(key):
        obs, state = jax.vmap(env.reset)(jax.random.split(key, NUM_ENVS))
        return jaxmarl_batchify(obs, agents, num_actors), state

    def step(key, state, action):
        actions = jaxmarl_unbatchify(action, agents, NUM_ENVS, n)
        obs, state, rew, done, info = jax.vmap(env.step)(
            jax.random.split(key, NUM_ENVS), state, actions)
        return (jaxmarl_batchify(obs, agents, num_actors), state,
                jaxmarl_batchify(rew, agents, num_actors).squeeze(-1),
                jaxmarl_batchify(done, agents, num_actors).squeeze(-1),
                info["returned_episode"][:, 0], info["returned_episode_returns"].sum(-1))

    return make_train(env.action_space(agents[0]).n, env.observation_space(agents[0]).shape[0],
                      num_actors, reset, step, LR)


# ------------------------------------------------------------ gymnax, one flat head


def flat_ppo_train(params):
    base = AUVSalvageGymnax(params, flat_actions=True)
    env = gymnax_wrappers.LegacyStepAPIWrapper(
        gymnax_wrappers.LogWrapper(gymnax_wrappers.FlattenObservationWrapper(base)))
    env_params = base.default_params

    def reset(key):
        return jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(key, NUM_ENVS),
                                                       env_params)

    def step(key, state, action):
        obs, state, rew, done, info = jax.vmap(env.step, in_axes=(0, 0, 0, None))(
            jax.random.split(key, NUM_ENVS), state, action, env_params)
        return (obs, state, rew, done, info["returned_episode"],
                info["returned_episode_returns"])

    return make_train(env.action_space(env_params).n, env.observation_space(env_params).shape[0],
                      NUM_ENVS, reset, step, FLAT_LR)


def check_learns(metrics, gain):
    for name, values in metrics.items():
        assert np.all(np.isfinite(values)), name
    # Every env finishes one 20-step episode per update (or more, when it terminates early).
    assert np.all(metrics["episodes"] >= NUM_ENVS)
    # From a uniform random policy (wasting energy, hardly ever salvaging) the team return
    # rises clearly, the policy sharpens and the critic's error falls.
    ret = metrics["return"]
    assert ret[-3:].mean() > ret[:2].mean() + gain, ret
    assert metrics["entropy"][-1] < metrics["entropy"][0] - ENTROPY_DROP, metrics["entropy"]
    assert metrics["value_loss"][-3:].mean() < metrics["value_loss"][:2].mean(), metrics["value_loss"]


@pytest.fixture(scope="module")
def params(tmp_path_factory):
    return load_scenario(tiny_scenario(tmp_path_factory.mktemp("ippo") / "tiny.json"))


def test_ippo_on_the_jaxmarl_adapter_learns(params):
    check_learns(jax.device_get(jax.jit(ippo_train(params))(jax.random.PRNGKey(0))), RETURN_GAIN)


def test_single_head_ppo_on_flat_actions_learns(params):
    metrics = jax.device_get(jax.jit(flat_ppo_train(params))(jax.random.PRNGKey(0)))
    check_learns(metrics, FLAT_RETURN_GAIN)
