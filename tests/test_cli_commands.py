"""Fast tests of the command line's wiring (``apaa_jax/cli/run.py`` and the ``*_cmd`` modules,
``suite.py``, ``make_current_file.py``): the real parser's options (defaults, types, choices,
help texts), the help formatter, ``main``'s dispatch, exit statuses and the Ctrl-C line, each
command's refusals before anything is written, the settings records, and each command's
calls into the workflows with those workflows replaced by recorders (no training, no
evaluation, no plots). ``make_current_file`` writes a real NetCDF file of a 5x5 grid.
Expected values are written out by hand from the commands' documented behaviour."""

from __future__ import annotations

import argparse
import json
import math
import sys
import textwrap
import types
from pathlib import Path
from types import SimpleNamespace as NS

import numpy as np
import pytest

from apaa_jax.cli import (
    compare_cmd,
    eval_cmd,
    evaluate_cmd,
    generalize_cmd,
    options,
    orderings_cmd,
    plan_cmd,
    reproduce_cmd,
    rollout_cmd,
    run,
    study_cmd,
    suite,
    sweep_cmd,
    train_cmd,
)
from apaa_jax.cli import make_current_file as mcf
from apaa_jax.cli.common import UsageError
from apaa_jax.training import interrupt

ROOT = Path(__file__).resolve().parent.parent


def _args(argv):
    """``argv`` parsed by the real parser, with the typed options recorded as ``main`` does."""
    parser = run.build_parser()
    args = parser.parse_args(argv)
    args._explicit = options.explicit_options(parser, argv)
    args._argv = list(argv)
    return args


def _subparsers():
    action = next(a for a in run.build_parser()._actions if a.dest == "command")  # noqa: SLF001
    return action


def _refusal(fn, *a, **k) -> str:
    with pytest.raises(UsageError) as err:
        fn(*a, **k)
    return str(err.value)


class Calls:
    """A recorder: ``calls.fn(name, result)`` is a function that logs its arguments."""

    def __init__(self):
        self.log = []

    def fn(self, name, result=None):
        def record(*a, **k):
            self.log.append((name, a, k))
            return result(*a, **k) if callable(result) else result
        return record

    def named(self, name):
        return [(a, k) for n, a, k in self.log if n == name]


# ------------------------------------------------------------------ the parser, option by option

SUB_HELP = {
    'train': 'train a learner (seeds vmapped) into a run directory',
    'compare': 'train DDQN, PER, PPO-Clip and APAA; Figs. 7-10, Tables 9-10',
    'generalize': 'train on random scenarios; every learner and allocator on the same held-out scenarios and the paper scenario',
    'orderings': 'which orderings of several compare runs survive: the same learners on other scenarios (e.g. eddy layouts), pair by pair',
    'study': 'sweep one config field over several values, same seeds each; a table and a figure against the value',
    'evaluate': 'several policies on the same random scenarios (or one scenario): a table and a JSON of means with 95 %% intervals',
    'plan': 'beam search over joint actions: the best plan found, replayable',
    'sweep': 'a seed sweep split over worker processes, one per core',
    'eval': 'greedy evaluation of every seed of a run; picture of the best',
    'plot': 'learning curves of a run (mean and band over seeds)',
    'reproduce': 're-run recorded seeds alone; bit-identical or by how much not',
    'rollout': 'one episode of any policy (an allocator, learned or run:DIR) and its picture',
    'replay': 'step a fixed action sequence and write the trajectory',
}
DESCRIPTIONS = {
    'train': 'Train one learner, S seeds vmapped in one program, into a run directory. Resume an\ninterrupted run with only: train --out DIR --resume',
    'compare': "Train every algorithm of --algos with the same settings on one scenario, then write the\npaper's Figs. 7-10 and Tables 9-10 with intervals over seeds, the allocators and the\nbest plan. Run the same command again to resume.",
    'generalize': 'Train every learner on random scenarios (a new one at every episode reset), then\nevaluate every learner and allocator on the same held-out random scenarios and on the\npaper scenario. Run the same command again to resume.',
    'orderings': "Read the compare_results.json of several `compare` runs of the same learners on\ndifferent scenarios (the first is the reference) and write orderings.md and\norderings.json: per metric each scenario's order, and every pair of learners as the\nreference orders it, with whether it holds on every scenario and in the paper's Table 10\n(docs/results.md).",
    'study': 'Train one learner for every value of one config field (--param, --values), S seeds\nvmapped per value, into DIR/<NAME>=<VALUE>/<algo>/; then write study.json, report.md and\nstudy.png with final TCR, task reward and convergence episode per value, beside the\nrandom policy and the best allocator on the same scenario (docs/studies.md). Run the\nsame command again to resume.',
    'evaluate': 'Play every --policy on the same N random scenarios (or on one scenario) and write means\nwith 95 % intervals clipped to what is possible.',
    'plan': 'Beam search over all 17^N_u joint actions per step on one scenario; writes the plan\n(replayable), its trajectory and metrics, and plan.png.',
    'sweep': "Train --seeds S seeds of one learner split over worker processes (one per core), into\none run directory in train's format (config.json, logs, checkpoints, curves) that eval\nand plot read. Resume with the same command and --resume.",
    'eval': "Play each seed's greedy policy (eps = 0) once on the run's scenario; writes\neval_summary.json, eval_best_trajectory.json and eval_best.png.",
    'plot': "Redraw a run's learning curves: TCR, task reward, energy and collisions vs episode, mean\nover seeds with a band, greedy evaluations as points.",
    'reproduce': "Re-run the config recorded in FILE for each chosen seed alone (seed_offset = s, one\nseed) and compare every logged number with the record: per seed, 'bit-identical' or the\nlargest difference of the final levels and the last evaluation. Exit status 0 if all are\nbit-identical; 3 if some are not, on another setup, but all lie inside the recorded\nseeds' distribution; 1 if one is inconsistent (docs/reproducibility.md).",
    'rollout': 'One episode of a policy on one scenario: trajectory.json, actions.json (replayable),\nscenario.json and rollout.png.',
    'replay': 'Step a fixed action sequence on one scenario until done or until the actions run out;\nwrites the trajectory JSON.',
}
OPTIONS = {
    'train': [
        ('--algo', 'store', 'ddqn', None, ['ddqn', 'per', 'ppo', 'apaa'], None, None, False,
         'the learner'),
        ('--scenario', 'store', 'paper', None, None, None, None, False,
         "'paper' (Tables 6-8), 'paper-eddies-K' (its eddies redrawn, layout K >= 1, docs/currents.md), 'random' (a new random scenario at every episode reset, Sec. 6.1; --auvs/--targets size it) or a scenario JSON file"),
        ('--seed', 'store', 0, int, None, None, 'K', False,
         'base random seed K of the training runs: seed s of the --seeds S runs uses fold_in(PRNGKey(K), s); K also draws the scenario of --scenario random'),
        ('--auvs', 'store', 3, int, None, None, None, False,
         'N_u of a random scenario (1..16)'),
        ('--targets', 'store', 5, int, None, None, None, False,
         'N_m of a random scenario (1..24)'),
        ('--episodes', 'store', 5000, int, None, None, None, False,
         'training episodes per seed (Table 4: 5000); a multiple of --envs'),
        ('--envs', 'store', 1, int, None, None, 'E', False,
         "E: episodes played side by side per iteration (1 = the paper's Algorithm 1)"),
        ('--seeds', 'store', 1, int, None, None, 'S', False,
         'S: how many independent training runs (seeds 0..S-1 from --seed), vmapped in one program'),
        ('--set', 'append', None, None, None, None, 'NAME=VALUE', False,
         'override a config field (repeatable), e.g. --set gamma=0.95; with --resume, --set episodes=N extends the run (default: none)'),
        ('--config', 'store', None, None, None, None, 'FILE', False,
         'a TOML (.toml) or JSON (.json) table of config fields, e.g. lr = 0.002; checked like --set, and a field it sets may not be set again by a flag or --set (default: none)'),
        ('--log', 'store', 'none', None, ['none', 'tensorboard'], None, None, False,
         "also write TensorBoard event files of the logged numbers under <out>/tensorboard/seed_<s>/ (needs the 'tensorboard' extra); may change on --resume"),
        ('--out', 'store', None, None, None, None, None, False,
         'run directory (default: runs/<algo>-<time>)'),
        ('--overwrite', 'true', False, None, None, 0, None, False,
         'replace the run in --out'),
        ('--resume', 'true', False, None, None, 0, None, False,
         'continue the run in --out from its last checkpoint, with the settings of its config.json (flags given again must match)'),
        ('--preset', 'store', None, None, None, None, None, False,
         "named config overrides applied before --set: 'generalist' trains the size-agnostic attention policy on random scenarios (docs/generalization.md); also 'generalist-ddqn', 'generalist-apaa' (default: none)"),
        ('--max-minutes', 'store', None, float, None, None, None, False,
         'stop after the chunk that passes this wall time and keep what was trained (checkpoint and logs); --resume continues (default: no limit)'),
    ],
    'compare': [
        ('--scenario', 'store', 'paper', None, None, None, None, False,
         "'paper' (Tables 6-8), 'paper-eddies-K' (its eddies redrawn, layout K >= 1, docs/currents.md), 'random' (one random scenario, Sec. 6.1, drawn from --seed; --auvs/--targets size it) or a scenario JSON file"),
        ('--seed', 'store', 0, int, None, None, 'K', False,
         'base random seed K of the training runs: seed s of the --seeds S runs uses fold_in(PRNGKey(K), s); K also draws the scenario of --scenario random'),
        ('--auvs', 'store', 3, int, None, None, None, False,
         'N_u of a random scenario (1..16)'),
        ('--targets', 'store', 5, int, None, None, None, False,
         'N_m of a random scenario (1..24)'),
        ('--algos', 'store', ['ddqn', 'per', 'ppo', 'apaa'], None, None, '+', None, False,
         "algorithms to train, in the paper's order"),
        ('--episodes', 'store', 5000, int, None, None, None, False,
         'training episodes per seed of every algorithm (Table 4: 5000); a multiple of --envs'),
        ('--envs', 'store', 1, int, None, None, 'E', False,
         "E: episodes played side by side per iteration (1 = the paper's Algorithm 1)"),
        ('--seeds', 'store', 10, int, None, None, 'S', False,
         'S: how many independent training runs (seeds 0..S-1 from --seed), vmapped in one program'),
        ('--set', 'append', None, None, None, None, 'NAME=VALUE', False,
         'override a config field for every algorithm (repeatable; not algo, which --algos sets) (default: none)'),
        ('--policy', 'append', None, None, None, None, 'P', False,
         'an extra policy row next to the allocators (repeatable): learned, run:DIR, random, heading (default: none)'),
        ('--out', 'store', None, None, None, None, None, True,
         'comparison directory (resumed if interrupted)'),
        ('--overwrite', 'true', False, None, None, 0, None, False,
         'replace a comparison with other settings'),
        ('--plan-width', 'store', 32, int, None, None, None, False,
         'beam width of the best-plan yardstick for the optimality gap (0: none)'),
    ],
    'generalize': [
        ('--algos', 'store', ['ddqn', 'per', 'ppo', 'apaa'], None, None, '+', None, False,
         "learners to train, in the paper's order"),
        ('--episodes', 'store', 5000, int, None, None, None, False,
         'training episodes per seed of every learner; a multiple of --envs'),
        ('--envs', 'store', 1, int, None, None, 'E', False,
         "E: episodes played side by side per iteration (1 = the paper's Algorithm 1)"),
        ('--seeds', 'store', 3, int, None, None, 'S', False,
         'S: how many independent training runs (seeds 0..S-1 from --seed), vmapped in one program'),
        ('--seed', 'store', 0, int, None, None, 'K', False,
         'base random seed K of the training runs: seed s of the --seeds S runs uses fold_in(PRNGKey(K), s); K also draws the template of each size'),
        ('--heldout', 'store', 1000, int, None, None, None, False,
         'held-out random scenarios'),
        ('--plan-width', 'store', 16, int, None, None, None, False,
         'beam width of the optimality-gap yardstick (0: no planner)'),
        ('--plan-scenarios', 'store', 10, int, None, None, None, False,
         'held-out scenarios the planner solves for the gap'),
        ('--sizes', 'store', ['3x5'], None, None, '+', None, False,
         'scenario sizes AUVSxTARGETS, e.g. --sizes 2x3 3x5 8x12 (one table row each)'),
        ('--set', 'append', None, None, None, None, 'NAME=VALUE', False,
         'override a config field for every learner (repeatable; not algo or random_scenarios, which this command sets) (default: none)'),
        ('--policy', 'append', None, None, None, None, 'P', False,
         'an extra policy row (repeatable): learned or run:DIR; random, heading and the allocators are always there (default: none)'),
        ('--out', 'store', None, None, None, None, None, True,
         'output directory (resumed if interrupted)'),
        ('--overwrite', 'true', False, None, None, 0, None, False,
         'replace results with other settings'),
    ],
    'orderings': [
        ('--compare', 'store', None, None, None, '+', 'NAME=DIR', True,
         'at least 2 compare runs: a name and the folder (or the compare_results.json) of each, the reference first'),
        ('--out', 'store', None, None, None, None, None, True,
         'folder to write orderings.md and orderings.json'),
        ('--overwrite', 'true', False, None, None, 0, None, False,
         'replace existing orderings files'),
    ],
    'study': [
        ('--algo', 'store', 'apaa', None, ['ddqn', 'per', 'ppo', 'apaa'], None, None, False,
         'the learner'),
        ('--param', 'store', None, None, None, None, 'NAME', True,
         'the config field to study, e.g. eta, tsm_size, lr'),
        ('--values', 'store', None, None, None, '+', 'V', True,
         'at least 2 values of --param, each checked as --set NAME=V would be'),
        ('--scenario', 'store', 'paper', None, None, None, None, False,
         "'paper' (Tables 6-8), 'paper-eddies-K' (its eddies redrawn, layout K >= 1, docs/currents.md), 'random' (one random scenario, Sec. 6.1, drawn from --seed; --auvs/--targets size it) or a scenario JSON file"),
        ('--seed', 'store', 0, int, None, None, 'K', False,
         'base random seed K of the training runs: seed s of the --seeds S runs uses fold_in(PRNGKey(K), s); K also draws the scenario of --scenario random'),
        ('--auvs', 'store', 3, int, None, None, None, False,
         'N_u of a random scenario (1..16)'),
        ('--targets', 'store', 5, int, None, None, None, False,
         'N_m of a random scenario (1..24)'),
        ('--episodes', 'store', 5000, int, None, None, None, False,
         'training episodes per seed of every value (Table 4: 5000); a multiple of --envs'),
        ('--envs', 'store', 1, int, None, None, 'E', False,
         "E: episodes played side by side per iteration (1 = the paper's Algorithm 1)"),
        ('--seeds', 'store', 5, int, None, None, 'S', False,
         'S: how many independent training runs (seeds 0..S-1 from --seed), vmapped in one program'),
        ('--set', 'append', None, None, None, None, 'NAME=VALUE', False,
         'override a config field for every value (repeatable; not algo or the studied field) (default: none)'),
        ('--out', 'store', None, None, None, None, None, True,
         'study directory (resumed if interrupted)'),
        ('--overwrite', 'true', False, None, None, 0, None, False,
         'replace a study with other settings'),
    ],
    'evaluate': [
        ('--policy', 'append', None, None, None, None, 'P', False,
         'a policy (repeatable): random, random-macro, heading, greedy, assign, coalition, learned (the shipped generalist) or run:DIR (default: learned, coalition, greedy, random-macro, random)'),
        ('--search-budget', 'store', None, int, None, None, 'K', False,
         "learned-search: the network's K best choices tried per AUV at every decision, each scored by a rollout of the network (default: 3)"),
        ('--scenarios', 'store', 1000, int, None, None, None, False,
         'N random scenarios'),
        ('--scenario-seed', 'store', 0, int, None, None, 'K', False,
         'K: scenario i is drawn from fold_in(PRNGKey(K), i)'),
        ('--auvs', 'store', 3, int, None, None, None, False,
         'N_u of the random scenarios (1..16)'),
        ('--targets', 'store', 5, int, None, None, None, False,
         'N_m of the random scenarios (1..24)'),
        ('--scenario', 'store', None, None, None, None, None, False,
         "'paper' or a scenario JSON file: evaluate on that one scenario instead (default: random scenarios)"),
        ('--forecast-error', 'store', None, float, None, None, 'RMS', False,
         'every policy decides on a forecast: the truth plus a smooth random error of RMS speed RMS [m/s], drawn per scenario; the truth still moves the AUVs (docs/forecast.md) (default: a perfect forecast)'),
        ('--forecast-set', 'append', [], None, None, None, 'FIELD=VALUE', False,
         'another forecast error field (repeatable): correlation_length, drift_speed, eddy_shift, strength_error, modes (docs/forecast.md)'),
        ('--forecast-seed', 'store', 0, int, None, None, 'K', False,
         "K: scenario i's forecast error is drawn from a stream of PRNGKey(K)"),
        ('--out', 'store', None, None, None, None, None, True,
         'JSON file to write'),
        ('--overwrite', 'true', False, None, None, 0, None, False,
         'replace --out if it exists'),
    ],
    'plan': [
        ('--scenario', 'store', 'paper', None, None, None, None, False,
         "'paper' (Tables 6-8), 'paper-eddies-K' (its eddies redrawn, layout K >= 1, docs/currents.md), 'random' (one random scenario, Sec. 6.1, drawn from --seed; --auvs/--targets size it) or a scenario JSON file"),
        ('--seed', 'store', 0, int, None, None, 'K', False,
         'seed K that draws a --scenario random'),
        ('--auvs', 'store', 3, int, None, None, None, False,
         'N_u of a random scenario (1..16)'),
        ('--targets', 'store', 5, int, None, None, None, False,
         'N_m of a random scenario (1..24)'),
        ('--width', 'store', 32, int, None, None, None, False,
         'beam width W (top W kept per step)'),
        ('--objective', 'store', 'tcr', None, ['tcr', 'task'], None, None, False,
         'maximise the team reward (tcr) or the task (completion) reward'),
        ('--out', 'store', None, None, None, None, None, False,
         'output directory (default: runs/plan-<time>)'),
        ('--overwrite', 'true', False, None, None, 0, None, False,
         'replace results already in --out'),
    ],
    'sweep': [
        ('--algo', 'store', 'ddqn', None, ['ddqn', 'per', 'ppo', 'apaa'], None, None, False,
         'the learner'),
        ('--scenario', 'store', 'paper', None, None, None, None, False,
         "'paper' (Tables 6-8), 'paper-eddies-K' (its eddies redrawn, layout K >= 1, docs/currents.md), 'random' (a new random scenario at every episode reset, Sec. 6.1; --auvs/--targets size it) or a scenario JSON file"),
        ('--seed', 'store', 0, int, None, None, 'K', False,
         'base random seed K of the training runs: seed s of the --seeds S runs uses fold_in(PRNGKey(K), s); K also draws the scenario of --scenario random'),
        ('--auvs', 'store', 3, int, None, None, None, False,
         'N_u of a random scenario (1..16)'),
        ('--targets', 'store', 5, int, None, None, None, False,
         'N_m of a random scenario (1..24)'),
        ('--episodes', 'store', 5000, int, None, None, None, False,
         'training episodes per seed (Table 4: 5000); a multiple of --envs'),
        ('--envs', 'store', 1, int, None, None, 'E', False,
         "E: episodes played side by side per iteration (1 = the paper's Algorithm 1)"),
        ('--seeds', 'store', 8, int, None, None, 'S', False,
         'S: how many independent training runs (seeds 0..S-1 from --seed), vmapped in one program'),
        ('--workers', 'store', 2, int, None, None, None, False,
         'worker processes (each pinned to a core)'),
        ('--preset', 'store', None, None, None, None, None, False,
         "named config overrides applied before --set: 'generalist' trains the size-agnostic attention policy on random scenarios (docs/generalization.md); also 'generalist-ddqn', 'generalist-apaa' (default: none)"),
        ('--set', 'append', None, None, None, None, 'NAME=VALUE', False,
         'override a config field (repeatable; not num_seeds or seed_offset, which the sweep sets) (default: none)'),
        ('--out', 'store', None, None, None, None, None, True,
         'sweep directory'),
        ('--overwrite', 'true', False, None, None, 0, None, False,
         'replace results already in --out'),
        ('--resume', 'true', False, None, None, 0, None, False,
         'continue the sweep in --out'),
        ('--runtime', 'store', 'processes', None, ['processes', 'distributed'], None, None, False,
         "'processes': independent workers, logs merged; 'distributed': one jax.distributed job with the seeds sharded over its processes"),
        ('--coordinator', 'store', None, None, None, None, None, False,
         'HOST:PORT of process 0 (default: none, the sweep starts its own)'),
        ('--num-processes', 'store', None, int, None, None, None, False,
         'processes of the job (default: none, the sweep starts --workers)'),
        ('--process-id', 'store', None, int, None, None, None, False,
         "this process's rank (default: none)"),
        ('--cluster', 'true', False, None, None, 0, None, False,
         'let jax.distributed detect coordinator and ranks (SLURM, Open MPI)'),
    ],
    'eval': [
        ('--run', 'store', None, None, None, None, None, True,
         'run directory written by train or sweep'),
        ('--overwrite', 'true', False, None, None, 0, None, False,
         'replace the eval files of an earlier eval of this run'),
    ],
    'plot': [
        ('--run', 'store', None, None, None, None, None, True,
         'run directory written by train or sweep'),
        ('--window', 'store', 50, int, None, None, None, False,
         "moving-average window in episodes (1..the run's episodes)"),
        ('--out', 'store', None, None, None, None, None, False,
         'image to write (default: learning_curves.png, or learning_curves-w<window>.png if that exists)'),
        ('--overwrite', 'true', False, None, None, 0, None, False,
         'replace the image if it exists'),
    ],
    'reproduce': [
        ('file', 'store', None, None, None, None, 'FILE', True,
         'a compare_results.json, or a train/sweep run directory (or its summary.json)'),
        ('--seeds', 'store', None, int, None, '+', 'S', False,
         'global seed indices to re-run (default: every recorded seed)'),
        ('--algos', 'store', None, None, None, '+', None, False,
         'recorded algorithms to re-run (default: all)'),
        ('--out', 'store', None, None, None, None, None, False,
         'folder for the re-runs, <algo>-seed<s> each (default: a temporary one)'),
    ],
    'rollout': [
        ('--search-budget', 'store', None, int, None, None, 'K', False,
         "learned-search: the network's K best choices tried per AUV at every decision, each scored by a rollout of the network (default: 3)"),
        ('--scenario', 'store', 'paper', None, None, None, None, False,
         "'paper' (Tables 6-8), 'paper-eddies-K' (its eddies redrawn, layout K >= 1, docs/currents.md), 'random' (one random scenario, Sec. 6.1, drawn from --seed; --auvs/--targets size it) or a scenario JSON file"),
        ('--seed', 'store', 0, int, None, None, 'K', False,
         'random seed K of the policy and of a --scenario random'),
        ('--auvs', 'store', 3, int, None, None, None, False,
         'N_u of a random scenario (1..16)'),
        ('--targets', 'store', 5, int, None, None, None, False,
         'N_m of a random scenario (1..24)'),
        ('--policy', 'store', 'greedy', None, None, None, None, False,
         'random, heading, greedy, assign, coalition, learned (the shipped generalist) or run:DIR (a trained run)'),
        ('--out', 'store', None, None, None, None, None, False,
         'output directory (default: runs/rollout-<time>)'),
        ('--overwrite', 'true', False, None, None, 0, None, False,
         'replace results already in --out'),
    ],
    'replay': [
        ('--scenario', 'store', 'paper', None, None, None, None, False,
         "'paper' (Tables 6-8), 'paper-eddies-K' (its eddies redrawn, layout K >= 1, docs/currents.md), 'random' (one random scenario, Sec. 6.1, drawn from --seed; --auvs/--targets size it) or a scenario JSON file"),
        ('--seed', 'store', 0, int, None, None, 'K', False,
         'seed K that draws a --scenario random'),
        ('--auvs', 'store', 3, int, None, None, None, False,
         'N_u of a random scenario (1..16)'),
        ('--targets', 'store', 5, int, None, None, None, False,
         'N_m of a random scenario (1..24)'),
        ('--actions', 'store', None, None, None, None, None, True,
         'JSON file {"actions": [[a_1, ..., a_Nu], ...]}'),
        ('--out', 'store', None, None, None, None, None, True,
         'trajectory JSON to write'),
        ('--overwrite', 'true', False, None, None, 0, None, False,
         'replace --out if it exists'),
    ],
}
PROGRESS = ['train', 'compare', 'generalize', 'study', 'evaluate', 'plan', 'sweep', 'eval', 'reproduce']
NUMERICS = ['train', 'compare', 'generalize', 'orderings', 'study', 'evaluate', 'plan', 'sweep', 'eval', 'reproduce', 'rollout', 'replay']

