#!/usr/bin/env python3
"""Write a sample NetCDF current file from an analytic field (no network needed).

    python experiments/make_current_file.py --field eddies --out eddies.nc
    python experiments/make_current_file.py --field double_gyre --A 0.2 --duration 100 --out dg.nc
    python experiments/make_current_file.py --field eddies --scenario random --seed 3 \\
        --noise 0.05 --frame-dt 10 --duration 100 --lonlat 5.0 43.0 --names copernicus --out f.nc

The file is what a ``{"model": "grid", ...}`` scenario current reads (``docs/currents.md``):
``u``/``v`` [m/s] on nodes ``resolution`` metres apart covering ``[0, region]^2`` plus
``--margin`` nodes beyond each edge, in metres (``x``, ``y``) or, with ``--lonlat LON0 LAT0``,
in degrees around that origin (the inverse of the simulator's local equirectangular
projection). A time axis (``--duration``, ``--frame-dt``) is written for time-varying fields
and whenever ``--noise`` or ``--frames`` asks for one; ``--start`` writes it as dates.
``--depth K`` adds K depth levels, level ``k`` holding the field times ``0.5^k``.
Prints the scenario ``current`` object that reads the file back. Exit status 2 on bad
arguments; an existing file is never replaced without ``--overwrite``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from apaa_jax.env.current_io import GYRE_AMPLITUDE, GYRE_EPSILON, GYRE_OMEGA  # noqa: E402

NAMES = {"copernicus": ("uo", "vo"), "hycom": ("water_u", "water_v"), "plain": ("u", "v")}
"""``--names``: the variable names of each product's surface currents."""


class ArgumentError(ValueError):
    """A bad argument; ``main`` prints it and returns 2."""


def _params(args):
    """The ``EnvParams`` whose current is sampled."""
    from apaa_jax.env.current import DoubleGyre
    from apaa_jax.env.extras import MissingExtra
    from apaa_jax.env.scenario_io import ScenarioError, resolve_scenario

    try:
        params = resolve_scenario(args.scenario, args.seed)
    except (ScenarioError, MissingExtra) as err:
        raise ArgumentError(str(err)) from None
    if args.region is not None:
        params = params.replace(region=float(args.region))
    if args.field == "double_gyre":
        scale = args.scale if args.scale is not None else 0.5 * float(params.region)
        params = params.replace(current_model="double_gyre", current=DoubleGyre(
            amplitude=np.float32(args.A), epsilon=np.float32(args.epsilon),
            omega=np.float32(args.omega), scale=np.float32(scale)))
    elif args.field == "eddies" and params.current_model not in ("vortex", "paper"):
        raise ArgumentError(f"--field eddies samples a scenario's eddies; '{args.scenario}' has "
                            f"the '{params.current_model}' current (use --field scenario)")
    return params


def sample(args):
    """``(x, y, times, uv)``: node coordinates [m], frame times [s] (None: no time axis) and
    ``(frames, n_y, n_x, 2)`` currents."""
    import jax
    import jax.numpy as jnp

    from apaa_jax.env.current import current_at, is_time_varying

    params = _params(args)
    region = float(params.region)
    if not args.resolution > 0:
        raise ArgumentError(f"--resolution must be > 0, got {args.resolution}")
    n = int(math.ceil(region / args.resolution - 1e-9))
    nodes = (np.arange(-args.margin, n + args.margin + 1) * (region / n)).astype(np.float64)
    gx, gy = np.meshgrid(nodes, nodes)
    pts = jnp.asarray(np.stack([gx.ravel(), gy.ravel()], -1), jnp.float32)
    varying = is_time_varying(params)
    wants_time = varying or args.noise > 0 or args.frames
    if wants_time:
        if not (args.frame_dt > 0 and args.duration >= 0):
            raise ArgumentError("--frame-dt must be > 0 and --duration >= 0")
        times = np.arange(0.0, args.duration + 0.5 * args.frame_dt, args.frame_dt)
        if times.size < 2:
            times = np.asarray([0.0, args.frame_dt])
    else:
        times = None
    field = jax.jit(lambda p, t: current_at(pts, p, t))
    frames = [np.asarray(field(params, np.float32(t))) for t in (times if times is not None else [0.0])]
    uv = np.stack(frames).reshape(len(frames), nodes.size, nodes.size, 2).astype(np.float64)
    if args.noise > 0:
        uv = uv + args.noise * np.random.default_rng(args.seed).standard_normal(uv.shape)
    return nodes, nodes.copy(), times, uv


