"""The one-line texts, the ``evaluate`` table and the JSON writer of :mod:`apaa_jax.reports`,
each on hand-made numbers."""

from __future__ import annotations

import json

import pytest

from apaa_jax.reports.evaluate import render_table
from apaa_jax.reports.files import write_json
from apaa_jax.reports.text import metrics_line, metrics_title, short_metrics

NB = "\u00a0"
M = {"task_reward": 112.34, "tcr": 80.06, "energy_used": 401.6, "collisions": 0.0,
     "time": 17.4, "salvaged": 5}


def test_metrics_title_by_hand():
    assert metrics_title(M, 6) == (f"task reward 112.3, TCR 80.1, energy 402{NB}J, collisions 0, "
                                   f"t{NB}={NB}17{NB}s, salvaged 5/6")
    # A fractional mean collision count keeps its decimals (%g).
    assert "collisions 0.5," in metrics_title({**M, "collisions": 0.5}, 5)


def test_short_metrics_by_hand():
    assert short_metrics(M) == "task 112.3, TCR 80.1, 402 J, 0 coll., 17 s"


def test_metrics_line_by_hand():
    assert metrics_line({**M, "collisions": 2}) == (
        "TCR 80.06 | task reward 112.34 | energy 401.6 J | collisions 2 | time 17 s | salvaged 5")


def test_evaluate_table_by_hand():
    result = {
        "policies": {
            "coalition": {"salvage_rate": 0.98765, "task_fraction": 0.8888, "energy": 701.4,
                          "collisions": 0.125, "time": 12.34, "n": 6},
            "random": {"salvage_rate": 0.1, "task_fraction": 0.05, "energy": 99.5,
                       "collisions": 1.0, "time": 30.0, "n": 6},
        },
        "ci95": {
            "coalition": {"salvage_rate": [0.95, 1.0], "task_fraction": [0.85, 0.9],
                          "energy": [690.2, 712.7], "collisions": [0.0, 0.3],
                          "time": [12.0, 12.66]},
            "random": {"salvage_rate": [0.0, 0.2], "task_fraction": [0.0, 0.1],
                       "energy": [90.0, 109.0], "collisions": [0.5, 1.5], "time": [30.0, 30.0]},
        },
    }
    assert render_table(result).split("\n") == [
        "| policy | salvage_rate | task_fraction | energy | collisions | time | n |",
        "|---|---:|---:|---:|---:|---:|---:|",
        "| coalition | 0.988 [0.950, 1.000] | 0.889 [0.850, 0.900] | 701 [690, 713] | "
        "0.12 [0.00, 0.30] | 12.3 [12.0, 12.7] | 6 |",
        "| random | 0.100 [0.000, 0.200] | 0.050 [0.000, 0.100] | 100 [90, 109] | "
        "1.00 [0.50, 1.50] | 30.0 [30.0, 30.0] | 6 |",
    ]


def test_write_json_replaces_whole_files_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "r.json"
    write_json(path, {"a": [1, 2]})
    assert path.read_text() == '{\n "a": [\n  1,\n  2\n ]\n}\n'
    write_json(path, {"b": 1})
    assert json.loads(path.read_text()) == {"b": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]
    # What cannot be written leaves the file as it was.
    with pytest.raises(TypeError):
        write_json(path, {"c": object()})
    assert json.loads(path.read_text()) == {"b": 1}
