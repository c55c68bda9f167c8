"""What the figures of :mod:`apaa_jax.reports.plots` hold, read from the artists rather than
the pixels: the axes and their layout, titles and axis labels, every line's data, style and
colour, the current field's arrows and their key, legends, the salvage stars, rings and labels
(where :func:`~apaa_jax.reports.labels.place_labels` is asked to put them, in data units
converted from points by hand), error bars and bands, and the helpers ``_nice`` and
``grid_shape``. Figures are captured instead of written (``Figure.savefig`` is patched), except
one PNG whose pixel size is read back; every expected value is worked out by hand."""

from __future__ import annotations

import struct
import warnings
from types import SimpleNamespace

import jax.numpy as jnp
import matplotlib
import matplotlib.figure
import matplotlib.pyplot as plt
import numpy as np
import pytest
from cycler import cycler
from hypothesis import given
from hypothesis import strategies as st
from matplotlib.colors import to_rgba
from matplotlib.patches import BoxStyle

from apaa_jax.env import make_scenario, paper_params
from apaa_jax.env.current import GridCurrent
from apaa_jax.reports import plots
from apaa_jax.reports.plots import (
    _auv_color,
    _nice,
    draw_trajectory,
    grid_shape,
    legend_handles,
    plot_comparison,
    plot_generalist_curve,
    plot_learning_curves,
    plot_study,
    plot_trajectories,
    plot_trajectory,
)

matplotlib.use("Agg")

BLUE, ORANGE, GREEN, RED = "tab:blue", "tab:orange", "tab:green", "tab:red"


# ----------------------------------------------------------------------------- fixtures


@pytest.fixture(autouse=True)
def _close_all():
    # A style of one odd colour cycle, font size and legend place: every colour, size and
    # place the figures fix must be their own, not the style's.
    style = {"axes.prop_cycle": cycler(color=["#123456"]), "font.size": 11.0,
             "legend.loc": "upper right"}
    with plt.rc_context(style):
        yield
    plt.close("all")


@pytest.fixture
def saved(monkeypatch):
    """``Figure.savefig`` records ``(figure, path, kwargs)`` instead of writing a PNG."""
    calls = []

    def fake(self, path, **kwargs):
        calls.append(SimpleNamespace(fig=self, path=path, kwargs=kwargs))

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", fake)
    return calls


def same_color(a, b) -> bool:
    return np.allclose(to_rgba(a), to_rgba(b))


def wrapped(n_a: int, n_b: int) -> str:
    """A title of two words, ``n_a`` a's and ``n_b`` b's: ``n_a + n_b + 1`` characters."""
    return "a" * n_a + " " + "b" * n_b


# ------------------------------------------------------------------------- _nice, grid


@pytest.mark.parametrize("x, want", [
    (0.7211, 0.5), (1.0, 1.0), (1.5, 1.0), (1.9999, 1.0), (2.0, 2.0), (2.5, 2.0),
    (4.99, 2.0), (5.0, 5.0), (5.5, 5.0), (9.9, 5.0), (10.0, 10.0), (0.03, 0.02),
    (0.3, 0.2), (700.0, 500.0), (1442.0, 1000.0),
])
def test_nice_is_the_largest_1_2_5_step_not_above(x, want):
    assert _nice(x) == pytest.approx(want, rel=1e-12)


def test_nice_of_nothing_is_zero_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # log10(0) would warn "divide by zero"
        assert _nice(0.0) == 0.0
        assert _nice(-3.0) == 0.0


@pytest.mark.parametrize("x", [np.nextafter(1000.0, 0.0), np.nextafter(100.0, 0.0)])
def test_nice_just_below_a_power_of_ten_stays_below_it(x):
    # log10(999.9999999999999) rounds to exactly 3.0, so no 1, 2, 5 x 10^3 is <= x: the
    # answer is the 5 x 10^2 of the decade below (500 for 1000-, 50 for 100-).
    assert _nice(x) == pytest.approx(x / 2.0, rel=1e-9)
    assert _nice(x) <= x


@given(st.floats(1e-6, 1e6))
def test_nice_is_a_1_2_5_step_within_a_factor_of_2_5(x):
    v = _nice(x)
    assert v <= x < 2.5 * v + 1e-9 * x
    mantissa = v / 10 ** np.floor(np.log10(v) + 1e-9)
    assert min(abs(mantissa - m) for m in (1.0, 2.0, 5.0)) < 1e-6


@pytest.mark.parametrize("n, shape", [
    (0, (1, 1)), (1, (1, 1)), (2, (1, 2)), (3, (1, 3)), (4, (2, 2)), (5, (2, 3)),
    (6, (2, 3)), (7, (3, 3)), (9, (3, 3)), (10, (4, 3)), (13, (5, 3)),
])
def test_grid_shape_by_hand(n, shape):
    # 10: ceil(10 / 3) = 4 rows, ceil(10 / 4) = 3 columns; 13: 5 rows, ceil(13 / 5) = 3.
    assert grid_shape(n) == shape


@given(st.integers(1, 60))
def test_grid_shape_fits_every_panel_without_an_empty_row(n):
    rows, cols = grid_shape(n)
    assert rows * cols >= n and rows * cols - n < cols
    assert cols <= 3 and (rows == 1) == (n <= 3)


def test_auv_colours_cycle_through_eight():
    assert [_auv_color(i) for i in (0, 1, 2, 7, 8, 10)] == [
        "tab:blue", "tab:orange", "tab:green", "tab:olive", "tab:blue", "tab:green"]


# ----------------------------------------------------------------------------- legend


def _handle_props(h):
    return (h.get_label(), h.get_marker(), h.get_linestyle(), h.get_markersize())


def test_legend_handles_of_one_auv_have_no_joint_salvage_entry():
    hs = legend_handles(1)
    assert [h.get_label() for h in hs] == [
        "U1", "AUV start", "AUV end", "target start", "salvaged (colour: by which AUV)",
        "dissolved"]
    u1 = hs[0]
    assert u1.get_linestyle() == "-" and u1.get_linewidth() == 1.6
    assert same_color(u1.get_color(), BLUE)
    assert [_handle_props(h) for h in hs[1:]] == [
        ("AUV start", "o", "None", 6.0), ("AUV end", "s", "None", 6.0),
        ("target start", "^", "None", 6.0),
        ("salvaged (colour: by which AUV)", "*", "None", 12.0), ("dissolved", "x", "None", 6.0)]
    colors = [h.get_color() for h in hs[1:]]
    assert colors == ["0.5", "0.5", "0.35", "0.8", "k"]
    assert [h.get_markeredgecolor() for h in hs[1:3]] == ["k", "k"]
    assert hs[4].get_markeredgecolor() == "k"


