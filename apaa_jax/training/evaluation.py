"""Greedy evaluation of trained agents and allocators on batches of scenarios.

Held-out scenarios come from :func:`heldout_keys`, a key chain that training never uses:
training draws every scenario key through ``jax.random.split`` of its runner key, the
held-out set only through ``fold_in`` of its own root and a domain tag.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from apaa_jax.env.observation import observe
from apaa_jax.env.scenarios import random_params_like
from apaa_jax.training.rollout import rollout

HELDOUT_SEED = 0x7E57
"""Root of the held-out evaluation scenarios (never a training key)."""
HELDOUT_DOMAIN = 0x5CE7A
"""Domain tag folded into the root, so the chain differs from any ``PRNGKey(seed)`` chain."""


def heldout_keys(count: int, seed: int = HELDOUT_SEED):
    """``(count, 2)`` keys of the held-out scenarios: ``fold_in(fold_in(PRNGKey(seed),
    HELDOUT_DOMAIN), i)``."""
    root = jax.random.fold_in(jax.random.PRNGKey(seed), HELDOUT_DOMAIN)
    return jax.vmap(lambda i: jax.random.fold_in(root, i))(jnp.arange(count))


def scenario_batch(template, keys):
    """Random scenarios of ``template``'s size, one per key, stacked (leading axis)."""
    return jax.vmap(lambda k: random_params_like(template, k))(keys)


def agent_policy(agent, agent_state, greedy=None):
    """The greedy (``eps = 0``) policy of a trained agent as ``policy(key, state, params)``."""
    greedy = greedy or agent.greedy

    def policy(key, state, params):
        del key
        return greedy(agent_state, observe(state, params), state)

    return policy


def evaluate_batch(policy, params_batch, key=None):
    """Final :class:`~apaa_jax.env.params.EpisodeMetrics` of one episode of ``policy`` on each
    scenario of ``params_batch`` (leading axis ``B``), vmapped; jit the caller."""
    key = jax.random.PRNGKey(0) if key is None else key
    return jax.vmap(lambda p: rollout(key, p, policy)[1].metrics)(params_batch)


def max_task_reward(params):
    """Upper bound of the task reward: every AUV receives each target's ``e0`` (Eq. 17 with
    ``emerg <= e0``), so ``N_u * sum(e0)`` (124.47 on the paper scenario). Batched params
    give one value per scenario."""
    return params.scenario.auv_pos.shape[-2] * jnp.sum(params.scenario.target_emergency, axis=-1)
