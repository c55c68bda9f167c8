"""Current models beyond the steady eddies: the double gyre, moving eddies and NetCDF grids.

Kept small (coarse grids except where resolution is the point, few steps, one jitted replay per
params structure shared by module fixtures) so the whole module stays well under a minute.
"""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

xr = pytest.importorskip("xarray")

from apaa_jax.cli import make_current_file  # noqa: E402
from apaa_jax.env import (  # noqa: E402
    ScenarioError,
    load_scenario,
    paper_params,
    params_from_dict,
    params_to_dict,
    reset,
    save_scenario,
    step,
)
from apaa_jax.env.current import (  # noqa: E402
    DoubleGyre,
    MovingEddies,
    current_at,
    double_gyre_stream,
    episode_time,
    speed_bound,
    vortex_current,
)
from apaa_jax.env.current_io import EARTH_RADIUS, GridLandWarning  # noqa: E402
from apaa_jax.env.extras import MissingExtra  # noqa: E402
from apaa_jax.env.scenarios import random_params_like  # noqa: E402
from apaa_jax.play.rollout import replay  # noqa: E402
from tests.trees import CROSS_PROGRAM_ATOL, CROSS_PROGRAM_RTOL  # noqa: E402

CURRENT = jax.jit(current_at)
"""One jitted field evaluation for the tests (a compile per params structure, not per op)."""

FINE_H = 0.05
"""Node spacing [m] of the grid sampled from the paper's eddies (201 x 201 nodes)."""


def paper_dict(**current) -> dict:
    d = params_to_dict(paper_params())
    if current:
        d["current"] = current
    return d


def write(path, data_vars, coords, attrs=None):
    xr.Dataset(data_vars, coords=coords, attrs=attrs or {}).to_netcdf(path)
    return str(path)


def make_file(tmp_path, name, *argv):
    out = tmp_path / name
    assert make_current_file.main([*argv, "--out", str(out)]) == 0
    return str(out)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("currents")
    return {
        "fine": make_file(d, "fine.nc", "--field", "eddies", "--resolution", str(FINE_H),
                          "--margin", "0"),
        "coarse": make_file(d, "coarse.nc", "--field", "eddies", "--resolution", "0.5"),
        "frames": make_file(d, "frames.nc", "--field", "eddies", "--resolution", "0.5",
                            "--frames", "--frame-dt", "10", "--duration", "100"),
        "dir": d,
    }


@pytest.fixture(scope="module")
def jit_replay():
    return jax.jit(replay)


# ------------------------------------------------------------------ grid vs analytic eddies


def _second_derivative_bound(params) -> float:
    """max over the region of |d2c/dx2| + |d2c/dy2| over both components (sampled densely,
    plus 10 %): the constant of the bilinear error bound."""
    sc = params.scenario
    field = lambda p: vortex_current(p[None], sc.eddy_center, sc.eddy_strength, 1.0)[0]  # noqa: E731
    hess = jax.jit(jax.vmap(jax.hessian(field)))  # (P, 2 comps, 2, 2)
    xs = np.linspace(0.0, float(params.region), 241, dtype=np.float32)
    pts = np.stack(np.meshgrid(xs, xs), -1).reshape(-1, 2)
    h = np.asarray(hess(jnp.asarray(pts)))
    return 1.1 * float(np.max(np.abs(h[:, :, 0, 0]) + np.abs(h[:, :, 1, 1])))


def _error_bound(params, traj, s0, eps):
    """First-order bound on each entity's position error after every step: the error grows by
    ``||D (I + dt J)||`` (``J`` the field's Jacobian at the analytic position, ``D`` the clip to
    the region) and gains ``dt eps`` per step while the entity moves with the current."""
    sc = params.scenario
    field = lambda p: vortex_current(p[None], sc.eddy_center, sc.eddy_strength, 1.0)[0]  # noqa: E731
    jac = jax.jit(jax.vmap(jax.jacfwd(field)))
    dt, L = float(params.dt), float(params.region)
    n_u = sc.num_auvs
    pos = np.concatenate([np.asarray(s0.auv_pos), np.asarray(s0.target_pos)])[None]
    pos = np.concatenate([pos, np.concatenate([np.asarray(traj.state.auv_pos),
                                               np.asarray(traj.state.target_pos)], 1)])
    open_ = np.concatenate([np.ones((pos.shape[0], n_u), bool), np.concatenate(
        [np.ones((1, sc.num_targets), bool),
         ~np.asarray(traj.state.completed) & (np.asarray(traj.state.target_weight) > 0)])], 1)
    err = np.zeros(pos.shape[1])
    out = []
    n_valid = int(np.sum(np.asarray(traj.valid)))  # a finished episode no longer moves
    for k in range(pos.shape[0] - 1):
        if k >= n_valid:
            out.append(err.copy())
            continue
        J = np.asarray(jac(jnp.asarray(pos[k])))
        inside = ((pos[k + 1] > 0) & (pos[k + 1] < L)).astype(np.float64)  # (N, 2)
        M = inside[:, :, None] * (np.eye(2)[None] + dt * J)
        grow = np.linalg.norm(M, ord=2, axis=(1, 2))
        err = np.where(open_[k], grow * err + dt * eps, err)
        out.append(err.copy())
    return np.asarray(out)  # (T, N_u + N_m)


@pytest.fixture(scope="module")
def eddy_pair(files):
    analytic = paper_params()
    grid = params_from_dict(paper_dict(model="grid", path=files["fine"]))
    return analytic, grid


def _compare_replays(analytic, grid, actions, jit_replay, eps):
    s0, sf_a, tr_a = jit_replay(analytic, actions)
    _, sf_g, tr_g = jit_replay(grid, actions)
    bound = _error_bound(analytic, tr_a, s0, eps)
    got = np.concatenate([np.asarray(tr_g.state.auv_pos), np.asarray(tr_g.state.target_pos)], 1)
    want = np.concatenate([np.asarray(tr_a.state.auv_pos), np.asarray(tr_a.state.target_pos)], 1)
    dev = np.linalg.norm(got - want, axis=-1)
    valid = np.asarray(tr_a.valid)
    np.testing.assert_array_equal(np.asarray(tr_g.valid), valid)
    tol = 2.0 * bound + 1e-5  # factor 2: first order only; 1e-5: float32 rounding
    assert np.all(dev[valid] <= tol[valid]), float(np.max(dev[valid] / tol[valid]))
    # The same salvages, at the same steps, by the same AUVs.
    np.testing.assert_array_equal(np.asarray(tr_g.state.completed), np.asarray(tr_a.state.completed))
    np.testing.assert_array_equal(np.asarray(tr_g.state.salvages), np.asarray(tr_a.state.salvages))
    assert int(sf_g.metrics.salvaged) == int(sf_a.metrics.salvaged)
    return dev[valid], tol[valid], int(sf_a.metrics.salvaged)


