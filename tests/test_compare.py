"""``compare`` end to end at tiny size: every file of the report, resume, refusals."""

from __future__ import annotations

import json

import pytest

from apaa_jax.cli.run import main
from tests.tiny import tiny_scenario

pytestmark = pytest.mark.xdist_group("compare")  # one worker builds the module's shared fixtures

TINY = ["--seeds", "2", "--episodes", "24", "--envs", "4", "--no-progress",
        "--set", "buffer_size=2000", "--set", "batch_size=32", "--set", "eval_every=8",
        "--set", "amend_after=4", "--plan-width", "2"]
FILES = ("report.md", "fig7_tcr.png", "fig8_task_reward.png", "fig9_energy_collisions.png",
         "fig10_trajectories.png", "fig7_tcr_wall.png", "compare_results.json",
         "compare.json")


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
    # Table 9 as convergence time: every settled seed's episode and the wall time at it,
    # read off the run's own timeline (so within the run's wall time).
    for algo in res["algos"]:
        t9 = res["table9"][algo]
        assert len(t9["per_seed_episode"]) == 2 and t9["settled"] == sum(
            e is not None for e in t9["per_seed_episode"])
        for e, w in zip(t9["per_seed_episode"], t9["per_seed_wall_s"]):
            assert (e is None) == (w is None)
            if e is not None:
                assert 1 <= e <= 24 and 0 < w <= t9["wall_s"]
    # APAA amended and plain, both from the final state's greedy episodes.
    apaa = res["apaa"]
    assert set(apaa) >= {"amended", "plain", "difference", "tables"}
    for m in ("tcr", "task_reward"):
        assert apaa["difference"][m]["mean"] == pytest.approx(
            apaa["amended"][m]["mean"] - apaa["plain"][m]["mean"], abs=1e-6)
    tables = apaa["tables"]
    assert tables["episode"] == 24 and tables["matches_run"]  # min(50, 24 episodes)
    for name in ("tsm_ep24", "apam_ep24", "tsm_final", "apam_final"):
        for ext in ("md", "csv"):
            assert (comparison / f"{name}.{ext}").stat().st_size > 0, name
    # Here the early state is the final one: the same tables.
    assert (comparison / "tsm_ep24.csv").read_text() == (comparison / "tsm_final.csv").read_text()
    for when in ("early", "final"):
        d, f = tables["seeds"][when]["distinct"], tables["seeds"][when]["filled"]
        assert all(1 <= a <= b for a, b in zip(d, f))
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
    # Where the TCR goes: every row's four terms add up to its TCR, of the same episodes
    # as the rows above (allocators, plans, APAA amended and plain).
    terms, keys = res["terms"], ("r_c", "r_e", "r_m", "r_o")
    for name, m in res["allocators"].items():
        row = terms["allocators"][name]
        assert sum(row[k] for k in keys) == pytest.approx(m["tcr"], abs=1e-3), name
        assert row["r_c"] == pytest.approx(m["task_reward"], abs=1e-3), name
        assert all(row[k] <= 0 for k in ("r_e", "r_m", "r_o")), name
    assert terms["plans"]["tcr"]["tcr"] == pytest.approx(plan["tcr"], abs=1e-3)
    assert terms["plans"]["task_reward"]["r_c"] == pytest.approx(plan["task_reward"], abs=1e-3)
    assert set(terms["learners"]) == {*res["algos"], "apaa_plain"}
    for row, side in (("apaa", "amended"), ("apaa_plain", "plain")):
        for k in ("tcr", "r_c"):
            metric = "tcr" if k == "tcr" else "task_reward"
            assert terms["learners"][row][k]["mean"] == pytest.approx(
                apaa[side][metric]["mean"], abs=1e-3), (row, k)
    gap = terms["gap"]
    assert gap["total"]["mean"] == pytest.approx(
        plan["terms"]["tcr"]["r_c"] + sum(plan["terms"]["tcr"][k] for k in keys[1:])
        - apaa["amended"]["tcr"]["mean"], abs=1e-3)
    assert gap["total"]["mean"] == pytest.approx(sum(gap[k]["mean"] for k in keys), abs=1e-3)
    report = (comparison / "report.md").read_text()
    assert "share of plan task reward" in report and "| coalition |" in report
    assert "Where the TCR goes" in report and "gap to the best TCR plan" in report
    assert "| TCR (all terms) |" in report and "The plan gains most on the" in report
    for needle in ("Table 10", "Table 9", "Convergence", "where we agree", "fig7_tcr.png",
                   "| APAA |", "| PPO |", "117", "3.77", "convergence time",
                   "| APAA plain argmax |", "with and without the amendment",
                   "Tables 1 and 2", "after episode 24"):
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
