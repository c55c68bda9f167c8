"""The scenario file's ``"current"`` object: validation, NetCDF grids, and writing back.

``parse_current`` turns the object into ``(current_model, EnvParams.current)``;
``current_to_dict`` is its inverse. Gridded fields are read with xarray, imported only when a
``grid`` model is asked for (``pip install -e ".[ocean]"``). ``docs/currents.md`` documents
every rule; each failure is a :class:`~apaa_jax.env.errors.ScenarioError` naming the field,
except a missing xarray or NetCDF engine: :class:`~apaa_jax.env.extras.MissingExtra` (an
``ImportError``) naming the ``ocean`` extra.
"""

from __future__ import annotations

import importlib
import json
import math
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from apaa_jax.env.current import CURRENT_MODELS, DoubleGyre, GridCurrent, MovingEddies
from apaa_jax.env.errors import ScenarioError
from apaa_jax.env.extras import MissingExtra, require

EARTH_RADIUS = 6_371_000.0
"""Mean Earth radius [m] of the local equirectangular projection of lon/lat grids."""

COVER_TOLERANCE = 1e-3
"""A grid may fall short of the region's edges by at most this much [m] (rounding of
projected coordinates); the edge value is held over that sliver."""

GYRE_AMPLITUDE = 0.1
"""Default double-gyre ``A`` [m/s] (the classic value; peak steady speed ``pi A``)."""
GYRE_EPSILON = 0.25
"""Default double-gyre ``epsilon``: the separatrix swings by about a quarter of a gyre."""
GYRE_OMEGA = 2.0 * math.pi / 10.0
"""Default double-gyre ``omega`` [rad/s]: one swing every 10 s."""
GYRE_SCALE_FRACTION = 0.5
"""Default double-gyre ``scale`` as a fraction of the region side: the two gyres of the classic
domain fill the lower half of the square and their mirror image the upper half."""

VARIABLE_PAIRS = (("uo", "vo"), ("water_u", "water_v"), ("u", "v"))
"""``(u, v)`` names looked for, in order, when the object names none (Copernicus, HYCOM,
generic)."""
X_NAMES = ("x",)
"""Dimension names of eastings in metres."""
Y_NAMES = ("y",)
"""Dimension names of northings in metres."""
LON_NAMES = ("lon", "longitude")
"""Dimension names of longitudes in degrees east."""
LAT_NAMES = ("lat", "latitude")
"""Dimension names of latitudes in degrees north."""
TIME_NAMES = ("time", "t")
"""Dimension names of the time axis."""
DEPTH_NAMES = ("depth", "lev", "level", "z", "deptht")
"""Dimension names of a depth axis (one level is picked with ``depth_index``)."""
SPEED_UNITS = {
    "m/s": 1.0, "m s-1": 1.0, "m.s-1": 1.0, "m s^-1": 1.0, "m s**-1": 1.0, "m/sec": 1.0,
    "meter/second": 1.0, "meters/second": 1.0, "meter second-1": 1.0, "meters second-1": 1.0,
    "m sec-1": 1.0, "cm/s": 0.01, "cm s-1": 0.01, "cm.s-1": 0.01,
}
"""``units`` attributes of ``u``/``v`` understood, with their factor to m/s (none: m/s)."""

_KEYS = {
    "vortex": {"model"},
    "paper": {"model"},
    "double_gyre": {"model", "A", "epsilon", "omega", "scale"},
    "moving_eddies": {"model", "velocity"},
    "grid": {"model", "path", "u", "v", "origin", "start", "depth_index"},
}


class GridLandWarning(UserWarning):
    """A gridded current has NaN cells (land), which count as zero current."""


def _fail(field: str, message: str):
    raise ScenarioError(f"scenario field 'current.{field}' {message}")


def _num(obj: dict, key: str, default, rule: str, allowed: str) -> float:
    value = obj.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        _fail(key, f"must be a finite number, got {value!r}")
    ok = {"pos": value > 0, "nonneg": value >= 0, "any": True}[rule]
    if not ok:
        _fail(key, f"must be {allowed}, got {value!r}")
    return float(value)


