"""Environment steps per second (one step = every AUV moves once): JAX vs NumPy baselines.

    python benchmarks/bench_env.py [--sizes 1 64 1024 4096 16384] [--steps 100] [--repeats 3]
                                   [--out benchmarks/results/env.json] [--quick]

For each batch size ``E`` on the paper scenario:

* ``jax_random``: a jitted ``lax.scan`` of ``--steps`` steps over ``E`` vmapped episodes with
  uniformly random actions (:func:`random_joint_actions`: one random word per environment);
  no observation is read, so none is computed (like the NumPy baselines);
* ``jax_qnet``: the same with greedy actions of the shared Q-network (``MLP(17)``, hidden 64,
  2 layers, parameters from ``init``) on ``apaa_jax.env.observe`` observations (computed
  every step: the full gymnax-style step);
* ``numpy_vectorized``: :func:`benchmarks.numpy_env.step_batch` over ``E`` environments (the
  number of steps is capped so the large sizes finish quickly).

Compile time is timed apart (first call); the best of ``--repeats`` runs is reported. In the
same run, the plain-Python single-environment loop :func:`benchmarks.numpy_env.step_single`
(the MATLAB-style baseline) runs a fixed number of steps, resetting when an episode ends.
Peak resident memory is ``resource.getrusage(RUSAGE_SELF).ru_maxrss`` after each row.

``xla_flag_rows``: the two JAX rows again, in a child process started with ``--xla-flags``
appended to ``XLA_FLAGS`` (default :data:`NO_YNN_REDUCE`: XLA:CPU's YNNPACK fusions of
reductions off), with the speed-up over the default rows of this run. ``--xla-flags ""``
skips them. XLA flags are read once per process, hence the child.

    python benchmarks/bench_env.py --models [vortex double_gyre moving_eddies grid grid_frames]
                                   [--sizes 1024] [--out benchmarks/results/env_currents.json]

times the two JAX rows under each current model instead (:func:`model_params`: the paper
scenario with that field) and their ratio to ``vortex`` in the same run, per wall-clock second
and per CPU second of this process (``time.process_time``: the fairer comparison when other
work shares the cores).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy_env  # noqa: E402

from apaa_jax.env import NUM_ACTIONS, obs_dim, paper_params, reset, step  # noqa: E402
from apaa_jax.learners.networks import MLP  # noqa: E402

DEFAULT_SIZES = [1, 64, 1024, 4096, 16384]
QUICK_SIZES = [1, 8]
NUMPY_SINGLE_STEPS = 2000
NUMPY_BATCH_WORK = 200_000  # env-steps per vectorized NumPy timing at most
NO_YNN_REDUCE = "--xla_cpu_experimental_ynn_fusion_type=dot"
"""XLA flag that leaves YNNPACK only the dot fusions: jax 0.10's default also hands it
reductions, and its fusion of the one-hot action select takes a third of the step
(docs/performance.md). Not set by the package: it changes training results in the last bits."""


CURRENT_MODELS = ["vortex", "double_gyre", "moving_eddies", "grid", "grid_frames"]
"""``--models`` rows: the paper's eddies, the double gyre, drifting eddies, a steady grid and a
grid with a time axis (:func:`model_params`)."""
MODEL_SIZES = [1024]
GRID_NODES = 101
"""Nodes per side of the benchmark grids (0.1 m apart over the 10 m region)."""
GRID_FRAMES = 21
"""Frames of the ``grid_frames`` row (every 5 s over the 100 s episode)."""


def model_params(name: str):
    """The paper scenario under current model ``name`` (grids sampled in code from the double
    gyre, so no NetCDF file or xarray is needed to time the step)."""
    from apaa_jax.env.current import DoubleGyre, GridCurrent, MovingEddies, current_at

    base = paper_params()
    gyre = base.replace(current_model="double_gyre", current=DoubleGyre(
        amplitude=jnp.float32(0.2), epsilon=jnp.float32(0.25),
        omega=jnp.float32(2 * np.pi / 20), scale=jnp.float32(5.0)))
    if name == "vortex":
        return base
    if name == "double_gyre":
        return gyre
    if name == "moving_eddies":
        return base.replace(current_model="moving_eddies",
                            current=MovingEddies(velocity=jnp.full((4, 2), 0.05, jnp.float32)))
    if name in ("grid", "grid_frames"):
        frames = 1 if name == "grid" else GRID_FRAMES
        nodes = jnp.linspace(0.0, float(base.region), GRID_NODES)
        gx, gy = jnp.meshgrid(nodes, nodes)
        pts = jnp.stack([gx.ravel(), gy.ravel()], -1)
        times = jnp.arange(frames, dtype=jnp.float32) * 5.0
        uv = jnp.stack([current_at(pts, gyre, t) for t in times]).reshape(
            frames, GRID_NODES, GRID_NODES, 2)
        return base.replace(current_model="grid", current=GridCurrent(x=nodes, y=nodes, t=times, uv=uv))
    raise ValueError(f"--models: unknown model {name!r} (choose from {CURRENT_MODELS})")


def bench_models(models, sizes, steps, repeats, net_params) -> list[dict]:
    """One row per (model, E): the JAX random and Q-net steps/s, and the ratio to vortex.

    Every program is compiled first; then ``repeats`` rounds time each model once in turn and
    the best round counts, so a model is never timed only while the machine is busier.
    """
    rows = []
    for e in sizes:
        runs, compile_s = {}, {}
        for name in models:
            params = model_params(name)
            for policy in ("random", "qnet"):
                run = make_jax_run(params, e, steps, policy)
                t0 = time.perf_counter()
                run(jax.random.PRNGKey(0), net_params).block_until_ready()
                compile_s[name, policy] = time.perf_counter() - t0
                runs[name, policy] = run
        best = {k: float("inf") for k in runs}
        cpu = {k: float("inf") for k in runs}
        for r in range(repeats):
            for k, run in runs.items():
                t0, c0 = time.perf_counter(), time.process_time()
                run(jax.random.PRNGKey(r + 1), net_params).block_until_ready()
                best[k] = min(best[k], time.perf_counter() - t0)
                cpu[k] = min(cpu[k], time.process_time() - c0)
        ref = None
        for name in models:
            t_r, t_q = best[name, "random"], best[name, "qnet"]
            c_r, c_q = cpu[name, "random"], cpu[name, "qnet"]
            row = {"model": name, "envs": e, "steps": steps,
                   "jax_random_compile_s": compile_s[name, "random"], "jax_random_run_s": t_r,
                   "jax_random_steps_per_s": e * steps / t_r,
                   "jax_random_steps_per_cpu_s": e * steps / c_r,
                   "jax_qnet_compile_s": compile_s[name, "qnet"], "jax_qnet_run_s": t_q,
                   "jax_qnet_steps_per_s": e * steps / t_q,
                   "jax_qnet_steps_per_cpu_s": e * steps / c_q}
            if name == "vortex":
                ref = row
            ratio = ""
            if ref is not None:
                for key in ("random_steps_per_s", "qnet_steps_per_s", "random_steps_per_cpu_s",
                            "qnet_steps_per_cpu_s"):
                    row[f"ratio_{key}_to_vortex"] = row[f"jax_{key}"] / ref[f"jax_{key}"]
                ratio = "".join(f" {row[f'ratio_{k}_to_vortex']:>8.2f}" for k in (
                    "random_steps_per_s", "qnet_steps_per_s", "random_steps_per_cpu_s",
                    "qnet_steps_per_cpu_s"))
            rows.append(row)
            print(f"{name:>14} {e:>7} {row['jax_random_steps_per_s']:>12,.0f} "
                  f"{row['jax_qnet_steps_per_s']:>12,.0f} {row['jax_random_steps_per_cpu_s']:>12,.0f}"
                  f" {row['jax_qnet_steps_per_cpu_s']:>12,.0f}{ratio}", flush=True)
    return rows


def peak_rss_mb() -> float:
    """Peak resident set size of this process in MiB (``ru_maxrss`` is KiB on Linux)."""
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return r / (1024 * 1024) if sys.platform == "darwin" else r / 1024


def random_joint_actions(key, num_envs: int, num_auvs: int):
    """``(E, N_u)`` uniform actions from one 32-bit threefry word per environment, read as
    ``N_u`` base-17 digits (bias below 17^N_u / 2^32, about 1e-6 for three AUVs). Drawing
    each action with ``randint`` (two words each) costs more than a third of the step itself,
    so it would measure the sampler rather than the environment. Past 17^N_u > 2^32 / 1000
    each AUV gets its own word."""
    space = NUM_ACTIONS**num_auvs
    if space * 1000 > 2**32:
        return (jax.random.bits(key, (num_envs, num_auvs)) % NUM_ACTIONS).astype(jnp.int32)
    word = jax.random.bits(key, (num_envs,)) % space
    digits = [(word // NUM_ACTIONS**i) % NUM_ACTIONS for i in range(num_auvs)]
    return jnp.stack(digits, axis=-1).astype(jnp.int32)


def make_jax_run(params, num_envs: int, num_steps: int, policy: str, net_params=None):
    """Jitted ``key -> scalar``: reset ``E`` episodes and scan ``num_steps`` steps."""
    net = MLP(outputs=NUM_ACTIONS, hidden=64, layers=2)
    vstep = jax.vmap(lambda st, ac: step(None, st, ac, params))

    def run(key, net_params):
        obs, state = jax.vmap(lambda k: reset(k, params))(jax.random.split(key, num_envs))

        def body(carry, k):
            s, o = carry
            if policy == "random":
                a = random_joint_actions(k, num_envs, params.num_auvs)
                # Nothing reads the observation, so it is not carried and XLA drops it: the
                # same work as the NumPy baselines, which compute no observations.
                _, s, r, _, _ = vstep(s, a)
                return (s, o), r.sum()
            a = jnp.argmax(net.apply(net_params, o), axis=-1).astype(jnp.int32)
            o, s, r, _, _ = vstep(s, a)
            return (s, o), r.sum()

        (s, _), r = jax.lax.scan(body, (state, obs), jax.random.split(key, num_steps))
        return s.metrics.tcr.sum() + r.sum()

    return jax.jit(run)


def time_jax(run, net_params, repeats: int) -> tuple[float, float]:
    t0 = time.perf_counter()
    run(jax.random.PRNGKey(0), net_params).block_until_ready()
    compile_s = time.perf_counter() - t0
    best = float("inf")
    for r in range(repeats):
        t0 = time.perf_counter()
        run(jax.random.PRNGKey(r + 1), net_params).block_until_ready()
        best = min(best, time.perf_counter() - t0)
    return compile_s, best


def time_numpy_batch(p, num_envs: int, num_steps: int, repeats: int) -> dict:
    n = int(max(2, min(num_steps, NUMPY_BATCH_WORK // num_envs)))
    rng = np.random.default_rng(0)
    acts = rng.integers(0, NUM_ACTIONS, (n, num_envs, p.num_auvs))
    best = float("inf")
    reps = repeats if num_envs * n <= 20_000 else 1
    for _ in range(reps):
        s = numpy_env.reset_batch(p, num_envs)
        t0 = time.perf_counter()
        for k in range(n):
            s, _, _ = numpy_env.step_batch(s, acts[k], p)
        best = min(best, time.perf_counter() - t0)
    return {"steps": n, "repeats": reps, "run_s": best, "env_steps_per_s": num_envs * n / best}


def time_numpy_single(p, num_steps: int) -> dict:
    rng = np.random.default_rng(0)
    acts = rng.integers(0, NUM_ACTIONS, (num_steps, p.num_auvs))
    s = numpy_env.reset_single(p)
    episodes = 0
    t0 = time.perf_counter()
    for k in range(num_steps):
        s, _, done = numpy_env.step_single(s, acts[k], p)
        if done:
            s = numpy_env.reset_single(p)
            episodes += 1
    dt = time.perf_counter() - t0
    return {"steps": num_steps, "episodes_finished": episodes, "run_s": dt,
            "env_steps_per_s": num_steps / dt}


def machine_info() -> dict:
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
        "numpy": np.__version__,
        "jax": jax.__version__,
        "backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
    }


def qnet_params(params):
    """The benchmark Q-network's parameters (``init(PRNGKey(0))``) for ``params``' sizes."""
    net = MLP(outputs=NUM_ACTIONS, hidden=64, layers=2)
    return net.init(jax.random.PRNGKey(0),
                    jnp.zeros((1, obs_dim(params.num_auvs, params.num_targets))))


def jax_row(params, net_params, num_envs, num_steps, repeats) -> dict:
    """The two JAX rows (random and Q-network actions) at one batch size."""
    c_r, t_r = time_jax(make_jax_run(params, num_envs, num_steps, "random"), net_params, repeats)
    c_q, t_q = time_jax(make_jax_run(params, num_envs, num_steps, "qnet"), net_params, repeats)
    return {"envs": num_envs, "steps": num_steps,
            "jax_random_compile_s": c_r, "jax_random_run_s": t_r,
            "jax_random_steps_per_s": num_envs * num_steps / t_r,
            "jax_qnet_compile_s": c_q, "jax_qnet_run_s": t_q,
            "jax_qnet_steps_per_s": num_envs * num_steps / t_q}


def bench_row(params, p, net_params, num_envs, num_steps, repeats, single_sps) -> dict:
    nb = time_numpy_batch(p, num_envs, num_steps, repeats)
    row = jax_row(params, net_params, num_envs, num_steps, repeats)
    jr = row["jax_random_steps_per_s"]
    return {
        **row,
        "numpy_vectorized_steps": nb["steps"],
        "numpy_vectorized_run_s": nb["run_s"],
        "numpy_vectorized_steps_per_s": nb["env_steps_per_s"],
        "ratio_jax_random_to_numpy_single": jr / single_sps,
        "ratio_jax_random_to_numpy_vectorized": jr / nb["env_steps_per_s"],
        "peak_rss_mb": peak_rss_mb(),
    }


HEADER = (f"{'E':>7} {'jax rand/s':>12} {'jax qnet/s':>12} {'numpy vec/s':>12} "
          f"{'x np-single':>11} {'x np-vec':>9} {'compile s':>10} {'rss MiB':>8}")


def format_row(r: dict) -> str:
    return (f"{r['envs']:>7} {r['jax_random_steps_per_s']:>12,.0f} {r['jax_qnet_steps_per_s']:>12,.0f}"
            f" {r['numpy_vectorized_steps_per_s']:>12,.0f}"
            f" {r['ratio_jax_random_to_numpy_single']:>11.1f}"
            f" {r['ratio_jax_random_to_numpy_vectorized']:>9.1f}"
            f" {r['jax_random_compile_s']:>4.1f}/{r['jax_qnet_compile_s']:<5.1f}"
            f" {r['peak_rss_mb']:>8.0f}")


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=None)
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default="benchmarks/results/env.json")
    ap.add_argument("--quick", action="store_true", help="tiny sizes and steps (smoke test)")
    ap.add_argument("--models", nargs="*", default=None, choices=CURRENT_MODELS,
                    help="time each current model instead (all when none named)")
    ap.add_argument("--xla-flags", default=NO_YNN_REDUCE,
                    help="XLA flags of the xla_flag_rows child run ('' = no such rows)")
    ap.add_argument("--jax-only", action="store_true",
                    help="only the two JAX rows (the child run of --xla-flags)")
    args = ap.parse_args(argv)
    if args.models is not None:
        return main_models(args)
    if args.jax_only:
        return main_jax_only(args)
    sizes = args.sizes or (QUICK_SIZES if args.quick else DEFAULT_SIZES)
    steps = args.steps or (10 if args.quick else 100)
    repeats = 1 if args.quick else args.repeats
    single_steps = 200 if args.quick else NUMPY_SINGLE_STEPS

    params = paper_params()
    p = numpy_env.from_env_params(params, np.float32)  # the JAX env's dtype
    net_params = qnet_params(params)
    t_start = time.perf_counter()
    single = time_numpy_single(p, single_steps)
    print(f"numpy single-env loop: {single['env_steps_per_s']:,.0f} env-steps/s "
          f"({single['steps']} steps)")
    print(HEADER)
    rows = []
    for e in sizes:
        r = bench_row(params, p, net_params, e, steps, repeats, single["env_steps_per_s"])
        rows.append(r)
        print(format_row(r), flush=True)
    result = {
        "benchmark": "env_steps_per_s",
        "scenario": "paper",
        "num_auvs": params.num_auvs,
        "num_targets": params.num_targets,
        "machine": machine_info(),
        "jax": jax.__version__,
        "settings": {"sizes": sizes, "steps": steps, "repeats": repeats, "quick": args.quick,
                     "xla_flags": os.environ.get("XLA_FLAGS", ""),
                     "numpy_single_steps": single_steps,
                     "numpy_batch_work_cap": NUMPY_BATCH_WORK, "numpy_dtype": "float32",
                     "random_actions": "one threefry word per env, N_u base-17 digits; "
                                       "observations not computed (as in the NumPy baselines)",
                     "qnet": {"outputs": NUM_ACTIONS, "hidden": 64, "layers": 2,
                              "params": "init(PRNGKey(0))", "policy": "greedy argmax"}},
        "baselines": {"numpy_single": single,
                      "numpy_vectorized": {str(r["envs"]): {
                          "steps": r["numpy_vectorized_steps"],
                          "run_s": r["numpy_vectorized_run_s"],
                          "env_steps_per_s": r["numpy_vectorized_steps_per_s"]} for r in rows}},
        "rows": rows,
    }
    if args.xla_flags:
        result["xla_flag_rows"] = xla_flag_rows(args, sizes, steps, repeats, rows)
    result["peak_rss_mb"] = peak_rss_mb()
    result["total_s"] = time.perf_counter() - t_start
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))
    print(f"total {result['total_s']:.1f} s, peak RSS {result['peak_rss_mb']:.0f} MiB; wrote {out}")
    return result


def main_jax_only(args) -> dict:
    params = paper_params()
    net_params = qnet_params(params)
    result = {"xla_flags": os.environ.get("XLA_FLAGS", ""),
              "rows": [jax_row(params, net_params, e, args.steps, args.repeats)
                       for e in args.sizes]}
    Path(args.out).write_text(json.dumps(result, indent=1))
    return result


def xla_flag_rows(args, sizes, steps, repeats, default_rows) -> dict:
    """The JAX rows in a child process under ``args.xla_flags``, with their ratio to the
    default rows of this run."""
    import subprocess
    import tempfile

    env = dict(os.environ, XLA_FLAGS=f"{os.environ.get('XLA_FLAGS', '')} {args.xla_flags}".strip())
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "child.json"
        cmd = [sys.executable, str(Path(__file__).resolve()), "--jax-only", "--out", str(out),
               "--steps", str(steps), "--repeats", str(repeats), "--sizes", *map(str, sizes)]
        subprocess.run(cmd, env=env, check=True)
        child = json.loads(out.read_text())
    base = {r["envs"]: r for r in default_rows}
    print(f"with XLA_FLAGS={child['xla_flags']!r}:")
    for r in child["rows"]:
        b = base[r["envs"]]
        r["ratio_random_to_default"] = r["jax_random_steps_per_s"] / b["jax_random_steps_per_s"]
        r["ratio_qnet_to_default"] = r["jax_qnet_steps_per_s"] / b["jax_qnet_steps_per_s"]
        print(f"{r['envs']:>7} {r['jax_random_steps_per_s']:>12,.0f} {r['jax_qnet_steps_per_s']:>12,.0f}"
              f"   x{r['ratio_random_to_default']:.2f} / x{r['ratio_qnet_to_default']:.2f} of default",
              flush=True)
    return child


def main_models(args) -> dict:
    """``--models``: the JAX rows under each current model, ratios to vortex, one JSON."""
    models = args.models or CURRENT_MODELS
    if "vortex" in models:  # the reference first, so every row has its ratio
        models = ["vortex"] + [m for m in models if m != "vortex"]
    sizes = args.sizes or (QUICK_SIZES if args.quick else MODEL_SIZES)
    steps = args.steps or (10 if args.quick else 100)
    repeats = 1 if args.quick else max(args.repeats, 5)
    out = Path(args.out if args.out != "benchmarks/results/env.json"
               else "benchmarks/results/env_currents.json")
    params = paper_params()
    net_params = qnet_params(params)
    t_start = time.perf_counter()
    print(f"{'model':>14} {'E':>7} {'jax rand/s':>12} {'jax qnet/s':>12} {'rand/cpu-s':>12} "
          f"{'qnet/cpu-s':>12} {'x vortex: rand, qnet, rand/cpu, qnet/cpu':>36}")
    rows = bench_models(models, sizes, steps, repeats, net_params)
    result = {
        "benchmark": "env_steps_per_s_by_current_model",
        "scenario": "paper",
        "machine": machine_info(),
        "settings": {"models": models, "sizes": sizes, "steps": steps, "repeats": repeats,
                     "quick": args.quick, "timing": "compile all, then best of interleaved rounds",
                     "grid_nodes": GRID_NODES, "grid_frames": GRID_FRAMES,
                     "double_gyre": {"A": 0.2, "epsilon": 0.25, "omega": "2 pi / 20", "scale": 5.0},
                     "moving_eddies_velocity": [0.05, 0.05],
                     "grids": "sampled in code from the double gyre; grid: 1 frame, "
                              "grid_frames: every 5 s"},
        "rows": rows,
        "peak_rss_mb": peak_rss_mb(),
        "total_s": time.perf_counter() - t_start,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))
    print(f"total {result['total_s']:.1f} s; wrote {out}")
    return result


if __name__ == "__main__":
    main()
