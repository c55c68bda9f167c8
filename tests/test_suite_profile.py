"""``tools/suite_profile.py``: per-file sums of the per-test rows every worker wrote."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tools"))

import suite_profile  # noqa: E402


def test_summary_adds_up_every_workers_rows_by_file(tmp_path, capsys):
    rows = {"gw0": [{"test": "tests/a.py::t1", "wall_s": 2.0, "cpu_s": 1.5, "trace_s": 0.5},
                    {"test": "tests/b.py::t1", "wall_s": 10.0, "cpu_s": 9.0,
                     "backend_compile_s": 6.0}],
            "gw1": [{"test": "tests/a.py::t2[x]", "wall_s": 3.0, "cpu_s": 2.5, "trace_s": 0.25,
                     "cache_saved_s": 4.0}]}
    for worker, rs in rows.items():
        (tmp_path / f"p.{worker}.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rs))
    res = suite_profile.summarize(str(tmp_path / "p"))
    assert list(res["files"]) == ["tests/b.py", "tests/a.py"]  # most wall time first
    a = res["files"]["tests/a.py"]
    assert (a["tests"], a["wall_s"], a["cpu_s"], a["trace_s"], a["cache_saved_s"]) == (
        2, 5.0, 4.0, 0.75, 4.0)
    assert a["backend_compile_s"] == 0
    assert res["total"]["tests"] == 3 and res["total"]["wall_s"] == 15.0
    assert res["total"]["backend_compile_s"] == 6.0
    out = tmp_path / "s.json"
    assert suite_profile.main([str(tmp_path / "p"), "--out", str(out), "--note", "n"]) == 0
    assert json.loads(out.read_text())["note"] == "n"
    assert "TOTAL" in capsys.readouterr().out


def test_summary_of_nothing_is_an_error(tmp_path, capsys):
    assert suite_profile.main([str(tmp_path / "none")]) == 2
    assert "no profile rows" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        suite_profile.main([])
