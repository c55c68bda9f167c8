"""The generalist trainer, its run directories as policies, the shipped weights and
``evaluate`` (tiny sizes; compiled programs shared through the module's XLA cache)."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from apaa_jax.cli.run import main
from apaa_jax.env import paper_params
from apaa_jax.env.entities import entity_observation
from apaa_jax.named_policies import POLICIES, PRETRAINED_DIR, policy_from_spec
from apaa_jax.play.evaluation import (
    evaluate_batch,
    evaluate_policy,
    evaluation_scenarios,
    max_task_reward,
    summarize_evaluation,
)
from apaa_jax.play.rollout import rollout
from apaa_jax.training import metrics_log
from apaa_jax.training.config import TrainConfig
from apaa_jax.training.generalist import make_generalist_train, size_template
from apaa_jax.training.generalist_loop import (
    GeneralistProgram,
    _fractions,
    load_generalist,
    run_generalist,
)
from apaa_jax.training.make_train import seed_keys
from tests.trees import CROSS_PROGRAM_ATOL, CROSS_PROGRAM_RTOL

pytestmark = pytest.mark.xdist_group("generalist")  # one worker builds the module's shared fixtures

TINY = dict(algo="ppo", network="attention", interface="macro", sizes="2x3", num_envs=8,
            rollout_steps=16, attention_dim=16, attention_heads=2, ppo_minibatches=2,
            ppo_epochs=2, lr=1e-3, eval_scenarios=16, iters_per_call=2)


@pytest.mark.parametrize("name, allowed", [
    ("interface", "'motion' unless network=attention"),
    ("algo", "one of ['ppo', 'ddqn', 'apaa'] with network=attention"),
])
def test_config_errors_name_the_field(name, allowed):
    bad = {"interface": dict(interface="macro"),
           "algo": dict(network="attention", algo="per")}[name]
    with pytest.raises(ValueError, match=re.escape(f"config field '{name}' must be {allowed}")):
        TrainConfig(**bad)
    with pytest.raises(ValueError, match="config field 'sizes'"):
        TrainConfig(network="attention", algo="ppo", sizes="3by5")
    with pytest.raises(ValueError, match="config field 'sizes'"):
        TrainConfig(network="attention", algo="ppo", sizes="0x5")
    with pytest.raises(ValueError, match="config field 'imitation_iterations'"):
        TrainConfig(network="attention", algo="ppo", imitation_iterations=3)
    with pytest.raises(ValueError, match="ppo_minibatches"):
        make_generalist_train(TrainConfig(**{**TINY, "ppo_minibatches": 3}))


def test_evaluate_intervals_hand_computed_and_clipped():
    # summarize_evaluation gives evaluate's intervals with the project's one interval rule
    # (analysis.intervals.summarize). Salvage 0, 1, 1, 1, 1: mean 0.8, sd sqrt(0.2) = 0.44721,
    # t(0.975, 4) = 2.77645, half width 2.77645 * 0.44721 / sqrt(5) = 0.55529, so
    # [0.24471, 1.35529] clipped to the possible [0, 1]. Time 10, 20, 30, 40, 50 in a
    # horizon of 40 s (20 steps of 2 s): mean 30, sd 15.811, half 19.632 -> [10.368, 40].
    per = {"salvage_rate": np.array([0.0, 1, 1, 1, 1]), "task_fraction": np.full(5, 0.5),
           "energy_used": np.arange(5.0), "collisions": np.zeros(5),
           "time": np.array([10.0, 20, 30, 40, 50])}
    batch = SimpleNamespace(max_steps=np.array([20]), dt=np.array([2.0]))
    means, cis = summarize_evaluation(per, batch)
    assert means["n"] == 5 and means["salvage_rate"] == pytest.approx(0.8)
    np.testing.assert_allclose(cis["salvage_rate"], [0.8 - 0.555290, 1.0], rtol=1e-5)
    np.testing.assert_allclose(cis["time"], [30.0 - 19.6324, 40.0], rtol=1e-5)
    assert cis["task_fraction"] == [0.5, 0.5]  # no spread: a point
    # Below 5 scenarios the interval is the range seen (a t interval would be wider than
    # anything possible).
    few = {k: v[:3] for k, v in per.items()}
    _, cis3 = summarize_evaluation(few, batch)
    assert cis3["salvage_rate"] == [0.0, 1.0] and cis3["time"] == [10.0, 30.0]


@pytest.fixture(scope="module")
def tiny_runs(compile_cache, tmp_path_factory):
    """One macro run (imitation then PPO) written to disk, and the same run interrupted after
    its first chunk and resumed."""
    root = tmp_path_factory.mktemp("generalist")
    config = TrainConfig(**TINY, imitation_iterations=4, learn_iterations=2)
    said = {"full": [], "part": [], "resumed": []}  # what each run's log printed
    full = run_generalist(config, paper_params(), root / "full", progress=False,
                          log=said["full"].append).summary
    # With the progress bar on, as the CLI runs it.
    part = run_generalist(config, paper_params(), root / "part", progress=True, max_wall_s=0.0,
                          log=said["part"].append).summary
    resumed = run_generalist(config, paper_params(), root / "part", resume=True, progress=False,
                             log=said["resumed"].append).summary
    (root / "said.json").write_text(json.dumps(said))
    # Two seeds, and seed 1 alone: block programs of width 1, the ones compiled above.
    run_generalist(dataclasses.replace(config, num_seeds=2), paper_params(), root / "two",
                   progress=False, log=lambda *a: None)
    run_generalist(dataclasses.replace(config, seed_offset=1), paper_params(), root / "seed1",
                   progress=False, log=lambda *a: None)
    return config, root, full, part, resumed


def test_seed_one_alone_is_seed_one_of_two(tiny_runs):
    """``--seeds 2`` trains in seed blocks: seed 1's curve rows and final weights are the same
    alone (``seed_offset = 1``) as inside the two-seed run, and seed 0 is the one-seed run."""
    from apaa_jax.training.runs import load_run

    _, root, *_ = tiny_runs
    two = metrics_log.read_csv(root / "two" / "curve.csv")
    for other, lane in (("seed1", 1), ("full", 0)):
        one = metrics_log.read_csv(root / other / "curve.csv")
        sel = two["seed"] == lane
        for column in one:
            if column != "seed":
                np.testing.assert_array_equal(two[column][sel], one[column], err_msg=column)
    _, _, p1 = load_generalist(root / "two", seed=1)
    for bad in (2, -1):  # seeds 0..1 only
        with pytest.raises(ValueError, match=f"seed must be in 0..1 for .*, got {bad}"):
            load_generalist(root / "two", seed=bad)
    _, _, alone = load_generalist(root / "seed1")
    for a, b in zip(jax.tree.leaves(p1), jax.tree.leaves(alone)):
        np.testing.assert_array_equal(a, b)
    # The run directory reads back as the result the loop returned, every seed's state.
    result = load_run(root / "two")
    assert result.trainer == "generalist" and result.num_seeds == 2
    assert np.asarray(result.state.iteration).tolist() == [6, 6]
    record = json.loads((root / "two" / "config.json").read_text())
    assert record["layout"]["computed_seeds"] == [0, 2]
    summary = json.loads((root / "two" / "summary.json").read_text())
    assert summary["seeds"] == 2 and len(summary["final_per_seed"]["heldout_2x3_task_fraction"]) == 2


def test_reproduce_accepts_a_generalist_run(tiny_runs, tmp_path):
    from apaa_jax.workflows.reproduce import exit_status, load_record, reproduce

    _, root, *_ = tiny_runs
    record = load_record(root / "two")
    rows = reproduce(record, seeds=[1], out_dir=tmp_path, progress=False, log=lambda *a: None)
    assert [r["verdict"] for r in rows] == ["bit-identical"] and exit_status(rows) == 0
    assert rows[0]["recorded"]["metrics_sha256"] == rows[0]["now"]["metrics_sha256"]


def test_generalist_chunks_and_resume_positions_by_hand(tiny_runs):
    """Phases imitation 4 and PPO 2 in chunks of 2; a phase that is no multiple of K ends in
    a shorter chunk, and a resume at iteration ``n`` goes on from there, phase by phase."""
    config, root, *_ = tiny_runs
    program = GeneralistProgram(config, paper_params())
    assert program.schedule(0) == [("imitation", 2), ("imitation", 2), ("ppo", 2)]
    assert program.schedule(2) == [("imitation", 2), ("ppo", 2)]
    assert program.schedule(4) == [("ppo", 2)] and program.schedule(6) == []
    odd = GeneralistProgram(dataclasses.replace(config, imitation_iterations=3,
                                                learn_iterations=3), paper_params())
    assert odd.schedule(0) == [("imitation", 2), ("imitation", 1), ("ppo", 2), ("ppo", 1)]
    assert odd.schedule(3) == [("ppo", 2), ("ppo", 1)]
    assert odd.schedule(4) == [("ppo", 2)]  # inside the PPO phase, off its chunk grid
    # The interrupted run resumed at iteration 2, inside the imitation phase, said so.
    said = json.loads((root / "said.json").read_text())
    assert any("at iteration 2 of 6" in line for line in said["resumed"])
    curve = metrics_log.read_csv(root / "part" / "curve.csv")
    assert curve["iteration"].tolist() == [2, 4, 6] and curve["phase"].tolist() == [0, 0, 1]


def test_compiling_is_announced_and_timed(tiny_runs):
    config, root, full, *_ = tiny_runs
    said = json.loads((root / "said.json").read_text())
    # The first run compiles the imitation chunk (before the bar) and then the PPO chunk;
    # the same config again in the process reuses both programs and says nothing of it.
    lines = said["full"]
    assert [re.sub(r"in \d+\.\d s", "in X s", x) for x in lines] == [
        "compiling the generalist's imitation program (2-iteration chunks, 1 seed) ...",
        "compiled the generalist's imitation program in X s",
        "compiling the generalist's ppo program (2-iteration chunks, 1 seed) ...",
        "compiled the generalist's ppo program in X s"]
    took = [float(re.search(r"in (\d+\.\d) s", x).group(1)) for x in lines[1::2]]
    assert sum(took) == pytest.approx(full["compile_s"], abs=0.1)
    assert not any(x.startswith("compil") for x in said["part"] + said["resumed"])


def test_a_finished_run_s_summary_counts_its_environment_steps(tiny_runs):
    """``env_steps``: rollout steps x environments x sizes, every iteration of every phase
    (6 iterations of 16 steps of 8 environments of one size), the same after a resume."""
    config, _, full, _, resumed = tiny_runs
    want = 6 * 16 * 8 * 1
    assert (config.generalist.iterations, config.generalist.rollout_steps,
            config.num_envs) == (6, 16, 8)
    assert full["env_steps"] == resumed["env_steps"] == want


def test_load_generalist_names_a_malformed_config_and_gives_float32_weights(tiny_runs,
                                                                            tmp_path):
    from apaa_jax.training.generalist_loop import PARAMS_FILE
    from apaa_jax.training.rundir import RunDirError

    _, root, *_ = tiny_runs
    for seed in (0, 1):
        _, _, params = load_generalist(root / "two", seed=seed)
        assert {np.asarray(x).dtype for x in jax.tree.leaves(params)} == {np.dtype("float32")}
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "config.json").write_text("{}")
    (bad / PARAMS_FILE).write_bytes((root / "full" / PARAMS_FILE).read_bytes())
    with pytest.raises(RunDirError) as err:
        load_generalist(bad)
    assert str(err.value) == f"'{bad / 'config.json'}' is not a generalist run config ('config')"


def test_load_generalist_refuses_weights_of_another_shape_for_every_seed(tiny_runs, tmp_path):
    """Weights files whose arrays are twice as wide as the config's network (both the first
    seed's file and the stacked seeds') are refused, naming the shapes, for seed 0 and 1."""
    import shutil

    from flax import serialization

    from apaa_jax.training.checkpoint import CheckpointError
    from apaa_jax.training.generalist_loop import PARAMS_FILE, SEED_PARAMS_FILE

    _, root, *_ = tiny_runs
    run = tmp_path / "two"
    shutil.copytree(root / "two", run)
    for name in (PARAMS_FILE, SEED_PARAMS_FILE):
        tree = serialization.msgpack_restore((run / name).read_bytes())
        wider = jax.tree.map(lambda x: np.concatenate([x, x], axis=-1), tree)
        (run / name).write_bytes(serialization.msgpack_serialize(wider))
    for seed in (0, 1):
        with pytest.raises(CheckpointError, match=r"holds an array of shape \(.*\) where the "
                                                   r"network of its config.json has \("):
            load_generalist(run, seed=seed)


def test_run_directory_and_resume_is_exact(tiny_runs):
    config, root, full, part, resumed = tiny_runs
    assert part["stopped"] == "time limit" and not part["finished"]
    assert part["iterations"] == config.iters_per_call
    assert full["finished"] and resumed["finished"]
    assert full["iterations"] == resumed["iterations"] == 6
    _, _, a = load_generalist(root / "full")
    _, _, b = load_generalist(root / "part")
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    # The curve holds no wall time (timing.json does): byte-identical.
    curve_b = (root / "part" / "curve.csv").read_text()
    assert (root / "full" / "curve.csv").read_text() == curve_b
    assert len(curve_b.splitlines()) == 1 + 6 // config.iters_per_call


def test_resume_refuses_another_config(tiny_runs):
    config, root, *_ = tiny_runs
    from apaa_jax.training.checkpoint import CheckpointError

    other = TrainConfig(**{**TINY, "lr": 5e-4}, imitation_iterations=4, learn_iterations=2)
    with pytest.raises(CheckpointError, match="config field 'lr'"):
        run_generalist(other, paper_params(), root / "full", resume=True, progress=False)
    # The scenario's constants are checked on resume too, as for every trainer.
    with pytest.raises(CheckpointError, match="the scenario differs"):
        run_generalist(config, paper_params(dt=2.0), root / "full", resume=True, progress=False)
    record = json.loads((root / "full" / "config.json").read_text())
    assert record["trainer"] == "generalist" and "jaxlib" in record["provenance"]
    before = (root / "full" / "curve.csv").read_text()
    from apaa_jax.training.rundir import RunDirError

    with pytest.raises(RunDirError, match="already holds results"):
        run_generalist(config, paper_params(), root / "full", progress=False)
    assert (root / "full" / "curve.csv").read_text() == before


def test_corrupt_weights_are_a_clear_error(tiny_runs, tmp_path):
    import shutil

    from apaa_jax.training.checkpoint import CheckpointError

    _, root, *_ = tiny_runs
    shutil.copytree(root / "full", tmp_path / "run", ignore=shutil.ignore_patterns("checkpoints"))
    (tmp_path / "run" / "params.msgpack").write_bytes(b"\x00garbage")
    with pytest.raises(CheckpointError, match="corrupt"):
        load_generalist(tmp_path / "run")


def test_tiny_macro_run_improves_on_its_initial_policy(tiny_runs):
    """The tiny macro run (4 imitation + 2 PPO iterations) beats its initial network on
    held-out task reward."""
    config, root, *_ = tiny_runs
    # The run's own programs, kept per configuration in the process: its initial state and
    # its held-out evaluation are already compiled.
    progs = GeneralistProgram(config, paper_params()).programs()
    initial = progs["init"](seed_keys(config)).params  # a leading seed axis of 1
    _, _, trained = load_generalist(root / "full")

    def heldout(seed_params):
        ev = jax.tree.map(lambda x: x[0], jax.device_get(progs["eval"](seed_params)))
        return np.mean([_fractions(ev[k], b)["task_fraction"] for k, b in progs["batches"].items()])

    before = heldout(initial)
    after = heldout(jax.tree.map(lambda x: np.asarray(x)[None], trained))
    # Six tiny iterations: the gain depends on the seed (0.08 for seed 0 here, where the
    # trainer before seed blocks drew another key and gained more); 0.05 is far outside
    # what evaluation noise on the same 16 scenarios could give (none: same scenarios).
    assert after > before + 0.05, (before, after)
    # The run's last curve row is the same evaluation of its final weights.
    curve = metrics_log.read_csv(root / "full" / "curve.csv")
    held = [v[-1] for c, v in curve.items()
            if c.startswith("heldout_") and c.endswith("_task_fraction")]
    assert after == pytest.approx(np.mean(held), abs=1e-6)


def test_tiny_motion_ppo_improves_its_training_reward(compile_cache):
    """PPO on the attention network with motion actions raises its training reward."""
    config = TrainConfig(**{**TINY, "interface": "motion"})
    train = make_generalist_train(config)
    gs = jax.jit(train.init)(jax.random.PRNGKey(0))
    _, logs = jax.jit(lambda s: train.chunk(s, 12))(gs)
    reward = np.asarray(logs["reward"])
    assert reward[-3:].mean() > reward[:3].mean(), reward
    # Every field the learner names is logged, beside the shared ones.
    assert set(train.log_fields) | {"episodes", "salvage_rate", "task_fraction", "reward"} \
        == set(logs)


def test_policy_from_run_plays_the_seed_s_macro_network_from_a_directory_and_a_result(tiny_runs):
    """``policy_from_run`` of a generalist (macro) run, from its directory and from the
    result ``load_run`` reads, plays exactly the network's own greedy macro policy with seed
    1's weights of two."""
    from apaa_jax.training.generalist import network_policy
    from apaa_jax.training.runs import load_run, policy_from_run

    config, root, *_ = tiny_runs
    _, net, p1 = load_generalist(root / "two", seed=1)
    batch = evaluation_scenarios(size_template(2, 3), 1, 0)
    params = jax.tree.map(lambda x: x[0], batch)
    key = jax.random.PRNGKey(4)

    def play(pol):
        return np.asarray(jax.jit(lambda k: rollout(k, params, pol))(key)[2].actions)

    ref = play(network_policy(net, p1, config.interface))
    assert config.interface == "macro"
    for run in (root / "two", load_run(root / "two")):
        np.testing.assert_array_equal(play(policy_from_run(run, seed=1)), ref)


