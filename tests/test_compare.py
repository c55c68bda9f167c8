"""``compare`` end to end at tiny size: every file of the report, resume, refusals."""

from __future__ import annotations

import json

import pytest

from experiments.run import main
from tests.tiny import tiny_scenario

TINY = ["--seeds", "2", "--episodes", "24", "--envs", "4", "--no-progress",
        "--set", "buffer_size=2000", "--set", "batch_size=32", "--set", "eval_every=8",
        "--set", "amend_after=4", "--plan-width", "2"]
FILES = ("report.md", "fig7_tcr.png", "fig8_task_reward.png", "fig9_energy_collisions.png",
         "fig10_trajectories.png", "compare_results.json", "compare.json")


@pytest.fixture(scope="module")
def comparison(tmp_path_factory, compile_cache):
    # Two AUVs and two targets: the four learners' programs compile in half the time of
    # the paper scenario's, and every file of the report is still written.
    base = tmp_path_factory.mktemp("cmp")
    args = [*TINY, "--scenario", str(tiny_scenario(base / "tiny.json"))]
    out = base / "c"
    assert main(["compare", "--out", str(out), *args]) == 0
    return out, args


def test_compare_writes_every_file(comparison):
    comparison, _ = comparison
    for name in FILES:
        assert (comparison / name).stat().st_size > 0, name
    for algo in ("ddqn", "per", "ppo", "apaa"):
        assert (comparison / algo / "metrics.csv").exists(), algo
        assert (comparison / algo / "eval.csv").exists(), algo
    res = json.loads((comparison / "compare_results.json").read_text())
    assert res["algos"] == ["ddqn", "per", "ppo", "apaa"]
    for algo in res["algos"]:
        assert set(res["table10"][algo]) == {"task_reward", "collisions", "energy_used", "time"}
        assert res["table9"][algo]["wall_s"] > res["table9"][algo]["compile_s"] > 0
        assert set(res["convergence"][algo]) >= {"final_tcr", "to_90pct_best", "auc"}
    # Allocators and the optimality gaps against the best plan found.
    assert set(res["allocators"]) == {"greedy", "assign", "coalition"}
    plan = res["plan"]
    assert plan["width"] == 2 and plan["task_reward"] > 0
    for name in [*res["algos"], *res["allocators"]]:
        tcr_share, task_share = plan["gaps"][name]
        tcr = res["eval_tcr"][name] if name in res["algos"] else res["allocators"][name]["tcr"]
        assert tcr_share == pytest.approx(tcr / plan["tcr"]), name
    assert plan["gaps"]["greedy"][1] == pytest.approx(
        res["allocators"]["greedy"]["task_reward"] / plan["task_reward"])
    report = (comparison / "report.md").read_text()
    assert "share of plan task reward" in report and "| coalition |" in report
    for needle in ("Table 10", "Table 9", "Convergence", "where we agree", "fig7_tcr.png",
                   "| APAA |", "| PPO |", "117", "3.77"):
        assert needle.lower() in report.lower(), needle


def test_compare_resumes_without_retraining(comparison):
    comparison, args = comparison
    before = {a: (comparison / a / "metrics.csv").read_bytes() for a in ("ddqn", "apaa")}
    assert main(["compare", "--out", str(comparison), *args]) == 0
    for a, data in before.items():
        assert (comparison / a / "metrics.csv").read_bytes() == data


def test_compare_refuses_other_settings_without_overwrite(comparison, capsys):
    comparison, args = comparison
    args = [x if x != "24" else "32" for x in args]
    assert main(["compare", "--out", str(comparison), *args]) == 2
    assert "other settings" in capsys.readouterr().err
    assert json.loads((comparison / "compare.json").read_text())["episodes"] == 24


def test_compare_rejects_unknown_algorithm(tmp_path, capsys):
    assert main(["compare", "--out", str(tmp_path / "x"), "--algos", "sarsa", *TINY]) == 2
    assert "--algos" in capsys.readouterr().err
