#!/usr/bin/env python3
"""The one command line of apaa_jax (``experiments/run.py`` and the ``apaa`` script call it).

    python experiments/run.py                      # the main job: a short training run
    python experiments/run.py train --algo ddqn --scenario paper --episodes 5000 --seeds 5 --out DIR
    python experiments/run.py eval --run DIR
    python experiments/run.py plot --run DIR
    python experiments/run.py rollout --scenario paper --policy greedy --out DIR
    python experiments/run.py replay --scenario S.json --actions A.json --out T.json
    python experiments/run.py reproduce docs/results/compare_results.json --seeds 0

Run any command with ``--help`` for its options.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
import textwrap

from apaa_jax.cli.common import UsageError

MAIN_JOB = ["train", "--algo", "apaa", "--scenario", "paper", "--episodes", "5000", "--seeds", "1"]
"""What ``python experiments/run.py`` runs with no command: a short run on the paper scenario."""

LONG_COMMANDS = ("train", "compare", "sweep", "generalize", "study")
"""Commands that train: Ctrl-C stops them at a checkpoint and prints how to resume."""


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Every option's help ends with its default, unless the help already states it."""

    def _get_help_string(self, action):
        text = action.help or ""
        if action.required:
            return f"{text} (required)"
        if "(default" in text or action.default is argparse.SUPPRESS:
            return text
        if action.option_strings or action.nargs in (argparse.OPTIONAL, argparse.ZERO_OR_MORE):
            default = action.default
            if isinstance(default, list):
                default = " ".join(map(str, default))
            return f"{text} (default: {str(default).replace('%', '%%')})"
        return text


SCENARIO_HELP = {
    "train": "'paper' (Tables 6-8), 'paper-eddies-K' (its eddies redrawn, layout K >= 1, "
             "docs/currents.md), 'random' (a new random scenario at every episode reset, "
             "Sec. 6.1; --auvs/--targets size it) or a scenario JSON file",
    "fixed": "'paper' (Tables 6-8), 'paper-eddies-K' (its eddies redrawn, layout K >= 1, "
             "docs/currents.md), 'random' (one random scenario, Sec. 6.1, drawn from "
             "--seed; --auvs/--targets size it) or a scenario JSON file",
}


def _add_scenario_args(p: argparse.ArgumentParser, kind: str = "fixed", seed_help: str = "") -> None:
    p.add_argument("--scenario", default="paper", help=SCENARIO_HELP[kind])
    p.add_argument("--seed", type=int, default=0, metavar="K", help=seed_help or (
        "random seed K: of the policy and of a --scenario random"))
    p.add_argument("--auvs", type=int, default=3, help="N_u of a random scenario (1..16)")
    p.add_argument("--targets", type=int, default=5, help="N_m of a random scenario (1..24)")


SEED_HELP = ("base random seed K of the training runs: seed s of the --seeds S runs uses "
             "fold_in(PRNGKey(K), s); K also draws the scenario of --scenario random")
SEEDS_HELP = "S: how many independent training runs (seeds 0..S-1 from --seed), vmapped in one program"


def _add_training_size(p, seeds_default: int, episodes_help: str = "") -> None:
    p.add_argument("--episodes", type=int, default=5000,
                   help=episodes_help or "training episodes per seed (Table 4: 5000); a "
                   "multiple of --envs")
    p.add_argument("--envs", type=int, default=1, metavar="E",
                   help="E: episodes played side by side per iteration (1 = the paper's "
                   "Algorithm 1)")
    p.add_argument("--seeds", type=int, default=seeds_default, metavar="S", help=SEEDS_HELP)


COMPUTES = ("train", "compare", "generalize", "study", "plan", "sweep", "eval", "reproduce",
            "evaluate", "rollout", "replay", "orderings")
"""Commands that compute with JAX, which ``--numerics`` applies to."""

SHOWS_PROGRESS = ("train", "compare", "generalize", "study", "plan", "sweep", "eval", "reproduce",
                  "evaluate")
"""Commands with a progress bar or line, which ``--no-progress`` turns off."""


def _add_preset(p) -> None:
    p.add_argument("--preset", default=None,
                   help="named config overrides applied before --set: 'generalist' trains the "
                   "size-agnostic attention policy on random scenarios (docs/generalization.md); "
                   "also 'generalist-ddqn', 'generalist-apaa' (default: none)")


