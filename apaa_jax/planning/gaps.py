"""The optimality-gap yardstick: the best plans beam search finds, and the shares of them a
method reaches (:mod:`apaa_jax.analysis.ratios`)."""

from __future__ import annotations

import time

import numpy as np

from apaa_jax.analysis.ratios import share


def best_plan(params, width: int, objective: str, progress: bool = False) -> dict:
    """Search, then replay the plan: the replayed trajectory's metrics are the ones reported,
    so what the files say is what ``replay`` gives. ``progress`` shows the elapsed time of
    the search (one compiled call) on stderr.

    Returns ``{"objective", "width", "search_s", "planner_value", "metrics", "actions",
    "replay": (initial state, final state, trajectory)}``."""
    import jax

    from apaa_jax.env.trajectory import metrics_to_dict
    from apaa_jax.planning import beam_search
    from apaa_jax.play.rollout import replay
    from apaa_jax.progress import ticker

    t0 = time.perf_counter()
    with ticker(f"beam search W={width} ({objective})", enabled=progress):
        result = beam_search(params, width, objective)
        jax.block_until_ready(result)
    search_s = time.perf_counter() - t0
    s0, final, traj = jax.jit(replay)(params, result.actions)
    return {"objective": objective, "width": width, "search_s": search_s,
            "planner_value": float(result.value), "metrics": metrics_to_dict(final.metrics),
            "actions": np.asarray(result.actions), "replay": (s0, final, traj)}


def yardstick(params, width: int, progress: bool = False) -> dict:
    """The best TCR plan and the best task-reward plan (each its own search): the reference
    of the optimality gaps, ``{"width", "tcr", "task_reward", "search_s", "terms"}``;
    ``terms[objective]`` holds that plan's reward-term totals
    (:func:`apaa_jax.analysis.terms.reward_terms`, floats)."""
    import jax

    from apaa_jax.analysis.terms import as_floats, reward_terms

    tcr = best_plan(params, width, "tcr", progress)
    task = best_plan(params, width, "task", progress)
    split = jax.jit(reward_terms)
    return {"width": width, "tcr": tcr["metrics"]["tcr"], "task_reward": task["metrics"]["task_reward"],
            "search_s": tcr["search_s"] + task["search_s"],
            "terms": {"tcr": as_floats(split(params, tcr["actions"])),
                      "task_reward": as_floats(split(params, task["actions"]))}}


def gap_cells(tcr: float, task_reward: float, ref: dict) -> tuple[dict, dict]:
    """Share of the planner's TCR and task reward a method reaches (1 = as good as the plan),
    each ``{"share", "note"}`` (:func:`apaa_jax.analysis.ratios.share`: no share where the
    plan's value is not positive)."""
    return (share(tcr, ref["tcr"], "the plan"), share(task_reward, ref["task_reward"], "the plan"))
