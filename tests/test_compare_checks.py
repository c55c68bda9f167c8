"""``tools/compare_checks.py``: the three checks docs/results.md states, on hand-made run
folders whose answers are computed by hand."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tools"))

import compare_checks  # noqa: E402

EPISODES = 2010


def _write_run(path: Path, tcr_of_episode, evals=None) -> None:
    path.mkdir(parents=True)
    with (path / "metrics.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["seed", "episode", "tcr"])
        for seed in (0, 1):
            for e in range(1, EPISODES + 1):
                w.writerow([seed, e, tcr_of_episode(e)])
    (path / "summary.json").write_text(json.dumps(
        {"timeline": {"episode": [1005, 2010], "wall_s": [10.0, 20.0]}}))
    with (path / "eval.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["seed", "episode", "tcr", "task_reward", "collisions"])
        for row in evals or [(s, 1000 * (k + 1), 0, 0, 0) for s in (0, 1) for k in range(2)]:
            w.writerow(row)


@pytest.fixture(scope="module")
def checks(tmp_path_factory):
    d = tmp_path_factory.mktemp("cmp")
    _write_run(d / "ddqn", lambda e: 0.0)
    # PER is -1 for episodes 1-100, then +1: its 50-episode trailing mean is above DDQN's 0
    # from episode 126 on (at e in 101..150 the window holds e - 100 ones and 150 - e minus
    # ones), so 1875 of the first 2000 episodes, and every later one.
    _write_run(d / "per", lambda e: -1.0 if e <= 100 else 1.0)
    # PPO is 10 for episodes 1-50, then 0: its trailing mean, 10 (100 - e) / 50 from e = 51,
    # is above APAA's 5 until episode 75, at 0.75 s of the 10 s per 1005 episodes timeline.
    _write_run(d / "ppo", lambda e: 10.0 if e <= 50 else 0.0)
    # APAA's evaluations: seed 0 gives 1, 2, 3, 4, 5 (last 4: mean 3.5), seed 1 gives
    # 10 each; collisions 1 in seed 1's last evaluation only (mean 0.25).
    evals = [(0, 250 * (k + 1), k + 1, 100 + k, 0) for k in range(5)]
    evals += [(1, 250 * (k + 1), 10, 110, 1 if k == 4 else 0) for k in range(5)]
    _write_run(d / "apaa", lambda e: 5.0, evals)
    return compare_checks.main([str(d), "--out", str(d / "checks.json")])


def test_per_over_ddqn_shares_by_hand(checks):
    assert checks["per_over_ddqn"]["early_share"] == pytest.approx(1875 / 2000)
    assert checks["per_over_ddqn"]["late_share"] == 1.0


def test_apaa_at_equal_wall_time_misses_only_the_start(checks):
    eq = checks["apaa_at_equal_wall_time"]
    below = eq["not_above_at_wall_s"]
    assert eq["grid_points"] == 400 and eq["apaa_above_all"] == 400 - len(below)
    # Grid steps are 20 / 399 s: about 14 points before 0.75 s, none after 0.76 s.
    assert 12 <= len(below) <= 16
    assert max(below) < 75.5 * 10 / 1005


def test_apaa_eval_last_four_per_seed_by_hand(checks):
    ev = checks["apaa_eval"]
    assert ev["tcr"]["per_seed"] == [3.5, 10.0]
    assert ev["tcr"]["median"] == pytest.approx(6.75)
    assert ev["task_reward"]["per_seed"] == [102.5, 110.0]
    assert ev["collisions"]["per_seed"] == [0.0, 0.25]
    assert ev["seeds_without_collision"] == 1 and ev["seeds"] == 2