def test_legend_handles_of_several_auvs_explain_joint_labels_and_the_current_time():
    hs = legend_handles(3, True, 12.5)
    labels = [h.get_label() for h in hs]
    assert labels[:3] == ["U1", "U2", "U3"]
    assert [same_color(h.get_color(), c) for h, c in zip(hs, (BLUE, ORANGE, GREEN))] == [
        True] * 3
    assert [h.get_linewidth() for h in hs[:3]] == [1.6] * 3
    ring = hs[8]
    assert ring.get_label() == ("label U1+U3: AUVs 1 and 3\nsalvaged it together (a ring\n"
                                "per further AUV)")
    assert (ring.get_marker(), ring.get_linestyle(), ring.get_markersize()) == ("o", "None", 12)
    assert ring.get_markerfacecolor() == "none" and ring.get_markeredgecolor() == "0.5"
    assert ring.get_markeredgewidth() == 2
    assert labels[9:] == ["current at t = 12.5 s"] and hs[9].get_linestyle() == "None"
    assert len(legend_handles(2)) == 8  # 2 + 5 + the joint label, no current entry
    assert legend_handles(2, True)[-1].get_label() == "current at t = 0 s"


# ------------------------------------------------------------------ trajectory fixtures


def field_params(frames: int = 2, strength: float = 0.0, n_auvs: int = 3):
    """A 10 m region with a gridded current on nodes x, y in {0, 10}: u = 0.3 + 0.03 x and
    v = 0.4 at t = 0 (bilinear, so exact inside), twice that at t = 10 s (a second frame)."""
    u = np.array([0.3, 0.6])  # at x = 0 and x = 10
    frame = np.zeros((2, 2, 2))  # (n_y, n_x, 2)
    frame[:, :, 0] = u[None, :]
    frame[:, :, 1] = 0.4
    uv = np.stack([frame * (k + 1) for k in range(frames)])
    grid = GridCurrent(x=jnp.asarray([0.0, 10.0]), y=jnp.asarray([0.0, 10.0]),
                       t=jnp.asarray([0.0, 10.0][:frames]), uv=jnp.asarray(uv, jnp.float32))
    sc = make_scenario(auv_pos=[[1, 1], [9, 1], [5, 9]][:n_auvs], auv_speed=[1.0] * n_auvs,
                       auv_power=[1.0] * n_auvs, auv_energy=[600.0] * n_auvs,
                       target_pos=[[3, 5], [7, 8], [7, 2], [2, 8]], target_weight=[2, 1, 2, 1],
                       target_emergency=[1.0] * 4, eddy_center=[[5, 5]], eddy_strength=[strength])
    return paper_params(scenario=sc, current_model="grid", current=grid)


def still_params():
    """No current at all: one vortex eddy of strength 0."""
    sc = make_scenario(auv_pos=[[1, 1], [9, 1], [5, 9]], auv_speed=[1.0] * 3,
                       auv_power=[1.0] * 3, auv_energy=[600.0] * 3,
                       target_pos=[[3, 5], [7, 8], [7, 2], [2, 8]], target_weight=[2, 1, 2, 1],
                       target_emergency=[1.0] * 4, eddy_center=[[5, 5]], eddy_strength=[0.0])
    return paper_params(scenario=sc)


AUV0 = [[1, 1], [9, 1], [5, 9]]
AUV_END = [[7.0, 2.2], [7.2, 2.0], [6.8, 2.0]]
TGT0 = [[3, 5], [7, 8], [7, 2], [2, 8]]
TGT_END = [[3.4, 5.0], [7.0, 8.4], [7.0, 2.0], [2.0, 8.3]]


def trajectory(salvages: bool = True) -> dict:
    """Three AUVs, four targets, three steps. Step 2: U1 and U3 salvage T1 at (3.4, 5), both
    0.2 from it; step 3: all three salvage T3 at (7, 2). T2 ends dissolved (weight 0, not
    completed), T4 open (weight 0.5)."""
    f = [False] * 4
    states = [
        dict(auv_pos=AUV0, target_pos=TGT0, completed=f, target_weight=[2, 1, 2, 1]),
        dict(auv_pos=[[2, 3], [8, 1.5], [4, 7]], target_pos=[[3.2, 5], [7, 8.2], [7, 2], [2, 8.1]],
             completed=f, target_weight=[2, 0.5, 2, 0.8]),
        dict(auv_pos=[[3.4, 5.2], [7.5, 1.8], [3.6, 5.0]],
             target_pos=[[3.4, 5], [7, 8.4], [7, 2], [2, 8.2]],
             completed=[salvages, False, False, False], target_weight=[2, 0.0, 2, 0.6]),
        dict(auv_pos=AUV_END, target_pos=TGT_END,
             completed=[salvages, False, salvages, False], target_weight=[2, 0.0, 2, 0.5]),
    ]
    return {"initial": states[0], "steps": states[1:],
            "metrics": {"salvaged": 2, "task_reward": 12.345, "tcr": -3.456, "time": 3.6}}


def line_style(ln):
    return (ln.get_linestyle(), ln.get_marker(), ln.get_linewidth(), ln.get_markersize(),
            ln.get_zorder())


# --------------------------------------------------------------------- draw_trajectory


def test_trajectory_lines_markers_and_stars_in_order():
    fig, ax = plt.subplots()
    draw_trajectory(ax, field_params(), trajectory(), grid=3)
    lines = ax.get_lines()
    assert len(lines) == 9 + 9 + 2 + 3
    for i in range(3):  # path, start circle, end square per AUV, in its colour
        path, start, end = lines[3 * i: 3 * i + 3]
        want_path = [AUV0[i], [[2, 3], [8, 1.5], [4, 7]][i],
                     [[3.4, 5.2], [7.5, 1.8], [3.6, 5.0]][i], AUV_END[i]]
        assert np.allclose(path.get_xydata(), want_path)
        assert np.allclose(start.get_xydata(), [AUV0[i]])
        assert np.allclose(end.get_xydata(), [AUV_END[i]])
        assert line_style(path) == ("-", "None", 1.6, 6.0, 2)
        assert path.get_label() == f"U{i + 1}"
        assert line_style(start)[:2] == ("None", "o") and start.get_markersize() == 7
        assert line_style(end)[:2] == ("None", "s") and end.get_markersize() == 7
        for ln in (path, start, end):
            assert same_color(ln.get_color(), _auv_color(i))
        assert start.get_markeredgecolor() == "k" and end.get_markeredgecolor() == "k"
    # Targets: dotted drift and a start triangle each; an x where T2 dissolved only.
    tl = lines[9:18]
    drift = [tl[0], tl[2], tl[5], tl[7]]
    starts = [tl[1], tl[3], tl[6], tl[8]]
    for j in range(4):
        assert np.allclose(drift[j].get_xydata()[[0, -1]], [TGT0[j], TGT_END[j]])
        assert line_style(drift[j])[:3] == (":", "None", 1.0)
        assert drift[j].get_color() == "0.35" and starts[j].get_color() == "0.35"
        assert np.allclose(starts[j].get_xydata(), [TGT0[j]])
        assert starts[j].get_marker() == "^" and starts[j].get_markersize() == 6
    cross = tl[4]
    assert cross.get_marker() == "x" and cross.get_markersize() == 9
    assert cross.get_color() == "k" and np.allclose(cross.get_xydata(), [TGT_END[1]])
    # T1 (U1+U3): one ring in U3's colour, then the star in U1's; T3: rings U2, U3.
    ring1, star1, ring2a, ring2b, star2 = lines[18:]
    for ln, pos, size, color in ((ring1, (3.4, 5.0), 20, GREEN), (ring2a, (7, 2), 20, ORANGE),
                                 (ring2b, (7, 2), 25, GREEN)):
        assert np.allclose(ln.get_xydata(), [pos])
        assert (ln.get_marker(), ln.get_markersize(), ln.get_zorder()) == ("o", size, 4)
        assert ln.get_markerfacecolor() == "none" and same_color(ln.get_markeredgecolor(), color)
        assert ln.get_markeredgewidth() == 2
    for star, pos in ((star1, (3.4, 5.0)), (star2, (7, 2))):
        assert np.allclose(star.get_xydata(), [pos])
        assert (star.get_marker(), star.get_markersize(), star.get_zorder()) == ("*", 15, 5)
        assert same_color(star.get_color(), BLUE) and star.get_markeredgecolor() == "k"


