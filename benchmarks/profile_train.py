"""Where one seed-episode of training goes: each phase timed alone, and a profiler trace.

    python benchmarks/profile_train.py [--algos ddqn apaa] [--seeds 1 8 64]
                                       [--seed-episodes 64] [--out benchmarks/results/profile.json]

For each algorithm and each ``S`` (seeds vmapped into one program, ``E = 1``, the paper
scenario, from a fresh start: 100-step episodes, the slowest phase of a run):

1. **Phases timed alone.** Each phase is compiled as its own program, a ``lax.scan`` of ``K``
   repetitions vmapped over ``S`` seeds, and timed after its compile (best of ``--repeats``):
   ``iteration`` (the whole training iteration), ``collect`` (one episode: draws, Q-network,
   environment step, record), ``store`` (the episode into the pool), ``rounds`` (the ``G``
   sampled updates of a round) and ``update_floor`` (``G`` updates on one fixed batch: the
   gradient, Adam and the target copy, no sampling), the floor of ``bench_train.py``.
2. **A trace of the iteration** (``jax.profiler``): every XLA thunk's self time, attributed to
   the phase of its named scope (``collect/draw``, ``collect/act``, ``collect/env_step``,
   ``collect/task_sequences``, ``collect/record``, ``learn/store``, ``learn/sample``,
   ``learn/gradient``, ``learn/optimizer``, ``learn/target_copy``, ``learn/amendment``) through
   the compiled HLO's op metadata. Tracing adds a fixed cost to every thunk, so the shares are
   scaled to the untraced time of the iteration; the top fusions by traced self time are
   listed with their phase.
3. **The host loop** (``S = 1`` only): ``run_training`` on the protocol configuration (CSV
   logs, greedy evaluations, checkpoints every chunk of ``eval_every`` episodes) against bare
   compiled chunks of the same episodes, at ``--host-episodes`` and twice that: the
   difference is the host's cost per episode of a long run, the rest its one-off cost.

Writes ``--out`` (JSON) and prints the tables.
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import platform
import re
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp

from apaa_jax.env import paper_params
from apaa_jax.learners import replay_buffer as rb
from apaa_jax.training.config import TrainConfig
from apaa_jax.training.loop import run_training
from apaa_jax.training.make_train import make_train, seed_keys

PHASES = ("draw", "act", "env_step", "task_sequences", "record", "store", "sample", "gradient",
          "optimizer", "target_copy", "priorities", "amendment", "ppo_update")
"""Named scopes of the training code, innermost first when an op's name has several."""
CONTAINERS = ("while", "conditional", "call")
"""Thunks whose trace events enclose other thunks' events: only their self time counts."""


def best_time(fn, args, repeats: int, chain: bool) -> tuple[float, tuple]:
    """Seconds of the fastest of ``repeats`` calls of compiled ``fn`` (after one warm call),
    and the arguments for a next call. ``chain``: ``fn`` donates its first argument and
    returns its successor (a state in, the next state out), so every call is fed the last
    result: at 64 seeds the pools are gigabytes, and a call that copied them into a fresh
    output would time the copy."""
    def call(a):
        out = jax.block_until_ready(fn(*a))
        return (out, *a[1:]) if chain else a

    args = call(args)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        args = call(args)
        best = min(best, time.perf_counter() - t0)
    return best, args


def phase_programs(train, k: int) -> dict:
    """``name -> (fn over one seed, needs)``: each phase as a scan of ``k`` repetitions."""
    agent = train.agent
    learner = getattr(agent, "learner", None) or getattr(getattr(agent, "dqn", None), "learner", None)

    def iteration(rs):
        return train.chunk(rs, k)[0]

    def collect(rs):
        proto = jax.eval_shape(lambda: train.collect(rs.agent, rs.key, rs.episodes))
        zero = jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), proto)
        # The batch rides in the carry, so no collection is dead code.
        return jax.lax.scan(lambda b, kk: (train.collect(rs.agent, kk, rs.episodes), None),
                            zero, jax.random.split(rs.key, k))[0]

    # "collect" returns a batch, not its input: it is the one phase not chained.
    progs = {"iteration": (iteration, "rs"), "collect": (collect, "rs")}
    if learner is None or not hasattr(learner, "train_round"):
        return progs
    dqn = agent.dqn if hasattr(agent, "dqn") else agent

    def store(dqn_state, batch):
        return jax.lax.scan(lambda s, _: (dqn.store(s, batch), None), dqn_state, None, length=k)[0]

    def rounds(dqn_state):
        keys = jax.random.split(jax.random.PRNGKey(1), k)
        return jax.lax.scan(lambda s, kk: (learner.train_round(s, kk), None), dqn_state, keys)[0]

    def update_floor(dqn_state):
        idx = rb.sample_indices(dqn_state.buffer, jax.random.PRNGKey(3), learner.batch_size)
        n = k * learner.updates_per_round
        return jax.lax.scan(lambda s, _: (learner.update_on(s, idx), None), dqn_state, None,
                            length=n)[0]

    if learner.prioritized:
        progs.update(store=(store, "dqn+batch"), rounds=(rounds, "dqn"))
    else:
        progs.update(store=(store, "dqn+batch"), rounds=(rounds, "dqn"),
                     update_floor=(update_floor, "dqn"))
    return progs


