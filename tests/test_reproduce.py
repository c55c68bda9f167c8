"""Seed fingerprints (:mod:`apaa_jax.training.fingerprint`) and ``reproduce``
(:mod:`apaa_jax.workflows.reproduce`): exact digests, the largest difference, and a recorded
run re-run seed by seed."""

from __future__ import annotations

import csv
import hashlib
import json
import math

import numpy as np
import pytest

from apaa_jax.cli.run import main
from apaa_jax.training.fingerprint import (
    compare_fingerprints,
    rows_digest,
    run_record,
    seed_fingerprints,
)
from apaa_jax.workflows.reproduce import RecordError, format_table, load_record
from tests.tiny import tiny_scenario


def _columns(seeds, episodes=4, shift=0.0):
    """Hand-made log columns: seed ``s`` episode ``e`` has tcr ``10 s + e`` (+ ``shift``)."""
    rows = [(s, e) for s in seeds for e in range(1, episodes + 1)]
    seed = np.array([r[0] for r in rows])
    ep = np.array([r[1] for r in rows])
    tcr = 10.0 * (seed % 100) + ep + shift
    return {"seed": seed, "episode": ep, "tcr": tcr, "energy_used": 0.5 * ep,
            "epsilon": 0.8 * 0.995 ** ep}


def _evals(seeds):
    return {"seed": np.array(list(seeds) * 2), "episode": np.repeat([2, 4], len(seeds)),
            "tcr": np.arange(2.0 * len(seeds)), "energy_used": np.ones(2 * len(seeds))}


def test_digest_ignores_the_seed_column_and_row_order():
    sweep = _columns([0, 1, 2])
    alone = {c: v[sweep["seed"] == 1] for c, v in sweep.items()}
    alone["seed"] = np.zeros_like(alone["seed"])  # seed 1 alone is position 0 of its run
    assert rows_digest(sweep, 1) == rows_digest(alone, 0)
    assert rows_digest(sweep, 1) != rows_digest(sweep, 2)
    rev = {c: v[::-1] for c, v in alone.items()}
    assert rows_digest(rev, 0) == rows_digest(alone, 0)
    fp_sweep = seed_fingerprints(sweep, _evals([0, 1, 2]), window=2)
    ev1 = {c: v[_evals([0, 1, 2])["seed"] == 1] for c, v in _evals([0, 1, 2]).items()}
    fp_alone = seed_fingerprints(alone, {**ev1, "seed": np.zeros(2, int)}, window=2,
                                 seed_offset=1)
    assert [f["seed"] for f in fp_sweep] == [0, 1, 2] and fp_alone[0]["seed"] == 1
    assert fp_alone[0] == fp_sweep[1]
    assert compare_fingerprints(fp_sweep[1], fp_alone[0])["identical"]


def test_fingerprint_final_and_last_eval():
    (fp,) = seed_fingerprints(_columns([3]), _evals([3]), window=2, seed_offset=4)
    assert fp["seed"] == 7
    assert fp["final"]["tcr"] == pytest.approx((33 + 34) / 2)
    assert set(fp["final"]) == {"tcr", "energy_used", "epsilon"}
    assert fp["last_eval"] == {"tcr": 1.0, "energy_used": 1.0}
    assert len(fp["metrics_sha256"]) == 64
    assert json.loads(json.dumps(fp)) == fp  # exact through JSON
    (none,) = seed_fingerprints(_columns([0]), {}, window=2)
    assert none["last_eval"] == {}
    with pytest.raises(ValueError, match="window"):
        seed_fingerprints(_columns([0]), {}, window=0)


def test_one_ulp_anywhere_is_detected():
    m = _columns([0, 1])
    (a, _) = seed_fingerprints(m, _evals([0, 1]), window=2)
    m2 = {c: v.copy() for c, v in m.items()}
    m2["energy_used"][1] = np.nextafter(m2["energy_used"][1], np.inf)  # seed 0, episode 2
    (b, other) = seed_fingerprints(m2, _evals([0, 1]), window=2)
    assert a["metrics_sha256"] != b["metrics_sha256"] and a["eval_sha256"] == b["eval_sha256"]
    c = compare_fingerprints(a, b)
    # Not in the final window: the digest tells, the final numbers agree.
    assert not c["identical"] and not c["metrics_identical"] and c["eval_identical"]
    assert c["field"] is None and c["max_abs_diff"] == 0.0
    assert "differs in metrics.csv rows" in format_table([{"algo": "ddqn", "seed": 0, **c}])
    assert compare_fingerprints(seed_fingerprints(m, _evals([0, 1]), 2)[1], other)["identical"]


