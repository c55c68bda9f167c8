"""``sweep``: seeds split over worker processes give the same per-seed runs as one process."""

from __future__ import annotations

import csv
import json

from experiments.run import main
from experiments.sweep_cmd import split_seeds

TINY = ["--episodes", "12", "--envs", "4", "--set", "buffer_size=1000", "--set", "batch_size=16",
        "--set", "eval_every=8"]


def test_split_seeds_blocks():
    assert split_seeds(8, 2) == [(0, 4), (4, 4)]
    assert split_seeds(5, 2) == [(0, 3), (3, 2)]
    assert split_seeds(2, 4) == [(0, 1), (1, 1)]


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_two_worker_sweep_equals_one_process(tmp_path):
    one = tmp_path / "one"
    assert main(["train", "--algo", "ddqn", "--seeds", "3", "--out", str(one), "--no-progress",
                 *TINY]) == 0
    sweep = tmp_path / "sweep"
    assert main(["sweep", "--algo", "ddqn", "--seeds", "3", "--workers", "2", "--out", str(sweep),
                 *TINY]) == 0
    a, b = _rows(one / "metrics.csv"), _rows(sweep / "metrics.csv")
    key = lambda r: (int(r["seed"]), int(r["episode"]))  # noqa: E731
    a, b = sorted(a, key=key), sorted(b, key=key)
    assert len(a) == len(b) == 3 * 12
    assert [key(r) for r in a] == [key(r) for r in b]
    for x, y in zip(a, b):
        for col in ("tcr", "task_reward", "energy_used", "collisions", "salvaged", "epsilon"):
            assert abs(float(x[col]) - float(y[col])) <= 1e-3 * max(1.0, abs(float(x[col]))), (col, x, y)
    info = json.loads((sweep / "sweep.json").read_text())
    assert info["workers"] == 2 and info["rows"] == 36
    assert sorted({int(r["seed"]) for r in _rows(sweep / "eval.csv")}) == [0, 1, 2]


def test_sweep_refuses_an_existing_directory(tmp_path, capsys):
    out = tmp_path / "s"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    assert main(["sweep", "--seeds", "2", "--out", str(out), *TINY]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert (out / "keep.txt").read_text() == "x"
