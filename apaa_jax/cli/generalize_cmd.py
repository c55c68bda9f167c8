"""``generalize``: train every learner on random scenarios, then evaluate every learner and
every classical allocator on the same held-out random scenarios and on the paper scenario.

    python experiments/run.py generalize --episodes 5000 --seeds 3 --out DIR
        [--algos ddqn per ppo apaa] [--heldout 1000] [--sizes 3x5 2x3 8x12]

For each size ``NuxNm`` (default only the paper's 3x5) the learners train with
``random_scenarios`` (a new scenario at every episode reset) in ``DIR/<size>/<algo>/``; the
held-out set is :func:`apaa_jax.play.evaluation.heldout_keys` (a key chain training never
uses), the same for every method. Writes ``generalize.json``, ``report.md`` and
``generalization.png`` (:mod:`apaa_jax.reports.generalize`). An interrupted run resumes: a
size whose evaluation finished is read back from ``DIR/<size>/evaluation.json`` (written when
it finished, with the settings it was made under), the others resume their learners from
their checkpoints and are evaluated again.
"""

from __future__ import annotations

import json
from pathlib import Path

import jax

from apaa_jax.cli.common import UsageError, policies_from_specs, write_json
from apaa_jax.cli.suite import config_for, prepare, train_all
from apaa_jax.env.scenarios import RandomScenarioConfig, paper_params, random_params
from apaa_jax.named_policies import policy_from_spec
from apaa_jax.progress import Bar
from apaa_jax.reports import generalize as report
from apaa_jax.training import interrupt

ORDER = report.ORDER
MAX_PLAN_CHILDREN = 4_000_000
"""Largest ``17^N_u * width`` the generalize report's planner runs."""
EVALUATION = "evaluation.json"
"""A finished size's results, in its folder: ``{"settings": ..., "result": ...}``."""
OWNED = {"algo": "--algos", "random_scenarios": "generalize (it trains on random scenarios)"}
"""Config fields ``generalize`` sets itself (no ``--set`` may)."""


def parse_size(text: str) -> tuple[int, int]:
    try:
        n_u, n_m = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise UsageError(f"--sizes entries must look like 3x5 (AUVs x targets), got '{text}'") from None
    if not (1 <= n_u <= 16 and 1 <= n_m <= 24):
        raise UsageError(f"--sizes '{text}': AUVs must be in 1..16 and targets in 1..24")
    return n_u, n_m


def _settings(args) -> dict:
    return {"command": "generalize", "episodes": args.episodes, "envs": args.envs,
            "seeds": args.seeds, "seed": args.seed, "algos": list(args.algos),
            "heldout": args.heldout, "sizes": list(args.sizes), "set": args.set or [],
            "plan_width": args.plan_width, "plan_scenarios": args.plan_scenarios}


def _stop_if_asked(args, size: str) -> None:
    if interrupt.requested():
        interrupt.stop_here(args.episodes, args.episodes, where=f"{size}: training done, evaluating")


