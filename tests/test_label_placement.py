"""Where salvage labels go (:func:`apaa_jax.reports.labels.place_labels`), each spot computed
by hand: the first ring, the edges of the axes, rings of another step, and the least bad spot
when nothing is free."""

from __future__ import annotations

import pytest

from apaa_jax.reports.labels import RINGS, _overlap, boxes_overlap, place_labels

AXES = dict(xlim=(0.0, 10.0), ylim=(0.0, 10.0))


def test_overlap_by_hand():
    a, b = (0.0, 0.0, 2.0, 1.0), (1.0, -5.0, 5.0, 0.5)
    # x: min(2, 5) - max(0, 1) = 1; y: min(1, 0.5) - max(0, -5) = 0.5.
    assert _overlap(a, b) == 0.5 and _overlap(b, a) == 0.5
    assert boxes_overlap(a, b)
    assert _overlap(a, (2.0, 0.0, 3.0, 1.0)) == 0.0 and not boxes_overlap(a, (2.0, 0.0, 3.0, 1.0))


def test_the_first_spot_is_below_right_one_gap_away():
    # Box 2 x 1 at gap 0.5 from (5, 5), direction (1, -1): centre (5 + 0.5 + 1, 5 - 0.5 - 0.5).
    (got,) = place_labels([(5, 5)], [(2, 1)], gap=0.5, **AXES)
    assert got == {"center": (6.5, 4.0), "box": (5.5, 3.5, 7.5, 4.5), "moved": False}


def test_a_marker_keeps_labels_off_every_salvage():
    # A marker of radius 1 around (5, 5) overlaps every first-ring box (each is 0.5 away);
    # the second ring (1.5 away, step = the height) is clear below right: moved.
    (got,) = place_labels([(5, 5)], [(2, 1)], gap=0.5, marker=1.0, **AXES)
    assert got == {"center": (7.5, 3.0), "box": (6.5, 2.5, 8.5, 3.5), "moved": True}


@pytest.mark.parametrize("anchor, center, moved", [
    # Right edge: x 11 is clipped to 10 - 1, a shift of 2 > the height 1: moved.
    ((9.5, 5.0), (9.0, 4.0), True),
    # Left edge: x 0 clipped to 0 + 1, a shift of exactly the height: not moved.
    ((-1.5, 5.0), (1.0, 4.0), False),
    # Above the axes: y 10 clipped to 10 - 0.5.
    ((5.0, 11.0), (6.5, 9.5), False),
    # Below them: y -0.8 clipped to 0.5, x 11 to 9.
    ((9.5, 0.2), (9.0, 0.5), True),
])
def test_a_spot_past_an_edge_is_shifted_inside(anchor, center, moved):
    (got,) = place_labels([anchor], [(2, 1)], gap=0.5, **AXES)
    assert got["center"] == pytest.approx(center) and got["moved"] is moved
    x0, y0, x1, y1 = got["box"]
    assert 0.0 <= x0 and x1 <= 10.0 and 0.0 <= y0 and y1 <= 10.0


def test_a_label_wider_or_taller_than_the_axes_is_cut_to_them():
    (wide,) = place_labels([(6, 5)], [(12, 1)], xlim=(2.0, 10.0), ylim=(0.0, 10.0), gap=0.5)
    assert wide["box"] == (2.0, 3.5, 10.0, 4.5) and wide["moved"]
    (tall,) = place_labels([(6, 5)], [(1, 12)], xlim=(0.0, 10.0), ylim=(2.0, 10.0), gap=0.5)
    assert tall["box"] == (6.5, 2.0, 7.5, 10.0)


def test_a_taken_spot_moves_the_next_label_to_the_next_free_direction():
    # Text to avoid covers 1 x 1 of the first spot (cost exactly 1): the second direction
    # of the same ring is free and taken, not a spot of the next ring.
    (got,) = place_labels([(5, 5)], [(2, 1)], gap=0.5, avoid=[(5.5, 3.5, 6.5, 4.5)], **AXES)
    assert got == {"center": (6.5, 6.0), "box": (5.5, 5.5, 7.5, 6.5), "moved": False}
    first, second = place_labels([(5, 5), (5, 5)], [(2, 1), (2, 1)], gap=0.5, **AXES)
    assert first["center"] == (6.5, 4.0) and second["center"] == (6.5, 6.0)


def test_rings_grow_by_the_step_until_a_spot_is_free():
    # Every first-ring spot lies inside the text to avoid (cost 1 each). With step 2.5 the
    # second ring is 3.0 away: centre (5 + 3 + 0.5, 5 - 3 - 0.5), past the first ring: moved.
    (got,) = place_labels([(5, 5)], [(1, 1)], gap=0.5, step=2.5, avoid=[(2, 2, 8, 8)], **AXES)
    assert got == {"center": (8.5, 1.5), "box": (8.0, 1.0, 9.0, 2.0), "moved": True}


def test_with_nothing_free_the_first_least_bad_spot_is_taken():
    # The whole axes are to be avoided: every spot costs its area, 1; the first is kept.
    (got,) = place_labels([(5, 5)], [(1, 1)], gap=0.5, avoid=[(0, 0, 10, 10)], **AXES)
    assert got == {"center": (6.0, 4.0), "box": (5.5, 3.5, 6.5, 4.5), "moved": False}
    assert RINGS == 12
