"""The salvage environment as a gymnax ``Environment`` over the whole team (docs/ecosystem.md).

One "agent" controls every AUV: the action is the joint action, an ``(N_u,)`` int array of
actions in ``0 .. NUM_ACTIONS - 1``; the observation is every AUV's observation, an
``(N_u, obs_dim)`` array (wrap with gymnax's ``FlattenObservationWrapper`` for a flat
vector); the reward is the team reward, the sum of the AUVs' rewards, so an episode's return
is its team cumulative reward (TCR).

``step`` follows gymnax's convention: it returns ``(obs, state, reward, terminated,
truncated, info)`` and resets automatically when either is true (the finished episode's last
observation is in ``info["final_observation"]``). ``terminated`` means every target was
salvaged or dissolved (no bootstrap); ``truncated`` means the time limit
``params.max_steps`` was reached with targets still open. ``info`` also holds the episode's
metrics so far (``tcr``, ``task_reward``, ``energy_used``, ``collisions``, ``time``,
``salvaged``): the finished episode's totals on the step that ends it.

The environment parameters are the project's own :class:`~apaa_jax.env.EnvParams` (a pytree,
so they can be vmapped over scenarios); ``default_params`` is the one given at construction.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from apaa_jax.adapters import require
from apaa_jax.env import environment
from apaa_jax.env.actions import NUM_ACTIONS
from apaa_jax.env.observation import obs_dim, observe
from apaa_jax.env.params import EnvParams

_env = require("gymnax.environments.environment", "gymnax")
_spaces = require("gymnax.environments.spaces", "gymnax")
if not hasattr(_env.Environment, "is_truncated"):  # pragma: no cover
    raise ImportError("apaa_jax.adapters.gymnax needs gymnax with the terminated/truncated step "
                      "API (gymnax >= 1.0): pip install -U gymnax")

METRICS = ("tcr", "task_reward", "energy_used", "collisions", "time", "salvaged")
"""The episode metrics reported in ``info`` (see :class:`~apaa_jax.env.EpisodeMetrics`)."""


class JointDiscrete(_spaces.Box):
    """``(N_u,)`` integer actions, each in ``0 .. num_categories - 1`` (a multi-discrete space
    in gymnax's ``Box`` form, whose ``low`` and ``high`` are inclusive)."""

    def __init__(self, num_categories: int, num_agents: int):
        super().__init__(0, num_categories - 1, (num_agents,), jnp.int32)
        self.num_categories = num_categories

    def sample(self, key):
        return jax.random.randint(key, self.shape, 0, self.num_categories, jnp.int32)

    def contains(self, x):
        x = jnp.asarray(x)
        integral = jnp.all(x == jnp.round(x)) if jnp.issubdtype(x.dtype, jnp.floating) else True
        return jnp.logical_and(super().contains(x), integral) & (x.shape == self.shape)


class AUVSalvageGymnax(_env.Environment):
    """gymnax view of one scenario: ``AUVSalvageGymnax(params)``; the team is one agent."""

    def __init__(self, params: EnvParams):
        super().__init__()
        self._default_params = params

    @property
    def default_params(self) -> EnvParams:
        return self._default_params

    def reset_env(self, key, params: EnvParams):
        return environment.reset(key, params)

    def step_env(self, key, state, action, params: EnvParams):
        obs, state, rew, _, info = environment.step(
            key, state, jnp.asarray(action, jnp.int32), params)
        extra = {m: getattr(state.metrics, m) for m in METRICS}
        return obs, state, jnp.sum(rew), info["terminated"], extra

    def observe(self, key, state, action, params: EnvParams):
        del key, action
        return observe(state, params)

    def get_obs(self, state, params=None, key=None):
        return observe(state, self.default_params if params is None else params)

    def is_terminated(self, state, params: EnvParams):
        """Every target salvaged or dissolved."""
        return state.done & ~jnp.any(state.open_targets())

    def is_truncated(self, state, params: EnvParams):
        """The time limit reached with targets still open (the env's own ``truncated``)."""
        return (state.t >= params.max_steps) & jnp.any(state.open_targets())

    @property
    def name(self) -> str:
        return "AUVSalvage-team"

    @property
    def num_actions(self) -> int:
        """Actions per AUV (the joint action has one per AUV)."""
        return NUM_ACTIONS

    def action_space(self, params: EnvParams | None = None):
        params = self.default_params if params is None else params
        return JointDiscrete(NUM_ACTIONS, params.num_auvs)

    def observation_space(self, params: EnvParams | None = None):
        params = self.default_params if params is None else params
        shape = (params.num_auvs, obs_dim(params.num_auvs, params.num_targets))
        # Scaled to roughly [-1, 1] but not clipped, so unbounded.
        return _spaces.Box(-jnp.inf, jnp.inf, shape, jnp.float32)