def _evaluate_size(args, n_u: int, n_m: int, out: Path) -> dict:
    size = f"{n_u}x{n_m}"
    template = random_params(jax.random.PRNGKey(args.seed),
                             RandomScenarioConfig(num_auvs=n_u, num_targets=n_m))
    sets = report.scenario_sets(template, args.heldout,
                                paper_params() if (n_u, n_m) == (3, 5) else None)
    # The planner expands 17^N_u joint actions per beam state: past a few million children
    # per step it would take hours, so larger sizes get no yardstick.
    plan_ok = bool(args.plan_width) and 17**n_u * args.plan_width <= MAX_PLAN_CHILDREN
    if args.plan_width and not plan_ok:
        print(f"[{size}] no planner: 17^{n_u} x width {args.plan_width} children per step is "
              f"past {MAX_PLAN_CHILDREN:,}", flush=True)
    first = {"heldout": min(args.plan_scenarios, args.heldout) if plan_ok else 0,
             "paper": 1 if plan_ok else 0}
    plans = {}
    if args.plan_width:
        plans = report.plans_of(sets, args.plan_width, first, progress=not args.no_progress)
        for set_name, p in plans.items():
            print(f"[{size}] best plans (W={args.plan_width}) on {p['scenarios']} {set_name} "
                  f"scenario(s): TCR {p['tcr']:.1f}, task reward {p['task_reward']:.1f}",
                  flush=True)
    runs = train_all(args.algos, args, template, out, f"random {size}", OWNED,
                     random_scenarios=True, where=f"{size} ")
    baselines = report.baselines(getattr(args, "policy", None))
    bar = Bar((len(args.algos) + len(baselines)) * len(sets), unit="eval",
              desc=f"[{size}] held-out evaluation", enabled=not args.no_progress)
    bounds = {name: report.bounds_of(batch) for name, batch in sets.items()}
    results = {name: {} for name in sets}
    training = {}
    for algo in args.algos:
        _stop_if_asked(args, size)
        training[algo] = {k: runs[algo].summary[k] for k in ("wall_s", "compile_s")}
        for label, by_set in report.evaluate_learner(runs[algo], sets, first, bounds).items():
            for set_name, stat in by_set.items():
                results[set_name][label] = stat
        bar.advance(len(sets))
        print(f"[{size} {algo}] held-out salvage rate "
              f"{results['heldout'][algo]['salvage_rate']['mean']:.3f}", flush=True)
    # The floor (random, heading), the classical allocators, and any --policy (e.g. learned).
    for name in baselines:
        _stop_if_asked(args, size)
        for set_name, stat in report.evaluate_baseline(policy_from_spec(name), sets, first,
                                                       bounds).items():
            results[set_name][name] = stat
            bar.advance(1)
    bar.close()
    return {"size": size, "num_auvs": n_u, "num_targets": n_m, "results": results,
            "training": training, "plans": plans}


def _report_settings(args) -> dict:
    """The settings with ``--policy``: what the report and a size's record depend on."""
    return {**_settings(args), "policy": getattr(args, "policy", None)}


def _finished(folder: Path, settings: dict) -> dict | None:
    """The results of a size this folder's run already evaluated under ``settings``."""
    path = folder / EVALUATION
    if not path.exists():
        return None
    try:
        saved = json.loads(path.read_text())
    except (OSError, ValueError):
        return None  # a damaged record only costs evaluating the size again
    if not isinstance(saved, dict) or saved.get("settings") != settings:
        return None
    return saved.get("result")


def _size_results(args, n_u: int, n_m: int, folder: Path) -> dict:
    settings = {**_report_settings(args), "size": f"{n_u}x{n_m}"}
    done = _finished(folder, settings)
    if done is not None:
        print(f"[{n_u}x{n_m}] evaluated before: read {folder / EVALUATION}", flush=True)
        return done
    result = _evaluate_size(args, n_u, n_m, folder)
    folder.mkdir(parents=True, exist_ok=True)
    write_json(folder / EVALUATION, {"settings": settings, "result": result})
    return result


def run_generalize(args) -> dict:
    algos = [a for a in ORDER if a in args.algos]
    if not algos or set(args.algos) - set(ORDER):
        raise UsageError(f"--algos must name some of {list(ORDER)}, got {args.algos}")
    args.algos = algos
    if args.heldout < 2:
        raise UsageError(f"--heldout must be >= 2 scenarios, got {args.heldout}")
    sizes = [parse_size(s) for s in args.sizes]
    for a in algos:  # a bad or conflicting option fails here, before anything is written
        config_for(a, args, OWNED, random_scenarios=True)
    # A bad --policy too (a run that cannot play every size included), not after training.
    policies_from_specs(getattr(args, "policy", None), sizes=sizes)
    out = Path(args.out)
    prepare(out, _settings(args), args.overwrite)
    per_size = [_size_results(args, n_u, n_m, out / f"{n_u}x{n_m}") for n_u, n_m in sizes]
    result = {"settings": _settings(args), "sizes": per_size}
    write_json(out / "generalize.json", result)
    report.plot_generalization(per_size[0], out / "generalization.png")
    (out / "report.md").write_text(report.render_report(
        _report_settings(args), per_size))
    print(f"wrote {out}/report.md, generalization.png and generalize.json")
    return result
