"""Shares of a reference value, only where a share means something.

A share ``value / reference`` reads as "how much of the reference was reached" only when the
reference is positive. :func:`share` returns ``{"share": float | None, "note": str | None}``:
no share (``None``) when the reference is not positive, and a note when the share leaves
``[0, 1]`` (the method is negative, or beats the reference).
"""

from __future__ import annotations

import math


def share(value: float, reference: float, what: str = "the plan") -> dict:
    """``value / reference`` where ``reference > 0``, with a note where it needs one."""
    if reference is None or not math.isfinite(reference) or reference <= 0:
        return {"share": None, "note": f"no share: {what}'s value "
                f"({reference if reference is None else f'{reference:.1f}'}) is not positive"}
    if value is None or not math.isfinite(value):
        return {"share": None, "note": "no share: the value is not finite"}
    s = value / reference
    note = None
    if s < 0:
        note = f"negative: the value ({value:.1f}) is below zero"
    elif s > 1:
        note = f"above {what}: {what} ({reference:.1f}) is weaker than this method"
    return {"share": s, "note": note}


def format_share(cell: dict, digits: int = 2) -> str:
    """``"0.96"``, ``"1.07 (above plan)"``, ``"-0.82 (below 0)"`` or ``"—"``."""
    s = cell["share"]
    if s is None:
        return "—"
    if s < 0:
        return f"{s:.{digits}f} (below 0)"
    if s > 1:
        return f"{s:.{digits}f} (above plan)"
    return f"{s:.{digits}f}"
