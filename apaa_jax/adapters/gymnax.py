"""The salvage environment as a gymnax ``Environment`` over the whole team (docs/ecosystem.md).

One "agent" controls every AUV. By default the action is the joint action, an ``(N_u,)`` int
array of actions in ``0 .. NUM_ACTIONS - 1`` (:class:`JointDiscrete`, for a factorised
policy head). ``AUVSalvageGymnax(params, flat_actions=True)`` offers it instead as one
``Discrete(17 ** N_u)`` action, the form a single-head trainer such as PureJaxRL's ``ppo.py``
needs (``action_space(params).n``): the integer ``a`` is decoded in mixed radix 17 with AUV 0
as the lowest digit, ``a = sum_i a_i * 17 ** i`` (:func:`flat_to_joint`,
:func:`joint_to_flat`). That is refused above :data:`MAX_FLAT_ACTIONS` joint actions (more
than 3 AUVs).

The observation is every AUV's observation, an ``(N_u, obs_dim)`` array (wrap with gymnax's
``FlattenObservationWrapper`` for a flat vector); the reward is the team reward, the sum of
the AUVs' rewards, so an episode's return is its team cumulative reward (TCR).

``step`` follows gymnax's (>= 1.0) convention: it returns ``(obs, state, reward, terminated,
truncated, info)`` and resets automatically when either is true (the finished episode's last
observation is in ``info["final_observation"]``). ``terminated`` means every target was
salvaged or dissolved (no bootstrap); ``truncated`` means the time limit ``params.max_steps``
(gymnax's ``max_steps_in_episode``) was reached with targets still open. ``info`` also holds
the episode's metrics so far (``tcr``, ``task_reward``, ``energy_used``, ``collisions``, ``time``,
``salvaged``): the finished episode's totals on the step that ends it.

``gymnax.wrappers.LegacyStepAPIWrapper`` turns that into gymnax 0.x's
``(obs, state, reward, done, info)``, which PureJaxRL's own wrappers unpack.

The environment parameters are the project's own :class:`~apaa_jax.env.EnvParams` (a pytree,
so they can be vmapped over scenarios). ``default_params`` is the one given at construction as
a :class:`GymnaxEnvParams`, which adds gymnax's name for the time limit,
``max_steps_in_episode`` (read by e.g. ``gymnax.experimental.RolloutWrapper``); ``reset`` and
``step`` take either class.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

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

MAX_FLAT_ACTIONS = 5000
"""Most joint actions ``17 ** N_u`` that ``flat_actions=True`` offers as one ``Discrete``
(one categorical head of that many logits): 3 AUVs (4913) pass, 4 (83521) do not."""

FLAT_ACTION_SHAPES = ((), (1,))
"""Accepted shapes of a flat action: a scalar, or a batch-of-one ``(1,)``."""


@struct.dataclass
class GymnaxEnvParams(EnvParams):
    """:class:`~apaa_jax.env.EnvParams` with gymnax's name for the time limit.

    ``max_steps_in_episode`` is ``max_steps`` (one static field, two names), and
    ``replace(max_steps_in_episode=n)`` sets it, as gymnax's tools expect of their params.
    """

    @property
    def max_steps_in_episode(self) -> int:
        """gymnax's name for :attr:`~apaa_jax.env.EnvParams.max_steps`."""
        return self.max_steps

    @classmethod
    def of(cls, params: EnvParams) -> GymnaxEnvParams:
        """``params`` as a :class:`GymnaxEnvParams` (itself if it already is one)."""
        if isinstance(params, cls):
            return params
        if not isinstance(params, EnvParams):
            raise TypeError(f"params must be an apaa_jax.env.EnvParams, got {type(params).__name__}")
        return cls(**{f.name: getattr(params, f.name) for f in dataclasses.fields(params)})


def _replace(self, **updates) -> GymnaxEnvParams:
    """``dataclasses.replace`` that also takes ``max_steps_in_episode`` for ``max_steps``."""
    if "max_steps_in_episode" in updates:
        if "max_steps" in updates:
            raise ValueError("give max_steps or max_steps_in_episode, not both (they are one field)")
        steps = updates.pop("max_steps_in_episode")
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
            raise ValueError("max_steps_in_episode must be a positive Python int (it is the static "
                             f"field EnvParams.max_steps), got {steps!r}")
        updates["max_steps"] = steps
    return dataclasses.replace(self, **updates)


# flax's decorator installs its own ``replace``; this one also knows gymnax's field name.
GymnaxEnvParams.replace = _replace


def flat_action_count(num_auvs: int) -> int:
    """Number of flat joint actions, ``17 ** num_auvs``."""
    return NUM_ACTIONS ** num_auvs


