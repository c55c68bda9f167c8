"""The training loop (docs/training.md): one compiled iteration, seeds, learning, the host
loop's files, resume and its errors, and the train/eval/plot CLI. Tiny sizes throughout."""

from __future__ import annotations

import csv
import dataclasses
import json
import re
import shutil
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from apaa_jax.cli.run import main
from apaa_jax.env import EnvParams, make_scenario, save_scenario
from apaa_jax.play.rollout import rollout
from apaa_jax.policies import random_policy
from apaa_jax.training import interrupt
from apaa_jax.training.checkpoint import Checkpointer, CheckpointError
from apaa_jax.training.config import TrainConfig
from apaa_jax.training.loop import run_training, timeline_columns
from apaa_jax.training.make_train import make_train, seed_keys
from apaa_jax.training.placement import LocalPlacement
from apaa_jax.training.result import RunResult
from apaa_jax.training.rundir import RunDirError
from apaa_jax.training.seed_blocks import blocked

N_U = 2
METRICS = ("tcr", "task_reward", "energy_used", "collisions", "time", "salvaged")
TRAIN_HEADER = ["seed", "episode", *METRICS, "epsilon"]
EVAL_HEADER = ["seed", "episode", *METRICS]


def tiny_params(max_steps: int = 20) -> EnvParams:
    """Two AUVs, each 2 m south of its own target, no eddies."""
    sc = make_scenario(auv_pos=[[3, 3], [7, 7]], auv_speed=[1, 1], auv_power=[3, 3],
                       auv_energy=[600, 600], target_pos=[[3, 5], [7, 5]], target_weight=[2, 2],
                       target_emergency=[8, 8], eddy_center=np.zeros((0, 2)),
                       eddy_strength=np.zeros((0,)))
    return EnvParams(scenario=sc, max_steps=max_steps)


PARAMS = tiny_params()
# One configuration for the whole module, because compiling dominates the cost: the same
# program then serves the chunk tests, the learning test and the host loop (shared through
# the persistent cache below). 400 episodes = 100 iterations of E = 4, L = 1 -> 4 rounds of
# G = 1 update per iteration; K = 25 iterations (100 episodes) per compiled call.
CFG = TrainConfig(episodes=400, num_envs=4, num_seeds=3, seed=0, train_every=1, hidden=32,
                  layers=1, batch_size=32, buffer_size=16000, target_period=20, updates_per_round=1,
                  eps0=0.8, eps_decay=0.98, lr=3e-3, eval_every=300, iters_per_call=25,
                  checkpoint_interval_s=0.0)
# checkpoint_interval_s = 0: a checkpoint after every chunk, which these tests count and delete.
QUIET = {"progress": False, "log": lambda *a, **k: None}


@pytest.fixture(scope="module", autouse=True)
def _share_compiled_programs(compile_cache):
    """Every test of this module shares the module's compile cache (see conftest)."""
    yield


def host(tree):
    return jax.tree.map(np.asarray, tree)


def read_rows(path):
    with Path(path).open(newline="") as f:
        return list(csv.reader(f))


def snapshot(directory):
    """Every file under ``directory`` and its bytes."""
    d = Path(directory)
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def checkpoint_steps(run):
    return sorted(int(p.name) for p in (Path(run) / "checkpoints").iterdir() if p.name.isdigit())


# ------------------------------------------------------------------ the compiled iteration


@pytest.fixture(scope="module")
def chunked():
    """S = 3 seeds: 4 calls of one jitted K = 25 chunk (= the 100 iterations of CFG), each
    call the seed-block program that ``run_training`` runs (one width-``seed_block`` program
    per block)."""
    train = make_train(CFG, PARAMS)
    rs0 = jax.vmap(train.init)(seed_keys(CFG))
    one_block = jax.tree.map(lambda x: x[:CFG.seed_block], rs0)
    text = jax.jit(jax.vmap(lambda r: train.chunk(r, 25))).lower(one_block).as_text()
    fn = blocked(lambda r: train.chunk(r, 25), CFG.seed_block).lower(rs0).compile()
    rs, outs, states = rs0, [], []
    for _ in range(4):
        rs, out = fn(rs)
        outs.append(host(out))
        states.append(host(rs))
    out = jax.tree.map(lambda *xs: np.concatenate(xs, axis=1), *outs)  # (S, 100, E)
    return {"rs0": rs0, "rs": states[-1], "out": out, "first": (states[0], outs[0]), "hlo": text,
            "train": train}


