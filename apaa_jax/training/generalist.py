"""The generalist trainer: one attention policy for random scenarios of many sizes.

PureJaxRL-style, everything here is pure and jittable. ``GeneralistTrain.iteration`` is one
XLA program: for every scenario size of ``config.generalist.sizes`` (a static Python loop, each
size its own static shapes) ``num_envs`` episodes step ``rollout_steps`` times, every episode
that ends auto-resets to a fresh random scenario (Sec. 6.1 ranges), and then the learner
updates once on all sizes together. During a distillation phase the teacher's choices (the
coalition allocator's, or the network's own improved by rollouts) are mixed into the actions
and the learner's loss imitates them (DAgger).

The loop is shared; the learner is a small set of pieces plugged into it
(:mod:`apaa_jax.training.generalist_learners`): PPO-Clip, Double DQN, or DDQN with the
rank-keyed amendment (APAA). Only the network (:mod:`apaa_jax.learners.attention`), the
observation (:mod:`apaa_jax.env.entities`) and the action interface
(:mod:`apaa_jax.policies.macro`) differ from the paper's learners.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from apaa_jax.env.entities import EntityObs, entity_observation
from apaa_jax.env.environment import reset, step
from apaa_jax.env.forecast import ForecastErrorConfig, draw_forecast
from apaa_jax.env.observation import agent_view
from apaa_jax.env.params import EnvParams, EnvState
from apaa_jax.env.scenarios import RandomScenarioConfig, random_params, random_params_like
from apaa_jax.learners.attention import AllocationNet
from apaa_jax.planning.improve import improve_choice, improved_policy, top_candidates
from apaa_jax.policies.coalition import coalition_plan
from apaa_jax.policies.macro import macro_from_targets, macro_to_motion
from apaa_jax.training.config import ATTENTION_ALGOS, TrainConfig, parse_sizes
from apaa_jax.training.generalist_learners import LearnerState


def size_template(num_auvs: int, num_targets: int, **overrides) -> EnvParams:
    """Random-scenario params of one size; their constants are what every episode uses."""
    return random_params(jax.random.PRNGKey(0),
                         RandomScenarioConfig(num_auvs=num_auvs, num_targets=num_targets),
                         **overrides)


def make_network(config: TrainConfig) -> AllocationNet:
    """The :class:`AllocationNet` of ``config``."""
    return AllocationNet(interface=config.interface, dim=config.generalist.attention_dim,
                         heads=config.generalist.attention_heads)


def greedy_actions(network, net_params, state, params, interface: str):
    """The network's argmax choice as motion actions (``(N_u,)`` int32) for one episode."""
    obs = entity_observation(state, params)
    logits, _ = network.apply(net_params, obs)
    choice = jnp.argmax(logits, axis=-1).astype(jnp.int32)
    if interface == "macro":
        return macro_to_motion(state, params, choice)
    return choice


def search_policy(network, net_params, budget: int):
    """``learned-search``: the macro network improved at every decision by rollouts of
    itself (:func:`apaa_jax.planning.improve.improved_policy`): each AUV in turn tries the
    network's ``budget`` best choices (``budget = 1``: the network alone), each scored by
    playing the network to the end of the episode; never worse than the network from any
    state."""
    if budget < 1:
        raise ValueError(f"--search-budget must be >= 1 (candidates per AUV), got {budget}")

    def candidates(state, params):
        logits = network.apply(net_params, entity_observation(state, params))[0]
        return top_candidates(logits, budget)  # the argmax first: the network's own choice

    return improved_policy(candidates, network_policy(network, net_params, "macro"))


def network_policy(network, net_params, interface: str):
    """``policy(key, state, params)`` of a trained network (greedy), usable by ``rollout``."""

    def policy(key, state, params):
        del key
        return greedy_actions(network, net_params, state, params, interface)

    return policy


DISTILL_PHASES = ("imitation", "expert")
"""Phases whose updates distil a teacher's labels (the others are the learner's own)."""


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
    learner: LearnerState
    """The learner's own state (target network, replay pools, amendment, ...)."""
    envs: tuple
    """One :class:`Envs` per size of ``config.generalist.sizes``."""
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
    """``(T, E, N_u)`` the choice each AUV executed (the teacher's, where it was mixed in)."""
    reward: jnp.ndarray
    done: jnp.ndarray
    teacher: jnp.ndarray
    next_obs: EntityObs | None
    """The observation after the step, before an ended episode resets (learners that need
    it only)."""
    aux: dict
    """What the learner's ``act`` returned beside the action (PPO: logits and values)."""


