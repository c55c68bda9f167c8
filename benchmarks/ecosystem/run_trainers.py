"""Run the ecosystem's own trainers on the adapters, changing only the lines that build the env.

    # the exact lines to change, as unified diffs against your checkouts
    python benchmarks/ecosystem/run_trainers.py --jaxmarl ~/src/JaxMARL \
        --purejaxrl ~/src/purejaxrl --print-diff
    # patched copies to run as the scripts they are (python OUT/ippo/ippo_ff_mpe.py ...)
    python benchmarks/ecosystem/run_trainers.py --jaxmarl ~/src/JaxMARL \
        --purejaxrl ~/src/purejaxrl --write /tmp/eco/patched
    # a measured run: steps/s, the return curve, the greedy policy's episode
    python benchmarks/ecosystem/run_trainers.py --jaxmarl ~/src/JaxMARL \
        --purejaxrl ~/src/purejaxrl --trainers ippo ppo mappo --ippo-steps 2e6 \
        --ppo-steps 1e6 --mappo-steps 2e5 --out docs/results/ecosystem_runs.json

The trainers are JaxMARL's ``baselines/IPPO/ippo_ff_mpe.py`` and
``baselines/MAPPO/mappo_rnn_mpe.py`` and PureJaxRL's ``purejaxrl/ppo.py``, read from the
checkouts given (none of their code is in this repository). :data:`EDITS` replaces the one
line of each that builds the env (``jaxmarl.make(...)``, ``gymnax.make(...)``) with the
adapter on the paper scenario; nothing else of the trainers changes (docs/ecosystem.md).

A measured run imports each patched file, calls its own ``make_train(config)`` with its own
default config (the YAML beside it, or the dict of its ``__main__`` block) and only
``TOTAL_TIMESTEPS`` (and ``NUM_SEEDS = 1``, ``DEBUG = False``) overridden, compiles it ahead
of time and times the run alone: env steps/s counts every env step of training, the
trainer's updates included. Modules the trainers import for things this run does not use are
replaced by stand-ins when they are not installed: ``hydra`` and ``omegaconf`` (the CLI),
``brax`` and ``navix`` (``purejaxrl/wrappers.py`` imports both at the top for wrappers
``ppo.py`` does not use). ``wandb`` is always replaced by a recorder of ``wandb.log``, which
is how the JaxMARL trainers report their curve. The return curve is each update's mean of
the logged ``returned_episode_returns``: the team return (TCR) of every env's last finished
episode (JaxMARL's ``MPELogWrapper`` multiplies each agent's reward by the number of agents,
so with the adapter's individual rewards the mean over agents is the TCR). The trained
IPPO and PPO policies are then played greedily (argmax of their own ``ActorCritic``) for
one episode of the deterministic paper scenario, and so is MAPPO's recurrent actor (its
hidden state carried through the episode).
"""

from __future__ import annotations

import argparse
import ast
import difflib
import hashlib
import importlib
import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
import time
import types
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

ROOT = Path(__file__).resolve().parents[2]
CURVE_POINTS = 21  # the return curve is stored at this many evenly spaced updates
FIRST_UPDATE = 1  # the curve starts here: every env has finished an episode by its end
REFERENCE_FILES = {"random": "docs/results/random_floor.json",
                   "allocators_and_apaa": "docs/results/compare_results.json"}
NUM_ACTIONS = 17  # apaa_jax.env.NUM_ACTIONS: actions per AUV
STAY, FAST, SLOW = 0, range(1, 9), range(9, 17)  # apaa_jax.env.actions' action groups

MARL_OLD = '    env = jaxmarl.make(config["ENV_NAME"], **config["ENV_KWARGS"])\n'
MARL_NEW = ('    from apaa_jax.adapters.jaxmarl import AUVSalvageMARL\n'
            '    from apaa_jax.env import paper_params\n'
            '    env = AUVSalvageMARL(paper_params())\n')
GYMNAX_OLD = '    env, env_params = gymnax.make(config["ENV_NAME"])\n'
GYMNAX_NEW = ('    from apaa_jax.adapters.gymnax import AUVSalvageGymnax\n'
              '    from apaa_jax.env import paper_params\n'
              '    from gymnax.wrappers import LegacyStepAPIWrapper\n'
              '    env = AUVSalvageGymnax(paper_params(), flat_actions=True)\n'
              '    env, env_params = LegacyStepAPIWrapper(env), env.default_params\n')


