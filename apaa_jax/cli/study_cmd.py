"""``study``: one config field swept over several values, every value trained with the same
seeds on the same scenario.

    python experiments/run.py study --algo apaa --param eta --values 0.2 0.5 0.8 \\
        --seeds 5 --episodes 5000 --out DIR [--set NAME=VALUE ...]

Each value is an ordinary ``compare``-style training (``--seeds S`` seeds vmapped in one
program, :func:`apaa_jax.cli.suite.train_all`) with ``--set NAME=VALUE`` added, into
``DIR/<NAME>=<VALUE>/<algo>/``; the values train one after another and the same command
resumes an interrupted study (finished values are only read back). Writes ``study.json``,
``report.md`` (:mod:`apaa_jax.reports.study`) and ``study.png``, with the ``random`` policy
and the best classical allocator on the same scenario as references (docs/studies.md).
"""

from __future__ import annotations

import copy
import difflib
import re
from pathlib import Path

import jax
import numpy as np

from apaa_jax.analysis.windows import plural
from apaa_jax.cli import options
from apaa_jax.cli.common import UsageError, scenario_from_args, write_json
from apaa_jax.cli.suite import checkpoint_here, prepare, train_all
from apaa_jax.env.trajectory import metrics_to_dict
from apaa_jax.named_policies import policy_from_spec
from apaa_jax.play.rollout import rollout
from apaa_jax.policies import ALLOCATORS
from apaa_jax.reports import study as report
from apaa_jax.reports.plots import plot_study
from apaa_jax.reports.training import metric_bounds
from apaa_jax.training import interrupt
from apaa_jax.training.config import TrainConfig
from apaa_jax.training.provenance import provenance

OWNED = {"algo": "--algo"}
"""Config fields ``study`` sets itself for every value (no ``--set`` may)."""
NOT_STUDIED = {
    "algo": "a study trains one learner (--algo); compare trains several",
    "num_seeds": "the seeds are the study's replicates (--seeds)",
    "seed": "the seeds are the study's replicates (--seed)",
    "seed_offset": "the seeds are the study's replicates (--seed)",
    "episodes": "the statistics' windows come from the run's length, so runs of other lengths "
                "would not compare (--episodes sets it for every value)",
    "num_envs": "--envs sets it for every value",
    "log": "it changes no result",
    "random_scenarios": "the study and its reference policies play one scenario (--scenario)",
    "network": "the study trains the paper's network (network=mlp)",
}
"""Fields ``--param`` may not name, and why."""
MIN_VALUES = 2
"""Fewest ``--values`` of a study: one value compares nothing."""
CLOSE_MATCHES = 5
"""How many close field names an unknown ``--param`` error lists."""
CLOSE_CUTOFF = 0.6
"""``difflib`` similarity from which a field name counts as close."""
RANDOM_EPISODES = 64
"""Episodes the ``random`` reference averages: one random episode says little."""
REFERENCE_KEY = 0
"""``PRNGKey`` of the reference policies' episodes (the allocators are deterministic)."""
SAFE_NAME = re.compile(r"[^A-Za-z0-9._+-]")
"""Characters a value's folder name may not hold (replaced by ``_``)."""


def _settings(args) -> dict:
    return {"command": "study", "algo": args.algo, "param": args.param,
            "values": list(args.values), "scenario": args.scenario, "seed": args.seed,
            "seeds": args.seeds, "episodes": args.episodes, "envs": args.envs,
            "set": args.set or [], "auvs": args.auvs, "targets": args.targets}


def check_param(name: str) -> None:
    """Refuse a ``--param`` that is no :class:`TrainConfig` field (listing close names) or
    one the study decides itself."""
    fields = list(TrainConfig().flat())
    if name not in fields:
        close = difflib.get_close_matches(name, fields, n=CLOSE_MATCHES, cutoff=CLOSE_CUTOFF)
        hint = (f"close matches: {', '.join(close)}" if close
                else f"known fields: {', '.join(sorted(fields))}")
        raise UsageError(f"--param '{name}' is not a config field; {hint}")
    if name in NOT_STUDIED:
        raise UsageError(f"--param '{name}' cannot be studied: {NOT_STUDIED[name]}")


def folder_name(param: str, value: str) -> str:
    """``<param>=<value>`` with every character a file name should not hold replaced."""
    return f"{param}={SAFE_NAME.sub('_', value)}"


