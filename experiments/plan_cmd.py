"""``plan``: beam search over joint actions on a fixed scenario, the yardstick that reports
measure their optimality gap against.

    python experiments/run.py plan --scenario paper|FILE --width 32 --objective tcr|task --out DIR

Writes ``actions.json`` (replayable: ``run.py replay --scenario DIR/scenario.json --actions
DIR/actions.json``), ``trajectory.json`` and ``plan.json`` with the metrics of that replay, and
``plan.png``.
"""

from __future__ import annotations

import time

import jax
import numpy as np

from apaa_jax.analysis.ratios import share
from apaa_jax.env.scenario_io import save_scenario
from apaa_jax.env.trajectory import metrics_to_dict, trajectory_to_dict
from apaa_jax.planning import OBJECTIVES, beam_search
from apaa_jax.training.progress import ticker
from apaa_jax.training.rollout import replay
from experiments.common import (
    UsageError,
    default_run_dir,
    prepare_out_dir,
    scenario_from_args,
    write_json,
)
from experiments.plots import plot_trajectory


def metrics_title(m: dict, num_targets: int) -> str:
    """``"task reward 112.3, TCR 80.1, energy 402 J, collisions 0, t = 17 s, salvaged 5/5"``."""
    nb = "\u00a0"  # no line break inside a value and its unit
    return (f"task reward {m['task_reward']:.1f}, TCR {m['tcr']:.1f}, energy "
            f"{m['energy_used']:.0f}{nb}J, collisions {m['collisions']:g}, "
            f"t{nb}={nb}{m['time']:.0f}{nb}s, salvaged {m['salvaged']}/{num_targets}")


def check_plan_args(width: int, objective: str) -> None:
    if not isinstance(width, int) or width < 1:
        raise UsageError(f"--width must be an integer >= 1, got {width!r}")
    if objective not in OBJECTIVES:
        raise UsageError(f"--objective must be one of {list(OBJECTIVES)}, got {objective!r}")


def best_plan(params, width: int, objective: str, progress: bool = False) -> dict:
    """Search, then replay the plan: the replayed trajectory's metrics are the ones reported,
    so what the files say is what ``replay`` gives. ``progress`` shows the elapsed time of
    the search (one compiled call) on stderr."""
    t0 = time.perf_counter()
    with ticker(f"beam search W={width} ({objective})", enabled=progress):
        result = beam_search(params, width, objective)
        jax.block_until_ready(result)
    search_s = time.perf_counter() - t0
    s0, final, traj = jax.jit(replay)(params, result.actions)
    return {"objective": objective, "width": width, "search_s": search_s,
            "planner_value": float(result.value), "metrics": metrics_to_dict(final.metrics),
            "actions": np.asarray(result.actions), "replay": (s0, traj, final)}


def yardstick(params, width: int, progress: bool = False) -> dict:
    """The best TCR plan and the best task-reward plan (each its own search): the reference
    of the optimality gaps."""
    tcr = best_plan(params, width, "tcr", progress)
    task = best_plan(params, width, "task", progress)
    return {"width": width, "tcr": tcr["metrics"]["tcr"], "task_reward": task["metrics"]["task_reward"],
            "search_s": tcr["search_s"] + task["search_s"]}


def gap_cells(tcr: float, task_reward: float, ref: dict) -> tuple[dict, dict]:
    """Share of the planner's TCR and task reward a method reaches (1 = as good as the plan),
    each ``{"share", "note"}`` (:func:`apaa_jax.analysis.ratios.share`: no share where the
    plan's value is not positive)."""
    return (share(tcr, ref["tcr"], "the plan"), share(task_reward, ref["task_reward"], "the plan"))


def run_plan(args) -> dict:
    check_plan_args(args.width, args.objective)
    params = scenario_from_args(args)
    out = prepare_out_dir(args.out or default_run_dir("plan"), args.overwrite)
    print(f"beam search, width {args.width}, objective {args.objective}, on '{args.scenario}' ...",
          flush=True)
    plan = best_plan(params, args.width, args.objective,
                     progress=not getattr(args, "no_progress", False))
    s0, traj, final = plan.pop("replay")
    data = trajectory_to_dict(s0, traj, final)
    n = len(data["steps"])
    save_scenario(out / "scenario.json", params)
    write_json(out / "actions.json", {"actions": plan.pop("actions")[:n].tolist()})
    write_json(out / "trajectory.json", data)
    write_json(out / "plan.json", {**plan, "scenario": args.scenario, "steps": n})
    m = plan["metrics"]
    plot_trajectory(params, data, out / "plan.png",
                    title=f"best plan of beam search W={args.width} (objective {args.objective}) "
                          f"on '{args.scenario}':\n{metrics_title(m, params.num_targets)}")
    print(f"best plan in {plan['search_s']:.1f} s: TCR {m['tcr']:.2f} | task reward "
          f"{m['task_reward']:.2f} | energy {m['energy_used']:.1f} J | collisions {m['collisions']} | "
          f"time {m['time']:.0f} s | salvaged {m['salvaged']}")
    print(f"wrote {out}/actions.json, trajectory.json, plan.json, scenario.json and plan.png")
    return plan