@dataclass(frozen=True)
class Trainer:
    """One trainer script: where it is in its repository and how its env line changes."""

    repo: str  # "jaxmarl" or "purejaxrl": which checkout it is read from
    path: str  # the script, relative to the checkout
    config: str | None  # its hydra YAML; None: the dict in its __main__ block
    old: str  # the line that builds the env
    new: str  # what replaces it
    also: tuple[str, ...] = ()  # files the script imports from beside it


EDITS = {
    "ippo": Trainer("jaxmarl", "baselines/IPPO/ippo_ff_mpe.py",
                    "baselines/IPPO/config/ippo_ff_mpe.yaml", MARL_OLD, MARL_NEW),
    "mappo": Trainer("jaxmarl", "baselines/MAPPO/mappo_rnn_mpe.py",
                     "baselines/MAPPO/config/mappo_homogenous_rnn_mpe.yaml", MARL_OLD, MARL_NEW),
    "ppo": Trainer("purejaxrl", "purejaxrl/ppo.py", None, GYMNAX_OLD, GYMNAX_NEW,
                   also=("purejaxrl/wrappers.py",)),
}
"""The one change per trainer: ``old`` (exactly once in the file) becomes ``new``."""


def patched_source(trainer: Trainer, checkout: Path) -> tuple[str, str]:
    """``(original, patched)`` text of the trainer's script."""
    path = checkout / trainer.path
    if not path.is_file():
        raise SystemExit(f"{path} not found: --{trainer.repo} must be a checkout of the "
                         f"{trainer.repo} repository")
    src = path.read_text()
    count = src.count(trainer.old)
    if count != 1:
        raise SystemExit(f"{path}: the env line {trainer.old.strip()!r} occurs {count} times, "
                         "expected once (the trainer changed upstream; edit it by hand)")
    return src, src.replace(trainer.old, trainer.new)