def _add_search_budget(p) -> None:
    from apaa_jax.training.config import SEARCH_BUDGET

    p.add_argument("--search-budget", type=int, default=None, metavar="K",
                   help="learned-search: the network's K best choices tried per AUV at every "
                   f"decision, each scored by a rollout of the network (default: {SEARCH_BUDGET})")


def _add_set(p: argparse.ArgumentParser, help: str) -> None:
    p.add_argument("--set", action="append", metavar="NAME=VALUE", help=help)


def _add_out(p: argparse.ArgumentParser, *, help: str, overwrite: str, required: bool = False,
             default=None) -> None:
    """``--out`` and the ``--overwrite`` that may replace what it holds: every command that
    writes refuses to replace results unless asked."""
    p.add_argument("--out", default=default, required=required, help=help)
    p.add_argument("--overwrite", action="store_true", help=overwrite)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    sub = parser.add_subparsers(dest="command")

    from apaa_jax.training.config import ALGOS, LOG_MODES, describe_fields

    # Options that several commands share, declared once (argparse parent parsers).
    progress = argparse.ArgumentParser(add_help=False)
    progress.add_argument("--no-progress", action="store_true",
                          help="no progress bar or line (the printed results stay)")

    from apaa_jax.training.numerics import PROFILES

    numerics = argparse.ArgumentParser(add_help=False)
    numerics.add_argument(
        "--numerics", choices=list(PROFILES), default=None,
        help="the XLA flags to compute under: 'native' (XLA's choices for this CPU, the "
        "fastest) or 'portable' (AVX2 at most, no YNNPACK/XNNPACK fusions, one thread: "
        "compiled alike on every x86-64 CPU with AVX2; docs/reproducibility.md) (default: "
        "the profile of the run or record being resumed or reproduced, else $APAA_NUMERICS, "
        "else native)")

    def add(name, description="", **kw):
        parents = [progress] if name in SHOWS_PROGRESS else []
        if name in COMPUTES:
            parents.append(numerics)
        return sub.add_parser(name, formatter_class=HelpFormatter, parents=parents,
                              description=textwrap.fill(description, 88), **kw)

    p = add("train", help="train a learner (seeds vmapped) into a run directory",
            description="Train one learner, S seeds vmapped in one program, into a run "
            "directory. Resume an interrupted run with only: train --out DIR --resume",
            epilog="config fields for --set NAME=VALUE (name = default: meaning):\n"
            + describe_fields())
    p.add_argument("--algo", default="ddqn", choices=list(ALGOS), help="the learner")
    _add_scenario_args(p, "train", SEED_HELP)
    _add_training_size(p, 1)
    _add_set(p, "override a config field (repeatable), e.g. --set gamma=0.95; with "
                "--resume, --set episodes=N extends the run (default: none)")
    p.add_argument("--config", default=None, metavar="FILE",
                   help="a TOML (.toml) or JSON (.json) table of config fields, e.g. lr = 0.002; "
                   "checked like --set, and a field it sets may not be set again by a flag or "
                   "--set (default: none)")
    p.add_argument("--log", default="none", choices=list(LOG_MODES),
                   help="also write TensorBoard event files of the logged numbers under "
                   "<out>/tensorboard/seed_<s>/ (needs the 'tensorboard' extra); may change on "
                   "--resume")
    _add_out(p, help="run directory (default: runs/<algo>-<time>)",
             overwrite="replace the run in --out")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out from its last checkpoint, with the settings "
                   "of its config.json (flags given again must match)")
    _add_preset(p)
    p.add_argument("--max-minutes", type=float, default=None,
                   help="stop after the chunk that passes this wall time and keep what was "
                   "trained (checkpoint and logs); --resume continues (default: no limit)")

    p = add("compare", help="train DDQN, PER, PPO-Clip and APAA; Figs. 7-10, Tables 9-10",
            description="Train every algorithm of --algos with the same settings on one "
            "scenario, then write the paper's Figs. 7-10 and Tables 9-10 with intervals over "
            "seeds, the allocators and the best plan. Run the same command again to resume.")
    _add_scenario_args(p, "fixed", SEED_HELP)
    p.add_argument("--algos", nargs="+", default=["ddqn", "per", "ppo", "apaa"],
                   help="algorithms to train, in the paper's order")
    _add_training_size(p, 10, "training episodes per seed of every algorithm (Table 4: "
                       "5000); a multiple of --envs")
    _add_set(p, "override a config field for every algorithm (repeatable; not algo, "
                "which --algos sets) (default: none)")
    p.add_argument("--policy", action="append", metavar="P",
                   help="an extra policy row next to the allocators (repeatable): learned, "
                   "run:DIR, random, heading (default: none)")
    _add_out(p, required=True, help="comparison directory (resumed if interrupted)",
             overwrite="replace a comparison with other settings")
    p.add_argument("--plan-width", type=int, default=32,
                   help="beam width of the best-plan yardstick for the optimality gap (0: none)")

    p = add("generalize", help="train on random scenarios; every learner and allocator "
            "on the same held-out scenarios and the paper scenario",
            description="Train every learner on random scenarios (a new one at every "
            "episode reset), then evaluate every learner and allocator on the same held-out "
            "random scenarios and on the paper scenario. Run the same command again to resume.")
    p.add_argument("--algos", nargs="+", default=["ddqn", "per", "ppo", "apaa"],
                   help="learners to train, in the paper's order")
    _add_training_size(p, 3, "training episodes per seed of every learner; a multiple of --envs")
    p.add_argument("--seed", type=int, default=0, metavar="K", help=SEED_HELP.split("; K")[0]
                   + "; K also draws the template of each size")
    p.add_argument("--heldout", type=int, default=1000, help="held-out random scenarios")
    p.add_argument("--plan-width", type=int, default=16,
                   help="beam width of the optimality-gap yardstick (0: no planner)")
    p.add_argument("--plan-scenarios", type=int, default=10,
                   help="held-out scenarios the planner solves for the gap")
    p.add_argument("--sizes", nargs="+", default=["3x5"],
                   help="scenario sizes AUVSxTARGETS, e.g. --sizes 2x3 3x5 8x12 (one table row each)")
    _add_set(p, "override a config field for every learner (repeatable; not algo or "
                "random_scenarios, which this command sets) (default: none)")
    p.add_argument("--policy", action="append", metavar="P",
                   help="an extra policy row (repeatable): learned or run:DIR; random, heading "
                   "and the allocators are always there (default: none)")
    _add_out(p, required=True, help="output directory (resumed if interrupted)",
             overwrite="replace results with other settings")

    p = add("orderings", help="which orderings of several compare runs survive: the same "
            "learners on other scenarios (e.g. eddy layouts), pair by pair",
            description="Read the compare_results.json of several `compare` runs of the same "
            "learners on different scenarios (the first is the reference) and write "
            "orderings.md and orderings.json: per metric each scenario's order, and every pair "
            "of learners as the reference orders it, with whether it holds on every scenario "
            "and in the paper's Table 10 (docs/results.md).")
    p.add_argument("--compare", nargs="+", required=True, metavar="NAME=DIR",
                   help="at least 2 compare runs: a name and the folder (or the "
                   "compare_results.json) of each, the reference first")
    _add_out(p, required=True, help="folder to write orderings.md and orderings.json",
             overwrite="replace existing orderings files")

    p = add("study", help="sweep one config field over several values, same seeds each; "
            "a table and a figure against the value",
            description="Train one learner for every value of one config field (--param, "
            "--values), S seeds vmapped per value, into DIR/<NAME>=<VALUE>/<algo>/; then "
            "write study.json, report.md and study.png with final TCR, task reward and "
            "convergence episode per value, beside the random policy and the best allocator "
            "on the same scenario (docs/studies.md). Run the same command again to resume.")
    p.add_argument("--algo", default="apaa", choices=list(ALGOS), help="the learner")
    p.add_argument("--param", required=True, metavar="NAME",
                   help="the config field to study, e.g. eta, tsm_size, lr")
    p.add_argument("--values", nargs="+", required=True, metavar="V",
                   help="at least 2 values of --param, each checked as --set NAME=V would be")
    _add_scenario_args(p, "fixed", SEED_HELP)
    _add_training_size(p, 5, "training episodes per seed of every value (Table 4: 5000); a "
                       "multiple of --envs")
    _add_set(p, "override a config field for every value (repeatable; not algo or "
                "the studied field) (default: none)")
    _add_out(p, required=True, help="study directory (resumed if interrupted)",
             overwrite="replace a study with other settings")

    p = add("evaluate", help="several policies on the same random scenarios (or one "
            "scenario): a table and a JSON of means with 95 %% intervals",
            description="Play every --policy on the same N random scenarios (or on one "
            "scenario) and write means with 95 % intervals clipped to what is possible.")
    p.add_argument("--policy", action="append", metavar="P",
                   help="a policy (repeatable): random, random-macro, heading, greedy, assign, "
                   "coalition, learned (the shipped generalist) or run:DIR (default: learned, "
                   "coalition, greedy, random-macro, random)")
    _add_search_budget(p)
    p.add_argument("--scenarios", type=int, default=1000, help="N random scenarios")
    p.add_argument("--scenario-seed", type=int, default=0, metavar="K",
                   help="K: scenario i is drawn from fold_in(PRNGKey(K), i)")
    p.add_argument("--auvs", type=int, default=3, help="N_u of the random scenarios (1..16)")
    p.add_argument("--targets", type=int, default=5, help="N_m of the random scenarios (1..24)")
    p.add_argument("--scenario", default=None,
                   help="'paper' or a scenario JSON file: evaluate on that one scenario instead "
                   "(default: random scenarios)")
    p.add_argument("--forecast-error", type=float, default=None, metavar="RMS",
                   help="every policy decides on a forecast: the truth plus a smooth random "
                   "error of RMS speed RMS [m/s], drawn per scenario; the truth still moves the "
                   "AUVs (docs/forecast.md) (default: a perfect forecast)")
    p.add_argument("--forecast-set", action="append", default=[], metavar="FIELD=VALUE",
                   help="another forecast error field (repeatable): correlation_length, "
                   "drift_speed, eddy_shift, strength_error, modes (docs/forecast.md)")
    p.add_argument("--forecast-seed", type=int, default=0, metavar="K",
                   help="K: scenario i's forecast error is drawn from a stream of PRNGKey(K)")
    _add_out(p, required=True, help="JSON file to write", overwrite="replace --out if it exists")

    p = add("plan", help="beam search over joint actions: the best plan found, replayable",
            description="Beam search over all 17^N_u joint actions per step on one scenario; "
            "writes the plan (replayable), its trajectory and metrics, and plan.png.")
    _add_scenario_args(p, "fixed", "seed K that draws a --scenario random")
    p.add_argument("--width", type=int, default=32, help="beam width W (top W kept per step)")
    p.add_argument("--objective", default="tcr", choices=["tcr", "task"],
                   help="maximise the team reward (tcr) or the task (completion) reward")
    _add_out(p, default=None, help="output directory (default: runs/plan-<time>)",
             overwrite="replace results already in --out")

    p = add("sweep", help="a seed sweep split over worker processes, one per core",
            description="Train --seeds S seeds of one learner split over worker processes "
            "(one per core), into one run directory in train's format (config.json, logs, "
            "checkpoints, curves) that eval and plot read. Resume with the same command and "
            "--resume.")
    p.add_argument("--algo", default="ddqn", choices=list(ALGOS), help="the learner")
    _add_scenario_args(p, "train", SEED_HELP)
    _add_training_size(p, 8)
    p.add_argument("--workers", type=int, default=2, help="worker processes (each pinned to a core)")
    _add_preset(p)
    _add_set(p, "override a config field (repeatable; not num_seeds or seed_offset, "
                "which the sweep sets) (default: none)")
    _add_out(p, required=True, help="sweep directory", overwrite="replace results already in --out")
    p.add_argument("--resume", action="store_true", help="continue the sweep in --out")
    p.add_argument("--runtime", choices=["processes", "distributed"], default="processes",
                   help="'processes': independent workers, logs merged; 'distributed': one "
                   "jax.distributed job with the seeds sharded over its processes")
    g = p.add_argument_group("one process of a distributed job (docs/scaling.md)")
    g.add_argument("--coordinator", default=None,
                   help="HOST:PORT of process 0 (default: none, the sweep starts its own)")
    g.add_argument("--num-processes", type=int, default=None,
                   help="processes of the job (default: none, the sweep starts --workers)")
    g.add_argument("--process-id", type=int, default=None,
                   help="this process's rank (default: none)")
    g.add_argument("--cluster", action="store_true",
                   help="let jax.distributed detect coordinator and ranks (SLURM, Open MPI)")

    p = add("eval", help="greedy evaluation of every seed of a run; picture of the best",
            description="Play each seed's greedy policy (eps = 0) once on the run's scenario; "
            "writes eval_summary.json, eval_best_trajectory.json and eval_best.png.")
    p.add_argument("--run", required=True, help="run directory written by train or sweep")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the eval files of an earlier eval of this run")

    p = add("plot", help="learning curves of a run (mean and band over seeds)",
            description="Redraw a run's learning curves: TCR, task reward, energy and "
            "collisions vs episode, mean over seeds with a band, greedy evaluations as points.")
    p.add_argument("--run", required=True, help="run directory written by train or sweep")
    p.add_argument("--window", type=int, default=50,
                   help="moving-average window in episodes (1..the run's episodes)")
    _add_out(p, help="image to write (default: learning_curves.png, or "
             "learning_curves-w<window>.png if that exists)",
             overwrite="replace the image if it exists")

    p = add("reproduce", help="re-run recorded seeds alone; bit-identical or by how much not",
            description="Re-run the config recorded in FILE for each chosen seed alone "
            "(seed_offset = s, one seed) and compare every logged number with the record: "
            "per seed, 'bit-identical' or the largest difference of the final levels and "
            "the last evaluation. Exit status 0 if all are bit-identical; 3 if some are not, "
            "on another setup, but all lie inside the recorded seeds' distribution; 1 if one "
            "is inconsistent (docs/reproducibility.md).")
    p.add_argument("file", metavar="FILE",
                   help="a compare_results.json, or a train/sweep run directory (or its "
                   "summary.json)")
    p.add_argument("--seeds", type=int, nargs="+", default=None, metavar="S",
                   help="global seed indices to re-run (default: every recorded seed)")
    p.add_argument("--algos", nargs="+", default=None,
                   help="recorded algorithms to re-run (default: all)")
    p.add_argument("--out", default=None,
                   help="folder for the re-runs, <algo>-seed<s> each (default: a temporary one)")

    p = add("rollout", help="one episode of any policy (an allocator, learned or run:DIR) "
            "and its picture",
            description="One episode of a policy on one scenario: trajectory.json, "
            "actions.json (replayable), scenario.json and rollout.png.")
    _add_search_budget(p)
    _add_scenario_args(p, "fixed", "random seed K of the policy and of a --scenario random")
    p.add_argument("--policy", default="greedy",
                   help="random, heading, greedy, assign, coalition, learned (the shipped "
                   "generalist) or run:DIR (a trained run)")
    _add_out(p, default=None, help="output directory (default: runs/rollout-<time>)",
             overwrite="replace results already in --out")

    p = add("replay", help="step a fixed action sequence and write the trajectory",
            description="Step a fixed action sequence on one scenario until done or until the "
            "actions run out; writes the trajectory JSON.")
    _add_scenario_args(p, "fixed", "seed K that draws a --scenario random")
    p.add_argument("--actions", required=True, help='JSON file {"actions": [[a_1, ..., a_Nu], ...]}')
    _add_out(p, required=True, help="trajectory JSON to write",
             overwrite="replace --out if it exists")
    return parser