GREEDY_ACTIONS = [
    [2, 6, 11], [7, 8, 0], [7, 9, 0], [7, 0, 0], [8, 0, 0], [16, 0, 0], [2, 0, 0], [3, 0, 0],
    [3, 14, 0], [4, 0, 0], [4, 12, 0], [3, 14, 0], [4, 12, 0], [11, 14, 0], [3, 12, 0],
    [3, 0, 0], [11, 14, 14], [0, 0, 12],
]
"""The greedy policy's episode on the paper scenario under the analytic eddies (rollout seed 0):
it salvages all five targets in 18 steps. Padded with stays to ``max_steps`` rows, so every
replay of this module is one compiled program per params structure."""


@pytest.fixture(scope="module")
def eddy_eps(eddy_pair):
    """Bilinear interpolation error bound of the fine grid: per component
    ``h^2 / 8 (max |c_xx| + max |c_yy|)``, times sqrt(2) for the vector."""
    return math.sqrt(2.0) * FINE_H**2 / 8.0 * _second_derivative_bound(eddy_pair[0])


def _padded(rows, n=100):
    return jnp.asarray(rows + [[0, 0, 0]] * (n - len(rows)), jnp.int32)


def test_fine_grid_of_the_eddies_reproduces_greedy_episode(eddy_pair, jit_replay, eddy_eps):
    analytic, grid = eddy_pair
    dev, tol, salvaged = _compare_replays(analytic, grid, _padded(GREEDY_ACTIONS), jit_replay,
                                          eddy_eps)
    assert salvaged == 5  # the replay exercises salvages, not only drift
    assert 0.0 < np.max(dev) < 0.05  # a different field than the analytic one, and close to it


@settings(max_examples=4, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1))
def test_fine_grid_of_the_eddies_reproduces_random_actions(eddy_pair, jit_replay, eddy_eps, seed):
    analytic, grid = eddy_pair
    actions = jax.random.randint(jax.random.PRNGKey(seed), (analytic.max_steps, 3), 0, 17)
    _compare_replays(analytic, grid, actions, jit_replay, eddy_eps)


def test_grid_reproduces_its_nodes_and_holds_edges(files):
    p = params_from_dict(paper_dict(model="grid", path=files["coarse"]))
    g = p.current
    nodes = np.stack(np.meshgrid(np.asarray(g.x), np.asarray(g.y)), -1).reshape(-1, 2)
    # Exact by construction: at a node the fractions are 0 (or 1), so the blend is the node's
    # value itself; far and edge points clip to the same cell and fraction in one program.
    np.testing.assert_array_equal(np.asarray(CURRENT(jnp.asarray(nodes), p)),
                                  np.asarray(g.uv[0]).reshape(-1, 2))
    # Outside the grid the edge value is held.
    far = jnp.asarray([[-50.0, 3.0], [float(g.x[-1]) + 7.0, 3.0]])
    edge = jnp.asarray([[float(g.x[0]), 3.0], [float(g.x[-1]), 3.0]])
    np.testing.assert_array_equal(np.asarray(CURRENT(far, p)), np.asarray(CURRENT(edge, p)))


def test_time_axis_of_identical_frames_equals_static_grid(files):
    static = params_from_dict(paper_dict(model="grid", path=files["coarse"]))
    framed = params_from_dict(paper_dict(model="grid", path=files["frames"]))
    assert framed.current.uv.shape[0] == 11 and static.current.uv.shape[0] == 1
    # The env reads the field only through current_at, at the episode's times t * dt: equal
    # values there (at any point) make the same episodes. Within float32 rounding, not bit
    # for bit: the framed and the steady grid are two programs (one gathers and blends two
    # frames), which XLA may fuse and contract into multiply-adds differently.
    pts = jnp.asarray(np.random.default_rng(0).uniform(-1, 11, (64, 2)), jnp.float32)
    f = CURRENT
    for t in (0.0, 1.0, 3.7, 10.0, 55.5, 99.0, 100.0, 250.0):
        np.testing.assert_allclose(np.asarray(f(pts, framed, t)), np.asarray(f(pts, static, t)),
                                   rtol=CROSS_PROGRAM_RTOL, atol=CROSS_PROGRAM_ATOL,
                                   err_msg=f"t = {t}")


def test_time_interpolation_is_linear_between_frames(tmp_path):
    x = np.linspace(-1.0, 11.0, 4)
    u = np.stack([np.full((4, 4), 1.0), np.full((4, 4), 3.0), np.full((4, 4), -1.0)])
    path = write(tmp_path / "t.nc", {"u": (("time", "y", "x"), u), "v": (("time", "y", "x"), -u)},
                 {"time": [0.0, 10.0, 30.0], "y": x, "x": x})
    p = params_from_dict(paper_dict(model="grid", path=path))
    pt = jnp.asarray([[5.0, 5.0]])
    # t = 2.5: 1 + 0.25 (3 - 1); t = 20: 3 + 0.5 (-1 - 3); before and after: held.
    for t, want in ((2.5, 1.5), (20.0, 1.0), (-5.0, 1.0), (99.0, -1.0)):
        np.testing.assert_allclose(np.asarray(CURRENT(pt, p, t))[0], [want, -want], rtol=1e-6)
    with pytest.raises(ValueError, match="pass the episode time"):
        CURRENT(pt, p)


# ------------------------------------------------------------------ analytic unsteady flows

GYRE = DoubleGyre(amplitude=np.float32(0.1), epsilon=np.float32(0.25),
                  omega=np.float32(2 * math.pi / 10), scale=np.float32(5.0))


def test_double_gyre_hand_values():
    p = paper_params(current_model="double_gyre", current=GYRE)
    # A = 0.1, eps = 0.25, omega = 2 pi / 10, scale = 5: xi = x / 5, eta = y / 5,
    # a = eps sin(omega t), b = 1 - 2a, f = a xi^2 + b xi.
    cases = [
        # t = 0: a = 0, f = xi = 0.5, eta = 0.25: u = -0.1 pi sin(pi/2) cos(pi/4), v = 0.
        ((2.5, 1.25), 0.0, (-0.1 * math.pi * math.sqrt(0.5), 0.0)),
        # t = 2.5: sin = 1, a = 0.25, b = 0.5, xi = 1: f = 0.75, df/dxi = 1, eta = 0.5:
        # u = 0, v = 0.1 pi cos(0.75 pi) = -0.1 pi sqrt(1/2).
        ((5.0, 2.5), 2.5, (0.0, -0.1 * math.pi * math.sqrt(0.5))),
        # t = 7.5: sin = -1, a = -0.25, b = 1.5, xi = 1.5: f = 1.6875, df/dxi = 0.75,
        # eta = 0.75: u = -0.1 pi sin(1.6875 pi) cos(0.75 pi) = -0.184706,
        # v = 0.1 pi cos(1.6875 pi) sin(0.75 pi) 0.75 = 0.092563.
        ((7.5, 3.75), 7.5, (-0.184706, 0.092563)),
        # The upper half (eta in [1, 2]) is the mirror pair: eta = 1.2, t = 1, xi = 0.2:
        # a = 0.146946, f = 0.147099, df/dxi = 0.764886 -> (0.113318, -0.126427).
        ((1.0, 6.0), 1.0, (0.113318, -0.126427)),
    ]
    for xy, t, want in cases:
        got = np.asarray(CURRENT(jnp.asarray([xy], jnp.float32), p, t))[0]
        np.testing.assert_allclose(got, want, atol=2e-6)


