"""``reproduce``'s small rules on hand-made records (:mod:`apaa_jax.workflows.reproduce`): every
refusal of a record by its whole message, a generalist run's fingerprint, the seeds chosen,
the setup line logged before training, the verdicts' reasons and the printed table; and
``train_and_report`` (:mod:`apaa_jax.workflows.train`): its placement, its label and its
refusal to overwrite a run. Only two tests train (4 episodes each): ``train_and_report``'s
and the replay's."""

from __future__ import annotations

import json

import jax
import numpy as np
import pytest

from apaa_jax.training.placement import LocalPlacement
from apaa_jax.workflows.reproduce import (
    RecordError,
    _pick,
    format_table,
    judge,
    load_record,
    reproduce,
    setup_differences,
)

SEED = {"seed": 0, "metrics_sha256": "a", "eval_sha256": "b", "final": {"tcr": 1.0},
        "last_eval": {}}


def _write(path, data):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data))
    return path


def _run_dir(root, config, *, layout=True, summary=None, curve=None):
    """A run directory by hand: ``config.json`` (with a seed layout unless ``layout`` is
    false), ``summary.json`` (unless ``summary`` is None) and ``curve.csv`` rows."""
    stored = {"trainer": "generalist", "config": config, "scenario": {}}
    if layout:
        stored["layout"] = {"seed_block": 1, "first_seed": 0, "seeds": 1,
                            "computed_seeds": [0, 1], "processes": 1}
    _write(root / "config.json", stored)
    if summary is not None:
        _write(root / "summary.json", summary)
    if curve is not None:
        (root / "curve.csv").write_text("seed,episode,tcr\n" + "".join(
            f"0,{e},{v}\n" for e, v in curve))
    return root


def _message(path) -> str:
    with pytest.raises(RecordError) as err:
        load_record(path)
    return str(err.value)


def test_every_malformed_compare_record_is_refused_by_its_whole_message(tmp_path):
    p = _write(tmp_path / "a.json", {"table10": {}})
    assert _message(p) == (f"'{p}' has no 'runs' key: not a compare_results.json with its "
                           "runs recorded, nor a run's summary.json or config.json")
    p = _write(tmp_path / "b.json", {"runs": {}})
    assert _message(p) == f"'{p}': 'runs' holds no algorithm"
    p = _write(tmp_path / "c.json", {"runs": {"ddqn": {"config": {}, "scenario": {},
                                                       "seeds": [SEED, {"seed": 1}]}}})
    assert _message(p) == f"'{p}' has no 'metrics_sha256' key: in runs.ddqn.seeds[1]"
    p = _write(tmp_path / "d.json", {"runs": {"ddqn": {"config": {}, "seeds": []}}})
    assert _message(p) == f"'{p}' has no 'scenario' key: in runs.ddqn"


def test_every_malformed_run_directory_is_refused_by_its_whole_message(tmp_path):
    run = tmp_path / "noconfig"
    _write(run / "config.json", {"scenario": {}})
    assert _message(run) == f"'{run / 'config.json'}' has no 'config' key: not a training run's config"
    run = _run_dir(tmp_path / "old", {"network": "attention"}, layout=False, summary={})
    assert _message(run) == (f"'{run}' is a generalist run from before runs recorded their "
                             "seed layout; its trainer has changed since, so it cannot be "
                             "re-run")
    run = _run_dir(tmp_path / "unfinished", {"network": "attention"})  # a layout: not old
    assert _message(run) == (f"'{run}' holds no summary.json: the run is not finished "
                             "(resume it first)")
    run = _run_dir(tmp_path / "nocurve", {"network": "attention"}, summary={})
    assert _message(run) == f"'{run}' holds no curve.csv"
    # A paper run's summary names its episodes; a key asked for with no hint says only that.
    run = _run_dir(tmp_path / "paper", {"network": "mlp"}, layout=False, summary={})
    assert _message(run) == f"'{run / 'summary.json'}' has no 'episodes' key"


