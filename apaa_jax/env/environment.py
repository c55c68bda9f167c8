"""The gymnax-style facade: ``reset(key, params)`` and ``step(key, state, actions, params)``.

One step follows the order of operations in docs/model.md. A step taken on a finished
episode returns the state unchanged with zero rewards, so episodes of a batch can run side
by side to ``max_steps`` with done masks (docs/training.md) and no per-step reset.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from apaa_jax.env import dynamics, rewards
from apaa_jax.env.current import episode_time
from apaa_jax.env.forecast import world_at
from apaa_jax.env.observation import observe
from apaa_jax.env.params import EnvParams, EnvState, EpisodeMetrics


def reset(key, params: EnvParams):
    """Initial observation and state of the scenario in ``params``.

    ``key`` is unused (the scenario fixes the initial state) but kept for the gymnax API so a
    random-scenario wrapper can draw from it.
    """
    del key
    sc = params.scenario
    n_u, n_m = sc.num_auvs, sc.num_targets
    state = EnvState(
        t=jnp.zeros((), jnp.int32),
        auv_pos=jnp.asarray(sc.auv_pos, jnp.float32),
        auv_vel=jnp.zeros((n_u, 2), jnp.float32),
        auv_energy=jnp.asarray(sc.auv_energy, jnp.float32),
        target_pos=jnp.asarray(sc.target_pos, jnp.float32),
        target_weight=jnp.asarray(sc.target_weight, jnp.float32),
        completed=jnp.zeros((n_m,), bool),
        done=jnp.zeros((), bool),
        auv_return=jnp.zeros((n_u,), jnp.float32),
        metrics=EpisodeMetrics.zeros(),
        salvages=jnp.zeros((n_u,), jnp.int32),
    )
    return observe(state, params), state


def step(key, state: EnvState, actions, params: EnvParams):
    """One joint step ``t -> t+1`` (docs/model.md).

    Args:
      key: unused (the dynamics are deterministic), kept for the gymnax API.
      state: the current state.
      actions: ``(N_u,)`` int actions in ``0..16`` (not checked here: see
        :func:`apaa_jax.env.actions.check_actions`).
      params: scenario and constants.

    Returns:
      ``(obs, state, rewards, done, info)`` with ``rewards`` of shape ``(N_u,)`` and ``info``
      holding ``terminated``, ``truncated``, ``valid`` (the step happened before done), the
      reward terms ``r_e``, ``r_m``, ``r_o``, ``r_c``, ``collisions``, ``completed_now``
      (``(N_m,)`` the targets salvaged this step) and ``salvagers`` (``(N_u, N_m)``: AUV
      ``i`` helped salvage target ``j`` this step, Eq. 10). The amendment keeps its task
      sequences from ``salvagers`` and the rewards (:mod:`apaa_jax.amendment.sequences`).
    """
    del key
    sc = params.scenario
    n_u = sc.num_auvs
    actions = jnp.asarray(actions, jnp.int32)
    was_open = state.open_targets()

    # One field evaluation for AUVs and targets together.
    points = jnp.concatenate([state.auv_pos, state.target_pos], axis=0)
    cur = world_at(points, params, episode_time(state, params))
    cur_auv, cur_tgt = cur[:n_u], cur[n_u:]

    # 1. Commanded velocity, energy and refusal (Eq. 5).
    vel = dynamics.commanded_velocity(actions, sc.auv_speed, params.slow_fraction)
    vel, cost, energy = dynamics.apply_energy(vel, state.auv_energy, params.drag, params.dt)
    # 2. AUVs move (Eq. 6).
    auv_pos = dynamics.move_auvs(state.auv_pos, vel, cur_auv, params.region, params.dt)
    # 3. Open targets drift and decay (Eqs. 7, 11).
    tgt_pos, weight = dynamics.drift_and_decay(
        state.target_pos,
        state.target_weight,
        sc.target_weight,
        was_open,
        cur_tgt,
        params.region,
        params.dt,
        params.decay,
        params.dissolve_threshold,
        steps_done=(state.t + 1).astype(jnp.float32),
    )
    # 4. Salvage (Eq. 10).
    dist_after = dynamics.pairwise_distance(auv_pos, tgt_pos)
    candidates = was_open & (weight > 0.0)
    completed_now, salvagers = dynamics.salvage(
        dist_after, sc.auv_power, weight, candidates, params.salvage_radius
    )
    completed = state.completed | completed_now
    # 5. Rewards (Eqs. 14-18).
    dist_before = dynamics.pairwise_distance(state.auv_pos, state.target_pos)
    r_e = rewards.energy_reward(vel, sc.auv_speed, params.energy_reward_coef)
    r_m = rewards.move_reward(dist_before, dist_after, was_open, params.move_penalty)
    # Nothing moved (the AUV and every open target): not strictly closer. The same distance
    # compiled into two kernels can round differently (a contracted multiply-add), which
    # otherwise gave a motionless AUV r_m = 0 at random.
    still = jnp.all(auv_pos == state.auv_pos, axis=-1) & jnp.all(
        jnp.all(tgt_pos == state.target_pos, axis=-1) | ~was_open
    )
    r_m = jnp.where(still & jnp.any(was_open), -params.move_penalty, r_m)
    auv_dist = dynamics.pairwise_distance(auv_pos, auv_pos)
    r_o, pairs = rewards.collision_reward(auv_dist, params.collision_radius, params.collision_penalty)
    emerg = rewards.emergency(weight, sc.target_weight, sc.target_emergency)
    r_c = rewards.completion_reward(emerg, completed_now)
    rew = (r_e + r_m + r_o + r_c).astype(jnp.float32)
    # 6. Termination and truncation.
    t = state.t + 1
    now_open = ~completed & (weight > 0.0)
    terminated = ~jnp.any(now_open)
    truncated = (t >= params.max_steps) & ~terminated
    done = terminated | truncated

    m = state.metrics
    metrics = EpisodeMetrics(
        tcr=m.tcr + jnp.sum(rew),
        task_reward=m.task_reward + n_u * r_c,
        energy_used=m.energy_used + jnp.sum(cost),
        collisions=m.collisions + pairs,
        time=m.time + params.dt,
        salvaged=m.salvaged + jnp.sum(completed_now.astype(jnp.int32)),
    )
    new_state = EnvState(
        t=t,
        auv_pos=auv_pos,
        auv_vel=vel,
        auv_energy=energy,
        target_pos=tgt_pos,
        target_weight=weight,
        completed=completed,
        done=done,
        auv_return=state.auv_return + rew,
        metrics=metrics,
        salvages=state.salvages + jnp.sum(salvagers.astype(jnp.int32), axis=1),
    )
    # A finished episode stays as it was (episode-synchronous batches, docs/training.md).
    valid = ~state.done
    new_state = jax.tree.map(lambda new, old: jnp.where(valid, new, old), new_state, state)
    zero = jnp.zeros_like(rew)
    info = {
        "terminated": terminated & valid,
        "truncated": truncated & valid,
        "valid": valid,
        "r_e": jnp.where(valid, r_e, zero),
        "r_m": jnp.where(valid, r_m, zero),
        "r_o": jnp.where(valid, r_o, zero),
        "r_c": jnp.where(valid, r_c, 0.0),
        "collisions": jnp.where(valid, pairs, 0),
        "completed_now": completed_now & valid,
        "salvagers": salvagers & valid,
    }
    obs = observe(new_state, params)
    return obs, new_state, jnp.where(valid, rew, zero), new_state.done, info