KINDS = {"store": argparse._StoreAction, "true": argparse._StoreTrueAction,  # noqa: SLF001
         "append": argparse._AppendAction}  # noqa: SLF001


@pytest.mark.parametrize("command", list(OPTIONS))
def test_every_option_of_every_command_has_its_default_type_choices_and_help(command):
    sp = _subparsers().choices[command]
    got = []
    for a in sp._actions:  # noqa: SLF001
        if a.dest in ("help", "no_progress", "numerics"):
            continue
        opt = a.option_strings[0] if a.option_strings else a.dest
        assert isinstance(a, KINDS[dict((o[0], o[1]) for o in OPTIONS[command])[opt]]), opt
        assert len(a.option_strings) <= 1, opt
        got.append((opt, next(k for k, c in KINDS.items() if type(a) is c), a.default, a.type,
                    a.choices, a.nargs, a.metavar, a.required, a.help))
    assert got == OPTIONS[command]


def test_the_commands_their_one_line_helps_and_descriptions():
    action = _subparsers()
    assert list(action.choices) == list(SUB_HELP)
    assert {a.dest: a.help for a in action._choices_actions} == SUB_HELP  # noqa: SLF001
    for name, sp in action.choices.items():
        assert sp.description == DESCRIPTIONS[name], name
        assert all(len(line) <= 88 for line in sp.description.split("\n"))
        assert sp.formatter_class is run.HelpFormatter
        assert sp.prog.endswith(" " + name)
    # The description is the text filled to 88 columns: one more column joins these lines.
    assert DESCRIPTIONS["train"] == textwrap.fill(
        "Train one learner, S seeds vmapped in one program, into a run directory. Resume an "
        "interrupted run with only: train --out DIR --resume", 88)


def test_progress_and_numerics_belong_to_the_commands_that_show_and_compute():
    action = _subparsers()
    for name, sp in action.choices.items():
        dests = {a.dest: a for a in sp._actions}  # noqa: SLF001
        assert ("no_progress" in dests) == (name in PROGRESS), name
        assert ("numerics" in dests) == (name in NUMERICS), name
        if name in PROGRESS:
            a = dests["no_progress"]
            assert a.option_strings == ["--no-progress"] and a.default is False
            assert a.help == "no progress bar or line (the printed results stay)"
        if name in NUMERICS:
            a = dests["numerics"]
            assert a.option_strings == ["--numerics"] and a.default is None
            assert a.choices == ["native", "portable"]
            assert a.help == (
                "the XLA flags to compute under: 'native' (XLA's choices for this CPU, the "
                "fastest) or 'portable' (AVX2 at most, no YNNPACK/XNNPACK fusions, one thread: "
                "compiled alike on every x86-64 CPU with AVX2; docs/reproducibility.md) (default: "
                "the profile of the run or record being resumed or reproduced, else $APAA_NUMERICS, "
                "else native)")
    assert run.COMPUTES == ("train", "compare", "generalize", "study", "plan", "sweep", "eval",
                            "reproduce", "evaluate", "rollout", "replay", "orderings")
    assert run.SHOWS_PROGRESS == ("train", "compare", "generalize", "study", "plan", "sweep",
                                  "eval", "reproduce", "evaluate")


def test_the_top_parser_and_the_train_epilog():
    parser = run.build_parser()
    assert parser.description == run.__doc__
    assert parser.formatter_class is run.HelpFormatter
    from apaa_jax.training.config import describe_fields

    train = _subparsers().choices["train"]
    assert train.epilog == ("config fields for --set NAME=VALUE (name = default: meaning):\n"
                            + describe_fields())
    assert all(sp.epilog is None for n, sp in _subparsers().choices.items() if n != "train")
    # The sweep's distributed options stand in their own group.
    sweep = _subparsers().choices["sweep"]
    group = next(g for g in sweep._action_groups  # noqa: SLF001
                 if g.title == "one process of a distributed job (docs/scaling.md)")
    assert [a.dest for a in group._group_actions] == [  # noqa: SLF001
        "coordinator", "num_processes", "process_id", "cluster"]


def test_parsing_gives_the_typed_values():
    a = _args(["train", "--seed", "7", "--auvs", "4", "--targets", "6", "--episodes", "20",
               "--envs", "2", "--seeds", "3", "--set", "lr=0.1", "--set", "gamma=0.9",
               "--max-minutes", "1.5", "--numerics", "portable", "--no-progress"])
    assert (a.seed, a.auvs, a.targets, a.episodes, a.envs, a.seeds) == (7, 4, 6, 20, 2, 3)
    assert a.set == ["lr=0.1", "gamma=0.9"] and a.max_minutes == 1.5
    assert a.numerics == "portable" and a.no_progress is True
    a = _args(["reproduce", "F.json", "--seeds", "0", "2"])
    assert a.file == "F.json" and a.seeds == [0, 2]
    a = _args(["evaluate", "--out", "o.json", "--forecast-set", "modes=2", "--forecast-set",
               "eddy_shift=3", "--search-budget", "4", "--forecast-error", "0.25"])
    assert a.forecast_set == ["modes=2", "eddy_shift=3"] and a.search_budget == 4
    assert a.forecast_error == 0.25
    assert _args(["evaluate", "--out", "o"]).forecast_set == []


@pytest.mark.parametrize("argv, message", [
    (["train", "--algo", "sac"], "argument --algo: invalid choice: 'sac'"),
    (["train", "--seed", "x"], "argument --seed: invalid int value: 'x'"),
    (["train", "--log", "wandb"], "argument --log: invalid choice: 'wandb'"),
    (["plan", "--objective", "energy"], "argument --objective: invalid choice: 'energy'"),
    (["compare"], "the following arguments are required: --out"),
    (["study", "--out", "d", "--values", "1", "2"], "the following arguments are required: --param"),
    (["orderings", "--out", "d"], "the following arguments are required: --compare"),
    (["replay", "--out", "t.json"], "the following arguments are required: --actions"),
    (["eval"], "the following arguments are required: --run"),
    (["reproduce"], "the following arguments are required: FILE"),
    (["sweep", "--out", "d", "--runtime", "mpi"], "argument --runtime: invalid choice: 'mpi'"),
    (["train", "--numerics", "fast"], "argument --numerics: invalid choice: 'fast'"),
    (["plot", "--run", "r", "--window", "1.5"], "argument --window: invalid int value: '1.5'"),
])
def test_bad_arguments_exit_2_with_argparse_s_message(argv, message, capsys):
    with pytest.raises(SystemExit) as err:
        run.build_parser().parse_args(argv)
    assert err.value.code == 2
    assert message in capsys.readouterr().err


# ------------------------------------------------------------------ the help formatter

def _help_string(**kw):
    p = argparse.ArgumentParser(formatter_class=run.HelpFormatter)
    required = kw.pop("force_required", None)
    action = p.add_argument(*kw.pop("flags", ["--x"]), **kw)
    if required is not None:
        action.required = required
    return run.HelpFormatter("prog")._get_help_string(action)  # noqa: SLF001


def test_the_help_formatter_adds_the_default_unless_stated_required_or_suppressed():
    assert _help_string(default=3, help="three") == "three (default: 3)"
    assert _help_string(default=None) == " (default: None)"
    assert _help_string(default=[1, "b"], help="a list") == "a list (default: 1 b)"
    assert _help_string(default="5%", help="p") == "p (default: 5%%)"
    assert _help_string(default=2, help="x (default: two)") == "x (default: two)"
    assert _help_string(default=argparse.SUPPRESS, help="s") == "s"
    assert _help_string(required=True, help="needed") == "needed (required)"
    assert _help_string(flags=["pos"], help="a positional") == "a positional (required)"
    assert _help_string(flags=["pos"], help="a positional", force_required=False) == "a positional"
    assert _help_string(flags=["pos"], nargs="?", default="d", help="o") == "o (default: d)"
    assert _help_string(flags=["pos"], nargs="*", default=["a", "b"], help="z") == "z (default: a b)"
    assert _help_string(flags=["pos"], nargs="+", help="many", force_required=False) == "many"


def test_help_text_shows_the_defaults_in_full_lines(capsys):
    with pytest.raises(SystemExit):
        run.build_parser().parse_args(["plan", "--help"])
    lines = [line.strip() for line in capsys.readouterr().out.split("\n")]
    assert "--width WIDTH         beam width W (top W kept per step) (default: 32)" in lines
    assert "--overwrite           replace results already in --out (default: False)" in lines


# ------------------------------------------------------------------ main and its dispatch

@pytest.fixture
def fake_numerics(monkeypatch):
    from apaa_jax.training import numerics

    calls = Calls()
    monkeypatch.setattr(numerics, "apply_profile", calls.fn("apply"))
    monkeypatch.setattr(numerics, "default_profile", lambda: "the-default")
    return calls


def test_no_command_runs_the_main_job(monkeypatch, capsys, fake_numerics):
    seen = []
    monkeypatch.setattr(train_cmd, "run_train", lambda args: seen.append(args) or "result")
    assert run.main([]) == 0
    (args,) = seen
    assert capsys.readouterr().out == (
        "main job: train --algo apaa --scenario paper --episodes 5000 --seeds 1\n")
    assert args.command == "train" and args.algo == "apaa" and args.seeds == 1
    assert args._argv == ["train", "--algo", "apaa", "--scenario", "paper", "--episodes",
                          "5000", "--seeds", "1"]
    assert args._explicit == {"algo", "scenario", "episodes", "seeds"}
    assert fake_numerics.named("apply") == [(("the-default",), {})]


def test_main_hands_the_parsed_options_to_the_command_and_returns_its_int_status(
        monkeypatch, fake_numerics):
    seen = []
    monkeypatch.setattr(eval_cmd, "run_eval", lambda args: seen.append(args) or 7)
    assert run.main(["eval", "--run", "R", "--numerics", "portable"]) == 7
    assert seen[0].run == "R" and seen[0]._explicit == {"run", "numerics"}
    assert seen[0]._argv == ["eval", "--run", "R", "--numerics", "portable"]
    assert fake_numerics.named("apply") == [(("portable",), {})]
    # A status that is not exactly an int (a result, True) is success.
    monkeypatch.setattr(eval_cmd, "run_eval", lambda args: True)
    assert run.main(["eval", "--run", "R"]) == 0
    assert fake_numerics.named("apply")[-1] == (("the-default",), {})


def test_plot_and_reproduce_apply_no_profile_in_main(monkeypatch, fake_numerics):
    monkeypatch.setattr(eval_cmd, "run_plot", lambda args: None)
    monkeypatch.setattr(reproduce_cmd, "run_reproduce", lambda args: 1)
    assert run.main(["plot", "--run", "R"]) == 0
    assert run.main(["reproduce", "F"]) == 1
    assert fake_numerics.named("apply") == []


def test_a_bad_profile_is_exit_2_before_the_command(monkeypatch, capsys):
    from apaa_jax.training import numerics

    def refuse(name):
        raise ValueError(f"no profile {name}")

    monkeypatch.setattr(numerics, "apply_profile", refuse)
    monkeypatch.setattr(eval_cmd, "run_eval", lambda args: pytest.fail("ran"))
    assert run.main(["eval", "--run", "R", "--numerics", "native"]) == 2
    assert capsys.readouterr().err == "error: no profile native\n"


@pytest.mark.parametrize("error", [
    UsageError("bad option"), ValueError("bad option"),
    __import__("apaa_jax.env.scenario_io", fromlist=["x"]).ScenarioError("bad option"),
    __import__("apaa_jax.training.checkpoint", fromlist=["x"]).CheckpointError("bad option"),
    __import__("apaa_jax.training.rundir", fromlist=["x"]).RunDirError("bad option"),
])
def test_a_usage_or_input_error_is_one_line_and_exit_2(error, monkeypatch, capsys, fake_numerics):
    def fail(args):
        raise error

    monkeypatch.setattr(eval_cmd, "run_eval", fail)
    assert run.main(["eval", "--run", "R"]) == 2
    assert capsys.readouterr().err == "error: bad option\n"


def test_a_missing_extra_is_exit_2(monkeypatch, capsys, fake_numerics):
    from apaa_jax.env.extras import MissingExtra

    err = MissingExtra("ocean", "xarray", "reading grids")

    def fail(args):
        raise err

    monkeypatch.setattr(eval_cmd, "run_eval", fail)
    assert run.main(["eval", "--run", "R"]) == 2
    assert capsys.readouterr().err == f"error: {err}\n"