def value_configs(args) -> list:
    """The :class:`TrainConfig` of every ``--values`` entry, each checked by the config's own
    validation (the error names the value, the field and the allowed range)."""
    param, values = args.param, list(args.values)
    if len(values) < MIN_VALUES:
        raise UsageError(f"--values needs at least {MIN_VALUES} values of '{param}', got "
                         f"{len(values)} ({' '.join(values) or 'none'})")
    owned = {**OWNED, param: f"--param {param} (the studied field)"}
    options.check_conflicts(args, owned)  # a --set of the studied field is refused here
    configs, seen, folders = [], {}, {}
    for raw in values:
        try:
            config = options.train_config(args, owned=owned, extra_sets=[f"{param}={raw}"],
                                          random_scenarios=False)
        except UsageError as err:
            # Name the value where the error is about the studied field; an error of the
            # other options (episodes and --envs, say) is the same for every value.
            if param not in str(err):
                raise
            raise UsageError(f"--values {raw}: {err}") from None
        parsed = config.get(param)
        if parsed in seen:
            raise UsageError(f"--values {seen[parsed]} and {raw} are the same {param} "
                             f"({parsed!r}); give each value once")
        folder = folder_name(param, raw)
        if folder in folders:
            raise UsageError(f"--values {folders[folder]} and {raw} would share the folder "
                             f"'{folder}'; give values that differ in letters or digits")
        if config.network != "mlp":
            raise UsageError(f"network={config.network}: {NOT_STUDIED['network']}")
        seen[parsed], folders[folder] = raw, raw
        configs.append(config)
    return configs


def references(params) -> tuple[dict, dict]:
    """``(references, allocators)``: the ``random`` policy (mean of
    :data:`RANDOM_EPISODES` episodes) and the best classical allocator by task reward (one
    episode each, as ``compare`` plays them) on ``params``; ``allocators`` holds every
    allocator's metrics."""
    def play(key, p):
        # One program for every reference: compiling the rollouts one by one costs about
        # three times as long, and these rows are a yardstick, not the study's numbers.
        out = {n: rollout(key, p, policy_from_spec(n))[1].metrics for n in ALLOCATORS}
        keys = jax.random.split(key, RANDOM_EPISODES)
        rand = policy_from_spec("random")
        return out, jax.vmap(lambda k: rollout(k, p, rand)[1].metrics)(keys)

    finals, randoms = jax.jit(play)(jax.random.PRNGKey(REFERENCE_KEY), params)
    allocators = {n: metrics_to_dict(finals[n]) for n in ALLOCATORS}
    best = max(ALLOCATORS, key=lambda n: allocators[n]["task_reward"])
    refs = {
        "random": {"tcr": float(np.mean(randoms.tcr)),
                   "task_reward": float(np.mean(randoms.task_reward)),
                   "collisions": float(np.mean(randoms.collisions)),
                   "how": f"random: the mean of {RANDOM_EPISODES} episodes"},
        f"{best} (best allocator)": {
            "tcr": allocators[best]["tcr"], "task_reward": allocators[best]["task_reward"],
            "collisions": allocators[best]["collisions"],
            "how": f"{best}: the best of the allocators {', '.join(ALLOCATORS)} by task "
                   "reward, one (deterministic) episode"},
    }
    return refs, allocators


def run_study(args) -> dict:
    """Train every value of ``--param`` (resuming finished ones) and write the report."""
    check_param(args.param)
    configs = value_configs(args)  # every bad option is refused before anything is written
    params = scenario_from_args(args)
    out = Path(args.out)
    prepare(out, _settings(args), args.overwrite, record_name="study_settings.json")
    results, n = {}, len(configs)
    for i, raw in enumerate(args.values):
        # Each value is one suite training with its --set added; the studied field is in no
        # user --set (refused above), so the suite sees no conflict.
        one = copy.copy(args)
        one.set = [*(args.set or []), f"{args.param}={raw}"]
        try:
            runs = train_all([args.algo], one, params, out / folder_name(args.param, raw),
                             args.scenario, OWNED, where=f"{args.param}={raw} ")
        except interrupt.Interrupted as err:
            err.where = f"{args.param}={raw}, value {i + 1} of {n}"
            raise
        results[raw] = runs[args.algo]
    checkpoint_here(args, "the reference policies and the report are not done")
    refs, allocators = references(params)
    stats = report.study_statistics(args.values, results, metric_bounds(params), refs)
    settings = _settings(args)
    result = {"settings": settings, **stats, "allocators": allocators,
              "runs": {v: f"{folder_name(args.param, v)}/{args.algo}" for v in args.values},
              "training": {v: {k: results[v].summary[k] for k in ("wall_s", "compile_s")}
                           for v in args.values},
              "command": list(getattr(args, "_argv", None) or []), "provenance": provenance()}
    write_json(out / "study.json", result)
    pv = stats["per_value"]
    plot_study(args.param, args.values,
               [("final TCR", [pv[v]["final_tcr"] for v in args.values], "tcr"),
                ("greedy-eval task reward", [pv[v]["eval_task_reward"] for v in args.values],
                 "task_reward"),
                ("convergence episode", [pv[v]["convergence"] for v in args.values], None)],
               out / "study.png", references=refs,
               title=f"{args.algo.upper()} on '{args.scenario}': {args.param} study, mean over "
                     f"{plural(args.seeds, 'seed')} per value with intervals (report.md); dashed: "
                     "reference policies")
    (out / "report.md").write_text(report.render_report(settings, stats))
    print(f"wrote {out}/report.md, study.png and study.json")
    return result
