"""The current models of ``apaa_jax.env.current`` on hand-computed values, each function called
directly: the eddies (Eqs. 1-4), the paper's printed form, the double gyre, drifting eddies,
the gridded field's bracketing and interpolation, the model dispatch and the speed bounds.

Small programs, so this file is the fast test subset of the module for mutation testing
(docs/testing.md); ``tests/test_currents.py`` covers files, scenarios and whole episodes.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from apaa_jax.env import current as _cur
from apaa_jax.env import paper_params, reset
from apaa_jax.env.params import EnvState

E1 = 1.0 - math.exp(-1.0)  # 1 - e^-1


def close(a, b):
    """Equal up to float32 rounding: the same field compiled in two programs may contract a
    multiply-add differently."""
    np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)


class cur:  # noqa: N801
    """The module's functions jitted (one program per shape instead of one per operation,
    which matters when a mutation run recompiles for every mutant); the rest as they are."""

    vortex_current = jax.jit(_cur.vortex_current)
    paper_current = jax.jit(_cur.paper_current)
    double_gyre_current = jax.jit(_cur.double_gyre_current)
    double_gyre_stream = jax.jit(_cur.double_gyre_stream)
    moving_eddy_centers = jax.jit(_cur.moving_eddy_centers)
    _bracket = jax.jit(_cur._bracket)
    _bilinear = jax.jit(_cur._bilinear)
    grid_current = jax.jit(_cur.grid_current)
    current_at = staticmethod(_cur.current_at)
    speed_bound = staticmethod(_cur.speed_bound)
    is_time_varying = staticmethod(_cur.is_time_varying)
    episode_time = staticmethod(_cur.episode_time)
    DoubleGyre, MovingEddies, GridCurrent = _cur.DoubleGyre, _cur.MovingEddies, _cur.GridCurrent
    VORTEX_PEAK_SPEED = _cur.VORTEX_PEAK_SPEED


def test_vortex_one_eddy_by_hand():
    # G = 2, delta = 1 at (dx, dy) = (1, 0): s = G (1 - e^-1) / 1, c = (s dy, -s dx).
    c = cur.vortex_current(jnp.asarray([[4.0, 3.0], [3.0, 5.0], [3.0, 3.0]]),
                           jnp.asarray([[3.0, 3.0]]), jnp.asarray([2.0]), 1.0)
    # (0, 2) away: s = 2 (1 - e^-4) / 4, c = (2 s, 0). At the centre: 0.
    s2 = 2.0 * (1.0 - math.exp(-4.0)) / 4.0
    np.testing.assert_allclose(c, [[0.0, -2.0 * E1], [2.0 * s2, 0.0], [0.0, 0.0]],
                               rtol=1e-6, atol=1e-7)
    # The core radius enters as r^2 / delta^2: delta = 2 at r = 2 gives 1 - e^-1 again.
    c = cur.vortex_current(jnp.asarray([[3.0, 5.0]]), jnp.asarray([[3.0, 3.0]]),
                           jnp.asarray([2.0]), 2.0)
    np.testing.assert_allclose(c, [[2.0 * 2.0 * E1 / 4.0, 0.0]], rtol=1e-6, atol=1e-7)


def test_vortex_reads_each_coordinate_of_the_centre():
    # Centre (2, 5), G = 1, delta = 1: at (3, 5) (dx, dy) = (1, 0) -> (0, -(1 - e^-1));
    # at (2, 6) (0, 1) -> (1 - e^-1, 0).
    c = cur.vortex_current(jnp.asarray([[3.0, 5.0], [2.0, 6.0]]), jnp.asarray([[2.0, 5.0]]),
                           jnp.asarray([1.0]), 1.0)
    np.testing.assert_allclose(c, [[0.0, -E1], [E1, 0.0]], rtol=1e-6, atol=1e-7)


def test_vortex_eddies_add_up():
    pts = jnp.asarray([[1.0, 2.0], [6.0, 6.5], [2.0, 8.0]])
    centers = jnp.asarray([[2.0, 2.0], [6.0, 6.0], [1.0, 9.0]])
    g = jnp.asarray([1.5, -0.7, 0.4])
    total = np.asarray(cur.vortex_current(pts, centers, g, 0.8))
    parts = sum(np.asarray(cur.vortex_current(pts, centers[e:e + 1], g[e:e + 1], 0.8))
                for e in range(3))
    np.testing.assert_allclose(total, parts, rtol=1e-6, atol=1e-7)
    # Each part by hand for the first point and eddy: (dx, dy) = (-1, 0), r^2 = 1.
    s = 1.5 * (1.0 - math.exp(-1.0 / 0.64))
    np.testing.assert_allclose(cur.vortex_current(pts[:1], centers[:1], g[:1], 0.8),
                               [[0.0, s]], rtol=1e-6, atol=1e-7)


def test_vortex_peak_speed_constant():
    r = np.linspace(0.01, 5.0, 200001)
    peak = np.max((1.0 - np.exp(-r * r)) / r)
    assert peak <= cur.VORTEX_PEAK_SPEED < peak + 1e-4
    # The field of one eddy G = 3, delta = 0.5 peaks at 0.63817 |G| / delta.
    pts = jnp.stack([jnp.linspace(0.01, 3.0, 30001), jnp.zeros(30001)], -1)
    speed = np.linalg.norm(cur.vortex_current(pts, jnp.zeros((1, 2)), jnp.asarray([3.0]), 0.5),
                           axis=-1)
    np.testing.assert_allclose(speed.max(), peak * 3.0 / 0.5, rtol=1e-4)


def test_paper_current_as_printed_by_hand():
    # a = (-2, -3): |a_x| = 2, |a_y| = 3, sgn(a_y) = -1. At (1, 2) from the centre f = 5:
    # c_x = (-2 - 6) / 5, c_y = (2 - 6) / 5. At (0.1, 0) f is floored at delta^2 = 1.
    c = cur.paper_current(jnp.asarray([[1.0, 2.0], [0.1, 0.0]]), jnp.zeros((1, 2)),
                          jnp.asarray([[-2.0, -3.0]]), 1.0)
    np.testing.assert_allclose(c, [[-1.6, -0.8], [-0.2, 0.2]], rtol=1e-6)
    # a_y > 0 flips the sign of c_y's first term: c_y = (-2 - 6) / 5; two eddies add up.
    c = cur.paper_current(jnp.asarray([[1.0, 2.0]]), jnp.zeros((2, 2)),
                          jnp.asarray([[-2.0, 3.0], [-2.0, -3.0]]), 1.0)
    np.testing.assert_allclose(c, [[-3.2, -1.6 - 0.8]], rtol=1e-6)
    # A centre away from the origin, (4, 1), a = (3, 1): at (6, 4) (dx, dy) = (2, 3), f = 13:
    # c_x = (-6 - 3) / 13, c_y = (-6 - 3) / 13 (sgn(a_y) = 1).
    c = cur.paper_current(jnp.asarray([[6.0, 4.0]]), jnp.asarray([[4.0, 1.0]]),
                          jnp.asarray([[3.0, 1.0]]), 1.0)
    np.testing.assert_allclose(c, [[-9.0 / 13.0, -9.0 / 13.0]], rtol=1e-6)
    # A larger core floors more: delta = 3 gives f = 9 at (1, 2).
    c = cur.paper_current(jnp.asarray([[1.0, 2.0]]), jnp.zeros((1, 2)),
                          jnp.asarray([[-2.0, -3.0]]), 3.0)
    np.testing.assert_allclose(c, [[-8.0 / 9.0, -4.0 / 9.0]], rtol=1e-6)


def _gyre(eps=0.25, omega=math.pi / 2, scale=2.0, amp=0.1):
    return cur.DoubleGyre(amplitude=jnp.float32(amp), epsilon=jnp.float32(eps),
                          omega=jnp.float32(omega), scale=jnp.float32(scale))


def test_double_gyre_by_hand():
    # eps = 0.25, omega = pi/2, t = 1: a = 0.25, b = 0.5, f = a xi^2 + b xi, df = 2 a xi + b.
    # (x, y) = (1, 0.5), scale 2: xi = 0.5, eta = 0.25, f = 0.3125, df = 0.75.
    # (2, 1): xi = 1, eta = 0.5, f = 0.75, df = 1.
    pts = jnp.asarray([[1.0, 0.5], [2.0, 1.0]])
    uv = cur.double_gyre_current(pts, jnp.float32(1.0), _gyre())
    pa = math.pi * 0.1
    np.testing.assert_allclose(uv, [[-pa * math.sin(0.3125 * math.pi) * math.cos(0.25 * math.pi),
                                     pa * math.cos(0.3125 * math.pi) * math.sin(0.25 * math.pi) * 0.75],
                                    [0.0, pa * math.cos(0.75 * math.pi)]], rtol=1e-5, atol=1e-6)
    psi = cur.double_gyre_stream(pts[:1], jnp.float32(1.0), _gyre())
    np.testing.assert_allclose(psi, [0.1 * 2.0 * math.sin(0.3125 * math.pi) * math.sin(0.25 * math.pi)],
                               rtol=1e-5)
    # At t = 0 the swing is 0 (a = 0): f = xi = 0.5, df = 1, the steady gyre:
    # u = -pi A sin(pi / 2) cos(pi / 4), v = pi A cos(pi / 2) sin(pi / 4) = 0.
    uv0 = cur.double_gyre_current(pts[:1], jnp.float32(0.0), _gyre())
    np.testing.assert_allclose(uv0, [[-pa * math.cos(0.25 * math.pi), 0.0]], rtol=1e-5, atol=1e-6)


def test_moving_eddy_centres_by_hand():
    c = cur.moving_eddy_centers(jnp.asarray([[1.0, 2.0], [5.0, 5.0]]), jnp.float32(4.0),
                                cur.MovingEddies(velocity=jnp.asarray([[0.5, 0.0], [-0.25, 1.0]])))
    np.testing.assert_allclose(c, [[3.0, 2.0], [4.0, 9.0]])


def test_bracket_by_hand():
    i, f = cur._bracket(jnp.asarray([-1.0, 0.0, 0.5, 1.0, 2.0, 6.0, 7.0]),
                        jnp.asarray([0.0, 1.0, 3.0, 6.0]))
    np.testing.assert_array_equal(i, [0, 0, 0, 1, 1, 2, 2])
    np.testing.assert_allclose(f, [0.0, 0.0, 0.5, 0.0, 0.5, 1.0, 1.0])


def test_bilinear_by_hand():
    c = jnp.asarray([[[1.0, 10.0], [2.0, 20.0], [3.0, 30.0], [4.0, 40.0]]])
    np.testing.assert_allclose(cur._bilinear(c, jnp.asarray([0.25]), jnp.asarray([0.5])),
                               [[2.25, 22.5]])
    np.testing.assert_allclose(cur._bilinear(c, jnp.asarray([1.0]), jnp.asarray([0.0])),
                               [[2.0, 20.0]])
    np.testing.assert_allclose(cur._bilinear(c, jnp.asarray([0.0]), jnp.asarray([1.0])),
                               [[3.0, 30.0]])


def _grid(frames=1):
    # Nodes x = 0, 1, 2 and y = 0, 2; u = i + 10 j at node (x_i, y_j), v = -u; frame k adds 100 k.
    u = np.asarray([[0.0, 1.0, 2.0], [10.0, 11.0, 12.0]], np.float32)
    uv = np.stack([np.stack([u + 100 * k, -(u + 100 * k)], -1) for k in range(frames)])
    return cur.GridCurrent(x=jnp.asarray([0.0, 1.0, 2.0]), y=jnp.asarray([0.0, 2.0]),
                           t=jnp.arange(frames, dtype=jnp.float32) * 10.0, uv=jnp.asarray(uv))


def test_grid_current_steady_by_hand():
    pts = jnp.asarray([[0.5, 1.0], [2.5, 3.0], [1.0, 0.0], [-1.0, 2.0], [1.5, 0.5]])
    uv = np.asarray(cur.grid_current(pts, 0.0, _grid()))
    # Centre of the first cell: the mean of 0, 1, 10, 11; past the far corner: node (2, 2);
    # exactly at a node; left of the grid at the top row: node (0, 2); (1.5, 0.5):
    # 0.75 (1.5) + 0.25 (11.5).
    np.testing.assert_allclose(uv[:, 0], [5.5, 12.0, 1.0, 10.0, 4.0], rtol=1e-6)
    np.testing.assert_allclose(uv[:, 1], -uv[:, 0])


def test_grid_current_linear_in_time():
    g = _grid(frames=2)
    pts = jnp.asarray([[0.5, 1.0], [1.0, 0.0]])
    steady = np.asarray(cur.grid_current(pts, 0.0, _grid()))
    for t, add in [(-5.0, 0.0), (0.0, 0.0), (2.5, 25.0), (7.5, 75.0), (10.0, 100.0), (20.0, 100.0)]:
        uv = np.asarray(cur.grid_current(pts, jnp.float32(t), g))
        np.testing.assert_allclose(uv[:, 0], steady[:, 0] + add, rtol=1e-6, err_msg=str(t))
        np.testing.assert_allclose(uv[:, 1], steady[:, 1] - add, rtol=1e-6, err_msg=str(t))


def test_grid_current_later_frames():
    # Three frames at t = 0, 10, 20: between the second and the third the field blends
    # frames 1 and 2 (+100 and +200), not frame 0.
    g = _grid(frames=3)
    pts = jnp.asarray([[0.5, 1.0], [1.0, 0.0]])
    steady = np.asarray(cur.grid_current(pts, 0.0, _grid()))
    for t, add in [(10.0, 100.0), (15.0, 150.0), (17.5, 175.0), (20.0, 200.0), (30.0, 200.0)]:
        uv = np.asarray(cur.grid_current(pts, jnp.float32(t), g))
        np.testing.assert_allclose(uv[:, 0], steady[:, 0] + add, rtol=1e-6, err_msg=str(t))


def test_grid_current_at_or_past_the_last_frame_is_that_frame_exactly():
    # Frames 3.0 then 0.1 everywhere: a + 1 * (b - a) rounds to 0.099999905 in float32, so
    # only taking b itself gives 0.1 at and after the later frame.
    uv = np.stack([np.full((2, 3, 2), 3.0, np.float32), np.full((2, 3, 2), 0.1, np.float32)])
    g = cur.GridCurrent(x=jnp.asarray([0.0, 1.0, 2.0]), y=jnp.asarray([0.0, 2.0]),
                        t=jnp.asarray([0.0, 10.0]), uv=jnp.asarray(uv))
    pts = jnp.asarray([[0.5, 1.0], [2.0, 2.0]])
    for t in (10.0, 25.0):
        np.testing.assert_array_equal(cur.grid_current(pts, jnp.float32(t), g),
                                      np.full((2, 2), np.float32(0.1)))


def test_time_varying_and_dispatch():
    base = paper_params()
    gyre = base.replace(current_model="double_gyre", current=_gyre())
    moving = base.replace(current_model="moving_eddies",
                          current=cur.MovingEddies(velocity=jnp.full((4, 2), 0.1)))
    assert not cur.is_time_varying(base)
    assert not cur.is_time_varying(base.replace(current_model="paper"))
    assert cur.is_time_varying(gyre) and cur.is_time_varying(moving)
    assert not cur.is_time_varying(base.replace(current_model="grid", current=_grid(1)))
    assert cur.is_time_varying(base.replace(current_model="grid", current=_grid(2)))

    pts = jnp.asarray([[1.0, 2.0], [7.0, 3.0]])
    sc = base.scenario
    close(
        cur.current_at(pts, base), cur.vortex_current(pts, sc.eddy_center, sc.eddy_strength,
                                                      base.core_radius))
    paper = base.replace(current_model="paper")
    close(
        cur.current_at(pts, paper), cur.paper_current(pts, sc.eddy_center, sc.eddy_coef,
                                                      base.core_radius))
    close(cur.current_at(pts, gyre, 3.0),
                                  cur.double_gyre_current(pts, jnp.float32(3.0), _gyre()))
    shifted = cur.moving_eddy_centers(sc.eddy_center, jnp.float32(5.0), moving.current)
    close(
        cur.current_at(pts, moving, 5.0),
        cur.vortex_current(pts, shifted, sc.eddy_strength, base.core_radius))
    grid = base.replace(current_model="grid", current=_grid(2))
    close(cur.current_at(pts, grid, 2.5),
                                  cur.grid_current(pts, jnp.float32(2.5), _grid(2)))
    # A steady grid needs no time.
    close(cur.current_at(pts, base.replace(current_model="grid",
                                                                   current=_grid(1))),
                                  cur.grid_current(pts, 0.0, _grid(1)))


def test_current_at_errors_name_the_problem():
    base = paper_params()
    pts = jnp.zeros((1, 2))
    with pytest.raises(ValueError, match="current_model must be one of"):
        cur.current_at(pts, base.replace(current_model="swirl"))
    with pytest.raises(ValueError, match="needs its parameters in EnvParams.current"):
        cur.current_at(pts, base.replace(current_model="double_gyre"))
    with pytest.raises(ValueError, match="changes with time: pass the episode time"):
        cur.current_at(pts, base.replace(current_model="double_gyre", current=_gyre()))
    with pytest.raises(ValueError, match="unsteady and gridded models, not 'vortex'"):
        cur.speed_bound(base)


def test_speed_bounds_by_hand():
    base = paper_params()
    # Region 10, scale 5: xi_max = 2, df <= 1 + 2 (0.25) max(1, 1) = 1.5:
    # bound = pi A sqrt(1 + 1.5^2). Scale 2: xi_max = 5, df <= 1 + 0.5 * 4 = 3.
    g5 = base.replace(current_model="double_gyre", current=_gyre(scale=5.0))
    np.testing.assert_allclose(cur.speed_bound(g5), math.pi * 0.1 * math.sqrt(3.25), rtol=1e-6)
    g2 = base.replace(current_model="double_gyre", current=_gyre(scale=2.0, eps=-0.25))
    np.testing.assert_allclose(cur.speed_bound(g2), math.pi * 0.1 * math.sqrt(10.0), rtol=1e-6)
    moving = base.replace(current_model="moving_eddies", core_radius=0.5,
                          current=cur.MovingEddies(velocity=jnp.zeros((4, 2))))
    total = float(np.abs(np.asarray(base.scenario.eddy_strength)).sum())
    # sum |G| peak / delta, delta = 0.5 (a core radius other than 1 tells / from *).
    np.testing.assert_allclose(cur.speed_bound(moving),
                               cur.VORTEX_PEAK_SPEED * total / 0.5, rtol=1e-6)
    # Grid: the largest node speed, |(12 + 100, -(12 + 100))| in the second frame.
    grid = base.replace(current_model="grid", current=_grid(2))
    np.testing.assert_allclose(cur.speed_bound(grid), 112.0 * math.sqrt(2.0), rtol=1e-6)


def test_episode_time_is_steps_times_dt():
    base = paper_params().replace(dt=0.5)
    _, state = reset(None, base)
    assert isinstance(state, EnvState)
    t = cur.episode_time(state.replace(t=jnp.int32(7)), base)
    assert t.dtype == jnp.float32 and float(t) == 3.5
