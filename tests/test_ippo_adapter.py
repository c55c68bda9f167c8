"""A JaxMARL-style IPPO loop trains on the JaxMARL adapter, all under one ``jax.jit``.

It follows the shape of JaxMARL's IPPO baseline: ``LogWrapper`` around the env, one actor-critic
shared by every agent, observations batchified to ``(num_agents * num_envs, obs_dim)``, GAE
cut at ``done``, PPO-clip with minibatch epochs, and returns read from the wrapper's infos.
Written independently of the project's own PPO learner, so it checks that an outside trainer
needs nothing but the adapter.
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
from apaa_jax.adapters.jaxmarl import AUVSalvageMARL  # noqa: E402

NUM_ENVS, NUM_STEPS, NUM_UPDATES = 8, 20, 16  # 20-step episodes: one per env per update
EPOCHS, MINIBATCHES = 2, 2
GAMMA, LAM, CLIP, ENT_COEF, VF_COEF, LR = 0.99, 0.95, 0.2, 0.01, 0.5, 3e-3


class ActorCritic(nn.Module):
    num_actions: int

    @nn.compact
    def __call__(self, x):
        a = nn.Dense(self.num_actions)(nn.tanh(nn.Dense(32)(x)))
        v = nn.Dense(1)(nn.tanh(nn.Dense(32)(x)))
        return a, v[..., 0]


def make_train(env):
    agents = env.agents
    net = ActorCritic(env.action_space(agents[0]).n)
    tx = optax.chain(optax.clip_by_global_norm(0.5), optax.adam(LR))

    def batchify(x):  # {agent: (E, ...)} -> (N * E, ...)
        return jnp.concatenate([x[a] for a in agents])

    def unbatchify(x):  # (N * E,) -> {agent: (E,)}
        return {a: x[i * NUM_ENVS:(i + 1) * NUM_ENVS] for i, a in enumerate(agents)}

    def train(key):
        key, k_init, k_reset = jax.random.split(key, 3)
        obs_dim = env.observation_space(agents[0]).shape[0]
        params = net.init(k_init, jnp.zeros((obs_dim,)))
        opt_state = tx.init(params)
        obs, env_state = jax.vmap(env.reset)(jax.random.split(k_reset, NUM_ENVS))

        def env_step(carry, key):
            params, obs, env_state = carry
            k_act, k_step = jax.random.split(key)
            x = batchify(obs)
            logits, value = net.apply(params, x)
            action = jax.random.categorical(k_act, logits)
            logp = jax.nn.log_softmax(logits)[jnp.arange(action.shape[0]), action]
            obs2, env_state, rew, done, info = jax.vmap(env.step)(
                jax.random.split(k_step, NUM_ENVS), env_state, unbatchify(action))
            step = (x, action, logp, value, batchify(rew), batchify(done))
            ep = (info["returned_episode"][:, 0], info["returned_episode_returns"].sum(-1))
            return (params, obs2, env_state), (step, ep)

        def loss_fn(params, x, action, logp_old, adv, target):
            logits, value = net.apply(params, x)
            logp_all = jax.nn.log_softmax(logits)
            logp = logp_all[jnp.arange(action.shape[0]), action]
            ratio = jnp.exp(logp - logp_old)
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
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
            _, last_value = net.apply(params, batchify(obs))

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


def test_ippo_on_the_jaxmarl_adapter_learns(tmp_path):
    params = load_scenario(tiny_scenario(tmp_path / "tiny.json"))
    env = jaxmarl_baselines.LogWrapper(AUVSalvageMARL(params))
    metrics = jax.device_get(jax.jit(make_train(env))(jax.random.PRNGKey(0)))
    for name, values in metrics.items():
        assert np.all(np.isfinite(values)), name
    # Every env finishes one 20-step episode per update (or more, when it terminates early).
    assert np.all(metrics["episodes"] >= NUM_ENVS)
    # From a uniform random policy (wasting energy, hardly ever salvaging) the team return
    # rises clearly, the policy sharpens and the critic's error falls.
    ret = metrics["return"]
    assert ret[-3:].mean() > ret[:2].mean() + 10.0, ret
    assert metrics["entropy"][-1] < metrics["entropy"][0] - 0.1, metrics["entropy"]
    assert metrics["value_loss"][-3:].mean() < metrics["value_loss"][:2].mean(), metrics["value_loss"]