def test_chunk_is_one_program_with_the_loop_inside(chunked):
    assert "callback" not in chunked["hlo"]  # no host round trip inside the chunk
    out, rs = chunked["out"], chunked["rs"]
    assert out["metrics"].tcr.shape == (3, 100, 4)
    np.testing.assert_array_equal(rs.episodes, [400] * 3)
    np.testing.assert_array_equal(chunked["first"][0].episodes, [100] * 3)
    # 100 iterations x E/L = 4 rounds x G = 1 update.
    np.testing.assert_array_equal(rs.agent.updates, [400] * 3)
    # eps is logged before each iteration's rounds: iteration i starts at 0.8 * 0.98^(4 i).
    want_eps = 0.8 * 0.98 ** (4 * np.arange(100))
    np.testing.assert_allclose(out["epsilon"], np.broadcast_to(want_eps[None, :, None], (3, 100, 4)),
                               rtol=1e-4)
    np.testing.assert_allclose(rs.agent.epsilon, 0.8 * 0.98**400, rtol=1e-4)
    # Every valid step of every AUV entered the pool: N_u times the summed episode lengths
    # (at most 400 * 20 * 2 = 16000, the capacity, so nothing was overwritten).
    steps = out["metrics"].time.sum(axis=(1, 2))
    assert np.all(steps <= 400 * 20) and np.all(steps >= 400)
    np.testing.assert_array_equal(rs.agent.buffer.size, N_U * steps)
    np.testing.assert_array_equal(rs.agent.buffer.ptr, (N_U * steps) % 16000)
    # The target network copies every 20 updates; 400 is a multiple, so it equals the online one.
    for a, b in zip(jax.tree.leaves(rs.agent.params), jax.tree.leaves(rs.agent.target_params)):
        np.testing.assert_array_equal(a, b)


def test_the_iteration_names_the_profilers_phases():
    """``benchmarks/profile_train.py`` attributes an iteration's time by named scopes: every
    phase of the step loop and of the learner must reach the program under its name (read
    off the lowered program's debug locations: naming needs no compile). APAA's iteration
    has every phase of DDQN's and its own."""
    from benchmarks.profile_train import scope_of

    train = make_train(dataclasses.replace(CFG, algo="apaa"), PARAMS)
    text = jax.jit(train.iteration).lower(train.init(jax.random.PRNGKey(0))).as_text(
        debug_info=True)
    phases = {scope_of(n) for n in re.findall(r'loc\("([^"]*/[^"]*)"', text)}
    want = {"draw", "act", "env_step", "record", "step_loop", "store", "sample", "gradient",
            "optimizer", "target_copy", "task_sequences", "amendment"}
    assert want <= phases, want - phases


@pytest.fixture(scope="module")
def separate():
    """``Train.train`` (init + every iteration) of a 100-episode run, each seed's key alone,
    and seed 0 twice."""
    train = make_train(dataclasses.replace(CFG, episodes=100), PARAMS)
    fn = jax.jit(train.train)
    keys = seed_keys(CFG)
    runs = [host(fn(keys[s])) for s in range(CFG.num_seeds)]
    again = host(fn(keys[0]))
    return runs, again


def test_train_end_to_end_and_same_seed_is_reproducible(separate):
    runs, again = separate
    (rs, out), (rs2, out2) = runs[0], again
    assert out["metrics"].tcr.shape == (25, 4)
    assert int(rs.episodes) == 100 and int(rs.agent.updates) == 100
    for a, b in zip(jax.tree.leaves((rs, out)), jax.tree.leaves((rs2, out2))):
        np.testing.assert_array_equal(a, b)


def test_vmapped_seeds_equal_separate_runs(chunked, separate):
    runs, _ = separate
    rs_v, out_v = chunked["first"]  # the vmapped run after its first 100 episodes
    for s, (rs, out) in enumerate(runs):
        for name in METRICS:
            np.testing.assert_allclose(getattr(out_v["metrics"], name)[s],
                                       getattr(out["metrics"], name), rtol=1e-5, atol=1e-4,
                                       err_msg=f"seed {s} {name}")
        np.testing.assert_allclose(out_v["epsilon"][s], out["epsilon"], rtol=1e-6)
        for a, b in zip(jax.tree.leaves(jax.tree.map(lambda x, s=s: x[s], rs_v.agent.params)),
                        jax.tree.leaves(rs.agent.params)):
            np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5)


def test_seeds_give_different_runs(chunked):
    tcr = chunked["out"]["metrics"].tcr
    p = chunked["rs"].agent.params["params"]["Dense_0"]["kernel"]
    for s, t in ((0, 1), (0, 2), (1, 2)):
        assert not np.allclose(tcr[s], tcr[t])
        assert not np.allclose(p[s], p[t])


def test_short_run_beats_random_and_untrained_policies(chunked):
    """The 400 episodes of CFG learn: the greedy policy of each seed after training, averaged
    over the 3 seeds, against random play and against the untrained greedy policy."""
    evaluate = jax.jit(jax.vmap(chunked["train"].evaluate))
    trained = host(evaluate(chunked["rs"].agent).metrics)
    untrained = host(evaluate(chunked["rs0"].agent).metrics)
    rand = jax.jit(jax.vmap(lambda k: rollout(k, PARAMS, random_policy)[1].metrics))
    random_m = host(rand(jax.random.split(jax.random.PRNGKey(11), 64)))
    # Random play pays ~1.5 per AUV-step in energy and move penalties (about -55 here) and
    # rarely salvages; salvaging both targets within a few steps is worth about +27.
    assert trained.tcr.mean() > random_m.tcr.mean() + 20, (trained.tcr, random_m.tcr.mean())
    assert trained.tcr.mean() > untrained.tcr.mean() + 20, (trained.tcr, untrained.tcr)
    assert trained.salvaged.mean() > random_m.salvaged.mean() + 0.5


