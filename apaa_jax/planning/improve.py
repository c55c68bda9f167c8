"""Policy improvement by rollouts: a target-level policy that is never worse than its base.

At a decision the fleet's macro choice (:mod:`apaa_jax.policies.macro`) is improved one AUV
at a time (the multi-agent rollout of Bertsekas): AUV ``i`` tries each of its candidate
targets while the AUVs before it keep their improved choices and those after it the base's;
each trial plays one step and then the *base policy* to the end of the episode, all trials
of the AUV vmapped, and the AUV keeps the choice with the best final task reward (ties to the
base's choice, which is always its first candidate). Factoring the joint choice this way
costs ``N_u * K`` rollouts per decision instead of ``(N_m + 1)^N_u``.

Trials play in the world the decision-maker knows: the forecast moves the sea inside them
(:func:`apaa_jax.env.forecast.forecast_world`; with a perfect forecast, the truth). The model
is deterministic, so a trial's value is exact in that world; the first candidate of the first
AUV reproduces the base's own episode, and every later AUV can only keep or raise the value,
so the improved choice is worth at least the base's from every state (the rollout algorithm's
cost-improvement property). :func:`improved_policy` plays that choice at every step.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from apaa_jax.env.environment import step
from apaa_jax.env.forecast import forecast_world
from apaa_jax.policies.macro import macro_to_motion


def play_out(state, params, policy):
    """Final state of playing ``policy(key, state, params)`` from ``state`` until the episode
    ends (a ``lax.while_loop``; the model ignores the key, so a fixed one is passed)."""
    key = jax.random.PRNGKey(0)

    def body(s):
        _, nxt, _, _, _ = step(None, s, policy(key, s, params), params)
        return nxt

    return jax.lax.while_loop(lambda s: ~s.done, body, state)


def trial_value(state, params, macro, base_policy):
    """Final task reward of one step of the joint ``macro`` choice, then ``base_policy`` to
    the end (the episode's, so a trial from a finished state is worth what was earned)."""
    _, nxt, _, _, _ = step(None, state, macro_to_motion(state, params, macro), params)
    return play_out(nxt, params, base_policy).metrics.task_reward


def improve_choice(state, params, candidates, base_policy, imagine: bool = True):
    """The improved joint macro choice ``(N_u,)`` at ``state``.

    Args:
      candidates: ``(N_u, K)`` macro choices tried per AUV; column 0 is the base policy's
        own choice here (what ``base_policy`` plays as motion), the start of the search and
        what the guarantee rests on.
      base_policy: ``policy(key, state, params) -> (N_u,)`` motion actions, the base played
        after each trial's first step.
      imagine: the trials play in the forecast (what a deployed search knows); False: in the
        truth, for a teacher in training that the simulator lets see it (static).
    """
    if imagine:
        params = forecast_world(params)
    candidates = jnp.asarray(candidates, jnp.int32)
    n_u, k = candidates.shape

    def improve_one(i, joint):
        # AUV i's K trials, vmapped; a loop over the AUVs (not unrolled), so the rollouts are
        # traced and compiled once whatever the fleet size.
        trials = jnp.broadcast_to(joint, (k, n_u))
        trials = trials.at[:, i].set(candidates[i])
        values = jax.vmap(lambda m: trial_value(state, params, m, base_policy))(trials)
        # argmax keeps the first of equal values: the current choice, candidate 0.
        return trials[jnp.argmax(values)]

    return jax.lax.fori_loop(0, n_u, improve_one, candidates[:, 0])


def improved_policy(candidates_fn, base_policy):
    """``policy(key, state, params)`` that plays :func:`improve_choice` at every step.

    ``candidates_fn(state, params) -> (N_u, K)`` gives the candidates (column 0 the base's
    own choice); ``base_policy`` is the base as a motion policy, played inside every trial."""

    def policy(key, state, params):
        del key
        macro = improve_choice(state, params, candidates_fn(state, params), base_policy)
        return macro_to_motion(state, params, macro)

    return policy


def top_candidates(logits, k: int):
    """``(N_u, k)`` the ``k`` highest-scoring macro choices per AUV, the argmax first (ties to
    the lower index, as ``argmax``)."""
    k = min(int(k), logits.shape[-1])
    _, idx = jax.lax.top_k(logits, k)
    return idx.astype(jnp.int32)
