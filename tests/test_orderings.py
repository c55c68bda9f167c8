"""``orderings``: which pairwise orderings of several comparisons hold on every scenario,
on hand-made ``compare_results.json`` contents."""

from __future__ import annotations

import json
import math

import pytest

from apaa_jax.cli.run import main
from apaa_jax.reports.orderings import metric_values, orderings, render


def _result(task, collisions=None, settle=None):
    """A compare_results with the fields orderings reads; ``task`` per algo, the other
    metrics derived so that each has a known order."""
    algos = ["ddqn", "per", "ppo", "apaa"]
    collisions = collisions or {a: 1.0 for a in algos}
    settle = settle or {a: 1000.0 for a in algos}
    stat = lambda v: {"mean": v}  # noqa: E731
    return {
        "algos": algos,
        "table10": {a: {"task_reward": stat(task[a]), "collisions": stat(collisions[a]),
                        "energy_used": stat(500.0), "time": stat(20.0)} for a in algos},
        "eval_tcr": {a: task[a] - 20 for a in algos},
        "convergence": {a: {"final_tcr": stat(task[a] - 25)} for a in algos},
        "table9": {a: {"settled": 0 if settle[a] is None else 10,
                       "settle_episode": stat(float("nan") if settle[a] is None else settle[a])}
                   for a in algos},
    }


REF = _result({"ddqn": 100, "per": 105, "ppo": 50, "apaa": 115},
              collisions={"ddqn": 1.0, "per": 0.5, "ppo": 3.0, "apaa": 0.0},
              settle={"ddqn": 4000, "per": 3000, "ppo": None, "apaa": 1500})
# PER and DDQN swap on task reward; PPO ties DDQN on collisions; APAA never settles.
OTHER = _result({"ddqn": 110, "per": 104, "ppo": 60, "apaa": 118},
                collisions={"ddqn": 1.0, "per": 0.2, "ppo": 1.0, "apaa": 0.1},
                settle={"ddqn": 4000, "per": 3500, "ppo": 4900, "apaa": None})


def _pair(table, metric, better, worse):
    (p,) = [p for p in table["metrics"][metric]["pairs"]
            if (p["better"], p["worse"]) == (better, worse)]
    return p


def test_orders_and_pairs_by_hand():
    t = orderings({"ref": REF, "other": OTHER})
    task = t["metrics"]["task_reward"]
    assert task["order"] == {"ref": ["apaa", "per", "ddqn", "ppo"],
                             "other": ["apaa", "ddqn", "per", "ppo"]}
    # Named as the reference orders it: PER > DDQN, which the other scenario reverses.
    p = _pair(t, "task_reward", "per", "ddqn")
    assert p["holds"] == {"ref": True, "other": False} and not p["everywhere"]
    assert p["paper"] is True  # the paper: PER 110 > DDQN 105
    assert sum(q["everywhere"] for q in task["pairs"]) == 5
    # Lower is better for collisions; a tie (DDQN = PPO = 1.0 on 'other') does not hold.
    assert t["metrics"]["collisions"]["order"]["ref"] == ["apaa", "per", "ddqn", "ppo"]
    assert _pair(t, "collisions", "ddqn", "ppo")["holds"]["other"] is False
    assert _pair(t, "collisions", "apaa", "per")["everywhere"]
    # A convergence episode where no seed settled is 'never': worse than any episode.
    settle = t["metrics"]["settle_episode"]
    assert settle["order"]["ref"] == ["apaa", "per", "ddqn", "ppo"]
    assert settle["order"]["other"][-1] == "apaa"
    assert _pair(t, "settle_episode", "apaa", "ppo")["paper"] is None  # not a Table 10 metric
    assert math.isinf(metric_values(OTHER, "settle_episode")["apaa"])


def test_render_names_every_scenario_and_marks_broken_pairs():
    text = render(orderings({"ref": REF, "other": OTHER}), {"ref": "a/x.json", "other": "b"})
    assert "| task reward (Table 10) | APAA > PER > DDQN > PPO | APAA > DDQN > PER > PPO | 5/6 |" in text
    assert "| task reward (Table 10) | PER > DDQN | 105.0 vs 100.0 | 104.0 vs 110.0 (no) | same | no |" in text
    assert "never" in text and "'ref': a/x.json" in text


def test_orderings_refuses_one_run_and_other_algorithms():
    with pytest.raises(ValueError, match="at least 2 comparisons"):
        orderings({"ref": REF})
    fewer = {**OTHER, "algos": ["ddqn", "apaa"]}
    with pytest.raises(ValueError, match="every comparison needs the same algorithms"):
        orderings({"ref": REF, "other": fewer})


def test_orderings_command_writes_and_refuses(tmp_path, capsys):
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "compare_results.json").write_text(json.dumps(REF))
    (tmp_path / "o.json").write_text(json.dumps(OTHER))
    out = tmp_path / "out"
    args = ["orderings", "--compare", f"ref={tmp_path / 'r'}", f"other={tmp_path / 'o.json'}",
            "--out", str(out)]
    assert main(args) == 0
    data = json.loads((out / "orderings.json").read_text())
    assert data["scenarios"] == ["ref", "other"] and data["command"] == args
    assert "Pair by pair" in (out / "orderings.md").read_text()
    before = (out / "orderings.md").read_bytes()
    assert main(args) == 2 and "--overwrite" in capsys.readouterr().err
    assert (out / "orderings.md").read_bytes() == before  # nothing written is destroyed
    assert main([*args, "--overwrite"]) == 0
    for bad, message in ((["--compare", "x"], "NAME=DIR"),
                         (["--compare", f"a={tmp_path / 'nope'}", f"b={tmp_path / 'o.json'}"],
                          "no compare_results.json"),
                         (["--compare", f"a={tmp_path / 'o.json'}", f"a={tmp_path / 'o.json'}"],
                          "names must differ")):
        assert main(["orderings", *bad, "--out", str(tmp_path / "z")]) == 2
        assert message in capsys.readouterr().err
    (tmp_path / "bad.json").write_text("{")
    assert main(["orderings", "--compare", f"a={tmp_path / 'bad.json'}",
                 f"b={tmp_path / 'o.json'}", "--out", str(tmp_path / "z")]) == 2
    assert "not valid JSON" in capsys.readouterr().err
