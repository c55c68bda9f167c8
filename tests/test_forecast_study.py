"""``studies/forecast_robustness.py``: the paired loss by hand, and a tiny study end to end."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("forecast_robustness",
                                               ROOT / "studies" / "forecast_robustness.py")
study = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(study)


def test_paired_loss_by_hand():
    # Differences 0.1, 0.3, 0.2: mean 0.2, sd 0.1, sem 0.1 / sqrt(3), t(0.975, 2) = 4.3027.
    got = study.paired_loss([0.9, 0.8, 0.7], [0.8, 0.5, 0.5])
    half = 4.302652729911275 * 0.1 / np.sqrt(3)
    assert got["mean"] == pytest.approx(0.2)
    assert got["lo"] == pytest.approx(0.2 - half) and got["hi"] == pytest.approx(0.2 + half)
    assert stats.t.ppf(0.975, 2) == pytest.approx(4.302652729911275)
    # No spread: the interval is the point; a huge spread is clipped to [-1, 1].
    assert study.paired_loss([0.5, 0.5], [0.4, 0.4]) == pytest.approx(
        {"mean": 0.1, "lo": 0.1, "hi": 0.1})
    wide = study.paired_loss([1.0, 0.0, 1.0], [0.0, 1.0, 0.0])
    assert wide["lo"] == -1.0 and wide["hi"] == 1.0


def test_a_tiny_study_end_to_end(tmp_path):
    result = study.run_study(["heading", "coalition"], [0.0, 1.0], 3, 5, 0, (3, 5), 2, 2.0,
                             progress=False)
    s = result["settings"]
    assert s["levels"] == [0.0, 1.0] and s["scenarios"] == 3
    # heading never reads the current: no loss at any level; coalition's numbers move.
    assert result["loss"]["heading"]["1.0"] == {"mean": 0.0, "lo": 0.0, "hi": 0.0}
    assert result["policies"]["heading"]["0.0"] == result["policies"]["heading"]["1.0"]
    assert result["policies"]["coalition"]["0.0"] != result["policies"]["coalition"]["1.0"]
    # The loss is level 0's task/max less the level's, over the same scenarios.
    c = result["policies"]["coalition"]
    assert result["loss"]["coalition"]["1.0"]["mean"] == pytest.approx(
        c["0.0"]["task_fraction"] - c["1.0"]["task_fraction"], abs=1e-9)
    result["provenance"] = {"cpu_model": "test CPU"}
    table = study.markdown_table(result)
    lines = table.splitlines()
    assert lines[0] == ("| policy | task/max at 0 m/s | task/max at 1 m/s | salvage at 1 | "
                        "loss 0 to 1 |")
    assert lines[2].startswith("| heading | ") and lines[3].startswith("| coalition | ")
    assert lines[-1] == ("3 held-out 3x5 scenarios (seed 5), forecast seed 0, correlation "
                         "length 2 m; CPU: test CPU.")
    study.plot(result, tmp_path / "f.png")
    assert (tmp_path / "f.png").stat().st_size > 1000
    assert study.label("run:docs/forecast/runs/x") == "x" and study.label("learned") == "learned"