def test_run_policy_plays_any_size_and_cli(tiny_runs, tmp_path):
    """A 2x3-trained run plays its size from the package and a 4x6 scenario from the CLI."""
    _, root, *_ = tiny_runs
    policy = policy_from_spec(f"run:{root / 'full'}")
    batch = evaluation_scenarios(size_template(2, 3), 3, 0)
    m = jax.jit(lambda b: evaluate_batch(policy, b))(batch)
    assert np.asarray(m.salvaged).shape == (3,)
    out = tmp_path / "roll"
    assert main(["rollout", "--scenario", "random", "--auvs", "4", "--targets", "6",
                 "--policy", f"run:{root / 'full'}", "--out", str(out)]) == 0
    assert (out / "trajectory.json").exists()


def test_evaluate_writes_every_field_and_matches_generalize(tmp_path):
    from apaa_jax.reports.generalize import per_episode as _per_episode
    from apaa_jax.reports.generalize import summarise as _summarise

    out = tmp_path / "e.json"
    rc = main(["evaluate", "--policy", "coalition", "--policy", "random", "--scenarios", "6",
               "--scenario-seed", "5", "--auvs", "2", "--targets", "3", "--out", str(out)])
    assert rc == 0
    data = json.loads(out.read_text())
    batch = evaluation_scenarios(size_template(2, 3), 6, 5)
    for name in ("coalition", "random"):
        row = data["policies"][name]
        assert set(row) == {"salvage_rate", "task_fraction", "energy", "collisions", "time", "n"}
        assert row["n"] == 6
        metrics = jax.jit(lambda b, pol=POLICIES[name]: evaluate_batch(pol, b))(batch)
        ref = _summarise([_per_episode(metrics, batch)])
        for field, key in (("salvage_rate", "salvage_rate"), ("task_fraction", "task_fraction"),
                           ("energy", "energy_used"), ("collisions", "collisions"),
                           ("time", "time")):
            # The CLI's program (evaluate_jit) and this one: equal to the cross-program
            # tolerance.
            assert row[field] == pytest.approx(ref[key]["mean"], rel=CROSS_PROGRAM_RTOL,
                                               abs=CROSS_PROGRAM_ATOL), (name, field)
            lo, hi = data["ci95"][name][field]
            assert lo <= row[field] <= hi
        assert 0.0 <= data["ci95"][name]["salvage_rate"][0]
        assert data["ci95"][name]["salvage_rate"][1] <= 1.0
    # Chunked evaluation gives the same per-scenario numbers as one call. Programs of width 4
    # and 2 against one of 6, but the salvage rate is integer salvages over N_m: exact.
    per = evaluate_policy(POLICIES["coalition"], batch, chunk=4)
    means, _ = summarize_evaluation(per, batch)
    assert means["salvage_rate"] == data["policies"]["coalition"]["salvage_rate"]
    # Existing output is kept; bad policies are clear errors.
    assert main(["evaluate", "--policy", "greedy", "--scenarios", "2", "--out", str(out)]) == 2
    assert json.loads(out.read_text()) == data
    assert main(["evaluate", "--policy", "nonsense", "--scenarios", "2",
                 "--out", str(tmp_path / "x.json")]) == 2
    assert main(["evaluate", "--policy", f"run:{tmp_path / 'missing'}", "--scenarios", "2",
                 "--out", str(tmp_path / "y.json")]) == 2
    assert not (tmp_path / "x.json").exists() and not (tmp_path / "y.json").exists()


