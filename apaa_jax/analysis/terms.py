"""Where a team cumulative reward comes from: the totals of its four reward terms.

The TCR of an episode is the sum over AUVs and steps of ``r_i = r_e + r_m + r_o + r_c``
(Eq. 18). Splitting it back into the terms says what a gap between two policies is made of:
targets not salvaged or salvaged late (completion ``r_c``, Eq. 17, which is the task
reward), speed (energy ``r_e``, Eq. 14), steps that did not get closer to a target (move
``r_m``, Eq. 15) or collisions (``r_o``, Eq. 16).
"""

from __future__ import annotations

import numpy as np

TERMS = ("r_c", "r_e", "r_m", "r_o")
"""The reward terms, in the order reports show them."""

TERM_LABELS = {
    "r_c": "completion r_c (Eq. 17)",
    "r_e": "energy r_e (Eq. 14)",
    "r_m": "move r_m (Eq. 15)",
    "r_o": "collision r_o (Eq. 16)",
}


def reward_terms(params, actions) -> dict:
    """Team totals of each reward term of the episode that the ``(T, N_u)`` action sequence
    ``actions`` plays from reset (:func:`~apaa_jax.play.rollout.replay`: steps after the
    episode ended add nothing). ``{term: scalar}``; their sum is the episode's TCR. Pure, so
    it jits and vmaps over action sequences."""
    import jax
    import jax.numpy as jnp

    from apaa_jax.env.environment import reset, step

    _, state0 = reset(jax.random.PRNGKey(0), params)
    n_u = state0.auv_pos.shape[0]

    def body(state, a):
        _, nxt, _, _, info = step(None, state, a, params)
        # r_c is one value that every AUV receives (Eq. 17): broadcast before the team sum.
        return nxt, jnp.stack([jnp.sum(jnp.broadcast_to(info[t], (n_u,))) for t in TERMS])

    _, per_step = jax.lax.scan(body, state0, jnp.asarray(actions, jnp.int32))
    totals = jnp.sum(per_step, axis=0)
    return {t: totals[i] for i, t in enumerate(TERMS)}


def as_floats(terms: dict) -> dict:
    """``{term: float or list of floats}`` of :func:`reward_terms` output (one episode, or a
    leading axis of seeds), for JSON."""
    out = {}
    for t in TERMS:
        a = np.asarray(terms[t], float)
        out[t] = float(a) if a.ndim == 0 else [float(x) for x in a]
    return out


def gap_by_term(terms: dict, reference: dict) -> dict:
    """``reference - terms`` per term, and their ``total`` (the TCR gap): how much of the
    reference's lead each term holds. Per-seed lists give per-seed gaps."""
    out = {t: np.asarray(reference[t], float) - np.asarray(terms[t], float) for t in TERMS}
    out["total"] = sum(out[t] for t in TERMS)
    return out