@settings(max_examples=30, deadline=None, derandomize=True)
@given(x=st.floats(0, 10), y=st.floats(0, 10), t=st.floats(0, 100))
def test_double_gyre_is_the_curl_of_its_stream_function(x, y, t):
    u, v, dpsi_dx, dpsi_dy = (float(a) for a in _gyre_check(jnp.float32(x), jnp.float32(y),
                                                            jnp.float32(t)))
    assert u == pytest.approx(-dpsi_dy, abs=2e-6)
    assert v == pytest.approx(dpsi_dx, abs=2e-6)


@jax.jit
def _gyre_check(x, y, t):
    psi = lambda q: double_gyre_stream(q[None], t, GYRE)[0]  # noqa: E731
    q = jnp.stack([x, y])
    g = jax.grad(psi)(q)
    u, v = current_at(q[None], paper_params(current_model="double_gyre", current=GYRE), t)[0]
    return u, v, g[0], g[1]


def test_double_gyre_stream_function_conserved_along_frozen_time_path():
    t0 = jnp.float32(3.0)  # the separatrix is displaced: a genuinely time-dependent snapshot
    h, n = 0.05, 800

    def vel(q):
        return current_at(q[None], paper_params(current_model="double_gyre", current=GYRE), t0)[0]

    def rk4(q, _):
        k1 = vel(q)
        k2 = vel(q + 0.5 * h * k1)
        k3 = vel(q + 0.5 * h * k2)
        k4 = vel(q + h * k3)
        q = q + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return q, q

    q0 = jnp.asarray([3.0, 1.5], jnp.float32)
    _, path = jax.jit(lambda q: jax.lax.scan(rk4, q, None, length=n))(q0)
    psi = np.asarray(double_gyre_stream(path, t0, GYRE))
    psi0 = float(double_gyre_stream(q0[None], t0, GYRE)[0])
    travelled = float(np.sum(np.linalg.norm(np.diff(np.asarray(path), axis=0), axis=1)))
    assert travelled > 6.0  # the particle really goes round the gyre (about one lap)
    assert abs(psi0) > 0.2  # away from the separatrices and walls (|psi| <= A scale = 0.5)
    np.testing.assert_allclose(psi, psi0, rtol=2e-4)


def test_moving_eddies_are_the_vortex_field_of_drifted_centres():
    sc = paper_params().scenario
    vel = np.asarray([[0.1, 0.0], [0.0, -0.05], [0.02, 0.02], [-0.1, 0.1]], np.float32)
    p = paper_params(current_model="moving_eddies", current=MovingEddies(velocity=vel))
    pts = jnp.asarray(np.random.default_rng(2).uniform(0, 10, (16, 2)), jnp.float32)
    vortex = jax.jit(vortex_current)
    for t in (0.0, 12.5, 80.0):
        want = vortex(pts, np.asarray(sc.eddy_center) + t * vel, sc.eddy_strength, 1.0)
        np.testing.assert_allclose(np.asarray(CURRENT(pts, p, t)), np.asarray(want), atol=1e-6)
    # At t = 0 the steady eddies: another program (the steady field has no centre update),
    # so equal within float32 rounding rather than bit for bit.
    np.testing.assert_allclose(np.asarray(CURRENT(pts, p, 0.0)),
                               np.asarray(CURRENT(pts, paper_params())),
                               rtol=CROSS_PROGRAM_RTOL, atol=CROSS_PROGRAM_ATOL)


def test_speed_bounds_hold():
    pts = jnp.asarray(np.random.default_rng(3).uniform(0, 10, (4000, 2)), jnp.float32)
    vel = np.full((4, 2), 0.05, np.float32)
    for p in (paper_params(current_model="double_gyre", current=GYRE),
              paper_params(current_model="moving_eddies", current=MovingEddies(velocity=vel))):
        b = float(speed_bound(p))
        for t in (0.0, 2.5, 7.5, 40.0):
            assert float(jnp.max(jnp.linalg.norm(CURRENT(pts, p, t), axis=-1))) <= b


def test_gyre_scenarios_vmap_and_steps_read_the_field_at_the_episode_time(files):
    amps = (0.0, 0.1, 0.2)
    batch = jax.tree.map(lambda *a: jnp.stack(a), *[
        params_from_dict(paper_dict(model="double_gyre", A=a)) for a in amps])

    def run(p):
        def body(s, _):
            obs, s2, _, _, _ = step(None, s, jnp.zeros(3, jnp.int32), p)
            c_before = current_at(s.auv_pos, p, episode_time(s, p))
            c_after = current_at(s2.auv_pos, p, episode_time(s2, p))
            return s2, (s.auv_pos, s2.auv_pos, obs[:, -2:], c_before, c_after, episode_time(s2, p))
        return jax.lax.scan(body, reset(None, p)[1], None, length=3)[1]

    before, after, obs_cur, c_before, c_after, t = (np.asarray(a) for a in jax.jit(jax.vmap(run))(batch))
    np.testing.assert_array_equal(t, [[1.0, 2.0, 3.0]] * 3)
    # Eq. 6 with the field at the step's own time t * dt; the observation shows the field at
    # the new time.
    np.testing.assert_allclose(after, np.clip(before + 1.0 * c_before, 0.0, 10.0), atol=1e-6)
    np.testing.assert_allclose(obs_cur, c_after, atol=1e-6)
    np.testing.assert_array_equal(after[0, 0], np.asarray(paper_params().scenario.auv_pos))
    assert not np.allclose(after[1], after[2]) and not np.allclose(c_before[1, 0], c_before[1, 2])
    # Random scenarios around a gridded template keep its field.
    grid = params_from_dict(paper_dict(model="grid", path=files["coarse"]))
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    rnd = jax.jit(jax.vmap(lambda k: random_params_like(grid, k)))(keys)
    assert rnd.current_model == "grid" and rnd.current.uv.shape[0] == 2
    np.testing.assert_array_equal(np.asarray(rnd.current.uv[1]), np.asarray(grid.current.uv))


# ------------------------------------------------------------------ files: lon/lat, depth, land


