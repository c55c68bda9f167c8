#!/usr/bin/env python3
"""The one command line of apaa_jax.

    python experiments/run.py                      # the main job: a short training run
    python experiments/run.py train --algo ddqn --scenario paper --episodes 5000 --seeds 5 --out DIR
    python experiments/run.py eval --run DIR
    python experiments/run.py plot --run DIR
    python experiments/run.py rollout --scenario paper --policy greedy --out DIR
    python experiments/run.py replay --scenario S.json --actions A.json --out T.json

Run any command with ``--help`` for its options.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

if __package__ in (None, ""):
    # Run as a script: make the repository root importable for ``experiments.*``.
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from experiments.common import UsageError  # noqa: E402

MAIN_JOB = ["train", "--algo", "apaa", "--scenario", "paper", "--episodes", "5000", "--seeds", "1"]
"""What ``python experiments/run.py`` runs with no command: a short run on the paper scenario."""


def _add_scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="paper",
                   help="'paper' (Tables 6-8), 'random' (Sec. 6.1, drawn from --seed; train draws "
                   "a new one every episode) or a JSON file")
    p.add_argument("--seed", type=int, default=0, help="random seed (policy and random scenario)")
    p.add_argument("--auvs", type=int, default=3, help="N_u of a random scenario (1..16)")
    p.add_argument("--targets", type=int, default=5, help="N_m of a random scenario (1..24)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="run.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command")

    from apaa_jax.training.config import ALGOS, describe_fields

    p = sub.add_parser(
        "train", help="train a learner (seeds vmapped) into a run directory",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="config fields for --set NAME=VALUE (defaults from SPEC sections 7-10):\n"
        + describe_fields(),
    )
    p.add_argument("--algo", default="ddqn", choices=list(ALGOS))
    _add_scenario_args(p)
    p.add_argument("--episodes", type=int, default=5000, help="episodes per seed (Table 4)")
    p.add_argument("--envs", type=int, default=1, help="E: episodes side by side per iteration")
    p.add_argument("--seeds", type=int, default=1, help="S: independent runs in one program")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override a config field (repeatable), e.g. --set gamma=0.95")
    p.add_argument("--out", default=None, help="run directory (default: runs/<algo>-<time>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--overwrite", action="store_true", help="replace the run in --out")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--preset", default=None,
                   help="named config overrides applied before --set: 'generalist' trains the "
                   "size-agnostic attention policy on random scenarios (docs/generalization.md)")
    p.add_argument("--max-minutes", type=float, default=None,
                   help="network=attention: stop after the chunk that passes this wall time "
                   "and keep what was trained (--resume continues)")

    p = sub.add_parser("compare", help="train DDQN, PER, PPO-Clip and APAA; Figs. 7-10, Tables 9-10")
    _add_scenario_args(p)
    p.add_argument("--algos", nargs="+", default=["ddqn", "per", "ppo", "apaa"])
    p.add_argument("--episodes", type=int, default=5000)
    p.add_argument("--envs", type=int, default=1)
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override a config field for every algorithm (repeatable)")
    p.add_argument("--policy", action="append", metavar="P",
                   help="an extra policy row next to the allocators (repeatable): learned, "
                   "run:DIR, random, heading")
    p.add_argument("--out", required=True, help="comparison directory (resumed if interrupted)")
    p.add_argument("--overwrite", action="store_true", help="replace a comparison with other settings")
    p.add_argument("--plan-width", type=int, default=32,
                   help="beam width of the best-plan yardstick for the optimality gap (0: none)")
    p.add_argument("--no-progress", action="store_true")

    p = sub.add_parser("generalize", help="train on random scenarios; every learner and allocator "
                       "on the same held-out scenarios and the paper scenario")
    p.add_argument("--algos", nargs="+", default=["ddqn", "per", "ppo", "apaa"])
    p.add_argument("--episodes", type=int, default=5000)
    p.add_argument("--envs", type=int, default=1)
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--seed", type=int, default=0, help="base training seed")
    p.add_argument("--heldout", type=int, default=1000, help="held-out random scenarios")
    p.add_argument("--plan-width", type=int, default=16,
                   help="beam width of the optimality-gap yardstick (0: no planner)")
    p.add_argument("--plan-scenarios", type=int, default=10,
                   help="held-out scenarios the planner solves for the gap")
    p.add_argument("--sizes", nargs="+", default=["3x5"],
                   help="scenario sizes AUVSxTARGETS, e.g. 2x3 3x5 8x12 (one table row each)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override a config field for every learner (repeatable)")
    p.add_argument("--policy", action="append", metavar="P",
                   help="an extra policy row (repeatable): learned or run:DIR; random, heading "
                   "and the allocators are always there")
    p.add_argument("--out", required=True, help="output directory (resumed if interrupted)")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--no-progress", action="store_true")

    p = sub.add_parser("evaluate", help="several policies on the same random scenarios (or one "
                       "scenario): a table and a JSON of means with 95 %% intervals")
    p.add_argument("--policy", action="append", metavar="P",
                   help="a policy (repeatable): random, heading, greedy, assign, coalition, "
                   "learned (the shipped generalist) or run:DIR (default: learned, coalition, "
                   "greedy, random)")
    p.add_argument("--scenarios", type=int, default=1000, help="N random scenarios")
    p.add_argument("--scenario-seed", type=int, default=0,
                   help="K: scenario i is drawn from fold_in(PRNGKey(K), i)")
    p.add_argument("--auvs", type=int, default=3, help="N_u of the random scenarios (1..16)")
    p.add_argument("--targets", type=int, default=5, help="N_m of the random scenarios (1..24)")
    p.add_argument("--scenario", default=None,
                   help="'paper' or a scenario JSON file: evaluate on that one scenario instead")
    p.add_argument("--out", required=True, help="JSON file to write")
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists")

    p = sub.add_parser("plan", help="beam search over joint actions: the best plan found, replayable")
    _add_scenario_args(p)
    p.add_argument("--width", type=int, default=32, help="beam width W (top W kept per step)")
    p.add_argument("--objective", default="tcr", choices=["tcr", "task"],
                   help="maximise the team reward or the task (completion) reward")
    p.add_argument("--out", default=None, help="output directory (default: runs/plan-<time>)")
    p.add_argument("--overwrite", action="store_true")

    p = sub.add_parser("sweep", help="a seed sweep split over worker processes, one per core")
    p.add_argument("--algo", default="ddqn", choices=list(ALGOS))
    _add_scenario_args(p)
    p.add_argument("--episodes", type=int, default=5000)
    p.add_argument("--envs", type=int, default=1)
    p.add_argument("--seeds", type=int, default=8)
    p.add_argument("--workers", type=int, default=2, help="worker processes (each pinned to a core)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE")
    p.add_argument("--out", required=True)
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--runtime", choices=["processes", "distributed"], default="processes",
                   help="'processes': independent workers, logs merged; 'distributed': one "
                   "jax.distributed job with the seeds sharded over its processes")
    g = p.add_argument_group("one process of a distributed job (docs/scaling.md)")
    g.add_argument("--coordinator", default=None, help="HOST:PORT of process 0")
    g.add_argument("--num-processes", type=int, default=None)
    g.add_argument("--process-id", type=int, default=None)
    g.add_argument("--cluster", action="store_true",
                   help="let jax.distributed detect coordinator and ranks (SLURM, Open MPI)")
    g.add_argument("--resume", action="store_true", help="continue the run in --out")
    g.add_argument("--no-progress", action="store_true")

    p = sub.add_parser("eval", help="greedy evaluation of every seed of a run; picture of the best")
    p.add_argument("--run", required=True, help="run directory written by train")

    p = sub.add_parser("plot", help="learning curves of a run (mean and band over seeds)")
    p.add_argument("--run", required=True, help="run directory written by train")
    p.add_argument("--window", type=int, default=50, help="moving-average window in episodes")

    p = sub.add_parser("rollout", help="run a non-learning policy for one episode and draw it")
    _add_scenario_args(p)
    p.add_argument("--policy", default="greedy",
                   help="random, heading, greedy, assign, coalition, learned (the shipped "
                   "generalist) or run:DIR (a trained run)")
    p.add_argument("--out", default=None, help="output directory (default: runs/rollout-<time>)")
    p.add_argument("--overwrite", action="store_true", help="replace results already in --out")

    p = sub.add_parser("replay", help="step a fixed action sequence and write the trajectory")
    _add_scenario_args(p)
    p.add_argument("--actions", required=True, help='JSON file {"actions": [[a_1, ..., a_Nu], ...]}')
    p.add_argument("--out", required=True, help="trajectory JSON to write")
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    return parser


COMMANDS = {
    "train": ("experiments.train_cmd", "run_train"),
    "eval": ("experiments.train_cmd", "run_eval"),
    "plot": ("experiments.train_cmd", "run_plot"),
    "compare": ("experiments.compare_cmd", "run_compare"),
    "sweep": ("experiments.sweep_cmd", "run_sweep"),
    "generalize": ("experiments.generalize_cmd", "run_generalize"),
    "evaluate": ("experiments.evaluate_cmd", "run_evaluate"),
    "plan": ("experiments.plan_cmd", "run_plan"),
    "rollout": ("experiments.rollout_cmd", "run_rollout"),
    "replay": ("experiments.rollout_cmd", "run_replay"),
}
"""Command -> (module, function); modules load lazily so ``--help`` stays quick."""


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from apaa_jax.env.scenario_io import ScenarioError
    from apaa_jax.training.checkpoint import CheckpointError
    from apaa_jax.training.loop import RunDirError

    if args.command is None:
        args = build_parser().parse_args(MAIN_JOB)
        print("main job: " + " ".join(MAIN_JOB))
    module, function = COMMANDS[args.command]
    try:
        getattr(importlib.import_module(module), function)(args)
    except (UsageError, ScenarioError, CheckpointError, RunDirError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
