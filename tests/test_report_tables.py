"""The markdown and CSV tables of :mod:`apaa_jax.reports.apaa_tables` (the paper's Tables 1-2)
and the ``orderings`` report, written out by hand for tiny inputs."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from apaa_jax.reports.apaa_tables import distinct_rows, tsm_rows, tsm_table, write_tables
from apaa_jax.reports.orderings import metric_values, orderings, render


def _amend():
    """One seed, 2 AUVs, 2 targets, 3 TSM rows of which 2 are filled."""
    seq = np.array([[[[1, 0], [-1, -1]],   # row 1: U1 salvages T2 then T1, U2 nothing
                     [[0, -1], [1, -1]],   # row 2: U1 T1, U2 T2
                     [[-1, -1], [-1, -1]]]])  # row 3: empty
    tsm = SimpleNamespace(seq=seq, v_r=np.array([[4.0, 9.5, 0.0]]),
                          filled=np.array([[True, True, False]]))
    apam = np.zeros((1, 2, 2, 2))
    apam[0, 0] = [[0.5, 0.25], [0.0, 1.0]]
    apam[0, 1] = [[0.0, 0.0], [0.125, 0.0]]
    return SimpleNamespace(tsm=tsm, apam=apam)


TSM_LINES = ["2 filled rows, 2 different sequences.", "",
             "| row | U1 | U2 | V_R |", "|---:|---|---|---:|",
             "| 2 | T1 - | T2 - | 9.50 |", "| 1 | T2 T1 | - - | 4.00 |"]


def test_tsm_rows_and_table_by_hand():
    amend = _amend()
    rows = tsm_rows(amend, 0)
    assert [(k, v) for k, _, v in rows] == [(0, 4.0), (1, 9.5)]
    assert distinct_rows(amend, 0) == 2
    assert tsm_table(amend, 0) == TSM_LINES
    assert tsm_table(amend, 0, top=1) == TSM_LINES[:5]


def test_write_tables_by_hand(tmp_path):
    paths = write_tables(_amend(), tmp_path, episode=50, top=1, suffix="_x")
    assert paths == [tmp_path / n for n in ("tsm_x.md", "tsm_x.csv", "apam_x.md", "apam_x.csv")]
    assert (tmp_path / "tsm_x.md").read_text() == "\n".join([
        "# After episode 50: task sequence matrix (the paper's Table 1)", "",
        "Row = one episode kept by Eq. 19; for each AUV its targets in salvage order; V_R = that "
        "episode's team cumulative reward. Each seed shows the 1 rows of highest V_R, highest "
        "first (`tsm_x.csv` holds every row), and how many of its rows are different sequences.",
        "", "## seed 0", "", *TSM_LINES[:5], ""])
    assert (tmp_path / "tsm_x.csv").read_bytes().decode() == (  # csv: \r\n rows
        "seed,row,U1_1,U1_2,U2_1,U2_2,V_R\r\n0,2,T1,-,T2,-,9.500\r\n0,1,T2,T1,-,-,4.000\r\n")
    assert (tmp_path / "apam_x.md").read_text() == "\n".join([
        "# After episode 50: APAM of each AUV (the paper's Table 2)", "",
        "Entry [T_i, j] = probability that the AUV picks T_i as its j-th target (Eq. 30); "
        "'-' = 0.", "", "## seed 0", "",
        "| | U1:1 | U1:2 | U2:1 | U2:2 |", "|---|---:|---:|---:|---:|",
        "| T1 | 0.500 | 0.250 | - | - |", "| T2 | - | 1.000 | 0.125 | - |", ""])
    assert (tmp_path / "apam_x.csv").read_bytes().decode() == (
        "seed,auv,target,position_1,position_2\r\n0,1,T1,0.5000,0.2500\r\n"
        "0,2,T1,0.0000,0.0000\r\n0,1,T2,0.0000,1.0000\r\n0,2,T2,0.1250,0.0000\r\n")
    # The final state, every row: the titles and the note say so.
    write_tables(_amend(), tmp_path, top=None)
    md = (tmp_path / "tsm.md").read_text()
    assert md.startswith("# Final task sequence matrix (the paper's Table 1)\n")
    assert "Each seed shows every row, highest first (`tsm.csv` holds every row)" in md
    assert md.count("| 1 | T2 T1 | - - | 4.00 |") == 1
    assert (tmp_path / "apam.md").read_text().startswith("# Final APAM of each AUV")


# -------------------------------------------------------------------------- orderings
def _compare(values):
    """A compare_results whose every metric is read from ``values[algo]`` = (task, greedy,
    final, settle or None)."""
    stat = lambda v: {"mean": v}  # noqa: E731
    algos = list(values)
    return {"algos": algos,
            "table10": {a: {"task_reward": stat(values[a][0]), "collisions": stat(1.0),
                            "energy_used": stat(1.0), "time": stat(1.0)} for a in algos},
            "eval_tcr": {a: values[a][1] for a in algos},
            "convergence": {a: {"final_tcr": stat(values[a][2])} for a in algos},
            "table9": {a: {"settled": 0 if values[a][3] is None else 3,
                           "settle_episode": stat(values[a][3])} for a in algos}}


def test_metric_values_read_each_metric_and_never_is_infinite():
    r = _compare({"ddqn": (100.0, 80.0, 75.0, 4000.0), "apaa": (115.0, None, math.nan, None)})
    assert metric_values(r, "task_reward") == {"ddqn": 100.0, "apaa": 115.0}
    assert metric_values(r, "greedy_tcr") == {"ddqn": 80.0, "apaa": math.inf}
    assert metric_values(r, "final_tcr") == {"ddqn": 75.0, "apaa": math.inf}
    assert metric_values(r, "settle_episode") == {"ddqn": 4000.0, "apaa": math.inf}
    # A seed count of 0 is "never", whatever episode the stat holds.
    r["table9"]["ddqn"]["settled"] = 0
    assert metric_values(r, "settle_episode")["ddqn"] == math.inf


def test_a_tie_off_the_reference_does_not_hold_for_higher_is_better():
    ref = _compare({"ddqn": (100.0, 1.0, 1.0, 1.0), "apaa": (115.0, 1.0, 1.0, 1.0)})
    tie = _compare({"ddqn": (110.0, 1.0, 1.0, 1.0), "apaa": (110.0, 1.0, 1.0, 1.0)})
    (pair,) = orderings({"ref": ref, "tie": tie})["metrics"]["task_reward"]["pairs"]
    assert (pair["better"], pair["worse"]) == ("apaa", "ddqn")
    assert pair["holds"] == {"ref": True, "tie": False} and not pair["everywhere"]


def test_orderings_name_the_reference_in_their_refusal():
    ref = _compare({"ddqn": (1.0,) * 4, "apaa": (1.0,) * 4})
    other = _compare({"ddqn": (1.0,) * 4})
    with pytest.raises(ValueError) as e:
        orderings({"first": ref, "second": other})
    assert str(e.value) == ("comparison 'second' holds ['ddqn'], the reference 'first' "
                            "['ddqn', 'apaa']: every comparison needs the same algorithms")


def _metric(label, higher, ref, other, order_ref, order_other, pair):
    return {"label": label, "higher": higher, "values": {"ref": ref, "b": other},
            "order": {"ref": order_ref, "b": order_other}, "pairs": [pair]}


def test_render_by_hand():
    inf = math.inf
    table = {"scenarios": ["ref", "b"], "algos": ["ddqn", "apaa"], "metrics": {
        "task_reward": _metric("task reward (Table 10)", True, {"ddqn": 100.0, "apaa": 115.0},
                               {"ddqn": 110.0, "apaa": 104.0}, ["apaa", "ddqn"],
                               ["ddqn", "apaa"],
                               {"better": "apaa", "worse": "ddqn", "holds": {"ref": True,
                                "b": False}, "paper": True, "everywhere": False}),
        "settle_episode": _metric("convergence episode (Table 9)", False,
                                  {"ddqn": 4000.0, "apaa": 1500.0},
                                  {"ddqn": 3000.0, "apaa": inf}, ["apaa", "ddqn"],
                                  ["ddqn", "apaa"],
                                  {"better": "apaa", "worse": "ddqn", "holds": {"ref": True,
                                   "b": False}, "paper": None, "everywhere": False}),
        "collisions": _metric("collisions (Table 10)", False, {"ddqn": 3.0, "apaa": 0.0},
                              {"ddqn": 2.0, "apaa": 0.5}, ["apaa", "ddqn"], ["apaa", "ddqn"],
                              {"better": "apaa", "worse": "ddqn", "holds": {"ref": True,
                               "b": True}, "paper": False, "everywhere": True}),
    }}
    want = [
        "# Which orderings survive a change of scenario", "",
        "The same learners (DDQN, APAA) compared on 2 scenarios; the first, 'ref', is the "
        "reference. Each order is by the mean over seeds, best first ('>' higher is better, "
        "'<' lower is better); a pair 'holds' on a scenario where it is ordered as on the "
        "reference (a tie does not hold). Means only: each comparison's report gives the "
        "intervals.", "",
        "Reports: 'ref': r.json; 'b': b/.", "",
        "| metric | order on 'ref' | order on 'b' | pairs that hold everywhere |",
        "|---|---|---|---:|",
        "| task reward (Table 10) | APAA > DDQN | DDQN > APAA | 0/1 |",
        "| convergence episode (Table 9) | APAA < DDQN | DDQN < APAA | 0/1 |",
        "| collisions (Table 10) | APAA < DDQN | APAA < DDQN | 1/1 |",
        "", "## Pair by pair", "",
        "Each pair as the reference orders it, with both values on every scenario; the last "
        "but one column says whether the paper's Table 10 orders it the same way.", "",
        "| metric | pair (as on the reference) | 'ref' | 'b' | paper's Table 10 | holds "
        "everywhere |",
        "|---|---|---:|---:|---|---|",
        "| task reward (Table 10) | APAA > DDQN | 115.0 vs 100.0 | 104.0 vs 110.0 (no) | same "
        "| no |",
        "| convergence episode (Table 9) | APAA < DDQN | 1500.0 vs 4000.0 | never vs 3000.0 (no) "
        "| - | no |",
        "| collisions (Table 10) | APAA < DDQN | 0.0 vs 3.0 | 0.5 vs 2.0 | opposite | yes |",
    ]
    assert render(table, {"ref": "r.json", "b": "b/"}) == "\n".join(want) + "\n"
    assert render(table) == "\n".join(want[:4] + want[6:]) + "\n"  # no sources: no line
