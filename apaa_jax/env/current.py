"""The ocean-current field: steady eddies (Eqs. 1-4), analytic unsteady flows and gridded data.

Every model is a pure function of query points, the episode time and the parameters in
:class:`~apaa_jax.env.params.EnvParams`, so one call evaluates the field at every AUV and every
target of a step (the points are simply concatenated). ``EnvParams.current_model`` (static)
picks the model; the parameters of the unsteady and gridded models are array leaves of
``EnvParams.current`` (one of :class:`DoubleGyre`, :class:`MovingEddies`,
:class:`GridCurrent`), so scenarios of one model still ``jax.vmap`` and ``jax.jit`` together.
``docs/currents.md`` gives each model's equations and the file format.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
from flax import struct

CURRENT_MODELS = ("vortex", "paper", "double_gyre", "moving_eddies", "grid")
"""``vortex``: regularised Lamb-Oseen eddies (the default); ``paper``: Eqs. 2-3 as printed;
``double_gyre``: the time-periodic double gyre; ``moving_eddies``: the vortex eddies drifting
at constant velocities; ``grid``: bilinear/linear interpolation of a gridded ``u, v`` field."""

STEADY_MODELS = ("vortex", "paper")
"""Models whose field does not depend on time (a ``grid`` with one frame is steady too)."""

VORTEX_PEAK_SPEED = 0.6382
"""Peak speed of one Lamb-Oseen eddy in units of ``|G| / delta``: ``max_r (1 - exp(-r^2)) / r``
(at ``r = 1.1209``), ``0.63817``, rounded up."""


@struct.dataclass
class DoubleGyre:
    """Parameters of the time-periodic double gyre (``docs/currents.md``)."""

    amplitude: jnp.ndarray
    """``A`` [m/s]: the stream function is ``A * scale * sin(pi f) sin(pi eta)``, so the peak
    speed of the steady flow (``epsilon = 0``) is ``pi A``."""
    epsilon: jnp.ndarray
    """``epsilon``: how far the separatrix between the two gyres swings (dimensionless)."""
    omega: jnp.ndarray
    """``omega`` [rad/s]: angular frequency of the swing (period ``2 pi / omega``)."""
    scale: jnp.ndarray
    """Length [m] of one unit of the non-dimensional coordinates ``xi = x / scale``,
    ``eta = y / scale``; the classic domain ``[0, 2] x [0, 1]`` spans ``2 scale x scale``."""


@struct.dataclass
class MovingEddies:
    """The scenario's vortex eddies, each centre moving at a constant velocity."""

    velocity: jnp.ndarray
    """``(m, 2)`` velocity [m/s] of each eddy centre: ``p_e(t) = p_e + t V_e``."""


@struct.dataclass
class GridCurrent:
    """A gridded ``(u, v)`` field on a rectilinear grid in the scenario frame (metres)."""

    x: jnp.ndarray
    """``(n_x,)`` strictly increasing node eastings [m]."""
    y: jnp.ndarray
    """``(n_y,)`` strictly increasing node northings [m]."""
    t: jnp.ndarray
    """``(n_t,)`` strictly increasing frame times [s] from the episode start (``(1,)`` for a
    steady field)."""
    uv: jnp.ndarray
    """``(n_t, n_y, n_x, 2)`` current ``(u, v)`` [m/s] at each frame and node (east, north);
    land (NaN in the file) is stored as 0."""
    source: str = struct.field(pytree_node=False, default="")
    """The scenario file's ``current`` object (JSON, path made absolute) the grid was read
    from, so a scenario can be written back; empty for grids built in code."""


def episode_time(state, params):
    """Episode time ``t * dt`` [s] of ``state`` (float32): where time-varying fields are read."""
    return jnp.asarray(state.t, jnp.float32) * params.dt


def vortex_current(points, centers, strengths, core_radius):
    """Sum of Lamb-Oseen eddies (the default reading of Eqs. 1-4).

    Args:
      points: ``(P, 2)`` query positions.
      centers: ``(m, 2)`` eddy centres ``p_e``.
      strengths: ``(m,)`` signed strengths ``G_e``; ``G > 0`` turns clockwise.
      core_radius: the core radius ``delta``.

    Returns:
      ``(P, 2)`` current ``(c_x, c_y)``: ``s = G (1 - exp(-r2/delta^2)) / r2``,
      ``c_x = s dy``, ``c_y = -s dx``, summed over eddies (Eq. 4). ``s = 0`` at ``r2 = 0``.
    """
    # x and y apart and the (static, few) eddies unrolled: XLA:CPU vectorises flat arrays of
    # points well but not reductions over a minor axis of size 2 or m (measured ~1.6x faster).
    px, py = points[:, 0], points[:, 1]
    inv_core2 = 1.0 / core_radius**2
    cx = cy = jnp.zeros_like(px)
    for e in range(centers.shape[0]):
        dx, dy = px - centers[e, 0], py - centers[e, 1]
        r2 = dx * dx + dy * dy
        positive = r2 > 0.0
        # The double where keeps both value and gradient finite at an eddy centre.
        safe_r2 = jnp.where(positive, r2, 1.0)
        s = jnp.where(positive, strengths[e] * -jnp.expm1(-safe_r2 * inv_core2) / safe_r2, 0.0)
        cx, cy = cx + s * dy, cy - s * dx
    return jnp.stack([cx, cy], axis=-1)