def test_dissolved_targets_are_read_from_the_last_state():
    traj = trajectory()
    # T3 is salvaged in the last step (its weight 0 then), T4 dissolves in it (0.6 -> 0).
    traj["steps"][-1]["target_weight"] = [2, 0.0, 0.0, 0.0]
    fig, ax = plt.subplots()
    draw_trajectory(ax, field_params(), traj, grid=3)
    crosses = [ln for ln in ax.get_lines() if ln.get_marker() == "x"]
    assert [ln.get_xydata().tolist() for ln in crosses] == [[TGT_END[1]], [TGT_END[3]]]


def test_trajectory_target_names_axes_and_default_title():
    fig, ax = plt.subplots()
    draw_trajectory(ax, field_params(), trajectory(), grid=3)
    names = [t for t in ax.texts if t.get_text().startswith("T")]
    assert [t.get_text() for t in names] == ["T1", "T2", "T3", "T4"]
    for t, xy in zip(names, TGT0):
        assert np.allclose(t.xy, xy) and tuple(t.xyann) == (4, 4)
        assert t.anncoords == "offset points" and t.get_fontsize() == 8
    assert ax.get_xlim() == pytest.approx((-0.2, 10.2)) and ax.get_ylim() == pytest.approx(
        (-0.2, 10.2))
    assert ax.get_aspect() == 1.0
    assert ax.get_xlabel() == "x [m] (east)" and ax.get_ylabel() == "y [m] (north)"
    # 12.345 -> 12.3, -3.456 -> -3.5, 3.6 s -> 4 s; 2 of the 4 targets.
    assert ax.get_title() == "salvaged 2/4, task reward 12.3, TCR -3.5, t = 4 s"
    assert ax.title.get_fontsize() == 8


def test_trajectory_title_lines_are_wrapped_at_72_characters_each():
    fig, ax = plt.subplots()
    # Line 1 has 72 characters (kept), line 2 73 (broken at its space).
    title = wrapped(36, 35) + "\n" + "d" * 36 + " " + "e" * 36
    draw_trajectory(ax, field_params(), trajectory(), title=title, grid=3)
    assert ax.get_title().split("\n") == [wrapped(36, 35), "d" * 36, "e" * 36]


def test_the_field_arrows_are_the_current_on_the_grid_with_a_nice_key():
    fig, ax = plt.subplots()
    draw_trajectory(ax, field_params(), trajectory(), grid=3)
    (q,) = ax.collections
    # grid 3: x, y in {0, 5, 10}, x fastest; u = 0.3 + 0.03 x, v = 0.4.
    assert np.allclose(q.X, [0, 5, 10] * 3) and np.allclose(q.Y, np.repeat([0, 5, 10], 3))
    u = np.array([0.3, 0.45, 0.6] * 3)
    assert np.allclose(q.U, u, atol=1e-6) and np.allclose(q.V, 0.4, atol=1e-6)
    assert np.allclose(q.get_array(), np.hypot(u, 0.4), atol=1e-6)
    assert q.cmap.name == "Blues" and q.get_alpha() == 0.55
    assert q.angles == "xy" and q.width == 0.003
    (key,) = ax.artists
    # Peak speed hypot(0.6, 0.4) = 0.721 m/s: the key shows 0.5 m/s.
    assert (key.X, key.Y, key.U) == (0.70, -0.16, 0.5)
    assert key.label == "current 0.5 m/s" and key.labelpos == "E" and key.coord == "axes"
    assert key.text.get_fontsize() == 7


def test_a_time_varying_field_is_drawn_at_the_asked_time_and_says_so():
    fig, ax = plt.subplots()
    draw_trajectory(ax, field_params(), trajectory(), grid=3, current_time=10.0)
    (q,) = ax.collections
    # The second frame (t = 10 s) is twice the first: u = 0.6 + 0.06 x, v = 0.8.
    assert np.allclose(q.U, [0.6, 0.9, 1.2] * 3, atol=1e-6) and np.allclose(q.V, 0.8, atol=1e-6)
    assert ax.artists[0].label == "current 1 m/s"  # peak hypot(1.2, 0.8) = 1.44
    leg = ax.get_legend()
    assert [t.get_text() for t in leg.get_texts()] == [
        "U1", "U2", "U3", "AUV start", "AUV end", "target start",
        "salvaged (colour: by which AUV)", "dissolved",
        "label U1+U3: AUVs 1 and 3\nsalvaged it together (a ring\nper further AUV)",
        "current at t = 10 s"]
    assert leg._loc == 2 and not leg.get_frame_on() and leg._fontsize == 8  # upper left
    anchor = ax.transAxes.inverted().transform(leg.get_bbox_to_anchor().get_points())
    assert np.allclose(anchor, [[1.01, 1.0], [1.01, 1.0]])


def test_still_water_draws_no_arrows_and_a_steady_field_no_time_in_the_legend():
    fig, ax = plt.subplots()
    draw_trajectory(ax, still_params(), trajectory(), grid=3)
    assert len(ax.collections) == 0 and len(ax.artists) == 0
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert len(texts) == 9 and not any(t.startswith("current") for t in texts)
    fig2, ax2 = plt.subplots()
    draw_trajectory(ax2, field_params(frames=1), trajectory(), grid=3, legend=False)
    assert ax2.get_legend() is None and len(ax2.collections) == 1


# ------------------------------------------------------------------- salvage labels


class FakePlace:
    """Stands in for ``place_labels``: records its arguments, returns chosen spots."""

    def __init__(self, spots):
        self.spots, self.calls = spots, []

    def __call__(self, anchors, sizes, xlim, ylim, **kw):
        self.calls.append(SimpleNamespace(anchors=anchors, sizes=sizes, xlim=xlim, ylim=ylim,
                                          **kw))
        return self.spots[:len(anchors)]


SPOTS = [{"center": (1.0, 2.0), "box": (0.5, 1.5, 1.5, 2.5), "moved": True},
         {"center": (8.0, 9.0), "box": (7.5, 8.5, 8.5, 9.5), "moved": False}]


def marker_boxes(r):
    pts = AUV0 + AUV_END + TGT0  # starts, ends, target starts
    return [(x - r, y - r, x + r, y + r) for x, y in pts]


