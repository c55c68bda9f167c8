"""The ``evaluate`` table: several policies on the same scenarios, mean and 95 % interval of
each field (:func:`apaa_jax.play.evaluation.summarize_evaluation`)."""

from __future__ import annotations

from apaa_jax.play.evaluation import EVALUATE_FIELDS

DIGITS = {"salvage_rate": 3, "task_fraction": 3, "energy": 0, "collisions": 2, "time": 1}
"""Decimals of each field in the table."""


def render_table(result: dict) -> str:
    """Markdown table: mean [95 % interval] per policy and field."""
    lines = ["| policy | " + " | ".join(EVALUATE_FIELDS) + " | n |",
             "|---|" + "---:|" * (len(EVALUATE_FIELDS) + 1)]
    for spec, m in result["policies"].items():
        cells = []
        for f in EVALUATE_FIELDS:
            d = DIGITS[f]
            lo, hi = result["ci95"][spec][f]
            cells.append(f"{m[f]:.{d}f} [{lo:.{d}f}, {hi:.{d}f}]")
        lines.append(f"| {spec} | " + " | ".join(cells) + f" | {m['n']} |")
    return "\n".join(lines)