def dqn_state_of(agent_state):
    return agent_state.dqn if hasattr(agent_state, "dqn") else agent_state


def scope_of(op_name: str) -> str | None:
    """The phase of an op: its innermost named scope in :data:`PHASES` (``vmap(act)`` counts
    as ``act``); the ops of the step loop itself (carry copies and selects, at
    ``collect/while``) are ``step_loop``; else the top scope; None without a name."""
    if not op_name:
        return None
    parts = op_name.split("/")
    for part in reversed(parts):
        for token in reversed(re.findall(r"\w+", part)):
            if token in PHASES:
                return token
    if "collect" in parts:
        return "step_loop" if "while" in parts[parts.index("collect"):] else "collect (other)"
    if "learn" in parts:
        return "learn (other)"
    return "other"


def thunk_scopes(hlo_text: str) -> dict:
    """``instruction name -> phase`` from the compiled HLO's ``op_name`` metadata. An
    instruction without a name (a library fusion, a dot lowered apart) takes the most common
    phase of the computation it calls, else of the computation it sits in."""
    comps, named, calls, where, dots = collections.defaultdict(list), {}, {}, {}, set()
    current = None
    for line in hlo_text.splitlines():
        head = re.match(r"^(?:ENTRY )?%?([\w.\-]+) .*\{$", line)
        if head and not line.startswith(" "):
            current = head.group(1)
            continue
        m = re.match(r"^\s*(?:ROOT )?%?([\w.\-]+) = ", line)
        if not m:
            continue
        name = m.group(1)
        op = re.search(r'op_name="([^"]*)"', line)
        named[name] = scope_of(op.group(1)) if op else None
        comps[current].append(name)
        where[name] = current
        if re.search(r"\bdot\(", line) or "__ynn_fusion" in line:
            dots.add(name)
        called = re.search(r"calls=%?([\w.\-]+)", line)
        if called:
            calls[name] = called.group(1)

    def common(comp):
        votes = collections.Counter(named[n] for n in comps.get(comp, ()) if named.get(n))
        return votes.most_common(1)[0][0] if votes else None

    loop_phases = {"draw", "act", "env_step", "task_sequences", "record", "step_loop"}
    out = {}
    for name, scope in named.items():
        if scope is None and name in dots:
            # XLA's dot rewrite drops the op name. The environment has no matmul, so a dot in
            # the step loop is the Q-network's (act); anywhere else it is the gradient's.
            scope = "act" if common(where.get(name)) in loop_phases else "gradient"
        out[name] = scope or common(calls.get(name)) or common(where.get(name)) or "other"
    return out


def trace_self_times(compiled, args) -> dict:
    """``thunk name -> total self time [us]`` over one traced call."""
    with tempfile.TemporaryDirectory() as tmp:
        jax.profiler.start_trace(tmp, create_perfetto_trace=True)
        jax.block_until_ready(compiled(*args))
        jax.profiler.stop_trace()
        (path,) = glob.glob(f"{tmp}/plugins/profile/*/perfetto_trace.json.gz")
        events = json.load(gzip.open(path))["traceEvents"]
    return self_times(events)


SKIP = ("$", "Thunk", "Pjrt", "PjRt", "Common", "Pjit", "end:", "Threadpool", "Python", "Wait for")
"""Trace events of the runtime and the Python side, not of XLA thunks."""