def labelled_axes(monkeypatch, renderer: bool, rect=(0.0, 0.0, 1.0, 1.0)):
    """Draw on a 4 x 4 in, 100 dpi figure whose axes fill ``rect``; place_labels is faked."""
    fake = FakePlace(SPOTS)
    monkeypatch.setattr(plots, "place_labels", fake)
    fig = plt.figure(figsize=(4, 4), dpi=100)
    if not renderer:
        def no_renderer():
            raise AttributeError("no renderer")
        fig.canvas.get_renderer = no_renderer
    ax = fig.add_axes(rect)
    relabel = draw_trajectory(ax, field_params(), trajectory(), grid=3)
    return fig, ax, relabel, fake


PT = 100 / 72  # pixels per point at 100 dpi


def test_label_sizes_gap_and_markers_from_the_font_without_a_renderer(monkeypatch):
    fig, ax, relabel, fake = labelled_axes(monkeypatch, renderer=False)
    (call,) = fake.calls
    per_px = 10.4 / 400  # 10.4 m of limits on a 400 px square axes
    assert [list(a) for a in call.anchors] == [[3.4, 5.0], [7.0, 2.0]]
    assert call.xlim == pytest.approx((-0.2, 10.2)) and call.ylim == pytest.approx((-0.2, 10.2))
    # Estimated text: 0.65 * 7 pt per character wide, 1.2 * 7 pt tall; padded by 2 pt, 1 pt.
    want = [((0.65 * 7 * n * PT + 2 * PT) * per_px, (1.2 * 7 * PT + PT) * per_px) for n in (5, 8)]
    assert np.allclose(call.sizes, want)
    assert call.gap == pytest.approx(8 * PT * per_px)
    assert call.marker == pytest.approx(7 * PT * per_px)
    # No renderer: only the markers (4.5 pt around each) are avoided, not the text.
    assert np.allclose(call.avoid, marker_boxes(4.5 * PT * per_px))


def test_label_sizes_and_avoided_text_measured_with_a_renderer(monkeypatch):
    fig, ax, relabel, fake = labelled_axes(monkeypatch, renderer=True, rect=(0, 0, 1, 0.5))
    (call,) = fake.calls
    # Equal aspect on a 400 x 200 px axes: a 200 px square box, 10.4 m / 200 px.
    per_px = 10.4 / 200
    renderer = fig.canvas.get_renderer()
    sizes = []
    for text in ("U1+U3", "U1+U2+U3"):
        probe = ax.text(5, 5, text, fontsize=7)
        ext = probe.get_window_extent(renderer)
        probe.remove()
        sizes.append(((ext.width + 2 * PT) * per_px, (ext.height + PT) * per_px))
    assert np.allclose(call.sizes, sizes)
    assert call.gap == pytest.approx(8 * PT * per_px)
    assert len(call.avoid) == 10 + 4
    assert np.allclose(call.avoid[:10], marker_boxes(4.5 * PT * per_px))
    # Each target name starts 4 pt right of its target and rises above it by about its size.
    for (x0, y0, x1, y1), (tx, ty) in zip(call.avoid[10:], TGT0):
        assert x0 == pytest.approx(tx + 4 * PT * per_px, abs=0.02)
        assert ty < y1 and 0.1 < x1 - x0 < 1.0 and 0.1 < y1 - y0 < 1.0


def test_relabel_measures_the_axes_as_they_are_then(monkeypatch):
    fig, ax, relabel, fake = labelled_axes(monkeypatch, renderer=False, rect=(0, 0, 1, 0.5))
    assert fake.calls[0].gap == pytest.approx(8 * PT * 10.4 / 200)
    ax.set_aspect("auto")
    ax.set_xlim(5, 25)
    ax.set_ylim(5, 10)
    relabel()
    call = fake.calls[1]
    assert call.xlim == (5, 25) and call.ylim == (5, 10)
    # 20 m on 400 px and 5 m on 200 px: the coarser, 0.05 m per pixel, sizes the labels.
    per_px = 0.05
    assert call.gap == pytest.approx(8 * PT * per_px)
    assert call.marker == pytest.approx(7 * PT * per_px)
    assert np.allclose(call.avoid, marker_boxes(4.5 * PT * per_px))


def test_salvage_labels_are_annotations_at_the_spots_with_leaders_when_moved(monkeypatch):
    fig, ax, relabel, fake = labelled_axes(monkeypatch, renderer=True)
    relabel()
    relabel()  # placing again replaces the labels
    labels = [t for t in ax.texts if t.get_text().startswith("U")]
    assert [t.get_text() for t in labels] == ["U1+U3", "U1+U2+U3"]
    assert len(ax.texts) == 4 + 2
    moved, kept = labels
    assert np.allclose(moved.xy, (3.4, 5.0)) and tuple(moved.xyann) == (1.0, 2.0)
    assert np.allclose(kept.xy, (7.0, 2.0)) and tuple(kept.xyann) == (8.0, 9.0)
    assert moved.arrowprops == dict(arrowstyle="-", color="0.3", lw=0.6, shrinkA=0,
                                    shrinkB=7.0)
    assert kept.arrowprops is None
    for t in labels:
        assert t.anncoords == "data" and (t.get_ha(), t.get_va()) == ("center", "center")
        assert t.get_fontsize() == 7 and t.get_zorder() == 6
        patch = t.get_bbox_patch()
        style = patch.get_boxstyle()
        assert isinstance(style, BoxStyle.Square) and style.pad == 0.05
        assert patch.get_facecolor() == (1.0, 1.0, 1.0, 0.75)
        assert patch.get_edgecolor() == (0.0, 0.0, 0.0, 0.0) and patch.get_alpha() == 0.75


def test_no_salvage_no_labels_and_no_placement(monkeypatch):
    fake = FakePlace(SPOTS)
    monkeypatch.setattr(plots, "place_labels", fake)
    fig, ax = plt.subplots()
    relabel = draw_trajectory(ax, field_params(), trajectory(salvages=False), grid=3)
    relabel()
    assert fake.calls == [] and [t.get_text() for t in ax.texts] == ["T1", "T2", "T3", "T4"]
    assert len(ax.get_lines()) == 18  # no star, no ring


def test_a_salvage_of_no_recorded_auv_is_credited_to_u1(monkeypatch):
    events = [{"target": 0, "step": 1, "auvs": [], "pos": [4.0, 4.0]},
              {"target": 1, "step": 2, "auvs": [1], "pos": [6.0, 6.0]}]
    monkeypatch.setattr(plots, "salvage_events", lambda traj, r: events)
    fake = FakePlace(SPOTS)
    monkeypatch.setattr(plots, "place_labels", fake)
    fig, ax = plt.subplots()
    draw_trajectory(ax, field_params(), trajectory(salvages=False), grid=3)
    stars = ax.get_lines()[18:]
    assert len(stars) == 2 and [s.get_marker() for s in stars] == ["*", "*"]
    assert same_color(stars[0].get_color(), BLUE) and same_color(stars[1].get_color(), ORANGE)
    assert [t.get_text() for t in ax.texts[4:]] == ["U1", "U2"]


def test_salvage_events_use_the_scenario_salvage_radius(monkeypatch):
    seen = []
    monkeypatch.setattr(plots, "salvage_events", lambda traj, r: seen.append(r) or [])
    fig, ax = plt.subplots()
    draw_trajectory(ax, field_params(), trajectory(), grid=3)
    assert seen == [0.5]