def test_a_generalist_run_s_fingerprint_is_its_last_chunk_from_seed_zero(tmp_path):
    # One curve row per chunk: the final level is the last row alone (a window of 1); with no
    # seed_offset in the record the run's first seed is global seed 0.
    run = _run_dir(tmp_path / "g", {"network": "attention", "algo": "ppo"}, summary={},
                   curve=[(1, 1.0), (2, 2.0), (3, 4.0)])
    record = load_record(run)
    assert record["source"] == str(run) and record["command"] is None
    entry = record["runs"]["ppo"]
    assert entry["final_episodes"] == 1
    assert [fp["seed"] for fp in entry["seeds"]] == [0]
    assert entry["seeds"][0]["final"] == {"tcr": 4.0}
    assert "provenance" not in entry


def test_a_folder_holding_a_compare_record_is_read_from_it(tmp_path):
    _write(tmp_path / "cmp" / "compare_results.json",
           {"command": ["compare"], "runs": {"ddqn": {"config": {}, "scenario": {},
                                                      "seeds": [SEED]}}})
    record = load_record(tmp_path / "cmp")
    assert record["source"] == str(tmp_path / "cmp" / "compare_results.json")
    assert record["command"] == ["compare"] and record["runs"]["ddqn"]["seeds"] == [SEED]
    assert _message(tmp_path) == (f"'{tmp_path}' holds neither config.json (a run) nor "
                                  "compare_results.json")


def test_without_seeds_every_recorded_seed_is_chosen_in_order():
    fps = [{**SEED, "seed": s} for s in (3, 1, 2)]
    record = {"source": "rec", "runs": {"ddqn": {"seeds": fps}, "ppo": {"seeds": fps[:1]}}}
    assert _pick(record, None, None) == [("ddqn", fps[1]), ("ddqn", fps[2]), ("ddqn", fps[0]),
                                         ("ppo", fps[0])]
    assert _pick(record, [2], ["ddqn"]) == [("ddqn", fps[2])]


def test_the_setup_line_names_every_run_recorded_on_it_before_anything_trains():
    from apaa_jax.training.provenance import provenance

    here = provenance()
    other = {**here, "cpu_model": "Some Other CPU"}
    diffs = setup_differences(other, here)
    assert diffs and any("Some Other CPU" in d for d in diffs)
    bad = {"config": {"no_such_field": 1}, "scenario": {}, "seeds": [SEED],
           "provenance": other}
    record = {"source": "rec", "runs": {"ddqn": bad, "ppo": dict(bad)}}
    said = []
    with pytest.raises(RecordError) as err:
        reproduce(record, log=said.append, progress=False)
    # One line for the two runs of one setup, logged before the first config is read.
    assert said == ["[ddqn, ppo] recorded on another setup: " + "; ".join(diffs)]
    assert str(err.value).startswith("'rec': the recorded config or scenario of ddqn cannot "
                                     "be used: ")


def _row(identical=False, field="final.tcr", metrics=True, evals=True, **extra):
    return {"algo": "ddqn", "seed": 1, "identical": identical, "field": field,
            "max_abs_diff": 0.5, "metrics_identical": metrics, "eval_identical": evals, **extra}


def test_the_table_says_what_differs_line_by_line():
    rows = [_row(identical=True, field=None),
            _row(field=None, metrics=False, evals=False),
            _row(),
            _row(evals=False),
            _row(metrics=False, evals=False, verdict="consistent", why="2 numbers inside",
                 provenance_differences=["cpu b", "cpu a"])]
    assert format_table(rows) == "\n".join([
        "| algo | seed | result |",
        "|---|---:|---|",
        "| ddqn | 1 | bit-identical |",
        "| ddqn | 1 | differs in metrics.csv and eval.csv rows; the final levels and last "
        "evaluation agree |",
        "| ddqn | 1 | differs: largest |difference| 0.5 in final.tcr |",
        "| ddqn | 1 | differs: largest |difference| 0.5 in final.tcr (eval.csv differ) |",
        "| ddqn | 1 | differs: largest |difference| 0.5 in final.tcr (metrics.csv, eval.csv "
        "differ); consistent: 2 numbers inside |",
        "",
        "recorded on another setup: cpu a; cpu b"])


