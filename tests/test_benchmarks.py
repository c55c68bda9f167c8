"""The benchmark baselines do the same work as the JAX env; the scripts run and report."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"
sys.path.insert(0, str(BENCH))

import bench_env  # noqa: E402
import numpy_env  # noqa: E402
import readme_table  # noqa: E402

from apaa_jax.env import paper_params, reset, step  # noqa: E402

pytestmark = pytest.mark.xdist_group("benchmarks")  # one worker builds the module's shared fixtures


def test_numpy_baselines_match_jax_env():
    # float32 like the JAX env: in float64 a borderline salvage (|up - mp| ~ R_c or
    # sum pow ~ w) can round the other way and the trajectories part.
    params = paper_params()
    p = numpy_env.from_env_params(params, np.float32)
    num_envs, n_u = 6, params.num_auvs
    rng = np.random.default_rng(1)
    _, s0 = reset(None, params)
    js = jax.tree.map(lambda x: jnp.broadcast_to(x, (num_envs,) + x.shape), s0)
    jstep = jax.jit(jax.vmap(lambda s, a: step(None, s, a, params)[1:3]))
    bs = numpy_env.reset_batch(p, num_envs)
    singles = [numpy_env.reset_single(p) for _ in range(num_envs)]
    salvaged = 0
    for _ in range(params.max_steps + 3):  # past the end: finished episodes stay put
        a = rng.integers(0, 17, (num_envs, n_u))
        js, jr = jstep(js, jnp.asarray(a))
        bs, br, bd = numpy_env.step_batch(bs, a, p)
        sr = []
        for e in range(num_envs):
            singles[e], r, _ = numpy_env.step_single(singles[e], a[e], p)
            sr.append(r)
        got = {
            "auv_pos": (bs["auv_pos"], [s["auv_pos"] for s in singles]),
            "auv_energy": (bs["auv_energy"], [s["auv_energy"] for s in singles]),
            "target_pos": (bs["target_pos"], [s["target_pos"] for s in singles]),
            "target_weight": (bs["target_weight"], [s["target_weight"] for s in singles]),
            "completed": (bs["completed"], [s["completed"] for s in singles]),
            "done": (bs["done"], [s["done"] for s in singles]),
        }
        for name, (b, s) in got.items():
            ref = np.asarray(getattr(js, name))
            np.testing.assert_allclose(b, ref, rtol=1e-5, atol=1e-4, err_msg=f"batch {name}")
            np.testing.assert_allclose(np.array(s), ref, rtol=1e-5, atol=1e-4,
                                       err_msg=f"single {name}")
        np.testing.assert_allclose(br, np.asarray(jr), atol=1e-4, err_msg="batch rewards")
        np.testing.assert_allclose(np.array(sr), np.asarray(jr), atol=1e-4, err_msg="single rewards")
        salvaged = int(bs["completed"].sum())
    assert salvaged > 0  # the comparison covered salvage and the completion reward
    assert bd.all()


ROW_FIELDS = {
    "envs", "steps", "jax_random_compile_s", "jax_random_run_s", "jax_random_steps_per_s",
    "jax_qnet_compile_s", "jax_qnet_run_s", "jax_qnet_steps_per_s", "numpy_vectorized_steps",
    "numpy_vectorized_run_s", "numpy_vectorized_steps_per_s",
    "ratio_jax_random_to_numpy_single", "ratio_jax_random_to_numpy_vectorized", "peak_rss_mb",
}


@pytest.fixture(scope="module")
def quick_json(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "env.json"
    bench_env.main(["--quick", "--out", str(out)])
    return out


def test_bench_env_quick_writes_every_field(quick_json):
    res = json.loads(quick_json.read_text())
    for key in ("machine", "jax", "settings", "baselines", "rows", "peak_rss_mb", "total_s"):
        assert key in res
    assert {"platform", "cpu_count", "jax", "numpy", "backend", "devices"} <= set(res["machine"])
    assert res["baselines"]["numpy_single"]["env_steps_per_s"] > 0
    assert [r["envs"] for r in res["rows"]] == bench_env.QUICK_SIZES
    for r in res["rows"]:
        assert ROW_FIELDS <= set(r)
        assert r["jax_random_steps_per_s"] > 0 and r["jax_qnet_steps_per_s"] > 0
        assert str(r["envs"]) in res["baselines"]["numpy_vectorized"]
    # The child run under the extra XLA flag: same sizes, its flag recorded, ratios to the
    # default rows of the same run.
    flagged = res["xla_flag_rows"]
    assert bench_env.NO_YNN_REDUCE in flagged["xla_flags"]
    assert bench_env.NO_YNN_REDUCE not in res["settings"]["xla_flags"]
    assert [r["envs"] for r in flagged["rows"]] == bench_env.QUICK_SIZES
    for r, base in zip(flagged["rows"], res["rows"]):
        assert r["ratio_random_to_default"] == pytest.approx(
            r["jax_random_steps_per_s"] / base["jax_random_steps_per_s"])
        assert r["ratio_qnet_to_default"] > 0


def test_readme_table_replaces_between_markers(quick_json, tmp_path, capsys):
    table = readme_table.markdown_table(json.loads(quick_json.read_text()))
    assert table.count("\n| ") == 1 + len(bench_env.QUICK_SIZES)  # separator + rows
    readme = tmp_path / "README.md"
    readme.write_text(f"# T\nbefore\n{readme_table.BEGIN}\nold table\n{readme_table.END}\nafter\n")
    assert readme_table.main(["--json", str(quick_json), "--write", str(readme)]) == 0
    text = readme.read_text()
    assert "old table" not in text and table in text
    assert text.startswith("# T\nbefore\n") and text.endswith(f"{readme_table.END}\nafter\n")
    # Idempotent: a second write gives the same file.
    readme_table.main(["--json", str(quick_json), "--write", str(readme)])
    assert readme.read_text() == text


def test_readme_table_errors_without_markers(quick_json, tmp_path, capsys):
    readme = tmp_path / "README.md"
    readme.write_text("# no markers here\n")
    assert readme_table.main(["--json", str(quick_json), "--write", str(readme)]) == 2
    assert "markers" in capsys.readouterr().err
    assert readme.read_text() == "# no markers here\n"
    with pytest.raises(readme_table.MarkerError):
        readme_table.replace_between_markers("x", "t")


def test_bench_train_quick_writes_every_field(tmp_path):
    from benchmarks import bench_train

    out = tmp_path / "train.json"
    # Two learners cover both paths of the script (off-policy pool and on-policy update);
    # every learner's full-size numbers come from the benchmark itself.
    bench_train.main(["--quick", "--algos", "ddqn", "ppo", "--out", str(out)])
    data = json.loads(out.read_text())
    assert {"machine", "jax", "cpus", "update_floor", "grid", "protocol", "sweep"} <= set(data)
    # The update floor at each S of the grid; a seed-episode's floor is G updates.
    (floor,) = data["update_floor"]
    assert floor["seeds"] == 1 and floor["updates_per_round"] == 3
    assert floor["ms_per_seed_episode"] == pytest.approx(3 * floor["ms_per_seed_update"])
    assert floor["ms_per_seed_update"] == pytest.approx(
        floor["run_s"] * 1e3 / floor["updates_per_seed"])
    # --quick times E = 1 with one seed for every algorithm, in the order given.
    assert [(r["algo"], r["envs"], r["seeds"]) for r in data["grid"]] == [
        ("ddqn", 1, 1), ("ppo", 1, 1)]
    assert data["grid"][1]["cost_vs_ddqn"] == pytest.approx(
        data["grid"][0]["episodes_per_s"] / data["grid"][1]["episodes_per_s"])
    for r in data["grid"]:
        for field in ("envs", "seeds", "iterations", "compile_s", "run_s", "episodes_per_s",
                      "env_steps_per_s", "updates_per_s", "ratio_to_first_E1_S1", "cost_vs_ddqn"):
            assert field in r and r[field] == r[field], field  # present and not NaN
        assert r["episodes_per_s"] > 0
        # E = 1: the time per seed-episode over G floors at the same S.
        assert r["ratio_to_floor"] == pytest.approx(
            1e3 / r["episodes_per_s"] / floor["ms_per_seed_episode"])
    # A paper-protocol row (--quick: the first learner's) with the paper's Table 9 hours beside it.
    assert [r["algo"] for r in data["protocol"]] == ["ddqn"]
    for r in data["protocol"]:
        assert r["wall_s"] > r["compile_s"] > 0
        assert r["speedup_vs_paper"] == pytest.approx(r["paper_table9_h"] * 3600 / r["wall_s"])
    # Sweep throughput for each S and seed block (S = 1 has one layout), relative to the first.
    assert [(r["seeds"], r["seed_block"]) for r in data["sweep"]] == [(1, 1), (2, 1), (2, 2)]
    assert data["sweep"][0]["ratio_to_S1"] == 1.0
    two = {r["seed_block"]: r["seed_episodes_per_s"] for r in data["sweep"] if r["seeds"] == 2}
    assert data["sweep"][1]["cost_vs_one_block"] == pytest.approx(two[2] / two[1])
    assert data["sweep"][2]["cost_vs_one_block"] == 1.0
    for r in data["sweep"]:
        assert r["seed_episodes_per_s"] > 0 and r["extrapolated_full_protocol_s"] > r["compile_s"]
        # The 64-seed sweep: the same run part, 64 / S times over.
        run = r["extrapolated_full_protocol_s"] - r["compile_s"]
        assert r["extrapolated_target_sweep_s"] == pytest.approx(
            r["compile_s"] + run * 64 / r["seeds"])
        assert r["workers"] == 1


def test_profile_self_times_subtract_nested_events():
    from benchmarks import profile_train

    # One thread: a while (0-100 us) holding a fusion (10-30) and a call (40-90) that holds
    # a fusion (50-60); another thread's fusion (0-5) and runtime events are apart.
    ev = [
        {"ph": "X", "name": "while.1", "tid": 1, "ts": 0, "dur": 100},
        {"ph": "X", "name": "fusion.a", "tid": 1, "ts": 10, "dur": 20},
        {"ph": "X", "name": "call.2", "tid": 1, "ts": 40, "dur": 50},
        {"ph": "X", "name": "fusion.a", "tid": 1, "ts": 50, "dur": 10},
        {"ph": "X", "name": "fusion.b", "tid": 2, "ts": 0, "dur": 5},
        {"ph": "X", "name": "ThunkExecutor::Execute", "tid": 1, "ts": 0, "dur": 200},
        {"ph": "i", "name": "fusion.c", "tid": 1, "ts": 3},
    ]
    got = profile_train.self_times(ev)
    assert dict(got) == {"while.1": 30, "fusion.a": 30, "call.2": 40, "fusion.b": 5}


def test_profile_scopes_come_from_the_op_names():
    from benchmarks import profile_train

    scope = profile_train.scope_of
    assert scope("jit(f)/vmap()/while/body/collect/while/body/vmap(env_step)/add") == "env_step"
    assert scope("jit(f)/while/body/learn/sample/transpose(jvp(gradient))/dot") == "gradient"
    assert scope("jit(f)/while/body/collect/while") == "step_loop"
    assert scope("jit(f)/while/body/collect/swapaxes") == "collect (other)"
    assert scope("jit(f)/learn/cond") == "learn (other)"
    assert scope("jit(f)/add") == "other" and scope("") is None
    hlo = """HloModule m, is_scheduled=true