def paper_current(points, centers, coefficients, core_radius):
    """Eqs. 2-3 exactly as printed, with ``f'`` read as ``f`` and ``f`` floored at ``delta^2``.

    ``f = dx^2 + dy^2`` (Eq. 1), so ``df/dx = 2 dx`` and ``df/dy = 2 dy``:
    ``c_x = (-|a_x| dx - |a_y| dy) / f`` and ``c_y = (-sgn(a_y) |a_x| dx - |a_y| dy) / f``.

    Args:
      points: ``(P, 2)`` query positions.
      centers: ``(m, 2)`` eddy centres.
      coefficients: ``(m, 2)`` intensity coefficients ``a = (a_x, a_y)``.
      core_radius: ``delta``; ``f`` is replaced by ``max(f, delta^2)``.
    """
    px, py = points[:, 0], points[:, 1]
    cx = cy = jnp.zeros_like(px)
    for e in range(centers.shape[0]):
        dx, dy = px - centers[e, 0], py - centers[e, 1]
        f = jnp.maximum(dx * dx + dy * dy, core_radius**2)
        ax, ay = jnp.abs(coefficients[e, 0]), coefficients[e, 1]
        cx = cx + (-ax * dx - jnp.abs(ay) * dy) / f
        cy = cy + (-jnp.sign(ay) * ax * dx - jnp.abs(ay) * dy) / f
    return jnp.stack([cx, cy], axis=-1)


def _gyre_f(xi, t, gyre: DoubleGyre):
    """``f(xi, t) = a xi^2 + b xi`` and ``df/dxi`` with ``a = eps sin(omega t)``, ``b = 1 - 2a``."""
    a = gyre.epsilon * jnp.sin(gyre.omega * t)
    b = 1.0 - 2.0 * a
    return (a * xi + b) * xi, 2.0 * a * xi + b


def double_gyre_stream(points, t, gyre: DoubleGyre):
    """Stream function ``psi = A scale sin(pi f(xi, t)) sin(pi eta)`` [m^2/s], ``(P,)``."""
    xi, eta = points[:, 0] / gyre.scale, points[:, 1] / gyre.scale
    f, _ = _gyre_f(xi, t, gyre)
    return gyre.amplitude * gyre.scale * jnp.sin(jnp.pi * f) * jnp.sin(jnp.pi * eta)


def double_gyre_current(points, t, gyre: DoubleGyre):
    """The double gyre ``u = -d psi / dy``, ``v = d psi / dx`` at time ``t`` [s], ``(P, 2)``:

    ``u = -pi A sin(pi f) cos(pi eta)``, ``v = pi A cos(pi f) sin(pi eta) df/dxi``.
    """
    xi, eta = points[:, 0] / gyre.scale, points[:, 1] / gyre.scale
    f, dfdxi = _gyre_f(xi, t, gyre)
    pa = jnp.pi * gyre.amplitude
    u = -pa * jnp.sin(jnp.pi * f) * jnp.cos(jnp.pi * eta)
    v = pa * jnp.cos(jnp.pi * f) * jnp.sin(jnp.pi * eta) * dfdxi
    return jnp.stack([u, v], axis=-1)


def moving_eddy_centers(centers, t, moving: MovingEddies):
    """``(m, 2)`` eddy centres at time ``t`` [s]: ``p_e + t V_e`` (they may leave the region)."""
    return centers + t * moving.velocity


def _bracket(q, nodes):
    """Cell index ``i`` (``0..n-2``) and fraction ``f`` in ``[0, 1]`` of each query ``q``.

    ``q`` lies at ``nodes[i] + f (nodes[i+1] - nodes[i])``; outside the nodes ``f`` is clipped,
    so the edge value is held. Counting the interior nodes at or below ``q`` is a static-shaped
    search (``(Q, n - 2)`` comparisons), faster on XLA:CPU than a binary search for the few
    hundred nodes a grid around the region has.
    """
    nodes = jnp.asarray(nodes)
    i = jnp.sum(q[:, None] >= nodes[None, 1:-1], axis=1).astype(jnp.int32)
    lo, hi = nodes[i], nodes[i + 1]
    return i, jnp.clip((q - lo) / (hi - lo), 0.0, 1.0)