def test_every_command_dispatches_to_its_function():
    assert run.COMMANDS == {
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
    assert set(run.COMMANDS) == set(_subparsers().choices)


def test_long_commands_run_with_sigint_deferred(monkeypatch, fake_numerics):
    depth = {}
    monkeypatch.setattr(train_cmd, "run_train",
                        lambda args: depth.setdefault("train", interrupt._STATE["depth"]))
    monkeypatch.setattr(eval_cmd, "run_eval",
                        lambda args: depth.setdefault("eval", interrupt._STATE["depth"]))
    run.main(["train", "--out", "x"])
    run.main(["eval", "--run", "x"])
    assert depth == {"train": 1, "eval": 0}
    assert run.LONG_COMMANDS == ("train", "compare", "sweep", "generalize", "study")


def test_ctrl_c_prints_the_resume_line_and_exits_130(monkeypatch, capsys, fake_numerics):
    monkeypatch.setattr(options, "command_line", lambda argv: "CMD " + " ".join(argv))

    def stop(args):
        raise interrupt.Interrupted(3, 10)

    monkeypatch.setattr(train_cmd, "run_train", stop)
    assert run.main(["train", "--out", "D"]) == 130
    assert capsys.readouterr().err == (
        "interrupted at episode 3 of 10; resume with: CMD train --out D --resume\n")


# ------------------------------------------------------------------ the resumed profile

def test_the_resumed_profile_is_the_out_folder_s_record(tmp_path):
    ns = lambda **k: NS(**{"out": str(tmp_path), "overwrite": False, **k})
    assert run._resumed_profile(ns()) is None  # nothing there
    assert run._resumed_profile(NS()) is None  # no --out at all
    (tmp_path / "compare_results.json").write_text(json.dumps({"provenance": {"numerics": "portable"}}))
    assert run._resumed_profile(ns()) == "portable"
    assert run._resumed_profile(ns(overwrite=True)) is None
    assert run._resumed_profile(ns(out=None)) is None
    # config.json first; a "custom" or missing profile there passes on to the next file.
    (tmp_path / "config.json").write_text(json.dumps({"provenance": {"numerics": "native"}}))
    assert run._resumed_profile(ns()) == "native"
    (tmp_path / "config.json").write_text(json.dumps({"provenance": {"numerics": "custom"}}))
    assert run._resumed_profile(ns()) == "portable"
    (tmp_path / "config.json").write_text("[1, 2]")
    assert run._resumed_profile(ns()) == "portable"
    (tmp_path / "config.json").write_text("{not json")
    assert run._resumed_profile(ns()) == "portable"
    (tmp_path / "compare_results.json").write_text(json.dumps({"provenance": None}))
    assert run._resumed_profile(ns()) is None


def test_main_resumes_under_the_recorded_profile(tmp_path, monkeypatch, fake_numerics):
    (tmp_path / "config.json").write_text(json.dumps({"provenance": {"numerics": "portable"}}))
    monkeypatch.setattr(train_cmd, "run_train", lambda args: None)
    run.main(["train", "--out", str(tmp_path), "--resume"])
    assert fake_numerics.named("apply") == [(("portable",), {})]


# ------------------------------------------------------------------ the Ctrl-C line

@pytest.fixture
def plain_command_line(monkeypatch):
    monkeypatch.setattr(options, "command_line", lambda argv: " ".join(argv))
    monkeypatch.setitem(interrupt._STATE, "last", None)


def test_a_stopped_train_resumes_from_out_with_its_progress_and_time_flags(plain_command_line):
    args = NS(command="train", out="D", no_progress=True, max_minutes=2.5, _argv=["x"])
    err = interrupt.Interrupted(4, 9, where="here")
    assert run.interrupted_line(args, err) == (
        "interrupted at episode 4 of 9 (here); resume with: "
        "train --out D --resume --no-progress --max-minutes 2.5")
    args = NS(command="train", out="D", no_progress=False, max_minutes=None, _argv=["x"])
    assert run.interrupted_line(args, err).endswith("resume with: train --out D --resume")


def test_other_commands_repeat_their_argv_without_overwrite(plain_command_line):
    err = interrupt.Interrupted(1, 2)
    args = NS(command="compare", out="D", _argv=["compare", "--out", "D", "--overwrite"])
    assert run.interrupted_line(args, err) == (
        "interrupted at episode 1 of 2; resume with: compare --out D")
    args = NS(command="sweep", out="D", _argv=["sweep", "--out", "D", "--overwrite"])
    assert run.interrupted_line(args, err).endswith("resume with: sweep --out D --resume")
    args = NS(command="sweep", out="D", _argv=["sweep", "--resume", "--out", "D"])
    assert run.interrupted_line(args, err).endswith("resume with: sweep --resume --out D")
    # A train without --out (its folder not yet named) repeats its argv too.
    args = NS(command="train", out=None, _argv=["train", "--seeds", "2"])
    assert run.interrupted_line(args, err).endswith("resume with: train --seeds 2")


def test_a_plain_ctrl_c_names_the_last_checkpoint_of_a_long_command(plain_command_line):
    args = NS(command="study", out="D", _argv=["study", "--out", "D"])
    assert run.interrupted_line(args, KeyboardInterrupt()) == (
        "interrupted before the first checkpoint; run again with: study --out D")
    interrupt.note(5, 8, "iteration", "w")
    assert run.interrupted_line(args, KeyboardInterrupt()) == (
        "interrupted at iteration 5 of 8 (w); resume with: study --out D")
    args = NS(command="evaluate", out="o", _argv=["evaluate", "--out", "o"])
    assert run.interrupted_line(args, KeyboardInterrupt()) == (
        "interrupted before the first checkpoint; run again with: evaluate --out o")


def test_cli_picks_the_agg_backend_and_passes_argv(monkeypatch, capsys):
    seen = []
    monkeypatch.setattr(run, "main", lambda argv: seen.append(argv) or 5)
    monkeypatch.delitem(sys.modules, "matplotlib", raising=False)
    monkeypatch.delenv("MPLBACKEND", raising=False)
    assert run.cli(["eval"]) == 5 and seen == [["eval"]]
    import os

    assert os.environ["MPLBACKEND"] == "Agg"
    used = []
    monkeypatch.setitem(sys.modules, "matplotlib", NS(use=used.append))
    monkeypatch.delenv("MPLBACKEND")
    assert run.cli(["x"]) == 5 and used == ["Agg"] and "MPLBACKEND" not in os.environ

    def interrupted(argv):
        raise KeyboardInterrupt

    monkeypatch.setattr(run, "main", interrupted)
    assert run.cli([]) == 130
    assert capsys.readouterr().err == (
        "interrupted before the command started; nothing was written\n")


# ------------------------------------------------------------------ suite: the results folder

def test_prepare_creates_resumes_and_refuses_other_settings(tmp_path):
    out = tmp_path / "c"
    suite.prepare(out, {"seed": 0, "episodes": 10}, overwrite=False)
    assert (out / "compare.json").read_text() == '{\n "seed": 0,\n "episodes": 10\n}'
    (out / "ddqn").mkdir()
    suite.prepare(out, {"seed": 0, "episodes": 10}, overwrite=False)  # the same: resumed
    assert (out / "ddqn").is_dir()
    assert _refusal(suite.prepare, out, {"seed": 1, "episodes": 20, "algos": ["x"]}, False) == (
        f"'{out}' holds a compare run with other settings (algos, episodes, seed); pass "
        "--overwrite to replace it, or the same settings to resume it")
    assert json.loads((out / "compare.json").read_text()) == {"seed": 0, "episodes": 10}
    suite.prepare(out, {"seed": 1, "episodes": 10}, overwrite=True)  # replaced
    assert sorted(p.name for p in out.iterdir()) == ["compare.json"]
    assert json.loads((out / "compare.json").read_text()) == {"seed": 1, "episodes": 10}
    # The same settings with --overwrite: kept, as a resume.
    (out / "ddqn").mkdir()
    suite.prepare(out, {"seed": 1, "episodes": 10}, overwrite=True)
    assert (out / "ddqn").is_dir()


def test_prepare_names_the_recorded_command_and_its_own_record(tmp_path):
    out = tmp_path / "s"
    suite.prepare(out, {"command": "study", "seed": 0}, False, record_name="study_settings.json")
    assert sorted(p.name for p in out.iterdir()) == ["study_settings.json"]
    assert _refusal(suite.prepare, out, {"command": "study", "seed": 2}, False,
                    record_name="study_settings.json") == (
        f"'{out}' holds a study run with other settings (seed); pass --overwrite to replace "
        "it, or the same settings to resume it")


def test_prepare_refuses_a_folder_of_other_results_unless_overwrite(tmp_path):
    out = tmp_path / "d" / "e"
    out.mkdir(parents=True)
    suite.prepare(out, {"a": 1}, False)  # empty: fine
    other = tmp_path / "o"
    other.mkdir()
    (other / "x.txt").write_text("x")
    assert _refusal(suite.prepare, other, {"a": 1}, False) == (
        f"'{other}' already holds results; pass --overwrite to replace them")
    assert sorted(p.name for p in other.iterdir()) == ["x.txt"]
    suite.prepare(other, {"a": 1}, True)
    assert sorted(p.name for p in other.iterdir()) == ["compare.json"]
    new = tmp_path / "n1" / "n2"
    suite.prepare(new, {"a": 2}, True)
    assert json.loads((new / "compare.json").read_text()) == {"a": 2}


class FakeCheckpointer:
    made = []

    def __init__(self, path, keep):
        self.made.append((path, keep))
        self.closed = False

    def latest_step(self):
        return self.step

    def close(self):
        self.made.append("closed")


@pytest.mark.parametrize("step", [None, 40])
def test_train_one_resumes_a_checkpointed_run_and_restarts_one_without(step, tmp_path,
                                                                       monkeypatch):
    from apaa_jax.training import checkpoint

    calls = Calls()
    FakeCheckpointer.made = []
    FakeCheckpointer.step = step
    monkeypatch.setattr(checkpoint, "Checkpointer", FakeCheckpointer)
    monkeypatch.setattr(suite, "config_for", calls.fn("config", NS(keep_checkpoints=3)))
    monkeypatch.setattr(suite, "train_and_report", calls.fn("train", "RESULT"))
    args = NS(no_progress=True)
    assert suite._train_one("ppo", args, "P", tmp_path, "L", True, {"o": 1}) == "RESULT"
    assert FakeCheckpointer.made == []  # no run yet: nothing to resume
    assert calls.named("train")[-1] == (
        (NS(keep_checkpoints=3), "P", tmp_path / "ppo", "L"),
        {"resume": False, "progress": False, "quiet": True})
    assert calls.named("config") == [(("ppo", args, {"o": 1}, True), {})]
    (tmp_path / "ppo").mkdir()
    (tmp_path / "ppo" / "config.json").write_text("{}")
    suite._train_one("ppo", NS(no_progress=False), "P", tmp_path, "L", False, {})
    assert FakeCheckpointer.made == [(tmp_path / "ppo" / "checkpoints", 3), "closed"]
    assert calls.named("train")[-1][1] == {"resume": step is not None, "progress": True,
                                           "quiet": True}
    assert (tmp_path / "ppo").exists() == (step is not None)


def test_train_all_prints_each_learner_and_names_where_a_ctrl_c_stopped(monkeypatch, capsys):
    done = NS(summary={"wall_s": 12.34, "compile_s": 0.56})

    def one(algo, args, params, out, label, random_scenarios, owned):
        if algo == "stop":
            raise interrupt.Interrupted(1, 2)
        return done

    monkeypatch.setattr(suite, "_train_one", one)
    args = NS(seeds=2, episodes=10)
    assert suite.train_all(["ddqn"], args, "P", Path("o"), "L", {}, where="3x5 ") == {"ddqn": done}
    assert capsys.readouterr().out.split("\n") == [
        "[3x5 ddqn] training 2 seeds x 10 episodes ...",
        "[3x5 ddqn] done in 12.3 s (compile 0.6 s)", ""]
    with pytest.raises(interrupt.Interrupted) as err:
        suite.train_all(["ddqn", "stop"], NS(seeds=1, episodes=5), "P", Path("o"), "L", {})
    assert err.value.where == "stop, algorithm 2 of 2"
    assert capsys.readouterr().out.split("\n")[0] == "[ddqn] training 1 seed x 5 episodes ..."


def test_checkpoint_here_stops_only_when_asked(monkeypatch):
    monkeypatch.setitem(interrupt._STATE, "requested", False)
    suite.checkpoint_here(NS(episodes=30), "the report is not written")
    monkeypatch.setitem(interrupt._STATE, "requested", True)
    with pytest.raises(interrupt.Interrupted) as err:
        suite.checkpoint_here(NS(episodes=30), "the report is not written")
    assert err.value.line("C") == (
        "interrupted at episode 30 of 30 (training done; the report is not written); "
        "resume with: C")


def test_config_for_is_the_command_s_train_config():
    args = _args(["compare", "--out", "x", "--episodes", "12", "--envs", "3", "--seeds", "2"])
    config = suite.config_for("per", args, compare_cmd.OWNED)
    assert (config.algo, config.paper.episodes, config.num_envs, config.num_seeds) == (
        "per", 12, 3, 2)
    assert config.get("random_scenarios") is False
    assert suite.config_for("per", args, compare_cmd.OWNED, random_scenarios=True).get(
        "random_scenarios") is True


# ------------------------------------------------------------------ compare

def test_compare_settings_record():
    args = _args(["compare", "--out", "x", "--algos", "apaa", "ddqn", "--seed", "3",
                  "--episodes", "20", "--envs", "2", "--seeds", "4", "--set", "lr=0.1",
                  "--plan-width", "8"])
    assert compare_cmd._settings(args) == {
        "scenario": "paper", "seed": 3, "episodes": 20, "envs": 2, "seeds": 4,
        "algos": ["apaa", "ddqn"], "set": ["lr=0.1"], "plan_width": 8}
    assert compare_cmd._settings(_args(["compare", "--out", "x"]))["set"] == []
    assert compare_cmd.OWNED == {"algo": "--algos"}


@pytest.mark.parametrize("extra, message", [
    (["--algos", "sac"], "--algos must name some of ['ddqn', 'per', 'ppo', 'apaa'], got ['sac']"),
    (["--algos", "ddqn", "sac"],
     "--algos must name some of ['ddqn', 'per', 'ppo', 'apaa'], got ['ddqn', 'sac']"),
    (["--set", "algo=ppo"], "conflicting options: --set algo=ppo conflicts with --algos, which "
                            "sets 'algo' for this command"),
    (["--episodes", "7", "--envs", "2"], None),
    (["--policy", "nonsense"], None),
    (["--scenario", "paper", "--auvs", "4"],
     "--auvs and --targets size a random scenario; use --scenario random"),
])
def test_compare_refuses_before_anything_is_written(extra, message, tmp_path, no_training):
    out = tmp_path / "c"
    text = _refusal(compare_cmd.run_compare, _args(["compare", "--out", str(out), *extra]))
    if message is not None:
        assert text == message
    assert not out.exists()


@pytest.fixture
def no_training(monkeypatch):
    """A refusal that did not happen fails at once instead of training for real."""
    def trained(*a, **k):
        raise AssertionError("trained")

    for module in (compare_cmd, generalize_cmd, study_cmd):
        monkeypatch.setattr(module, "train_all", trained)


def test_compare_refuses_algorithms_this_build_lacks(tmp_path, monkeypatch, no_training):
    monkeypatch.setattr(compare_cmd, "ALGOS", {"ddqn": None, "per": None})
    args = _args(["compare", "--out", str(tmp_path / "c"), "--algos", "apaa", "ppo", "ddqn"])
    assert _refusal(compare_cmd.run_compare, args) == (
        "algorithms ['ppo', 'apaa'] are not available in this build (have ['ddqn', 'per'])")


def _fake_compare(monkeypatch, tmp_path, algos, timeline=True):
    calls = Calls()
    m = compare_cmd
    params = NS(num_auvs=3, num_targets=5)
    monkeypatch.setattr(m, "ALLOCATORS", ("greedy", "assign"))
    monkeypatch.setattr(m, "config_for", calls.fn("config_for"))
    monkeypatch.setattr(m, "scenario_from_args", calls.fn("scenario", params))
    monkeypatch.setattr(m, "policies_from_specs", calls.fn("policies", {}))
    results = {a: NS(name=a, summary={"timeline": {"episode": [1, 2], "wall_s": [0.5, 1.0]}
                                      if timeline or a != "apaa" else None})
               for a in algos}
    monkeypatch.setattr(m, "train_all", calls.fn("train_all", results))
    bounds = {"tcr": "Btcr", "task_reward": "Btask", "energy_used": "Benergy",
              "collisions": "Bcoll"}
    monkeypatch.setattr(m, "metric_bounds", calls.fn("bounds", bounds))
    curves = {"tcr": {a: (f"ep-{a}", f"v-{a}") for a in algos}, "task_reward": "Ctask",
              "energy_used": "Cen", "collisions": "Ccol"}
    stats = {"windows": {"smoothing_episodes": 7, "final_episodes": 4}, "table9": "T9",
             "table10": {a: {"task_reward": {"mean": 10.0 + i}} for i, a in enumerate(algos)},
             "convergence": "CONV", "best_algo": algos[-1], "best_final_tcr": 9.0,
             "eval_tcr": {a: 1.0 + i for i, a in enumerate(algos)}}
    monkeypatch.setattr(m, "report", NS(
        compare_statistics=calls.fn("stats", lambda r, b: {**stats, "curves": curves}),
        plan_gaps=calls.fn("plan_gaps", {"terms": "PLAN-TERMS", "gap": 1}),
        amendment_statistics=calls.fn("amend", lambda ev, b: {"amend": ev["best_seed"]}),
        term_statistics=calls.fn("terms", "TERMS"),
        render_report=calls.fn("render", "REPORT TEXT")))
    monkeypatch.setattr(m, "_apaa_tables", calls.fn("tables", {"T": 1}))
    monkeypatch.setattr(m, "checkpoint_here", calls.fn("checkpoint"))
    monkeypatch.setattr(m, "plot_comparison", calls.fn("plot"))
    monkeypatch.setattr(m, "plot_trajectories", calls.fn("trajectories"))
    monkeypatch.setattr(m, "smoothing_label", lambda w: f"SL{w}")
    monkeypatch.setattr(m, "method_for", lambda n: f"M{n}")
    monkeypatch.setattr(m, "describe", lambda method, n: f"D({method},{n})")
    monkeypatch.setattr(m, "wall_at", lambda ep, e, w: ("wall", ep, tuple(e), tuple(w)))
    monkeypatch.setattr(m, "jax", NS(jit=lambda f: f, random=NS(PRNGKey=lambda k: ("key", k))))
    monkeypatch.setattr(m, "reward_terms", lambda p, actions: ("terms", p is params, actions))
    monkeypatch.setattr(m, "policy_from_spec", lambda name: ("pol", name))
    task = {"greedy": 1.0, "assign": 3.0, "heading": 5.0}

    def play(key, p, policy):
        calls.log.append(("play", (key, p, policy), {}))
        name = policy[1]
        return ("s0", name), NS(metrics={"task_reward": task[name], "of": name}), NS(
            actions=f"A-{name}")

    monkeypatch.setattr(m, "play", play)
    monkeypatch.setattr(m, "metrics_to_dict", lambda metrics: dict(metrics))
    monkeypatch.setattr(m, "trajectory_to_dict",
                        lambda s0, traj, final: {"metrics": {"traj": s0[1], "f": final.metrics["of"]},
                                                 "actions": traj.actions})
    from apaa_jax.planning import gaps

    monkeypatch.setattr(gaps, "yardstick", calls.fn("yardstick", "YS"))

    def greedy(result, **kw):
        calls.log.append(("greedy", (result.name,), kw))
        ev = {"trajectory": {"metrics": f"M-{result.name}"}, "best_seed": 1}
        if result.name == "apaa":
            ev.update(plain_trajectory={"metrics": "PM"}, plain_best_seed=0)
        return ev

    monkeypatch.setattr(m, "greedy_evaluation", greedy)
    monkeypatch.setattr(m, "write_evaluation", calls.fn("write_eval"))
    monkeypatch.setattr(m, "short_metrics", lambda metrics: f"short({metrics})")
    monkeypatch.setattr(m, "provenance", lambda: {"prov": 1})
    monkeypatch.setattr(m, "run_record", lambda r, final: f"rec-{r.name}-{final}")
    monkeypatch.setattr(m, "write_json", calls.fn("write_json"))
    return calls, params, results, bounds, curves


def test_compare_wires_training_figures_allocators_plan_and_report(tmp_path, monkeypatch, capsys):
    calls, params, results, bounds, curves = _fake_compare(monkeypatch, tmp_path, ["ddqn", "apaa"])
    out = tmp_path / "c"
    argv = ["compare", "--algos", "apaa", "ddqn", "--seeds", "2", "--episodes", "10",
            "--out", str(out), "--policy", "heading", "--plan-width", "4"]
    args = _args(argv)
    result = compare_cmd.run_compare(args)
    assert [a for a, _ in calls.named("config_for")] == [("ddqn", args, {"algo": "--algos"}),
                                                        ("apaa", args, {"algo": "--algos"})]
    assert calls.named("scenario") == [((args,), {})]
    assert calls.named("policies") == [((["heading"],), {"sizes": [(3, 5)]})]
    assert json.loads((out / "compare.json").read_text()) == compare_cmd._settings(args)
    assert calls.named("train_all") == [((["ddqn", "apaa"], args, params, out, "paper",
                                          {"algo": "--algos"}), {})]
    assert calls.named("bounds") == [((params,), {})]
    assert calls.named("stats") == [((results, bounds), {})]
    assert [a[1] for a, _ in calls.named("checkpoint")] == [
        "the figures are not drawn", "the allocators and the plan are not evaluated",
        "Fig. 10 is not drawn", "Tables 1-2 are not written"]
    assert all(a[0] is args for a, _ in calls.named("checkpoint"))
    caption = ("on 'paper': mean over 2 seeds of the SL7 of the training episodes; band: "
               "D(M2,2), clipped to the possible range")
    plots = calls.named("plot")
    assert plots[:3] == [
        (([("team cumulative reward", curves["tcr"], "Btcr")], out / "fig7_tcr.png"),
         {"window": 7, "title": f"Fig. 7: team cumulative reward {caption}"}),
        (([("task reward", "Ctask", "Btask")], out / "fig8_task_reward.png"),
         {"window": 7, "title": f"Fig. 8: task reward {caption}"}),
        (([("(a) energy used [J]", "Cen", "Benergy"), ("(b) collisions", "Ccol", "Bcoll")],
          out / "fig9_energy_collisions.png"),
         {"window": 7, "title": f"Fig. 9: energy and collisions {caption}"})]
    wall = {a: (("wall", f"ep-{a}", (1, 2), (0.5, 1.0)), f"v-{a}") for a in ("ddqn", "apaa")}
    assert plots[3] == (
        ([("team cumulative reward", wall, "Btcr")], out / "fig7_tcr_wall.png"),
        {"window": 7, "xlabel": "wall time [s]",
         "title": f"Fig. 7 against training wall time {caption}; x = the wall clock of the "
                  "2 seeds run when the episode ended"})
    assert len(plots) == 4
    assert [a for a, _ in calls.named("play")] == [
        (("key", 0), params, ("pol", n)) for n in ("greedy", "assign", "heading")]
    allocators = {n: {"task_reward": t, "of": n} for n, t in
                  (("greedy", 1.0), ("assign", 3.0), ("heading", 5.0))}
    assert calls.named("yardstick") == [((params, 4), {"progress": True})]
    assert calls.named("plan_gaps") == [(("YS", {"ddqn": (1.0, 10.0), "apaa": (2.0, 11.0)},
                                          allocators), {})]
    assert calls.named("greedy") == [(("ddqn",), {"with_plain_trajectory": True,
                                                  "with_terms": True}),
                                     (("apaa",), {"with_plain_trajectory": True,
                                                  "with_terms": True})]
    evals = {"ddqn": {"trajectory": {"metrics": "M-ddqn"}, "best_seed": 1},
             "apaa": {"trajectory": {"metrics": "M-apaa"}, "best_seed": 1,
                      "plain_trajectory": {"metrics": "PM"}, "plain_best_seed": 0}}
    assert calls.named("write_eval") == [((results["ddqn"], evals["ddqn"]), {}),
                                         ((results["apaa"], evals["apaa"]), {})]
    best = {"metrics": {"traj": "assign", "f": "assign"}, "actions": "A-assign"}
    assert calls.named("trajectories") == [((
        [(params, {"metrics": "M-ddqn"}, "DDQN: best of 2 seeds (seed 1)\nshort(M-ddqn)"),
         (params, {"metrics": "M-apaa"}, "APAA amended: best of 2 seeds (seed 1)\nshort(M-apaa)"),
         (params, {"metrics": "PM"}, "APAA plain argmax: best of 2 seeds (seed 0)\nshort(PM)"),
         (params, best, "assign (best allocator by task reward)\n"
                        "short({'traj': 'assign', 'f': 'assign'})")],
        out / "fig10_trajectories.png"),
        {"title": "Fig. 10: greedy trajectories (eps = 0; APAA with the amendment) on 'paper' "
                  "after 10 training episodes, and the best allocator"})]
    assert calls.named("amend") == [((evals["apaa"], bounds), {})]
    assert calls.named("tables") == [((results["apaa"], out), {})]
    terms = {n: ("terms", True, f"A-{n}") for n in ("greedy", "assign", "heading")}
    assert calls.named("terms") == [((evals, terms, "PLAN-TERMS", bounds), {})]
    expected = {
        "algos": ["ddqn", "apaa"], "table9": "T9",
        "table10": {"ddqn": {"task_reward": {"mean": 10.0}}, "apaa": {"task_reward": {"mean": 11.0}}},
        "convergence": "CONV", "best_algo": "apaa", "best_final_tcr": 9.0,
        "eval_tcr": {"ddqn": 1.0, "apaa": 2.0}, "allocators": allocators,
        "best_allocator": "assign", "plan": {"terms": "PLAN-TERMS", "gap": 1},
        "windows": {"smoothing_episodes": 7, "final_episodes": 4},
        "apaa": {"amend": 1, "tables": {"T": 1}}, "terms": "TERMS", "episodes": 10, "seeds": 2,
        "command": argv, "provenance": {"prov": 1},
        "runs": {"ddqn": "rec-ddqn-4", "apaa": "rec-apaa-4"}}
    assert result == expected
    assert calls.named("write_json") == [((out / "compare_results.json", expected), {})]
    assert calls.named("render") == [((compare_cmd._settings(args), expected), {})]
    assert (out / "report.md").read_text() == "REPORT TEXT"
    assert capsys.readouterr().out.split("\n") == [
        "[plan] beam search, width 4, both objectives ...",
        f"wrote {out}/report.md, fig7_tcr.png, fig8_task_reward.png, fig9_energy_collisions.png, "
        "fig10_trajectories.png, compare_results.json", ""]


def test_compare_without_apaa_plan_or_timelines(tmp_path, monkeypatch, capsys):
    calls, params, results, bounds, curves = _fake_compare(monkeypatch, tmp_path, ["ppo", "apaa"],
                                                           timeline=False)
    out = tmp_path / "c"
    args = _args(["compare", "--algos", "ppo", "--seeds", "1", "--episodes", "6", "--out",
                  str(out), "--plan-width", "0", "--no-progress", "--scenario", "random"])
    result = compare_cmd.run_compare(args)
    assert calls.named("yardstick") == [] and result["plan"] is None and result["apaa"] is None
    assert calls.named("terms")[0][0][2] is None
    assert calls.named("policies") == [((None,), {"sizes": [(3, 5)]})]
    assert [a[1] for a, _ in calls.named("checkpoint")] == [
        "the figures are not drawn", "the allocators and the plan are not evaluated",
        "Fig. 10 is not drawn"]
    (panels, path), kw = calls.named("trajectories")[0]
    assert [p[2] for p in panels] == [
        "PPO: best of 1 seed (seed 1)\nshort(M-ppo)",
        "assign (best allocator by task reward)\nshort({'traj': 'assign', 'f': 'assign'})"]
    assert kw["title"] == ("Fig. 10: greedy trajectories (eps = 0) on 'random' after 6 training "
                           "episodes, and the best allocator")
    assert calls.named("plot")[0][1]["title"].endswith(
        "on 'random': mean over 1 seed of the SL7 of the training episodes; band: D(M1,1), "
        "clipped to the possible range")
    assert result["command"] == args._argv and result["best_allocator"] == "assign"
    assert "[plan]" not in capsys.readouterr().out


def test_compare_draws_no_wall_clock_figure_when_a_run_has_no_timeline(tmp_path, monkeypatch):
    calls, *_ = _fake_compare(monkeypatch, tmp_path, ["ddqn", "apaa"], timeline=False)
    compare_cmd.run_compare(_args(["compare", "--algos", "ddqn", "apaa", "--out",
                                   str(tmp_path / "c"), "--plan-width", "0"]))
    assert [a[1].name for a, _ in calls.named("plot")] == [
        "fig7_tcr.png", "fig8_task_reward.png", "fig9_energy_collisions.png"]


def test_apaa_tables_after_the_paper_s_episode_and_at_the_end(tmp_path, monkeypatch):
    from apaa_jax.reports import apaa_tables
    from apaa_jax.workflows import snapshot

    calls = Calls()
    monkeypatch.setattr(compare_cmd, "report", NS(TABLES_EPISODE=5))
    early = NS(name="early", tsm=NS(filled=np.array([[1, 0, 1], [0, 0, 1]])))
    final = NS(name="final", tsm=NS(filled=np.array([[1, 1, 1], [1, 1, 0]])))
    monkeypatch.setattr(snapshot, "state_after", calls.fn("after", (NS(agent=NS(amend=early)), True)))
    monkeypatch.setattr(apaa_tables, "write_tables", calls.fn("write"))
    monkeypatch.setattr(apaa_tables, "distinct_rows", lambda amend, s: f"{amend.name}-{s}")
    monkeypatch.setattr(apaa_tables, "tsm_table", lambda amend, s, rows: (amend.name, s, rows))
    monkeypatch.setattr(apaa_tables, "TOP_ROWS", 9)
    result = NS(config=NS(num_envs=2, num_seeds=2), episodes=7, state=NS(agent=NS(amend=final)))
    tables = compare_cmd._apaa_tables(result, tmp_path)
    # episode = max(E, min(5, 7) // E * E) = max(2, 4) = 4
    assert calls.named("after") == [((result, 4), {})]
    assert calls.named("write") == [((early, tmp_path), {"episode": 4, "suffix": "_ep4"}),
                                    ((final, tmp_path), {"episode": None, "suffix": "_final"})]
    assert tables == {"episode": 4, "matches_run": True,
                      "seeds": {"early": {"distinct": ["early-0", "early-1"], "filled": [2, 1]},
                                "final": {"distinct": ["final-0", "final-1"], "filled": [3, 2]}},
                      "seed0_early": ("early", 0, 9), "seed0_final": ("final", 0, 9)}
    # A run shorter than E episodes still takes E: max(4, min(5, 3) // 4 * 4) = 4.
    result = NS(config=NS(num_envs=4, num_seeds=1), episodes=3, state=NS(agent=NS(amend=final)))
    assert compare_cmd._apaa_tables(result, tmp_path)["episode"] == 4
    assert isinstance(tables["seeds"]["early"]["filled"][0], int)


# ------------------------------------------------------------------ eval and plot

class FakeBar:
    made = []
    instances = []

    def __init__(self, total, unit, desc, enabled):
        self.made.append(("bar", total, unit, desc, enabled))
        self.instances.append(self)

    def advance(self, n=1):
        self.made.append(("advance", n))

    def close(self):
        self.made.append("close")


def test_eval_refuses_a_folder_without_config_and_existing_eval_files(tmp_path):
    assert _refusal(eval_cmd.load_cli_run, tmp_path) == (
        f"--run '{tmp_path}' holds no config.json (not a training run directory)")
    (tmp_path / "config.json").write_text("{}")
    (tmp_path / "eval_best.png").write_text("old")
    from apaa_jax.training import runs

    args = _args(["eval", "--run", str(tmp_path)])
    fake = NS(config=NS(algo="ddqn", num_seeds=1), train=NS(agent=NS()))
    import unittest.mock as mock

    with mock.patch.object(runs, "load_run", return_value=fake):
        assert _refusal(eval_cmd.run_eval, args) == (
            f"'{tmp_path / 'eval_best.png'}' exists; pass --overwrite to replace it")


@pytest.mark.parametrize("plain", [False, True])
def test_eval_wires_the_evaluation_the_files_and_the_tables(plain, tmp_path, monkeypatch, capsys):
    from apaa_jax import progress
    from apaa_jax.training import runs

    (tmp_path / "config.json").write_text("{}")
    for name in ("eval_summary.json", "eval_best_trajectory.json", "eval_best.png"):
        (tmp_path / name).write_text("old")  # replaced: --overwrite
    agent = NS(plain_greedy=1) if plain else NS()
    result = NS(config=NS(algo="apaa", num_seeds=2), train=NS(agent=agent))
    calls = Calls()
    monkeypatch.setattr(runs, "load_run", calls.fn("load", result))
    FakeBar.made, FakeBar.instances = [], []
    monkeypatch.setattr(progress, "Bar", FakeBar)
    ev = {"label": "greedy", "episodes": 40, "metrics": "MET", "best_seed": 1,
          "plain": "PLAIN" if plain else None}
    monkeypatch.setattr(eval_cmd, "reports", NS(
        EVAL_FILES=("eval_summary.json",),
        greedy_evaluation=calls.fn("greedy", ev),
        write_evaluation=calls.fn("write", {"written": 1}),
        eval_table=lambda title, metrics, n: [title, f"{metrics}/{n}"]))
    argv = ["eval", "--run", str(tmp_path), "--overwrite"] + ([] if plain else ["--no-progress"])
    assert eval_cmd.run_eval(_args(argv)) == {"written": 1}
    assert calls.named("load") == [((tmp_path,), {})]
    steps = 3 if plain else 2  # the programs (greedy, plain argmax), then the files
    assert FakeBar.made == [("bar", steps, "step", "eval apaa", plain),
                            ("advance", 1), "close"]
    assert calls.named("greedy") == [((result, FakeBar.instances[0].advance), {})]
    assert calls.named("write") == [((result, ev, tmp_path), {})]
    lines = capsys.readouterr().out.split("\n")
    assert lines[:2] == ["APAA greedy of each seed on the run's scenario, after 40 episodes:",
                         "MET/2"]
    tail = [f"wrote {tmp_path}/eval_best.png (seed 1), eval_best_trajectory.json, "
            "eval_summary.json", ""]
    assert lines[2:] == (["plain Q argmax (no amendment) of each seed:", "PLAIN/2"] if plain
                         else []) + tail


def test_plot_paths_never_replace_without_overwrite(tmp_path):
    a = NS(out=None, overwrite=False, window=20)
    assert eval_cmd._plot_path(tmp_path, a, "curves.png") == tmp_path / "curves.png"
    (tmp_path / "curves.png").write_text("x")
    assert eval_cmd._plot_path(tmp_path, a, "curves.png") == tmp_path / "curves-w20.png"
    (tmp_path / "curves-w20.png").write_text("x")
    assert _refusal(eval_cmd._plot_path, tmp_path, a, "curves.png") == (
        f"'{tmp_path / 'curves-w20.png'}' exists; pass --overwrite to replace it")
    a = NS(out=None, overwrite=True, window=20)
    assert eval_cmd._plot_path(tmp_path, a, "curves.png") == tmp_path / "curves.png"
    given = tmp_path / "sub" / "mine.png"
    assert eval_cmd._plot_path(tmp_path, NS(out=str(given), window=3), "curves.png") == given
    assert given.parent.is_dir()
    given.write_text("x")
    assert _refusal(eval_cmd._plot_path, tmp_path, NS(out=str(given), window=3), "c.png") == (
        f"'{given}' exists; pass --overwrite to replace it")
    assert eval_cmd._plot_path(tmp_path, NS(out=str(given), overwrite=True), "c.png") == given
    # A namespace without the attributes: no --out, no --overwrite.
    assert eval_cmd._plot_path(tmp_path, NS(window=5), "new.png") == tmp_path / "new.png"


def test_plot_draws_a_generalist_run_s_curve(tmp_path, monkeypatch, capsys):
    (tmp_path / "curve.csv").write_text("x")
    calls = Calls()
    monkeypatch.setattr(eval_cmd, "reports", NS(plot_generalist_run=calls.fn(
        "gen", lambda run, path: path)))
    path = eval_cmd.run_plot(_args(["plot", "--run", str(tmp_path)]))
    assert path == tmp_path / "learning_curve.png"
    assert calls.named("gen") == [((tmp_path, tmp_path / "learning_curve.png"), {})]
    assert capsys.readouterr().out == f"wrote {path}\n"


def _plot_run(tmp_path, monkeypatch, stored=None, evals=True, episodes=30):
    from apaa_jax.analysis import curves as curves_mod
    from apaa_jax.reports import plots

    (tmp_path / "metrics.csv").write_text("m")
    if evals:
        (tmp_path / "eval.csv").write_text("e")
    if stored is not None:
        (tmp_path / "config.json").write_text(json.dumps(stored))
    calls = Calls()
    monkeypatch.setattr(eval_cmd, "metrics_log", NS(read_csv=lambda p: f"csv:{p.name}"))
    monkeypatch.setattr(curves_mod, "seed_curves", calls.fn(
        "curves", (list(range(episodes)), np.zeros((4, episodes)))))
    monkeypatch.setattr(plots, "plot_learning_curves", calls.fn("plot"))
    monkeypatch.setattr(eval_cmd, "reports", NS(learning_title=lambda *a: f"TITLE{a}"))
    return calls


def test_plot_draws_the_learning_curves_titled_from_the_run(tmp_path, monkeypatch, capsys):
    calls = _plot_run(tmp_path, monkeypatch, {"config": {"algo": "per"},
                                              "meta": {"scenario": "paper"}})
    path = eval_cmd.run_plot(_args(["plot", "--run", str(tmp_path), "--window", "30"]))
    assert path == tmp_path / "learning_curves.png"
    assert calls.named("curves") == [(("csv:metrics.csv", "tcr"), {})]
    assert calls.named("plot") == [(("csv:metrics.csv", path),
                                    {"window": 30, "evals": "csv:eval.csv",
                                     "title": "TITLE('per', 'paper', 4, 30)"})]
    assert capsys.readouterr().out == f"wrote {path}\n"


def test_plot_without_config_or_evals_and_its_window_check(tmp_path, monkeypatch):
    calls = _plot_run(tmp_path, monkeypatch, None, evals=False, episodes=50)
    eval_cmd.run_plot(_args(["plot", "--run", str(tmp_path)]))
    assert calls.named("plot")[0][1] == {"window": 50, "evals": None,
                                         "title": "TITLE('?', \"the run's scenario\", 4, 50)"}
    (tmp_path / "config.json").write_text(json.dumps({"config": {}, "meta": {}}))
    eval_cmd.run_plot(_args(["plot", "--run", str(tmp_path), "--overwrite"]))
    assert calls.named("plot")[1][1]["title"] == "TITLE('?', \"the run's scenario\", 4, 50)"
    assert _refusal(eval_cmd.run_plot, _args(["plot", "--run", str(tmp_path), "--window", "51",
                                              "--overwrite"])) == (
        "--window must be an integer in 1..50 (the run holds 50 episodes per seed), got 51")


def test_plot_refuses_a_run_without_metrics(tmp_path):
    assert _refusal(eval_cmd.run_plot, _args(["plot", "--run", str(tmp_path)])) == (
        f"--run '{tmp_path}' holds no metrics.csv")


# ------------------------------------------------------------------ evaluate

def _ev_args(*extra):
    return _args(["evaluate", "--out", "o.json", *extra])


@pytest.mark.parametrize("extra, message", [
    (["--auvs", "0"], "--auvs must be in 1..16 and --targets in 1..24, got 0x5"),
    (["--auvs", "17"], "--auvs must be in 1..16 and --targets in 1..24, got 17x5"),
    (["--targets", "0"], "--auvs must be in 1..16 and --targets in 1..24, got 3x0"),
    (["--targets", "25"], "--auvs must be in 1..16 and --targets in 1..24, got 3x25"),
    (["--scenario", "paper", "--targets", "6"],
     "--auvs and --targets size random scenarios; drop them with --scenario"),
    (["--scenario", "paper", "--auvs", "2"],
     "--auvs and --targets size random scenarios; drop them with --scenario"),
    (["--scenarios", "0"], "--scenarios must be >= 1, got 0"),
    (["--scenarios", "0", "--auvs", "1", "--targets", "1"], "--scenarios must be >= 1, got 0"),
    (["--scenarios", "0", "--auvs", "16", "--targets", "24"], "--scenarios must be >= 1, got 0"),
])
def test_evaluate_s_scenario_options_are_checked(extra, message):
    assert _refusal(evaluate_cmd.scenarios_from_args, _ev_args(*extra)) == message


def test_evaluate_plays_one_scenario_as_a_batch_of_one(monkeypatch):
    from apaa_jax.env.scenarios import RandomScenarioConfig

    calls = Calls()
    monkeypatch.setattr(evaluate_cmd, "resolve_scenario", calls.fn(
        "resolve", {"a": np.array([1.0, 2.0]), "b": np.float32(3.0)}))
    batch, label = evaluate_cmd.scenarios_from_args(_ev_args("--scenario", "S.json"))
    assert calls.named("resolve") == [(("S.json", 0, RandomScenarioConfig()), {})]
    assert label == "scenario 'S.json'"
    assert batch["a"].shape == (1, 2) and batch["b"].shape == (1,)
    assert np.asarray(batch["a"]).tolist() == [[1.0, 2.0]]


def test_evaluate_draws_its_random_scenarios_from_a_template(monkeypatch):
    from apaa_jax.env.scenarios import RandomScenarioConfig

    calls = Calls()
    monkeypatch.setattr(evaluate_cmd, "random_params", calls.fn("template", "TEMPLATE"))
    monkeypatch.setattr(evaluate_cmd, "evaluation_scenarios", calls.fn("batch", "BATCH"))
    batch, label = evaluate_cmd.scenarios_from_args(_ev_args(
        "--scenarios", "7", "--scenario-seed", "4", "--auvs", "2", "--targets", "3"))
    assert (batch, label) == ("BATCH", "7 random 2x3 scenarios (seed 4)")
    (key, config), _ = calls.named("template")[0]
    assert np.asarray(key).tolist() == [0, 0]  # PRNGKey(0)
    assert config == RandomScenarioConfig(num_auvs=2, num_targets=3)
    assert calls.named("batch") == [(("TEMPLATE", 7, 4), {})]


def test_forecast_options_make_the_forecast_error_config():
    from apaa_jax.env.forecast import ForecastErrorConfig

    assert evaluate_cmd.forecast_config_from_args(_ev_args()) is None
    config = evaluate_cmd.forecast_config_from_args(_ev_args(
        "--forecast-error", "0.2", "--forecast-set", " modes =3", "--forecast-set",
        "drift_speed=0.5", "--forecast-set", "correlation_length=4"))
    assert config == ForecastErrorConfig(rms=0.2, modes=3, drift_speed=0.5, correlation_length=4.0)
    assert type(config.modes) is int and type(config.correlation_length) is float
    assert evaluate_cmd.forecast_config_from_args(_ev_args("--forecast-error", "0")) == (
        ForecastErrorConfig())
    assert evaluate_cmd.FORECAST_FIELDS == ("correlation_length", "drift_speed", "eddy_shift",
                                            "strength_error", "modes")


@pytest.mark.parametrize("extra, message", [
    (["--forecast-set", "modes=2"], "--forecast-set needs --forecast-error RMS (give 0 for none)"),
    (["--forecast-error", "0.1", "--forecast-set", "modes"],
     "--forecast-set modes: give FIELD=VALUE with FIELD one of correlation_length, drift_speed, "
     "eddy_shift, strength_error, modes"),
    (["--forecast-error", "0.1", "--forecast-set", "rms=0.3"],
     "--forecast-set rms=0.3: give FIELD=VALUE with FIELD one of correlation_length, "
     "drift_speed, eddy_shift, strength_error, modes"),
    (["--forecast-error", "0.1", "--forecast-set", "modes=2", "--forecast-set", "modes=3"],
     "--forecast-set sets 'modes' twice"),
    (["--forecast-error", "0.1", "--forecast-set", "modes=2.5"],
     "--forecast-set modes=2.5: 'modes' must be an integer"),
    (["--forecast-error", "0.1", "--forecast-set", "eddy_shift=far"],
     "--forecast-set eddy_shift=far: 'eddy_shift' must be a number"),
    (["--forecast-error", "-1"],
     "--forecast-error: forecast error field 'rms' must be a finite number >= 0, got -1.0"),
])
def test_bad_forecast_options_are_refused(extra, message):
    assert _refusal(evaluate_cmd.forecast_config_from_args, _ev_args(*extra)) == message


def test_with_forecast_draws_only_a_real_error(monkeypatch):
    from apaa_jax.env.forecast import ForecastErrorConfig

    calls = Calls()
    monkeypatch.setattr(evaluate_cmd, "forecast_batch", calls.fn("draw", "DRAWN"))
    batch = NS(forecast=None)
    args = _ev_args("--forecast-seed", "9")
    assert evaluate_cmd.with_forecast(batch, None, args) is batch
    assert evaluate_cmd.with_forecast(batch, ForecastErrorConfig(), args) is batch
    error = ForecastErrorConfig(rms=0.1)
    assert evaluate_cmd.with_forecast(batch, error, args) == "DRAWN"
    assert calls.named("draw") == [((batch, error, 9), {})]
    # Random scenarios carrying a forecast are drawn again; a file's own one is refused.
    assert evaluate_cmd.with_forecast(NS(forecast="F"), error, args) == "DRAWN"
    assert _refusal(evaluate_cmd.with_forecast, NS(forecast="F"), error,
                    _ev_args("--scenario", "S.json")) == (
        "--scenario S.json has its own 'forecast'; drop --forecast-error or the file's forecast")
    assert evaluate_cmd.with_forecast(NS(forecast=None), error, _ev_args("--scenario", "S")) == (
        "DRAWN")

    def bad(*a):
        raise ValueError("too many modes")

    monkeypatch.setattr(evaluate_cmd, "forecast_batch", bad)
    assert _refusal(evaluate_cmd.with_forecast, batch, error, args) == (
        "--forecast-set: too many modes")


def test_evaluate_refuses_a_policy_named_twice_and_an_existing_out(tmp_path, monkeypatch):
    assert _refusal(evaluate_cmd.run_evaluate, _ev_args("--policy", "greedy", "--policy",
                                                        "greedy")) == (
        "--policy names a policy twice: ['greedy', 'greedy']")
    out = tmp_path / "r.json"
    out.write_text("old")
    batch = NS(scenario=NS(auv_pos=np.zeros((2, 3, 2)), target_pos=np.zeros((2, 5, 2))),
               forecast=None)
    monkeypatch.setattr(evaluate_cmd, "scenarios_from_args", lambda args: (batch, "L"))
    monkeypatch.setattr(evaluate_cmd, "policies_from_specs", lambda *a: {"greedy": "G"})
    monkeypatch.setattr(evaluate_cmd, "evaluate_policy", lambda *a, **k: pytest.fail("played"))
    args = _args(["evaluate", "--out", str(out), "--policy", "greedy"])
    assert _refusal(evaluate_cmd.run_evaluate, args) == (
        f"'{out}' exists; pass --overwrite to replace it")
    assert out.read_text() == "old"


@pytest.mark.parametrize("progress", [True, False])
def test_evaluate_wires_policies_batches_and_the_result(progress, tmp_path, monkeypatch, capsys):
    calls = Calls()
    batch = NS(scenario=NS(auv_pos=np.zeros((2, 4, 2)), target_pos=np.zeros((2, 6, 2))),
               forecast=None)
    monkeypatch.setattr(evaluate_cmd, "scenarios_from_args", calls.fn("batch", (batch, "LABEL")))
    monkeypatch.setattr(evaluate_cmd, "with_forecast", calls.fn("forecast", batch))
    monkeypatch.setattr(evaluate_cmd, "policies_from_specs", calls.fn(
        "policies", lambda specs, budget, sizes: {s: f"P-{s}" for s in specs}))

    def play(policy, b, progress=None):
        calls.log.append(("play", (policy, b), {"progress": progress}))
        if progress is not None:
            progress(1, 2)
        return f"per-{policy}"

    monkeypatch.setattr(evaluate_cmd, "evaluate_policy", play)
    monkeypatch.setattr(evaluate_cmd, "summarize_evaluation",
                        lambda per, b: ({"mean": per}, {"ci": per}))
    monkeypatch.setattr(evaluate_cmd, "render_table", lambda result: "TABLE")
    monkeypatch.setattr(evaluate_cmd, "write_json", calls.fn("write"))
    out = tmp_path / "sub" / "r.json"
    args = _args(["evaluate", "--out", str(out), "--policy", "greedy", "--policy", "random",
                  "--forecast-error", "0.25", "--forecast-seed", "3", "--search-budget", "2",
                  "--scenario-seed", "5", "--auvs", "4", "--targets", "6"]
                 + ([] if progress else ["--no-progress"]))
    result = evaluate_cmd.run_evaluate(args)
    assert calls.named("policies") == [((["greedy", "random"], 2, [(4, 6)]), {})]
    from apaa_jax.env.forecast import ForecastErrorConfig

    assert calls.named("forecast") == [((batch, ForecastErrorConfig(rms=0.25), args), {})]
    assert [a for a, _ in calls.named("play")] == [("P-greedy", batch), ("P-random", batch)]
    assert all((k["progress"] is None) != progress for _, k in calls.named("play"))
    label = "LABEL, forecast error 0.25 m/s RMS (seed 3)"
    assert set(result["wall_s"]) == {"greedy", "random"}
    assert all(w >= 0 for w in result["wall_s"].values())
    assert {k: v for k, v in result.items() if k != "wall_s"} == {
        "policies": {"greedy": {"mean": "per-P-greedy"}, "random": {"mean": "per-P-random"}},
        "ci95": {"greedy": {"ci": "per-P-greedy"}, "random": {"ci": "per-P-random"}},
        "settings": {"scenarios": label, "policies": ["greedy", "random"], "scenario_seed": 5,
                     "auvs": 4, "targets": 6, "scenario": None, "search_budget": 2,
                     "forecast_error": {"rms": 0.25, "correlation_length": 2.0,
                                        "drift_speed": 0.0, "eddy_shift": 0.0,
                                        "strength_error": 0.0, "modes": 32},
                     "forecast_seed": 3}}
    assert calls.named("write") == [((out, result), {})] and out.parent.is_dir()
    captured = capsys.readouterr()
    assert captured.out.split("\n") == [f"evaluating 2 policies on {label}", "TABLE",
                                        f"wrote {out}", ""]
    if progress:
        assert captured.err.startswith("\r  greedy: 1/2 scenarios, ")
        assert captured.err.endswith(" s\n")
        assert "\r  random: 1/2 scenarios, " in captured.err
    else:
        assert captured.err == ""


def test_evaluate_replaces_an_existing_out_with_overwrite(tmp_path, monkeypatch):
    batch = NS(scenario=NS(auv_pos=np.zeros((1, 3, 2)), target_pos=np.zeros((1, 5, 2))),
               forecast=None)
    monkeypatch.setattr(evaluate_cmd, "scenarios_from_args", lambda args: (batch, "L"))
    monkeypatch.setattr(evaluate_cmd, "policies_from_specs", lambda *a: {"greedy": "G"})
    monkeypatch.setattr(evaluate_cmd, "evaluate_policy", lambda *a, **k: "PER")
    monkeypatch.setattr(evaluate_cmd, "summarize_evaluation", lambda per, b: ({"m": 1}, {"c": 2}))
    monkeypatch.setattr(evaluate_cmd, "render_table", lambda result: "TABLE")
    out = tmp_path / "r.json"
    out.write_text("old")
    evaluate_cmd.run_evaluate(_args(["evaluate", "--out", str(out), "--policy", "greedy",
                                     "--overwrite", "--no-progress"]))
    assert json.loads(out.read_text())["policies"] == {"greedy": {"m": 1}}


def test_evaluate_defaults_to_five_policies_and_names_a_refused_one(tmp_path, monkeypatch):
    batch = NS(scenario=NS(auv_pos=np.zeros((1, 3, 2)), target_pos=np.zeros((1, 5, 2))),
               forecast=None)
    seen = []
    monkeypatch.setattr(evaluate_cmd, "scenarios_from_args", lambda args: (batch, "L"))
    monkeypatch.setattr(evaluate_cmd, "policies_from_specs",
                        lambda specs, budget, sizes: seen.append(specs) or {"learned": "P"})

    def refuse(policy, b, progress=None):
        raise ValueError("wrong size")

    monkeypatch.setattr(evaluate_cmd, "evaluate_policy", refuse)
    out = tmp_path / "d" / "r.json"
    assert _refusal(evaluate_cmd.run_evaluate, _args(["evaluate", "--out", str(out)])) == (
        "--policy learned: wrong size")
    assert seen == [["learned", "coalition", "greedy", "random-macro", "random"]]
    assert not out.parent.exists()


# ------------------------------------------------------------------ generalize

@pytest.mark.parametrize("text, size", [("3x5", (3, 5)), ("8X12", (8, 12)), ("1x1", (1, 1)),
                                        ("16x24", (16, 24))])
def test_sizes_parse_in_range(text, size):
    assert generalize_cmd.parse_size(text) == size


@pytest.mark.parametrize("text, message", [
    ("3x", "--sizes entries must look like 3x5 (AUVs x targets), got '3x'"),
    ("3x5x2", "--sizes entries must look like 3x5 (AUVs x targets), got '3x5x2'"),
    ("ax5", "--sizes entries must look like 3x5 (AUVs x targets), got 'ax5'"),
    ("0x5", "--sizes '0x5': AUVs must be in 1..16 and targets in 1..24"),
    ("17x5", "--sizes '17x5': AUVs must be in 1..16 and targets in 1..24"),
    ("3x0", "--sizes '3x0': AUVs must be in 1..16 and targets in 1..24"),
    ("3x25", "--sizes '3x25': AUVs must be in 1..16 and targets in 1..24"),
])
def test_bad_sizes_are_refused(text, message):
    assert _refusal(generalize_cmd.parse_size, text) == message


def _gen_args(tmp_path, *extra):
    return _args(["generalize", "--out", str(tmp_path / "g"), *extra])


def test_generalize_settings_records(tmp_path):
    args = _gen_args(tmp_path, "--algos", "ppo", "ddqn", "--episodes", "8", "--envs", "2",
                     "--seeds", "2", "--seed", "4", "--heldout", "6", "--sizes", "2x3", "3x5",
                     "--set", "lr=0.1", "--plan-width", "3", "--plan-scenarios", "2",
                     "--policy", "learned")
    settings = {"command": "generalize", "episodes": 8, "envs": 2, "seeds": 2, "seed": 4,
                "algos": ["ppo", "ddqn"], "heldout": 6, "sizes": ["2x3", "3x5"],
                "set": ["lr=0.1"], "plan_width": 3, "plan_scenarios": 2}
    assert generalize_cmd._settings(args) == settings
    assert generalize_cmd._report_settings(args) == {**settings, "policy": ["learned"]}
    assert generalize_cmd._settings(_gen_args(tmp_path))["set"] == []
    assert generalize_cmd._report_settings(NS(**vars(_gen_args(tmp_path))))["policy"] is None
    del_policy = NS(**{k: v for k, v in vars(_gen_args(tmp_path)).items() if k != "policy"})
    assert generalize_cmd._report_settings(del_policy)["policy"] is None
    assert generalize_cmd.OWNED == {"algo": "--algos",
                                    "random_scenarios": "generalize (it trains on random scenarios)"}


def test_a_finished_size_is_read_back_only_under_the_same_settings(tmp_path):
    assert generalize_cmd._finished(tmp_path, {"a": 1}) is None
    path = tmp_path / "evaluation.json"
    path.write_text("{broken")
    assert generalize_cmd._finished(tmp_path, {"a": 1}) is None
    path.write_text("[1]")
    assert generalize_cmd._finished(tmp_path, {"a": 1}) is None
    path.write_text(json.dumps({"settings": {"a": 2}, "result": "R"}))
    assert generalize_cmd._finished(tmp_path, {"a": 1}) is None
    path.write_text(json.dumps({"settings": {"a": 1}, "result": "R"}))
    assert generalize_cmd._finished(tmp_path, {"a": 1}) == "R"


def test_size_results_reads_a_finished_size_or_evaluates_and_records_it(tmp_path, monkeypatch,
                                                                        capsys):
    args = _gen_args(tmp_path)
    calls = Calls()
    monkeypatch.setattr(generalize_cmd, "_evaluate_size", calls.fn("eval", {"size": "2x3"}))
    folder = tmp_path / "g" / "2x3"
    assert generalize_cmd._size_results(args, 2, 3, folder) == {"size": "2x3"}
    assert calls.named("eval") == [((args, 2, 3, folder), {})]
    settings = {**generalize_cmd._report_settings(args), "size": "2x3"}
    assert json.loads((folder / "evaluation.json").read_text()) == {
        "settings": settings, "result": {"size": "2x3"}}
    assert capsys.readouterr().out == ""
    assert generalize_cmd._size_results(args, 2, 3, folder) == {"size": "2x3"}
    assert len(calls.named("eval")) == 1
    assert capsys.readouterr().out == f"[2x3] evaluated before: read {folder}/evaluation.json\n"


@pytest.mark.parametrize("extra, message", [
    (["--algos", "sac"], "--algos must name some of ['ddqn', 'per', 'ppo', 'apaa'], got ['sac']"),
    (["--algos", "ppo", "sac"],
     "--algos must name some of ['ddqn', 'per', 'ppo', 'apaa'], got ['ppo', 'sac']"),
    (["--heldout", "1"], "--heldout must be >= 2 scenarios, got 1"),
    (["--sizes", "3x5", "9"], "--sizes entries must look like 3x5 (AUVs x targets), got '9'"),
    (["--set", "random_scenarios=false"],
     "conflicting options: --set random_scenarios=false conflicts with generalize (it trains on "
     "random scenarios), which sets 'random_scenarios' for this command"),
    (["--policy", "nonsense"], None),
])
def test_generalize_refuses_before_anything_is_written(extra, message, tmp_path, no_training):
    text = _refusal(generalize_cmd.run_generalize, _gen_args(tmp_path, *extra))
    if message is not None:
        assert text == message
    assert not (tmp_path / "g").exists()


def test_generalize_wires_sizes_and_the_report(tmp_path, monkeypatch, capsys):
    calls = Calls()
    monkeypatch.setattr(generalize_cmd, "config_for", calls.fn("config"))
    monkeypatch.setattr(generalize_cmd, "policies_from_specs", calls.fn("policies"))
    monkeypatch.setattr(generalize_cmd, "_size_results", calls.fn(
        "size", lambda args, n_u, n_m, folder: {"size": f"{n_u}x{n_m}"}))
    monkeypatch.setattr(generalize_cmd, "report", NS(
        plot_generalization=calls.fn("plot"), render_report=calls.fn("render", "REPORT")))
    monkeypatch.setattr(generalize_cmd, "write_json", calls.fn("write"))
    args = _gen_args(tmp_path, "--algos", "apaa", "ddqn", "--sizes", "2x3", "4x6",
                     "--heldout", "2", "--policy", "learned")
    out = tmp_path / "g"
    result = generalize_cmd.run_generalize(args)
    assert args.algos == ["ddqn", "apaa"]  # the paper's order
    owned = generalize_cmd.OWNED
    assert calls.named("config") == [(("ddqn", args, owned), {"random_scenarios": True}),
                                     (("apaa", args, owned), {"random_scenarios": True})]
    assert calls.named("policies") == [((["learned"],), {"sizes": [(2, 3), (4, 6)]})]
    assert json.loads((out / "compare.json").read_text()) == generalize_cmd._settings(args)
    assert calls.named("size") == [((args, 2, 3, out / "2x3"), {}), ((args, 4, 6, out / "4x6"), {})]
    per_size = [{"size": "2x3"}, {"size": "4x6"}]
    assert result == {"settings": generalize_cmd._settings(args), "sizes": per_size}
    assert calls.named("write") == [((out / "generalize.json", result), {})]
    assert calls.named("plot") == [(({"size": "2x3"}, out / "generalization.png"), {})]
    assert calls.named("render") == [((generalize_cmd._report_settings(args), per_size), {})]
    assert (out / "report.md").read_text() == "REPORT"
    assert capsys.readouterr().out == f"wrote {out}/report.md, generalization.png and generalize.json\n"


def _fake_size(monkeypatch, calls, paper_set=True):
    g = generalize_cmd
    monkeypatch.setattr(g, "random_params", calls.fn("template", "TEMPLATE"))
    monkeypatch.setattr(g, "paper_params", lambda: "PAPER")
    sets = {"heldout": "HB", "paper": "PB"} if paper_set else {"heldout": "HB"}
    stat = lambda name: {"salvage_rate": {"mean": 0.25}, "of": name}

    def learner(run, sets_, first, bounds):
        calls.log.append(("learner", (run, sets_, first, bounds), {}))
        return {run.name: {s: stat(run.name) for s in sets_}}

    def baseline(policy, sets_, first, bounds):
        calls.log.append(("baseline", (policy, sets_, first, bounds), {}))
        return {s: f"B-{policy}-{s}" for s in sets_}

    monkeypatch.setattr(g, "report", NS(
        scenario_sets=calls.fn("sets", sets),
        plans_of=calls.fn("plans", {"heldout": {"scenarios": 2, "tcr": 12.25, "task_reward": 3.5}}),
        baselines=calls.fn("baselines", ["random", "greedy"]),
        bounds_of=lambda batch: f"bounds-{batch}",
        evaluate_learner=learner, evaluate_baseline=baseline))
    monkeypatch.setattr(g, "train_all", calls.fn(
        "train", lambda algos, *a, **k: {x: NS(name=x, summary={"wall_s": 1.0, "compile_s": 0.5})
                                         for x in algos}))
    monkeypatch.setattr(g, "policy_from_spec", lambda name: f"pol-{name}")

    FakeBar.made, FakeBar.instances = [], []
    monkeypatch.setattr(g, "Bar", FakeBar)
    monkeypatch.setitem(interrupt._STATE, "requested", False)
    return sets


def test_evaluate_size_plans_trains_and_evaluates_every_method(tmp_path, monkeypatch, capsys):
    calls = Calls()
    sets = _fake_size(monkeypatch, calls)
    runs = {"ddqn": NS(name="ddqn", summary={"wall_s": 2.0, "compile_s": 1.0, "other": 0}),
            "apaa": NS(name="apaa", summary={"wall_s": 4.0, "compile_s": 3.0})}
    monkeypatch.setattr(generalize_cmd, "train_all", calls.fn("train", runs))
    monkeypatch.setattr(generalize_cmd.report, "evaluate_learner", lambda run, s, f, b: (
        calls.log.append(("learner", (run, s, f, b), {})) or {
            run.name: {"heldout": {"salvage_rate": {"mean": 0.125}}, "paper": f"P-{run.name}"},
            f"{run.name} plain": {"heldout": "PL"}}))
    args = _gen_args(tmp_path, "--algos", "ddqn", "apaa", "--heldout", "5", "--seed", "7",
                     "--plan-width", "4", "--plan-scenarios", "3", "--policy", "learned")
    args.algos = ["ddqn", "apaa"]
    out = tmp_path / "g" / "3x5"
    result = generalize_cmd._evaluate_size(args, 3, 5, out)
    (key, config), _ = calls.named("template")[0]
    assert np.asarray(key).tolist() == [0, 7]  # PRNGKey(7)
    from apaa_jax.env.scenarios import RandomScenarioConfig

    assert config == RandomScenarioConfig(num_auvs=3, num_targets=5)
    assert calls.named("sets") == [(("TEMPLATE", 5, "PAPER"), {})]
    # 17^3 * 4 = 19652 children per step, under 4e6: the planner runs on min(3, 5) held-out.
    first = {"heldout": 3, "paper": 1}
    assert calls.named("plans") == [((sets, 4, first), {"progress": True})]
    assert calls.named("train") == [((["ddqn", "apaa"], args, "TEMPLATE", out, "random 3x5",
                                      generalize_cmd.OWNED),
                                     {"random_scenarios": True, "where": "3x5 "})]
    assert calls.named("baselines") == [((["learned"],), {})]
    bounds = {"heldout": "bounds-HB", "paper": "bounds-PB"}
    assert [a for n, a, _ in calls.log if n == "learner"] == [
        (runs["ddqn"], sets, first, bounds), (runs["apaa"], sets, first, bounds)]
    assert [a for n, a, _ in calls.log if n == "baseline"] == [
        ("pol-random", sets, first, bounds), ("pol-greedy", sets, first, bounds)]
    # (2 learners + 2 baselines) x 2 sets = 8 evaluations.
    assert FakeBar.made == [("bar", 8, "eval", "[3x5] held-out evaluation", True),
                            ("advance", 2), ("advance", 2), ("advance", 1), ("advance", 1),
                            ("advance", 1), ("advance", 1), "close"]
    assert result == {
        "size": "3x5", "num_auvs": 3, "num_targets": 5,
        "results": {"heldout": {"ddqn": {"salvage_rate": {"mean": 0.125}}, "ddqn plain": "PL",
                                "apaa": {"salvage_rate": {"mean": 0.125}}, "apaa plain": "PL",
                                "random": "B-pol-random-heldout",
                                "greedy": "B-pol-greedy-heldout"},
                    "paper": {"ddqn": "P-ddqn", "apaa": "P-apaa", "random": "B-pol-random-paper",
                              "greedy": "B-pol-greedy-paper"}},
        "training": {"ddqn": {"wall_s": 2.0, "compile_s": 1.0},
                     "apaa": {"wall_s": 4.0, "compile_s": 3.0}},
        "plans": {"heldout": {"scenarios": 2, "tcr": 12.25, "task_reward": 3.5}}}


def test_evaluate_size_prints_its_plans_and_salvage_rates(tmp_path, monkeypatch, capsys):
    calls = Calls()
    _fake_size(monkeypatch, calls, paper_set=False)
    args = _gen_args(tmp_path, "--algos", "ppo", "--plan-width", "2", "--no-progress")
    generalize_cmd._evaluate_size(args, 2, 3, tmp_path)
    assert calls.named("sets") == [(("TEMPLATE", 1000, None), {})]
    assert calls.named("plans")[0][0][2] == {"heldout": 10, "paper": 1}
    assert calls.named("plans")[0][1] == {"progress": False}
    assert FakeBar.made[0] == ("bar", 3, "eval", "[2x3] held-out evaluation", False)
    assert capsys.readouterr().out.split("\n") == [
        "[2x3] best plans (W=2) on 2 heldout scenario(s): TCR 12.2, task reward 3.5",
        "[2x3 ppo] held-out salvage rate 0.250", ""]


def test_evaluate_size_skips_a_planner_past_its_budget_and_a_zero_width(tmp_path, monkeypatch,
                                                                       capsys):
    calls = Calls()
    _fake_size(monkeypatch, calls)
    args = _gen_args(tmp_path, "--algos", "ddqn", "--plan-width", "50")
    generalize_cmd._evaluate_size(args, 5, 5, tmp_path)  # 17^5 * 50 = 70992850 > 4000000
    assert calls.named("plans")[0][0][2] == {"heldout": 0, "paper": 0}
    assert capsys.readouterr().out.split("\n")[0] == (
        "[5x5] no planner: 17^5 x width 50 children per step is past 4,000,000")
    # At the budget's edge: 17^4 * 47 = 3925487 <= 4e6 plans; 17^4 * 48 = 4008912 does not.
    generalize_cmd._evaluate_size(_gen_args(tmp_path, "--algos", "ddqn", "--plan-width", "47",
                                            "--heldout", "4"), 4, 5, tmp_path)
    assert calls.named("plans")[-1][0][2] == {"heldout": 4, "paper": 1}
    generalize_cmd._evaluate_size(_gen_args(tmp_path, "--algos", "ddqn", "--plan-width", "48"),
                                  4, 5, tmp_path)
    assert calls.named("plans")[-1][0][2] == {"heldout": 0, "paper": 0}
    n = len(calls.named("plans"))
    capsys.readouterr()
    result = generalize_cmd._evaluate_size(_gen_args(tmp_path, "--algos", "ddqn", "--plan-width",
                                                     "0"), 3, 5, tmp_path)
    assert len(calls.named("plans")) == n and result["plans"] == {}
    assert "no planner" not in capsys.readouterr().out


def test_evaluate_size_stops_at_a_ctrl_c_between_evaluations(tmp_path, monkeypatch):
    calls = Calls()
    _fake_size(monkeypatch, calls)
    monkeypatch.setitem(interrupt._STATE, "requested", True)
    args = _gen_args(tmp_path, "--algos", "ddqn", "--episodes", "12", "--plan-width", "0")
    with pytest.raises(interrupt.Interrupted) as err:
        generalize_cmd._evaluate_size(args, 3, 5, tmp_path)
    assert err.value.line("C") == (
        "interrupted at episode 12 of 12 (3x5: training done, evaluating); resume with: C")
    assert [n for n, _, _ in calls.log if n in ("learner", "baseline")] == []


# ------------------------------------------------------------------ orderings

COMPARE_KEYS = {"algos": ["ddqn"], "table10": {}, "table9": {}, "convergence": {}, "eval_tcr": {}}


def test_orderings_load_refuses_bad_specs_and_files(tmp_path):
    for spec in ("a", "=d", "a=", ""):
        assert _refusal(orderings_cmd._load, spec) == f"--compare takes NAME=DIR, got '{spec}'"
    assert _refusal(orderings_cmd._load, f"a={tmp_path}") == (
        f"--compare a: no compare_results.json at '{tmp_path / 'compare_results.json'}'")
    bad = tmp_path / "bad.json"
    bad.write_text("{x")
    assert _refusal(orderings_cmd._load, f"b={bad}") == (
        f"--compare b: '{bad}' is not valid JSON (Expecting property name enclosed in double "
        "quotes: line 1 column 2 (char 1))")
    bad.write_text(json.dumps({"algos": [], "table9": {}}))
    assert _refusal(orderings_cmd._load, f"b={bad}") == (
        f"--compare b: '{bad}' is not a compare_results.json (no table10, convergence, eval_tcr)")
    (tmp_path / "compare_results.json").write_text(json.dumps(COMPARE_KEYS))
    assert orderings_cmd._load(f"ref={tmp_path}") == (
        "ref", tmp_path / "compare_results.json", COMPARE_KEYS)
    assert orderings_cmd._load(f"f={bad.with_name('compare_results.json')}")[0] == "f"


def test_orderings_refuses_one_run_twice_a_name_and_existing_files(tmp_path):
    (tmp_path / "compare_results.json").write_text(json.dumps(COMPARE_KEYS))
    out = tmp_path / "o"
    one = _args(["orderings", "--compare", f"a={tmp_path}", "--out", str(out)])
    assert _refusal(orderings_cmd.run_orderings, one) == "--compare needs at least 2 runs, got 1"
    same = _args(["orderings", "--compare", f"a={tmp_path}", f"a={tmp_path}", "--out", str(out)])
    assert _refusal(orderings_cmd.run_orderings, same) == (
        "--compare names must differ, got ['a', 'a']")
    assert not out.exists()
    out.mkdir()
    (out / "orderings.json").write_text("old")
    two = _args(["orderings", "--compare", f"a={tmp_path}", f"b={tmp_path}", "--out", str(out)])
    assert _refusal(orderings_cmd.run_orderings, two) == (
        f"'{out}' already holds orderings files; pass --overwrite to replace them")


def test_orderings_wires_the_table_and_its_files(tmp_path, monkeypatch, capsys):
    (tmp_path / "compare_results.json").write_text(json.dumps(COMPARE_KEYS))
    other = tmp_path / "x.json"
    other.write_text(json.dumps({**COMPARE_KEYS, "algos": ["ppo"]}))
    calls = Calls()
    table = {"metrics": {"tcr": {"label": "TCR", "pairs": [{"everywhere": True},
                                                           {"everywhere": False},
                                                           {"everywhere": True}]},
                         "task": {"label": "task reward", "pairs": []}}}
    monkeypatch.setattr(orderings_cmd, "orderings", calls.fn("orderings", table))
    monkeypatch.setattr(orderings_cmd, "render", calls.fn("render", "MD"))
    out = tmp_path / "o" / "p"
    out.mkdir(parents=True)
    (out / "orderings.md").write_text("old")
    argv = ["orderings", "--compare", f"a={tmp_path}", f"b={other}", "--out", str(out),
            "--overwrite"]
    assert orderings_cmd.run_orderings(_args(argv)) is table
    assert calls.named("orderings") == [(({"a": COMPARE_KEYS,
                                           "b": {**COMPARE_KEYS, "algos": ["ppo"]}},), {})]
    sources = {"a": str(tmp_path / "compare_results.json"), "b": str(other)}
    assert calls.named("render") == [((table, sources), {})]
    assert (out / "orderings.md").read_text() == "MD"
    assert json.loads((out / "orderings.json").read_text()) == {**table, "sources": sources,
                                                                "command": argv}
    assert capsys.readouterr().out.split("\n") == [
        "TCR: 2/3 pairs hold on every scenario", "task reward: 0/0 pairs hold on every scenario",
        f"wrote {out / 'orderings.md'} and {out / 'orderings.json'}", ""]
    fresh = tmp_path / "new" / "dir"
    orderings_cmd.run_orderings(_args(argv[:4] + ["--out", str(fresh)]))
    assert json.loads((fresh / "orderings.json").read_text())["command"] == argv[:4] + [
        "--out", str(fresh)]


# ------------------------------------------------------------------ plan

@pytest.mark.parametrize("width, objective, message", [
    (0, "tcr", "--width must be an integer >= 1, got 0"),
    (-3, "task", "--width must be an integer >= 1, got -3"),
    (2.0, "tcr", "--width must be an integer >= 1, got 2.0"),
    (4, "energy", "--objective must be one of ['tcr', 'task'], got 'energy'"),
])
def test_plan_arguments_are_checked(width, objective, message):
    assert _refusal(plan_cmd.check_plan_args, width, objective) == message


def test_plan_accepts_a_width_of_one():
    plan_cmd.check_plan_args(1, "task")


def test_plan_refuses_a_bad_width_before_its_folder_exists(tmp_path):
    out = tmp_path / "p"
    assert _refusal(plan_cmd.run_plan, _args(["plan", "--width", "0", "--out", str(out)])) == (
        "--width must be an integer >= 1, got 0")
    assert not out.exists()


def test_plan_wires_the_search_its_replay_and_its_files(tmp_path, monkeypatch, capsys):
    calls = Calls()
    params = NS(num_auvs=3, num_targets=5)
    monkeypatch.setattr(plan_cmd, "scenario_from_args", calls.fn("scenario", params))
    monkeypatch.setattr(plan_cmd, "best_plan", calls.fn("search", lambda *a, **k: {
        "replay": ("S0", "FINAL", "TRAJ"), "actions": np.arange(12).reshape(4, 3),
        "metrics": {"tcr": 1.5}, "search_s": 2.345}))
    monkeypatch.setattr(plan_cmd, "trajectory_to_dict", calls.fn(
        "traj", {"steps": [0, 1, 2], "metrics": {"tcr": 1.5}}))
    monkeypatch.setattr(plan_cmd, "save_scenario", calls.fn("save"))
    monkeypatch.setattr(plan_cmd, "write_json", calls.fn("write"))
    monkeypatch.setattr(plan_cmd, "plot_trajectory", calls.fn("plot"))
    monkeypatch.setattr(plan_cmd, "metrics_title", lambda m, n: f"title({m['tcr']},{n})")
    monkeypatch.setattr(plan_cmd, "metrics_line", lambda m: f"line({m['tcr']})")
    out = tmp_path / "p"
    args = _args(["plan", "--width", "3", "--objective", "task", "--out", str(out)])
    plan = plan_cmd.run_plan(args)
    assert calls.named("scenario") == [((args,), {})]
    assert calls.named("search") == [((params, 3, "task"), {"progress": True})]
    assert calls.named("traj") == [(("S0", "TRAJ", "FINAL"), {})]
    assert calls.named("save") == [((out / "scenario.json", params), {})]
    assert calls.named("write") == [
        ((out / "actions.json", {"actions": [[0, 1, 2], [3, 4, 5], [6, 7, 8]]}), {}),
        ((out / "trajectory.json", {"steps": [0, 1, 2], "metrics": {"tcr": 1.5}}), {}),
        ((out / "plan.json", {"metrics": {"tcr": 1.5}, "search_s": 2.345, "scenario": "paper",
                              "steps": 3}), {})]
    assert plan == {"metrics": {"tcr": 1.5}, "search_s": 2.345}
    assert calls.named("plot") == [((params, {"steps": [0, 1, 2], "metrics": {"tcr": 1.5}},
                                     out / "plan.png"),
                                    {"title": "best plan of beam search W=3 (objective task) on "
                                              "'paper':\ntitle(1.5,5)"})]
    assert capsys.readouterr().out.split("\n") == [
        "beam search, width 3, objective task, on 'paper' ...",
        "best plan in 2.3 s: line(1.5)",
        f"wrote {out}/actions.json, trajectory.json, plan.json, scenario.json and plan.png", ""]
    # --no-progress, and a default folder under runs/.
    monkeypatch.setattr(plan_cmd, "default_run_dir", lambda kind: tmp_path / f"runs-{kind}")
    plan_cmd.run_plan(_args(["plan", "--no-progress"]))
    assert calls.named("search")[-1] == ((params, 32, "tcr"), {"progress": False})
    assert calls.named("save")[-1][0][0] == tmp_path / "runs-plan" / "scenario.json"
    # Results already there are kept unless --overwrite.
    (out / "plan.json").write_text("old")
    assert _refusal(plan_cmd.run_plan, _args(["plan", "--out", str(out)])).startswith(
        f"--out '{out}' already holds results")
    plan_cmd.run_plan(_args(["plan", "--out", str(out), "--overwrite"]))


# ------------------------------------------------------------------ reproduce

def test_reproduce_wires_the_record_and_returns_the_exit_status(monkeypatch, capsys):
    calls = Calls()
    record = {"command": ["compare", "--seeds", "2"], "source": "F.json",
              "runs": {"ddqn": {"provenance": {"numerics": "portable"}}}}
    rows = [{"identical": True, "verdict": "identical"}, {"identical": False,
                                                          "verdict": "consistent"},
            {"identical": False, "verdict": "consistent"}]
    monkeypatch.setattr(reproduce_cmd, "load_record", calls.fn("load", record))
    monkeypatch.setattr(reproduce_cmd, "reproduce", calls.fn("reproduce", rows))
    monkeypatch.setattr(reproduce_cmd, "format_table", lambda r: "TABLE")
    monkeypatch.setattr(reproduce_cmd, "exit_status", calls.fn("status", 3))
    monkeypatch.setattr(reproduce_cmd, "apply_profile", calls.fn("apply"))
    args = _args(["reproduce", "F.json", "--seeds", "0", "1", "--algos", "ddqn", "--out", "O",
                  "--no-progress"])
    assert reproduce_cmd.run_reproduce(args) == 3
    assert calls.named("load") == [(("F.json",), {})]
    assert calls.named("reproduce") == [((record,), {"seeds": [0, 1], "algos": ["ddqn"],
                                                     "out_dir": "O", "progress": False})]
    assert calls.named("apply") == [(("portable",), {})]
    assert calls.named("status") == [((rows,), {})]
    assert capsys.readouterr().out.split("\n") == [
        "the record was computed under --numerics portable: re-running under it",
        "recorded command: python experiments/run.py compare --seeds 2", "TABLE",
        "1 of 3 seed runs bit-identical to 'F.json', 2 more statistically consistent with it", ""]


def test_reproduce_without_a_command_or_consistent_rows(monkeypatch, capsys):
    record = {"source": "R", "runs": {}}
    monkeypatch.setattr(reproduce_cmd, "load_record", lambda f: record)
    monkeypatch.setattr(reproduce_cmd, "reproduce", lambda *a, **k: [
        {"identical": True, "verdict": "identical"}])
    monkeypatch.setattr(reproduce_cmd, "format_table", lambda r: "T")
    monkeypatch.setattr(reproduce_cmd, "apply_profile", lambda name: None)
    monkeypatch.setattr(reproduce_cmd, "default_profile", lambda: "native")
    assert reproduce_cmd.run_reproduce(_args(["reproduce", "R"])) == 0
    assert capsys.readouterr().out.split("\n") == [
        "T", "1 of 1 seed runs bit-identical to 'R'", ""]


def test_a_bad_record_is_a_usage_error(monkeypatch):
    def bad(path):
        raise reproduce_cmd.RecordError(f"'{path}' holds no record")

    monkeypatch.setattr(reproduce_cmd, "load_record", bad)
    assert _refusal(reproduce_cmd.run_reproduce, _args(["reproduce", "X"])) == "'X' holds no record"


@pytest.mark.parametrize("runs, chosen, applied, said", [
    ({"a": {"provenance": {"numerics": "native"}}}, None, "native", False),
    ({"a": {"provenance": {"numerics": "portable"}}, "b": {"provenance": {"numerics": "portable"}}},
     None, "portable", True),
    ({"a": {"provenance": {"numerics": "portable"}}}, "native", "native", False),
    ({"a": {"provenance": {"numerics": "portable"}}, "b": {"provenance": {"numerics": "native"}}},
     None, "DEFAULT", False),
    ({"a": {"provenance": {"numerics": "custom"}}, "b": {}}, None, "DEFAULT", False),
    ({"a": {"provenance": None}, "b": {"provenance": {"numerics": "portable"}}}, None,
     "portable", True),
])
def test_reproduce_reruns_under_the_recorded_profile(runs, chosen, applied, said, monkeypatch,
                                                     capsys):
    seen = []
    monkeypatch.setattr(reproduce_cmd, "apply_profile", seen.append)
    monkeypatch.setattr(reproduce_cmd, "default_profile", lambda: "DEFAULT")
    reproduce_cmd._apply_numerics({"runs": runs}, chosen)
    assert seen == [applied]
    assert capsys.readouterr().out == (
        f"the record was computed under --numerics {applied}: re-running under it\n" if said else "")


def test_a_bad_profile_in_reproduce_is_a_usage_error(monkeypatch):
    def refuse(name):
        raise ValueError(f"no {name}")

    monkeypatch.setattr(reproduce_cmd, "apply_profile", refuse)
    assert _refusal(reproduce_cmd._apply_numerics, {"runs": {}}, "x") == "no x"


# ------------------------------------------------------------------ rollout and replay

def test_rollout_refuses_a_bad_policy_before_its_folder_exists(tmp_path):
    out = tmp_path / "r"
    with pytest.raises(UsageError):
        rollout_cmd.run_rollout(_args(["rollout", "--policy", "nonsense", "--out", str(out)]))
    assert not out.exists()


def test_rollout_wires_the_policy_the_episode_and_its_files(tmp_path, monkeypatch, capsys):
    calls = Calls()
    params = NS(num_auvs=2, num_targets=4)
    monkeypatch.setattr(rollout_cmd, "scenario_from_args", calls.fn("scenario", params))
    monkeypatch.setattr(rollout_cmd, "policies_from_specs", calls.fn(
        "policies", lambda specs, budget, sizes: {specs[0]: "POLICY"}))
    monkeypatch.setattr(rollout_cmd, "play", calls.fn(
        "play", ("S0", "SF", NS(actions=np.array([[1, 2], [3, 4], [5, 6]])))))
    data = {"steps": [0, 1], "metrics": {"tcr": 2.0}}
    monkeypatch.setattr(rollout_cmd, "trajectory_to_dict", calls.fn("traj", data))
    monkeypatch.setattr(rollout_cmd, "save_scenario", calls.fn("save"))
    monkeypatch.setattr(rollout_cmd, "write_json", calls.fn("write"))
    monkeypatch.setattr(rollout_cmd, "plot_trajectory", calls.fn("plot"))
    monkeypatch.setattr(rollout_cmd, "metrics_title", lambda m, n: f"title({m['tcr']},{n})")
    monkeypatch.setattr(rollout_cmd, "metrics_line", lambda m: f"line({m['tcr']})")
    out = tmp_path / "r"
    args = _args(["rollout", "--policy", "assign", "--seed", "5", "--search-budget", "2",
                  "--out", str(out)])
    assert rollout_cmd.run_rollout(args) is data
    assert calls.named("scenario") == [((args,), {})]
    assert calls.named("policies") == [((["assign"], 2, [(2, 4)]), {})]
    (key, p, policy), _ = calls.named("play")[0]
    assert np.asarray(key).tolist() == [0, 5] and p is params and policy == "POLICY"
    (s0, traj, sf), _ = calls.named("traj")[0]
    assert (s0, sf) == ("S0", "SF") and traj.actions.shape == (3, 2)
    assert calls.named("save") == [((out / "scenario.json", params), {})]
    assert calls.named("write") == [((out / "actions.json", {"actions": [[1, 2], [3, 4]]}), {}),
                                    ((out / "trajectory.json", data), {})]
    assert calls.named("plot") == [((params, data, out / "rollout.png"),
                                    {"title": "policy 'assign' on 'paper' (seed 5):\ntitle(2.0,4)"})]
    assert capsys.readouterr().out.split("\n") == [
        "assign policy on scenario 'paper' (seed 5):", "line(2.0)",
        f"wrote {out}/trajectory.json, actions.json, scenario.json and rollout.png", ""]
    monkeypatch.setattr(rollout_cmd, "default_run_dir", lambda kind: tmp_path / f"d-{kind}")
    rollout_cmd.run_rollout(_args(["rollout"]))
    assert calls.named("save")[-1][0][0] == tmp_path / "d-rollout" / "scenario.json"
    assert calls.named("policies")[-1][0] == (["greedy"], None, [(2, 4)])
    (out / "rollout.png").write_text("old")
    assert _refusal(rollout_cmd.run_rollout, _args(["rollout", "--out", str(out)])).startswith(
        f"--out '{out}' already holds results")


@pytest.mark.parametrize("content, message", [
    ([[0, 1, 2]], "must be an object with the single key 'actions'"),
    ({"actions": [[0, 1, 2]], "more": 1}, "must be an object with the single key 'actions'"),
    ({"actions": []}, "'actions' must be a non-empty list of rows"),
    ({"actions": {"a": 1}}, "'actions' must be a non-empty list of rows"),
    ({"actions": [[0, 1, 2], [0, 1]]}, "row 1 must list 3 actions (one per AUV), got [0, 1]"),
    ({"actions": [5]}, "row 0 must list 3 actions (one per AUV), got 5"),
])
def test_replay_refuses_a_bad_actions_file_before_writing(content, message, tmp_path):
    path = tmp_path / "a.json"
    path.write_text(json.dumps(content))
    out = tmp_path / "t" / "t.json"
    args = _args(["replay", "--actions", str(path), "--out", str(out)])
    sep = " " if message.startswith("must") else ": "
    assert _refusal(rollout_cmd.run_replay, args) == f"actions file '{path}'{sep}{message}"
    assert not out.parent.exists()


def test_replay_names_a_missing_actions_file(tmp_path):
    args = _args(["replay", "--actions", str(tmp_path / "no.json"), "--out", str(tmp_path / "t")])
    assert _refusal(rollout_cmd.run_replay, args) == (
        f"actions file '{tmp_path / 'no.json'}' does not exist")


def test_replay_wires_the_checked_actions_and_writes_the_trajectory(tmp_path, monkeypatch, capsys):
    calls = Calls()
    params = NS(num_auvs=2, num_targets=4)
    monkeypatch.setattr(rollout_cmd, "scenario_from_args", lambda args: params)
    monkeypatch.setattr(rollout_cmd, "check_actions", calls.fn("check", "ACTIONS"))
    monkeypatch.setattr(rollout_cmd, "jax", NS(jit=lambda f: f))
    monkeypatch.setattr(rollout_cmd, "replay", calls.fn("replay", ("S0", "SF", "TRAJ")))
    data = {"steps": [0], "metrics": {"tcr": 1.0}}
    monkeypatch.setattr(rollout_cmd, "trajectory_to_dict", calls.fn("traj", data))
    monkeypatch.setattr(rollout_cmd, "write_json", calls.fn("write"))
    monkeypatch.setattr(rollout_cmd, "metrics_line", lambda m: f"line({m['tcr']})")
    path = tmp_path / "a.json"
    path.write_text(json.dumps({"actions": [[0, 1], [2, 3]]}))
    out = tmp_path / "sub" / "t.json"
    assert rollout_cmd.run_replay(_args(["replay", "--actions", str(path), "--out", str(out)])) is data
    assert calls.named("check") == [(([[0, 1], [2, 3]], 2), {})]
    assert calls.named("replay") == [((params, "ACTIONS"), {})]
    assert calls.named("traj") == [(("S0", "TRAJ", "SF"), {})]
    assert calls.named("write") == [((out, data), {})]
    assert out.parent.is_dir()
    assert capsys.readouterr().out.split("\n") == ["replayed 1 of 2 steps:", "line(1.0)",
                                                   f"wrote {out}", ""]
    out.write_text("old")
    args = _args(["replay", "--actions", str(path), "--out", str(out)])
    assert _refusal(rollout_cmd.run_replay, args) == f"'{out}' exists; pass --overwrite to replace it"
    rollout_cmd.run_replay(_args(["replay", "--actions", str(path), "--out", str(out),
                                  "--overwrite"]))


# ------------------------------------------------------------------ study

def _study_args(tmp_path, *extra, values=("0.2", "0.5")):
    return _args(["study", "--param", "eta", "--values", *values, "--out", str(tmp_path / "s"),
                  *extra])


def test_study_settings_record(tmp_path):
    args = _study_args(tmp_path, "--algo", "ddqn", "--seed", "2", "--seeds", "3", "--episodes",
                       "8", "--envs", "2", "--set", "lr=0.1", "--scenario", "random", "--auvs",
                       "2", "--targets", "4")
    assert study_cmd._settings(args) == {
        "command": "study", "algo": "ddqn", "param": "eta", "values": ["0.2", "0.5"],
        "scenario": "random", "seed": 2, "seeds": 3, "episodes": 8, "envs": 2,
        "set": ["lr=0.1"], "auvs": 2, "targets": 4}
    assert study_cmd._settings(_study_args(tmp_path))["set"] == []


def test_study_param_must_be_a_studiable_config_field():
    text = _refusal(study_cmd.check_param, "etaa")
    assert text.startswith("--param 'etaa' is not a config field; close matches: eta")
    assert 1 <= len(text.split("close matches: ")[1].split(", ")) <= 5
    text = _refusal(study_cmd.check_param, "zzqqxxv")
    from apaa_jax.training.config import TrainConfig

    assert text == ("--param 'zzqqxxv' is not a config field; known fields: "
                    + ", ".join(sorted(TrainConfig().flat())))
    assert _refusal(study_cmd.check_param, "seed") == (
        "--param 'seed' cannot be studied: the seeds are the study's replicates (--seed)")
    assert _refusal(study_cmd.check_param, "network") == (
        "--param 'network' cannot be studied: the study trains the paper's network (network=mlp)")
    study_cmd.check_param("eta")


@pytest.mark.parametrize("param, value, folder", [
    ("eta", "0.5", "eta=0.5"), ("lr", "1e-3", "lr=1e-3"), ("x", "a/b c", "x=a_b_c"),
    ("x", "+1.5_x", "x=+1.5_x"), ("x", "ä=*", "x=___"),
])
def test_a_value_s_folder_name_keeps_only_safe_characters(param, value, folder):
    assert study_cmd.folder_name(param, value) == folder


def test_value_configs_check_every_value(tmp_path):
    configs = study_cmd.value_configs(_study_args(tmp_path, "--scenario", "random"))
    assert [c.get("eta") for c in configs] == [0.2, 0.5]
    assert all(c.algo == "apaa" and c.get("random_scenarios") is False for c in configs)
    args = _study_args(tmp_path, values=("0.5",))
    assert _refusal(study_cmd.value_configs, args) == (
        "--values needs at least 2 values of 'eta', got 1 (0.5)")
    assert _refusal(study_cmd.value_configs, NS(**{**vars(args), "values": []})) == (
        "--values needs at least 2 values of 'eta', got 0 (none)")
    assert _refusal(study_cmd.value_configs, _study_args(tmp_path, "--set", "eta=0.3")) == (
        "conflicting options: --set eta=0.3 conflicts with --param eta (the studied field), "
        "which sets 'eta' for this command")
    assert _refusal(study_cmd.value_configs, _study_args(tmp_path, values=("0.5", "0.50"))) == (
        "--values 0.5 and 0.50 are the same eta (0.5); give each value once")
    assert _refusal(study_cmd.value_configs, _study_args(tmp_path, values=("0.5", "abc"))
                    ).startswith("--values abc: ")
    # An error of another option is the same for every value: not tied to one.
    text = _refusal(study_cmd.value_configs, _study_args(tmp_path, "--episodes", "7", "--envs", "2"))
    assert not text.startswith("--values") and "7" in text
    assert _refusal(study_cmd.value_configs, _study_args(
        tmp_path, "--set", "network=attention", "--set", "apaa_key=weight")
    ) == "network=attention: the study trains the paper's network (network=mlp)"
    three = study_cmd.value_configs(_study_args(tmp_path, values=("0.1", "0.2", "0.3")))
    assert [c.get("eta") for c in three] == [0.1, 0.2, 0.3]


class M(__import__("typing").NamedTuple):
    tcr: object
    task_reward: object
    collisions: object


class F(__import__("typing").NamedTuple):
    metrics: object


def test_references_are_the_random_mean_and_the_best_allocator(monkeypatch):
    import jax.numpy as jnp

    table = {"greedy": (1.0, 2.0, 0.0), "assign": (3.0, 5.0, 1.0), "random": None}
    monkeypatch.setattr(study_cmd, "ALLOCATORS", ("greedy", "assign"))
    monkeypatch.setattr(study_cmd, "policy_from_spec", lambda name: name)
    seen_keys = []

    def rollout(key, p, policy):
        if policy == "random":
            seen_keys.append(key.shape)
            # A metric that depends on the key: k0 + k1 of each split key, averaged.
            k = key.astype(jnp.float32)
            return None, F(M(k[0] + p, k[1], jnp.float32(2.0)))
        tcr, task, col = table[policy]
        return None, F(M(jnp.float32(tcr) + p, jnp.float32(task), jnp.float32(col)))

    monkeypatch.setattr(study_cmd, "rollout", rollout)
    monkeypatch.setattr(study_cmd, "metrics_to_dict", lambda m: {
        "tcr": float(m.tcr), "task_reward": float(m.task_reward), "collisions": float(m.collisions)})
    refs, allocators = study_cmd.references(jnp.float32(10.0))
    assert allocators == {"greedy": {"tcr": 11.0, "task_reward": 2.0, "collisions": 0.0},
                          "assign": {"tcr": 13.0, "task_reward": 5.0, "collisions": 1.0}}
    import jax

    keys = np.asarray(jax.random.split(jax.random.PRNGKey(0), 64)).astype(np.float64)
    assert refs["random"] == {"tcr": pytest.approx(keys[:, 0].mean() + 10.0),
                              "task_reward": pytest.approx(keys[:, 1].mean()), "collisions": 2.0,
                              "how": "random: the mean of 64 episodes"}
    assert refs["assign (best allocator)"] == {
        "tcr": 13.0, "task_reward": 5.0, "collisions": 1.0,
        "how": "assign: the best of the allocators greedy, assign by task reward, one "
               "(deterministic) episode"}
    assert list(refs) == ["random", "assign (best allocator)"]


def test_study_refuses_before_anything_is_written(tmp_path, no_training):
    for args in (_args(["study", "--param", "seed", "--values", "1", "2", "--out",
                        str(tmp_path / "s")]),
                 _study_args(tmp_path, values=("0.5",)),
                 _study_args(tmp_path, "--auvs", "2")):
        with pytest.raises(UsageError):
            study_cmd.run_study(args)
    assert not (tmp_path / "s").exists()


def test_study_wires_every_value_the_references_and_the_report(tmp_path, monkeypatch, capsys):
    calls = Calls()
    params = NS(num_auvs=3, num_targets=5)
    m = study_cmd
    monkeypatch.setattr(m, "scenario_from_args", calls.fn("scenario", params))
    sets_seen = []

    def train_all(algos, one, p, out, label, owned, where=""):
        calls.log.append(("train", (algos, p, out, label, owned), {"where": where}))
        sets_seen.append(list(one.set))
        return {algos[0]: NS(summary={"wall_s": 1.5, "compile_s": 0.5, "x": 1},
                             value=one.set[-1])}

    monkeypatch.setattr(m, "train_all", train_all)
    monkeypatch.setattr(m, "checkpoint_here", calls.fn("checkpoint"))
    monkeypatch.setattr(m, "references", calls.fn("refs", ({"random": "R"}, {"greedy": "G"})))
    monkeypatch.setattr(m, "metric_bounds", lambda p: "BOUNDS")
    per_value = {v: {"final_tcr": f"F{v}", "eval_task_reward": f"E{v}", "convergence": f"C{v}"}
                 for v in ("0.2", "0.5")}
    monkeypatch.setattr(m, "report", NS(
        study_statistics=calls.fn("stats", {"per_value": per_value, "best": "0.5"}),
        render_report=calls.fn("render", "REPORT")))
    monkeypatch.setattr(m, "plot_study", calls.fn("plot"))
    monkeypatch.setattr(m, "provenance", lambda: {"p": 1})
    monkeypatch.setattr(m, "write_json", calls.fn("write"))
    args = _study_args(tmp_path, "--set", "lr=0.1", "--seeds", "2")
    out = tmp_path / "s"
    result = m.run_study(args)
    assert json.loads((out / "study_settings.json").read_text()) == m._settings(args)
    assert [(a, k) for n, a, k in calls.log if n == "train"] == [
        ((["apaa"], params, out / "eta=0.2", "paper", {"algo": "--algo"}), {"where": "eta=0.2 "}),
        ((["apaa"], params, out / "eta=0.5", "paper", {"algo": "--algo"}), {"where": "eta=0.5 "})]
    assert sets_seen == [["lr=0.1", "eta=0.2"], ["lr=0.1", "eta=0.5"]]
    assert args.set == ["lr=0.1"]  # the command's own args are left alone
    assert calls.named("checkpoint") == [((args, "the reference policies and the report are "
                                                 "not done"), {})]
    assert calls.named("refs") == [((params,), {})]
    (values, results, bounds, refs), _ = calls.named("stats")[0]
    assert values == ["0.2", "0.5"] and bounds == "BOUNDS" and refs == {"random": "R"}
    assert {v: r.value for v, r in results.items()} == {"0.2": "eta=0.2", "0.5": "eta=0.5"}
    expected = {"settings": m._settings(args), "per_value": per_value, "best": "0.5",
                "allocators": {"greedy": "G"},
                "runs": {"0.2": "eta=0.2/apaa", "0.5": "eta=0.5/apaa"},
                "training": {v: {"wall_s": 1.5, "compile_s": 0.5} for v in ("0.2", "0.5")},
                "command": args._argv, "provenance": {"p": 1}}
    assert result == expected
    assert calls.named("write") == [((out / "study.json", expected), {})]
    assert calls.named("plot") == [(("eta", ["0.2", "0.5"],
                                     [("final TCR", ["F0.2", "F0.5"], "tcr"),
                                      ("greedy-eval task reward", ["E0.2", "E0.5"], "task_reward"),
                                      ("convergence episode", ["C0.2", "C0.5"], None)],
                                     out / "study.png"),
                                    {"references": {"random": "R"},
                                     "title": "APAA on 'paper': eta study, mean over 2 seeds per "
                                              "value with intervals (report.md); dashed: "
                                              "reference policies"})]
    assert calls.named("render") == [((m._settings(args), {"per_value": per_value,
                                                           "best": "0.5"}), {})]
    assert (out / "report.md").read_text() == "REPORT"
    assert capsys.readouterr().out == f"wrote {out}/report.md, study.png and study.json\n"


def test_study_names_the_value_a_ctrl_c_stopped_in(tmp_path, monkeypatch):
    monkeypatch.setattr(study_cmd, "scenario_from_args", lambda args: "P")

    def train_all(algos, one, *a, **k):
        if one.set[-1] == "eta=0.5":
            raise interrupt.Interrupted(2, 4)
        return {algos[0]: NS(summary={})}

    monkeypatch.setattr(study_cmd, "train_all", train_all)
    with pytest.raises(interrupt.Interrupted) as err:
        study_cmd.run_study(_study_args(tmp_path, values=("0.2", "0.5", "0.8")))
    assert err.value.where == "eta=0.5, value 2 of 3"


# ------------------------------------------------------------------ sweep

def _sweep_args(*extra):
    return _args(["sweep", "--out", "SW", *extra])


def test_sweep_member_options_carry_only_what_was_typed():
    assert sweep_cmd._config_argv(_sweep_args()) == ["--algo", "ddqn"]
    assert sweep_cmd._config_argv(_sweep_args("--preset", "generalist")) == [
        "--preset", "generalist"]
    assert sweep_cmd._config_argv(_sweep_args("--preset", "generalist", "--algo", "ppo")) == [
        "--algo", "ppo", "--preset", "generalist"]
    assert sweep_cmd._config_argv(_sweep_args("--episodes", "20", "--envs", "2", "--set", "lr=1",
                                              "--set", "gamma=0.9")) == [
        "--algo", "ddqn", "--episodes", "20", "--envs", "2", "--set", "lr=1", "--set", "gamma=0.9"]
    assert sweep_cmd._config_argv(_sweep_args(), episodes=30) == [
        "--algo", "ddqn", "--episodes", "30"]
    assert sweep_cmd._config_argv(_sweep_args("--episodes", "20"), episodes=30)[-1] == "30"
    assert sweep_cmd._member_argv(_sweep_args("--seed", "3", "--seeds", "4", "--scenario",
                                              "random", "--auvs", "2", "--targets", "6")) == [
        "--algo", "ddqn", "--scenario", "random", "--seed", "3", "--seeds", "4", "--auvs", "2",
        "--targets", "6", "--out", "SW"]


def test_a_distributed_member_joins_with_its_rank(monkeypatch):
    calls = Calls()
    monkeypatch.setattr(sweep_cmd, "train_member", calls.fn("member", "INFO"))
    monkeypatch.setattr(sweep_cmd, "scenario_from_args", lambda args: "PARAMS")
    args = _sweep_args("--runtime", "distributed", "--coordinator", "h:1", "--num-processes",
                       "2", "--process-id", "1", "--resume", "--episodes", "6", "--seeds", "3")
    assert sweep_cmd.run_sweep(args) == "INFO"
    (config, make, out, label), kw = calls.named("member")[0]
    assert (config.algo, config.paper.episodes, config.num_seeds) == ("ddqn", 6, 3)
    assert make() == "PARAMS" and out == Path("SW") and label == "paper"
    assert kw == {"coordinator": "h:1", "num_processes": 2, "process_id": 1, "resume": True,
                  "overwrite": False, "progress": True}

    def bad(*a, **k):
        raise ValueError("3 seeds do not divide over 2 devices")

    monkeypatch.setattr(sweep_cmd, "train_member", bad)
    args = _sweep_args("--runtime", "distributed", "--cluster", "--overwrite", "--no-progress")
    assert _refusal(sweep_cmd.run_sweep, args) == "3 seeds do not divide over 2 devices"


@pytest.mark.parametrize("flag", [["--coordinator", "h:1"], ["--num-processes", "2"],
                                  ["--process-id", "0"], ["--cluster"]])
def test_any_rank_option_makes_a_member_and_none_the_launcher(flag, monkeypatch):
    monkeypatch.setattr(sweep_cmd, "run_member", lambda args: "member")
    monkeypatch.setattr(sweep_cmd, "launch_distributed", lambda args: "launcher")
    assert sweep_cmd.run_sweep(_sweep_args("--runtime", "distributed", *flag)) == "member"
    assert sweep_cmd.run_sweep(_sweep_args("--runtime", "distributed")) == "launcher"
    assert _refusal(sweep_cmd.run_sweep, _sweep_args("--runtime", "distributed", "--set",
                                                     "num_seeds=2")) == (
        "conflicting options: --set num_seeds=2 conflicts with --seeds, which sets 'num_seeds' "
        "for this command")


@pytest.mark.parametrize("extra, message", [
    (["--workers", "0"], "--workers must be >= 1, got 0"),
    (["--seeds", "0"], "--seeds must be >= 1, got 0"),
    (["--set", "seed_offset=2"], "conflicting options: --set seed_offset=2 conflicts with the "
                                 "sweep (it splits --seeds over --workers), which sets "
                                 "'seed_offset' for this command"),
])
def test_sweep_refuses_before_anything_is_written(extra, message, tmp_path):
    out = tmp_path / "sw"
    assert _refusal(sweep_cmd.run_sweep, _args(["sweep", "--out", str(out), *extra])) == message
    assert not out.exists()


class Reached(Exception):
    """Raised by a fake to show that a command got past its checks."""


def test_sweep_accepts_one_worker_and_one_seed(tmp_path, monkeypatch):
    def reached(args):
        raise Reached

    monkeypatch.setattr(sweep_cmd, "scenario_from_args", reached)
    with pytest.raises(Reached):
        sweep_cmd.run_sweep(_args(["sweep", "--out", str(tmp_path), "--workers", "1", "--seeds",
                                   "1"]))


def test_the_distributed_launcher_starts_every_rank(tmp_path, monkeypatch, capsys):
    calls = Calls()
    out = tmp_path / "sw"
    monkeypatch.setattr(sweep_cmd, "free_port", lambda: 4321)
    monkeypatch.setattr(sweep_cmd.options, "launcher", lambda relative=True: ["PY", "RUN"])

    def run_processes(*a, **k):
        calls.log.append(("run", a, k))
        (out / "sweep.json").write_text(json.dumps({"rows": 5}))
        return [], 8.0

    monkeypatch.setattr(sweep_cmd, "run_processes", run_processes)
    args = _args(["sweep", "--runtime", "distributed", "--out", str(out), "--workers", "2",
                  "--seeds", "4", "--episodes", "10"])
    info = sweep_cmd.launch_distributed(args)
    member = sweep_cmd._member_argv(args)
    (cmds, logs, labels, runs, total, progress, desc, episodes, what), kw = calls.named("run")[0]
    assert cmds == [["PY", "RUN", "sweep", "--runtime", "distributed", "--coordinator",
                     "localhost:4321", "--num-processes", "2", "--process-id", str(w),
                     "--overwrite", "--no-progress", *member] for w in range(2)]
    assert logs == [(out / "process-0.log", "w"), (out / "process-1.log", "w")]
    assert labels == ["process 0 of 2", "process 1 of 2"] and runs == [(out, 4)]
    assert (total, progress, desc, episodes, what, kw) == (
        40, True, "ddqn x4 seeds, distributed", 10, "2 processes", {})
    assert info == {"rows": 5, "launcher_wall_s": 8.0}
    assert json.loads((out / "sweep.json").read_text()) == info
    assert capsys.readouterr().out == (
        f"4 seeds x 10 episodes on 2 jax.distributed process(es) in 8.0 s (5 seed-episodes/s); "
        f"wrote {out}/metrics.csv and eval.csv\n")
    # --resume keeps the folder and passes --resume on; a failed rank is a usage error.
    monkeypatch.setattr(sweep_cmd, "run_processes", lambda *a, **k: (
        calls.log.append(("run", a, k)) or ([1], 2.0)))
    args = _args(["sweep", "--runtime", "distributed", "--out", str(out), "--resume",
                  "--workers", "3", "--no-progress"])
    assert _refusal(sweep_cmd.launch_distributed, args) == (
        f"sweep processes [1] failed; see {out}/process-<w>.log")
    cmds = calls.named("run")[-1][0][0]
    assert len(cmds) == 3 and all("--resume" in c and "--overwrite" not in c for c in cmds)
    assert calls.named("run")[-1][0][5] is False
    (out / "old.txt").write_text("x")
    with pytest.raises(UsageError):
        sweep_cmd.launch_distributed(_args(["sweep", "--runtime", "distributed", "--out",
                                            str(out)]))


def test_a_resumed_sweep_takes_only_the_resumable_fields_given(monkeypatch):
    from apaa_jax.training.config import TrainConfig

    stored = {"config": TrainConfig(episodes=40, num_seeds=4).to_dict()}
    config, changes = sweep_cmd.resumed_config(_sweep_args("--resume"), stored)
    assert config == TrainConfig.from_dict(stored["config"]) and changes == []
    config, changes = sweep_cmd.resumed_config(
        _sweep_args("--resume", "--episodes", "60", "--set", "keep_checkpoints=5", "--set",
                    "lr=0.5", "--seeds", "9"), stored)
    assert config.paper.episodes == 60 and config.get("keep_checkpoints") == 5
    assert config.num_seeds == 4 and config.get("lr") == TrainConfig().get("lr")
    assert changes == ["episodes=60", "keep_checkpoints=5"]
    assert _refusal(sweep_cmd.resumed_config, _sweep_args("--resume", "--episodes", "0"),
                    stored) == "config field 'episodes' must be an integer >= 1, got 0"


def _fake_sweep(monkeypatch, calls, out, failed=()):
    m = sweep_cmd
    monkeypatch.setattr(m, "scenario_from_args", calls.fn("scenario", "PARAMS"))
    monkeypatch.setattr(m.options, "launcher", lambda relative=True: ["PY", "RUN"])
    monkeypatch.setattr(m, "write_record", calls.fn("record"))
    monkeypatch.setattr(m, "run_processes", calls.fn("run", (list(failed), 4.0)))
    monkeypatch.setattr(m, "merge_workers", calls.fn("merge", {
        "episodes": 10, "seed_episodes_per_s": 12.5, "rows": 30, "iterations": 7,
        "seed_iterations_per_s": 3.25}))
    monkeypatch.setattr(m, "write_json", calls.fn("write"))


def test_a_processes_sweep_splits_the_seeds_over_workers(tmp_path, monkeypatch, capsys):
    calls = Calls()
    out = tmp_path / "sw"
    _fake_sweep(monkeypatch, calls, out)
    args = _args(["sweep", "--out", str(out), "--seeds", "5", "--workers", "2", "--episodes",
                  "10", "--seed", "3"])
    info = sweep_cmd.run_sweep(args)
    assert calls.named("scenario") == [((args,), {})]
    (o, config, params, label, blocks), _ = calls.named("record")[0]
    assert (o, params, label, blocks) == (out, "PARAMS", "paper", [(0, 3), (3, 2)])
    assert config.num_seeds == 5 and config.paper.episodes == 10
    (cmds, logs, labels, runs, total, progress, desc, length, what), kw = calls.named("run")[0]
    assert cmds == [["PY", "RUN", "train", "--algo", "ddqn", "--episodes", "10", "--scenario",
                     "paper", "--seed", "3", "--seeds", str(n), "--set", f"seed_offset={off}",
                     "--out", str(out / f"worker-{w}"), "--no-progress", "--overwrite",
                     "--auvs", "3", "--targets", "5"]
                    for w, (off, n) in enumerate([(0, 3), (3, 2)])]
    assert logs == [(out / "worker-0.log", "w"), (out / "worker-1.log", "w")]
    assert labels == ["worker 0: seeds 0..2", "worker 1: seeds 3..4"]
    assert runs == [(out / "worker-0", 3), (out / "worker-1", 2)]
    assert (total, progress, desc, length, what, kw) == (
        50, True, "ddqn x5 seeds, 2 workers", 10, "2 workers", {"unit": "ep"})
    (o, blocks, config, wall, label), _ = calls.named("merge")[0]
    assert (o, blocks, wall, label) == (out, [(0, 3), (3, 2)], 4.0, "paper")
    assert info == {"algo": "ddqn", "episodes": 10, "seed_episodes_per_s": 12.5, "rows": 30,
                    "iterations": 7, "seed_iterations_per_s": 3.25}
    assert calls.named("write") == [((out / "sweep.json", info), {})]
    assert capsys.readouterr().out == (
        f"5 seeds x 10 episodes on 2 worker(s) in 4.0 s (12.5 seed-episodes/s); merged 30 rows "
        f"into {out}/metrics.csv and eval.csv; wrote config.json, checkpoints/, summary.json and "
        "learning_curves.png\n")


def test_a_sweep_uses_no_more_workers_than_seeds_and_names_failed_ones(tmp_path, monkeypatch):
    calls = Calls()
    out = tmp_path / "sw"
    _fake_sweep(monkeypatch, calls, out, failed=[0])
    args = _args(["sweep", "--out", str(out), "--seeds", "1", "--workers", "4", "--no-progress"])
    assert _refusal(sweep_cmd.run_sweep, args) == (
        f"sweep workers [0] failed; see {out}/worker-<w>.log")
    assert calls.named("record")[0][0][4] == [(0, 1)]
    assert calls.named("run")[0][0][5] is False
    assert calls.named("merge") == []


def test_a_resumed_sweep_resumes_checkpointed_workers_and_updates_its_record(tmp_path,
                                                                            monkeypatch):
    from apaa_jax.training.config import TrainConfig

    calls = Calls()
    out = tmp_path / "sw"
    (out / "worker-0" / "checkpoints" / "40").mkdir(parents=True)
    (out / "worker-1").mkdir()
    _fake_sweep(monkeypatch, calls, out)
    stored = {"config": TrainConfig(episodes=40, num_seeds=2).to_dict(), "meta": "M"}
    monkeypatch.setattr(sweep_cmd, "check_resume", calls.fn("check", stored))
    args = _args(["sweep", "--out", str(out), "--resume", "--seeds", "2", "--set", "episodes=60"])
    sweep_cmd.run_sweep(args)
    (o, config, params, n_blocks, workers), _ = calls.named("check")[0]
    assert (o, params, n_blocks, workers) == (out, "PARAMS", 2, 2)
    assert calls.named("record") == []
    cmds = calls.named("run")[0][0][0]
    assert cmds[0] == ["PY", "RUN", "train", "--out", str(out / "worker-0"), "--resume",
                       "--no-progress", "--set", "episodes=60"]
    assert cmds[1][:5] == ["PY", "RUN", "train", "--algo", "ddqn"]
    assert calls.named("run")[0][0][1] == [(out / "worker-0.log", "a"), (out / "worker-1.log", "a")]
    (path, record), _ = calls.named("write")[0]
    assert path == out / "config.json" and record["meta"] == "M"
    assert TrainConfig.from_dict(record["config"]).paper.episodes == 60
    assert calls.named("write")[1][0][0] == out / "sweep.json"


def test_a_generalist_sweep_counts_iterations(tmp_path, monkeypatch, capsys):
    calls = Calls()
    out = tmp_path / "sw"
    _fake_sweep(monkeypatch, calls, out)
    args = _args(["sweep", "--out", str(out), "--seeds", "2", "--workers", "1", "--preset",
                  "generalist"])
    sweep_cmd.run_sweep(args)
    config = calls.named("record")[0][0][1]
    assert config.network == "attention"
    (cmds, _, _, _, total, _, desc, length, what), kw = calls.named("run")[0]
    its = config.generalist.iterations
    assert (total, length, kw) == (2 * its, its, {"unit": "it"})
    assert desc == f"generalist {config.algo} x2 seeds, 1 workers"
    assert "--episodes" not in cmds[0]
    assert capsys.readouterr().out == (
        f"2 seeds x 7 iterations on 1 worker(s) in 4.0 s (3.2 seed-iterations/s); merged 30 rows "
        f"into {out}/curve.csv; wrote config.json, checkpoints/, summary.json and "
        "learning_curve.png\n")


# ------------------------------------------------------------------ train

def test_train_wires_the_config_the_scenario_and_the_time_limit(tmp_path, monkeypatch, capsys):
    calls = Calls()
    monkeypatch.setattr(train_cmd, "scenario_from_args", calls.fn("scenario", "PARAMS"))
    monkeypatch.setattr(train_cmd, "train_and_report", calls.fn(
        "train", NS(summary={"stopped": True, "episodes": 7})))
    monkeypatch.setattr(options, "command_line", lambda argv: "CMD " + " ".join(argv))
    out = tmp_path / "run"
    args = _args(["train", "--out", str(out), "--episodes", "30", "--max-minutes", "0.5"])
    result = train_cmd.run_train(args)
    (config, params, o), kw = calls.named("train")[0]
    assert (config.algo, config.paper.episodes, params, o) == ("ddqn", 30, "PARAMS", out)
    assert kw == {"scenario_label": "paper", "resume": False, "overwrite": False,
                  "progress": True, "max_wall_s": 30.0}
    assert result.summary["episodes"] == 7
    assert capsys.readouterr().out == (
        f"stopped at episode 7 of 30 (past --max-minutes 0.5); resume with: CMD train --out "
        f"{out} --resume\n")
    monkeypatch.setattr(train_cmd, "train_and_report", calls.fn("train", NS(summary={})))
    monkeypatch.setattr(train_cmd, "default_run_dir", lambda kind: tmp_path / f"runs-{kind}")
    args = _args(["train", "--no-progress", "--overwrite", "--algo", "per"])
    train_cmd.run_train(args)
    (config, params, o), kw = calls.named("train")[-1]
    assert o == tmp_path / "runs-per" and args.out == str(tmp_path / "runs-per")
    assert kw["max_wall_s"] is None and kw["progress"] is False and kw["overwrite"] is True
    assert capsys.readouterr().out == ""


def test_train_resumes_with_the_run_s_settings(tmp_path, monkeypatch):
    calls = Calls()
    from apaa_jax.training.config import TrainConfig

    config = TrainConfig()
    monkeypatch.setattr(options, "resume_settings", calls.fn("resume", (config, "P", "LABEL")))
    monkeypatch.setattr(train_cmd, "train_and_report", calls.fn("train", NS(summary={})))
    args = _args(["train", "--out", str(tmp_path), "--resume"])
    train_cmd.run_train(args)
    assert calls.named("resume") == [((args, train_cmd.scenario_from_args), {})]
    (c, p, o), kw = calls.named("train")[0]
    assert (c, p, o, kw["scenario_label"], kw["resume"]) == (config, "P", tmp_path, "LABEL", True)


def test_a_generalist_stop_counts_iterations_and_its_folder_is_named_so(tmp_path, monkeypatch,
                                                                        capsys):
    monkeypatch.setattr(train_cmd, "scenario_from_args", lambda args: "P")
    monkeypatch.setattr(train_cmd, "train_and_report", lambda *a, **k: NS(
        summary={"stopped": True, "iterations": 3}))
    monkeypatch.setattr(train_cmd, "default_run_dir", lambda kind: tmp_path / kind)
    monkeypatch.setattr(options, "command_line", lambda argv: " ".join(argv))
    args = _args(["train", "--preset", "generalist", "--max-minutes", "2"])
    train_cmd.run_train(args)
    total = train_cmd.config_from_args(args).generalist.iterations
    assert capsys.readouterr().out == (
        f"stopped at iteration 3 of {total} (past --max-minutes 2); resume with: train --out "
        f"{tmp_path / 'generalist'} --resume\n")


def test_tensorboard_logging_needs_its_extra(monkeypatch):
    from apaa_jax.env.extras import MissingExtra
    from apaa_jax.training import tensorboard

    err = MissingExtra("tensorboard", "tensorboardX", "--log tensorboard")

    def missing():
        raise err

    monkeypatch.setattr(tensorboard, "check_available", missing)
    monkeypatch.setattr(train_cmd, "scenario_from_args", lambda args: "P")
    monkeypatch.setattr(train_cmd, "train_and_report", lambda *a, **k: pytest.fail("trained"))
    assert _refusal(train_cmd.run_train, _args(["train", "--log", "tensorboard"])) == str(err)
    monkeypatch.setattr(tensorboard, "check_available", lambda: None)
    monkeypatch.setattr(train_cmd, "train_and_report", lambda *a, **k: NS(summary={}))
    train_cmd.run_train(_args(["train", "--log", "tensorboard", "--out", "x"]))


# ------------------------------------------------------------------ make_current_file

MCF_OPTIONS = [
    ("--field", "eddies", None, ["eddies", "double_gyre", "scenario"], None, None, False,
     "eddies: the scenario's eddies; double_gyre: --A/--epsilon/--omega/--scale; scenario: "
     "whatever current the scenario has"),
    ("--scenario", "paper", None, None, None, None, False, "paper, random (from --seed) or a JSON file"),
    ("--seed", 0, int, None, None, None, False, "random scenario and noise seed"),
    ("--region", None, float, None, None, None, False, "override the scenario's region [m]"),
    ("--A", 0.1, float, None, None, None, False, "double gyre A [m/s]"),
    ("--epsilon", 0.25, float, None, None, None, False, "double gyre epsilon"),
    ("--omega", 2 * math.pi / 10, float, None, None, None, False, "double gyre omega [rad/s]"),
    ("--scale", None, float, None, None, None, False, "double gyre scale [m] (region / 2)"),
    ("--resolution", 0.1, float, None, None, None, False, "node spacing [m]"),
    ("--margin", 1, int, None, None, None, False, "extra nodes beyond each region edge"),
    ("--duration", 100.0, float, None, None, None, False, "last frame time [s]"),
    ("--frame-dt", 5.0, float, None, None, None, False, "time between frames [s]"),
    ("--frames", False, None, None, 0, None, False, "write a time axis even for a steady field"),
    ("--noise", 0.0, float, None, None, None, False,
     "add Gaussian noise of this sd [m/s] to every node of every frame"),
    ("--start", None, None, None, None, None, False, "write the time axis as dates from this ISO time"),
    ("--lonlat", None, float, None, 2, ("LON0", "LAT0"), False,
     "write lon/lat degrees around this origin (the region's corner (0, 0))"),
    ("--names", "plain", None, ["copernicus", "hycom", "plain"], None, None, False,
     "variable names: copernicus uo/vo, hycom water_u/water_v, plain u/v"),
    ("--depth", 1, int, None, None, None, False, "depth levels (level k: field x 0.5^k)"),
    ("--out", None, None, None, None, None, True, "NetCDF file to write"),
    ("--overwrite", False, None, None, 0, None, False, "replace --out if it exists"),
]


def test_make_current_file_options():
    p = mcf.build_parser()
    assert p.description == mcf.__doc__
    assert p.formatter_class is argparse.RawDescriptionHelpFormatter
    got = [(a.option_strings[0], a.default, a.type, a.choices, a.nargs, a.metavar, a.required,
            a.help) for a in p._actions if a.dest != "help"]  # noqa: SLF001
    assert len(got) == len(MCF_OPTIONS)
    for row, want in zip(got, MCF_OPTIONS):
        assert row[0] == want[0]
        assert row == (want[:1] + (pytest.approx(want[1]) if isinstance(want[1], float)
                                   else want[1],) + want[2:]), row[0]
    kinds = {a.option_strings[0]: type(a).__name__ for a in p._actions}  # noqa: SLF001
    assert kinds["--frames"] == kinds["--overwrite"] == "_StoreTrueAction"
    a = p.parse_args(["--out", "f.nc", "--lonlat", "5", "43.5", "--A", "0.2"])
    assert a.lonlat == [5.0, 43.5] and a.A == 0.2 and a.out == "f.nc"
    assert mcf.NAMES == {"copernicus": ("uo", "vo"), "hycom": ("water_u", "water_v"),
                         "plain": ("u", "v")}


def _mcf(tmp_path, *extra, name="f.nc"):
    out = tmp_path / name
    return out, ["--out", str(out), *extra]


def _read(path):
    import xarray as xr

    with xr.open_dataset(path, engine="h5netcdf") as ds:
        return ds.load()


def test_a_double_gyre_grid_is_written_with_its_nodes_and_frames(tmp_path, capsys):
    out, argv = _mcf(tmp_path, "--field", "double_gyre", "--resolution", "2.5", "--margin", "0",
                     "--duration", "2.5", "--frame-dt", "2.5")
    assert mcf.main(argv) == 0
    ds = _read(out)
    # region 10 m, resolution 2.5: n = 4 cells, nodes 0, 2.5, ..., 10 (no margin).
    assert ds["x"].values.tolist() == [0.0, 2.5, 5.0, 7.5, 10.0]
    assert ds["y"].values.tolist() == [0.0, 2.5, 5.0, 7.5, 10.0]
    assert ds["time"].values.tolist() == [0.0, 2.5]
    assert ds["u"].dims == ("time", "y", "x") and ds["u"].dtype == np.float32
    assert ds["v"].shape == (2, 5, 5) and ds["v"].dtype == np.float32
    # t = 0: f = xi, so u = -pi A sin(pi xi) cos(pi eta), v = pi A cos(pi xi) sin(pi eta), with
    # xi = x / 5 (scale = region / 2), A = 0.1.
    pa = math.pi * 0.1
    assert float(ds["u"][0, 0, 1]) == pytest.approx(-pa, abs=1e-6)      # x 2.5, y 0
    assert float(ds["v"][0, 0, 1]) == pytest.approx(0.0, abs=1e-6)
    assert float(ds["v"][0, 1, 0]) == pytest.approx(pa, abs=1e-6)       # x 0, y 2.5
    assert float(ds["u"][0, 1, 0]) == pytest.approx(0.0, abs=1e-6)
    # t = 2.5: omega t = pi / 2, a = 0.25, f(0.5) = 0.25 * 0.25 + 0.5 * 0.5 = 0.3125.
    assert float(ds["u"][1, 0, 1]) == pytest.approx(-pa * math.sin(math.pi * 0.3125), abs=1e-6)
    assert ds["u"].attrs == {"units": "m s-1", "long_name": "eastward current"}
    assert ds["v"].attrs == {"units": "m s-1", "long_name": "northward current"}
    assert ds["x"].attrs == {"units": "m", "long_name": "easting"}
    assert ds["y"].attrs == {"units": "m", "long_name": "northing"}
    assert ds["time"].attrs == {"units": "s", "long_name": "time from the episode start"}
    assert ds.attrs["title"] == "apaa_jax sample current: double_gyre"
    assert not (tmp_path / "f.nc.tmp").exists()
    lines = capsys.readouterr().out.split("\n")
    assert lines == [f"wrote {out}: {{'time': 2, 'y': 5, 'x': 5}}",
                     'scenario "current": ' + json.dumps({"model": "grid", "path": str(out),
                                                          "u": "u", "v": "v"}), ""]


def test_the_gyre_parameters_reach_the_field(tmp_path):
    out, argv = _mcf(tmp_path, "--field", "double_gyre", "--resolution", "5", "--margin", "1",
                     "--A", "0.2", "--epsilon", "0", "--omega", "1", "--scale", "10",
                     "--duration", "0", "--frame-dt", "1", "--region", "20")
    assert mcf.main(argv) == 0
    ds = _read(out)
    # --region 20, resolution 5: n = 4, margin 1: nodes -5, 0, ..., 25.
    assert ds["x"].values.tolist() == [-5.0, 0.0, 5.0, 10.0, 15.0, 20.0, 25.0]
    # duration 0: one frame time, padded to two ([0, frame-dt]).
    assert ds["time"].values.tolist() == [0.0, 1.0]
    # scale 10, epsilon 0: u = -pi 0.2 sin(pi x / 10) cos(pi y / 10): at x 5, y 0: -0.2 pi.
    assert float(ds["u"][0, 1, 2]) == pytest.approx(-0.2 * math.pi, abs=1e-6)
    assert float(ds["u"][1, 1, 2]) == pytest.approx(-0.2 * math.pi, abs=1e-6)  # steady swing


def test_a_steady_field_has_no_time_axis_unless_asked(tmp_path, capsys):
    out, argv = _mcf(tmp_path, "--resolution", "5")
    assert mcf.main(argv) == 0
    ds = _read(out)
    assert ds["x"].values.tolist() == [-5.0, 0.0, 5.0, 10.0, 15.0]  # margin 1 around 0, 5, 10
    assert ds["u"].dims == ("y", "x") and "time" not in ds.coords
    assert capsys.readouterr().out.split("\n")[0] == f"wrote {out}: {{'y': 5, 'x': 5}}"
    out2, argv = _mcf(tmp_path, "--resolution", "5", "--frames", "--duration", "10",
                      "--frame-dt", "5", "--names", "copernicus", name="g.nc")
    assert mcf.main(argv) == 0
    ds2 = _read(out2)
    assert ds2["time"].values.tolist() == [0.0, 5.0, 10.0]
    assert ds2["uo"].dims == ("time", "y", "x")
    # The steady eddies: every frame is the single frame of the first file.
    np.testing.assert_array_equal(ds2["uo"].values[2], ds["u"].values)
    np.testing.assert_array_equal(ds2["vo"].values[1], ds["v"].values)


def test_noise_depth_dates_and_lonlat(tmp_path, capsys):
    base, argv = _mcf(tmp_path, "--resolution", "5", "--frames", "--duration", "5",
                      "--frame-dt", "5", name="base.nc")
    assert mcf.main(argv) == 0
    out, argv = _mcf(tmp_path, "--resolution", "5", "--duration", "5", "--frame-dt", "5",
                     "--noise", "0.5", "--seed", "3", "--depth", "2", "--start",
                     "2024-01-02T00:00:00", "--lonlat", "5.0", "43.0", "--names", "hycom")
    assert mcf.main(argv) == 0
    b, ds = _read(base), _read(out)
    assert ds["water_u"].dims == ("time", "depth", "latitude", "longitude")
    assert ds["depth"].values.tolist() == [0.0, 10.0] and ds["depth"].attrs == {"units": "m"}
    assert ds["depth"].dims == ("depth",) and "depth" in ds.indexes
    assert dict(ds.sizes) == {"time": 2, "depth": 2, "latitude": 5, "longitude": 5}
    assert list(ds["time"].values) == [np.datetime64("2024-01-02T00:00:00", "ns"),
                                       np.datetime64("2024-01-02T00:00:05", "ns")]
    nodes = np.array([-5.0, 0.0, 5.0, 10.0, 15.0])
    r = 6371000.0
    lon = 5.0 + np.degrees(nodes / (r * math.cos(math.radians(43.0))))
    lat = 43.0 + np.degrees(nodes / r)
    np.testing.assert_allclose(ds["longitude"].values, lon, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ds["latitude"].values, lat, rtol=0, atol=1e-12)
    assert ds["latitude"].attrs == {"units": "degrees_north"}
    assert ds["longitude"].attrs == {"units": "degrees_east"}
    # The noise: sd 0.5, drawn once on the (frames, y, x, 2) field from default_rng(seed);
    # level 1 is level 0 times 0.5.
    noise = 0.5 * np.random.default_rng(3).standard_normal((2, 5, 5, 2))
    want = np.stack([b["u"].values, b["v"].values], -1).astype(np.float64) + noise
    np.testing.assert_allclose(ds["water_u"].values[:, 0], want[..., 0], atol=1e-6)
    np.testing.assert_allclose(ds["water_v"].values[:, 0], want[..., 1], atol=1e-6)
    np.testing.assert_allclose(ds["water_u"].values[:, 1], 0.5 * want[..., 0], atol=1e-6)
    assert capsys.readouterr().out.split("\n")[-2] == 'scenario "current": ' + json.dumps(
        {"model": "grid", "path": str(out), "u": "water_u", "v": "water_v", "origin": [5.0, 43.0],
         "start": "2024-01-02T00:00:00"})


def test_depth_levels_of_a_steady_field(tmp_path):
    out, argv = _mcf(tmp_path, "--resolution", "5", "--depth", "3")
    assert mcf.main(argv) == 0
    ds = _read(out)
    assert ds["u"].dims == ("depth", "y", "x") and ds["depth"].values.tolist() == [0., 10., 20.]
    assert ds["depth"].dims == ("depth",) and dict(ds.sizes) == {"depth": 3, "y": 5, "x": 5}
    np.testing.assert_allclose(ds["u"].values[2], 0.25 * ds["u"].values[0], atol=1e-7)


@pytest.mark.parametrize("extra, message", [
    (["--noise", "-0.1"], "--noise must be >= 0, --depth >= 1 and --margin >= 0"),
    (["--depth", "0"], "--noise must be >= 0, --depth >= 1 and --margin >= 0"),
    (["--margin", "-1"], "--noise must be >= 0, --depth >= 1 and --margin >= 0"),
    (["--resolution", "0"], "--resolution must be > 0, got 0.0"),
    (["--resolution", "-2"], "--resolution must be > 0, got -2.0"),
    (["--frames", "--frame-dt", "0"], "--frame-dt must be > 0 and --duration >= 0"),
    (["--frames", "--duration", "-1"], "--frame-dt must be > 0 and --duration >= 0"),
    (["--scenario", "nowhere.json"], None),
])
def test_bad_arguments_are_exit_2_and_write_nothing(extra, message, tmp_path, capsys):
    out, argv = _mcf(tmp_path, "--resolution", "5", *extra)
    assert mcf.main(argv) == 2
    err = capsys.readouterr().err
    if message is not None:
        assert err == f"error: {message}\n"
    else:
        assert err.startswith("error: ") and err.count("\n") == 1
    assert list(tmp_path.iterdir()) == []


def test_a_zero_duration_with_frames_and_margin_zero_are_allowed(tmp_path):
    out, argv = _mcf(tmp_path, "--resolution", "5", "--frames", "--duration", "0", "--margin", "0",
                     "--frame-dt", "2", "--noise", "0")
    assert mcf.main(argv) == 0
    assert _read(out)["time"].values.tolist() == [0.0, 2.0]
    assert _read(out)["x"].values.tolist() == [0.0, 5.0, 10.0]


def test_an_existing_file_is_replaced_only_with_overwrite(tmp_path, capsys):
    out, argv = _mcf(tmp_path, "--resolution", "5")
    out.write_text("old")
    assert mcf.main(argv) == 2
    assert capsys.readouterr().err == f"error: '{out}' exists; pass --overwrite to replace it\n"
    assert out.read_text() == "old"
    assert mcf.main([*argv, "--overwrite"]) == 0
    assert _read(out)["u"].shape == (5, 5)
    nested, argv = _mcf(tmp_path, "--resolution", "5", name="a/b/c.nc")
    assert mcf.main(argv) == 0 and nested.exists()


def test_eddies_need_a_scenario_with_eddies(monkeypatch):
    from apaa_jax.env import scenario_io

    args = mcf.build_parser().parse_args(["--out", "x"])
    for model in ("vortex", "paper"):
        monkeypatch.setattr(scenario_io, "resolve_scenario", lambda s, k, m=model: NS(
            current_model=m, region=10.0))
        assert mcf._params(args).current_model == model
    monkeypatch.setattr(scenario_io, "resolve_scenario", lambda s, k: NS(current_model="grid",
                                                                       region=10.0))
    with pytest.raises(mcf.ArgumentError) as err:
        mcf._params(args)
    assert str(err.value) == ("--field eddies samples a scenario's eddies; 'paper' has the 'grid' "
                              "current (use --field scenario)")
    args = mcf.build_parser().parse_args(["--out", "x", "--field", "scenario"])
    assert mcf._params(args).current_model == "grid"


def test_the_double_gyre_params(monkeypatch):
    args = mcf.build_parser().parse_args(["--out", "x", "--field", "double_gyre", "--A", "0.3",
                                          "--epsilon", "0.1", "--omega", "2", "--region", "8"])
    p = mcf._params(args)
    assert p.current_model == "double_gyre" and float(p.region) == 8.0
    g = p.current
    assert [float(g.amplitude), float(g.epsilon), float(g.omega), float(g.scale)] == pytest.approx(
        [0.3, 0.1, 2.0, 4.0])
    assert all(np.asarray(x).dtype == np.float32 for x in (g.amplitude, g.epsilon, g.omega, g.scale))
    args.scale = 1.5
    assert float(mcf._params(args).current.scale) == 1.5


def test_the_netcdf_engine_and_a_missing_xarray(tmp_path, monkeypatch, capsys):
    assert mcf._engine() == "h5netcdf"
    monkeypatch.setitem(sys.modules, "h5netcdf", None)
    monkeypatch.setitem(sys.modules, "netCDF4", None)
    assert mcf._engine() is None
    monkeypatch.setitem(sys.modules, "netCDF4", types.ModuleType("netCDF4"))
    assert mcf._engine() == "netcdf4"
    monkeypatch.setitem(sys.modules, "xarray", None)
    out, argv = _mcf(tmp_path, "--resolution", "5")
    assert mcf.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "xarray" in err and "ocean" in err
    assert not out.exists()


def test_current_object_reads_the_file_back():
    args = mcf.build_parser().parse_args(["--out", "x"])
    assert mcf.current_object(args, "p.nc") == {"model": "grid", "path": "p.nc", "u": "u", "v": "v"}
    args = mcf.build_parser().parse_args(["--out", "x", "--names", "copernicus", "--lonlat", "1",
                                          "2", "--start", "2020-01-01"])
    assert mcf.current_object(args, "p.nc") == {"model": "grid", "path": "p.nc", "u": "uo",
                                                "v": "vo", "origin": [1.0, 2.0],
                                                "start": "2020-01-01"}
