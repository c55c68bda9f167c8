"""Which orderings of a comparison survive another field: the same learners compared on
several scenarios (the paper scenario and other eddy layouts, say), metric by metric and pair
by pair, from the ``compare_results.json`` of each (:mod:`apaa_jax.reports.compare`)."""

from __future__ import annotations

import itertools
import math

from apaa_jax.reports.compare import NAMES, ORDER, PAPER_TABLE10

METRICS = (
    ("task_reward", "task reward (Table 10)", True),
    ("collisions", "collisions (Table 10)", False),
    ("energy_used", "energy [J] (Table 10)", False),
    ("time", "time [s] (Table 10)", False),
    ("greedy_tcr", "greedy TCR (last evaluations)", True),
    ("final_tcr", "final training TCR", True),
    ("settle_episode", "convergence episode (Table 9)", False),
)
"""(key, label, higher is better)."""


def metric_values(result: dict, key: str) -> dict:
    """``{algo: value}`` of one metric in one ``compare_results.json``; a convergence episode
    where no seed settled is infinite (never)."""
    out = {}
    for a in result["algos"]:
        if key in PAPER_TABLE10["apaa"]:
            v = result["table10"][a][key]["mean"]
        elif key == "greedy_tcr":
            v = result["eval_tcr"][a]
        elif key == "final_tcr":
            v = result["convergence"][a]["final_tcr"]["mean"]
        else:
            t = result["table9"][a]
            v = t["settle_episode"]["mean"] if t["settled"] else math.inf
        out[a] = float(v) if v is not None and math.isfinite(float(v)) else math.inf
    return out


def _cell(x: float) -> str:
    return f"{x:.1f}" if math.isfinite(x) else "never"


def _order(values: dict, higher: bool) -> list[str]:
    return sorted(values, key=lambda a: -values[a] if higher else values[a])


def orderings(results: dict) -> dict:
    """``results``: ``{scenario name: compare_results}``, the first the reference. Every
    scenario must hold the same algorithms.

    Returns ``{"scenarios", "algos", "metrics": {key: {"label", "higher", "values":
    {scenario: {algo: value}}, "order": {scenario: algos best first}, "pairs": [{"better",
    "worse", "holds": {scenario: bool}, "paper": bool or None, "everywhere": bool}]}}}``: each
    pair is named as the reference scenario orders it (a tie counts as not holding), and
    ``paper`` says whether the paper's Table 10 orders it the same way (None where the paper
    gives no value)."""
    names = list(results)
    if len(names) < 2:
        raise ValueError(f"orderings needs at least 2 comparisons, got {len(names)}")
    algos = [a for a in ORDER if a in results[names[0]]["algos"]]
    for n in names[1:]:
        if sorted(results[n]["algos"]) != sorted(algos):
            raise ValueError(f"comparison '{n}' holds {results[n]['algos']}, the reference "
                             f"'{names[0]}' {algos}: every comparison needs the same algorithms")
    out = {"scenarios": names, "algos": algos, "metrics": {}}
    for key, label, higher in METRICS:
        values = {n: metric_values(results[n], key) for n in names}

        def beats(v, a, b, higher=higher):
            return v[a] > v[b] if higher else v[a] < v[b]

        pairs = []
        ref = values[names[0]]
        for a, b in itertools.combinations(algos, 2):
            better, worse = (a, b) if beats(ref, a, b) or ref[a] == ref[b] else (b, a)
            holds = {n: bool(beats(values[n], better, worse)) for n in names}
            paper = None
            if key in PAPER_TABLE10[better]:
                paper = bool(beats({x: PAPER_TABLE10[x][key] for x in (better, worse)},
                                   better, worse))
            pairs.append({"better": better, "worse": worse, "holds": holds, "paper": paper,
                          "everywhere": all(holds.values())})
        out["metrics"][key] = {"label": label, "higher": higher, "values": values,
                               "order": {n: _order(values[n], higher) for n in names},
                               "pairs": pairs}
    return out


def render(table: dict, sources: dict | None = None) -> str:
    """Markdown: per metric, each scenario's order and how many pairs keep the reference's;
    then every pair, scenario by scenario. ``sources``: ``{scenario: where its report is}``."""
    names, algos = table["scenarios"], table["algos"]
    sep = {True: " > ", False: " < "}
    lines = ["# Which orderings survive a change of scenario", "",
             f"The same learners ({', '.join(NAMES[a] for a in algos)}) compared on "
             f"{len(names)} scenarios; the first, '{names[0]}', is the reference. Each order "
             "is by the mean over seeds, best first ('>' higher is better, '<' lower is "
             "better); a pair 'holds' on a scenario where it is ordered as on the reference "
             "(a tie does not hold). Means only: each comparison's report gives the intervals.", ""]
    if sources:
        lines += ["Reports: " + "; ".join(f"'{n}': {sources[n]}" for n in names) + ".", ""]
    lines += ["| metric | " + " | ".join(f"order on '{n}'" for n in names)
              + " | pairs that hold everywhere |", "|---|" + "---|" * len(names) + "---:|"]
    for m in table["metrics"].values():
        orders = [sep[m["higher"]].join(a.upper() for a in m["order"][n]) for n in names]
        kept = sum(p["everywhere"] for p in m["pairs"])
        lines.append(f"| {m['label']} | " + " | ".join(orders) + f" | {kept}/{len(m['pairs'])} |")
    lines += ["", "## Pair by pair", "",
              "Each pair as the reference orders it, with both values on every scenario; "
              "the last but one column says whether the paper's Table 10 orders it the same way.", "",
              "| metric | pair (as on the reference) | " + " | ".join(f"'{n}'" for n in names)
              + " | paper's Table 10 | holds everywhere |", "|---|---|" + "---:|" * len(names) + "---|---|"]
    for m in table["metrics"].values():
        for p in m["pairs"]:
            cells = []
            for n in names:
                v = m["values"][n]
                cells.append(f"{_cell(v[p['better']])} vs {_cell(v[p['worse']])}"
                             + ("" if p["holds"][n] else " (no)"))
            paper = {None: "-", True: "same", False: "opposite"}[p["paper"]]
            lines.append(f"| {m['label']} | {p['better'].upper()}{sep[m['higher']]}"
                         f"{p['worse'].upper()} | " + " | ".join(cells)
                         + f" | {paper} | {'yes' if p['everywhere'] else 'no'} |")
    return "\n".join(lines) + "\n"