# ---------------------------------------------------------------------- trajectory files


def test_plot_trajectory_writes_a_png_of_the_figure_size(tmp_path):
    path = tmp_path / "traj.png"
    plot_trajectory(field_params(), trajectory(), path, title="my run", grid=3,
                    current_time=10.0)
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    # 6.4 x 6.0 in at 110 dpi: 704 x 660 px (IHDR width, height).
    assert struct.unpack(">II", data[16:24]) == (704, 660)
    assert plt.get_fignums() == []


def test_plot_trajectory_passes_title_grid_and_time(saved):
    plot_trajectory(field_params(), trajectory(), "out.png", title="my run", grid=3,
                    current_time=10.0)
    (call,) = saved
    assert call.path == "out.png" and call.kwargs == {"dpi": 110}
    (ax,) = call.fig.axes
    assert ax.get_title() == "my run"
    assert np.allclose(ax.collections[0].U, [0.6, 0.9, 1.2] * 3, atol=1e-6)
    assert plt.get_fignums() == []


class FakeDraw:
    """Stands in for ``draw_trajectory`` in :func:`plot_trajectories`."""

    def __init__(self):
        self.calls, self.relabeled = [], []

    def __call__(self, ax, params, traj, title=None, grid=21, current_time=0.0, legend=True):
        ax.set_title(title)
        self.calls.append(SimpleNamespace(ax=ax, params=params, traj=traj, title=title,
                                          grid=grid, time=current_time, legend=legend))
        return lambda: self.relabeled.append(ax)


def test_plot_trajectories_of_two_panels_layout_legend_and_title(saved, monkeypatch):
    draw = FakeDraw()
    monkeypatch.setattr(plots, "draw_trajectory", draw)
    varying = SimpleNamespace(num_auvs=3, current_model="double_gyre")
    steady = SimpleNamespace(num_auvs=3, current_model="vortex")
    title = wrapped(80, 20)  # 101 characters: broken at 40 * 2 + 20 = 100
    plot_trajectories([(varying, "t0", "A"), (steady, "t1", "B")], "all.png", title=title,
                      grid=5)
    (call,) = saved
    fig = call.fig
    assert call.path == "all.png" and call.kwargs == {"dpi": 110}
    # 1 x 2 panels: 4.6 in each wide; 4.9 + 1.0 (legend) + 0.5 (title) high.
    assert tuple(fig.get_size_inches()) == pytest.approx((9.2, 6.4))
    assert [(c.params, c.traj, c.title, c.grid, c.legend) for c in draw.calls] == [
        (varying, "t0", "A", 5, False), (steady, "t1", "B", 5, False)]
    assert [c.ax for c in draw.calls] == fig.axes and draw.relabeled == fig.axes
    assert fig._suptitle.get_text() == "a" * 80 + "\n" + "b" * 20
    assert fig._suptitle.get_fontsize() == 10
    (leg,) = fig.legends
    # The first panel's field changes with time: its legend says when the current is drawn.
    assert [t.get_text() for t in leg.get_texts()] == [
        "U1", "U2", "U3", "AUV start", "AUV end", "target start",
        "salvaged (colour: by which AUV)", "dissolved",
        "label U1+U3: AUVs 1 and 3\nsalvaged it together (a ring\nper further AUV)",
        "current at t = 0 s"]
    assert leg._loc == 8 and leg._ncols == 5 and leg._fontsize == 8 and not leg.get_frame_on()
    # tight_layout inside (0, 1 / 6.4, 1, 1): the inch below the panels is left to the legend.
    bottom = 1.0 / 6.4
    for ax in fig.axes:
        x0, y0, x1, y1 = ax.get_position().extents
        assert bottom < y0 < bottom + 0.12 and y1 <= 1.0 and 0.0 <= x0 and x1 <= 1.0
    assert fig.axes[0].get_position().x0 < 0.1 and fig.axes[1].get_position().x1 > 0.9
    assert plt.get_fignums() == []


def test_plot_trajectories_of_seven_panels_leave_two_cells_empty(saved, monkeypatch):
    draw = FakeDraw()
    monkeypatch.setattr(plots, "draw_trajectory", draw)
    p = SimpleNamespace(num_auvs=1, current_model="vortex")
    plot_trajectories([(p, k, f"P{k}") for k in range(7)], "grid.png")
    fig = saved[0].fig
    # 3 x 3: 4.6 * 3 wide, 4.9 * 3 + 1.0 high, no title.
    assert tuple(fig.get_size_inches()) == pytest.approx((13.8, 15.7))
    assert fig._suptitle is None
    assert [c.title for c in draw.calls] == [f"P{k}" for k in range(7)]
    assert [c.grid for c in draw.calls] == [21] * 7
    assert [ax.axison for ax in fig.axes] == [True] * 7 + [False] * 2
    (leg,) = fig.legends
    assert len(leg.get_texts()) == 6 and leg._ncols == 5  # U1 + 5 markers


def test_plot_trajectories_of_one_panel(saved, monkeypatch):
    draw = FakeDraw()
    monkeypatch.setattr(plots, "draw_trajectory", draw)
    p = SimpleNamespace(num_auvs=2, current_model="vortex")
    plot_trajectories([(p, "t", "only")], "one.png")
    fig = saved[0].fig
    assert tuple(fig.get_size_inches()) == pytest.approx((4.6, 5.9))
    assert len(fig.axes) == 1 and draw.calls[0].title == "only"


# ----------------------------------------------------------------------- learning curves


def curve_metrics(seeds: int = 2) -> dict:
    """Episodes 1-3 of seed 0 (and seed 1), rows out of order."""
    rows = [  # seed, episode, tcr, task_reward, energy_used, collisions
        (1, 3, 3, 2, 30, 1), (0, 1, 1, 0, 10, 0), (0, 3, 5, 4, 30, 2), (1, 1, 3, 2, 30, 1),
        (0, 2, 3, 2, 20, 0), (1, 2, 3, 2, 30, 1)]
    rows = [r for r in rows if r[0] < seeds]
    cols = ("seed", "episode", "tcr", "task_reward", "energy_used", "collisions")
    return {c: np.array([r[k] for r in rows]) for k, c in enumerate(cols)}


def eval_metrics(seeds: int = 2) -> dict:
    """Greedy evaluations at episodes 2 and 3: at 2 the seeds give -1 and 3, at 3 both 2."""
    ep = np.array([2, 2, 3, 3])
    seed = np.array([0, 1, 0, 1])
    vals = np.array([-1.0, 3.0, 2.0, 2.0])
    keep = seed < seeds
    out = {"episode": ep[keep], "seed": seed[keep]}
    for c in ("tcr", "task_reward", "energy_used", "collisions"):
        out[c] = vals[keep]
    return out


def _poly_points(coll):
    return {tuple(np.round(v, 9)) for v in coll.get_paths()[0].vertices}