def test_largest_difference_and_its_field():
    (a,) = seed_fingerprints(_columns([0]), _evals([0]), window=2)
    ev = _evals([0])
    ev["energy_used"] = ev["energy_used"] + np.array([0.0, 0.25])
    (b,) = seed_fingerprints(_columns([0], shift=0.125), ev, window=2)
    c = compare_fingerprints(a, b)
    assert not c["identical"]
    assert c["field"] == "last_eval.energy_used" and c["max_abs_diff"] == 0.25
    table = format_table([{"algo": "apaa", "seed": 0, **c}])
    assert "largest |difference| 0.25 in last_eval.energy_used" in table
    b["final"]["tcr"] = math.nan
    c = compare_fingerprints(a, b)
    assert c["field"] == "final.tcr" and c["max_abs_diff"] == math.inf
    del b["final"]["tcr"]
    assert compare_fingerprints(a, b)["field"] == "final.tcr"


# ------------------------------------------------------------------ end to end, tiny

TINY = ["--episodes", "4", "--no-progress", "--set", "hidden=16", "--set", "layers=1",
        "--set", "batch_size=32", "--set", "buffer_size=2000"]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A finished 2-seed tiny DDQN run."""
    base = tmp_path_factory.mktemp("repro")
    scenario = tiny_scenario(base / "tiny.json")
    run = base / "run"
    assert main(["train", "--algo", "ddqn", "--scenario", str(scenario), "--seeds", "2",
                 *TINY, "--out", str(run)]) == 0
    return run


def test_reproduce_a_seed_of_a_run_bit_identical(recorded, tmp_path, capsys):
    out = tmp_path / "again"
    assert main(["reproduce", str(recorded / "summary.json"), "--seeds", "1", "--out",
                 str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "| ddqn | 1 | bit-identical |" in text and "1 of 1 seed runs" in text
    assert "[ddqn seed 1] 1/1: training 4 episodes alone" in text.splitlines()
    cfg = json.loads((out / "ddqn-seed1" / "config.json").read_text())["config"]
    assert (cfg["seed_offset"], cfg["num_seeds"]) == (1, 1)


def test_compare_record_from_memory_equals_the_logs(recorded):
    from apaa_jax.training.runs import load_run

    from_logs = load_record(recorded)["runs"]["ddqn"]
    from_memory = run_record(load_run(recorded), from_logs["final_episodes"])
    assert from_memory["seeds"] == from_logs["seeds"]
    assert from_memory["config"] == from_logs["config"]
    assert from_memory["scenario"] == from_logs["scenario"]


def test_changed_record_exits_1(recorded, tmp_path, capsys):
    # A compare_results.json with the runs recorded (as compare writes it), one digest and
    # one final number of seed 1 changed: reproduce reports the difference.
    entry = load_record(recorded)["runs"]["ddqn"]
    fp = entry["seeds"][1]
    fp["metrics_sha256"] = "0" * 64
    fp["final"]["tcr"] += 0.5
    path = tmp_path / "compare_results.json"
    path.write_text(json.dumps({"algos": ["ddqn"], "command": ["compare", "--algos", "ddqn"],
                                "runs": {"ddqn": entry}}))
    assert main(["reproduce", str(path), "--seeds", "1", "--no-progress"]) == 1
    text = capsys.readouterr().out
    assert "recorded command: python experiments/run.py compare --algos ddqn" in text
    assert "| ddqn | 1 | differs: largest |difference| 0.5 in final.tcr" in text


def test_a_row_changed_in_the_logs_exits_1(recorded, tmp_path, capsys):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(recorded, run)
    with (run / "eval.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    rows[-1]["energy_used"] = str(float(rows[-1]["energy_used"]) + 1.0)  # seed 1's last eval
    with (run / "eval.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    assert main(["reproduce", str(run), "--seeds", "1", "--no-progress"]) == 1
    text = capsys.readouterr().out
    assert "in last_eval.energy_used (eval.csv differ)" in text


def test_a_file_without_the_record_is_refused(recorded, tmp_path, capsys):
    old = tmp_path / "compare_results.json"
    old.write_text(json.dumps({"algos": ["ddqn"], "table10": {}}))
    assert main(["reproduce", str(old)]) == 2
    err = capsys.readouterr().err
    assert str(old) in err and "'runs'" in err and "compare" in err
    broken = tmp_path / "broken.json"
    broken.write_text(json.dumps({"runs": {"ddqn": {"config": {}, "scenario": {}}}}))
    assert main(["reproduce", str(broken)]) == 2
    assert "'seeds'" in capsys.readouterr().err
    assert main(["reproduce", str(tmp_path / "none.json")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["reproduce", str(recorded), "--seeds", "5"]) == 2
    assert "no seed [5]" in capsys.readouterr().err
    assert main(["reproduce", str(recorded), "--algos", "ppo"]) == 2
    assert "no run of ['ppo']" in capsys.readouterr().err
    with pytest.raises(RecordError, match="summary.json"):
        (tmp_path / "unfinished").mkdir()
        (tmp_path / "unfinished" / "config.json").write_text(
            (recorded / "config.json").read_text())
        load_record(tmp_path / "unfinished")


# ------------------------------------------------------------------ verdicts across setups

def test_prediction_interval_hand_computed():
    from apaa_jax.workflows.reproduce import prediction_interval

    # 1..5: mean 3, sd 1.581139, t(0.975, 4) = 2.776445, sqrt(1 + 1/5) = 1.095445:
    # half width 4.808944.
    lo, hi = prediction_interval([1.0, 2.0, 3.0, 4.0, 5.0], 0.95)
    assert lo == pytest.approx(3 - 4.808944, rel=1e-6) and hi == pytest.approx(3 + 4.808944, rel=1e-6)
    with pytest.raises(ValueError, match="at least 2"):
        prediction_interval([1.0], 0.95)


def _record(finals, provenance=None):
    seeds = [{"seed": i, "final": {"tcr": v}, "last_eval": {}} for i, v in enumerate(finals)]
    run = {"seeds": seeds, **({"provenance": provenance} if provenance else {})}
    return {"source": "rec", "runs": {"ddqn": run}}


def _row(now_tcr, identical=False, differences=("CPU model 'Xeon' -> 'EPYC'",)):
    return {"algo": "ddqn", "seed": 0, "identical": identical, "now": {"final": {"tcr": now_tcr}},
            "provenance_differences": list(differences)}


@pytest.mark.parametrize("now, verdict, status", [
    (7.0, "consistent", 3),      # inside [-1.81, 7.81]
    (8.0, "inconsistent", 1),    # outside it
    (-1.5, "consistent", 3),
    (-2.0, "inconsistent", 1),
])
def test_judge_on_another_setup_is_the_recorded_distribution(now, verdict, status):
    from apaa_jax.workflows.reproduce import exit_status, judge

    rows = judge(_record([1, 2, 3, 4, 5], {"cpu_model": "Xeon"}), [_row(now)])
    assert rows[0]["verdict"] == verdict and exit_status(rows) == status
    if verdict == "inconsistent":
        assert "final.tcr" in rows[0]["why"] and "outside" in rows[0]["why"]


def test_judge_corrects_for_the_numbers_compared():
    from apaa_jax.workflows.reproduce import judge, prediction_interval

    # Two re-run seeds: each interval at 1 - 0.05 / 2, wider than the 95 % one.
    _, hi95 = prediction_interval([1, 2, 3, 4, 5], 0.95)
    _, hi975 = prediction_interval([1, 2, 3, 4, 5], 0.975)
    between = (hi95 + hi975) / 2
    rows = judge(_record([1, 2, 3, 4, 5], {"cpu_model": "Xeon"}), [_row(between), _row(3.0)])
    assert [r["verdict"] for r in rows] == ["consistent", "consistent"]
    alone = judge(_record([1, 2, 3, 4, 5], {"cpu_model": "Xeon"}), [_row(between)])
    assert alone[0]["verdict"] == "inconsistent"


def test_judge_same_setup_or_no_distribution_is_inconsistent():
    from apaa_jax.workflows.reproduce import exit_status, judge

    same = judge(_record([1, 2, 3, 4, 5], {"cpu_model": "EPYC"}), [_row(3.0, differences=())])
    assert same[0]["verdict"] == "inconsistent" and "recorded setup" in same[0]["why"]
    one = judge(_record([3.0], {"cpu_model": "Xeon"}), [_row(3.0)])
    assert one[0]["verdict"] == "inconsistent" and "no distribution" in one[0]["why"]
    ok = judge(_record([1, 2], {"cpu_model": "Xeon"}), [_row(3.0, identical=True)])
    assert ok[0]["verdict"] == "bit-identical" and exit_status(ok) == 0


def test_setup_differences_leave_out_noise():
    from apaa_jax.workflows.reproduce import setup_differences

    stored = {"cpu_model": "Intel Xeon", "xla_flags": None, "jaxlib": "0.10.2"}
    now = {"cpu_model": "AMD EPYC", "xla_flags": "--xla_cpu_use_fusion_emitters=false",
           "jaxlib": "0.10.2", "threads": 2}
    got = setup_differences(stored, now)
    assert any("AMD EPYC" in d for d in got)
    assert not any("unset" in d or "not recorded" in d for d in got), got
    assert setup_differences(None, now) == []


def test_another_setups_record_is_judged_by_its_distribution(recorded, tmp_path, capsys):
    # compare stores the provenance once, at the top: reproduce reads it there, says how this
    # setup differs before training, and judges seed 1 (not bit-identical: its recorded
    # digest is changed) by the recorded seeds' distribution: consistent, exit status 3.
    from apaa_jax.training.provenance import provenance

    entry = load_record(recorded)["runs"]["ddqn"]
    entry.pop("provenance", None)
    entry["seeds"][1]["metrics_sha256"] = "0" * 64
    setup = {**provenance(), "cpu_model": "Some Other CPU"}
    path = tmp_path / "compare_results.json"
    path.write_text(json.dumps({"algos": ["ddqn"], "command": ["compare"], "provenance": setup,
                                "runs": {"ddqn": entry}}))
    assert load_record(path)["runs"]["ddqn"]["provenance"] == setup
    assert main(["reproduce", str(path), "--seeds", "1", "--no-progress"]) == 3
    text = capsys.readouterr().out
    assert "recorded on another setup" in text and "Some Other CPU" in text
    assert "consistent:" in text and "1 more statistically consistent" in text


def test_rows_digest_is_the_sha256_of_the_rows_as_exact_text():
    # The digest committed records hold: its text is fixed by hand here, so a change of the
    # format (separator, order, number text) cannot pass unnoticed.
    columns = {"seed": np.array([0, 1, 0]), "episode": np.array([2, 1, 1]),
               "tcr": np.array([0.1, 5.0, 2.5]), "salvaged": np.array([3, 1, 2], np.int32)}
    sha = lambda text: hashlib.sha256(text.encode()).hexdigest()  # noqa: E731
    assert rows_digest(columns, 0) == sha("episode,salvaged,tcr\n1,2,2.5\n2,3,0.1")
    assert rows_digest(columns, 1) == sha("episode,salvaged,tcr\n1,1,5.0")
    assert rows_digest(columns, 7) == sha("episode,salvaged,tcr")  # no rows: the header
    assert rows_digest({}, 0) == sha("")


def test_a_seed_with_evaluations_only_gets_a_fingerprint():
    metrics = {"seed": np.array([0]), "episode": np.array([1]), "tcr": np.array([1.0])}
    evaluations = {"seed": np.array([0, 1]), "episode": np.array([1, 1]),
                   "tcr": np.array([2.0, 3.0])}
    fps = seed_fingerprints(metrics, evaluations, window=1, seed_offset=10)
    assert [f["seed"] for f in fps] == [10, 11]
    assert fps[0]["final"] == {"tcr": 1.0} and fps[0]["last_eval"] == {"tcr": 2.0}
    assert math.isnan(fps[1]["final"]["tcr"]) and fps[1]["last_eval"] == {"tcr": 3.0}
    # Its NaN final level equals the NaN of a re-run that has it too: no difference.
    again = seed_fingerprints(metrics, evaluations, window=1, seed_offset=10)[1]
    assert compare_fingerprints(fps[1], again) == {
        "identical": True, "metrics_identical": True, "eval_identical": True,
        "max_abs_diff": 0.0, "field": None}
