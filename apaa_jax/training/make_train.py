"""``make_train(config, env_params)``: the whole training iteration as one XLA program.

PureJaxRL-style: everything below is pure and jittable. One *iteration* plays ``E`` episodes
side by side from reset to ``max_steps`` (done-masked, docs/training.md), then hands them to the
agent's ``learn``. ``chunk`` scans ``K`` iterations; ``jax.vmap`` over the runner state makes
one seed block (:mod:`apaa_jax.training.seed_blocks`) one program.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from apaa_jax.amendment.keys import target_ranks
from apaa_jax.amendment.sequences import init_sequences, record_step
from apaa_jax.env.actions import NUM_ACTIONS
from apaa_jax.env.environment import reset, step
from apaa_jax.env.observation import agent_view, obs_dim, observe_view
from apaa_jax.env.scenarios import random_params_like
from apaa_jax.learners.replay_buffer import Transition
from apaa_jax.play.rollout import rollout
from apaa_jax.training.agents import EpisodeBatch, make_agent


@struct.dataclass
class RunnerState:
    agent: object
    """The agent's state (networks, optimiser, buffer, exploration, amendment...)."""
    key: jnp.ndarray
    """PRNG key, split every iteration and never reused."""
    episodes: jnp.ndarray
    """Episodes played so far (int32): the counter ``n`` of Algorithm 1."""