def make_dataset(args):
    """The ``xarray.Dataset`` of ``args`` (see the module docstring)."""
    from apaa_jax.env.current_io import EARTH_RADIUS
    from apaa_jax.env.extras import require

    xr = require("xarray", "ocean", "make_current_file (writing NetCDF)")

    x, y, times, uv = sample(args)
    uname, vname = NAMES[args.names]
    dims, coords = [], {}
    if times is not None:
        dims.append("time")
        if args.start:
            coords["time"] = np.datetime64(args.start, "ns") + (times * 1e9).astype("timedelta64[ns]")
        else:
            coords["time"] = ("time", times, {"units": "s", "long_name": "time from the episode start"})
    else:
        uv = uv[0]
    if args.depth > 1:
        dims.append("depth")
        coords["depth"] = ("depth", np.arange(args.depth, dtype=np.float64) * 10.0, {"units": "m"})
        scale = 0.5 ** np.arange(args.depth)
        axis = 1 if times is not None else 0
        uv = np.stack([uv * s for s in scale], axis=axis)
    if args.lonlat is not None:
        lon0, lat0 = args.lonlat
        lon = lon0 + np.degrees(x / (EARTH_RADIUS * math.cos(math.radians(lat0))))
        lat = lat0 + np.degrees(y / EARTH_RADIUS)
        dims += ["latitude", "longitude"]
        coords["latitude"] = ("latitude", lat, {"units": "degrees_north"})
        coords["longitude"] = ("longitude", lon, {"units": "degrees_east"})
    else:
        dims += ["y", "x"]
        coords["y"] = ("y", y, {"units": "m", "long_name": "northing"})
        coords["x"] = ("x", x, {"units": "m", "long_name": "easting"})
    attrs = {"units": "m s-1"}
    return xr.Dataset(
        {uname: (dims, uv[..., 0].astype(np.float32), dict(attrs, long_name="eastward current")),
         vname: (dims, uv[..., 1].astype(np.float32), dict(attrs, long_name="northward current"))},
        coords=coords,
        attrs={"title": f"apaa_jax sample current: {args.field}", "source": " ".join(sys.argv)},
    )


def current_object(args, path: str) -> dict:
    """The scenario ``current`` object that reads the written file."""
    uname, vname = NAMES[args.names]
    obj = {"model": "grid", "path": path, "u": uname, "v": vname}
    if args.lonlat is not None:
        obj["origin"] = list(args.lonlat)
    if args.start:
        obj["start"] = args.start
    return obj


def _engine():
    for engine, module in (("h5netcdf", "h5netcdf"), ("netcdf4", "netCDF4")):
        try:
            __import__(module)
            return engine
        except ImportError:
            continue
    return None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--field", choices=["eddies", "double_gyre", "scenario"], default="eddies",
                   help="eddies: the scenario's eddies; double_gyre: --A/--epsilon/--omega/--scale; "
                   "scenario: whatever current the scenario has")
    p.add_argument("--scenario", default="paper", help="paper, random (from --seed) or a JSON file")
    p.add_argument("--seed", type=int, default=0, help="random scenario and noise seed")
    p.add_argument("--region", type=float, default=None, help="override the scenario's region [m]")
    p.add_argument("--A", type=float, default=GYRE_AMPLITUDE, help="double gyre A [m/s]")
    p.add_argument("--epsilon", type=float, default=GYRE_EPSILON, help="double gyre epsilon")
    p.add_argument("--omega", type=float, default=GYRE_OMEGA, help="double gyre omega [rad/s]")
    p.add_argument("--scale", type=float, default=None, help="double gyre scale [m] (region / 2)")
    p.add_argument("--resolution", type=float, default=0.1, help="node spacing [m]")
    p.add_argument("--margin", type=int, default=1, help="extra nodes beyond each region edge")
    p.add_argument("--duration", type=float, default=100.0, help="last frame time [s]")
    p.add_argument("--frame-dt", type=float, default=5.0, help="time between frames [s]")
    p.add_argument("--frames", action="store_true", help="write a time axis even for a steady field")
    p.add_argument("--noise", type=float, default=0.0,
                   help="add Gaussian noise of this sd [m/s] to every node of every frame")
    p.add_argument("--start", default=None, help="write the time axis as dates from this ISO time")
    p.add_argument("--lonlat", type=float, nargs=2, default=None, metavar=("LON0", "LAT0"),
                   help="write lon/lat degrees around this origin (the region's corner (0, 0))")
    p.add_argument("--names", choices=list(NAMES), default="plain",
                   help="variable names: copernicus uo/vo, hycom water_u/water_v, plain u/v")
    p.add_argument("--depth", type=int, default=1, help="depth levels (level k: field x 0.5^k)")
    p.add_argument("--out", required=True, help="NetCDF file to write")
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    out = Path(args.out)
    try:
        if out.exists() and not args.overwrite:
            raise ArgumentError(f"'{out}' exists; pass --overwrite to replace it")
        if args.noise < 0 or args.depth < 1 or args.margin < 0:
            raise ArgumentError("--noise must be >= 0, --depth >= 1 and --margin >= 0")
        from apaa_jax.env.extras import MissingExtra

        try:
            ds = make_dataset(args)
        except MissingExtra as err:
            raise ArgumentError(str(err)) from None
    except ArgumentError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    ds.to_netcdf(tmp, engine=_engine())
    tmp.replace(out)
    print(f"wrote {out}: {dict(ds.sizes)}")
    print('scenario "current": ' + json.dumps(current_object(args, str(out))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