def source_info(trainer: Trainer, checkout: Path) -> dict:
    """The trainer file's sha256 and, when the checkout is a git work tree, its commit."""
    info = {"path": trainer.path,
            "sha256": hashlib.sha256((checkout / trainer.path).read_bytes()).hexdigest()}
    try:
        info["commit"] = subprocess.run(["git", "-C", str(checkout), "rev-parse", "HEAD"],
                                        capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        info["commit"] = None
    return info


def write_patched(trainer: Trainer, checkout: Path, out: Path) -> Path:
    """The patched script in ``out`` with the files it needs beside it (its hydra config
    folder, PureJaxRL's wrappers); returns the script's path."""
    out.mkdir(parents=True, exist_ok=True)
    _, new = patched_source(trainer, checkout)
    script = out / Path(trainer.path).name
    script.write_text(new)
    if trainer.config:
        (out / "config").mkdir(exist_ok=True)
        shutil.copy(checkout / trainer.config, out / "config" / Path(trainer.config).name)
    for extra in trainer.also:
        shutil.copy(checkout / extra, out / Path(extra).name)
    return script


# ------------------------------------------------------------------------ stand-ins

WANDB_LOG: list[dict] = []


def _module(name: str, **attrs) -> types.ModuleType:
    mod = types.ModuleType(name)
    mod.__dict__.update(attrs)
    return mod


def _record(metric, *args, **kwargs) -> None:
    row = {"wall_s": time.perf_counter()}
    for k, v in metric.items():
        arr = np.asarray(v)
        row[k] = float(arr.mean()) if arr.size and np.issubdtype(arr.dtype, np.number) else None
    WANDB_LOG.append(row)


def install_stand_ins(purejaxrl: bool) -> list[str]:
    """Put stand-ins in ``sys.modules`` for what is missing; returns their names."""
    if importlib.util.find_spec("jaxmarl") is not None:
        importlib.import_module("jaxmarl")  # before any brax stand-in: it probes for brax
    added = ["wandb"]
    sys.modules["wandb"] = _module("wandb", init=lambda *a, **k: None, log=_record,
                                   finish=lambda *a, **k: None)
    missing = {
        "hydra": lambda: {"hydra": _module("hydra", main=lambda *a, **k: (lambda f: f))},
        "omegaconf": lambda: {"omegaconf": _module("omegaconf", OmegaConf=types.SimpleNamespace(
            to_container=lambda c, **k: c))},
    }
    if purejaxrl:
        missing["brax"] = lambda: {
            "brax": _module("brax"), "brax.envs": _module("brax.envs"),
            "brax.envs.wrappers": _module("brax.envs.wrappers"),
            "brax.envs.wrappers.training": _module("brax.envs.wrappers.training",
                                                   EpisodeWrapper=None, AutoResetWrapper=None)}
        missing["navix"] = lambda: {"navix": _module("navix")}
    for name, make in missing.items():
        if importlib.util.find_spec(name) is None:
            sys.modules.update(make())
            added.append(name)
    return added


# ------------------------------------------------------------------------- configs


def _number(value):
    """YAML 1.1 reads ``1e7`` as a string; hydra's loader reads it as a float."""
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


def default_config(trainer: Trainer, checkout: Path) -> dict:
    """The trainer's own defaults: its YAML, or the ``config = {...}`` of its ``__main__``."""
    if trainer.config:
        import yaml

        raw = yaml.safe_load((checkout / trainer.config).read_text())
        return {k: _number(v) for k, v in raw.items()}
    tree = ast.parse((checkout / trainer.path).read_text())
    for node in ast.walk(tree):
        if (isinstance(node, ast.Assign) and isinstance(node.value, ast.Dict)
                and any(isinstance(t, ast.Name) and t.id == "config" for t in node.targets)):
            return ast.literal_eval(node.value)
    raise SystemExit(f"{trainer.path}: no config = {{...}} found")


# --------------------------------------------------------------------- evaluation


def greedy_episode(params, act, carry=()) -> dict:
    """One episode of ``act(carry, obs (N_u, D)) -> (carry, joint action (N_u,))`` from
    ``carry`` (a recurrent policy's hidden state; ``()`` for a feed-forward one)."""
    from apaa_jax.env import environment
    from apaa_jax.env.observation import observe

    def run(key):
        _, s0 = environment.reset(key, params)

        def body(c, _):
            state, h = c
            h, a = act(h, observe(state, params))
            _, state, _, _, info = environment.step(key, state, a, params)
            return (state, h), (a, info["valid"])

        (final, _), traj = jax.lax.scan(body, (s0, carry), None, params.max_steps)
        return final, traj

    from apaa_jax.play.rollout import replay

    final, (actions, valid) = jax.jit(run)(jax.random.PRNGKey(0))
    actions = np.asarray(actions)[np.asarray(valid)]
    m = final.metrics
    # The same actions replayed from a fresh reset by the project's own replay (a separate
    # program): the episode's TCR does not depend on the trainer's code.
    replayed = jax.jit(replay)(params, jnp.asarray(actions))[1].metrics
    return {"tcr": float(m.tcr), "task_reward": float(m.task_reward),
            "energy_used": float(m.energy_used), "collisions": int(m.collisions),
            "time": float(m.time), "salvaged": int(m.salvaged),
            "replayed": {"tcr": float(replayed.tcr), "task_reward": float(replayed.task_reward)},
            "action_share": {"stay": float(np.mean(actions == STAY)),
                             "fast": float(np.isin(actions, list(FAST)).mean()),
                             "slow": float(np.isin(actions, list(SLOW)).mean())},
            "actions": actions.tolist()}


def curve_of(returns: np.ndarray, steps_per_update: int) -> dict:
    """The curve from update :data:`FIRST_UPDATE` on (update 0 averages the loggers'
    placeholder 0 of envs whose first episode had not ended yet)."""
    idx = np.unique(np.linspace(FIRST_UPDATE, len(returns) - 1, CURVE_POINTS).round()
                    .astype(int))
    tail = returns[FIRST_UPDATE:]
    return {"update": idx.tolist(), "env_steps": ((idx + 1) * steps_per_update).tolist(),
            "return": [float(returns[i]) for i in idx], "first_update": FIRST_UPDATE,
            "first": float(returns[FIRST_UPDATE]), "last": float(returns[-1]),
            "max": float(tail.max()), "argmax_update": FIRST_UPDATE + int(tail.argmax())}


def run_trainer(name: str, trainer: Trainer, checkout: Path, total_steps: float,
                seed: int, work: Path, extra: dict) -> dict:
    from apaa_jax.env import paper_params

    script = write_patched(trainer, checkout, work / name)
    sys.path.insert(0, str(script.parent))
    try:
        spec = importlib.util.spec_from_file_location(f"eco_{name}", script)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(script.parent))
    config = default_config(trainer, checkout)
    overrides = {"TOTAL_TIMESTEPS": total_steps, "NUM_SEEDS": 1, "DEBUG": False, "SEED": seed,
                 **extra}
    unknown = sorted(set(extra) - set(config))
    if unknown:
        raise SystemExit(f"--set {name}.{unknown[0]}: {name}'s config has no such key "
                         f"(it has {sorted(config)})")
    config.update(overrides)
    train = module.make_train(config)
    rng = jax.random.PRNGKey(config["SEED"])
    WANDB_LOG.clear()
    t0 = time.perf_counter()
    compiled = jax.jit(train).lower(rng).compile()
    t1 = time.perf_counter()
    out = jax.block_until_ready(compiled(rng))
    run_s = time.perf_counter() - t1
    steps_per_update = config["NUM_STEPS"] * config["NUM_ENVS"]
    env_steps = int(config["NUM_UPDATES"]) * steps_per_update
    result = {"config": {k: v for k, v in config.items() if not isinstance(v, dict)},
              "overrides": overrides, "compile_s": t1 - t0, "run_s": run_s,
              "env_steps": env_steps, "env_steps_per_s": env_steps / run_s}
    if "metrics" in out:
        ret = np.asarray(out["metrics"]["returned_episode_returns"])
        returns = ret.reshape(ret.shape[0], -1).mean(axis=1)
    else:  # MAPPO returns no metrics: its wandb.log "returns" per update
        returns = np.asarray([r["returns"] for r in WANDB_LOG])
    result["curve"] = curve_of(returns, steps_per_update)
    params = paper_params()
    n_u = params.num_auvs
    if name == "ippo":  # the shared actor, one row per agent
        net = module.ActorCritic(NUM_ACTIONS, activation=config["ACTIVATION"])
        weights = out["runner_state"][0].params
        result["greedy"] = greedy_episode(params, lambda h, obs: (
            h, jnp.argmax(net.apply(weights, obs)[0].logits, -1)))
    elif name == "ppo":  # one head over the flat joint action
        from apaa_jax.adapters.gymnax import flat_to_joint

        net = module.ActorCritic(NUM_ACTIONS ** n_u, activation=config["ACTIVATION"])
        weights = out["runner_state"][0].params
        result["greedy"] = greedy_episode(params, lambda h, obs: (h, flat_to_joint(
            jnp.argmax(net.apply(weights, obs.reshape(-1))[0].logits), n_u)))
    elif name == "mappo":  # the recurrent actor: ((train_states, ...), update_steps)
        net = module.ActorRNN(NUM_ACTIONS, config=config)
        weights = out["runner_state"][0][0][0].params
        hidden0 = module.ScannedRNN.initialize_carry(n_u, config["GRU_HIDDEN_DIM"])

        def act(h, obs):
            h, pi = net.apply(weights, h, (obs[None], jnp.zeros((1, n_u), bool)))
            return h, jnp.argmax(pi.logits[0], -1)

        result["greedy"] = greedy_episode(params, act, hidden0)
    del out
    return result