# ------------------------------------------------------------------------ the host loop


def cli_argv(config: TrainConfig, scenario, out) -> list[str]:
    """``run.py train`` arguments that rebuild ``config`` exactly (every other field by --set)."""
    argv = ["train", "--algo", config.algo, "--scenario", str(scenario), "--episodes",
            str(config.paper.episodes), "--envs", str(config.num_envs), "--seeds",
            str(config.num_seeds),
            "--seed", str(config.seed), "--out", str(out), "--no-progress"]
    own = {"algo", "episodes", "num_envs", "num_seeds", "seed"}
    for name, value in config.flat().items():
        if name not in own:
            argv += ["--set", f"{name}={value if isinstance(value, str) else repr(value)}"]
    return argv


def test_summary_timeline_states_compile_time_where_it_changes():
    # timing.json's rows [episode, wall s, compile s]: compiled in the first chunk (0.5 s),
    # a shorter last chunk compiled again (0.2 s more), a resumed segment compiled nothing.
    rows = [[100, 1.0, 0.5], [200, 1.5, 0.5], [250, 2.0, 0.7], [300, 2.6, 0.7]]
    assert timeline_columns(rows) == {"episode": [100, 200, 250, 300],
                                      "wall_s": [1.0, 1.5, 2.0, 2.6],
                                      "compile_s_at": [[100, 0.5], [250, 0.7]]}
    assert timeline_columns([[8, 0.3, 0.0]])["compile_s_at"] == [[8, 0.0]]  # cached program


@pytest.fixture(scope="module")
def fresh_run(tmp_path_factory):
    """CFG trained from scratch through the CLI (``run.py train``) on the tiny scenario file."""
    base = tmp_path_factory.mktemp("loop")
    scenario = base / "tiny.json"
    save_scenario(scenario, PARAMS)
    out = base / "fresh"
    rc = main(cli_argv(CFG, scenario, out))
    return out, rc


@pytest.fixture
def copy_of(fresh_run, tmp_path):
    def make(name="run"):
        dst = tmp_path / name
        shutil.copytree(fresh_run[0], dst)
        return dst

    return make


def test_cli_train_writes_curves_and_summary(fresh_run):
    out, rc = fresh_run
    assert rc == 0
    assert (out / "learning_curves.png").stat().st_size > 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["episodes"] == 400 and summary["seeds"] == 3
    greedy = summary["greedy_eval"]
    assert set(greedy["metrics"]) == set(METRICS)
    assert greedy["evaluations"] == 2 and greedy["episodes"] == [300, 400]
    ev = read_rows(out / "eval.csv")[1:]
    for name in METRICS:  # mean over seeds of the last evaluations (here the ones at 300, 400)
        col = EVAL_HEADER.index(name)
        want = np.mean([float(r[col]) for r in ev])
        assert greedy["metrics"][name]["mean"] == pytest.approx(want, rel=1e-5, abs=1e-5)
        assert greedy["metrics"][name]["n"] == 3