def test_learning_curves_mean_band_and_evaluation_bars(saved):
    plot_learning_curves(curve_metrics(), "lc.png", window=2, evals=eval_metrics())
    (call,) = saved
    fig = call.fig
    assert call.path == "lc.png" and call.kwargs == {"dpi": 110}
    assert tuple(fig.get_size_inches()) == pytest.approx((10, 6.5))
    axes = fig.axes
    assert [a.get_ylabel() for a in axes] == ["team cumulative reward", "task reward",
                                             "energy used [J]", "collisions"]
    assert [a.get_xlabel() for a in axes] == ["", "", "episode", "episode"]
    assert axes[0].get_shared_x_axes().joined(axes[0], axes[3])
    # Seed 0, seed 1 and their 2-episode trailing means: tcr 1 3 5 -> 1 2 4, 3 3 3 -> 3 3 3;
    # task 0 2 4 -> 0 1 3, 2 2 2; energy 10 20 30 -> 10 15 25, 30 30 30; coll 0 0 2 -> 0 0 1.
    lo = [[1, 2, 3], [0, 1, 2], [10, 15, 25], [0, 0, 1]]
    hi = [[3, 3, 4], [2, 2, 3], [30, 30, 30], [1, 1, 1]]
    means = [[2, 2.5, 3.5], [1, 1.5, 2.5], [20, 22.5, 27.5], [0.5, 0.5, 1]]
    # Evaluations at 2: mean 1 of -1 and 3, min -1 (0 where the metric cannot be negative).
    eval_lo = [-1.0, 0.0, 0.0, 0.0]
    for k, ax in enumerate(axes):
        train = ax.get_lines()[0]
        assert np.allclose(train.get_xydata(), np.c_[[1, 2, 3], means[k]])
        assert same_color(train.get_color(), BLUE) and train.get_linewidth() == 1.4
        assert train.get_label() == "training (mean of 2 seeds)"
        (band,) = ax.collections[:1]
        pts = _poly_points(band)
        assert {(x, y) for x, y in zip([1, 2, 3], lo[k])} <= pts
        assert {(x, y) for x, y in zip([1, 2, 3], hi[k])} <= pts
        assert {y for _, y in pts} <= set(lo[k]) | set(hi[k])
        assert np.allclose(band.get_facecolor(), [to_rgba(BLUE, 0.2)])
        assert list(band.get_linewidth()) == [0] and band.get_label() == "seed min-max"
        (bars,) = ax.containers
        dots, caps, (err,) = bars.lines
        assert np.allclose(dots.get_xydata(), [[2, 1], [3, 2]])
        assert dots.get_marker() == "o" and dots.get_linestyle() == "None"
        assert dots.get_markersize() == 4 and same_color(dots.get_color(), RED)
        assert dots.get_linewidth() == 1.0 and list(err.get_linewidth()) == [1.0]
        assert caps[0].get_markersize() == 6  # capsize 3
        segs = [np.asarray(s).tolist() for s in err.get_segments()]
        assert segs == [[[2, eval_lo[k]], [2, 3]], [[3, 2], [3, 2]]]
        assert bars.get_label() == "greedy evaluation (mean; bars: min-max, 2 seeds)"
        assert ax.xaxis.get_gridlines()[0].get_visible()
        assert ax.xaxis.get_gridlines()[0].get_alpha() == 0.3
    leg = axes[0].get_legend()
    assert sorted(t.get_text() for t in leg.get_texts()) == [
        "greedy evaluation (mean; bars: min-max, 2 seeds)", "seed min-max",
        "training (mean of 2 seeds)"]
    assert leg._fontsize == 7 and leg._loc == 0
    assert all(a.get_legend() is None for a in axes[1:])
    assert fig._suptitle.get_text() == "learning curves (2-episode moving average)"
    assert fig._suptitle.get_fontsize() == 9
    assert plt.get_fignums() == []


def test_learning_curves_of_one_seed_have_no_band_nor_bars(saved):
    evals = eval_metrics(seeds=1)
    del evals["collisions"]  # no evaluation of it: no points in its panel
    plot_learning_curves(curve_metrics(seeds=1), "lc.png", evals=evals)
    axes = saved[0].fig.axes
    # The default window (50) covers every episode: the running mean of 1, 3, 5 is 1, 2, 3.
    assert np.allclose(axes[0].get_lines()[0].get_xydata(), [[1, 1], [2, 2], [3, 3]])
    assert axes[0].get_lines()[0].get_label() == "training (mean of 1 seed)"
    assert all(len(a.collections) == 0 for a in axes)
    for ax in axes[:3]:
        (bars,) = ax.containers
        assert not bars.has_yerr and bars.get_label() == "greedy evaluation (mean)"
        assert np.allclose(bars.lines[0].get_xydata(), [[2, -1 if ax is axes[0] else 0],
                                                        [3, 2]])
    assert len(axes[3].containers) == 0
    assert saved[0].fig._suptitle.get_text() == "learning curves (50-episode moving average)"


def test_learning_curves_take_given_bounds(saved):
    evals = eval_metrics()
    plot_learning_curves(curve_metrics(), "lc.png", window=2, evals=evals,
                         bounds={"tcr": (0.0, 2.0)})
    axes = saved[0].fig.axes
    # tcr kept in [0, 2]: at episode 2 mean 1, range [0, 2]; at 3, 2. Task reward is no
    # longer bounded: its range is the raw [-1, 3].
    (tcr_err,) = axes[0].containers[0].lines[2]
    assert [np.asarray(s).tolist() for s in tcr_err.get_segments()] == [
        [[2, 0], [2, 2]], [[3, 2], [3, 2]]]
    (task_err,) = axes[1].containers[0].lines[2]
    assert np.asarray(task_err.get_segments()[0]).tolist() == [[2, -1], [2, 3]]


@pytest.mark.parametrize("title, lines", [
    (wrapped(80, 39), [wrapped(80, 39)]),  # 120 characters: one line
    (wrapped(80, 40), ["a" * 80, "b" * 40]),  # 121: broken
])
def test_learning_curve_titles_wrap_at_120(saved, title, lines):
    plot_learning_curves(curve_metrics(seeds=1), "lc.png", title=title, window=2)
    assert saved[0].fig._suptitle.get_text().split("\n") == lines


# --------------------------------------------------------------------------- comparison


