"""``plan``: beam search over joint actions on a fixed scenario, the yardstick that reports
measure their optimality gap against.

    python experiments/run.py plan --scenario paper|FILE --width 32 --objective tcr|task --out DIR

Writes ``actions.json`` (replayable: ``run.py replay --scenario DIR/scenario.json --actions
DIR/actions.json``), ``trajectory.json`` and ``plan.json`` with the metrics of that replay, and
``plan.png``.
"""

from __future__ import annotations

from apaa_jax.cli.common import (
    UsageError,
    default_run_dir,
    prepare_out_dir,
    scenario_from_args,
    write_json,
)
from apaa_jax.env.scenario_io import save_scenario
from apaa_jax.env.trajectory import trajectory_to_dict
from apaa_jax.planning import OBJECTIVES
from apaa_jax.planning.gaps import best_plan
from apaa_jax.reports.plots import plot_trajectory
from apaa_jax.reports.text import metrics_line, metrics_title


def check_plan_args(width: int, objective: str) -> None:
    if not isinstance(width, int) or width < 1:
        raise UsageError(f"--width must be an integer >= 1, got {width!r}")
    if objective not in OBJECTIVES:
        raise UsageError(f"--objective must be one of {list(OBJECTIVES)}, got {objective!r}")


def run_plan(args) -> dict:
    check_plan_args(args.width, args.objective)
    params = scenario_from_args(args)
    out = prepare_out_dir(args.out or default_run_dir("plan"), args.overwrite)
    print(f"beam search, width {args.width}, objective {args.objective}, on '{args.scenario}' ...",
          flush=True)
    plan = best_plan(params, args.width, args.objective,
                     progress=not getattr(args, "no_progress", False))
    s0, final, traj = plan.pop("replay")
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
    print(f"best plan in {plan['search_s']:.1f} s: {metrics_line(m)}")
    print(f"wrote {out}/actions.json, trajectory.json, plan.json, scenario.json and plan.png")
    return plan