def self_times(events) -> collections.Counter:
    """``name -> total self time`` of complete (``ph == "X"``) trace events: each event's
    duration less that of the events nested directly inside it on the same thread."""
    by_tid = collections.defaultdict(list)
    for e in events:
        if e.get("ph") == "X" and not e["name"].startswith(SKIP):
            by_tid[e["tid"]].append(e)
    self_us = collections.Counter()
    for evs in by_tid.values():
        evs.sort(key=lambda e: (e["ts"], -e["dur"]))
        stack = []  # [event, time of its direct children]
        for e in evs:
            while stack and stack[-1][0]["ts"] + stack[-1][0]["dur"] <= e["ts"]:
                done, child = stack.pop()
                self_us[done["name"]] += done["dur"] - child
            if stack:
                stack[-1][1] += e["dur"]
            stack.append([e, 0.0])
        while stack:
            done, child = stack.pop()
            self_us[done["name"]] += done["dur"] - child
    return self_us


def profile_cell(algo: str, seeds: int, seed_episodes: int, repeats: int) -> dict:
    cfg = TrainConfig(algo=algo, num_seeds=seeds)
    train = make_train(cfg, paper_params())
    k = max(2, seed_episodes // seeds)
    rs = jax.jit(jax.vmap(train.init))(seed_keys(cfg))
    batch = jax.jit(jax.vmap(lambda r: train.collect(r.agent, r.key, r.episodes)))(rs)
    row = {"algo": algo, "seeds": seeds, "episodes_per_seed": k, "ms_per_seed_episode": {}}
    dqn_full = None
    for name, (fn, needs) in phase_programs(train, k).items():
        if needs == "rs":
            args = (rs,)
        elif needs == "dqn+batch":
            args = (dqn_state_of(rs.agent), batch)
        else:
            if dqn_full is None:
                store = jax.jit(jax.vmap(lambda a, b: (train.agent.dqn if hasattr(train.agent, "dqn")
                                                       else train.agent).store(a, b)))
                dqn_full = store(dqn_state_of(rs.agent), batch)
            args = (dqn_full,)
        chain = name != "collect"
        jitted = jax.jit(jax.vmap(fn), donate_argnums=0) if chain else jax.jit(jax.vmap(fn))
        if chain:  # the donated inputs are this phase's own copies
            args = (jax.tree.map(jnp.copy, args[0]), *args[1:])
        compiled = jitted.lower(*args).compile()
        s, args = best_time(compiled, args, repeats, chain)
        # update_floor runs G updates per repetition, like a round.
        row["ms_per_seed_episode"][name] = s / (k * seeds) * 1e3
        if name == "iteration":
            iteration = (compiled, args)
    compiled, args = iteration
    hlo = compiled.as_text()
    scopes = thunk_scopes(hlo)
    self_us = trace_self_times(compiled, args)
    total = sum(v for n, v in self_us.items() if not n.startswith(CONTAINERS)) or 1.0
    by_phase = collections.Counter()
    for n, v in self_us.items():
        by_phase[scopes.get(n, "other")] += v
    wall = row["ms_per_seed_episode"]["iteration"]
    row["trace_phase_share"] = {p: v / sum(by_phase.values()) for p, v in by_phase.most_common()}
    row["trace_phase_ms"] = {p: wall * s for p, s in row["trace_phase_share"].items()}
    row["top_fusions"] = [{"thunk": n, "phase": scopes.get(n, "other"),
                           "share": v / total, "ms_per_seed_episode": wall * v / total}
                          for n, v in self_us.most_common() if not n.startswith(CONTAINERS)][:10]
    row["thunks_per_iteration"] = len([n for n in self_us if not n.startswith(CONTAINERS)])
    return row


def host_run(algo: str, episodes: int) -> dict:
    """``run_training`` for ``episodes`` (its wall and chunk compile), and the same episodes
    as bare compiled chunks of the same length (compile excluded)."""
    cfg = TrainConfig(algo=algo, episodes=episodes)
    quiet = lambda *_: None  # noqa: E731
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        summ = run_training(cfg, paper_params(), Path(tmp) / "run", progress=False,
                            log=quiet).summary
        wall = time.perf_counter() - t0
    train = make_train(cfg, paper_params())
    rs = jax.jit(jax.vmap(train.init))(seed_keys(cfg))
    k = cfg.chunk_iterations
    chunk = jax.jit(jax.vmap(lambda r: train.chunk(r, k)[0])).lower(rs).compile()
    t0 = time.perf_counter()
    for _ in range(episodes // k):
        rs = chunk(rs)
    jax.block_until_ready(rs)
    return {"episodes": episodes, "wall_s": wall, "compile_s": summ["compile_s"],
            "run_s": wall - summ["compile_s"], "chunks_only_s": time.perf_counter() - t0}


def host_loop(algo: str, episodes: int) -> dict:
    """The host loop's own cost at ``S = 1`` (CSV logs, greedy evaluations, checkpoints):
    ``run_training`` less its bare chunks, at ``episodes`` and ``2 x episodes``. The
    difference of the two is the cost per episode of a long run; what the shorter run adds
    beyond it is the one-off (the evaluation's compile, the first checkpoint)."""
    short, long = host_run(algo, episodes), host_run(algo, 2 * episodes)
    over = [r["run_s"] - r["chunks_only_s"] for r in (short, long)]
    per_episode = (over[1] - over[0]) / episodes
    return {"algo": algo, "runs": [short, long], "chunk_episodes": TrainConfig().chunk_iterations,
            "host_ms_per_episode": per_episode * 1e3,
            "one_off_s": over[0] - per_episode * episodes,
            "chunk_ms_per_episode": (long["chunks_only_s"] - short["chunks_only_s"])
            / episodes * 1e3}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--algos", nargs="+", default=["ddqn", "apaa"])
    ap.add_argument("--seeds", type=int, nargs="*", default=[1, 8, 64],
                    help="seed counts of the phase cells (none: only the host loop)")
    ap.add_argument("--seed-episodes", type=int, default=64,
                    help="seed-episodes timed per phase and cell (at least 2 per seed)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--host-episodes", type=int, default=1000,
                    help="episodes of the shorter host-loop run (a multiple of eval_every)")
    ap.add_argument("--quick", action="store_true", help="tiny sizes, for tests")
    ap.add_argument("--out", default="benchmarks/results/profile.json")
    args = ap.parse_args(argv)
    if args.quick:
        args.seeds, args.seed_episodes, args.repeats, args.host_episodes = [1], 2, 1, 250
    cells = []
    for algo in args.algos:
        for s in args.seeds:
            cells.append(profile_cell(algo, s, args.seed_episodes, args.repeats))
            r = cells[-1]
            print(f"{algo} S={s}: " + ", ".join(f"{n} {v:.2f}" for n, v in
                                                r["ms_per_seed_episode"].items())
                  + " ms/seed-episode", flush=True)
    host = [host_loop(a, args.host_episodes) for a in args.algos]

    print("\nms per seed-episode, each phase compiled and timed alone (E = 1, fresh start):")
    names = list(dict.fromkeys(n for r in cells for n in r["ms_per_seed_episode"]))
    print(f"{'algo':>5} {'S':>3} " + " ".join(f"{n:>12}" for n in names))
    for r in cells:
        print(f"{r['algo']:>5} {r['seeds']:>3} " + " ".join(
            f"{r['ms_per_seed_episode'].get(n, float('nan')):>12.3f}" for n in names))
    print("\nthe iteration's time by phase (trace self time, scaled to the untraced time):")
    for r in cells:
        print(f"{r['algo']} S={r['seeds']}: " + ", ".join(
            f"{p} {v:.2f} ms ({r['trace_phase_share'][p]:.0%})"
            for p, v in r["trace_phase_ms"].items()))
    for r in cells:
        print(f"\ntop fusions, {r['algo']} S={r['seeds']} ({r['thunks_per_iteration']} distinct thunks):")
        for f in r["top_fusions"]:
            print(f"  {f['thunk']:<40} {f['phase']:<16} {f['share']:>6.1%} "
                  f"{f['ms_per_seed_episode']:>8.3f} ms")
    print("\nhost loop (S = 1):")
    for h in host:
        print(f"  {h['algo']}: host {h['host_ms_per_episode']:.3f} ms per episode (chunks "
              f"{h['chunk_ms_per_episode']:.3f} ms per episode), one-off {h['one_off_s']:.1f} s")
    result = {"machine": platform.platform(), "jax": jax.__version__,
              "cpus": __import__("os").cpu_count(), "settings": vars(args), "cells": cells,
              "host_loop": host}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))
    print(f"wrote {out}")
    return result


if __name__ == "__main__":
    main()