def references() -> dict:
    """The figures this run is compared with, read from the repository's committed JSON."""
    import json

    rnd = json.loads((ROOT / REFERENCE_FILES["random"]).read_text())["metrics"]
    cmp_ = json.loads((ROOT / REFERENCE_FILES["allocators_and_apaa"]).read_text())
    coal, apaa = cmp_["allocators"]["coalition"], cmp_["apaa"]["amended"]
    return {"files": REFERENCE_FILES,
            "random": {"tcr": rnd["tcr"]["mean"], "task_reward": rnd["task_reward"]["mean"]},
            "coalition": {"tcr": coal["tcr"], "task_reward": coal["task_reward"]},
            "apaa_amended_10_seeds": {"tcr": apaa["tcr"]["mean"],
                                      "task_reward": apaa["task_reward"]["mean"]}}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jaxmarl", type=Path, help="a checkout of FLAIROx/JaxMARL")
    ap.add_argument("--purejaxrl", type=Path, help="a checkout of luchris429/purejaxrl")
    ap.add_argument("--trainers", nargs="+", choices=sorted(EDITS), default=["ippo", "ppo"])
    ap.add_argument("--print-diff", action="store_true", help="print the changes and stop")
    ap.add_argument("--write", type=Path, help="write the patched scripts here and stop")
    ap.add_argument("--ippo-steps", type=float, default=2e6, help="TOTAL_TIMESTEPS of IPPO")
    ap.add_argument("--ppo-steps", type=float, default=1e6, help="TOTAL_TIMESTEPS of PPO")
    ap.add_argument("--mappo-steps", type=float, default=2e5, help="TOTAL_TIMESTEPS of MAPPO")
    ap.add_argument("--seed", type=int, default=30, help="SEED (IPPO's YAML default is 30)")
    ap.add_argument("--set", action="append", default=[], metavar="TRAINER.KEY=VALUE",
                    help="override one more config value, e.g. ppo.NUM_ENVS=64 (repeatable)")
    ap.add_argument("--out", type=Path, help="JSON file to write (refused if it exists)")
    args = ap.parse_args(argv)
    extra = {name: {} for name in EDITS}
    for item in args.set:
        target, _, value = item.partition("=")
        name, _, key = target.partition(".")
        if name not in EDITS or not key or not value:
            ap.error(f"--set {item!r}: expected TRAINER.KEY=VALUE with TRAINER in "
                     f"{sorted(EDITS)}, e.g. ppo.NUM_ENVS=64")
        extra[name][key] = ast.literal_eval(value)
    checkouts = {"jaxmarl": args.jaxmarl, "purejaxrl": args.purejaxrl}
    for name in args.trainers:
        if checkouts[EDITS[name].repo] is None:
            ap.error(f"--trainers {name} needs --{EDITS[name].repo} (a checkout)")
    for name in ("ippo", "ppo", "mappo"):
        steps = getattr(args, f"{name}_steps")
        if not steps >= 1:
            ap.error(f"--{name}-steps must be >= 1, got {steps}")
    if args.out and args.out.exists():
        ap.error(f"{args.out} exists; remove it first")
    if args.print_diff or args.write:
        for name in args.trainers:
            trainer, checkout = EDITS[name], checkouts[EDITS[name].repo]
            if args.write:
                print(f"wrote {write_patched(trainer, checkout, args.write / name)}")
            else:
                old, new = patched_source(trainer, checkout)
                sys.stdout.writelines(difflib.unified_diff(
                    old.splitlines(True), new.splitlines(True), f"a/{trainer.path}",
                    f"b/{trainer.path}", n=1))
        return {}
    from apaa_jax.training.provenance import provenance

    stand_ins = install_stand_ins(purejaxrl="ppo" in args.trainers)
    result = {"command": ["python", "benchmarks/ecosystem/run_trainers.py", *(argv or sys.argv[1:])],
              "scenario": "paper", "stand_ins": stand_ins, "provenance": provenance(),
              "sources": {}, "trainers": {}, "reference": references(),
              "load_average_1min": {"start": os.getloadavg()[0]}}
    with tempfile.TemporaryDirectory() as work:
        for name in args.trainers:
            trainer, checkout = EDITS[name], checkouts[EDITS[name].repo]
            result["sources"][name] = source_info(trainer, checkout)
            res = run_trainer(name, trainer, checkout, getattr(args, f"{name}_steps"),
                              args.seed, Path(work), extra[name])
            result["trainers"][name] = res
            c = res["curve"]
            print(f"{name}: {res['env_steps']} env steps, {res['env_steps_per_s']:.0f}/s "
                  f"(compile {res['compile_s']:.0f} s); return {c['first']:.1f} -> {c['last']:.1f}"
                  + (f"; greedy TCR {res['greedy']['tcr']:.1f}, task reward "
                     f"{res['greedy']['task_reward']:.1f}" if "greedy" in res else ""),
                  flush=True)
    result["load_average_1min"]["end"] = os.getloadavg()[0]
    if args.out:
        from apaa_jax.reports.files import write_json

        args.out.parent.mkdir(parents=True, exist_ok=True)
        write_json(args.out, result)
        print(f"wrote {args.out}")
    return result


if __name__ == "__main__":
    main()
