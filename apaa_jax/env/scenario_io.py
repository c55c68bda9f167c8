"""Scenario JSON files: reading with validation, writing, and ``paper|random|FILE`` specs.

The format (missing top-level constants take the documented defaults)::

    {"region": 10.0, "dt": 1.0, "max_steps": 100, "salvage_radius": 0.5,
     "collision_radius": 0.1, "drag": 3.425, "decay": 0.01, "core_radius": 1.0,
     "current_model": "vortex",
     "auvs": [{"pos": [5, 1], "speed": 1, "power": 5, "energy": 600}],
     "targets": [{"pos": [5, 7], "weight": 4, "emergency": 9.7894}],
     "eddies": [{"center": [3, 3], "strength": 1.0}]}

An eddy may also give ``"a": [a_x, a_y]`` for the ``paper`` current model (default ``(G, G)``);
an AUV's ``energy`` defaults to ``MAXE = 600``. An optional ``"current"`` object picks an
unsteady or gridded current model (:mod:`apaa_jax.env.current_io`, ``docs/currents.md``);
without it the eddies of ``current_model`` are the field. An optional ``"forecast"`` object
gives the field every decision reads, when it is not the truth (:func:`parse_forecast`,
``docs/forecast.md``). Every error names the offending field.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from pathlib import Path

import jax
import numpy as np

from apaa_jax.env.current import STEADY_MODELS
from apaa_jax.env.current_io import current_to_dict, parse_current
from apaa_jax.env.errors import ScenarioError
from apaa_jax.env.forecast import ForecastErrorConfig, draw_forecast, perfect_forecast
from apaa_jax.env.params import EnvParams
from apaa_jax.env.scenarios import (
    EDDY_LAYOUT_PREFIX,
    RandomScenarioConfig,
    make_scenario,
    paper_eddy_layout,
    paper_params,
    random_params,
)

DEFAULT_ENERGY = 600.0
"""``MAXE`` (Table 6): an AUV's energy when its entry omits it."""

# Constants a file may set: name -> (rule, description of the allowed range).
_CONSTANTS = {
    "region": ("pos", "> 0"),
    "dt": ("pos", "> 0"),
    "salvage_radius": ("pos", "> 0"),
    "collision_radius": ("pos", "> 0"),
    "core_radius": ("pos", "> 0"),
    "drag": ("nonneg", ">= 0"),
    "decay": ("unit", "in [0, 1]"),
}
_TOP_KEYS = set(_CONSTANTS) | {"max_steps", "current_model", "current", "auvs", "targets",
                               "eddies", "forecast"}
_FORECAST_KEYS = ("current", "eddies", "error")
_ERROR_KEYS = tuple(f.name for f in dataclasses.fields(ForecastErrorConfig)) + ("seed",)
_AUV_KEYS = {"pos": True, "speed": True, "power": True, "energy": False}
_TARGET_KEYS = {"pos": True, "weight": True, "emergency": True}
_EDDY_KEYS = {"center": True, "strength": True, "a": False}