COMMANDS = {
    "train": ("apaa_jax.cli.train_cmd", "run_train"),
    "eval": ("apaa_jax.cli.eval_cmd", "run_eval"),
    "plot": ("apaa_jax.cli.eval_cmd", "run_plot"),
    "compare": ("apaa_jax.cli.compare_cmd", "run_compare"),
    "sweep": ("apaa_jax.cli.sweep_cmd", "run_sweep"),
    "generalize": ("apaa_jax.cli.generalize_cmd", "run_generalize"),
    "study": ("apaa_jax.cli.study_cmd", "run_study"),
    "orderings": ("apaa_jax.cli.orderings_cmd", "run_orderings"),
    "evaluate": ("apaa_jax.cli.evaluate_cmd", "run_evaluate"),
    "plan": ("apaa_jax.cli.plan_cmd", "run_plan"),
    "rollout": ("apaa_jax.cli.rollout_cmd", "run_rollout"),
    "replay": ("apaa_jax.cli.rollout_cmd", "run_replay"),
    "reproduce": ("apaa_jax.cli.reproduce_cmd", "run_reproduce"),
}
"""Command -> (module, function); modules load lazily so ``--help`` stays quick."""


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)
    from apaa_jax.cli.options import explicit_options
    from apaa_jax.training import interrupt  # light: the heavy imports come under the guard

    if args.command is None:
        argv = list(MAIN_JOB)
        args = parser.parse_args(argv)
        print("main job: " + " ".join(MAIN_JOB))
    args._explicit = explicit_options(parser, argv)
    args._argv = argv
    if args.command in COMPUTES and args.command != "reproduce":
        # Before anything computes: XLA reads its flags when the backend starts.
        from apaa_jax.training.numerics import apply_profile, default_profile

        try:
            apply_profile(args.numerics or _resumed_profile(args) or default_profile())
        except ValueError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
    guard = interrupt.deferred() if args.command in LONG_COMMANDS else contextlib.nullcontext()
    try:
        with guard:
            return _dispatch(args)
    except KeyboardInterrupt as err:  # Interrupted (at a checkpoint) or a second Ctrl-C
        print(interrupted_line(args, err), file=sys.stderr, flush=True)
        return 130


