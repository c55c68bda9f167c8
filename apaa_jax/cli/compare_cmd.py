"""``compare``: DDQN, PER, PPO-Clip and APAA on one scenario, and the paper's Figs. 7-10 and
Tables 9-10 with seeds and confidence intervals (:mod:`apaa_jax.reports.compare`)."""

from __future__ import annotations

from pathlib import Path

import jax

from apaa_jax.analysis.curves import wall_at
from apaa_jax.analysis.intervals import describe, method_for
from apaa_jax.analysis.terms import reward_terms
from apaa_jax.analysis.windows import plural, smoothing_label
from apaa_jax.cli.common import UsageError, policies_from_specs, scenario_from_args, write_json
from apaa_jax.cli.suite import checkpoint_here, config_for, prepare, train_all
from apaa_jax.env.trajectory import metrics_to_dict, trajectory_to_dict
from apaa_jax.named_policies import policy_from_spec
from apaa_jax.play.rollout import play
from apaa_jax.policies import ALLOCATORS
from apaa_jax.reports import compare as report
from apaa_jax.reports.plots import plot_comparison, plot_trajectories
from apaa_jax.reports.text import short_metrics
from apaa_jax.reports.training import greedy_evaluation, metric_bounds, write_evaluation
from apaa_jax.training.config import ALGOS
from apaa_jax.training.fingerprint import run_record
from apaa_jax.training.provenance import provenance

ORDER = report.ORDER
OWNED = {"algo": "--algos"}
"""Config fields ``compare`` sets itself (no ``--set`` may)."""


def _settings(args) -> dict:
    return {"scenario": args.scenario, "seed": args.seed, "episodes": args.episodes,
            "envs": args.envs, "seeds": args.seeds, "algos": list(args.algos), "set": args.set or [],
            "plan_width": args.plan_width}