def _bilinear(c, fx, fy):
    """Bilinear blend of corners ``c = (P, 4, 2)`` ordered ``(i, j), (i, j+1), (i+1, j),
    (i+1, j+1)`` (row = y); as ``(1 - f) a + f b``, so every node's value comes back exactly."""
    fx, fy = fx[:, None], fy[:, None]
    gx, gy = 1.0 - fx, 1.0 - fy
    lo = gx * c[:, 0] + fx * c[:, 1]
    hi = gx * c[:, 2] + fx * c[:, 3]
    return gy * lo + fy * hi


def grid_current(points, t, grid: GridCurrent):
    """Bilinear in space, linear in time, edge values held outside the grid: ``(P, 2)``.

    The two frames around ``t`` and the four nodes around each point are read with one
    gather of ``8 P`` rows (``4 P`` for a steady, one-frame grid).
    """
    n_t, n_y, n_x = grid.uv.shape[-4:-1]
    ix, fx = _bracket(points[:, 0], grid.x)
    iy, fy = _bracket(points[:, 1], grid.y)
    flat = jnp.asarray(grid.uv).reshape(n_t * n_y * n_x, 2)
    corners = (iy * n_x + ix)[:, None] + jnp.asarray([0, 1, n_x, n_x + 1], jnp.int32)[None]
    if n_t == 1:
        return _bilinear(jnp.take(flat, corners, axis=0, mode="clip"), fx, fy)
    k, ft = _bracket(jnp.reshape(jnp.asarray(t, jnp.float32), (1,)), grid.t)
    base = k[0] * (n_y * n_x)
    idx = jnp.concatenate([corners + base, corners + base + n_y * n_x], axis=1)
    c = jnp.take(flat, idx, axis=0, mode="clip")  # (P, 8, 2)
    a, b = _bilinear(c[:, :4], fx, fy), _bilinear(c[:, 4:], fx, fy)
    # As a + f (b - a): identical frames give exactly the steady value; f = 1 (at or past the
    # later frame) gives b exactly.
    return jnp.where(ft[0] >= 1.0, b, a + ft[0] * (b - a))


def is_time_varying(params) -> bool:
    """Whether the field of ``params`` changes with time (a static property)."""
    if params.current_model == "grid":
        return params.current.uv.shape[-4] > 1
    return params.current_model not in STEADY_MODELS


def current_at(points, params, t=None):
    """The field of ``params.current_model`` at ``points`` (``(P, 2)`` -> ``(P, 2)``).

    Args:
      points: ``(P, 2)`` query positions [m].
      params: the :class:`~apaa_jax.env.params.EnvParams`.
      t: episode time [s] (a scalar, e.g. :func:`episode_time`). Steady fields ignore it, so
        it may be left out for them; a time-varying field without it is an error.
    """
    model = params.current_model
    sc = params.scenario
    if model == "vortex":
        return vortex_current(points, sc.eddy_center, sc.eddy_strength, params.core_radius)
    if model == "paper":
        return paper_current(points, sc.eddy_center, sc.eddy_coef, params.core_radius)
    if model not in CURRENT_MODELS:
        raise ValueError(f"current_model must be one of {CURRENT_MODELS}, got {model!r}")
    if params.current is None:
        raise ValueError(f"current_model {model!r} needs its parameters in EnvParams.current")
    if t is None:
        if is_time_varying(params):
            raise ValueError(f"the {model!r} current changes with time: pass the episode time t")
        t = 0.0
    t = jnp.asarray(t, jnp.float32)
    if model == "double_gyre":
        return double_gyre_current(points, t, params.current)
    if model == "moving_eddies":
        centers = moving_eddy_centers(sc.eddy_center, t, params.current)
        return vortex_current(points, centers, sc.eddy_strength, params.core_radius)
    return grid_current(points, t, params.current)


def speed_bound(params):
    """An upper bound on ``|C(x, t)|`` over the region and every time, for the unsteady and
    gridded models (the planner's admissible bound).

    ``moving_eddies``: the sum of the eddies' peak speeds. ``double_gyre``: ``|u| <= pi A`` and
    ``|v| <= pi A max |df/dxi|`` with ``|df/dxi| = |1 + 2 a (xi - 1)| <= 1 + 2 eps max(1,
    xi_max - 1)`` over ``xi`` in ``[0, L / scale]``. ``grid``: the largest node speed (every
    interpolated value is a convex combination of node values).
    """
    model = params.current_model
    if model == "moving_eddies":
        sc = params.scenario
        return VORTEX_PEAK_SPEED * jnp.sum(jnp.abs(sc.eddy_strength)) / params.core_radius
    if model == "double_gyre":
        g = params.current
        xi_max = params.region / g.scale
        dfdxi = 1.0 + 2.0 * jnp.abs(g.epsilon) * jnp.maximum(1.0, xi_max - 1.0)
        return math.pi * jnp.abs(g.amplitude) * jnp.sqrt(1.0 + dfdxi**2)
    if model == "grid":
        return jnp.max(jnp.sqrt(jnp.sum(params.current.uv**2, axis=-1)))
    raise ValueError(f"speed_bound covers the unsteady and gridded models, not {model!r}")
