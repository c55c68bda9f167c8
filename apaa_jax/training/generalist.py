"""The generalist trainer: one attention policy for random scenarios of many sizes.

PureJaxRL-style, everything here is pure and jittable. ``GeneralistTrain.iteration`` is one
XLA program: for every scenario size of ``config.sizes`` (a static Python loop, each size its
own static shapes) ``num_envs`` episodes step ``rollout_steps`` times, every episode that ends
auto-resets to a fresh random scenario (Sec. 6.1 ranges), and then one PPO-Clip update (or,
during the warm start, one imitation update) runs on all sizes together: every minibatch holds
a slice of every size, and the loss is the mean over all real (unpadded) AUV-steps.

The loss pieces (GAE, clipped surrogate, value loss) are the ones the PPO baseline uses
(:mod:`apaa_jax.learners.ppo`); only the network (:mod:`apaa_jax.learners.attention`), the
observation (:mod:`apaa_jax.env.entities`) and the action interface
(:mod:`apaa_jax.policies.macro`) differ.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import optax
from flax import struct

from apaa_jax.env.entities import EntityObs, entity_observation
from apaa_jax.env.environment import reset, step
from apaa_jax.env.params import EnvParams, EnvState
from apaa_jax.env.scenarios import RandomScenarioConfig, random_params, random_params_like
from apaa_jax.learners.attention import AllocationNet
from apaa_jax.learners.ppo import gae_advantages
from apaa_jax.policies.coalition import coalition_plan
from apaa_jax.policies.macro import macro_from_targets, macro_to_motion
from apaa_jax.training.config import TrainConfig, parse_sizes


def size_template(num_auvs: int, num_targets: int, **overrides) -> EnvParams:
    """Random-scenario params of one size; their constants are what every episode uses."""
    return random_params(jax.random.PRNGKey(0),
                         RandomScenarioConfig(num_auvs=num_auvs, num_targets=num_targets),
                         **overrides)


def make_network(config: TrainConfig) -> AllocationNet:
    """The :class:`AllocationNet` of ``config``."""
    return AllocationNet(interface=config.interface, dim=config.attention_dim,
                         heads=config.attention_heads)


def greedy_actions(network, net_params, state, params, interface: str):
    """The network's argmax choice as motion actions (``(N_u,)`` int32) for one episode."""
    obs = entity_observation(state, params)
    logits, _ = network.apply(net_params, obs)
    choice = jnp.argmax(logits, axis=-1).astype(jnp.int32)
    if interface == "macro":
        return macro_to_motion(state, params, choice)
    return choice


def network_policy(network, net_params, interface: str):
    """``policy(key, state, params)`` of a trained network (greedy), usable by ``rollout``."""

    def policy(key, state, params):
        del key
        return greedy_actions(network, net_params, state, params, interface)

    return policy


@struct.dataclass
class Envs:
    """The episodes of one size in flight: scenario and state, leading axis ``E``."""

    params: EnvParams
    state: EnvState


@struct.dataclass
class GeneralistState:
    params: dict
    """Network parameters."""
    opt_state: optax.OptState
    envs: tuple
    """One :class:`Envs` per size of ``config.sizes``."""
    key: jnp.ndarray
    """Split every iteration, never reused."""
    iteration: jnp.ndarray
    """Iterations done (int32)."""
    env_steps: jnp.ndarray
    """Environment steps taken so far, all sizes (int32)."""


@struct.dataclass
class Rollout:
    """What one size's ``rollout_steps`` steps hand to the update (leading axes ``T, E``)."""

    obs: EntityObs
    action: jnp.ndarray
    logp: jnp.ndarray
    value: jnp.ndarray
    reward: jnp.ndarray
    done: jnp.ndarray
    teacher: jnp.ndarray


def _select(flag, new, old):
    """Per episode (leading axis) ``where(flag, new, old)`` over pytrees."""
    return jax.tree.map(
        lambda a, b: jnp.where(flag.reshape(flag.shape + (1,) * (a.ndim - flag.ndim)), a, b),
        new, old)