def flat_to_joint(action, num_auvs: int) -> jnp.ndarray:
    """``(..., num_auvs)`` int32 joint actions from flat ones in ``0 .. 17 ** num_auvs - 1``.

    Mixed radix 17, AUV 0 the lowest digit: AUV ``i`` takes ``(a // 17 ** i) % 17``. Inside a
    compiled step the range is not checked (a value outside it wraps around).
    """
    radix = jnp.asarray([NUM_ACTIONS ** i for i in range(num_auvs)], jnp.int32)
    action = jnp.asarray(action, jnp.int32)[..., None]
    return (action // radix) % NUM_ACTIONS


def joint_to_flat(joint) -> jnp.ndarray:
    """Flat int32 actions from ``(..., N_u)`` joint ones: the inverse of :func:`flat_to_joint`."""
    joint = jnp.asarray(joint, jnp.int32)
    radix = jnp.asarray([NUM_ACTIONS ** i for i in range(joint.shape[-1])], jnp.int32)
    return jnp.sum(joint * radix, axis=-1)


class JointDiscrete(_spaces.Box):
    """``(N_u,)`` integer actions, each in ``0 .. num_categories - 1`` (a multi-discrete space
    in gymnax's ``Box`` form, whose ``low`` and ``high`` are inclusive). ``contains`` takes
    whole-number floats as actions and no bool array, as the environment does."""

    def __init__(self, num_categories: int, num_agents: int):
        super().__init__(0, num_categories - 1, (num_agents,), jnp.int32)
        self.num_categories = num_categories

    def sample(self, key):
        return jax.random.randint(key, self.shape, 0, self.num_categories, jnp.int32)

    def contains(self, x):
        x = jnp.asarray(x)
        if x.dtype == jnp.bool_:  # the env refuses bool actions (check_actions): so does the space
            return jnp.asarray(False)
        integral = jnp.all(x == jnp.round(x)) if jnp.issubdtype(x.dtype, jnp.floating) else True
        return jnp.logical_and(super().contains(x), integral) & (x.shape == self.shape)


def max_flat_auvs() -> int:
    """The most AUVs ``flat_actions=True`` takes: the largest ``n`` with ``17 ** n <=
    MAX_FLAT_ACTIONS`` (3)."""
    n = 0
    while flat_action_count(n + 1) <= MAX_FLAT_ACTIONS:
        n += 1
    return n


def check_flat_actions(num_auvs: int) -> int:
    """``17 ** num_auvs``, or a ``ValueError`` naming the alternatives when it exceeds
    :data:`MAX_FLAT_ACTIONS`."""
    n = flat_action_count(num_auvs)
    if n > MAX_FLAT_ACTIONS:
        raise ValueError(
            f"flat_actions=True offers one Discrete(17 ** num_auvs) action, and num_auvs = "
            f"{num_auvs} gives {n} joint actions, above MAX_FLAT_ACTIONS = {MAX_FLAT_ACTIONS} "
            f"(num_auvs <= {max_flat_auvs()}) for a single categorical head. Use the MARL adapter, "
            "apaa_jax.adapters.jaxmarl.AUVSalvageMARL (one Discrete(17) per AUV), or "
            "AUVSalvageGymnax(params) without flat_actions (a JointDiscrete (N_u,) "
            "multi-discrete action for a factorised head)")
    return n


class AUVSalvageGymnax(_env.Environment):
    """gymnax view of one scenario; the team is one agent.

    Args:
      params: the scenario and constants (:class:`~apaa_jax.env.EnvParams`).
      flat_actions: ``False`` (default): the action is the ``(N_u,)`` joint action
        (:class:`JointDiscrete`). ``True``: one ``Discrete(17 ** N_u)`` action, decoded by
        :func:`flat_to_joint`; a ``ValueError`` when that exceeds :data:`MAX_FLAT_ACTIONS`.
    """

    def __init__(self, params: EnvParams, flat_actions: bool = False):
        super().__init__()
        if not isinstance(flat_actions, bool):
            raise TypeError(f"flat_actions must be True or False, got {flat_actions!r}")
        self._default_params = GymnaxEnvParams.of(params)
        self.flat_actions = flat_actions
        if flat_actions:
            check_flat_actions(params.num_auvs)

    @property
    def default_params(self) -> GymnaxEnvParams:
        return self._default_params

    def joint_action(self, action, params: EnvParams) -> jnp.ndarray:
        """The ``(N_u,)`` int32 joint action that ``action`` stands for (decoded when
        ``flat_actions``); a ``ValueError`` for a wrongly shaped one."""
        action = jnp.asarray(action)
        n_u = params.num_auvs
        if self.flat_actions:
            if action.shape not in FLAT_ACTION_SHAPES:
                raise ValueError(
                    f"action has shape {action.shape}: with flat_actions=True it must be one "
                    f"integer in 0..{flat_action_count(n_u) - 1}, of shape () or (1,)")
            return flat_to_joint(action.reshape(()), n_u)
        if action.shape != (n_u,):
            raise ValueError(
                f"action has shape {action.shape}: the joint action must have shape ({n_u},), "
                f"one action in 0..{NUM_ACTIONS - 1} per AUV (or pass flat_actions=True for a "
                "single Discrete action)")
        return action.astype(jnp.int32)

    def reset_env(self, key, params: EnvParams):
        return environment.reset(key, params)

    def step_env(self, key, state, action, params: EnvParams):
        obs, state, rew, _, info = environment.step(
            key, state, self.joint_action(action, params), params)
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
        """``17 ** N_u`` with ``flat_actions`` (the ``Discrete``'s ``n``); otherwise the actions
        per AUV, 17 (the joint action has one per AUV)."""
        if self.flat_actions:
            return flat_action_count(self.default_params.num_auvs)
        return NUM_ACTIONS

    def action_space(self, params: EnvParams | None = None):
        """``Discrete(17 ** N_u)`` with ``flat_actions``, else :class:`JointDiscrete`."""
        params = self.default_params if params is None else params
        if self.flat_actions:
            return _spaces.Discrete(check_flat_actions(params.num_auvs))
        return JointDiscrete(NUM_ACTIONS, params.num_auvs)

    def observation_space(self, params: EnvParams | None = None):
        params = self.default_params if params is None else params
        shape = (params.num_auvs, obs_dim(params.num_auvs, params.num_targets))
        # Scaled to roughly [-1, 1] but not clipped, so unbounded.
        return _spaces.Box(-jnp.inf, jnp.inf, shape, jnp.float32)