def parse_current(obj, *, region: float, num_eddies: int, base_dir=None):
    """Validate a ``"current"`` object; returns ``(current_model, EnvParams.current)``.

    Args:
      obj: the object from the scenario file.
      region: the scenario's region side ``L`` [m] (a grid must cover ``[0, L]^2``).
      num_eddies: the length of the scenario's ``eddies`` list (``moving_eddies``).
      base_dir: folder a relative grid ``path`` is read from (the scenario file's; default
        the working directory).
    """
    if not isinstance(obj, dict):
        raise ScenarioError(f"scenario field 'current' must be an object, got {obj!r}")
    model = obj.get("model")
    if model not in CURRENT_MODELS:
        _fail("model", f"must be one of {list(CURRENT_MODELS)}, got {model!r}")
    unknown = sorted(set(obj) - _KEYS[model])
    if unknown:
        _fail(unknown[0], f"is not a parameter of the '{model}' model "
                          f"(allowed: {', '.join(sorted(_KEYS[model]))})")
    if model in ("vortex", "paper"):
        return model, None
    if model == "double_gyre":
        f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
        return model, DoubleGyre(
            amplitude=f32(_num(obj, "A", GYRE_AMPLITUDE, "any", "finite")),
            epsilon=f32(_num(obj, "epsilon", GYRE_EPSILON, "nonneg", ">= 0")),
            omega=f32(_num(obj, "omega", GYRE_OMEGA, "any", "finite")),
            scale=f32(_num(obj, "scale", GYRE_SCALE_FRACTION * region, "pos", "> 0")),
        )
    if model == "moving_eddies":
        if "velocity" not in obj:
            _fail("velocity", "is missing (give [vx, vy] for every eddy, or one per eddy)")
        return model, MovingEddies(velocity=jnp.asarray(_velocities(obj["velocity"], num_eddies)))
    return model, load_grid(obj, region=region, base_dir=base_dir)


def _velocities(value, num_eddies: int) -> np.ndarray:
    def pair(v, field):
        if not isinstance(v, (list, tuple)) or len(v) != 2:
            _fail(field, f"must be a list of 2 numbers [vx, vy], got {v!r}")
        out = []
        for k, c in enumerate(v):
            if isinstance(c, bool) or not isinstance(c, (int, float)) or not math.isfinite(c):
                _fail(f"{field}[{k}]", f"must be a finite number, got {c!r}")
            out.append(float(c))
        return out

    if isinstance(value, (list, tuple)) and value and all(isinstance(v, (list, tuple)) for v in value):
        if len(value) != num_eddies:
            _fail("velocity", f"must list one [vx, vy] per eddy ({num_eddies}), got {len(value)}")
        rows = [pair(v, f"velocity[{i}]") for i, v in enumerate(value)]
    else:
        rows = [pair(value, "velocity")] * num_eddies
    return np.asarray(rows, np.float32).reshape(num_eddies, 2)


# ----------------------------------------------------------------------------- NetCDF grids


GRID_READER = "the 'grid' current model (NetCDF files)"
"""What needs the ``ocean`` extra, as :class:`~apaa_jax.env.extras.MissingExtra` says it."""


def _import_xarray():
    return require("xarray", "ocean", GRID_READER)


def _no_netcdf4_engine() -> bool:
    """Neither engine of the ``ocean`` extra that reads NetCDF4 (h5netcdf, netCDF4) imports."""
    for module in ("h5netcdf", "netCDF4"):
        try:
            importlib.import_module(module)
            return False
        except ImportError:
            continue
    return True


def _resolve(path_value, base_dir) -> Path:
    if not isinstance(path_value, str) or not path_value:
        _fail("path", f"must be the path of a NetCDF file, got {path_value!r}")
    path = Path(path_value).expanduser()
    if not path.is_absolute():
        path = Path(base_dir or ".") / path
    path = path.resolve()
    if not path.is_file():
        _fail("path", f"names no file: '{path}' does not exist")
    return path


