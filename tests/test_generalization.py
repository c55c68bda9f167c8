"""Training on a new random scenario every episode, the held-out key chain, ``generalize``
and ``plan`` end to end at tiny size."""

from __future__ import annotations

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from apaa_jax.cli.generalize_cmd import parse_size
from apaa_jax.cli.run import main
from apaa_jax.env import random_params, random_params_like
from apaa_jax.play.evaluation import heldout_keys, max_task_reward, scenario_batch
from apaa_jax.training.config import TrainConfig
from apaa_jax.training.make_train import make_train, seed_keys
from tests.trees import CROSS_PROGRAM_ATOL, assert_trees_close

SMALL = dict(buffer_size=500, batch_size=16, eval_every=8, hidden=16)


def _template(max_steps=10):
    return dataclasses.replace(random_params(jax.random.PRNGKey(7)), max_steps=max_steps)


@pytest.mark.parametrize("algo", ["ddqn", "per", "ppo", "apaa"])
def test_every_learner_plays_a_new_scenario_each_episode(algo):
    """One collect of E = 4 with each learner's acting rule: four distinct scenario keys, and
    each env's final state is its own scenario's: a target still open after 10 steps has
    w0 (1 - 10 alpha) of the w0 that its key draws (Eq. 7), which another scenario's weights
    would not match. (Whole training chunks on random scenarios run in the size test and in
    the held-out test.)"""
    template = _template()
    config = TrainConfig(algo=algo, num_envs=4, num_seeds=1, random_scenarios=True, **SMALL)
    train = make_train(config, template)
    rs0 = jax.jit(train.init)(seed_keys(config)[0])
    batch = jax.jit(train.collect)(rs0.agent, rs0.key, rs0.episodes)
    keys = np.asarray(batch.scenario_key)
    assert len({tuple(k) for k in keys.tolist()}) == 4
    assert np.isfinite(np.asarray(batch.final_state.metrics.tcr)).all()
    w0 = np.stack([np.asarray(random_params_like(template, k).scenario.target_weight)
                   for k in keys])
    final = batch.final_state
    open_ = ~np.asarray(final.completed) & (np.asarray(final.t)[:, None] == 10)
    assert open_.any()
    np.testing.assert_allclose(np.asarray(final.target_weight)[open_], (0.9 * w0)[open_], rtol=1e-5)
    assert len({tuple(np.round(w, 4)) for w in w0}) == 4  # four different scenarios


def test_fixed_scenario_training_is_unchanged_by_the_option():
    """``random_scenarios=False`` (the default) plays the run scenario in every env."""
    template = _template()
    config = TrainConfig(num_envs=3, num_seeds=1, **SMALL)
    train = make_train(config, template)
    rs = jax.jit(train.init)(seed_keys(config)[0])
    batch = jax.jit(train.collect)(rs.agent, rs.key, rs.episodes)
    assert batch.scenario_key is None
    # Targets do not depend on actions until completed: open ones match the template's.
    final = batch.final_state
    open_ = ~np.asarray(final.completed)
    expect = np.broadcast_to(0.9 * np.asarray(template.scenario.target_weight), open_.shape)
    np.testing.assert_allclose(np.asarray(final.target_weight)[open_], expect[open_], rtol=1e-5)


def test_heldout_keys_are_disjoint_from_training_keys():
    """Every scenario key a run draws (3 seeds x 5 iterations x E = 8) is outside the 1000
    held-out keys, and the held-out set is the same on every call."""
    template = _template()
    config = TrainConfig(num_envs=8, num_seeds=3, random_scenarios=True, **SMALL)
    train = make_train(config, template)
    # One seed's program run for each seed (a seed's draws do not depend on the vmap width),
    # which compiles in half the time of the three-wide one.
    init, chunk = jax.jit(train.init), jax.jit(lambda r: train.chunk(r, 5))
    drawn = [np.asarray(chunk(init(k))[1]["scenario_key"]) for k in seed_keys(config)]
    train_keys = {tuple(k) for k in np.concatenate(drawn).reshape(-1, 2).tolist()}
    assert len(train_keys) == 3 * 5 * 8
    held = np.asarray(heldout_keys(1000))
    held_set = {tuple(k) for k in held.tolist()}
    assert len(held_set) == 1000 and not (train_keys & held_set)
    np.testing.assert_array_equal(held, np.asarray(heldout_keys(1000)))
    # And the scenarios themselves differ: no held-out scenario repeats a training one.
    train_w = {tuple(np.round(np.asarray(random_params_like(template, jnp.asarray(k, jnp.uint32))
                                         .scenario.target_weight), 5)) for k in list(train_keys)[:40]}
    held_w = {tuple(np.round(w, 5)) for w in
              np.asarray(scenario_batch(template, held[:200]).scenario.target_weight)}
    assert not (train_w & held_w)