def _log_softmax_at(logits, action):
    logp = jax.nn.log_softmax(logits, axis=-1)
    return jnp.take_along_axis(logp, action[..., None], axis=-1)[..., 0]


@dataclasses.dataclass(frozen=True)
class GeneralistTrain:
    """The pure pieces of a generalist run; see :func:`make_generalist_train`."""

    config: TrainConfig
    sizes: tuple
    templates: tuple
    network: AllocationNet
    optimizer: optax.GradientTransformation

    # ----------------------------------------------------------------- setup
    def _fresh(self, template, key):
        params = jax.vmap(lambda k: random_params_like(template, k))(
            jax.random.split(key, self.config.num_envs))
        _, state = jax.vmap(reset, in_axes=(None, 0))(None, params)
        return Envs(params=params, state=state)

    def init(self, key) -> GeneralistState:
        k_net, k_env, k_run = jax.random.split(key, 3)
        _, s0 = reset(None, self.templates[0])
        net_params = self.network.init(k_net, entity_observation(s0, self.templates[0]))
        envs = tuple(self._fresh(t, k) for t, k in
                     zip(self.templates, jax.random.split(k_env, len(self.templates))))
        return GeneralistState(params=net_params, opt_state=self.optimizer.init(net_params),
                               envs=envs, key=k_run, iteration=jnp.zeros((), jnp.int32),
                               env_steps=jnp.zeros((), jnp.int32))

    # -------------------------------------------------------------- rollouts
    def _reward(self, info):
        c = self.config
        # r_c is one value per episode, paid to every AUV (Eq. 17).
        return (c.reward_task * info["r_c"][..., None] + c.reward_energy * info["r_e"]
                + c.reward_move * info["r_m"] + c.reward_collision * info["r_o"])

    def _rollout(self, net_params, envs: Envs, template, key, imitation: bool):
        """``rollout_steps`` steps of one size; returns ``(envs, Rollout, last_value, log)``."""
        c = self.config
        use_teacher = imitation
        apply = jax.vmap(self.network.apply, in_axes=(None, 0))

        def one(carry, k):
            envs = carry
            k_act, k_mix, k_new = jax.random.split(k, 3)
            params, state = envs.params, envs.state
            obs = jax.vmap(entity_observation)(state, params)
            logits, value = apply(net_params, obs)
            sampled = jax.random.categorical(k_act, logits).astype(jnp.int32)
            if use_teacher:
                teacher = jax.vmap(lambda s, p: macro_from_targets(coalition_plan(s, p)))(
                    state, params)
                mix = jax.random.bernoulli(k_mix, c.imitation_mix, sampled.shape)
                action = jnp.where(mix, teacher, sampled)
            else:
                teacher = jnp.zeros_like(sampled)
                action = sampled
            if c.interface == "macro":
                motion = jax.vmap(macro_to_motion)(state, params, action)
            else:
                motion = action
            _, nstate, _, done, info = jax.vmap(step, in_axes=(None, 0, 0, 0))(
                None, state, motion, params)
            reward = self._reward(info)
            m = nstate.metrics
            finished = {
                "episodes": jnp.sum(done.astype(jnp.float32)),
                "salvage_rate": jnp.sum(jnp.where(done, m.salvaged / template.num_targets, 0.0)),
                "task_fraction": jnp.sum(jnp.where(
                    done, m.task_reward / (template.num_auvs
                                           * jnp.sum(params.scenario.target_emergency, -1)), 0.0)),
            }
            fresh = self._fresh(template, k_new)
            envs = _select(done, fresh, Envs(params=params, state=nstate))
            rec = Rollout(obs=obs, action=action, logp=_log_softmax_at(logits, action),
                          value=value, reward=reward, done=done, teacher=teacher)
            return envs, (rec, finished)

        envs, (rec, finished) = jax.lax.scan(one, envs, jax.random.split(key, c.rollout_steps))
        last_obs = jax.vmap(entity_observation)(envs.state, envs.params)
        _, last_value = apply(net_params, last_obs)
        return envs, rec, last_value, jax.tree.map(jnp.sum, finished)

    # ---------------------------------------------------------------- update
    def _targets(self, rec: Rollout, last_value):
        """GAE advantages and returns per (env, AUV), ``(T, E, U)``; ends of episodes cut the
        bootstrap (the next row already belongs to a new scenario)."""
        c = self.config
        next_values = jnp.concatenate([rec.value[1:], last_value[None]], axis=0)
        discounts = c.gamma * (1.0 - rec.done.astype(jnp.float32))[..., None]
        discounts = jnp.broadcast_to(discounts, rec.reward.shape)
        valid = jnp.ones(rec.reward.shape[:1], bool)
        gae = jax.vmap(jax.vmap(gae_advantages, in_axes=(1, 1, 1, 1, None, None), out_axes=1),
                       in_axes=(1, 1, 1, 1, None, None), out_axes=1)
        return gae(rec.reward, rec.value, next_values, discounts, valid, c.ppo_lambda)

    def _loss(self, net_params, batches, imitation: bool):
        """Mean over every real AUV-step of every size's minibatch slice."""
        c = self.config
        apply = jax.vmap(self.network.apply, in_axes=(None, 0))
        sums = {"pg": 0.0, "vf": 0.0, "ent": 0.0, "bc": 0.0, "n": 0.0}
        for b in batches:
            logits, value = apply(net_params, b["obs"])
            mask = b["obs"].auv_mask.astype(jnp.float32)
            logp_all = jax.nn.log_softmax(logits, axis=-1)
            logp = jnp.take_along_axis(logp_all, b["action"][..., None], axis=-1)[..., 0]
            ratio = jnp.exp(logp - b["logp"])
            adv = b["adv"]
            surr = jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - c.ppo_clip, 1 + c.ppo_clip) * adv)
            probs = jnp.exp(logp_all)
            ent = -jnp.sum(jnp.where(probs > 0, probs * logp_all, 0.0), axis=-1)
            bc = -jnp.take_along_axis(logp_all, b["teacher"][..., None], axis=-1)[..., 0]
            sums["pg"] += -jnp.sum(surr * mask)
            sums["vf"] += 0.5 * jnp.sum(jnp.square(value - b["ret"]) * mask)
            sums["ent"] += jnp.sum(ent * mask)
            sums["bc"] += jnp.sum(bc * mask)
            sums["n"] += jnp.sum(mask)
        n = jnp.maximum(sums["n"], 1.0)
        pg, vf, ent, bc = (sums[k] / n for k in ("pg", "vf", "ent", "bc"))
        if imitation:
            total = bc + c.ppo_vf_coef * vf
        else:
            total = pg + c.ppo_vf_coef * vf - c.ppo_ent_coef * ent
        return total, {"policy_loss": pg, "value_loss": vf, "entropy": ent, "imitation_loss": bc}

    def _update(self, gs: GeneralistState, key, data, imitation: bool):
        c = self.config
        # Advantages standardised over every real AUV-step of every size.
        masks = [d["obs"].auv_mask.astype(jnp.float32) for d in data]
        n = sum(jnp.sum(m) for m in masks)
        mean = sum(jnp.sum(d["adv"] * m) for d, m in zip(data, masks)) / n
        var = sum(jnp.sum(jnp.square(d["adv"] - mean) * m) for d, m in zip(data, masks)) / n
        data = [dict(d, adv=(d["adv"] - mean) / (jnp.sqrt(var) + 1e-8) * m)
                for d, m in zip(data, masks)]
        rows = c.rollout_steps * c.num_envs
        size = rows // c.ppo_minibatches
        grad_fn = jax.grad(self._loss, has_aux=True)

        def minibatch(carry, idx_per_size):
            params, opt_state = carry
            batches = [jax.tree.map(lambda x, i=i: x[i], d) for d, i in zip(data, idx_per_size)]
            grads, metrics = grad_fn(params, batches, imitation)
            upd, opt_state = self.optimizer.update(grads, opt_state, params)
            return (optax.apply_updates(params, upd), opt_state), metrics

        def epoch(carry, k):
            ks = jax.random.split(k, len(data))
            perms = tuple(jax.random.permutation(kk, rows)[: size * c.ppo_minibatches]
                          .reshape(c.ppo_minibatches, size) for kk in ks)
            return jax.lax.scan(minibatch, carry, perms)

        (params, opt_state), metrics = jax.lax.scan(
            epoch, (gs.params, gs.opt_state), jax.random.split(key, c.ppo_epochs))
        return params, opt_state, jax.tree.map(jnp.mean, metrics)

    def iteration(self, gs: GeneralistState, imitation: bool = False):
        """Roll out every size, then one update; returns ``(state, log)``."""
        c = self.config
        key, k_roll, k_upd = jax.random.split(gs.key, 3)
        new_envs, data = [], []
        log = {"episodes": 0.0, "salvage_rate": 0.0, "task_fraction": 0.0, "reward": 0.0}
        for envs, template, k in zip(gs.envs, self.templates,
                                     jax.random.split(k_roll, len(self.templates))):
            envs, rec, last_value, finished = self._rollout(gs.params, envs, template, k,
                                                            imitation)
            adv, ret = self._targets(rec, last_value)
            flat = lambda x: x.reshape((-1, *x.shape[2:]))  # noqa: E731
            data.append({"obs": jax.tree.map(flat, rec.obs), "action": flat(rec.action),
                         "logp": flat(rec.logp), "adv": flat(adv), "ret": flat(ret),
                         "teacher": flat(rec.teacher)})
            new_envs.append(envs)
            for name in ("episodes", "salvage_rate", "task_fraction"):
                log[name] = log[name] + finished[name]
            log["reward"] = log["reward"] + jnp.mean(rec.reward)
        params, opt_state, metrics = self._update(gs, k_upd, data, imitation)
        steps = c.rollout_steps * c.num_envs * len(self.templates)
        log = {"episodes": log["episodes"],
               "salvage_rate": log["salvage_rate"] / jnp.maximum(log["episodes"], 1.0),
               "task_fraction": log["task_fraction"] / jnp.maximum(log["episodes"], 1.0),
               "reward": log["reward"] / len(self.templates), **metrics}
        gs = GeneralistState(params=params, opt_state=opt_state, envs=tuple(new_envs), key=key,
                             iteration=gs.iteration + 1, env_steps=gs.env_steps + steps)
        return gs, log

    def chunk(self, gs: GeneralistState, num_iterations: int, imitation: bool = False):
        """``num_iterations`` iterations as one ``lax.scan``; logs stacked ``(K,)``."""
        return jax.lax.scan(lambda s, _: self.iteration(s, imitation), gs, None,
                            length=num_iterations)

    def policy(self, net_params):
        """The greedy policy of ``net_params`` as ``policy(key, state, params)``."""
        return network_policy(self.network, net_params, self.config.interface)


