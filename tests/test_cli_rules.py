"""The CLI's small rules by hand (:mod:`apaa_jax.cli.common`, :mod:`apaa_jax.cli.options`):
fresh run-directory names, the output folder's checks, JSON inputs, policy specs, the random
scenario's size range at its edges, config files, conflicting options and the episodes'
multiple, each refusal by its whole message. Nothing here trains."""

from __future__ import annotations

import argparse
import json

import pytest

from apaa_jax.cli import common
from apaa_jax.cli.common import (
    UsageError,
    default_run_dir,
    policies_from_specs,
    prepare_out_dir,
    read_json,
    scenario_from_args,
)
from apaa_jax.cli.options import (
    check_conflicts,
    config_file_sets,
    explicit_options,
    train_config,
)
from apaa_jax.cli.run import build_parser


def _args(argv):
    parser = build_parser()
    args = parser.parse_args(argv)
    args._explicit = explicit_options(parser, argv)
    return args


def _refusal(fn, *a, **k) -> str:
    with pytest.raises(UsageError) as err:
        fn(*a, **k)
    return str(err.value)


def test_default_run_dirs_are_fresh_names_under_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(common.time, "strftime", lambda fmt: "20261225-000000")
    first = default_run_dir("train")
    assert first == common.Path("runs") / "train-20261225-000000"
    first.mkdir(parents=True)
    second = default_run_dir("train")
    assert second == common.Path("runs") / "train-20261225-000000-2"
    second.mkdir()
    assert default_run_dir("train") == common.Path("runs") / "train-20261225-000000-3"


def test_prepare_out_dir_creates_accepts_an_empty_one_and_refuses_the_rest(tmp_path):
    nested = tmp_path / "a" / "b"
    assert prepare_out_dir(nested, overwrite=False) == nested and nested.is_dir()
    assert prepare_out_dir(nested, overwrite=False) == nested  # empty: accepted again
    (nested / "old.txt").write_text("kept")
    assert _refusal(prepare_out_dir, nested, False) == (
        f"--out '{nested}' already holds results; pass --overwrite to replace them or "
        "choose another directory")
    assert prepare_out_dir(nested, overwrite=True) == nested
    assert (nested / "old.txt").read_text() == "kept"  # overwrite replaces later, not here
    afile = tmp_path / "f"
    afile.write_text("x")
    assert _refusal(prepare_out_dir, afile, True) == f"--out '{afile}' exists and is not a directory"


def test_read_json_names_the_file_and_what_it_was_for(tmp_path):
    missing = tmp_path / "none.json"
    assert _refusal(read_json, missing, "scenario") == f"scenario file '{missing}' does not exist"
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    assert _refusal(read_json, bad, "scenario").startswith(
        f"scenario file '{bad}' is not valid JSON: ")
    (tmp_path / "ok.json").write_text('{"a": 1}')
    assert read_json(tmp_path / "ok.json", "scenario") == {"a": 1}


def test_a_bad_policy_spec_is_the_policy_table_s_own_message_and_a_run_s_is_prefixed(tmp_path):
    from apaa_jax.named_policies import policy_from_spec

    with pytest.raises(ValueError) as own:
        policy_from_spec("no-such-policy")
    assert _refusal(policies_from_specs, ["no-such-policy"]) == str(own.value)
    run = tmp_path / "missing-run"
    assert _refusal(policies_from_specs, [f"run:{run}"]).startswith(f"--policy run:{run}: ")


@pytest.mark.parametrize("auvs, targets", [(1, 1), (16, 24), (2, 5)])
def test_a_random_scenario_takes_every_size_in_range(auvs, targets):
    args = argparse.Namespace(scenario="random", seed=0, auvs=auvs, targets=targets)
    params = scenario_from_args(args)
    assert (params.num_auvs, params.num_targets) == (auvs, targets)


@pytest.mark.parametrize("auvs, targets, message", [
    (0, 5, "--auvs must be in 1..16, got 0"),
    (17, 5, "--auvs must be in 1..16, got 17"),
    (3, 0, "--targets must be in 1..24, got 0"),
    (3, 25, "--targets must be in 1..24, got 25"),
])
def test_a_random_scenario_out_of_range_is_refused_in_full(auvs, targets, message):
    args = argparse.Namespace(scenario="random", seed=0, auvs=auvs, targets=targets)
    assert _refusal(scenario_from_args, args) == message


def test_the_size_flags_belong_to_a_random_scenario():
    paper = scenario_from_args(argparse.Namespace(scenario="paper", seed=0))  # no size flags
    assert (paper.num_auvs, paper.num_targets) == (3, 5)
    args = argparse.Namespace(scenario="paper", seed=0, auvs=4, targets=5)
    assert _refusal(scenario_from_args, args) == (
        "--auvs and --targets size a random scenario; use --scenario random")


def test_a_config_file_s_values_read_as_set_would_give_them(tmp_path):
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"hidden": 16, "double": True, "lr": 0.5}))
    assert config_file_sets(path) == [
        ("hidden", "16", f"--config {path} (hidden=16)"),
        ("double", "true", f"--config {path} (double=true)"),
        ("lr", "0.5", f"--config {path} (lr=0.5)")]
    assert config_file_sets(None) == []