def _lonlat_file(tmp_path, name, lat_descending=False, lon_base=10.0):
    k = np.arange(-1, 11)
    lon = lon_base + k * 1e-4
    lat = 60.0 + k * 1e-4
    u = np.broadcast_to(np.arange(12.0)[None, :], (12, 12)).copy()  # u = lon index + 1
    v = np.broadcast_to(np.arange(12.0)[:, None], (12, 12)).copy()  # v = lat index + 1
    if lat_descending:
        lat, u, v = lat[::-1], u[::-1], v[::-1]
    return write(tmp_path / name, {"water_u": (("lat", "lon"), u, {"units": "m/s"}),
                                   "water_v": (("lat", "lon"), v, {"units": "m/s"})},
                 {"lat": lat, "lon": lon})


@pytest.mark.parametrize("variant", ["plain", "lat_descending", "lon_0_360"])
def test_lonlat_grid_maps_to_expected_metres(tmp_path, variant):
    # 1e-4 degrees of latitude: 6371000 m * pi / 180 * 1e-4 = 11.119493 m; of longitude at
    # 60 N: half that, 5.559746 m. The origin node (10, 60) is x = y = 0.
    # lon_0_360: the file counts 350..360 E, the origin is given as -10 (the same meridian).
    west = variant == "lon_0_360"
    path = _lonlat_file(tmp_path, f"{variant}.nc", lat_descending=variant == "lat_descending",
                        lon_base=350.0 if west else 10.0)
    p = params_from_dict(paper_dict(model="grid", path=path, origin=[-10.0 if west else 10.0, 60.0]))
    g = p.current
    # Kept: the last node at or below 0 to the first at or above the region side (10 m).
    np.testing.assert_allclose(np.asarray(g.x), [0.0, 5.559746, 11.119493], atol=2e-5)
    np.testing.assert_allclose(np.asarray(g.y), [0.0, 11.119493], atol=2e-5)
    assert abs(EARTH_RADIUS * math.pi / 180 * 1e-4 - 11.119493) < 1e-6
    # Halfway between the first two lon nodes: u = 1.5 (u is lon index + 1 = 1, 2, ...).
    got = np.asarray(CURRENT(jnp.asarray([[5.559746 / 2, 11.119493 / 4]]), p))[0]
    np.testing.assert_allclose(got, [1.5, 1.25], atol=1e-5)


def test_depth_index_time_dates_and_copernicus_names(tmp_path):
    path = make_file(tmp_path, "cmems.nc", "--field", "eddies", "--resolution", "1.0",
                     "--frames", "--frame-dt", "50", "--duration", "100", "--depth", "2",
                     "--lonlat", "5.0", "43.0", "--names", "copernicus",
                     "--start", "2024-03-01T12:00:00")
    ds = xr.open_dataset(path)
    assert set(ds.data_vars) == {"uo", "vo"} and np.issubdtype(ds.time.dtype, np.datetime64)
    ds.close()
    base = dict(model="grid", path=path, origin=[5.0, 43.0])
    top = params_from_dict(paper_dict(**base, start="2024-03-01T12:00:00"))
    deep = params_from_dict(paper_dict(**base, start="2024-03-01T12:00:00", depth_index=1))
    np.testing.assert_allclose(np.asarray(top.current.t), [0.0, 50.0, 100.0])
    np.testing.assert_allclose(np.asarray(deep.current.uv), 0.5 * np.asarray(top.current.uv), rtol=1e-6)
    # Starting 50 s into the file shifts the time axis.
    later = params_from_dict(paper_dict(**base, start="2024-03-01T12:00:50"))
    np.testing.assert_allclose(np.asarray(later.current.t), [-50.0, 0.0, 50.0])
    # The sampled paper eddies come back (1 m nodes: bilinear error up to ~0.12 m/s at a core).
    pts = jnp.asarray(np.random.default_rng(4).uniform(0, 10, (32, 2)), jnp.float32)
    np.testing.assert_allclose(np.asarray(CURRENT(pts, top, 20.0)),
                               np.asarray(CURRENT(pts, paper_params())), atol=0.25)


def test_land_cells_are_zero_and_reported_once(tmp_path):
    x = np.linspace(0.0, 10.0, 5)
    u = np.ones((5, 5))
    u[0, 0] = np.nan
    v = np.ones((5, 5))
    v[4, 4] = np.nan
    path = write(tmp_path / "land.nc", {"u": (("y", "x"), u), "v": (("y", "x"), v)}, {"y": x, "x": x})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        p = params_from_dict(paper_dict(model="grid", path=path))
    land = [w for w in caught if issubclass(w.category, GridLandWarning)]
    assert len(land) == 1 and "2 of 25 cells" in str(land[0].message)
    np.testing.assert_array_equal(np.asarray(CURRENT(jnp.asarray([[0.0, 0.0], [10.0, 10.0],
                                                                     [5.0, 5.0]]), p)),
                                  [[0.0, 0.0], [0.0, 0.0], [1.0, 1.0]])