def _apaa_tables(result, out: Path) -> dict:
    """Tables 1-2 after the paper's episode (recomputed, :mod:`apaa_jax.workflows.snapshot`)
    and at the end, written beside the report; what the report says of them."""
    from apaa_jax.reports.apaa_tables import TOP_ROWS, distinct_rows, tsm_table, write_tables
    from apaa_jax.workflows.snapshot import state_after

    E = result.config.num_envs
    episode = max(E, min(report.TABLES_EPISODE, result.episodes) // E * E)
    early, matches = state_after(result, episode)
    tables = {"episode": episode, "matches_run": matches, "seeds": {}}
    for when, state, suffix in (("early", early, f"_ep{episode}"),
                                ("final", result.state, "_final")):
        amend = state.agent.amend
        write_tables(amend, out, episode=episode if when == "early" else None, suffix=suffix)
        tables["seeds"][when] = {"distinct": [distinct_rows(amend, s) for s in
                                              range(result.config.num_seeds)],
                                 "filled": [int(x) for x in amend.tsm.filled.sum(axis=-1)]}
        tables[f"seed0_{when}"] = tsm_table(amend, 0, TOP_ROWS)  # the report shows seed 0
    return tables


def run_compare(args) -> dict:
    algos = [a for a in ORDER if a in args.algos]
    unknown = sorted(set(args.algos) - set(ORDER))
    if unknown or not algos:
        raise UsageError(f"--algos must name some of {list(ORDER)}, got {args.algos}")
    missing = [a for a in algos if a not in ALGOS]
    if missing:
        raise UsageError(f"algorithms {missing} are not available in this build (have {list(ALGOS)})")
    for a in algos:  # every conflict is refused before anything is written
        config_for(a, args, OWNED)
    params = scenario_from_args(args)
    # A bad --policy too (a run of another size included), not after training.
    policies_from_specs(getattr(args, "policy", None),
                        sizes=[(params.num_auvs, params.num_targets)])
    out = Path(args.out)
    prepare(out, _settings(args), args.overwrite)
    results = train_all(algos, args, params, out, args.scenario, OWNED)
    bounds = metric_bounds(params)
    S = args.seeds
    stats = report.compare_statistics(results, bounds)
    window = stats["windows"]["smoothing_episodes"]

    # Figs. 7-9.
    checkpoint_here(args, "the figures are not drawn")
    curves = stats.pop("curves")
    caption = (f"on '{args.scenario}': mean over {plural(S, 'seed')} of the "
               f"{smoothing_label(window)} of the training episodes; band: "
               f"{describe(method_for(S), S)}, clipped to the possible range")
    for name, panels, title in (
            ("fig7_tcr.png", [("team cumulative reward", "tcr")], "Fig. 7: team cumulative reward"),
            ("fig8_task_reward.png", [("task reward", "task_reward")], "Fig. 8: task reward"),
            ("fig9_energy_collisions.png", [("(a) energy used [J]", "energy_used"),
                                            ("(b) collisions", "collisions")],
             "Fig. 9: energy and collisions")):
        plot_comparison([(label, curves[m], bounds[m]) for label, m in panels], out / name,
                        window=window, title=f"{title} {caption}")

    # Sec. 7's claim at equal training time: TCR against the wall clock, where every run
    # recorded its timeline (the whole seed-batched run's seconds, compile included).
    lines = {a: results[a].summary.get("timeline") or {} for a in algos}
    if all(t.get("episode") for t in lines.values()):
        ep_tcr = {a: (wall_at(curves["tcr"][a][0], lines[a]["episode"], lines[a]["wall_s"]),
                      curves["tcr"][a][1]) for a in algos}
        plot_comparison([("team cumulative reward", ep_tcr, bounds["tcr"])],
                        out / "fig7_tcr_wall.png", window=window, xlabel="wall time [s]",
                        title=f"Fig. 7 against training wall time {caption}; x = the wall "
                              f"clock of the {plural(S, 'seed')} run when the episode ended")

    # The classical allocators and the best plan found on the same scenario.
    checkpoint_here(args, "the allocators and the plan are not evaluated")
    allocators, alloc_traj, alloc_terms = {}, {}, {}
    split = jax.jit(reward_terms)
    for name in (*ALLOCATORS, *(getattr(args, "policy", None) or [])):
        s0, final, traj = play(jax.random.PRNGKey(0), params, policy_from_spec(name))
        allocators[name] = metrics_to_dict(final.metrics)
        alloc_traj[name] = trajectory_to_dict(s0, traj, final)
        alloc_terms[name] = split(params, traj.actions)
    plan = None
    if args.plan_width:
        from apaa_jax.planning.gaps import yardstick

        print(f"[plan] beam search, width {args.plan_width}, both objectives ...", flush=True)
        plan = report.plan_gaps(
            yardstick(params, args.plan_width, progress=not args.no_progress),
            {a: (stats["eval_tcr"][a], stats["table10"][a]["task_reward"]["mean"])
             for a in algos}, allocators)

    # Fig. 10: every learner's best greedy seed and the best allocator, side by side.
    checkpoint_here(args, "Fig. 10 is not drawn")
    panels = []
    evals = {}
    for a in algos:
        ev = evals[a] = greedy_evaluation(results[a], with_plain_trajectory=True,
                                          with_terms=True)
        write_evaluation(results[a], ev)  # the run folder's eval files, as `eval` writes them
        data = ev["trajectory"]
        name = "APAA amended" if a == "apaa" else a.upper()
        panels.append((params, data, f"{name}: best of {plural(S, 'seed')} (seed "
                       f"{ev['best_seed']})\n{short_metrics(data['metrics'])}"))
        if "plain_trajectory" in ev:
            data = ev["plain_trajectory"]
            panels.append((params, data, f"{a.upper()} plain argmax: best of "
                           f"{plural(S, 'seed')} (seed {ev['plain_best_seed']})\n"
                           f"{short_metrics(data['metrics'])}"))
    best_alloc = max(ALLOCATORS, key=lambda n: allocators[n]["task_reward"])
    panels.append((params, alloc_traj[best_alloc],
                   f"{best_alloc} (best allocator by task reward)\n"
                   f"{short_metrics(alloc_traj[best_alloc]['metrics'])}"))
    plot_trajectories(panels, out / "fig10_trajectories.png",
                      title="Fig. 10: greedy trajectories (eps = 0"
                            + ("; APAA with the amendment" if "apaa" in algos else "")
                            + f") on '{args.scenario}' after {args.episodes} training episodes, "
                            "and the best allocator")
    apaa = None
    if "apaa" in algos:  # the amendment at test time, and Tables 1-2 as the paper shows them
        checkpoint_here(args, "Tables 1-2 are not written")
        apaa = report.amendment_statistics(evals["apaa"], bounds)
        apaa["tables"] = _apaa_tables(results["apaa"], out)
    terms = report.term_statistics(evals, alloc_terms, plan and plan["terms"], bounds)
    result = {"algos": algos, "table9": stats["table9"],
              "table10": stats["table10"], "convergence": stats["convergence"],
              "best_algo": stats["best_algo"], "best_final_tcr": stats["best_final_tcr"],
              "eval_tcr": stats["eval_tcr"], "allocators": allocators,
              "best_allocator": best_alloc, "plan": plan, "windows": stats["windows"],
              "apaa": apaa, "terms": terms,
              "episodes": args.episodes, "seeds": S,
              # What `reproduce` re-runs and checks seed by seed (docs/reproducibility.md).
              "command": list(getattr(args, "_argv", None) or []),
              "provenance": provenance(),
              "runs": {a: run_record(results[a], stats["windows"]["final_episodes"])
                       for a in algos}}
    write_json(out / "compare_results.json", result)
    (out / "report.md").write_text(report.render_report(_settings(args), result))
    print(f"wrote {out}/report.md, fig7_tcr.png, fig8_task_reward.png, fig9_energy_collisions.png, "
          f"fig10_trajectories.png, compare_results.json")
    return result
