"""The rollout and replay commands end to end (in-process, tiny sizes)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from apaa_jax.cli.run import main
from apaa_jax.env import paper_params, save_scenario
from tests.trees import CROSS_PROGRAM_ATOL, assert_trees_close


def _write(path, data):
    path.write_text(json.dumps(data))
    return str(path)


@pytest.fixture(scope="module")
def greedy_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("rollout") / "run"
    assert main(["rollout", "--scenario", "paper", "--policy", "greedy", "--out", str(out)]) == 0
    return out


def test_rollout_writes_every_file(greedy_run):
    for name in ("trajectory.json", "actions.json", "scenario.json", "rollout.png"):
        assert (greedy_run / name).stat().st_size > 0, name
    traj = json.loads((greedy_run / "trajectory.json").read_text())
    assert set(traj) == {"initial", "steps", "metrics"}
    assert set(traj["initial"]) == {"t", "auv_pos", "auv_energy", "target_pos", "target_weight", "completed"}
    assert traj["initial"]["t"] == 0 and traj["steps"][0]["t"] == 1
    assert traj["steps"][-1]["done"] and not any(s["done"] for s in traj["steps"][:-1])


def test_replay_of_rollout_actions_reproduces_it(greedy_run, tmp_path):
    out = tmp_path / "replay.json"
    rc = main(["replay", "--scenario", str(greedy_run / "scenario.json"),
               "--actions", str(greedy_run / "actions.json"), "--out", str(out)])
    assert rc == 0
    a = json.loads(out.read_text())
    b = json.loads((greedy_run / "trajectory.json").read_text())
    # `rollout` (policy and step, the whole horizon) and `replay` (the written steps) are two
    # programs: the floats agree to the cross-program tolerance; the step count, step indices,
    # collisions, salvages and done flags (integers and booleans) exactly.
    assert len(a["steps"]) == len(b["steps"])
    # The files round to 6 decimals: one unit of the last one more than the tolerance.
    atol = CROSS_PROGRAM_ATOL + 1e-6
    assert_trees_close(a["metrics"], b["metrics"], atol=atol)
    assert_trees_close(a["steps"], b["steps"], atol=atol)


def test_replay_metrics_add_up_to_its_steps(tmp_path):
    rng = np.random.default_rng(3)
    actions = rng.integers(0, 17, size=(40, 3)).tolist()
    out = tmp_path / "t.json"
    assert main(["replay", "--scenario", "paper", "--actions",
                 _write(tmp_path / "a.json", {"actions": actions}), "--out", str(out)]) == 0
    traj = json.loads(out.read_text())
    steps, m = traj["steps"], traj["metrics"]
    assert len(steps) == 40 or steps[-1]["done"]
    np.testing.assert_allclose(m["tcr"], sum(sum(s["reward"]) for s in steps), atol=1e-3)
    used = sum(traj["initial"]["auv_energy"]) - sum(steps[-1]["auv_energy"])
    np.testing.assert_allclose(m["energy_used"], used, atol=1e-2)
    assert m["time"] == len(steps)
    assert m["salvaged"] == sum(steps[-1]["completed"])
    # every step's energy is the previous one minus k |v|^3, never more
    prev = traj["initial"]["auv_energy"]
    for s in steps:
        assert all(e <= p + 1e-6 for e, p in zip(s["auv_energy"], prev))
        prev = s["auv_energy"]


def test_replay_stops_at_done(tmp_path):
    # 200 rows but the episode truncates at max_steps = 100.
    out = tmp_path / "t.json"
    assert main(["replay", "--actions", _write(tmp_path / "a.json", {"actions": [[0, 0, 0]] * 200}),
                 "--out", str(out)]) == 0
    traj = json.loads(out.read_text())
    assert len(traj["steps"]) == 100 and traj["steps"][-1]["done"]
    assert traj["metrics"]["energy_used"] == 0.0  # staying costs nothing


@pytest.mark.parametrize(
    "actions, message",
    [
        ({"actions": [[0, 17, 1]]}, r"step 0, AUV 1 must be in 0\.\.16"),
        ({"actions": [[0, 1, -1]]}, r"step 0, AUV 2 must be in 0\.\.16"),
        ({"actions": [[0, 1]]}, r"row 0 must list 3 actions"),
        ({"actions": [[0, 1, 2], [1, 2, 3, 4]]}, r"row 1 must list 3 actions"),
        ({"actions": [[0, 1.5, 2]]}, r"must be an integer"),
        ({"actions": [[0, "a", 2]]}, r"must be an integer"),
        ({"actions": []}, r"non-empty list"),
        ({"moves": [[0, 0, 0]]}, r"single key 'actions'"),
    ],
)
def test_replay_rejects_bad_actions(tmp_path, capsys, actions, message):
    out = tmp_path / "t.json"
    rc = main(["replay", "--actions", _write(tmp_path / "a.json", actions), "--out", str(out)])
    assert rc == 2
    err = capsys.readouterr().err
    assert __import__("re").search(message, err), err
    assert not out.exists()


def test_replay_reports_bad_scenario_field(tmp_path, capsys):
    bad = {"auvs": [{"pos": [5, 1], "speed": -1, "power": 5}],
           "targets": [{"pos": [5, 7], "weight": 4, "emergency": 9}], "eddies": []}
    rc = main(["replay", "--scenario", _write(tmp_path / "s.json", bad),
               "--actions", _write(tmp_path / "a.json", {"actions": [[0]]}),
               "--out", str(tmp_path / "t.json")])
    assert rc == 2
    assert "auvs[0].speed" in capsys.readouterr().err


def test_existing_results_are_never_overwritten(greedy_run, tmp_path, capsys):
    before = (greedy_run / "trajectory.json").read_bytes()
    rc = main(["rollout", "--policy", "random", "--out", str(greedy_run)])
    assert rc == 2 and "--overwrite" in capsys.readouterr().err
    assert (greedy_run / "trajectory.json").read_bytes() == before

    out = tmp_path / "t.json"
    out.write_text("keep me")
    actions = _write(tmp_path / "a.json", {"actions": [[0, 0, 0]]})
    assert main(["replay", "--actions", actions, "--out", str(out)]) == 2
    assert out.read_text() == "keep me"
    assert main(["replay", "--actions", actions, "--out", str(out), "--overwrite"]) == 0
    assert json.loads(out.read_text())["metrics"]["time"] == 1.0


def test_rollout_on_random_and_file_scenarios(tmp_path):
    f = tmp_path / "paper.json"
    save_scenario(f, paper_params())
    for spec in ("random", str(f)):
        out = tmp_path / f"r-{len(spec)}"
        assert main(["rollout", "--scenario", spec, "--policy", "random", "--seed", "5",
                     "--out", str(out)]) == 0
        assert (out / "rollout.png").exists()


@pytest.mark.parametrize("argv", [
    ["rollout", "--policy", "grredy"],
    ["evaluate", "--policy", "coalition", "--policy", "grredy", "--scenarios", "2"],
    ["compare", "--policy", "grredy", "--episodes", "10", "--seeds", "1"],
    ["generalize", "--policy", "grredy", "--episodes", "10", "--seeds", "1"],
])
def test_bad_policy_is_refused_before_anything_is_created(tmp_path, capsys, argv):
    # `evaluate --out` names a file: its folder is what the command would create.
    out = tmp_path / "x" / ("e.json" if argv[0] == "evaluate" else "run")
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--policy must be one of" in err and "'grredy'" in err, err
    for allowed in ("assign", "coalition", "greedy", "heading", "learned", "random", "run:DIR"):
        assert allowed in err, (allowed, err)
    assert not (tmp_path / "x").exists()
