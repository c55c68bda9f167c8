#!/usr/bin/env python3
"""The one command line of apaa_jax.

    python experiments/run.py                      # the main job on defaults
    python experiments/run.py rollout --scenario paper --policy greedy --out DIR
    python experiments/run.py replay --scenario S.json --actions A.json --out T.json

Run any command with ``--help`` for its options.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

if __package__ in (None, ""):
    # Run as a script: make the repository root importable for ``experiments.*``.
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from experiments.common import UsageError  # noqa: E402


def _add_scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="paper",
                   help="'paper' (Tables 6-8), 'random' (Sec. 6.1, drawn from --seed) or a JSON file")
    p.add_argument("--seed", type=int, default=0, help="random seed (policy and random scenario)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="run.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command")

    p = sub.add_parser("rollout", help="run a non-learning policy for one episode and draw it")
    _add_scenario_args(p)
    p.add_argument("--policy", default="greedy", choices=["random", "greedy"])
    p.add_argument("--out", default=None, help="output directory (default: runs/rollout-<time>)")
    p.add_argument("--overwrite", action="store_true", help="replace results already in --out")

    p = sub.add_parser("replay", help="step a fixed action sequence and write the trajectory")
    _add_scenario_args(p)
    p.add_argument("--actions", required=True, help='JSON file {"actions": [[a_1, ..., a_Nu], ...]}')
    p.add_argument("--out", required=True, help="trajectory JSON to write")
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from apaa_jax.env.scenario_io import ScenarioError

    try:
        if args.command in (None, "rollout"):
            from experiments.rollout_cmd import run_rollout

            if args.command is None:
                args = build_parser().parse_args(["rollout"])
            run_rollout(args)
        elif args.command == "replay":
            from experiments.rollout_cmd import run_replay

            run_replay(args)
    except (UsageError, ScenarioError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