def make_generalist_train(config: TrainConfig, env_params: EnvParams | None = None):
    """Bind ``config`` (``network=attention``) to its sizes: ``config.sizes``, or the size of
    ``env_params`` when that is empty. ``env_params`` also supplies the model constants."""
    if config.sizes:
        sizes = parse_sizes(config.sizes)
    elif env_params is not None:
        sizes = ((env_params.num_auvs, env_params.num_targets),)
    else:
        raise ValueError("config field 'sizes' must name at least one size (e.g. 3x5) when "
                         "no scenario is given")
    rows = config.rollout_steps * config.num_envs
    if rows % config.ppo_minibatches:
        raise ValueError(f"config field 'ppo_minibatches' must divide rollout_steps x num_envs "
                         f"= {rows}, got {config.ppo_minibatches}")
    overrides = {}
    if env_params is not None:
        overrides = {f.name: getattr(env_params, f.name) for f in dataclasses.fields(env_params)
                     if f.name not in ("scenario", "region")}
    templates = tuple(size_template(u, m, **overrides) for u, m in sizes)
    optimizer = optax.chain(optax.clip_by_global_norm(config.ppo_max_grad_norm),
                            optax.adam(config.lr))
    return GeneralistTrain(config=config, sizes=sizes, templates=templates,
                           network=make_network(config), optimizer=optimizer)