def test_run_training_writes_its_files(fresh_run):
    out, _ = fresh_run
    stored = json.loads((out / "config.json").read_text())
    assert stored["config"] == CFG.to_dict()
    assert stored["scenario"]["max_steps"] == 20 and len(stored["scenario"]["auvs"]) == 2
    rows = read_rows(out / "metrics.csv")
    assert rows[0] == TRAIN_HEADER
    body = rows[1:]
    assert len(body) == CFG.num_seeds * CFG.paper.episodes
    # Appended chunk by chunk (K E = 100 episodes of every seed), each (seed, episode) once.
    pairs = [(int(r[0]), int(r[1])) for r in body]
    assert pairs[:300] == [(s, e) for s in range(3) for e in range(1, 101)]
    assert sorted(pairs) == [(s, e) for s in range(3) for e in range(1, 401)]
    eps = np.array([float(r[-1]) for r in body])
    ep = np.array([int(r[1]) for r in body])
    np.testing.assert_allclose(eps, 0.8 * 0.98 ** (4 * ((ep - 1) // 4)), rtol=1e-4)
    ev = read_rows(out / "eval.csv")
    assert ev[0] == EVAL_HEADER
    # eval_every = 300: after the chunk that ends at 300 (scheduled), and at the end (400).
    assert [(int(r[0]), int(r[1])) for r in ev[1:]] == [(s, e) for e in (300, 400) for s in range(3)]
    # One checkpoint per chunk (iterations 25, 50, 75, 100), the newest keep_checkpoints = 3.
    assert checkpoint_steps(out) == [50, 75, 100]


def test_metrics_csv_holds_the_compiled_runs_numbers(fresh_run, chunked):
    body = read_rows(fresh_run[0] / "metrics.csv")[1:]
    got = np.zeros((3, 400, 6))
    for r in body:
        got[int(r[0]), int(r[1]) - 1] = [float(x) for x in r[2:8]]
    for j, name in enumerate(METRICS):
        want = getattr(chunked["out"]["metrics"], name).reshape(3, 400)
        np.testing.assert_allclose(got[:, :, j], want, rtol=1e-5, atol=1e-4, err_msg=name)


def test_sparse_checkpoints_change_no_number_and_still_save_where_a_run_stops(fresh_run,
                                                                               tmp_path,
                                                                               monkeypatch):
    """``checkpoint_interval_s``: with every chunk inside the interval a run saves only at its
    end, with the same files; stopped by Ctrl-C it saves where it stops, and the resume gives
    the uninterrupted run's files."""
    sparse = dataclasses.replace(CFG, checkpoint_interval_s=1e9)
    whole = tmp_path / "whole"
    run_training(sparse, PARAMS, whole, **QUIET)
    assert checkpoint_steps(whole) == [100]
    for name in ("metrics.csv", "eval.csv"):
        assert (whole / name).read_text() == (fresh_run[0] / name).read_text(), name

    # Ctrl-C arrives while the first chunk's end is handled (the programs are cached, so no
    # compile message comes first): the run stops after the next chunk, and saves there.
    note = interrupt.note

    def ctrl_c_at_first_note(*a, **k):
        interrupt.request()
        note(*a, **k)

    monkeypatch.setattr(interrupt, "note", ctrl_c_at_first_note)
    cut = tmp_path / "cut"
    with interrupt.deferred(), pytest.raises(interrupt.Interrupted):
        run_training(sparse, PARAMS, cut, **QUIET)
    monkeypatch.setattr(interrupt, "note", note)
    assert checkpoint_steps(cut) == [50]  # none at 25 (inside the interval), one at the stop
    run_training(sparse, PARAMS, cut, resume=True, **QUIET)
    for name in ("metrics.csv", "eval.csv"):
        assert (cut / name).read_text() == (fresh_run[0] / name).read_text(), name
    assert checkpoint_steps(cut) == [50, 100]


def test_existing_run_dir_is_refused_and_left_untouched(fresh_run):
    out = fresh_run[0]
    before = snapshot(out)
    with pytest.raises(RunDirError, match="--resume.*--overwrite"):
        run_training(CFG, PARAMS, out, **QUIET)
    with pytest.raises(RunDirError):
        run_training(dataclasses.replace(CFG, lr=0.5), PARAMS, out, **QUIET)
    assert snapshot(out) == before


def test_overwrite_then_resume_equals_uninterrupted(fresh_run, copy_of):
    fresh = fresh_run[0]
    run = copy_of()
    (run / "stray.txt").write_text("not ours")
    half = dataclasses.replace(CFG, episodes=200)
    run_training(half, PARAMS, run, overwrite=True, **QUIET)
    # The old run is gone: 200 episodes per seed, its own checkpoints, a final eval at 200.
    assert len(read_rows(run / "metrics.csv")) == 1 + 3 * 200
    assert checkpoint_steps(run) == [25, 50]
    assert [int(r[1]) for r in read_rows(run / "eval.csv")[1:]] == [200] * 3
    assert json.loads((run / "config.json").read_text())["config"]["paper"]["episodes"] == 200
    assert (run / "stray.txt").read_text() == "not ours"  # only the run's own files go
    # Stored flat, as records were before the config had sections: it resumes the same.
    record = json.loads((run / "config.json").read_text())
    record["config"] = half.flat()
    (run / "config.json").write_text(json.dumps(record))

    run_training(CFG, PARAMS, run, resume=True, **QUIET)
    # The final eval at 200 of the shorter run is not one an uninterrupted run makes: dropped.
    assert (run / "metrics.csv").read_text() == (fresh / "metrics.csv").read_text()
    assert (run / "eval.csv").read_text() == (fresh / "eval.csv").read_text()
    assert checkpoint_steps(run) == [50, 75, 100]
    assert json.loads((run / "config.json").read_text())["config"] == CFG.to_dict()  # sectioned


def test_a_rerun_in_the_process_reuses_its_programs(fresh_run, tmp_path):
    """The same configuration and scenario trained again in one process reuses the compiled
    programs (nothing is compiled) and gives the same files; any other configuration,
    scenario or JAX flag gets programs of its own."""
    from apaa_jax.training import loop
    from apaa_jax.training.placement import LocalPlacement

    first = run_training(CFG, PARAMS, tmp_path / "a", **QUIET)
    again = run_training(CFG, PARAMS, tmp_path / "b", **QUIET)
    assert again.train is first.train and again.summary["compile_s"] == 0.0
    for name in ("metrics.csv", "eval.csv"):
        assert (tmp_path / "b" / name).read_bytes() == (fresh_run[0] / name).read_bytes()
    pl = LocalPlacement()
    same = loop.programs(CFG, tiny_params(), pl)  # an equal scenario, built anew
    assert same["train"] is first.train
    # Which seeds and how many do not enter a block's program: a seed re-run alone (reproduce)
    # or a sweep's share reuses it.
    assert loop.programs(dataclasses.replace(CFG, num_seeds=CFG.num_seeds + 1, seed_offset=3),
                         PARAMS, pl)["train"] is first.train
    assert loop.programs(dataclasses.replace(CFG, lr=2e-3), PARAMS, pl)["train"] is not first.train
    assert loop.programs(CFG, tiny_params(max_steps=21), pl)["train"] is not first.train
    flag = jax.config.read("jax_disable_most_optimizations")
    jax.config.update("jax_disable_most_optimizations", not flag)
    try:
        assert loop.programs(CFG, PARAMS, pl)["train"] is not first.train
    finally:
        jax.config.update("jax_disable_most_optimizations", flag)


def test_the_progress_bar_moves_within_a_chunk_and_changes_no_number(fresh_run, tmp_path,
                                                                     monkeypatch):
    """With the bar on, each K = 25 chunk of a one-block run (seed 0 alone) runs as 5 calls
    of a 5-iteration program (the bar moves every 20 episodes, not every 100), with no host
    callback inside it; its logs, evaluations and final state are bit for bit seed 0's of
    the fixture's run, one call per chunk (``--no-progress``): checkpoints, evaluations and
    logs still come at the chunk ends. (A run of several seed blocks keeps one call per
    chunk.)"""
    from apaa_jax.progress import Bar
    from apaa_jax.training import host, loop
    from apaa_jax.training.runs import load_run

    moves = []

    class Counted(Bar):
        def advance(self, n, fields=None):
            moves.append(n)
            super().advance(n, fields)

    monkeypatch.setattr(host, "Bar", Counted)
    alone = dataclasses.replace(CFG, num_seeds=1)
    shown = run_training(alone, PARAMS, tmp_path / "bar", progress=True, log=lambda *a: None)
    assert ("learn", 5) in loop.programs(alone, PARAMS)["chunks"]
    assert "callback" not in jax.jit(jax.vmap(lambda r: shown.train.chunk(r, 5))).lower(
        jax.tree.map(lambda x: x[:1], jax.vmap(shown.train.init)(seed_keys(alone)))).as_text()
    assert moves == [20] * 20  # every 5 iterations of E = 4, not every chunk of 100 episodes
    for name in ("metrics.csv", "eval.csv"):
        want = [r for r in read_rows(fresh_run[0] / name) if r[0] in ("seed", "0")]
        assert read_rows(tmp_path / "bar" / name) == want, name
    assert checkpoint_steps(tmp_path / "bar") == checkpoint_steps(fresh_run[0])
    plain = load_run(fresh_run[0])
    for a, b in zip(jax.tree.leaves(shown.state), jax.tree.leaves(plain.state)):
        np.testing.assert_array_equal(np.asarray(a)[0], np.asarray(b)[0])
    timeline = json.loads((tmp_path / "bar" / "summary.json").read_text())["timeline"]
    assert timeline["episode"] == [100, 200, 300, 400]  # one row per chunk, as before
    # Three seeds are three blocks: one call per chunk, the bar on or not.
    moves.clear()
    many = run_training(CFG, PARAMS, tmp_path / "many", progress=True, log=lambda *a: None)
    assert many.summary["compile_s"] == 0.0  # the K = 25 program of the fixture, no other
    assert moves == [100] * 4


def test_a_time_limit_stops_after_a_chunk_and_resume_finishes_it_exactly(fresh_run, tmp_path):
    """``max_wall_s`` (``--max-minutes``) stops the paper trainer after the first chunk that
    ends past it, as it stops the generalist: checkpoint and logs of that chunk stand, no
    final evaluation is added, and a resume gives the uninterrupted run's files."""
    run = tmp_path / "limited"
    stopped = run_training(CFG, PARAMS, run, max_wall_s=0.0, **QUIET)
    # K = 25 iterations of E = 4: the first chunk ends at episode 100 of 400.
    assert stopped.summary["finished"] is False and stopped.summary["stopped"] == "time limit"
    assert stopped.summary["episodes"] == 100
    assert checkpoint_steps(run) == [25]
    assert len(read_rows(run / "metrics.csv")) == 1 + 3 * 100
    assert not (run / "eval.csv").exists()  # eval_every = 300: none yet, and no final one
    done = run_training(CFG, PARAMS, run, resume=True, **QUIET)
    assert done.summary["finished"] is True and done.summary["stopped"] is None
    for name in ("metrics.csv", "eval.csv"):
        assert (run / name).read_bytes() == (fresh_run[0] / name).read_bytes(), name


def test_run_directories_name_their_trainer_and_resume_only_their_own(copy_of):
    from apaa_jax.training.rundir import trainer_of

    run = copy_of()
    record = json.loads((run / "config.json").read_text())
    assert record["trainer"] == "paper"
    # Records from before runs named their trainer: told apart by the network.
    assert trainer_of({"config": {"network": "mlp"}}) == "paper"
    assert trainer_of({"config": {"network": "attention"}}) == "generalist"
    record["trainer"] = "generalist"
    (run / "config.json").write_text(json.dumps(record))
    with pytest.raises(CheckpointError, match="it is a generalist run, not a paper run"):
        run_training(CFG, PARAMS, run, resume=True, **QUIET)


def test_the_program_cache_keys_on_the_flags_and_keeps_the_newest(monkeypatch):
    from apaa_jax.training.program_cache import ProgramCache

    cache, built = ProgramCache(2), []

    def build(name):
        return lambda: built.append(name) or name

    assert cache.get(("a",), build("a")) == "a" and cache.get(("a",), build("a2")) == "a"
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_enable_fast_math=false")
    assert cache.get(("a",), build("a-flags")) == "a-flags"  # other XLA flags: a new build
    cache.get(("b",), build("b"))  # three keys in a cache of two: the oldest ("a") goes
    assert len(cache) == 2
    assert built == ["a", "a-flags", "b"]


def test_resume_with_a_changed_field_names_it(copy_of):
    run = copy_of()
    before = snapshot(run)
    with pytest.raises(CheckpointError, match="'lr'"):
        run_training(dataclasses.replace(CFG, lr=2e-3), PARAMS, run, resume=True, **QUIET)
    with pytest.raises(CheckpointError, match="'num_envs'"):
        run_training(dataclasses.replace(CFG, num_envs=8), PARAMS, run, resume=True, **QUIET)
    with pytest.raises(CheckpointError, match="scenario"):
        run_training(CFG, tiny_params(max_steps=21), run, resume=True, **QUIET)
    assert snapshot(run) == before


# Orbax's failed read leaves tensorstore futures behind ("Event loop is closed"): upstream noise.
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
@pytest.mark.parametrize("damage", ["truncate", "delete"])
def test_corrupt_checkpoint_is_an_error_not_a_restart(copy_of, damage):
    run = copy_of()
    files = [p for p in (run / "checkpoints" / "100").rglob("*") if p.is_file() and p.parent.name == "d"]
    assert files, "expected array files under checkpoints/100/**/d/"
    for p in files:
        if damage == "truncate":
            p.write_bytes(p.read_bytes()[: p.stat().st_size // 3])
        else:
            p.unlink()
    metrics, evals = (run / "metrics.csv").read_text(), (run / "eval.csv").read_text()
    with pytest.raises(CheckpointError, match="checkpoint 100 .*corrupt"):
        run_training(dataclasses.replace(CFG, episodes=500), PARAMS, run, resume=True, **QUIET)
    assert (run / "metrics.csv").read_text() == metrics
    assert (run / "eval.csv").read_text() == evals
    assert checkpoint_steps(run) == [50, 75, 100]


def test_resume_without_checkpoints_is_an_error(copy_of):
    run = copy_of()
    shutil.rmtree(run / "checkpoints")
    metrics = (run / "metrics.csv").read_text()
    with pytest.raises(CheckpointError, match="no checkpoint"):
        run_training(CFG, PARAMS, run, resume=True, **QUIET)
    assert (run / "metrics.csv").read_text() == metrics


def test_resume_where_there_is_no_run(tmp_path):
    with pytest.raises(RunDirError, match="no config.json"):
        run_training(CFG, PARAMS, tmp_path, resume=True, **QUIET)
    with pytest.raises(RunDirError):
        run_training(CFG, PARAMS, tmp_path / "missing", resume=True, **QUIET)
    assert not (tmp_path / "missing").exists()


# ----------------------------------------------------------------------------------- CLI

def test_cli_eval_and_plot(fresh_run):
    out, _ = fresh_run
    assert main(["eval", "--run", str(out)]) == 0
    assert (out / "eval_best.png").stat().st_size > 0
    result = json.loads((out / "eval_summary.json").read_text())
    assert len(result["per_seed"]) == 3 and result["best_seed"] in (0, 1, 2)
    # The evaluation at the last checkpoint is the final row of eval.csv, seed by seed.
    last = [r for r in read_rows(out / "eval.csv")[1:] if int(r[1]) == 400]
    for s, row in enumerate(last):
        assert result["per_seed"][s]["tcr"] == pytest.approx(float(row[2]), rel=1e-5, abs=1e-4)
    (out / "learning_curves.png").unlink()
    assert main(["plot", "--run", str(out)]) == 0
    assert (out / "learning_curves.png").stat().st_size > 0


@pytest.mark.parametrize("item,field", [("nosuch=1", "nosuch"), ("gamma=2", "gamma"),
                                        ("batch_size=abc", "batch_size"), ("num_envs=0", "num_envs")])
def test_cli_bad_set_is_a_usage_error(tmp_path, capsys, item, field):
    out = tmp_path / "run"
    rc = main(["train", "--episodes", "4", "--out", str(out), "--no-progress", "--set", item])
    assert rc == 2
    assert f"'{field}'" in capsys.readouterr().err
    assert not out.exists()


def test_cli_eval_of_a_non_run_is_a_usage_error(tmp_path, capsys):
    assert main(["eval", "--run", str(tmp_path)]) == 2
    assert "config.json" in capsys.readouterr().err


# ------------------------------------------------------------------------- config checks


@pytest.mark.parametrize("changes,field", [
    ({"num_envs": 0}, "num_envs"),
    ({"gamma": 1.5}, "gamma"),
    ({"eps_decay": 0.0}, "eps_decay"),
    ({"lr": -1.0}, "lr"),
    ({"batch_size": 2.5}, "batch_size"),
    ({"iters_per_call": -1}, "iters_per_call"),
    ({"algo": "not-an-algo"}, "algo"),
    ({"num_envs": 3, "train_every": 2}, "num_envs"),
])
def test_config_validation_names_the_field(changes, field):
    with pytest.raises(ValueError, match=f"'{field}'") as err:
        TrainConfig(**changes)
    if "train_every" in changes:
        assert "train_every" in str(err.value)


def test_config_overrides_and_derived_sizes():
    cfg = TrainConfig().with_overrides(["gamma=0.95", "num_envs=8", "train_every=4", "episodes=100"])
    assert (cfg.gamma, cfg.num_envs, cfg.paper.train_every) == (0.95, 8, 4)
    assert cfg.iterations == 13  # ceil(100 / 8)
    assert cfg.rounds_per_iteration == 2
    assert cfg.chunk_iterations == 250 // 8
    assert TrainConfig(num_envs=500).chunk_iterations == 1
    with pytest.raises(ValueError, match="'nosuch'"):
        TrainConfig.from_dict({"nosuch": 1})
    assert TrainConfig.from_dict(cfg.to_dict()) == cfg


def test_a_restore_error_quotes_orbax_on_one_line_cut_at_400_characters(tmp_path, monkeypatch):
    ckpt = Checkpointer(tmp_path / "ck")
    with pytest.raises(CheckpointError) as err:
        ckpt.restore({"a": np.zeros(3, np.float32)})
    assert str(err.value) == f"no checkpoint found in '{tmp_path / 'ck'}'"
    ckpt.save(3, {"a": np.zeros(3, np.float32)})
    long = "bad  file\n\t" * 50  # collapses to "bad file bad file ...": 449 characters

    def fail(*_, **__):
        raise ValueError(long)

    monkeypatch.setattr(ckpt._mgr, "restore", fail)
    with pytest.raises(CheckpointError) as err:
        ckpt.restore({"a": np.zeros(3, np.float32)})
    quoted = ("bad file " * 50)[:400]
    assert str(err.value) == (
        f"checkpoint 3 in '{tmp_path / 'ck'}' is corrupt or does not match this run's "
        f"configuration (ValueError: {quoted}); nothing was restarted")


def test_a_sharded_restore_keeps_the_templates_sharding_and_a_plain_one_does_not(tmp_path):
    # A multi-process run restores every array with its template's sharding (its own seeds
    # only); one process gets plain local arrays. The saved array is a plain one, so only the
    # template can give the restored one a NamedSharding over the seeds axis.
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    ckpt = Checkpointer(tmp_path / "ck")
    ckpt.save(0, {"w": jnp.arange(4.0)})
    seeds = NamedSharding(Mesh(np.array(jax.devices()[:1]), ("seeds",)), PartitionSpec("seeds"))
    template = {"w": jax.device_put(jnp.zeros(4), seeds)}
    kept = ckpt.restore(template, keep_sharding=True)["w"]
    assert isinstance(kept.sharding, NamedSharding)
    assert kept.sharding.spec == PartitionSpec("seeds")
    assert kept.tolist() == [0.0, 1.0, 2.0, 3.0]
    plain = ckpt.restore(template)["w"]
    assert not isinstance(plain.sharding, NamedSharding)
    assert plain.tolist() == [0.0, 1.0, 2.0, 3.0]


def test_a_results_agent_state_takes_a_seed_of_the_run_only():
    import types

    state = types.SimpleNamespace(agent={"w": np.arange(6.0).reshape(3, 2)})
    result = RunResult(config=types.SimpleNamespace(num_seeds=3), env_params=None, state=state,
                       metrics={}, evaluations={}, summary={})
    assert result.agent_state(2)["w"].tolist() == [4.0, 5.0]
    for seed in (3, -1):
        with pytest.raises(ValueError) as err:
            result.agent_state(seed)
        assert str(err.value) == f"seed must be in 0..2, got {seed}"


def test_a_folder_without_a_run_record_is_named_in_full(tmp_path):
    from apaa_jax.training.rundir import read_record

    with pytest.raises(RunDirError) as err:
        read_record(tmp_path)
    assert str(err.value) == f"'{tmp_path}' holds no config.json (not a training run directory)"
    (tmp_path / "config.json").write_text('{"config": {}}')
    with pytest.raises(RunDirError) as err:
        read_record(tmp_path)
    assert str(err.value) == f"'{tmp_path / 'config.json'}' is not a run config (no scenario)"
    (tmp_path / "config.json").write_text("[1, 2]")
    with pytest.raises(RunDirError) as err:
        read_record(tmp_path)
    assert str(err.value) == (f"'{tmp_path / 'config.json'}' is not a run config "
                              "(no config or scenario)")


class _Placement:
    """A stand-in for a multi-process placement: records its barriers."""

    def __init__(self, is_writer):
        self.is_writer, self.barriers = is_writer, []

    def sync(self, name):
        self.barriers.append(name)


def test_prepare_by_hand_resume_of_an_older_record_and_the_writer_alone_writes(tmp_path):
    from apaa_jax.training.rundir import prepare

    config = TrainConfig().to_dict()
    record = {"trainer": "paper", "config": config, "scenario": {"auvs": 2}}
    kw = dict(overwrite=False, resumable=(), own_files=("metrics.csv",))
    # Only the writing process writes, and every process passes the barrier first.
    reader, writer = _Placement(False), _Placement(True)
    assert prepare(tmp_path / "r", record, resume=False, placement=reader, **kw) == record
    assert reader.barriers == ["apaa_jax:prepare"] and not (tmp_path / "r").exists()
    assert prepare(tmp_path / "r", record, resume=False, placement=writer, **kw) == record
    assert writer.barriers == ["apaa_jax:prepare"]
    assert json.loads((tmp_path / "r" / "config.json").read_text()) == record
    # A record written before runs named their trainer resumes as its trainer's run.
    older = {"config": config, "scenario": {"auvs": 2}}
    (tmp_path / "r" / "config.json").write_text(json.dumps(older))
    assert prepare(tmp_path / "r", record, resume=True, **kw)["trainer"] == "paper"
    with pytest.raises(CheckpointError) as err:
        prepare(tmp_path / "r", {**record, "scenario": {"auvs": 3}}, resume=True, **kw)
    assert str(err.value) == (
        f"--resume: the run in '{tmp_path / 'r'}' was made with other settings: the scenario "
        "differs from the one the run used; resume with the same settings or start a new run")


def test_load_run_keeps_the_records_meta_and_refuses_an_unlaid_generalist(fresh_run, copy_of):
    from apaa_jax.training.runs import load_run

    run = copy_of()
    record = json.loads((run / "config.json").read_text())
    assert load_run(run).meta == record["meta"] == {"scenario": str(fresh_run[0].parent / "tiny.json")}
    generalist = TrainConfig(network="attention", interface="macro", algo="ppo", num_envs=2)
    old = {"config": generalist.to_dict(), "scenario": record["scenario"]}  # no layout
    (run / "config.json").write_text(json.dumps(old))
    with pytest.raises(RunDirError) as err:
        load_run(run)
    assert str(err.value) == (f"'{run}' is a generalist run from before runs recorded their "
                              "seed layout: use it as a policy (--policy run:DIR)")


def test_seed_sharded_in_one_process_trains_the_local_run(fresh_run, tmp_path):
    """:class:`SeedSharded` over one process (one CPU device: a mesh of one) runs the same
    block programs behind its global-array interface: the same logs as the local run, and a
    state whose every leaf is a global array holding all seeds, all-gathered to the same
    NumPy values (neither a process axis added nor a row lost)."""
    from apaa_jax.training.placement import SeedSharded

    pl = SeedSharded()
    assert (pl.groups, pl.num_devices, pl.is_writer, pl.distributed) == (1, 1, True, True)
    out = run_training(CFG, PARAMS, tmp_path / "sharded", placement=pl, **QUIET)
    for name in ("metrics.csv", "eval.csv"):
        assert (tmp_path / "sharded" / name).read_bytes() == (fresh_run[0] / name).read_bytes()
    local = make_train(CFG, PARAMS)
    shapes = jax.eval_shape(jax.vmap(local.init), seed_keys(CFG, range(CFG.num_seeds)))
    host = pl.to_host(out.state)
    assert jax.tree.structure(host) == jax.tree.structure(shapes)
    for got, want in zip(jax.tree.leaves(host), jax.tree.leaves(shapes)):
        assert isinstance(got, np.ndarray) and got.shape == want.shape and got.dtype == want.dtype
    assert pl.any_process(True) and not pl.any_process(False)
    pl.sync("apaa_jax:test")  # a barrier of one process returns


class _TwoGroups(LocalPlacement):
    """A local placement whose seed layout pads for two processes (``groups = 2``)."""

    groups = 2


def test_a_run_padded_for_two_processes_loads_back_with_its_own_layout(fresh_run, tmp_path):
    """A run whose layout pads its 3 seeds to 4 (blocks of 1, two groups) records that
    layout; ``load_run`` restores the 4 computed lanes by the recorded layout (the config's own
    has 3) and returns the asked-for 3, the run's final state; the padding changes nothing
    of the seeds asked for (the same logs as the local run)."""
    from apaa_jax.training.runs import load_run

    out = run_training(CFG, PARAMS, tmp_path / "padded", placement=_TwoGroups(), **QUIET)
    stored = json.loads((tmp_path / "padded" / "config.json").read_text())
    assert (stored["layout"]["processes"], stored["layout"]["computed_seeds"]) == (2, [0, 4])
    for name in ("metrics.csv", "eval.csv"):
        assert (tmp_path / "padded" / name).read_bytes() == (fresh_run[0] / name).read_bytes()
    back = load_run(tmp_path / "padded")
    assert jax.tree.structure(back.state) == jax.tree.structure(out.state)
    for a, b in zip(jax.tree.leaves(back.state), jax.tree.leaves(out.state)):
        assert np.shape(a)[0] == CFG.num_seeds
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