def test_a_toml_config_without_tomllib_names_the_json_way(tmp_path, monkeypatch):
    import sys

    path = tmp_path / "c.toml"
    path.write_text("hidden = 16\n")
    monkeypatch.setitem(sys.modules, "tomllib", None)  # as on Python 3.10
    assert _refusal(config_file_sets, path) == (
        f"--config '{path}': TOML files need Python 3.11 or newer; give the table as JSON "
        "(a .json file)")


def test_a_preset_and_a_config_file_setting_one_field_are_refused_in_full(tmp_path):
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"algo": "ppo"}))
    args = _args(["train", "--preset", "generalist", "--config", str(path)])
    assert _refusal(check_conflicts, args) == (
        f"conflicting options: --config {path} (algo=ppo) and --preset generalist (which "
        "sets algo) both set 'algo'; drop one")


def test_a_command_without_set_has_no_conflicts():
    assert check_conflicts(argparse.Namespace()) == {}


def test_episodes_not_a_multiple_of_envs_name_the_set_that_gave_them():
    args = _args(["train", "--set", "episodes=10", "--envs", "4"])
    assert _refusal(train_config, args) == (
        "--set episodes=10 is not a multiple of --envs 4: every iteration plays 4 episodes "
        "side by side, so 10 episodes would train 12; ask for 8 or 12 episodes, or another "
        "--envs")


def test_the_launcher_is_this_checkout_s_shim_or_the_module(tmp_path, monkeypatch):
    import sys

    from apaa_jax.cli import options

    monkeypatch.chdir(options.SHIM.parent.parent)
    assert options.launcher() == [sys.executable, "experiments/run.py"]
    assert options.launcher(relative=False) == [sys.executable, str(options.SHIM)]
    monkeypatch.chdir(tmp_path)  # outside the checkout: the shim's full path
    assert options.launcher() == [sys.executable, str(options.SHIM)]
    monkeypatch.setattr(options, "_CHECKOUT", tmp_path)  # no pyproject.toml beside the shim
    assert options.launcher() == [sys.executable, "-m", "apaa_jax.cli.run"]


def _stored_run(out, config, trainer, meta=None):
    from apaa_jax.env import paper_params
    from apaa_jax.env.scenario_io import params_to_dict

    out.mkdir(parents=True, exist_ok=True)
    record = {"trainer": trainer, "config": config.to_dict(),
              "scenario": params_to_dict(paper_params())}
    if meta is not None:
        record["meta"] = meta
    (out / "config.json").write_text(json.dumps(record))
    return out


def test_resume_settings_refuse_no_run_in_full(tmp_path):
    from apaa_jax.cli.options import resume_settings

    assert _refusal(resume_settings, _args(["train", "--resume"]), scenario_from_args) == (
        "--resume needs --out DIR, the run to continue")
    empty = tmp_path / "empty"
    empty.mkdir()
    args = _args(["train", "--resume", "--out", str(empty)])
    assert _refusal(resume_settings, args, scenario_from_args) == (
        f"--resume: '{empty}' holds no config.json, so there is no run to resume")


def test_resume_settings_read_the_run_s_label_and_name_its_folder_in_a_conflict(tmp_path):
    from apaa_jax.cli.options import resume_settings
    from apaa_jax.training.config import TrainConfig
    from apaa_jax.training.resume import ResumeConflict

    config = TrainConfig(episodes=8, num_envs=2)
    run = _stored_run(tmp_path / "paper", config, "paper", meta={"scenario": "paper.json"})
    got, _, label = resume_settings(_args(["train", "--resume", "--out", str(run), "--set",
                                           "episodes=16"]), scenario_from_args)
    assert (got.paper.episodes, label) == (16, "paper.json")
    with pytest.raises(ResumeConflict) as err:
        resume_settings(_args(["train", "--resume", "--out", str(run), "--set", "lr=0.5"]),
                        scenario_from_args)
    assert str(err.value).startswith(
        f"--resume: 1 setting(s) differ from the run in '{run}': --set lr=0.5 differs from "
        "the run's lr=")
    bare = _stored_run(tmp_path / "bare", config, "paper")
    assert resume_settings(_args(["train", "--resume", "--out", str(bare)]),
                           scenario_from_args)[2] == "the run's scenario"


def test_a_generalist_run_resumes_with_its_own_changeable_fields_and_its_preset(tmp_path):
    from apaa_jax.cli.options import resume_settings
    from apaa_jax.training.config import TrainConfig
    from apaa_jax.training.presets import preset_overrides

    config = TrainConfig().with_overrides(preset_overrides("generalist"))
    run = _stored_run(tmp_path / "g", config, "generalist")
    got, _, _ = resume_settings(_args(["train", "--resume", "--out", str(run), "--preset",
                                       "generalist", "--set", "learn_iterations=3"]),
                                scenario_from_args)
    assert got.generalist.learn_iterations == 3  # the generalist's length may change
    assert got.flat() == {**config.flat(), "learn_iterations": 3}
