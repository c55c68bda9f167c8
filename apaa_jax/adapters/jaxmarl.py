"""The salvage environment as a JaxMARL ``MultiAgentEnv`` (docs/ecosystem.md).

One agent per AUV, named ``auv_0 .. auv_{N-1}``. Observations, actions, rewards and dones
are dicts keyed by agent, as JaxMARL's trainers and wrappers (``LogWrapper``, the IPPO and
MAPPO baselines) expect; ``dones["__all__"]`` ends the episode for everyone, and
``MultiAgentEnv.step`` then auto-resets.

Rewards: by default (``reward="individual"``) each agent gets its own AUV's reward
``r_i = r_e + r_m + r_o + r_c`` as the environment computes it, so the agents' returns sum
to the team cumulative reward (TCR). ``reward="team"`` gives every agent the team reward
``sum_i r_i`` instead (the convention of fully cooperative methods such as QMIX or VDN),
so every agent's return is the TCR.

Actions: one ``Discrete(17)`` action per agent, a scalar int. JaxMARL's baselines unbatchify
their sampled actions with ``x.reshape((num_agents, num_envs, -1))``, so each env receives a
``(1,)`` array per agent; shapes ``()`` and ``(1,)`` are accepted alike and give the same
step. Any other shape raises a ``ValueError`` naming the agent.

Infos: every entry has shape ``(num_agents,)`` (JaxMARL's baselines reshape infos to one
value per actor). ``terminated`` and ``truncated`` tell a natural end (every target salvaged
or dissolved: no bootstrap) from the time limit (bootstrap). ``tcr``, ``task_reward``,
``energy_used``, ``collisions``, ``time`` and ``salvaged`` are the episode's metrics up to
and including this step: on the step where ``dones["__all__"]`` is true they are the
finished episode's totals (the state returned then already belongs to the next episode).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from apaa_jax.adapters import require
from apaa_jax.env import environment
from apaa_jax.env.actions import NUM_ACTIONS
from apaa_jax.env.observation import obs_dim, observe
from apaa_jax.env.params import EnvParams

_env = require("jaxmarl.environments.multi_agent_env", "jaxmarl")
_spaces = require("jaxmarl.environments.spaces", "jaxmarl")

SCALAR_ACTION_SHAPES = ((), (1,))
"""Accepted shapes of one agent's action: a scalar, or JaxMARL's unbatchified ``(1,)``."""

METRICS = ("tcr", "task_reward", "energy_used", "collisions", "time", "salvaged")
"""The episode metrics reported in ``infos`` (see :class:`~apaa_jax.env.EpisodeMetrics`)."""


class AUVSalvageMARL(_env.MultiAgentEnv):
    """JaxMARL view of one scenario: ``AUVSalvageMARL(params)``.

    Args:
      params: the scenario and constants (:class:`~apaa_jax.env.EnvParams`), e.g. from
        :func:`~apaa_jax.env.paper_params` or :func:`~apaa_jax.env.load_scenario`.
      reward: ``"individual"`` (each AUV's own reward, the default) or ``"team"`` (every
        agent gets the sum over AUVs).

    The state is the environment's own state; ``key`` is unused by the dynamics, which are
    deterministic given the scenario.
    """

    def __init__(self, params: EnvParams, reward: str = "individual"):
        if reward not in ("individual", "team"):
            raise ValueError(f"reward must be 'individual' or 'team', got {reward!r}")
        n_u = params.num_auvs
        super().__init__(num_agents=n_u)
        self.params = params
        self.reward = reward
        self.agents = [f"auv_{i}" for i in range(n_u)]
        self.num_actions = NUM_ACTIONS
        self.obs_dim = obs_dim(n_u, params.num_targets)
        # Scaled to roughly [-1, 1] but not clipped, so unbounded (as JaxMARL's MPE does).
        box = _spaces.Box(-jnp.inf, jnp.inf, (self.obs_dim,), jnp.float32)
        self.observation_spaces = {a: box for a in self.agents}
        self.action_spaces = {a: _spaces.Discrete(NUM_ACTIONS) for a in self.agents}

    # -- dict <-> (N_u, ...) array
    def _split(self, x):
        return {a: x[i] for i, a in enumerate(self.agents)}

    def joint_action(self, actions) -> jnp.ndarray:
        """``(N_u,)`` int32 joint action from a dict of per-agent scalar actions.

        Each agent's action may have shape ``()`` or ``(1,)`` (what JaxMARL's
        ``unbatchify`` gives); any other shape raises a ``ValueError``.
        """
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"actions lacks agents {missing}: it must have one action for each "
                             f"of {self.agents}")
        joint = []
        for a in self.agents:
            act = jnp.asarray(actions[a])
            if act.shape not in SCALAR_ACTION_SHAPES:
                raise ValueError(
                    f"actions[{a!r}] has shape {act.shape}: one agent's action must be a scalar "
                    f"in 0..{NUM_ACTIONS - 1}, of shape () or (1,) (JaxMARL's unbatchify gives "
                    "(1,) per env)")
            joint.append(act.reshape(()))
        return jnp.stack(joint).astype(jnp.int32)

    @partial(jax.jit, static_argnums=(0,))
    def reset(self, key):
        """``(obs_dict, state)`` at the start of an episode."""
        obs, state = environment.reset(key, self.params)
        return self._split(obs), state

    def step_env(self, key, state, actions):
        """One joint step without reset: ``(obs, state, rewards, dones, infos)``.

        ``actions[agent]`` is a scalar of shape ``()`` or ``(1,)`` (see :meth:`joint_action`).
        """
        joint = self.joint_action(actions)
        obs, state, rew, done, info = environment.step(key, state, joint, self.params)
        if self.reward == "team":
            rew = jnp.broadcast_to(jnp.sum(rew), rew.shape)
        n = self.num_agents
        per_agent = lambda x: jnp.broadcast_to(x, (n,))  # noqa: E731
        infos = {"terminated": per_agent(info["terminated"]),
                 "truncated": per_agent(info["truncated"])}
        infos.update({m: per_agent(getattr(state.metrics, m)) for m in METRICS})
        dones = {a: done for a in self.agents}
        dones["__all__"] = done
        return self._split(obs), state, self._split(rew), dones, infos

    def get_obs(self, state):
        """Observations keyed by agent (used when ``step`` is given a ``reset_state``)."""
        return self._split(observe(state, self.params))

    def get_avail_actions(self, state):
        """Every action is always available (a refused move only drifts)."""
        del state
        return {a: jnp.ones((NUM_ACTIONS,), bool) for a in self.agents}

    @property
    def agent_classes(self) -> dict:
        return {"auv": list(self.agents)}

    @property
    def name(self) -> str:
        return "AUVSalvage"