def test_max_task_reward_is_n_u_times_the_emergencies():
    b = scenario_batch(_template(), heldout_keys(4))
    np.testing.assert_allclose(np.asarray(max_task_reward(b)),
                               3 * np.asarray(b.scenario.target_emergency).sum(axis=1), rtol=1e-6)


def test_parse_size():
    assert parse_size("3x5") == (3, 5) and parse_size("8X12") == (8, 12)
    from apaa_jax.cli.common import UsageError
    for bad in ("3", "ax5", "0x5", "3x30"):
        with pytest.raises(UsageError):
            parse_size(bad)


TINY = ["--episodes", "8", "--envs", "4", "--seeds", "2", "--heldout", "12", "--no-progress",
        "--plan-width", "2", "--plan-scenarios", "1", "--set", "buffer_size=500",
        "--set", "batch_size=16", "--set", "eval_every=8", "--set", "hidden=16"]


def test_the_sd_over_one_seed_is_null_not_zero():
    """``summarise``'s ``seed_sd`` of one seed (an allocator, a one-seed learner) is
    undefined: ``None`` (JSON ``null``), as :func:`summarize` gives for one sample; two seeds
    give a number."""
    from apaa_jax.reports.generalize import summarise

    one = summarise([{"tcr": np.array([1.0, 3.0])}])["tcr"]
    assert one["seed_sd"] is None and '"seed_sd": null' in json.dumps(one)
    assert one["n"] == 2 and one["sd"] == pytest.approx(np.sqrt(2.0))  # over the 2 scenarios
    two = summarise([{"tcr": np.array([1.0, 3.0])}, {"tcr": np.array([3.0, 5.0])}])["tcr"]
    assert two["seed_sd"] == pytest.approx(1.0)


def test_generalize_writes_every_file_and_resumes(tmp_path, capsys, compile_cache):
    out = tmp_path / "g"
    assert main(["generalize", "--out", str(out), "--algos", "apaa", "--sizes", "3x5",
                 *TINY]) == 0
    for name in ("report.md", "generalization.png", "generalize.json", "compare.json",
                 "3x5/evaluation.json"):
        assert (out / name).stat().st_size > 0, name
    res = json.loads((out / "generalize.json").read_text())
    assert [b["size"] for b in res["sizes"]] == ["3x5"]
    first = res["sizes"][0]
    assert set(first["results"]) == {"heldout", "paper"}
    methods = {"apaa", "apaa-plain", "random", "random-macro", "heading", "greedy", "assign",
               "coalition"}
    assert set(first["results"]["heldout"]) == methods
    for m in methods:
        stat = first["results"]["heldout"][m]
        assert 0.0 <= stat["salvage_rate"]["mean"] <= 1.0
        assert 0.0 <= stat["task_fraction"]["mean"] <= 1.0 + 1e-6
        assert 0.0 <= stat["salvage_rate"]["lo"] <= stat["salvage_rate"]["hi"] <= 1.0
    assert first["plans"]["heldout"]["scenarios"] == 1 and first["plans"]["paper"]["scenarios"] == 1
    report = (out / "report.md").read_text()
    for needle in ("held-out 3x5", "the paper scenario", "share of plan TCR",
                   "| coalition |", "| apaa-plain |", "| random |", "| heading |"):
        assert needle in report, needle
    assert "by scenario size" not in report  # one size: no table across sizes
    # The report's regenerate command gives back every setting of this run.
    import shlex

    from apaa_jax.cli.run import build_parser

    command = report.split("```bash\n", 1)[1].split("\n", 1)[0]
    again = build_parser().parse_args(shlex.split(command)[2:])
    settings = json.loads((out / "compare.json").read_text())
    for key in ("episodes", "envs", "seeds", "seed", "heldout", "sizes", "plan_width",
                "plan_scenarios", "algos", "set"):
        assert getattr(again, key) == settings[key], key
    # Run again: the finished size is read back, nothing is trained or evaluated again.
    log = (out / "3x5" / "apaa" / "metrics.csv").read_bytes()
    capsys.readouterr()
    assert main(["generalize", "--out", str(out), "--algos", "apaa", "--sizes", "3x5",
                 *TINY]) == 0
    said = capsys.readouterr().out
    assert "[3x5] evaluated before" in said and "training" not in said
    assert (out / "3x5" / "apaa" / "metrics.csv").read_bytes() == log
    assert json.loads((out / "generalize.json").read_text()) == res
    # Several sizes (this size's results under a second name, without the paper scenario's
    # set or plans): one table per size and set, then salvage by size, one column each.
    from apaa_jax.reports.generalize import render_report

    other = {**first, "size": "2x3", "results": {"heldout": first["results"]["heldout"]},
             "plans": {}}
    text = render_report({**settings, "sizes": ["3x5", "2x3"]}, [first, other])
    assert "## 12 held-out 2x3 scenarios" in text and text.count("## the paper scenario") == 1
    table = text.split("## Salvage rate by scenario size (held-out)", 1)[1]
    assert "| method | 3x5 | 2x3 |" in table
    sr = first["results"]["heldout"]["coalition"]["salvage_rate"]
    row = next(line for line in table.splitlines() if line.startswith("| coalition |"))
    cells = [c.strip() for c in row.split("|")[2:4]]
    assert cells[0] == cells[1] and cells[0].startswith(f"{sr['mean']:.3f} ["), row