def test_scenarios_with_currents_round_trip(tmp_path, files):
    sub = tmp_path / "elsewhere"
    sub.mkdir()
    for current in ({"model": "grid", "path": files["coarse"]},
                    {"model": "double_gyre", "A": 0.2, "epsilon": 0.1, "omega": 0.5, "scale": 4.0},
                    {"model": "moving_eddies", "velocity": [0.1, -0.2]}):
        p = params_from_dict(paper_dict(**current))
        save_scenario(sub / "s.json", p)
        written = json.loads((sub / "s.json").read_text())
        assert "current_model" not in written and written["current"]["model"] == current["model"]
        if current["model"] == "grid":
            assert not written["current"]["path"].startswith("/")  # relative to the file
        q = load_scenario(sub / "s.json")
        assert q.current_model == p.current_model
        for a, b in zip(jax.tree.leaves(p.current), jax.tree.leaves(q.current)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # No "current" object: today's eddies, and the file is written exactly as before.
    assert "current" not in params_to_dict(params_from_dict(paper_dict(model="vortex")))
    d = paper_dict(model="paper")
    del d["current_model"]
    assert params_from_dict(d).current_model == "paper"


# ------------------------------------------------------------------ validation


@pytest.fixture(scope="module")
def bad_files(files):
    d = files["dir"]
    x = np.linspace(-1.0, 11.0, 7)
    one = np.ones((7, 7))
    out = {}
    out["text"] = str(d / "not_netcdf.nc")
    (d / "not_netcdf.nc").write_text("hello")
    out["nonmono"] = write(d / "nonmono.nc", {"u": (("y", "x"), one), "v": (("y", "x"), one)},
                           {"y": x, "x": x[[0, 1, 3, 2, 4, 5, 6]]})
    out["small"] = write(d / "small.nc", {"u": (("y", "x"), one), "v": (("y", "x"), one)},
                         {"y": x, "x": x / 2})
    out["shapes"] = write(d / "shapes.nc", {"u": (("y", "x"), one),
                                            "v": (("time", "y", "x"), one[None])},
                          {"y": x, "x": x, "time": [0.0]})
    out["names"] = write(d / "names.nc", {"east": (("y", "x"), one), "north": (("y", "x"), one)},
                         {"y": x, "x": x})
    out["dims"] = write(d / "dims.nc", {"u": (("band", "y", "x"), one[None]),
                                        "v": (("band", "y", "x"), one[None])},
                        {"y": x, "x": x, "band": [1]})
    out["mixed"] = write(d / "mixed.nc", {"u": (("lat", "x"), one), "v": (("lat", "x"), one)},
                         {"lat": x, "x": x})
    out["units"] = write(d / "units.nc", {"u": (("y", "x"), one, {"units": "knots"}),
                                          "v": (("y", "x"), one, {"units": "knots"})},
                         {"y": x, "x": x})
    out["time_back"] = write(d / "time_back.nc", {"u": (("time", "y", "x"), np.stack([one] * 3)),
                                                  "v": (("time", "y", "x"), np.stack([one] * 3))},
                             {"time": [0.0, 20.0, 10.0], "y": x, "x": x})
    out["late"] = write(d / "late.nc", {"u": (("time", "y", "x"), np.stack([one] * 2)),
                                        "v": (("time", "y", "x"), np.stack([one] * 2))},
                        {"time": [100.0, 200.0], "y": x, "x": x})
    out["dates"] = write(d / "dates.nc", {"u": (("time", "y", "x"), np.stack([one] * 2)),
                                          "v": (("time", "y", "x"), np.stack([one] * 2))},
                         {"time": np.array(["2024-01-01T00", "2024-01-01T01"], "datetime64[ns]"),
                          "y": x, "x": x})
    out["depth"] = write(d / "depth.nc", {"u": (("depth", "y", "x"), np.stack([one] * 2)),
                                          "v": (("depth", "y", "x"), np.stack([one] * 2))},
                         {"depth": [0.0, 5.0], "y": x, "x": x})
    out["lonlat"] = _lonlat_file(d, "ll.nc")
    out["two_times"] = write(d / "two_times.nc", {"u": (("t", "time", "y", "x"), one[None, None]),
                                                  "v": (("t", "time", "y", "x"), one[None, None])},
                             {"t": [0.0], "time": [0.0], "y": x, "x": x})
    out["no_y"] = write(d / "no_y.nc", {"u": (("y", "x"), one), "v": (("y", "x"), one)}, {"x": x})
    out["nan_x"] = write(d / "nan_x.nc", {"u": (("y", "x"), one), "v": (("y", "x"), one)},
                         {"y": x, "x": np.where(np.arange(7) == 3, np.nan, x)})
    out["short_y"] = write(d / "short_y.nc", {"u": (("y", "x"), one), "v": (("y", "x"), one)},
                           {"y": x / 2, "x": x})
    out["text_time"] = write(d / "text_time.nc",
                             {"u": (("time", "y", "x"), np.stack([one] * 2)),
                              "v": (("time", "y", "x"), np.stack([one] * 2))},
                             {"time": np.array(["day 1", "day 2"], object), "y": x, "x": x})
    inf = one.copy()
    inf[3, 3] = np.inf  # the node (5, 5), inside the region
    out["inf"] = write(d / "inf.nc", {"u": (("y", "x"), inf), "v": (("y", "x"), one)},
                       {"y": x, "x": x})
    out["inf_v"] = write(d / "inf_v.nc", {"u": (("y", "x"), one), "v": (("y", "x"), -inf)},
                         {"y": x, "x": x})
    return out


def _bad(files, bad_files):
    g = lambda **kw: {"model": "grid", **kw}  # noqa: E731
    return {
        "missing file": (g(path="does/not/exist.nc"), "'current.path' names no file"),
        "not netcdf": (g(path=bad_files["text"]), "cannot be read as NetCDF"),
        "missing variable": (g(path=files["coarse"], u="uo", v="vo"), "names variable 'uo'"),
        "no default names": (g(path=bad_files["names"]), "holds none of the pairs uo/vo"),
        "u without v": (g(path=bad_files["names"], u="east"), "'current.v' is missing"),
        "v without u": (g(path=bad_files["names"], v="north"), "'current.u' is missing"),
        "non-monotonic": (g(path=bad_files["nonmono"]), "'x' is not monotonic"),
        "not covering": (g(path=bad_files["small"]), "does not cover the region"),
        "not covering north": (g(path=bad_files["short_y"]), "does not cover the region"),
        "no coordinate values": (g(path=bad_files["no_y"]), "without coordinate values"),
        "nan coordinate": (g(path=bad_files["nan_x"]), "holds NaN or infinite values"),
        "two time dimensions": (g(path=bad_files["two_times"]), "has two time dimensions"),
        "text time axis": (g(path=bad_files["text_time"]), "time axis has values of type"),
        "infinite velocity": (g(path=bad_files["inf"]), "'current.u' holds infinite values"),
        "infinite v only": (g(path=bad_files["inf_v"]), "'current.v' holds infinite values"),
        "mismatched shapes": (g(path=bad_files["shapes"]), "they must match"),
        "unknown dimension": (g(path=bad_files["dims"]), "has dimension 'band'"),
        "metres and degrees": (g(path=bad_files["mixed"]), "dimensions x and y (metres) or lon"),
        "units": (g(path=bad_files["units"]), "has units 'knots'"),
        "time not increasing": (g(path=bad_files["time_back"]), "does not strictly increase"),
        "start outside time": (g(path=bad_files["late"]), "outside the file's time axis"),
        "dates without start": (g(path=bad_files["dates"]), "'current.start' is missing"),
        "bad start": (g(path=bad_files["dates"], start="yesterday"), "ISO date-time"),
        "start not a string": (g(path=bad_files["dates"], start=5), "ISO date-time"),
        "start after the frames": (g(path=bad_files["dates"], start="2024-01-01T03:00:00"),
                                   "outside the file's time axis"),
        "start for seconds": (g(path=bad_files["late"], start="2024-01-01"), "only for a time axis of dates"),
        "start without time": (g(path=files["coarse"], start="2024-01-01"), "no time axis"),
        "depth index range": (g(path=bad_files["depth"], depth_index=2), "must be in 0..1"),
        "depth index type": (g(path=bad_files["depth"], depth_index=True), "integer >= 0"),
        "depth without axis": (g(path=files["coarse"], depth_index=0), "has no depth dimension"),
        "lonlat without origin": (g(path=bad_files["lonlat"]), "'current.origin' is missing"),
        "origin for metres": (g(path=files["coarse"], origin=[0, 0]), "only for lon/lat grids"),
        "origin at pole": (g(path=bad_files["lonlat"], origin=[10, 95]), "latitude must be in"),
        "origin shape": (g(path=bad_files["lonlat"], origin=[10]), "[lon0, lat0]"),
        "grid path type": (g(path=3), "must be the path of a NetCDF file"),
        "grid unknown key": (g(path=files["coarse"], scale=2), "'current.scale' is not a parameter"),
        "bad model": ({"model": "hurricane"}, "'current.model' must be one of"),
        "no model": ({"A": 1.0}, "'current.model' must be one of"),
        "not an object": ("grid", "'current' must be an object"),
        "gyre scale": ({"model": "double_gyre", "scale": -1.0}, "'current.scale' must be > 0"),
        "gyre epsilon": ({"model": "double_gyre", "epsilon": -0.1}, "'current.epsilon' must be >= 0"),
        "gyre A type": ({"model": "double_gyre", "A": "big"}, "'current.A' must be a finite number"),
        "gyre A nan": ({"model": "double_gyre", "A": float("nan")}, "'current.A' must be a finite"),
        "gyre unknown key": ({"model": "double_gyre", "B": 1.0}, "'current.B' is not a parameter"),
        "eddies no velocity": ({"model": "moving_eddies"}, "'current.velocity' is missing"),
        "eddies count": ({"model": "moving_eddies", "velocity": [[0, 0]]}, "one [vx, vy] per eddy (4)"),
        "eddies element": ({"model": "moving_eddies", "velocity": [0, "x"]}, "'current.velocity[1]'"),
        "eddies pair": ({"model": "moving_eddies", "velocity": [1, 2, 3]}, "list of 2 numbers"),
    }


BAD_CASES = list(_bad({"coarse": "", "dir": ""}, {k: "" for k in (
    "text", "names", "nonmono", "small", "shapes", "dims", "mixed", "units", "time_back", "late",
    "dates", "depth", "lonlat", "two_times", "no_y", "nan_x", "short_y", "text_time", "inf", "inf_v")}))


@pytest.mark.parametrize("case", BAD_CASES)
def test_every_bad_current_is_a_scenario_error(files, bad_files, case):
    current, message = _bad(files, bad_files)[case]
    with pytest.raises(ScenarioError, match=None) as err:
        params_from_dict(paper_dict(**current) if isinstance(current, dict)
                         else dict(paper_dict(), current=current))
    assert message in str(err.value), str(err.value)


# The whole message of each bad current: the field it names and the rule, word for word (a
# fragment would let a message naming the wrong field, or saying less, pass).
BAD_MESSAGES = {
    'missing variable':
        "scenario field 'current.u' names variable 'uo', which the file does not hold (variables: u, v)",
    'no default names':
        "scenario field 'current.u' is not given and the file holds none of the pairs uo/vo, water_u/water_v, u/v (variables: east, north); name them with 'u' and 'v'",
    'u without v':
        "scenario field 'current.v' is missing: give both 'u' and 'v' or neither",
    'v without u':
        "scenario field 'current.u' is missing: give both 'u' and 'v' or neither",
    'non-monotonic':
        "scenario field 'current.path' names a file whose coordinate 'x' is not monotonic (it must strictly increase or strictly decrease)",
    'not covering':
        "scenario field 'current.path' names a grid that does not cover the region: 'x' spans x in [-0.5, 5.5] m, the region is [0, 10] m",
    'not covering north':
        "scenario field 'current.path' names a grid that does not cover the region: 'y' spans y in [-0.5, 5.5] m, the region is [0, 10] m",
    'no coordinate values':
        "scenario field 'current.path' names a file without coordinate values for dimension 'y' (north)",
    'nan coordinate':
        "scenario field 'current.path' names a file whose coordinate 'x' holds NaN or infinite values",
    'two time dimensions':
        "scenario field 'current.u' variable 'u' has two time dimensions ('t', 'time')",
    'text time axis':
        "scenario field 'current.path' names a file whose time axis has values of type <U5 (a non-standard calendar?); give seconds from the episode start or standard dates",
    'infinite velocity':
        "scenario field 'current.u' holds infinite values",
    'infinite v only':
        "scenario field 'current.v' holds infinite values",
    'mismatched shapes':
        "scenario field 'current.v' has dimensions ('time', 'y', 'x') and shape (1, 7, 7), but u ('u') has ('y', 'x') and (7, 7): they must match",
    'unknown dimension':
        "scenario field 'current.u' variable 'u' has dimension 'band', which is none of x/y (metres), lon/lat (degrees), time or depth (recognised names: x, y, lon, longitude, lat, latitude, time, t, depth, lev, level, z, deptht)",
    'metres and degrees':
        "scenario field 'current.u' variable 'u' must have dimensions x and y (metres) or lon and lat (degrees), got ('lat', 'x')",
    'units':
        "scenario field 'current.u' variable 'u' has units 'knots'; understood: m/s, m s-1, m.s-1, m s^-1, m s**-1, m/sec, meter/second, meters/second, meter second-1, meters second-1, m sec-1, cm/s, cm s-1, cm.s-1",
    'time not increasing':
        "scenario field 'current.path' names a file whose time axis 'time' does not strictly increase",
    'start outside time':
        "scenario field 'current.path' puts the episode start outside the file's time axis: time 0 is -100 s after its first frame and the axis spans 100 s",
    'dates without start':
        'scenario field \'current.start\' is missing: the file\'s time axis holds dates, so give the date and time of the episode start, e.g. "2024-01-01T00:00:00"',
    'bad start':
        'scenario field \'current.start\' must be an ISO date-time string such as "2024-01-01T00:00:00", got \'yesterday\'',
    'start not a string':
        "scenario field 'current.start' must be an ISO date-time string, got 5",
    'start after the frames':
        "scenario field 'current.start' puts the episode start outside the file's time axis: 'start' is 10800 s after its first frame and the axis spans 3600 s",
    'start for seconds':
        "scenario field 'current.start' is only for a time axis of dates; this file's time axis is in seconds from the episode start",
    'start without time':
        "scenario field 'current.start' is given but the file has no time axis",
    'depth index range':
        "scenario field 'current.depth_index' must be in 0..1 (the file has 2 depth levels), got 2",
    'depth index type':
        "scenario field 'current.depth_index' must be an integer >= 0, got True",
    'depth without axis':
        "scenario field 'current.depth_index' is given but variable 'u' has no depth dimension",
    'lonlat without origin':
        "scenario field 'current.origin' is missing: the grid is in lon/lat degrees, so give the [lon0, lat0] of the region's corner (0, 0)",
    'origin for metres':
        "scenario field 'current.origin' is only for lon/lat grids; this file's grid is in metres (x, y)",
    'origin at pole':
        "scenario field 'current.origin' latitude must be in (-90, 90), got 95",
    'origin shape':
        "scenario field 'current.origin' must be a list of 2 numbers [lon0, lat0] in degrees, got [10]",
    'grid path type':
        "scenario field 'current.path' must be the path of a NetCDF file, got 3",
    'grid unknown key':
        "scenario field 'current.scale' is not a parameter of the 'grid' model (allowed: depth_index, model, origin, path, start, u, v)",
    'bad model':
        "scenario field 'current.model' must be one of ['vortex', 'paper', 'double_gyre', 'moving_eddies', 'grid'], got 'hurricane'",
    'no model':
        "scenario field 'current.model' must be one of ['vortex', 'paper', 'double_gyre', 'moving_eddies', 'grid'], got None",
    'not an object':
        "scenario field 'current' must be an object, got 'grid'",
    'gyre scale':
        "scenario field 'current.scale' must be > 0, got -1.0",
    'gyre epsilon':
        "scenario field 'current.epsilon' must be >= 0, got -0.1",
    'gyre A type':
        "scenario field 'current.A' must be a finite number, got 'big'",
    'gyre A nan':
        "scenario field 'current.A' must be a finite number, got nan",
    'gyre unknown key':
        "scenario field 'current.B' is not a parameter of the 'double_gyre' model (allowed: A, epsilon, model, omega, scale)",
    'eddies no velocity':
        "scenario field 'current.velocity' is missing (give [vx, vy] for every eddy, or one per eddy)",
    'eddies count':
        "scenario field 'current.velocity' must list one [vx, vy] per eddy (4), got 1",
    'eddies element':
        "scenario field 'current.velocity[1]' must be a finite number, got 'x'",
    'eddies pair':
        "scenario field 'current.velocity' must be a list of 2 numbers [vx, vy], got [1, 2, 3]",
}


@pytest.mark.parametrize("case", list(BAD_MESSAGES))
def test_every_bad_current_names_its_field_and_rule_in_full(files, bad_files, case):
    current, _ = _bad(files, bad_files)[case]
    with pytest.raises(ScenarioError) as err:
        params_from_dict(paper_dict(**current) if isinstance(current, dict)
                         else dict(paper_dict(), current=current))
    assert str(err.value) == BAD_MESSAGES[case]


def test_current_model_conflict_and_unsteady_current_model_name():
    d = dict(paper_dict(model="double_gyre"), current_model="paper")
    with pytest.raises(ScenarioError, match="'current_model' is 'paper' but 'current.model'"):
        params_from_dict(d)
    with pytest.raises(ScenarioError, match="go in a 'current' object"):
        params_from_dict(dict(paper_dict(), current_model="double_gyre"))


def test_missing_xarray_says_install_the_ocean_extra(files, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "xarray", None)  # an import of xarray now fails
    scenario = files["dir"] / "grid-scenario.json"
    scenario.write_text(json.dumps(paper_dict(model="grid", path=files["coarse"])))
    # The Python API's error is the CLI's line: an ImportError naming the package, what needs
    # it, the extra and the pip commands, without the failed import's traceback.
    for read in (lambda: params_from_dict(paper_dict(model="grid", path=files["coarse"])),
                 lambda: load_scenario(scenario)):
        with pytest.raises(MissingExtra) as caught:
            read()
        err = caught.value
        assert isinstance(err, ImportError) and (err.extra, err.name) == ("ocean", "xarray")
        assert str(err) == (
            "the 'grid' current model (NetCDF files) needs the 'xarray' package, which is not "
            "installed; install the 'ocean' extra: pip install -e \".[ocean]\" in the apaa_jax "
            "folder, or pip install \"xarray>=2023.1\" \"h5netcdf>=1.1\" \"h5py>=3.8\"")
        assert err.__cause__ is None and err.__suppress_context__


def test_missing_netcdf_engine_names_the_ocean_extra(files, monkeypatch):
    import sys

    def cannot_open(*a, **kw):  # what xarray says when no backend can read the file
        raise ValueError("found the following matches with the input file in xarray's IO "
                         "backends: ['netcdf4', 'h5netcdf']. But their dependencies may not "
                         "be installed")

    monkeypatch.setattr(xr, "open_dataset", cannot_open)
    with monkeypatch.context() as mp:
        for engine in ("h5netcdf", "netCDF4"):
            mp.setitem(sys.modules, engine, None)
        with pytest.raises(MissingExtra, match=r"needs the 'h5netcdf' package.*'ocean' extra"):
            params_from_dict(paper_dict(model="grid", path=files["coarse"]))
    # An engine is there: the file is at fault.
    with pytest.raises(ScenarioError, match="cannot be read as NetCDF"):
        params_from_dict(paper_dict(model="grid", path=files["coarse"]))


def test_cli_bad_current_exits_2_and_keeps_results(files, tmp_path, capsys):
    from apaa_jax.cli.run import main

    scen = tmp_path / "bad.json"
    scen.write_text(json.dumps(paper_dict(model="grid", path="missing.nc")))
    out = tmp_path / "out"
    out.mkdir()
    (out / "trajectory.json").write_text("{}")
    rc = main(["rollout", "--scenario", str(scen), "--policy", "greedy", "--out", str(out),
               "--overwrite"])
    assert rc == 2
    assert "current.path" in capsys.readouterr().err
    assert (out / "trajectory.json").read_text() == "{}"
    assert make_current_file.main(["--out", files["coarse"]]) == 2  # never replaces a file


# ------------------------------------------------------------------ training on a grid


def test_apaa_trains_a_few_iterations_on_a_gridded_scenario(files):
    from apaa_jax.training.config import TrainConfig
    from apaa_jax.training.make_train import make_train

    params = params_from_dict(paper_dict(model="grid", path=files["frames"]))
    cfg = TrainConfig(algo="apaa", episodes=8, num_envs=4, hidden=16, batch_size=16,
                      amend_after=2, eval_every=8)
    train = make_train(cfg, params)
    rs0 = train.init(jax.random.PRNGKey(0))
    rs, out = jax.jit(lambda r: train.chunk(r, 2))(rs0)
    assert int(rs.episodes) == 8
    tcr = np.asarray(out["metrics"].tcr)
    assert tcr.shape == (2, 4) and np.all(np.isfinite(tcr))
    moved = jax.tree.map(lambda a, b: bool(np.any(np.asarray(a) != np.asarray(b))),
                         rs0.agent.dqn.params, rs.agent.dqn.params)
    assert any(jax.tree.leaves(moved)) and int(rs.agent.dqn.updates) > 0  # the Q-net learned
    assert int(rs.agent.amend.changes) > 0  # episodes entered the task sequence matrix


def test_every_double_gyre_parameter_is_read_from_its_key():
    from apaa_jax.env.current_io import parse_current

    model, gyre = parse_current({"model": "double_gyre", "A": 0.2, "epsilon": 0.3,
                                 "omega": 0.05, "scale": 4.0}, region=10.0, num_eddies=4)
    assert model == "double_gyre"
    np.testing.assert_allclose([gyre.amplitude, gyre.epsilon, gyre.omega, gyre.scale],
                               [0.2, 0.3, 0.05, 4.0], rtol=1e-6)


def test_origin_latitude_is_open_at_the_poles_and_finite(files, bad_files):
    g = {"model": "grid", "path": bad_files["lonlat"]}
    for origin in ([10.0, 90.5], [10.0, 90.0], [10.0, -90.0]):
        with pytest.raises(ScenarioError, match=r"'current.origin' latitude must be in \(-90, "
                                                r"90\)"):
            params_from_dict(paper_dict(**g, origin=origin))
    with pytest.raises(ScenarioError, match="'current.origin' must be a list of 2 numbers"):
        params_from_dict(paper_dict(**g, origin=[10.0, float("nan")]))


def test_a_start_between_later_frames_is_inside_the_time_axis(files, bad_files, tmp_path):
    """Three frames at 0, 50 and 100 s; a start 70 s in puts time 0 between the second and
    the last frame: inside the axis (t = -70, -20, 30 s)."""
    path = make_file(tmp_path, "three.nc", "--field", "eddies", "--resolution", "2.0",
                     "--frames", "--frame-dt", "50", "--duration", "100",
                     "--start", "2024-03-01T12:00:00")
    p = params_from_dict(paper_dict(model="grid", path=path, start="2024-03-01T12:01:10"))
    np.testing.assert_allclose(np.asarray(p.current.t), [-70.0, -20.0, 30.0])


def test_a_time_axis_of_durations_is_read_in_seconds(tmp_path):
    """A time coordinate of durations (timedelta64, e.g. units "minutes" with no date) is
    seconds from the episode start; a ``start`` given with it (only a time axis of dates
    takes one) is refused with the field and the rule."""
    x = np.linspace(-1.0, 11.0, 7)
    one = np.ones((7, 7))
    path = write(tmp_path / "durations.nc",
                 {"u": (("time", "y", "x"), np.stack([one] * 3)),
                  "v": (("time", "y", "x"), np.stack([one] * 3))},
                 {"time": np.array([0, 90, 180], "timedelta64[s]"), "y": x, "x": x})
    p = params_from_dict(paper_dict(model="grid", path=path))
    np.testing.assert_allclose(np.asarray(p.current.t), [0.0, 90.0, 180.0])
    with pytest.raises(ScenarioError) as err:
        params_from_dict(paper_dict(model="grid", path=path, start=5))
    assert str(err.value) == ("scenario field 'current.start' is only for a time axis of "
                              "dates; this file's time axis is in seconds from the episode "
                              "start")


def test_a_grid_may_fall_short_of_the_region_by_the_tolerance_and_no_more(tmp_path):
    """COVER_TOLERANCE = 1e-3 m: nodes from 0.001 to 10 - 0.001 cover the 10 m region (the
    sliver is rounding of projected coordinates); 0.0001 m more on either side does not."""
    one = np.ones((5, 5))

    def grid(xs):
        return write(tmp_path / f"edge-{xs[0]}-{xs[-1]}.nc",
                     {"u": (("y", "x"), one), "v": (("y", "x"), one)}, {"y": xs, "x": xs})

    edge = np.array([0.001, 2.5, 5.0, 7.5, 10.0 - 0.001])
    p = params_from_dict(paper_dict(model="grid", path=grid(edge)))
    # Every node is kept: none lies at or below 0, none at or above 10.
    np.testing.assert_array_equal(np.asarray(p.current.x), edge.astype(np.float32))
    np.testing.assert_array_equal(np.asarray(p.current.y), edge.astype(np.float32))
    for xs, span in (([0.0011, 2.5, 5.0, 7.5, 10.0 - 0.001], "[0.0011, 9.999]"),
                     ([0.001, 2.5, 5.0, 7.5, 10.0 - 0.0011], "[0.001, 9.9989]")):
        with pytest.raises(ScenarioError) as err:
            params_from_dict(paper_dict(model="grid", path=grid(np.array(xs))))
        assert str(err.value) == (
            "scenario field 'current.path' names a grid that does not cover the region: 'x' "
            f"spans x in {span} m, the region is [0, 10] m")


def test_a_start_finer_than_a_nanosecond_is_read_to_the_nanosecond(bad_files):
    """The file's dates are nanoseconds; a start written to the picosecond is cut to the
    nanosecond too. Read in its own unit it would put the frames 5e-10 s off, and five
    months away it overflows (datetime64[ps] spans +-106 days) into a wrong window."""
    g = {"model": "grid", "path": bad_files["dates"]}  # frames at 2024-01-01T00 and T01
    p = params_from_dict(paper_dict(**g, start="2024-01-01T00:00:00.0000000005"))
    np.testing.assert_array_equal(np.asarray(p.current.t), [0.0, 3600.0])
    with pytest.raises(ScenarioError) as err:
        params_from_dict(paper_dict(**g, start="2024-06-01T00:00:00.0000000005Z"))
    # 2024-06-01 is 152 days after 2024-01-01: 152 * 86400 = 13132800 s.
    assert str(err.value) == (
        "scenario field 'current.start' puts the episode start outside the file's time axis: "
        "'start' is 1.31328e+07 s after its first frame and the axis spans 3600 s")


def test_speeds_in_cm_per_s_are_rounded_to_float32_once(tmp_path):
    """A float32 file in cm/s: the factor is applied in double precision, so the stored
    float32 is the one nearest the speed in m/s. float32(4.07) = 4.070000171661377, times
    0.01 = 0.04070000171661377, whose nearest float32 is 0.04070000350475311 (1.79e-9 away;
    0.040699999779462814 is 1.94e-9 away). A product in float32 rounds twice and lands on the
    lower one."""
    x = np.linspace(-1.0, 11.0, 4)
    u = np.full((4, 4), 4.07, np.float32)
    path = write(tmp_path / "cms.nc", {"u": (("y", "x"), u, {"units": "cm/s"}),
                                       "v": (("y", "x"), -u, {"units": "cm/s"})},
                 {"y": x, "x": x})
    uv = np.asarray(params_from_dict(paper_dict(model="grid", path=path)).current.uv)
    want = np.float32(0.04070000350475311)
    assert want == np.nextafter(np.float32(0.0407), np.float32(1.0))  # the upper neighbour
    np.testing.assert_array_equal(uv[..., 0], np.full((1, 4, 4), want))
    np.testing.assert_array_equal(uv[..., 1], np.full((1, 4, 4), -want))


def test_a_grid_source_is_the_same_for_any_key_order(files):
    """The source record is static metadata of the params (part of their tree structure): the
    same grid object written with its keys in another order must give the same record, or
    the two scenarios would be different programs and could not be stacked into a batch."""
    path = str(Path(files["coarse"]).resolve())
    shuffled = params_from_dict(dict(paper_dict(), current={"v": "v", "path": path, "u": "u",
                                                            "model": "grid"}))
    ordered = params_from_dict(paper_dict(model="grid", path=path, u="u", v="v"))
    assert shuffled.current.source == (
        '{"model": "grid", "path": ' + json.dumps(path) + ', "u": "u", "v": "v"}')
    assert jax.tree.structure(shuffled) == jax.tree.structure(ordered)


def test_the_steady_models_write_no_current_object():
    """'vortex' and 'paper' are named by the file's current_model; the eddies say the rest."""
    from apaa_jax.env.current_io import current_to_dict

    for model in ("vortex", "paper"):
        p = paper_params(current_model=model)
        assert current_to_dict(p) is None
        d = params_to_dict(p)
        assert d["current_model"] == model and "current" not in d