def _pick_variables(ds, obj) -> tuple[str, str]:
    names = list(ds.data_vars)
    if ("u" in obj) != ("v" in obj):
        _fail("u" if "v" in obj else "v", "is missing: give both 'u' and 'v' or neither")
    if "u" in obj:
        for key in ("u", "v"):
            name = obj[key]
            if not isinstance(name, str) or name not in ds.variables:
                _fail(key, f"names variable {name!r}, which the file does not hold "
                           f"(variables: {', '.join(names) or 'none'})")
        return obj["u"], obj["v"]
    for u, v in VARIABLE_PAIRS:
        if u in ds.variables and v in ds.variables:
            return u, v
    _fail("u", f"is not given and the file holds none of the pairs "
               f"{', '.join('/'.join(p) for p in VARIABLE_PAIRS)} (variables: "
               f"{', '.join(names) or 'none'}); name them with 'u' and 'v'")
    raise AssertionError  # unreachable


def _classify(dims, uname: str) -> dict:
    kinds = {}
    table = [("x", X_NAMES), ("y", Y_NAMES), ("lon", LON_NAMES), ("lat", LAT_NAMES),
             ("time", TIME_NAMES), ("depth", DEPTH_NAMES)]
    for d in dims:
        kind = next((k for k, names in table if str(d).lower() in names), None)
        if kind is None:
            _fail("u", f"variable '{uname}' has dimension '{d}', which is none of x/y (metres), "
                       f"lon/lat (degrees), time or depth (recognised names: "
                       f"{', '.join(n for _, ns in table for n in ns)})")
        if kind in kinds:
            _fail("u", f"variable '{uname}' has two {kind} dimensions ('{kinds[kind]}', '{d}')")
        kinds[kind] = d
    metres, degrees = {"x", "y"} & set(kinds), {"lon", "lat"} & set(kinds)
    if not ((metres == {"x", "y"} and not degrees) or (degrees == {"lon", "lat"} and not metres)):
        _fail("u", f"variable '{uname}' must have dimensions x and y (metres) or lon and lat "
                   f"(degrees), got {tuple(str(d) for d in dims)}")
    return kinds


def _coordinate(ds, dim, what: str) -> np.ndarray:
    if dim not in ds.variables:
        _fail("path", f"names a file without coordinate values for dimension '{dim}' ({what})")
    return np.asarray(ds[dim].values)


def _seconds(times: np.ndarray, obj) -> np.ndarray:
    start = obj.get("start")
    if np.issubdtype(times.dtype, np.datetime64):
        if start is None:
            _fail("start", "is missing: the file's time axis holds dates, so give the date and "
                           "time of the episode start, e.g. \"2024-01-01T00:00:00\"")
        if not isinstance(start, str):
            _fail("start", f"must be an ISO date-time string, got {start!r}")
        try:
            t0 = np.datetime64(start.rstrip("Z"), "ns")
        except ValueError:
            _fail("start", f"must be an ISO date-time string such as \"2024-01-01T00:00:00\", "
                           f"got {start!r}")
        return (times.astype("datetime64[ns]") - t0) / np.timedelta64(1, "s")
    if start is not None:
        _fail("start", "is only for a time axis of dates; this file's time axis is in seconds "
                       "from the episode start")
    if np.issubdtype(times.dtype, np.timedelta64):
        return times / np.timedelta64(1, "s")
    if np.issubdtype(times.dtype, np.number):
        return times.astype(np.float64)
    _fail("path", f"names a file whose time axis has values of type {times.dtype} (a non-standard "
                  "calendar?); give seconds from the episode start or standard dates")
    raise AssertionError  # unreachable


def _increasing(values: np.ndarray, name: str, data_axis: int, data: np.ndarray):
    """Strictly increasing ``values`` (a decreasing axis is flipped with its data)."""
    if values.ndim != 1 or values.size < 2:
        _fail("path", f"names a file whose coordinate '{name}' holds {values.size} value(s); at least 2 are needed")
    if not np.all(np.isfinite(values)):
        _fail("path", f"names a file whose coordinate '{name}' holds NaN or infinite values")
    step = np.diff(values)
    if np.all(step < 0):
        return values[::-1], np.flip(data, axis=data_axis)
    if not np.all(step > 0):
        _fail("path", f"names a file whose coordinate '{name}' is not monotonic (it must strictly increase "
                      "or strictly decrease)")
    return values, data