def test_the_verdicts_give_their_reasons_word_for_word():
    seeds = [{"seed": i, "final": {"tcr": v}, "last_eval": {}} for i, v in enumerate([1, 2, 3, 4, 5])]
    record = {"source": "rec", "runs": {"ddqn": {"seeds": seeds, "provenance": {"cpu": "x"}}}}
    same = {"algo": "ddqn", "seed": 0, "identical": True}
    near = {"algo": "ddqn", "seed": 1, "identical": False, "now": {"final": {"tcr": 3.0}},
            "provenance_differences": ["cpu x -> y"]}
    rows = judge(record, [same, near])
    assert (rows[0]["verdict"], rows[0]["why"]) == ("bit-identical", "")
    assert (rows[1]["verdict"], rows[1]["why"]) == (
        "consistent", "1 numbers inside the recorded 5 seeds' 95% prediction intervals "
                      "(Bonferroni)")


class _Counting(LocalPlacement):
    """The local placement, counting the programs it is asked to build."""

    def __init__(self):
        self.built = 0

    def vmap_jit(self, fn, block: int = 1, threads: int = 0, donate: bool = False):
        self.built += 1
        return super().vmap_jit(fn, block, threads, donate)


def test_train_and_report_trains_on_its_placement_records_its_label_and_keeps_a_run(
        tmp_path, capsys):
    from apaa_jax.env import load_scenario
    from apaa_jax.training.config import TrainConfig
    from apaa_jax.training.rundir import RunDirError
    from apaa_jax.workflows.train import train_and_report
    from tests.tiny import tiny_scenario

    params = load_scenario(tiny_scenario(tmp_path / "tiny.json"))
    config = TrainConfig(algo="ddqn", episodes=4, hidden=16, layers=1, batch_size=32,
                         buffer_size=2000)
    placement, out = _Counting(), tmp_path / "run"
    result = train_and_report(config, params, out, "tiny.json", quiet=True, progress=False,
                              placement=placement)
    assert placement.built >= 2  # init and eval at least, all on the placement given
    assert json.loads((out / "config.json").read_text())["meta"] == {"scenario": "tiny.json"}
    assert result.meta == {"scenario": "tiny.json"} and (out / "summary.json").exists()
    assert capsys.readouterr().out == ""  # quiet
    before = (out / "metrics.csv").read_bytes()
    with pytest.raises(RunDirError, match="overwrite"):  # the default keeps a finished run
        train_and_report(config, params, out, "tiny.json", quiet=True, progress=False)
    assert (out / "metrics.csv").read_bytes() == before


def test_a_record_without_its_window_takes_the_trainer_s_own():
    # A generalist's curve has one row per chunk (a window of 1); a paper run's final level
    # is final_window of its episodes: the preferred 500, at most half the run.
    from apaa_jax.training.config import TrainConfig
    from apaa_jax.workflows.reproduce import _default_window

    assert _default_window(TrainConfig(network="attention", interface="macro")) == 1
    assert _default_window(TrainConfig(episodes=60)) == 30
    assert _default_window(TrainConfig(episodes=2000)) == 500


def test_state_after_replays_one_environment_and_padded_seed_blocks_from_a_cold_chunk(tmp_path):
    """A run of one environment whose 3 seeds train in blocks of 2 (padded to 4 lanes): its
    state after 1 episode is replayed with a chunk of 1 iteration, which the run never
    compiled, and its logged first episode matches; the whole run replays to its final
    state."""
    from apaa_jax.env import load_scenario
    from apaa_jax.training.config import TrainConfig
    from apaa_jax.training.loop import run_training
    from apaa_jax.workflows.snapshot import state_after
    from tests.tiny import tiny_scenario
    from tests.trees import assert_trees_equal

    params = load_scenario(tiny_scenario(tmp_path / "tiny.json"))
    config = TrainConfig(algo="ddqn", episodes=4, num_envs=1, num_seeds=3, seed_block=2,
                         hidden=16, layers=1, batch_size=32, buffer_size=2000)
    result = run_training(config, params, tmp_path / "run", progress=False, log=lambda *a: None)
    early, matches = state_after(result, 1)
    assert matches
    assert np.shape(jax.tree.leaves(early)[0])[0] == 3  # the asked-for seeds, padding cut
    whole, matches = state_after(result, 4)
    assert matches
    assert_trees_equal(whole, result.state)