@dataclasses.dataclass(frozen=True)
class Train:
    """The pure pieces of one training run; see :func:`make_train`."""

    config: object
    env_params: object
    agent: object

    def init(self, key) -> RunnerState:
        k_agent, k_run = jax.random.split(key)
        return RunnerState(agent=self.agent.init(k_agent), key=k_run,
                           episodes=jnp.zeros((), jnp.int32))

    def collect(self, agent_state, key, first_episode):
        """Play ``E`` episodes side by side; returns an :class:`EpisodeBatch`.

        The step loop is a ``lax.while_loop`` that ends when every episode is done (at most
        ``max_steps``); rows past an episode's end stay zero with ``valid`` False. The agent
        sees each step through an :class:`~apaa_jax.env.observation.AgentView`; for an agent
        that ``records_tasks`` (APAA) the loop also keeps every episode's task sequences from
        what ``step`` reports (``info["salvagers"]`` and the rewards).
        """
        num_envs = self.config.num_envs
        gamma = self.config.gamma
        episode = first_episode + 1 + jnp.arange(num_envs, dtype=jnp.int32)
        if self.config.paper.random_scenarios:
            k_reset, k_scen, k_steps = jax.random.split(key, 3)
            scenario_keys = jax.random.split(k_scen, num_envs)
            params = jax.vmap(self.scenario_params)(scenario_keys)
            p_axis = 0
        else:
            k_reset, k_steps = jax.random.split(key)
            scenario_keys = None
            params, p_axis = self.env_params, None
        obs, state = jax.vmap(reset, in_axes=(0, p_axis))(jax.random.split(k_reset, num_envs), params)
        n_u, n_m = self.env_params.num_auvs, self.env_params.num_targets
        seqs = None
        if self.agent.records_tasks:
            seqs = jax.tree.map(lambda x: jnp.broadcast_to(x, (num_envs, *x.shape)),
                                init_sequences(n_u, n_m))

        horizon = self.env_params.max_steps
        # Every step's random numbers, drawn before the loop in one batch: step t of env e
        # uses split(fold_in(k_steps, t), E)[e] -> (k_act, k_env), and the agent's draw from
        # k_act. The same keys as drawing inside the step, so the same numbers.
        with jax.named_scope("draw"):
            step_keys = jax.vmap(
                lambda t: jax.random.split(jax.random.fold_in(k_steps, t), num_envs))(
                jnp.arange(horizon))
            pair = jax.vmap(jax.vmap(jax.random.split))(step_keys)
            k_act, k_env = pair[:, :, 0], pair[:, :, 1]
            draws = jax.vmap(jax.vmap(lambda k: self.agent.draw(k, n_u)))(k_act)

        def env_step(obs, state, seqs, draw, k_env, ep, params):
            with jax.named_scope("act"):
                actions = self.agent.act_drawn(agent_state, draw, agent_view(state, obs), ep,
                                               params)
            with jax.named_scope("env_step"):
                nobs, nstate, rew, _, info = step(k_env, state, actions, params)
            if seqs is not None:
                with jax.named_scope("task_sequences"):
                    seqs = record_step(seqs, info["salvagers"], rew, info["valid"])
            discount = jnp.where(info["terminated"], 0.0, gamma) * jnp.ones_like(rew)
            tr = Transition(obs=obs, action=actions, reward=rew, next_obs=nobs, discount=discount)
            return nobs, nstate, seqs, tr, info["valid"]

        # Shapes of one step's outputs, to preallocate the (T, E, ...) record.
        vstep = jax.vmap(env_step, in_axes=(0, 0, 0, 0, 0, 0, p_axis))
        at = lambda tree, t: jax.tree.map(lambda x: x[t], tree)  # noqa: E731
        proto = jax.eval_shape(
            lambda: vstep(obs, state, seqs, at(draws, 0), k_env[0], episode, params)
        )
        record = jax.tree.map(lambda x: jnp.zeros((horizon, *x.shape), x.dtype), proto[3:])

        def cond(carry):
            t, _, state, _, _ = carry
            # Episodes are synchronous: stop once every one of them is done.
            return (t < horizon) & ~jnp.all(state.done)

        def body(carry):
            t, obs, state, seqs, rec = carry
            nobs, nstate, nseqs, tr, valid = vstep(obs, state, seqs, at(draws, t), k_env[t],
                                                   episode, params)
            with jax.named_scope("record"):
                rec = jax.tree.map(lambda r, x: jax.lax.dynamic_update_index_in_dim(r, x, t, 0),
                                   rec, (tr, valid))
            return t + 1, nobs, nstate, nseqs, rec

        _, _, final, seqs, (tr, valid) = jax.lax.while_loop(
            cond, body, (jnp.zeros((), jnp.int32), obs, state, seqs, record)
        )
        # Time-major record -> each episode's steps together, as the pool wants them.
        tr = jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), tr)
        ranks = None
        if getattr(self.agent, "amendment", None) is not None and self.agent.amendment.key != "index":
            ranks = target_ranks(params.scenario, self.agent.amendment.key)
            ranks = jnp.broadcast_to(ranks, (num_envs, ranks.shape[-1]))
        return EpisodeBatch(transitions=tr, valid=valid.T, final_state=final, episode=episode,
                            scenario_key=scenario_keys, target_rank=ranks, sequences=seqs)

    def scenario_params(self, key):
        """The random scenario that ``key`` draws (``random_scenarios``): the run scenario's
        sizes, region and constants around :func:`~apaa_jax.env.random_scenario`."""
        return random_params_like(self.env_params, key)

    def iteration(self, rs: RunnerState):
        """One compiled training iteration: E episodes, then ``learn``."""
        key, k_collect, k_learn = jax.random.split(rs.key, 3)
        eps = self.agent.epsilon(rs.agent)
        with jax.named_scope("collect"):
            batch = self.collect(rs.agent, k_collect, rs.episodes)
        with jax.named_scope("learn"):
            agent_state = self.agent.learn(rs.agent, k_learn, batch)
        out = {"metrics": batch.final_state.metrics, "epsilon": jnp.full((self.config.num_envs,), eps)}
        if batch.scenario_key is not None:
            out["scenario_key"] = batch.scenario_key
        rs = RunnerState(agent=agent_state, key=key, episodes=rs.episodes + self.config.num_envs)
        return rs, out

    def chunk(self, rs: RunnerState, num_iterations: int):
        """``num_iterations`` iterations as one ``lax.scan``; outputs stacked ``(K, E)``."""
        return jax.lax.scan(lambda s, _: self.iteration(s), rs, None, length=num_iterations)

    def train(self, key):
        """The whole run from ``key``: ``config.iterations`` iterations in one program."""
        return self.chunk(self.init(key), self.config.iterations)

    def evaluate(self, agent_state, greedy=None):
        """One greedy episode (``eps = 0``) on the scenario; returns its final state."""
        greedy = greedy or self.agent.greedy
        params = self.env_params

        def policy(key, state, p):
            del key
            return greedy(agent_state, observe_view(state, p), p)

        _, final, _ = rollout(jax.random.PRNGKey(0), params, policy)
        return final


def make_train(config, env_params) -> Train:
    """Bind a :class:`~apaa_jax.training.config.TrainConfig` to a scenario."""
    n_u, n_m = env_params.num_auvs, env_params.num_targets
    agent = make_agent(config, obs_dim(n_u, n_m), NUM_ACTIONS, n_u, n_m)
    return Train(config=config, env_params=env_params, agent=agent)


def seed_keys(config, indices=None) -> jnp.ndarray:
    """``(S, 2)`` keys: global seed ``g`` uses ``fold_in(PRNGKey(config.seed), g)``; ``indices``
    (default ``seed_offset + arange(num_seeds)``) are the global seed indices, e.g. a
    :class:`~apaa_jax.training.seed_blocks.SeedLayout`'s computed seeds."""
    base = jax.random.PRNGKey(config.seed)
    if indices is None:
        indices = config.seed_offset + jnp.arange(config.num_seeds)
    return jax.vmap(lambda s: jax.random.fold_in(base, s))(jnp.asarray(indices))