def test_comparison_bands_colours_and_the_intervals_used(saved):
    x = np.array([10, 20, 30])
    ddqn = np.array([[1.0, 3, 5], [3, 3, 3]])  # 2-episode means: 1 2 4 and 3 3 3
    apaa = np.array([[2.0, 4, 6]])  # 2 3 5, cut to 3.8 at the top
    ppo = np.arange(15.0).reshape(5, 3)
    panels = [("task reward", {"ddqn": (x, ddqn), "apaa": (x, apaa)}, (1.5, 3.8)),
              ("tcr", {"ppo": (x, ppo), "ddqn": (x, ddqn)}, (-np.inf, np.inf))]
    title = wrapped(100, 40)  # 141 characters: broken at 70 * 2
    used = plot_comparison(panels, "cmp.png", title=title, window=2, xlabel="wall time [s]")
    assert used == ["95 % Student-t interval of the mean over 5 seeds",
                    "min-max range of 2 seeds, too few for a t interval (fewer than 5)"]
    (call,) = saved
    fig = call.fig
    assert call.path == "cmp.png" and call.kwargs == {"dpi": 110}
    assert tuple(fig.get_size_inches()) == pytest.approx((12.4, 4.4))
    a0, a1 = fig.axes
    d, a = a0.get_lines()
    # ddqn: mean 2 2.5 3.5, min-max 1..3, 2..3, 3..4 inside [1.5, 3.8].
    assert np.allclose(d.get_xydata(), np.c_[x, [2, 2.5, 3.5]])
    assert np.allclose(a.get_xydata(), np.c_[x, [2, 3, 3.8]])
    assert [d.get_label(), a.get_label()] == ["DDQN (n=2)", "APAA (n=1)"]
    assert same_color(d.get_color(), BLUE) and same_color(a.get_color(), RED)
    assert d.get_linewidth() == 1.3 and a.get_linewidth() == 1.3
    (band,) = a0.collections  # none for the single APAA seed
    pts = _poly_points(band)
    assert {(10, 1.5), (20, 2), (30, 3), (10, 3), (20, 3), (30, 3.8)} <= pts
    assert {y for _, y in pts} <= {1.5, 2, 3, 3.8}
    assert np.allclose(band.get_facecolor(), [to_rgba(BLUE, 0.2)])
    assert list(band.get_linewidth()) == [0]
    p, _ = a1.get_lines()
    assert same_color(p.get_color(), "tab:purple") and p.get_label() == "PPO (n=5)"
    assert len(a1.collections) == 2
    for ax, ylabel in ((a0, "task reward"), (a1, "tcr")):
        assert ax.get_xlabel() == "wall time [s]" and ax.get_ylabel() == ylabel
        assert ax.get_legend()._fontsize == 8
        assert ax.xaxis.get_gridlines()[0].get_alpha() == 0.3
        assert ax.xaxis.get_gridlines()[0].get_visible()
    assert fig._suptitle.get_text() == "a" * 100 + "\n" + "b" * 40
    assert fig._suptitle.get_fontsize() == 9
    assert plt.get_fignums() == []


def test_comparison_of_one_panel_defaults(saved):
    curves = np.array([[1.0, 2.0, 3.0]])
    used = plot_comparison([("y", {"per": (np.arange(3), curves)}, (-np.inf, np.inf))],
                           "c.png")
    assert used == []
    fig = saved[0].fig
    (ax,) = fig.axes
    assert tuple(fig.get_size_inches()) == pytest.approx((6.2, 4.4))
    assert ax.get_xlabel() == "episode"
    (line,) = ax.get_lines()
    assert np.allclose(line.get_ydata(), [1, 1.5, 2])  # window 50 = the running mean
    assert same_color(line.get_color(), GREEN)
    assert fig._suptitle.get_text() == "mean over seeds, 50-episode moving average"


def test_comparison_title_of_one_panel_keeps_70_characters(saved):
    plot_comparison([("y", {"per": (np.arange(3), np.ones((1, 3)))}, (-np.inf, np.inf))],
                    "c.png", title=wrapped(35, 34))
    assert saved[0].fig._suptitle.get_text() == wrapped(35, 34)


# ------------------------------------------------------------------------ generalist


REFS = {"3v5": {"coalition": {"task_fraction": 0.8, "salvage_rate": 0.9},
                "random": {"task_fraction": 0.05, "salvage_rate": 0.1}},
        "4v6": {"coalition": {"task_fraction": 0.7, "salvage_rate": 0.6},
                "random": {"task_fraction": 0.02, "salvage_rate": 0.03}}}


def gen_curve():
    return {"env_steps": np.array([10, 20, 30]), "phase": np.array([0, 0, 1]),
            "iteration": np.array([1, 2, 3]),
            "heldout_3v5_task_fraction": np.array([0.1, 0.2, 0.3]),
            "heldout_3v5_salvage_rate": np.array([0.2, 0.4, 0.6]),
            "heldout_4v6_task_fraction": np.array([0.15, 0.25, 0.35]),
            "heldout_4v6_salvage_rate": np.array([0.3, 0.5, 0.7])}


def test_generalist_curve_learner_references_and_the_imitation_end(saved):
    plot_generalist_curve(gen_curve(), REFS, "g.png", learner="DDQN")
    (call,) = saved
    fig = call.fig
    assert call.path == "g.png" and call.kwargs == {"dpi": 110}
    assert tuple(fig.get_size_inches()) == pytest.approx((12, 4.2))
    a0, a1 = fig.axes
    for ax, key, ylabel in ((a0, "task_fraction", "held-out task reward / max"),
                            (a1, "salvage_rate", "held-out salvage rate")):
        lines = ax.get_lines()
        assert len(lines) == 7
        for i, (size, color) in enumerate((("3v5", BLUE), ("4v6", ORANGE))):
            learner, coal, rand = lines[3 * i: 3 * i + 3]
            assert np.allclose(learner.get_xydata(),
                               np.c_[[10, 20, 30], gen_curve()[f"heldout_{size}_{key}"]])
            assert coal.get_ydata()[0] == REFS[size]["coalition"][key]
            assert rand.get_ydata()[0] == REFS[size]["random"][key]
            assert [ln.get_label() for ln in (learner, coal, rand)] == [
                f"learner {size}", f"coalition {size}", f"random {size}"]
            assert all(same_color(ln.get_color(), color) for ln in (learner, coal, rand))
            assert (coal.get_linestyle(), rand.get_linestyle()) == ("--", ":")
            assert coal.get_linewidth() == 1 and rand.get_linewidth() == 1
        vline = lines[6]
        assert vline.get_xdata()[0] == 20  # the last imitation step
        assert vline.get_color() == "grey" and vline.get_linewidth() == 0.8
        (text,) = ax.texts
        assert text.get_text() == " imitation | DDQN" and text.get_fontsize() == 7
        assert text.get_position() == (20, ax.get_ylim()[0])
        assert text.get_color() == "grey" and text.get_va() == "bottom"
        assert ax.get_xlabel() == "environment steps (all sizes)" and ax.get_ylabel() == ylabel
        assert ax.xaxis.get_gridlines()[0].get_alpha() == 0.3
    assert a0.get_legend() is None
    leg = a1.get_legend()
    assert [t.get_text() for t in leg.get_texts()] == [
        "learner 3v5", "coalition 3v5", "random 3v5", "learner 4v6", "coalition 4v6",
        "random 4v6"]
    assert leg._fontsize == 6 and leg._ncols == 2 and leg._loc == 4  # lower right
    assert fig._suptitle.get_text() == "generalist: greedy policy on held-out random scenarios"
    assert fig._suptitle.get_fontsize() == 10
    assert plt.get_fignums() == []


def test_generalist_curve_of_several_seeds_is_their_mean_per_chunk(saved):
    c = {"seed": np.array([0, 1, 0, 1]), "iteration": np.array([1, 1, 2, 2]),
         "env_steps": np.array([10, 10, 20, 20]), "phase": np.array([1, 1, 1, 1]),
         "heldout_3v5_task_fraction": np.array([0.1, 0.3, 0.5, 0.9]),
         "heldout_3v5_salvage_rate": np.array([0.0, 1.0, 1.0, 1.0])}
    plot_generalist_curve(c, {"3v5": REFS["3v5"]}, "g.png", title="mine")
    fig = saved[0].fig
    a0, a1 = fig.axes
    assert np.allclose(a0.get_lines()[0].get_xydata(), [[10, 0.2], [20, 0.7]])
    assert np.allclose(a1.get_lines()[0].get_xydata(), [[10, 0.5], [20, 1.0]])
    # No imitation phase: no line, no note.
    assert len(a0.get_lines()) == 3 and len(a0.texts) == 0
    assert fig._suptitle.get_text() == "mine"


