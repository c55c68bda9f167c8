"""Scenario, environment constants and state as ``flax.struct`` dataclasses.

Every array leaf can carry a leading batch axis, so ``jax.vmap`` runs many scenarios (params)
and many episodes (states) in one program. Fields that fix shapes or pick code paths
(``max_steps``, ``current_model``) are static.
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Scenario:
    """One task-allocation instance: AUVs (Table 6), targets (Table 7) and eddies (Eq. 4)."""

    auv_pos: jnp.ndarray
    """``(N_u, 2)`` initial positions ``up_i(0)`` [m]."""
    auv_speed: jnp.ndarray
    """``(N_u,)`` maximum speeds ``vmax_i`` [m/s]."""
    auv_power: jnp.ndarray
    """``(N_u,)`` salvage powers ``pow_i`` [kg] (Eq. 10)."""
    auv_energy: jnp.ndarray
    """``(N_u,)`` initial energies ``eg_i(0)`` [J] (``MAXE = 600``)."""
    target_pos: jnp.ndarray
    """``(N_m, 2)`` initial positions ``mp_j(0)`` [m]."""
    target_weight: jnp.ndarray
    """``(N_m,)`` initial weights ``w0_j`` [kg] (Eq. 7)."""
    target_emergency: jnp.ndarray
    """``(N_m,)`` initial emergencies ``e0_j`` (Eq. 8 scaled by ``e0_j``, docs/model.md)."""
    eddy_center: jnp.ndarray
    """``(m, 2)`` eddy centres ``p_e`` (Eq. 1)."""
    eddy_strength: jnp.ndarray
    """``(m,)`` signed strengths ``G_e`` of the vortex model; ``G > 0`` turns clockwise."""
    eddy_coef: jnp.ndarray
    """``(m, 2)`` intensity coefficients ``a = (a_x, a_y)`` of the ``paper`` model (Eqs. 2-3)."""

    @property
    def num_auvs(self) -> int:
        return self.auv_pos.shape[-2]

    @property
    def num_targets(self) -> int:
        return self.target_pos.shape[-2]

    @property
    def num_eddies(self) -> int:
        return self.eddy_center.shape[-2]


@struct.dataclass
class EnvParams:
    """A scenario plus every constant of the model (docs/model.md, Table 8)."""

    scenario: Scenario
    """The AUVs, targets and eddies."""
    region: float = 10.0
    """Side ``L`` of the square region ``[0, L]^2`` [m] (Sec. 6.1)."""
    dt: float = 1.0
    """Step length [s] (docs/model.md)."""
    salvage_radius: float = 0.5
    """``R_c``: an AUV closer than this to a target helps salvage it (Eq. 10, Table 8) [m]."""
    collision_radius: float = 0.1
    """``tau``: two AUVs closer than this collide (Eq. 16, Table 8) [m]."""
    drag: float = 3.425
    """``k``: energy cost ``k |v|^3 dt`` (Eq. 5, Table 8)."""
    decay: float = 0.01
    """``alpha``: each step a target loses ``alpha * w0`` of weight (Eq. 7, Table 8)."""
    core_radius: float = 1.0
    """``delta``: eddy core radius of the vortex model, floor of ``f`` in the paper model [m]."""
    slow_fraction: float = 0.7
    """Speed of actions 9..16 as a fraction of ``vmax`` (Sec. 4.2)."""
    energy_reward_coef: float = 2.0
    """``r_e = -coef * (|v| / vmax)^3`` (Eq. 14 with ``MAXE * MAXDE`` = one full-speed step)."""
    move_penalty: float = 0.5
    """``r_m = -move_penalty`` unless the AUV got closer to its nearest open target (Eq. 15)."""
    collision_penalty: float = 2.0
    """``r_o = -collision_penalty`` when another AUV is within ``tau`` (Eq. 16)."""
    dissolve_threshold: float = 1e-6
    """A weight below ``dissolve_threshold * w0`` is set to 0 (docs/model.md)."""
    obs_speed_scale: float = 3.0
    """Velocities are divided by this in observations (largest speed of Sec. 6.1) [m/s]."""
    obs_weight_scale: float = 5.0
    """Powers and weights are divided by this in observations (largest of Sec. 6.1) [kg]."""
    obs_energy_scale: float = 600.0
    """Energies are divided by this in observations (``MAXE``, Table 6) [J]."""
    obs_emergency_scale: float = 10.0
    """Emergencies are divided by this in observations (largest ``e0`` of Sec. 6.1)."""
    obs_current_scale: float = 1.0
    """The current at the AUV is divided by this in observations [m/s]."""
    current: object = None
    """Array parameters of the unsteady and gridded current models: a
    :class:`~apaa_jax.env.current.DoubleGyre`, :class:`~apaa_jax.env.current.MovingEddies` or
    :class:`~apaa_jax.env.current.GridCurrent` matching ``current_model``; ``None`` for the
    steady eddies (``vortex``, ``paper``), which read the scenario's ``eddies``."""
    forecast: object = None
    """The field every decision reads, when it is not the truth: a
    :class:`~apaa_jax.env.forecast.Forecast` (a model of its own plus a smooth random error);
    ``None`` (the default): a perfect forecast, decisions read the truth (docs/forecast.md)."""
    max_steps: int = struct.field(pytree_node=False, default=100)
    """Episode length limit; truncation after this many steps (docs/model.md)."""
    current_model: str = struct.field(pytree_node=False, default="vortex")
    """``"vortex"`` (the default steady eddies), ``"paper"`` (Eqs. 2-3 as printed),
    ``"double_gyre"``, ``"moving_eddies"`` or ``"grid"`` (``docs/currents.md``)."""
    moves_by: str = struct.field(pytree_node=False, default="truth")
    """What moves the AUVs and targets: ``"truth"`` (every scored episode) or ``"forecast"``
    (the model world a planner or rollout search imagines,
    :func:`~apaa_jax.env.forecast.forecast_world`)."""

    @property
    def num_auvs(self) -> int:
        return self.scenario.num_auvs

    @property
    def num_targets(self) -> int:
        return self.scenario.num_targets