%fused_computation.1 (p: f32[3]) -> f32[3] {
  %p = f32[3]{0} parameter(0)
  ROOT %m = f32[3]{0} multiply(%p, %p), metadata={op_name="jit(f)/collect/while/body/vmap(act)/mul"}
}

%body.2 (a: f32[3]) -> f32[3] {
  %a = f32[3]{0} parameter(0)
  %fusion.5 = f32[3]{0} fusion(%a), kind=kLoop, calls=%fused_computation.1
  %add.6 = f32[3]{0} add(%a, %a), metadata={op_name="jit(f)/collect/while/body/vmap(env_step)/add"}
  %add.7 = f32[3]{0} add(%a, %a), metadata={op_name="jit(f)/collect/while/body/vmap(env_step)/add"}
  ROOT %dot.8 = f32[3]{0} dot(%a, %a), lhs_contracting_dims={0}, rhs_contracting_dims={0}
}

ENTRY %main.9 (x: f32[3]) -> f32[3] {
  %x = f32[3]{0} parameter(0)
  ROOT %dot.10 = f32[3]{0} dot(%x, %x), lhs_contracting_dims={0}, rhs_contracting_dims={0}
}
"""
    got = profile_train.thunk_scopes(hlo)
    # A fusion takes its computation's phase; a nameless dot in the step loop is the
    # Q-network's, elsewhere the gradient's.
    assert got["fusion.5"] == "act" and got["add.6"] == "env_step"
    assert got["dot.8"] == "act" and got["dot.10"] == "gradient"


@pytest.mark.parametrize("num_auvs", [3, 8])
def test_random_joint_actions_are_uniform(num_auvs):
    """Every AUV's action is uniform on 0..16 (chi-square), and AUVs are not coupled: the
    joint counts of two AUVs are uniform on the 17 x 17 grid too."""
    from scipy import stats

    a = np.asarray(bench_env.random_joint_actions(jax.random.PRNGKey(3), 40_000, num_auvs))
    assert a.shape == (40_000, num_auvs) and a.min() >= 0 and a.max() <= 16
    for i in range(num_auvs):
        counts = np.bincount(a[:, i], minlength=17)
        assert stats.chisquare(counts).pvalue > 1e-4, (i, counts)
    pair = np.bincount(a[:, 0] * 17 + a[:, 1], minlength=289)
    assert stats.chisquare(pair).pvalue > 1e-4


def test_reproducibility_first_difference_by_hand():
    """The first episode, over every seed and both logs, where two runs' shared rows part;
    rows only one run has are ignored."""
    from benchmarks.bench_reproducibility import first_difference

    def run(metrics, evals=None):
        return {"metrics.csv": metrics, "eval.csv": evals or {}}

    row = lambda ep, tcr: {"episode": str(ep), "tcr": tcr, "energy": "1"}  # noqa: E731
    ref = run({(0, 1): row(1, "5"), (0, 2): row(2, "6"), (1, 1): row(1, "7"),
               (1, 2): row(2, "8")}, {(0, 2): row(2, "9")})
    same = run({(1, 1): row(1, "7"), (1, 2): row(2, "8"), (1, 3): row(3, "0")})
    assert first_difference(ref, same) is None
    later = run({(0, 1): row(1, "5"), (0, 2): row(2, "6"), (1, 1): row(1, "7"),
                 (1, 2): row(2, "8.1")})
    assert first_difference(ref, later) == (2, 1, "tcr", "metrics.csv")
    in_eval = run(dict(ref["metrics.csv"]), {(0, 2): dict(row(2, "9"), energy="2")})
    assert first_difference(ref, in_eval) == (2, 0, "energy", "eval.csv")
    with pytest.raises(SystemExit, match="share no rows"):
        first_difference(ref, run({(5, 1): row(1, "5")}))
    # Across machines the rows travel as digests, and part where the rows do.
    from benchmarks.bench_reproducibility import digest_rows, row_digests

    there = digest_rows(json.loads(json.dumps(row_digests(ref))))
    assert first_difference(there, digest_rows(row_digests(ref))) is None
    assert first_difference(there, digest_rows(row_digests(later))) == (2, 1, "row",
                                                                        "metrics.csv")


def test_bench_reproducibility_runs_a_cell(tmp_path, capsys, monkeypatch):
    """Two tiny runs through the command line: seed 1 alone is seed 1 of the two-seed
    reference, and the JSON names the CPU and the cell's verdict. The runs go through the
    CLI in this process (the cell sets no XLA flag, and the suite's compiled programs are
    shared); ``test_numerics.py`` runs the CLI in a fresh process."""
    import time

    from apaa_jax.cli.run import main
    from benchmarks import bench_reproducibility

    def in_process(args, out, flags, base):
        assert flags == ""
        start = time.perf_counter()
        assert main([*args, *base, "--out", str(out), "--no-progress"]) == 0
        return time.perf_counter() - start

    monkeypatch.setattr(bench_reproducibility, "_cli", in_process)
    out = tmp_path / "repro.json"
    assert bench_reproducibility.main(["--algo", "ddqn", "--episodes", "4", "--cells", "alone",
                                       "--work", str(tmp_path / "work"),
                                       "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert [c["cell"] for c in res["cells"]] == ["alone"]
    assert res["cells"][0]["verdict"] == "identical" and res["cpu_model"]
    assert "| alone | reference | identical |" in capsys.readouterr().out
    assert {r[0] for r in res["row_digests"]["reference"]["metrics.csv"]} == {0, 1}


def test_bench_reproducibility_cli_says_which_run_failed(tmp_path):
    """A cell's process that fails stops the benchmark with its command and exit status."""
    from benchmarks.bench_reproducibility import _cli

    with pytest.raises(SystemExit, match=r"--numerics fast .* failed \(2\)"):
        _cli(["train", "--numerics", "fast"], tmp_path / "x", "--xla_cpu_max_isa=AVX2", [])
    assert not (tmp_path / "x").exists()