@pytest.mark.parametrize("name, record", [
    ("learned", "methods_paper.json"),  # the weights shipped now
    ("learned-v1", "evaluate_paper.json"),  # the first weights, still loadable
])
def test_pretrained_policy_loads_plays_and_reproduces_its_committed_numbers(name, record):
    from apaa_jax.named_policies import PRETRAINED_DIRS

    folder = PRETRAINED_DIRS[name]
    assert (folder / "params.msgpack").exists() and (folder / "config.json").exists()
    assert PRETRAINED_DIR == PRETRAINED_DIRS["learned"]
    params = paper_params()
    final = jax.jit(lambda p: rollout(jax.random.PRNGKey(0), p, POLICIES[name])[1])(params)
    assert int(final.metrics.salvaged) == 5
    # The paper scenario's numbers in the committed evaluate record of these weights.
    committed = json.loads((Path(__file__).parents[1] / "docs" / "generalization" / record)
                           .read_text())["policies"][name.replace("-v1", "")
                                                      if record == "evaluate_paper.json" else name]
    assert float(final.metrics.task_reward) / float(max_task_reward(params)) == pytest.approx(
        committed["task_fraction"], rel=1e-5)
    assert float(final.metrics.energy_used) == pytest.approx(committed["energy"], rel=1e-4)
    batch = evaluation_scenarios(size_template(8, 12), 2, 0)
    m = jax.jit(lambda b: evaluate_batch(POLICIES[name], b))(batch)
    assert np.asarray(m.salvaged).min() >= 10