def finished_totals(done, metrics, params: EnvParams, template: EnvParams) -> dict:
    """Sums over the episodes of a step's ``E`` environments that ended (``done``): their
    count, their salvaged shares of the ``N_m`` targets, and their task rewards as shares of
    the largest, ``N_u`` times the scenario's summed emergencies (each environment its own)."""
    return {
        "episodes": jnp.sum(done.astype(jnp.float32)),
        "salvage_rate": jnp.sum(jnp.where(done, metrics.salvaged / template.num_targets, 0.0)),
        "task_fraction": jnp.sum(jnp.where(
            done, metrics.task_reward / (template.num_auvs
                                         * jnp.sum(params.scenario.target_emergency, -1)),
            0.0)),
    }


def _select(flag, new, old):
    """Per episode (leading axis) ``where(flag, new, old)`` over pytrees."""
    return jax.tree.map(
        lambda a, b: jnp.where(flag.reshape(flag.shape + (1,) * (a.ndim - flag.ndim)), a, b),
        new, old)


@dataclasses.dataclass(frozen=True)
class GeneralistTrain:
    """The pure pieces of a generalist run; see :func:`make_generalist_train`."""

    config: TrainConfig
    sizes: tuple
    templates: tuple
    network: AllocationNet
    optimizer: optax.GradientTransformation
    learner: object
    """PPO, DDQN or APAA pieces (:mod:`apaa_jax.training.generalist_learners`)."""
    initial_params: object = None
    """Network weights (NumPy leaves) that start the run (``init_weights``); None: random."""

    # ----------------------------------------------------------------- setup
    def _scenario(self, template, key):
        """One fresh training scenario; under ``forecast_error`` with its own forecast, whose
        RMS is drawn uniformly in ``[0, forecast_error]`` (docs/forecast.md)."""
        g = self.config.generalist
        k_scenario, k_level, k_forecast = jax.random.split(key, 3)
        params = random_params_like(template, k_scenario)
        if g.forecast_error <= 0:
            return params
        rms = jax.random.uniform(k_level, (), jnp.float32, 0.0, g.forecast_error)
        config = ForecastErrorConfig(rms=g.forecast_error, correlation_length=g.forecast_length)
        return draw_forecast(k_forecast, params, config, rms=rms)

    def _fresh(self, template, key):
        params = jax.vmap(lambda k: self._scenario(template, k))(
            jax.random.split(key, self.config.num_envs))
        _, state = jax.vmap(reset, in_axes=(None, 0))(None, params)
        return Envs(params=params, state=state)

    def init(self, key) -> GeneralistState:
        k_net, k_env, k_run = jax.random.split(key, 3)
        examples = []
        for t in self.templates:
            _, s0 = reset(None, t)
            examples.append(entity_observation(s0, t))
        net_params = self.network.init(k_net, examples[0])
        if self.initial_params is not None:
            net_params = jax.tree.map(jnp.asarray, self.initial_params)
        envs = tuple(self._fresh(t, k) for t, k in
                     zip(self.templates, jax.random.split(k_env, len(self.templates))))
        return GeneralistState(params=net_params, opt_state=self.optimizer.init(net_params),
                               learner=self.learner.init(net_params, examples),
                               envs=envs, key=k_run, iteration=jnp.zeros((), jnp.int32),
                               env_steps=jnp.zeros((), jnp.int32))

    @property
    def log_fields(self) -> tuple:
        """The learner's metric names, logged per iteration beside the shared ones."""
        return self.learner.log_fields

    # -------------------------------------------------------------- rollouts
    def _reward(self, info):
        # r_c is one value per episode, paid to every AUV (Eq. 17).
        g = self.config.generalist
        return (g.reward_task * info["r_c"][..., None] + g.reward_energy * info["r_e"]
                + g.reward_move * info["r_m"] + g.reward_collision * info["r_o"])

    def teacher(self, phase: str, net_params):
        """The teacher of a distillation phase, one episode's ``(state, params) -> (N_u,)``
        macro choice: ``imitation``, the coalition allocator; ``expert``, the network's own
        choice improved by rollouts of itself (``search_budget`` candidates per AUV,
        :func:`apaa_jax.planning.improve.improve_choice`), so that each round's teacher is
        the network of that round made better, never worse (expert iteration)."""
        privileged = self.config.generalist.privileged_teacher
        if phase == "imitation":
            # A privileged coalition allocates on the truth; its labels are target choices.
            see = (lambda p: p.replace(forecast=None)) if privileged else (lambda p: p)
            return lambda s, p: macro_from_targets(coalition_plan(s, see(p)))
        base = network_policy(self.network, net_params, "macro")

        def improved(s, p):
            logits = self.network.apply(net_params, entity_observation(s, p))[0]
            candidates = top_candidates(logits, self.config.generalist.search_budget)
            # Privileged: the trials play in the truth, the network inside them still reads
            # the forecast, so each label is the best choice for the network as deployed.
            return improve_choice(s, p, candidates, base, imagine=not privileged)

        return improved

    def _rollout(self, shared, net_params, envs: Envs, size_state, template, key,
                 phase: str):
        """``rollout_steps`` steps of one size (``shared``: the learner's state common to all
        sizes); returns ``(envs, size_state, Rollout, last_obs, log)``. In a distillation
        phase (:data:`DISTILL_PHASES`) the teacher's choices are mixed into the actions."""
        c = self.config
        learner = self.learner
        distill = phase in DISTILL_PHASES
        teach = self.teacher(phase, jax.lax.stop_gradient(net_params)) if distill else None

        def one(carry, k):
            envs, size_state = carry
            k_act, k_mix, k_new = jax.random.split(k, 3)
            params, state = envs.params, envs.state
            obs = jax.vmap(entity_observation)(state, params)
            view = jax.vmap(agent_view)(state, obs)
            own, aux = learner.act(shared, size_state, net_params, k_act, view, params)
            if distill:
                teacher = jax.vmap(teach)(state, params)
                mix = jax.random.bernoulli(k_mix, c.generalist.imitation_mix, own.shape)
                action = jnp.where(mix, teacher, own)
            else:
                teacher = jnp.zeros_like(own)
                action = own
            if c.interface == "macro":
                motion = jax.vmap(macro_to_motion)(state, params, action)
            else:
                motion = action
            _, nstate, env_reward, done, info = jax.vmap(step, in_axes=(None, 0, 0, 0))(
                None, state, motion, params)
            reward = self._reward(info)
            size_state = learner.observe(size_state, nstate, env_reward, info, params, done)
            next_obs = (jax.vmap(entity_observation)(nstate, params)
                        if learner.needs_next_obs else None)
            finished = finished_totals(done, nstate.metrics, params, template)
            stepped = Envs(params=params, state=nstate)
            # Fresh scenarios only on steps where some episode ended (most steps have none).
            # The selection below keeps the same scenarios either way; only XLA's rounding
            # inside the compiled generator may differ from an unconditional call.
            fresh = jax.lax.cond(jnp.any(done), lambda: self._fresh(template, k_new),
                                 lambda: stepped)
            envs = _select(done, fresh, stepped)
            rec = Rollout(obs=obs, action=action, reward=reward, done=done, teacher=teacher,
                          next_obs=next_obs, aux=aux)
            return (envs, size_state), (rec, finished)

        (envs, size_state), (rec, finished) = jax.lax.scan(
            one, (envs, size_state), jax.random.split(key, c.generalist.rollout_steps))
        last_obs = jax.vmap(entity_observation)(envs.state, envs.params)
        return envs, size_state, rec, last_obs, jax.tree.map(jnp.sum, finished)

    def iteration(self, gs: GeneralistState, phase: str = "learn"):
        """Roll out every size, then one learner update (a distillation update in
        :data:`DISTILL_PHASES`); returns ``(state, log)``."""
        c = self.config
        key, k_roll, k_upd = jax.random.split(gs.key, 3)
        new_envs, new_sizes, rollouts, lasts = [], [], [], []
        log = {"episodes": 0.0, "salvage_rate": 0.0, "task_fraction": 0.0, "reward": 0.0}
        for envs, size_state, template, k in zip(
                gs.envs, gs.learner.sizes, self.templates,
                jax.random.split(k_roll, len(self.templates))):
            envs, size_state, rec, last_obs, finished = self._rollout(
                gs.learner.shared, gs.params, envs, size_state, template, k, phase)
            new_envs.append(envs)
            new_sizes.append(size_state)
            rollouts.append(rec)
            lasts.append(last_obs)
            for name in ("episodes", "salvage_rate", "task_fraction"):
                log[name] = log[name] + finished[name]
            log["reward"] = log["reward"] + jnp.mean(rec.reward)
        learner = gs.learner.replace(sizes=tuple(new_sizes))
        params, opt_state, learner, metrics = self.learner.update(
            gs.params, gs.opt_state, learner, k_upd, rollouts, lasts, phase in DISTILL_PHASES)
        steps = c.generalist.rollout_steps * c.num_envs * len(self.templates)
        log = {"episodes": log["episodes"],
               "salvage_rate": log["salvage_rate"] / jnp.maximum(log["episodes"], 1.0),
               "task_fraction": log["task_fraction"] / jnp.maximum(log["episodes"], 1.0),
               "reward": log["reward"] / len(self.templates), **metrics}
        gs = GeneralistState(params=params, opt_state=opt_state, learner=learner,
                             envs=tuple(new_envs), key=key, iteration=gs.iteration + 1,
                             env_steps=gs.env_steps + steps)
        return gs, log

    def chunk(self, gs: GeneralistState, num_iterations: int, phase: str = "learn"):
        """``num_iterations`` iterations of ``phase`` as one ``lax.scan``; logs stacked
        ``(K,)``."""
        return jax.lax.scan(lambda s, _: self.iteration(s, phase), gs, None,
                            length=num_iterations)

    def policy(self, net_params):
        """The greedy policy of ``net_params`` as ``policy(key, state, params)``."""
        return network_policy(self.network, net_params, self.config.interface)


