"""NumPy baselines of one environment step (docs/model.md) for the benchmark comparison.

Two forms of the same step on the paper scenario (vortex current, energy refusal, clipping,
drift and decay with the ``1e-6`` threshold, salvage, the four rewards):

* :func:`step_single` works on one environment with plain Python loops over AUVs, targets and
  eddies, the way the paper's MATLAB code would;
* :func:`step_batch` is vectorized over a leading batch axis ``E``.

Both reproduce :func:`apaa_jax.env.step` (the float32 weight schedule rule and the
"nothing moved" reading of ``r_m`` included) and a finished episode stays unchanged with zero
rewards. The task-sequence bookkeeping and the episode metrics are not reproduced (they are
bookkeeping, not dynamics); ``tests/test_benchmarks.py`` checks agreement with the JAX env.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_S = math.sqrt(0.5)
_DIRS = [(0.0, 1.0), (_S, _S), (1.0, 0.0), (_S, -_S), (0.0, -1.0), (-_S, -_S), (-1.0, 0.0), (-_S, _S)]


@dataclass(frozen=True)
class NumpyParams:
    """The scenario and constants of an :class:`apaa_jax.env.EnvParams` as NumPy arrays."""

    auv_pos: np.ndarray
    auv_speed: np.ndarray
    auv_power: np.ndarray
    auv_energy: np.ndarray
    target_pos: np.ndarray
    target_weight: np.ndarray
    target_emergency: np.ndarray
    eddy_center: np.ndarray
    eddy_strength: np.ndarray
    region: float
    dt: float
    salvage_radius: float
    collision_radius: float
    drag: float
    decay: float
    core_radius: float
    slow_fraction: float
    energy_reward_coef: float
    move_penalty: float
    collision_penalty: float
    dissolve_threshold: float
    max_steps: int
    action_velocity_unit: np.ndarray  # (17, 2): direction times speed fraction

    @property
    def num_auvs(self) -> int:
        return self.auv_pos.shape[0]

    @property
    def num_targets(self) -> int:
        return self.target_pos.shape[0]


def from_env_params(params, dtype=np.float32) -> NumpyParams:
    """Convert JAX ``EnvParams`` (vortex current model only) to :class:`NumpyParams`."""
    if params.current_model != "vortex":
        raise ValueError("the NumPy baseline implements the vortex current model only")
    sc = params.scenario

    def arr(x):
        return np.asarray(x, dtype=dtype)

    frac = [0.0] + [1.0] * 8 + [float(params.slow_fraction)] * 8
    dirs = [(0.0, 0.0)] + _DIRS + _DIRS
    unit = np.array([[d[0] * f, d[1] * f] for d, f in zip(dirs, frac)], dtype=dtype)
    return NumpyParams(
        auv_pos=arr(sc.auv_pos), auv_speed=arr(sc.auv_speed), auv_power=arr(sc.auv_power),
        auv_energy=arr(sc.auv_energy), target_pos=arr(sc.target_pos),
        target_weight=arr(sc.target_weight), target_emergency=arr(sc.target_emergency),
        eddy_center=arr(sc.eddy_center), eddy_strength=arr(sc.eddy_strength),
        region=float(params.region), dt=float(params.dt),
        salvage_radius=float(params.salvage_radius),
        collision_radius=float(params.collision_radius), drag=float(params.drag),
        decay=float(params.decay), core_radius=float(params.core_radius),
        slow_fraction=float(params.slow_fraction),
        energy_reward_coef=float(params.energy_reward_coef),
        move_penalty=float(params.move_penalty),
        collision_penalty=float(params.collision_penalty),
        dissolve_threshold=float(params.dissolve_threshold), max_steps=int(params.max_steps),
        action_velocity_unit=unit,
    )


# ----------------------------------------------------------------------------- single env


def reset_single(p: NumpyParams) -> dict:
    """Initial state of one environment: a dict of NumPy arrays (copies of the scenario)."""
    return {
        "t": 0,
        "auv_pos": p.auv_pos.copy(),
        "auv_vel": np.zeros_like(p.auv_pos),
        "auv_energy": p.auv_energy.copy(),
        "target_pos": p.target_pos.copy(),
        "target_weight": p.target_weight.copy(),
        "completed": np.zeros(p.num_targets, bool),
        "done": False,
    }


def _current_point(x: float, y: float, p: NumpyParams) -> tuple[float, float]:
    """Vortex current (sum of Lamb-Oseen eddies, docs/model.md) at one point."""
    cx = cy = 0.0
    d2 = p.core_radius * p.core_radius
    for e in range(p.eddy_center.shape[0]):
        dx = x - p.eddy_center[e, 0]
        dy = y - p.eddy_center[e, 1]
        r2 = dx * dx + dy * dy
        if r2 > 0.0:
            s = p.eddy_strength[e] * -math.expm1(-r2 / d2) / r2
            cx += s * dy
            cy -= s * dx
    return cx, cy


def _clip(v: float, hi: float) -> float:
    return 0.0 if v < 0.0 else (hi if v > hi else v)


def step_single(state: dict, actions, p: NumpyParams):
    """One joint step of one environment, with Python loops (docs/model.md).

    Returns ``(new_state, rewards (N_u,), done)``; ``state`` is not modified.
    """
    n_u, n_m = p.num_auvs, p.num_targets
    if state["done"]:
        return state, np.zeros(n_u), True
    dt, big_l = p.dt, p.region
    up, mp, w = state["auv_pos"], state["target_pos"], state["target_weight"]
    completed = state["completed"]
    was_open = [(not completed[j]) and w[j] > 0.0 for j in range(n_m)]
    any_open = any(was_open)

    new_up = np.empty_like(up)
    vel = np.empty_like(up)
    energy = state["auv_energy"].copy()
    r_e = [0.0] * n_u
    for i in range(n_u):
        # 1. Commanded velocity, energy and refusal (Eq. 5).
        a = int(actions[i])
        vx = p.action_velocity_unit[a, 0] * p.auv_speed[i]
        vy = p.action_velocity_unit[a, 1] * p.auv_speed[i]
        speed = math.sqrt(vx * vx + vy * vy)
        cost = p.drag * speed**3 * dt
        if cost > energy[i]:
            vx = vy = speed = cost = 0.0
        energy[i] -= cost
        vel[i, 0], vel[i, 1] = vx, vy
        r_e[i] = -p.energy_reward_coef * (speed / p.auv_speed[i]) ** 3
        # 2. Move (Eq. 6).
        cx, cy = _current_point(up[i, 0], up[i, 1], p)
        new_up[i, 0] = _clip(up[i, 0] + dt * (vx + cx), big_l)
        new_up[i, 1] = _clip(up[i, 1] + dt * (vy + cy), big_l)

    # 3. Open targets drift and decay (Eqs. 7, 11).
    new_mp = mp.copy()
    new_w = w.copy()
    schedule_gone = 1.0 - p.decay * dt * (state["t"] + 1) < p.dissolve_threshold
    for j in range(n_m):
        if not was_open[j]:
            continue
        cx, cy = _current_point(mp[j, 0], mp[j, 1], p)
        new_mp[j, 0] = _clip(mp[j, 0] + dt * cx, big_l)
        new_mp[j, 1] = _clip(mp[j, 1] + dt * cy, big_l)
        wj = max(0.0, w[j] - p.decay * p.target_weight[j] * dt)
        if wj < p.dissolve_threshold * p.target_weight[j] or schedule_gone:
            wj = 0.0
        new_w[j] = wj

    # 4. Salvage (Eq. 10).
    dist_after = [[math.hypot(new_up[i, 0] - new_mp[j, 0], new_up[i, 1] - new_mp[j, 1])
                   for j in range(n_m)] for i in range(n_u)]
    new_completed = completed.copy()
    r_c = 0.0
    for j in range(n_m):
        if not (was_open[j] and new_w[j] > 0.0):
            continue
        total = 0.0
        for i in range(n_u):
            if dist_after[i][j] < p.salvage_radius:
                total += p.auv_power[i]
        if total >= new_w[j]:
            new_completed[j] = True
            r_c += p.target_emergency[j] * new_w[j] / p.target_weight[j]

    # 5. Rewards (Eqs. 14-18).
    rew = np.empty(n_u)
    for i in range(n_u):
        r_m = 0.0
        if any_open:
            before = after = math.inf
            still = new_up[i, 0] == up[i, 0] and new_up[i, 1] == up[i, 1]
            for j in range(n_m):
                if was_open[j]:
                    db = math.hypot(up[i, 0] - mp[j, 0], up[i, 1] - mp[j, 1])
                    before = min(before, db)
                    after = min(after, dist_after[i][j])
                    if new_mp[j, 0] != mp[j, 0] or new_mp[j, 1] != mp[j, 1]:
                        still = False
            if still or not after < before:
                r_m = -p.move_penalty
        r_o = 0.0
        for k in range(n_u):
            if k != i and math.hypot(new_up[i, 0] - new_up[k, 0],
                                     new_up[i, 1] - new_up[k, 1]) < p.collision_radius:
                r_o = -p.collision_penalty
                break
        rew[i] = r_e[i] + r_m + r_o + r_c

    # 6. Termination and truncation.
    t = state["t"] + 1
    now_open = any((not new_completed[j]) and new_w[j] > 0.0 for j in range(n_m))
    done = (not now_open) or t >= p.max_steps
    new_state = {
        "t": t, "auv_pos": new_up, "auv_vel": vel, "auv_energy": energy,
        "target_pos": new_mp, "target_weight": new_w, "completed": new_completed, "done": done,
    }
    return new_state, rew, done


# ----------------------------------------------------------------------------- batched


def reset_batch(p: NumpyParams, num_envs: int) -> dict:
    """Initial states of ``num_envs`` environments, each array with a leading axis ``E``."""
    one = reset_single(p)
    out = {}
    for k, v in one.items():
        a = np.asarray(v)
        out[k] = np.ascontiguousarray(np.broadcast_to(a, (num_envs,) + a.shape))
    return out


def _current_batch(points: np.ndarray, p: NumpyParams) -> np.ndarray:
    """``(E, P, 2)`` -> ``(E, P, 2)`` vortex current."""
    d = points[..., None, :] - p.eddy_center  # (E, P, m, 2)
    r2 = np.einsum("...k,...k->...", d, d)
    positive = r2 > 0.0
    safe = np.where(positive, r2, 1.0)
    s = np.where(positive, p.eddy_strength * -np.expm1(-safe / p.core_radius**2) / safe, 0.0)
    cx = np.einsum("...m,...m->...", s, d[..., 1])
    cy = -np.einsum("...m,...m->...", s, d[..., 0])
    return np.stack([cx, cy], axis=-1)


def _pdist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = a[..., :, None, :] - b[..., None, :, :]
    return np.sqrt(np.einsum("...k,...k->...", d, d))


def step_batch(states: dict, actions, p: NumpyParams):
    """One joint step of ``E`` environments at once; ``actions`` has shape ``(E, N_u)``.

    Returns ``(new_states, rewards (E, N_u), done (E,))``; ``states`` is not modified.
    """
    n_u = p.num_auvs
    dt = p.dt
    actions = np.asarray(actions)
    up, mp, w = states["auv_pos"], states["target_pos"], states["target_weight"]
    completed, t = states["completed"], states["t"]
    was_open = ~completed & (w > 0.0)  # (E, N_m)

    cur = _current_batch(np.concatenate([up, mp], axis=1), p)
    cur_auv, cur_tgt = cur[:, :n_u], cur[:, n_u:]

    # 1. Velocity and energy (Eq. 5).
    vel = p.action_velocity_unit[actions] * p.auv_speed[:, None]
    speed = np.sqrt(np.einsum("...k,...k->...", vel, vel))
    cost = p.drag * speed**3 * dt
    refused = cost > states["auv_energy"]
    vel = np.where(refused[..., None], 0.0, vel)
    speed = np.where(refused, 0.0, speed)
    cost = np.where(refused, 0.0, cost)
    energy = states["auv_energy"] - cost
    # 2. Move (Eq. 6).
    new_up = np.clip(up + dt * (vel + cur_auv), 0.0, p.region)
    # 3. Drift and decay (Eqs. 7, 11).
    moved = np.clip(mp + dt * cur_tgt, 0.0, p.region)
    nw = np.maximum(0.0, w - p.decay * p.target_weight * dt)
    gone = (nw < p.dissolve_threshold * p.target_weight) | (
        (1.0 - p.decay * dt * (t + 1) < p.dissolve_threshold)[:, None]
    )
    nw = np.where(gone, 0.0, nw)
    new_mp = np.where(was_open[..., None], moved, mp)
    new_w = np.where(was_open, nw, w)
    # 4. Salvage (Eq. 10).
    dist_after = _pdist(new_up, new_mp)  # (E, N_u, N_m)
    total = np.einsum("eum,u->em", (dist_after < p.salvage_radius).astype(up.dtype), p.auv_power)
    completed_now = was_open & (new_w > 0.0) & (total >= new_w)
    new_completed = completed | completed_now
    # 5. Rewards.
    r_e = -p.energy_reward_coef * (speed / p.auv_speed) ** 3
    dist_before = _pdist(up, mp)
    mask = was_open[:, None, :]
    before = np.min(np.where(mask, dist_before, np.inf), axis=-1)
    after = np.min(np.where(mask, dist_after, np.inf), axis=-1)
    any_open = np.any(was_open, axis=-1)[:, None]
    tgt_still = np.all(np.all(new_mp == mp, axis=-1) | ~was_open, axis=-1)[:, None]
    still = np.all(new_up == up, axis=-1) & tgt_still
    r_m = np.where(any_open & (~(after < before) | still), -p.move_penalty, 0.0)
    auv_d = _pdist(new_up, new_up)
    close = (auv_d < p.collision_radius) & ~np.eye(n_u, dtype=bool)
    r_o = np.where(np.any(close, axis=-1), -p.collision_penalty, 0.0)
    emerg = p.target_emergency * new_w / p.target_weight
    r_c = np.sum(np.where(completed_now, emerg, 0.0), axis=-1)[:, None]
    rew = r_e + r_m + r_o + r_c
    # 6. Done; finished episodes stay as they were.
    t1 = t + 1
    done = ~np.any(~new_completed & (new_w > 0.0), axis=-1) | (t1 >= p.max_steps)
    valid = ~states["done"]
    new = {"t": t1, "auv_pos": new_up, "auv_vel": vel, "auv_energy": energy,
           "target_pos": new_mp, "target_weight": new_w, "completed": new_completed,
           "done": done}
    out = {}
    for k, v in new.items():
        vm = valid.reshape(valid.shape + (1,) * (v.ndim - 1))
        out[k] = np.where(vm, v, states[k])
    rew = np.where(valid[:, None], rew, 0.0)
    return out, rew, out["done"]
