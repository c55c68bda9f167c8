"""Whole episodes as one ``lax.scan``: policy rollouts and action replays."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from apaa_jax.env.environment import reset, step


@struct.dataclass
class Trajectory:
    """Per-step outputs of a scan, each with a leading time axis of length ``T``."""

    state: object
    """:class:`~apaa_jax.env.params.EnvState` after each step."""
    actions: jnp.ndarray
    """``(T, N_u)`` joint actions taken."""
    reward: jnp.ndarray
    """``(T, N_u)`` rewards (0 after done)."""
    done: jnp.ndarray
    """``(T,)`` done flag after each step."""
    valid: jnp.ndarray
    """``(T,)`` the step happened before the episode ended."""


def rollout(key, params, policy, num_steps: int | None = None):
    """Run ``policy(key, state, params)`` from reset for ``num_steps`` (default ``max_steps``).

    Returns ``(initial_state, final_state, trajectory)``; steps after done are no-ops.
    """
    num_steps = params.max_steps if num_steps is None else num_steps
    key, reset_key = jax.random.split(key)
    _, state0 = reset(reset_key, params)

    def body(state, k):
        k_act, k_step = jax.random.split(k)
        actions = policy(k_act, state, params)
        # Keep XLA from fusing the policy's arithmetic (e.g. its own current evaluation) into
        # the step's, so the step rounds as it does in `replay` of the recorded actions. The two
        # are still two programs, which need not agree to the last bit on every CPU (the tests
        # compare them within float32 rounding, docs/testing.md).
        state_b, actions = jax.lax.optimization_barrier((state, actions))
        _, nxt, rew, done, info = step(k_step, state_b, actions, params)
        return nxt, Trajectory(nxt, actions, rew, done, info["valid"])

    final, traj = jax.lax.scan(body, state0, jax.random.split(key, num_steps))
    return state0, final, traj


def replay(params, actions):
    """Step a fixed ``(T, N_u)`` action sequence from reset; returns like :func:`rollout`.

    All ``T`` steps are scanned; steps after done are no-ops (``valid`` is False there), so a
    caller keeps ``traj.valid.sum()`` steps.
    """
    _, state0 = reset(jax.random.PRNGKey(0), params)

    def body(state, a):
        _, nxt, rew, done, info = step(None, state, a, params)
        return nxt, Trajectory(nxt, a, rew, done, info["valid"])

    final, traj = jax.lax.scan(body, state0, jnp.asarray(actions, jnp.int32))
    return state0, final, traj


play = jax.jit(rollout, static_argnums=(2, 3))
""":func:`rollout` compiled, the policy (hashable: the allocators of
:data:`apaa_jax.named_policies.POLICIES` are module functions) and ``num_steps`` static: one program
per policy and scenario shape in the process, traced once however many reports play it. The
scenario is an argument, not a constant, so XLA folds nothing of it into the program (a
constant-folded step could round differently from :func:`replay`'s by an ulp)."""