@pytest.mark.parametrize("command", [None, "train", "evaluate", "rollout", "generalize", "compare"])
def test_help_texts_render(command, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"] if command is None else [command, "--help"])
    assert exit_info.value.code == 0
    assert "usage:" in capsys.readouterr().out


def test_generalist_sweep_equals_one_process(tiny_runs, tmp_path):
    """``sweep --preset generalist`` over two worker processes merges into the run directory
    one run of both seeds writes: the same curve rows (bit for bit), weights of every seed, a
    checkpoint that reads back as the run, and the held-out intervals. The command line sets
    every field where the preset and the fixture's config differ, so its reference is the
    fixture's two-seed run (and the workers' programs are the fixture's)."""
    from apaa_jax.training.config import flatten
    from apaa_jax.training.presets import preset_overrides
    from apaa_jax.training.runs import load_run

    config, root, *_ = tiny_runs
    preset = TrainConfig().with_overrides(preset_overrides("generalist"))
    want, have = flatten(config.to_dict()), flatten(preset.to_dict())
    sets = sum((["--set", f"{k}={v}"] for k, v in want.items() if have[k] != v), [])
    assert len(sets) > 10  # the preset's sizes, budgets and rates are all replaced
    out = tmp_path / "sweep"
    assert main(["sweep", "--preset", "generalist", *sets, "--seeds", "2", "--workers", "2",
                 "--out", str(out), "--no-progress"]) == 0
    assert load_generalist(out)[0] == dataclasses.replace(config, num_seeds=2)

    def curve(path):
        data = metrics_log.read_csv(path)
        order = np.lexsort((data["iteration"], data["seed"]))
        return {c: v[order] for c, v in data.items()}

    a, b = curve(out / "curve.csv"), curve(root / "two" / "curve.csv")
    assert set(a) == set(b)
    for c in a:
        np.testing.assert_array_equal(a[c], b[c], err_msg=c)
    for seed in (0, 1):
        _, _, x = load_generalist(out, seed=seed)
        _, _, y = load_generalist(root / "two", seed=seed)
        for u, v in zip(jax.tree.leaves(x), jax.tree.leaves(y)):
            np.testing.assert_array_equal(u, v)
    merged = load_run(out)
    total = config.generalist.imitation_iterations + config.generalist.learn_iterations
    assert np.asarray(merged.state.iteration).tolist() == [total, total]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seeds"] == 2 and summary["heldout"]["2x3"]["task_fraction"]["n"] == 2
    assert (out / "learning_curve.png").stat().st_size > 0


def test_expert_iteration_distils_the_network_improved_by_its_own_rollouts(tmp_path):
    """The ``expert`` phase: its teacher (the network's choice improved by rollouts of the
    network) is worth at least the network's own choice at every state tried, and a run of
    it logs phase 2 rows with the distillation loss."""
    from apaa_jax.env.environment import reset
    from apaa_jax.planning.improve import trial_value

    config = TrainConfig(**{**TINY, "num_envs": 2, "rollout_steps": 4, "iters_per_call": 1,
                            "eval_scenarios": 4}, expert_iterations=1, learn_iterations=0,
                         search_budget=2)
    train = make_generalist_train(config)
    net = train.network.init(jax.random.PRNGKey(1), _example_obs(train))
    teacher = train.teacher("expert", net)
    base = train.policy(net)
    batch = evaluation_scenarios(train.templates[0], 4, 9)

    def values(p):
        _, s = reset(None, p)
        own = jnp.argmax(train.network.apply(net, entity_observation(s, p))[0], -1)
        # One vmapped trial for both choices: the network's rollout is traced once.
        return jax.vmap(lambda m: trial_value(s, p, m, base))(
            jnp.stack([own.astype(jnp.int32), teacher(s, p)]))

    own, taught = np.asarray(jax.jit(jax.vmap(values))(batch)).T
    assert (np.asarray(taught) >= np.asarray(own)).all(), (own, taught)
    result = run_generalist(config, paper_params(), tmp_path / "expert", progress=False,
                            log=lambda *a: None)
    assert result.metrics["phase"].tolist() == [2]
    assert np.isfinite(result.metrics["imitation_loss"]).all()


def _example_obs(train):
    from apaa_jax.env.environment import reset

    _, s0 = reset(None, train.templates[0])
    return entity_observation(s0, train.templates[0])


@pytest.mark.parametrize("mix", [0.0, 0.25, 1.0])
def test_imitation_mix_decides_whose_action_each_auv_executes(mix):
    """In a distillation phase each AUV executes the teacher's choice with probability
    ``imitation_mix``, else its own sample. The own samples are rebuilt from the rollout's
    logits and its key chain (the step key ``k``, split into ``k_act, k_mix, k_new``): at
    0 every executed action is the learner's own, at 1 the teacher's, and at 0.25 about a
    quarter of the AUV-steps where the two differ take the teacher's (a mix read as
    ``1 - mix`` gives 0.75, invisible at the default 0.5)."""
    config = TrainConfig(**TINY, imitation_iterations=1, learn_iterations=0, imitation_mix=mix)
    train = make_generalist_train(config)
    gs = jax.jit(train.init)(jax.random.PRNGKey(3))
    key = jax.random.PRNGKey(4)
    roll = jax.jit(lambda g, k: train._rollout(g.learner.shared, g.params, g.envs[0],  # noqa: SLF001
                                               g.learner.sizes[0], train.templates[0], k,
                                               "imitation"))
    rec = roll(gs, key)[2]
    keys = jax.random.split(key, config.generalist.rollout_steps)
    own = jax.vmap(lambda k, lg: jax.random.categorical(jax.random.split(k, 3)[0], lg))(
        keys, rec.aux["logits"])
    action, teacher, own = (np.asarray(x) for x in (rec.action, rec.teacher, own))
    differ = own != teacher
    assert differ.sum() > 100  # enough AUV-steps where the choice matters
    took_teacher = action[differ] == teacher[differ]
    assert np.all((action == own) | (action == teacher))
    if mix == 0.0:
        np.testing.assert_array_equal(action, own)
    elif mix == 1.0:
        np.testing.assert_array_equal(action, teacher)
    else:
        n = differ.sum()
        assert abs(took_teacher.mean() - mix) < 4 * np.sqrt(mix * (1 - mix) / n)