def _crop(nodes: np.ndarray, region: float, axis_name: str, coord: str):
    """Check that ``nodes`` cover ``[0, region]``; the index range of the nodes that matter."""
    if nodes[0] > COVER_TOLERANCE or nodes[-1] < region - COVER_TOLERANCE:
        _fail("path", f"names a grid that does not cover the region: '{coord}' spans {axis_name} in "
                      f"[{nodes[0]:.6g}, {nodes[-1]:.6g}] m, the region is [0, {region:g}] m")
    lo = int(np.searchsorted(nodes, 0.0, side="right")) - 1
    hi = int(np.searchsorted(nodes, region, side="left"))
    return max(lo, 0), min(hi, nodes.size - 1) + 1


def load_grid(obj: dict, *, region: float, base_dir=None) -> GridCurrent:
    """Read the ``grid`` model's NetCDF file into a :class:`GridCurrent` (see module doc)."""
    path = _resolve(obj.get("path"), base_dir)
    if "depth_index" in obj:
        d = obj["depth_index"]
        if isinstance(d, bool) or not isinstance(d, int) or d < 0:
            _fail("depth_index", f"must be an integer >= 0, got {d!r}")
    if "origin" in obj:
        o = obj["origin"]
        if (not isinstance(o, (list, tuple)) or len(o) != 2 or any(
                isinstance(c, bool) or not isinstance(c, (int, float)) or not math.isfinite(c)
                for c in o)):
            _fail("origin", f"must be a list of 2 numbers [lon0, lat0] in degrees, got {o!r}")
        if not -90.0 < o[1] < 90.0:
            _fail("origin", f"latitude must be in (-90, 90), got {o[1]!r}")
    xr = _import_xarray()
    try:
        ds = xr.open_dataset(path)
    except Exception as err:  # noqa: BLE001 - every engine has its own error types
        if _no_netcdf4_engine():  # xarray is there, but nothing to read NetCDF4 with
            raise MissingExtra("ocean", "h5netcdf", GRID_READER) from None
        _fail("path", f"names a file that cannot be read as NetCDF: '{path}': {err}")
    with ds:
        uname, vname = _pick_variables(ds, obj)
        u, v = ds[uname], ds[vname]
        if u.dims != v.dims or u.shape != v.shape:
            _fail("v", f"has dimensions {tuple(map(str, v.dims))} and shape {v.shape}, but u "
                       f"('{uname}') has {tuple(map(str, u.dims))} and {u.shape}: they must match")
        kinds = _classify(u.dims, uname)
        if "depth" in kinds:
            n = u.sizes[kinds["depth"]]
            k = obj.get("depth_index", 0)
            if k >= n:
                _fail("depth_index", f"must be in 0..{n - 1} (the file has {n} depth levels), got {k}")
            u, v = u.isel({kinds["depth"]: k}), v.isel({kinds["depth"]: k})
        elif "depth_index" in obj:
            _fail("depth_index", f"is given but variable '{uname}' has no depth dimension")
        hx, hy = ("x", "y") if "x" in kinds else ("lon", "lat")
        order = ([kinds["time"]] if "time" in kinds else []) + [kinds[hy], kinds[hx]]
        factors = []
        for name, var in ((uname, u), (vname, v)):
            units = str(var.attrs.get("units", "m/s")).strip()
            if units not in SPEED_UNITS:
                _fail("u" if name == uname else "v",
                      f"variable '{name}' has units '{units}'; understood: "
                      f"{', '.join(SPEED_UNITS)}")
            factors.append(SPEED_UNITS[units])
        data = np.stack([np.asarray(u.transpose(*order).values, np.float64) * factors[0],
                         np.asarray(v.transpose(*order).values, np.float64) * factors[1]], -1)
        xs = _coordinate(ds, kinds[hx], "east").astype(np.float64)
        ys = _coordinate(ds, kinds[hy], "north").astype(np.float64)
        times = _coordinate(ds, kinds["time"], "time") if "time" in kinds else None
    if times is None:
        data = data[None]
        if "start" in obj:
            _fail("start", "is given but the file has no time axis")
        ts = np.zeros((1,), np.float64)
    else:
        ts = _seconds(times, obj)
        if ts.size >= 2:
            if not (np.all(np.isfinite(ts)) and np.all(np.diff(ts) > 0)):
                _fail("path", f"names a file whose time axis '{kinds['time']}' does not strictly increase")
            if not ts[0] <= 0.0 <= ts[-1]:
                what = "'start'" if "start" in obj else "time 0"
                _fail("start" if "start" in obj else "path",
                      f"puts the episode start outside the file's time axis: {what} is "
                      f"{-ts[0]:.6g} s after its first frame and the axis spans "
                      f"{ts[-1] - ts[0]:.6g} s")
    if hx == "lon":
        if "origin" not in obj:
            _fail("origin", "is missing: the grid is in lon/lat degrees, so give the "
                            "[lon0, lat0] of the region's corner (0, 0)")
        lon0, lat0 = float(obj["origin"][0]), float(obj["origin"][1])
        dlon = (xs - lon0 + 180.0) % 360.0 - 180.0
        xs = EARTH_RADIUS * math.cos(math.radians(lat0)) * np.radians(dlon)
        ys = EARTH_RADIUS * np.radians(ys - lat0)
    elif "origin" in obj:
        _fail("origin", "is only for lon/lat grids; this file's grid is in metres (x, y)")
    xs, data = _increasing(xs, str(kinds[hx]), 2, data)
    ys, data = _increasing(ys, str(kinds[hy]), 1, data)
    x0, x1 = _crop(xs, region, "x", str(kinds[hx]))
    y0, y1 = _crop(ys, region, "y", str(kinds[hy]))
    xs, ys, data = xs[x0:x1], ys[y0:y1], data[:, y0:y1, x0:x1]
    land = np.isnan(data).any(axis=-1)
    if land.any():
        warnings.warn(
            f"current grid '{path}': {int(land.sum())} of {land.size} cells (frames x nodes "
            f"around the region) are NaN (land); they count as zero current",
            GridLandWarning, stacklevel=3,
        )
        data = np.where(land[..., None], 0.0, data)  # a cell missing u or v is land: both 0
    finite = np.isfinite(data).reshape(-1, 2).all(axis=0)
    if not finite.all():
        _fail("u" if not finite[0] else "v", "holds infinite values")
    source = dict(obj, path=str(path))
    f32 = lambda a: jnp.asarray(np.asarray(a, np.float32))  # noqa: E731
    return GridCurrent(
        x=f32(xs), y=f32(ys), t=f32(ts), uv=f32(data),
        source=json.dumps(source, sort_keys=True),
    )


# ----------------------------------------------------------------------------- writing back


def current_to_dict(params) -> dict | None:
    """The ``"current"`` object of a single (unbatched) ``EnvParams``; None for the steady
    eddies (the file's ``current_model`` and ``eddies`` already say everything)."""
    model, cur = params.current_model, params.current
    if model in ("vortex", "paper"):
        return None
    fl = lambda x: float(str(np.float32(x)))  # noqa: E731
    if model == "double_gyre":
        g = jax.tree.map(np.asarray, cur)
        return {"model": model, "A": fl(g.amplitude), "epsilon": fl(g.epsilon),
                "omega": fl(g.omega), "scale": fl(g.scale)}
    if model == "moving_eddies":
        vel = np.asarray(cur.velocity)
        return {"model": model, "velocity": [[fl(a), fl(b)] for a, b in vel]}
    if not cur.source:
        raise ScenarioError("a grid current built in code (no source file) cannot be written "
                            "to a scenario file; load it from a NetCDF file instead")
    return json.loads(cur.source)