def make_learner(config: TrainConfig, network: AllocationNet, optimizer):
    """The generalist learner pieces of ``config.algo``."""
    from apaa_jax.training import generalist_learners as gl

    if config.algo == "ppo":
        return gl.PPOLearner(config=config, network=network, optimizer=optimizer)
    if config.algo == "ddqn":
        return gl.DQNLearner(config=config, network=network, optimizer=optimizer)
    if config.algo == "apaa":

        return gl.APAALearner(config=config, network=network, optimizer=optimizer,
                              amendment=config.amendment)
    raise ValueError(f"config field 'algo' must be one of {list(ATTENTION_ALGOS)} with "
                     f"network=attention, got {config.algo!r}")


def make_generalist_train(config: TrainConfig, env_params: EnvParams | None = None,
                          initial_params=None):
    """Bind ``config`` (``network=attention``) to its sizes: ``config.generalist.sizes``, or the
    size of ``env_params`` when that is empty. ``env_params`` also supplies the model constants.
    ``initial_params``: weights that start the network (``init_weights``), checked against
    the network's shapes; None: a random initialisation."""
    if config.generalist.sizes:
        sizes = parse_sizes(config.generalist.sizes)
    elif env_params is not None:
        sizes = ((env_params.num_auvs, env_params.num_targets),)
    else:
        raise ValueError("config field 'sizes' must name at least one size (e.g. 3x5) when "
                         "no scenario is given")
    rows = config.generalist.rollout_steps * config.num_envs
    if config.algo == "ppo" and rows % config.ppo.minibatches:
        raise ValueError(f"config field 'ppo_minibatches' must divide rollout_steps x num_envs "
                         f"= {rows}, got {config.ppo.minibatches}")
    overrides = {}
    if env_params is not None:
        overrides = {f.name: getattr(env_params, f.name) for f in dataclasses.fields(env_params)
                     if f.name not in ("scenario", "region")}
    templates = tuple(size_template(u, m, **overrides) for u, m in sizes)
    optimizer = optax.chain(optax.clip_by_global_norm(config.ppo.max_grad_norm),
                            optax.adam(config.lr))
    network = make_network(config)
    if initial_params is not None:
        _, s0 = reset(None, templates[0])
        want = jax.eval_shape(network.init, jax.random.PRNGKey(0),
                              entity_observation(s0, templates[0]))
        got = jax.tree.map(lambda x: jax.ShapeDtypeStruct(np.shape(x), np.asarray(x).dtype),
                           initial_params)
        if jax.tree.structure(want) != jax.tree.structure(got) or jax.tree.leaves(want) != \
                jax.tree.leaves(got):
            raise ValueError("config field 'init_weights' names weights of another network "
                             f"shape than attention_dim={config.generalist.attention_dim}, "
                             f"attention_heads={config.generalist.attention_heads}")
    return GeneralistTrain(config=config, sizes=sizes, templates=templates, network=network,
                           optimizer=optimizer, learner=make_learner(config, network, optimizer),
                           initial_params=initial_params)
