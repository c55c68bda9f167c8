"""``rollout`` and ``replay``: one episode of a fixed policy or a fixed action sequence."""

from __future__ import annotations

import jax
import numpy as np

from apaa_jax.cli.common import (
    UsageError,
    check_new_file,
    default_run_dir,
    policies_from_specs,
    prepare_out_dir,
    read_json,
    scenario_from_args,
    write_json,
)
from apaa_jax.env.actions import check_actions
from apaa_jax.env.scenario_io import save_scenario
from apaa_jax.env.trajectory import trajectory_to_dict
from apaa_jax.play.rollout import play, replay
from apaa_jax.reports.plots import plot_trajectory
from apaa_jax.reports.text import metrics_line, metrics_title


def _print_metrics(m: dict) -> None:
    print(metrics_line(m))


def run_rollout(args) -> dict:
    params = scenario_from_args(args)
    size = (params.num_auvs, params.num_targets)
    policy = policies_from_specs([args.policy], args.search_budget, [size])[args.policy]
    # (checked before --out exists: a refused policy leaves nothing behind)
    out = prepare_out_dir(args.out or default_run_dir("rollout"), args.overwrite)
    # params traced, not baked in as constants (`play`): XLA would fold them differently from
    # `replay`'s program and the replayed steps could differ by an ulp.
    s0, sf, traj = play(jax.random.PRNGKey(args.seed), params, policy)
    data = trajectory_to_dict(s0, traj, sf)
    n = len(data["steps"])
    save_scenario(out / "scenario.json", params)
    write_json(out / "actions.json", {"actions": np.asarray(traj.actions[:n]).tolist()})
    write_json(out / "trajectory.json", data)
    plot_trajectory(params, data, out / "rollout.png",
                    title=f"policy '{args.policy}' on '{args.scenario}' (seed {args.seed}):\n"
                          f"{metrics_title(data['metrics'], params.num_targets)}")
    print(f"{args.policy} policy on scenario '{args.scenario}' (seed {args.seed}):")
    _print_metrics(data["metrics"])
    print(f"wrote {out}/trajectory.json, actions.json, scenario.json and rollout.png")
    return data


def run_replay(args) -> dict:
    params = scenario_from_args(args)
    spec = read_json(args.actions, "actions")
    if not isinstance(spec, dict) or set(spec) != {"actions"}:
        raise UsageError(f"actions file '{args.actions}' must be an object with the single key 'actions'")
    rows = spec["actions"]
    if not isinstance(rows, list) or not rows:
        raise UsageError(f"actions file '{args.actions}': 'actions' must be a non-empty list of rows")
    for k, row in enumerate(rows):
        if not isinstance(row, list) or len(row) != params.num_auvs:
            raise UsageError(
                f"actions file '{args.actions}': row {k} must list {params.num_auvs} actions "
                f"(one per AUV), got {row!r}"
            )
    actions = check_actions(rows, params.num_auvs)
    out = check_new_file(args.out, args.overwrite)
    s0, sf, traj = jax.jit(replay)(params, actions)
    data = trajectory_to_dict(s0, traj, sf)
    write_json(out, data)
    print(f"replayed {len(data['steps'])} of {len(rows)} steps:")
    _print_metrics(data["metrics"])
    print(f"wrote {out}")
    return data