def _resumed_profile(args) -> str | None:
    """The numerics profile recorded in the output folder a command resumes (a ``train`` or
    ``sweep`` run's ``config.json``, a finished comparison's ``compare_results.json``), so
    that a resumed run goes on computing as it started; ``None`` when there is none."""
    import json
    from pathlib import Path

    out = getattr(args, "out", None)
    if not out or getattr(args, "overwrite", False):
        return None
    for name in ("config.json", "compare_results.json"):
        path = Path(out) / name
        try:
            stored = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        profile = (stored.get("provenance") or {}).get("numerics") if isinstance(
            stored, dict) else None
        if profile not in (None, "custom"):
            return profile
    return None


def _dispatch(args) -> int:
    """Run the command; a usage or input error, or a missing extra, is one line on stderr
    and exit status 2."""
    from apaa_jax.env.extras import MissingExtra
    from apaa_jax.env.scenario_io import ScenarioError
    from apaa_jax.training.checkpoint import CheckpointError
    from apaa_jax.training.rundir import RunDirError

    module, function = COMMANDS[args.command]
    try:
        status = getattr(importlib.import_module(module), function)(args)
    except (UsageError, ScenarioError, CheckpointError, RunDirError, ValueError,
            MissingExtra) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return status if type(status) is int else 0  # reproduce: 1 when a seed differs


