"""Where the salvage labels of a trajectory figure go: a pure function of points and sizes.

Targets drift together and often end at the region's edge, so several salvages can happen at
one spot. Labels at a fixed offset from their salvage then pile up and get clipped by the
axes (three ``U1`` at ``y = 0`` drew as one clipped ``U1U1U1``; ``U1+U3`` covered ``U1``).
:func:`place_labels` puts each label box where it overlaps no other label and no salvage
marker and lies inside the axes, trying rings of spots around its salvage, nearest first; a
label that had to move away from its salvage gets a leader line from the caller.

Everything is in data units (the caller converts the text's size from points), so the
placement is testable without drawing.
"""

from __future__ import annotations

import numpy as np

DIRECTIONS = ((1, -1), (1, 1), (-1, -1), (-1, 1), (1, 0), (-1, 0), (0, -1), (0, 1))
"""Unit directions tried around a salvage, in order: below right (where a label went before),
above right, below left, above left, then right, left, below, above."""
RINGS = 12
"""How many rings of growing distance are tried before the least bad spot is taken."""


def _overlap(a, b) -> float:
    """Area shared by boxes ``(x0, y0, x1, y1)`` ``a`` and ``b``."""
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    return max(w, 0.0) * max(h, 0.0)


def place_labels(anchors, sizes, xlim, ylim, *, gap: float, marker: float = 0.0,
                 step: float | None = None, avoid=()) -> list[dict]:
    """Boxes for labels of sizes ``sizes`` (``[(width, height), ...]``) next to ``anchors``
    (``[(x, y), ...]``, data units), placed in order, each inside ``xlim`` x ``ylim``.

    A label's box starts ``gap`` from its anchor (and from each side of it, by the box's
    half size, in the tried direction), then further by ``step`` (default: the box height)
    per ring. A spot is taken when the box lies inside the limits, overlaps no box placed
    before it nor any box of ``avoid`` (``[(x0, y0, x1, y1), ...]``, e.g. other text) and
    keeps ``marker`` (a radius) clear of every anchor. With none free after :data:`RINGS`
    rings, the inside spot with the least overlap is taken.

    Returns ``[{"center": (x, y), "box": (x0, y0, x1, y1), "moved": bool}, ...]``, one per
    label, in order; ``moved``: the box is past the first ring (or was shifted inside the
    limits by more than its height), so a leader line should join it to its anchor.
    """
    anchors = np.asarray(anchors, float).reshape(-1, 2)
    sizes = np.asarray(sizes, float).reshape(-1, 2)
    placed: list[tuple] = [tuple(b) for b in avoid]
    out = []
    for (ax_, ay), (w, h) in zip(anchors, sizes):
        # A label larger than the axes cannot fit: centre it (the least bad place).
        w, h = min(w, xlim[1] - xlim[0]), min(h, ylim[1] - ylim[0])
        ring = h if step is None else step
        best, best_cost = None, np.inf
        for r in range(RINGS):
            dist = gap + r * ring
            for dx, dy in DIRECTIONS:
                free_x = ax_ + dx * (dist + w / 2)
                free_y = ay + dy * (dist + h / 2)
                # Kept inside the axes by a shift along the edge it would cross.
                cx = float(np.clip(free_x, xlim[0] + w / 2, xlim[1] - w / 2))
                cy = float(np.clip(free_y, ylim[0] + h / 2, ylim[1] - h / 2))
                shifted = np.hypot(cx - free_x, cy - free_y) > h
                box = (cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)
                cost = sum(_overlap(box, b) for b in placed)
                cost += sum(_overlap(box, (px - marker, py - marker, px + marker, py + marker))
                            for px, py in anchors)
                if cost < best_cost:
                    best, best_cost = (box, (cx, cy), r > 0 or bool(shifted)), cost
                if cost == 0.0:
                    break
            if best_cost == 0.0:
                break
        box, center, moved = best
        placed.append(box)
        out.append({"center": center, "box": box, "moved": moved})
    return out


def boxes_overlap(a, b) -> bool:
    """Whether boxes ``(x0, y0, x1, y1)`` share any area."""
    return _overlap(a, b) > 0.0
