"""Greedy evaluation of trained agents and allocators on batches of scenarios.

Held-out scenarios come from :func:`heldout_keys`, a key chain that training never uses:
training draws every scenario key through ``jax.random.split`` of its runner key, the
held-out set only through ``fold_in`` of its own root and a domain tag.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from apaa_jax.env.observation import observe_view
from apaa_jax.env.scenarios import random_params_like
from apaa_jax.play.rollout import rollout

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
        return greedy(agent_state, observe_view(state, params), params)

    return policy


def evaluate_batch(policy, params_batch, key=None):
    """Final :class:`~apaa_jax.env.params.EpisodeMetrics` of one episode of ``policy`` on each
    scenario of ``params_batch`` (leading axis ``B``), vmapped; jit the caller."""
    key = jax.random.PRNGKey(0) if key is None else key
    return jax.vmap(lambda p: rollout(key, p, policy)[1].metrics)(params_batch)


evaluate_jit = jax.jit(evaluate_batch, static_argnums=0)
""":func:`evaluate_batch` compiled with the policy static (hashable: the allocators of
:data:`apaa_jax.named_policies.POLICIES` are module functions), so every evaluation of one policy
on one batch shape in the process shares a program."""


def max_task_reward(params):
    """Upper bound of the task reward: every AUV receives each target's ``e0`` (Eq. 17 with
    ``emerg <= e0``), so ``N_u * sum(e0)`` (124.47 on the paper scenario). Batched params
    give one value per scenario."""
    return params.scenario.auv_pos.shape[-2] * jnp.sum(params.scenario.target_emergency, axis=-1)


EVALUATE_FIELDS = ("salvage_rate", "task_fraction", "energy", "collisions", "time")
"""The per-policy fields of ``evaluate``'s JSON (means over scenarios)."""


def per_scenario(metrics, params_batch) -> dict:
    """Per-scenario metrics of :func:`evaluate_batch` as NumPy arrays, with the normalised
    ones: ``salvage_rate`` = salvaged / N_m and ``task_fraction`` = task reward /
    :func:`max_task_reward`."""
    import numpy as np

    m = jax.device_get(metrics)
    n_m = params_batch.scenario.target_pos.shape[-2]
    return {
        "salvage_rate": np.asarray(m.salvaged, float) / n_m,
        "task_fraction": np.asarray(m.task_reward, float) / np.asarray(max_task_reward(params_batch)),
        "task_reward": np.asarray(m.task_reward, float),
        "tcr": np.asarray(m.tcr, float),
        "energy_used": np.asarray(m.energy_used, float),
        "collisions": np.asarray(m.collisions, float),
        "time": np.asarray(m.time, float),
    }


def evaluation_scenarios(template, count: int, seed: int):
    """The ``count`` random scenarios of ``template``'s size that ``evaluate --scenario-seed
    seed`` plays: scenario ``i`` is drawn from ``fold_in(PRNGKey(seed), i)``."""
    root = jax.random.PRNGKey(seed)
    keys = jax.vmap(lambda i: jax.random.fold_in(root, i))(jnp.arange(count))
    return scenario_batch(template, keys)


def evaluate_policy(policy, params_batch, chunk: int = 250, progress=None) -> dict:
    """:func:`per_scenario` metrics of ``policy`` on every scenario of ``params_batch``,
    ``chunk`` scenarios per compiled call (each scenario is independent, so chunking changes
    no number); ``progress(done, total)`` is called after each chunk."""
    import numpy as np

    total = params_batch.scenario.auv_pos.shape[0]
    parts = []
    for start in range(0, total, chunk):
        part = jax.tree.map(lambda x, s=start: x[s:s + chunk], params_batch)
        parts.append(per_scenario(evaluate_jit(policy, part), part))
        if progress is not None:
            progress(min(start + chunk, total), total)
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def summarize_evaluation(per: dict, params_batch) -> tuple[dict, dict]:
    """``evaluate``'s per-policy means (:data:`EVALUATE_FIELDS` and ``n``) and their 95 %
    intervals ``{field: [lo, hi]}``, each inside what is possible
    (:func:`~apaa_jax.analysis.intervals.summarize`: Student-t from 5 scenarios, the min-max
    range below)."""
    import numpy as np

    from apaa_jax.analysis.intervals import summarize

    horizon = float(np.max(params_batch.max_steps * np.asarray(params_batch.dt)))
    bounds = {"salvage_rate": ("salvage_rate", 0.0, 1.0), "task_fraction": ("task_fraction", 0.0, 1.0),
              "energy": ("energy_used", 0.0, float("inf")),
              "collisions": ("collisions", 0.0, float("inf")), "time": ("time", 0.0, horizon)}
    means, cis = {}, {}
    for field, (key, lo, hi) in bounds.items():
        stat = summarize(per[key], lo, hi)
        means[field], cis[field] = stat["mean"], [stat["lo"], stat["hi"]]
    means["n"] = int(per["salvage_rate"].size)
    return means, cis