def interrupted_line(args, err: BaseException) -> str:
    """The one line printed on Ctrl-C: where the run stopped and the command that resumes it."""
    from apaa_jax.cli.options import command_line
    from apaa_jax.training import interrupt

    if args.command == "train" and args.out:
        again = ["train", "--out", str(args.out), "--resume"]
        again += ["--no-progress"] if args.no_progress else []
        if args.max_minutes is not None:
            again += ["--max-minutes", str(args.max_minutes)]
    else:
        again = [a for a in args._argv if a != "--overwrite"]  # it would not replace anything
        if args.command == "sweep" and "--resume" not in again:
            again.append("--resume")
    cmd = command_line(again)
    if isinstance(err, interrupt.Interrupted):
        return err.line(cmd)
    last = interrupt.last_safe_point()
    if last is None or args.command not in LONG_COMMANDS:
        return f"interrupted before the first checkpoint; run again with: {cmd}"
    return interrupt.Interrupted(*last).line(cmd)


def cli(argv: list[str] | None = None) -> int:
    """The entry point of ``python experiments/run.py`` and of the ``apaa`` console script:
    :func:`main` with the Agg backend, and a Ctrl-C before the command started."""
    try:
        # The CLI writes image files; only the entry point picks a backend (before matplotlib
        # loads, so that `--help` need not load it).
        if "matplotlib" in sys.modules:
            sys.modules["matplotlib"].use("Agg")
        else:
            os.environ["MPLBACKEND"] = "Agg"
        return main(argv)
    except KeyboardInterrupt:  # before the command started: nothing to resume
        print("interrupted before the command started; nothing was written", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(cli())