def _number(value, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"scenario field '{field}' must be a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise ScenarioError(f"scenario field '{field}' must be finite, got {value!r}")
    return x


def _ranged(value, field: str, rule: str, allowed: str) -> float:
    x = _number(value, field)
    ok = {"pos": x > 0, "nonneg": x >= 0, "unit": 0 <= x <= 1, "any": True}[rule]
    if not ok:
        raise ScenarioError(f"scenario field '{field}' must be {allowed}, got {value!r}")
    return x


def _vector(value, field: str, region: float | None) -> list[float]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ScenarioError(f"scenario field '{field}' must be a list of 2 numbers [x, y], got {value!r}")
    xy = [_number(v, f"{field}[{k}]") for k, v in enumerate(value)]
    if region is not None and not all(0.0 <= c <= region for c in xy):
        raise ScenarioError(
            f"scenario field '{field}' must lie in the region [0, {region:g}] x [0, {region:g}], got {value!r}"
        )
    return xy


def _entries(data: dict, key: str, allowed: dict, allow_empty: bool) -> list[dict]:
    if key not in data:
        hint = " (give [] for still water)" if key == "eddies" else ""
        raise ScenarioError(f"scenario is missing field '{key}'{hint}")
    items = data[key]
    if not isinstance(items, list):
        raise ScenarioError(f"scenario field '{key}' must be a list of objects, got {type(items).__name__}")
    if not items and not allow_empty:
        raise ScenarioError(f"scenario field '{key}' must hold at least one entry, got []")
    for i, item in enumerate(items):
        if not isinstance(item, dict):
            raise ScenarioError(f"scenario field '{key}[{i}]' must be an object, got {item!r}")
        unknown = sorted(set(item) - set(allowed))
        if unknown:
            raise ScenarioError(
                f"scenario field '{key}[{i}]' has unknown key '{unknown[0]}' (allowed: {', '.join(allowed)})"
            )
        for name, required in allowed.items():
            if required and name not in item:
                raise ScenarioError(f"scenario field '{key}[{i}].{name}' is missing")
    return items


def _eddy_arrays(eddies: list[dict], region: float):
    """Centres, strengths and paper-model coefficients of validated ``eddies`` entries."""
    e_c = [_vector(e["center"], f"eddies[{i}].center", region) for i, e in enumerate(eddies)]
    e_g = [_ranged(e["strength"], f"eddies[{i}].strength", "any", "finite") for i, e in enumerate(eddies)]
    e_a = [
        _vector(e["a"], f"eddies[{i}].a", None) if "a" in e else [g, g]
        for i, (e, g) in enumerate(zip(eddies, e_g))
    ]
    return e_c, e_g, e_a


def _inside(prefix: str, parse, *args, **kwargs):
    """``parse(*args)`` with every field its errors name put under ``prefix`` (``forecast.``)."""
    try:
        return parse(*args, **kwargs)
    except ScenarioError as err:
        raise ScenarioError(str(err).replace("scenario field '", f"scenario field '{prefix}", 1)
                            .replace("scenario is missing field '",
                                     f"scenario is missing field '{prefix}", 1)) from None


def _keyed_object(obj, field: str, allowed) -> dict:
    """``obj`` checked to be a JSON object whose keys are all ``allowed``."""
    if not isinstance(obj, dict):
        raise ScenarioError(f"scenario field '{field}' must be an object, got {obj!r}")
    unknown = sorted(set(obj) - set(allowed))
    if unknown:
        raise ScenarioError(f"scenario field '{field}' has unknown key '{unknown[0]}' "
                            f"(allowed: {', '.join(allowed)})")
    return obj


def _error_config(obj) -> tuple[ForecastErrorConfig, int]:
    _keyed_object(obj, "forecast.error", _ERROR_KEYS)
    seed = obj.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**31:
        raise ScenarioError(f"scenario field 'forecast.error.seed' must be an integer in "
                            f"0..{2**31 - 1}, got {seed!r}")
    fields = {k: v for k, v in obj.items() if k != "seed"}
    if isinstance(fields.get("modes"), float) and fields["modes"].is_integer():
        fields["modes"] = int(fields["modes"])
    try:
        config = ForecastErrorConfig(**fields).validate()
    except ValueError as err:
        raise ScenarioError(f"scenario {str(err).replace('forecast error field', 'field', 1)}"
                            .replace("field '", "field 'forecast.error.", 1)) from None
    return config, seed


def parse_forecast(obj, truth: EnvParams, base_dir=None) -> EnvParams:
    """``truth`` with the forecast of a scenario file's ``"forecast"`` object.

    The object holds up to three keys, each optional: ``"current"`` (the forecast's own
    current model, an object as the scenario's ``"current"``), ``"eddies"`` (its own eddies,
    entries as the scenario's) and ``"error"`` (a random error drawn from ``"seed"`` around
    that model: the fields of :class:`~apaa_jax.env.forecast.ForecastErrorConfig`). What is
    left out is the truth's; ``{}`` is a perfect forecast.
    """
    _keyed_object(obj, "forecast", _FORECAST_KEYS)
    region = float(truth.region)
    model = truth
    if "eddies" in obj:
        eddies = _inside("forecast.", _entries, obj, "eddies", _EDDY_KEYS, allow_empty=True)
        e_c, e_g, e_a = _inside("forecast.", _eddy_arrays, eddies, region)
        sc = truth.scenario.replace(
            eddy_center=np.array(e_c, np.float32).reshape(-1, 2),
            eddy_strength=np.array(e_g, np.float32).reshape(-1),
            eddy_coef=np.array(e_a, np.float32).reshape(-1, 2))
        model = model.replace(scenario=jax.tree.map(jax.numpy.asarray, sc))
    if "current" in obj:
        cur_model, current = _inside("forecast.", parse_current, obj["current"], region=region,
                                     num_eddies=model.scenario.num_eddies, base_dir=base_dir)
        model = model.replace(current_model=cur_model, current=current)
    if "error" in obj:
        config, seed = _error_config(obj["error"])
        try:
            forecast = draw_forecast(jax.random.PRNGKey(seed), model, config).forecast
        except ValueError as err:
            raise ScenarioError(f"scenario field 'forecast.error': {err}") from None
    else:
        forecast = perfect_forecast(model)
    source = {}
    if "current" in obj:
        source["current"] = current_to_dict(model)
    for key in ("eddies", "error"):
        if key in obj:
            source[key] = obj[key]
    return truth.replace(forecast=forecast.replace(source=json.dumps(source)))


def params_from_dict(data: dict, base_dir=None) -> EnvParams:
    """Validate a scenario dict and build its :class:`EnvParams`; raises :class:`ScenarioError`.

    ``base_dir``: the folder a relative ``current.path`` is read from (the scenario file's
    folder when read by :func:`load_scenario`; default the working directory).
    """
    if not isinstance(data, dict):
        raise ScenarioError(f"a scenario must be a JSON object, got {type(data).__name__}")
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise ScenarioError(
            f"scenario has unknown field '{unknown[0]}' (allowed: {', '.join(sorted(_TOP_KEYS))})"
        )
    defaults = EnvParams(scenario=None)
    consts = {}
    for name, (rule, allowed) in _CONSTANTS.items():
        consts[name] = _ranged(data.get(name, getattr(defaults, name)), name, rule, allowed)
    max_steps = data.get("max_steps", defaults.max_steps)
    if isinstance(max_steps, bool) or not isinstance(max_steps, (int, float)) or (
        isinstance(max_steps, float) and not (math.isfinite(max_steps) and max_steps.is_integer())
    ):
        raise ScenarioError(f"scenario field 'max_steps' must be an integer >= 1, got {max_steps!r}")
    if int(max_steps) < 1:
        raise ScenarioError(f"scenario field 'max_steps' must be an integer >= 1, got {max_steps!r}")
    model = data.get("current_model", defaults.current_model)
    if model not in STEADY_MODELS:
        raise ScenarioError(f"scenario field 'current_model' must be one of {list(STEADY_MODELS)}, got {model!r} "
                            "(the unsteady and gridded models go in a 'current' object)")
    region = consts["region"]

    auvs = _entries(data, "auvs", _AUV_KEYS, allow_empty=False)
    targets = _entries(data, "targets", _TARGET_KEYS, allow_empty=False)
    eddies = _entries(data, "eddies", _EDDY_KEYS, allow_empty=True)
    a_pos = [_vector(a["pos"], f"auvs[{i}].pos", region) for i, a in enumerate(auvs)]
    a_speed = [_ranged(a["speed"], f"auvs[{i}].speed", "pos", "> 0") for i, a in enumerate(auvs)]
    a_power = [_ranged(a["power"], f"auvs[{i}].power", "pos", "> 0") for i, a in enumerate(auvs)]
    a_energy = [
        _ranged(a.get("energy", DEFAULT_ENERGY), f"auvs[{i}].energy", "pos", "> 0")
        for i, a in enumerate(auvs)
    ]
    t_pos = [_vector(t["pos"], f"targets[{i}].pos", region) for i, t in enumerate(targets)]
    t_w = [_ranged(t["weight"], f"targets[{i}].weight", "pos", "> 0") for i, t in enumerate(targets)]
    t_e = [_ranged(t["emergency"], f"targets[{i}].emergency", "pos", "> 0") for i, t in enumerate(targets)]
    e_c, e_g, e_a = _eddy_arrays(eddies, region)
    scenario = make_scenario(
        auv_pos=np.array(a_pos, np.float32).reshape(-1, 2),
        auv_speed=a_speed,
        auv_power=a_power,
        auv_energy=a_energy,
        target_pos=np.array(t_pos, np.float32).reshape(-1, 2),
        target_weight=t_w,
        target_emergency=t_e,
        eddy_center=np.array(e_c, np.float32).reshape(-1, 2),
        eddy_strength=np.array(e_g, np.float32).reshape(-1),
        eddy_coef=np.array(e_a, np.float32).reshape(-1, 2),
    )
    current = None
    if "current" in data:
        cur_model, current = parse_current(data["current"], region=region,
                                           num_eddies=len(eddies), base_dir=base_dir)
        # Every model but "paper" reads eddies (if at all) as vortices, so a file's
        # "current_model" may stay "vortex" beside a "current" object, but may not contradict it.
        reading = "paper" if cur_model == "paper" else "vortex"
        if "current_model" in data and model != reading:
            raise ScenarioError(
                f"scenario field 'current_model' is {model!r} but 'current.model' is "
                f"{cur_model!r}, which reads eddies as {reading!r}; give the model in 'current' alone"
            )
        model = cur_model
    params = EnvParams(scenario=scenario, max_steps=int(max_steps), current_model=model,
                       current=current, **consts)
    if "forecast" in data:
        params = parse_forecast(data["forecast"], params, base_dir=base_dir)
    return params


def params_to_dict(params: EnvParams) -> dict:
    """The JSON form of a (single, unbatched) :class:`EnvParams`."""
    sc = jax.tree.map(np.asarray, params.scenario)
    # The shortest decimal that reads back as the same float32, so files round-trip exactly.
    fl = lambda x: float(str(np.float32(x)))  # noqa: E731
    out = {name: float(getattr(params, name)) for name in _CONSTANTS}
    out["max_steps"] = int(params.max_steps)
    current = current_to_dict(params)
    if current is None:
        out["current_model"] = params.current_model
    else:  # the unsteady and gridded models are named in "current" alone
        out["current"] = current
    out["auvs"] = [
        {"pos": [fl(p[0]), fl(p[1])], "speed": fl(s), "power": fl(w), "energy": fl(e)}
        for p, s, w, e in zip(sc.auv_pos, sc.auv_speed, sc.auv_power, sc.auv_energy)
    ]
    out["targets"] = [
        {"pos": [fl(p[0]), fl(p[1])], "weight": fl(w), "emergency": fl(e)}
        for p, w, e in zip(sc.target_pos, sc.target_weight, sc.target_emergency)
    ]
    out["eddies"] = [
        {"center": [fl(c[0]), fl(c[1])], "strength": fl(g), "a": [fl(a[0]), fl(a[1])]}
        for c, g, a in zip(sc.eddy_center, sc.eddy_strength, sc.eddy_coef)
    ]
    if params.forecast is not None:
        if not params.forecast.source:
            raise ScenarioError("a forecast built in code (no 'forecast' object) cannot be "
                                "written to a scenario file; give it in the file instead")
        out["forecast"] = json.loads(params.forecast.source)
    return out


def load_scenario(path: str | os.PathLike) -> EnvParams:
    """Read and validate a scenario JSON file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise ScenarioError(f"cannot read scenario file '{path}': {err.strerror or err}") from err
    except UnicodeDecodeError as err:
        raise ScenarioError(f"scenario file '{path}' is not valid JSON (not UTF-8 text): {err}") from err
    try:
        data = json.loads(text, parse_constant=lambda c: float(c))
    except json.JSONDecodeError as err:
        raise ScenarioError(f"scenario file '{path}' is not valid JSON: {err}") from err
    try:
        return params_from_dict(data, base_dir=path.parent)
    except ScenarioError as err:
        raise ScenarioError(f"{path}: {err}") from None


def save_scenario(path: str | os.PathLike, params: EnvParams) -> None:
    """Write ``params`` as a scenario JSON file (round-trips through :func:`load_scenario`).

    A grid current's file is named relative to the scenario file's folder.
    """
    path = Path(path)
    data = params_to_dict(params)
    for holder in (data, data.get("forecast", {})):
        if "path" in holder.get("current", {}):
            holder["current"]["path"] = os.path.relpath(holder["current"]["path"],
                                                        path.parent.resolve())
    path.write_text(json.dumps(data, indent=2) + "\n")


def resolve_scenario(spec: str, seed: int = 0,
                     random_config: RandomScenarioConfig = RandomScenarioConfig()) -> EnvParams:
    """``"paper"`` (Tables 6-8), ``"paper-eddies-K"`` (the paper scenario with eddy layout
    ``K``, :func:`~apaa_jax.env.scenarios.paper_eddy_layout`), ``"random"`` (Sec. 6.1, drawn
    from ``seed``) or a JSON path."""
    if spec == "paper":
        return paper_params()
    if spec.startswith(EDDY_LAYOUT_PREFIX) and not Path(spec).exists():
        k = spec[len(EDDY_LAYOUT_PREFIX):]
        if not k.isdigit() or int(k) < 1:
            raise ScenarioError(f"--scenario {EDDY_LAYOUT_PREFIX}K needs an integer layout K >= 1, "
                                f"got '{spec}'")
        return paper_eddy_layout(int(k))
    if spec == "random":
        return random_params(jax.random.PRNGKey(seed), random_config)
    if not Path(spec).exists():
        raise ScenarioError(f"--scenario must be 'paper', '{EDDY_LAYOUT_PREFIX}K' (K >= 1), "
                            f"'random' or an existing JSON file, got '{spec}'")
    return load_scenario(spec)