@struct.dataclass
class EpisodeMetrics:
    """Running per-episode metrics (docs/model.md)."""

    tcr: jnp.ndarray
    """Team cumulative reward: sum of ``r_i`` over AUVs and steps."""
    task_reward: jnp.ndarray
    """Sum of ``r_c`` over AUVs and steps (124.5 at most on the paper scenario)."""
    energy_used: jnp.ndarray
    """Sum over AUVs of ``eg_i(0) - eg_i(t)`` [J]."""
    collisions: jnp.ndarray
    """Number of (step, unordered AUV pair) closer than ``tau``."""
    time: jnp.ndarray
    """Steps taken until done, times ``dt`` [s]."""
    salvaged: jnp.ndarray
    """Number of completed targets."""

    @classmethod
    def zeros(cls) -> EpisodeMetrics:
        f = jnp.zeros((), jnp.float32)
        i = jnp.zeros((), jnp.int32)
        return cls(tcr=f, task_reward=f, energy_used=f, collisions=i, time=f, salvaged=i)


@struct.dataclass
class EnvState:
    """Everything that changes during an episode."""

    t: jnp.ndarray
    """Steps taken so far (int32)."""
    auv_pos: jnp.ndarray
    """``(N_u, 2)`` positions ``up_i(t)``."""
    auv_vel: jnp.ndarray
    """``(N_u, 2)`` last commanded velocity (0 at reset; 0 when propulsion was refused)."""
    auv_energy: jnp.ndarray
    """``(N_u,)`` remaining energies ``eg_i(t)``."""
    target_pos: jnp.ndarray
    """``(N_m, 2)`` positions ``mp_j(t)``."""
    target_weight: jnp.ndarray
    """``(N_m,)`` weights ``w_j(t)``; frozen once completed."""
    completed: jnp.ndarray
    """``(N_m,)`` bool ``cpl_j``."""
    done: jnp.ndarray
    """bool: the episode has ended; further steps change nothing."""
    auv_return: jnp.ndarray
    """``(N_u,)`` each AUV's cumulative reward ``R^i`` (Eq. 19)."""
    metrics: EpisodeMetrics
    """Running episode metrics."""
    salvages: jnp.ndarray
    """``(N_u,)`` int32: targets each AUV has helped salvage so far (Eq. 10). Which targets,
    in which order, is the amendment's own record (:mod:`apaa_jax.amendment.sequences`),
    kept from ``info["salvagers"]``."""

    def open_targets(self) -> jnp.ndarray:
        """``(N_m,)`` bool: not completed and not dissolved."""
        return jnp.logical_and(~self.completed, self.target_weight > 0.0)