def _untimed(tree):
    """``tree`` without its wall-clock fields (``*_s``), which a rerun measures anew."""
    if isinstance(tree, dict):
        return {k: _untimed(v) for k, v in tree.items() if not k.endswith("_s")}
    if isinstance(tree, list):
        return [_untimed(v) for v in tree]
    return tree


def test_a_finished_size_is_read_back_only_under_its_own_settings(tmp_path):
    from apaa_jax.cli.generalize_cmd import EVALUATION, _finished

    settings = {"command": "generalize", "size": "3x5", "heldout": 12, "policy": None}
    assert _finished(tmp_path, settings) is None  # nothing there yet
    (tmp_path / EVALUATION).write_text("{not json")
    assert _finished(tmp_path, settings) is None  # damaged: evaluated again
    (tmp_path / EVALUATION).write_text(json.dumps({"settings": {**settings, "heldout": 13},
                                                   "result": {"size": "3x5"}}))
    assert _finished(tmp_path, settings) is None  # other settings
    (tmp_path / EVALUATION).write_text(json.dumps({"settings": settings,
                                                   "result": {"size": "3x5"}}))
    assert _finished(tmp_path, settings) == {"size": "3x5"}


def test_plan_writes_a_replayable_plan(tmp_path):
    out = tmp_path / "plan"
    assert main(["plan", "--scenario", "paper", "--width", "2", "--objective", "task",
                 "--out", str(out)]) == 0
    for name in ("actions.json", "trajectory.json", "plan.json", "scenario.json", "plan.png"):
        assert (out / name).stat().st_size > 0, name
    plan = json.loads((out / "plan.json").read_text())
    assert plan["metrics"]["task_reward"] > 0 and plan["width"] == 2
    # The reported metrics are those of replaying the written files. `plan` replays the whole
    # horizon, `replay` the written steps: two programs (scan lengths), so the floats agree to
    # the cross-program tolerance and the counts (salvaged, collisions) exactly.
    rep = tmp_path / "replay.json"
    assert main(["replay", "--scenario", str(out / "scenario.json"), "--actions",
                 str(out / "actions.json"), "--out", str(rep)]) == 0
    # (The files round to 6 decimals: one unit of the last one more than the tolerance.)
    assert_trees_close(json.loads(rep.read_text())["metrics"], plan["metrics"],
                       atol=CROSS_PROGRAM_ATOL + 1e-6)
    # And they match what the planner itself computed (to float rounding).
    assert plan["planner_value"] == pytest.approx(plan["metrics"]["task_reward"], abs=1e-3)


def test_plan_rejects_a_bad_width(tmp_path, capsys):
    assert main(["plan", "--width", "0", "--out", str(tmp_path / "p")]) == 2
    assert "--width" in capsys.readouterr().err
    assert not (tmp_path / "p").exists()


@pytest.mark.parametrize("n_u,n_m", [(2, 3), (8, 12)])
def test_the_same_code_runs_other_sizes(n_u, n_m):
    """Static shapes per run: APAA trains one iteration on random scenarios of N_u x N_m, and
    the episode metrics stay within their bounds."""
    from apaa_jax.env import RandomScenarioConfig

    template = dataclasses.replace(
        random_params(jax.random.PRNGKey(1), RandomScenarioConfig(num_auvs=n_u, num_targets=n_m)),
        max_steps=12)
    config = TrainConfig(algo="apaa", num_envs=2, random_scenarios=True, amend_after=0, **SMALL)
    train = make_train(config, template)
    rs, out = jax.jit(lambda r: train.chunk(r, 2))(jax.jit(train.init)(seed_keys(config)[0]))
    m = out["metrics"]
    assert np.asarray(m.salvaged).max() <= n_m and np.isfinite(np.asarray(m.tcr)).all()
    assert rs.agent.amend.tsm.seq.shape[-2:] == (n_u, n_m)
    assert rs.agent.amend.apam.shape[-3:] == (n_u, n_m, n_m)