def test_generalist_curve_of_one_seed_keeps_its_rows_as_logged(saved):
    c = gen_curve()
    c = {k: v[::-1] for k, v in c.items()}
    c["seed"] = np.array([4, 4, 4])
    plot_generalist_curve(c, REFS, "g.png")
    a0 = saved[0].fig.axes[0]
    assert np.allclose(a0.get_lines()[0].get_xydata(), [[30, 0.3], [20, 0.2], [10, 0.1]])
    assert a0.texts[0].get_text() == " imitation | PPO"


# ------------------------------------------------------------------------------ study


def stat(mean, lo, hi):
    return {"mean": mean, "lo": lo, "hi": hi}


def test_study_on_a_log_axis_sorted_with_references(saved):
    stats = [stat(3.0, 2.0, 4.0), stat(1.0, 0.5, 1.5), stat(float("nan"), 0, 0)]
    stats2 = [stat(5.0, 5.0, 5.0), stat(6.0, 5.0, 8.0), stat(7.0, 6.0, 7.5)]
    refs = {"random": {"tcr": -5.0}, "greedy": {"x": 1.0}, "coalition": {"tcr": 10.0}}
    title = wrapped(80, 40)  # 121 characters: broken at 60 * 2
    plot_study("lr", [0.1, 0.001, 0.01], [("final TCR", stats, "tcr"), ("n", stats2, None)],
               "s.png", references=refs, title=title)
    (call,) = saved
    fig = call.fig
    assert call.path == "s.png" and call.kwargs == {"dpi": 110}
    assert tuple(fig.get_size_inches()) == pytest.approx((9.2, 4.0))
    a0, a1 = fig.axes
    (bars,) = a0.containers
    dots, caps, (err,) = bars.lines
    # Sorted by value: 0.001 (1.0 [0.5, 1.5]), 0.01 (NaN: left out), 0.1 (3.0 [2, 4]).
    assert np.allclose(dots.get_xydata(), [[0.001, 1.0], [0.1, 3.0]])
    assert [np.asarray(s).tolist() for s in err.get_segments()] == [
        [[0.001, 0.5], [0.001, 1.5]], [[0.1, 2.0], [0.1, 4.0]]]
    assert (dots.get_marker(), dots.get_linestyle(), dots.get_linewidth()) == ("o", "-", 1.2)
    assert same_color(dots.get_color(), RED) and caps[0].get_markersize() == 8  # capsize 4
    assert bars.get_label() == "mean over seeds [interval]"
    refs_drawn = a0.get_lines()[-2:]
    assert [ln.get_label() for ln in refs_drawn] == ["random", "coalition"]
    assert [ln.get_ydata()[0] for ln in refs_drawn] == [-5.0, 10.0]
    # Colours skip the first AUV colour and count every reference, drawn or not.
    assert same_color(refs_drawn[0].get_color(), ORANGE)
    assert same_color(refs_drawn[1].get_color(), RED)
    assert all(ln.get_linestyle() == "--" and ln.get_linewidth() == 1 for ln in refs_drawn)
    assert len(a1.get_lines()) == 3  # the error bar's line and caps, no reference
    assert np.allclose(a1.containers[0].lines[0].get_xydata(),
                       [[0.001, 6.0], [0.01, 7.0], [0.1, 5.0]])
    for ax, ylabel in ((a0, "final TCR"), (a1, "n")):
        assert ax.get_xscale() == "log"  # 0.1 / 0.001 = 100
        assert ax.get_xlabel() == "lr" and ax.get_ylabel() == ylabel
        assert ax.get_legend()._fontsize == 7 and ax.get_legend()._loc == 0
        assert ax.xaxis.get_gridlines()[0].get_alpha() == 0.3
    assert fig._suptitle.get_text() == "a" * 80 + "\n" + "b" * 40
    assert fig._suptitle.get_fontsize() == 9
    assert plt.get_fignums() == []


@pytest.mark.parametrize("labels, scale", [
    (["1", "10", "99.9"], "linear"),  # a ratio below 100
    (["0", "1", "1000"], "linear"),  # not all positive
    (["-1", "10", "1000"], "linear"),
    (["2", "20", "200"], "log"),
])
def test_study_log_axis_only_for_positive_values_spanning_100(saved, labels, scale):
    stats = [stat(1.0, 0.0, 2.0)] * 3
    plot_study("k", labels, [("y", stats, None)], "s.png")
    (ax,) = saved[0].fig.axes
    assert ax.get_xscale() == scale
    # Numbers keep the automatic ticks; only categories get one tick per value.
    assert not np.array_equal(ax.get_xticks(), sorted(float(v) for v in labels))
    assert saved[0].fig._suptitle.get_text() == "study of k"


@pytest.mark.parametrize("labels, rotation", [
    (["small", "medium", "large", "huge"], 0.0),
    (["a", "b", "inf", "d", "e"], 30.0),  # "inf" parses but is not finite: categories
])
def test_study_of_categories_places_them_side_by_side(saved, labels, rotation):
    stats = [stat(float(k), k - 0.5, k + 0.5) for k in range(len(labels))]
    plot_study("kind", labels, [("y", stats, "tcr")], "s.png", references={"r": {"tcr": 1.0}},
               title=wrapped(30, 29))
    fig = saved[0].fig
    (ax,) = fig.axes
    n = len(labels)
    assert ax.get_xscale() == "linear"
    assert list(ax.get_xticks()) == list(range(n))
    assert [t.get_text() for t in ax.get_xticklabels()] == labels
    assert all(t.get_rotation() == rotation for t in ax.get_xticklabels())
    assert np.allclose(ax.containers[0].lines[0].get_xydata(), np.c_[range(n), range(n)])
    assert same_color(ax.get_lines()[-1].get_color(), ORANGE)
    assert tuple(fig.get_size_inches()) == pytest.approx((4.6, 4.0))
    assert fig._suptitle.get_text() == wrapped(30, 29)  # 60 characters fit one panel


def test_study_keeps_tied_values_in_their_given_order(saved):
    # 24 values alternating 2, 1: a stable sort puts the 1s (given 2nd, 4th, ...) first, each
    # group in the order given; the value's mean is its position, so the line reads it back.
    labels = ["2", "1"] * 12
    stats = [stat(float(k), k - 0.5, k + 0.5) for k in range(24)]
    plot_study("k", labels, [("y", stats, None)], "s.png")
    (ax,) = saved[0].fig.axes
    want = [(1.0, k) for k in range(1, 24, 2)] + [(2.0, k) for k in range(0, 24, 2)]
    assert ax.containers[0].lines[0].get_xydata().tolist() == [list(w) for w in want]
