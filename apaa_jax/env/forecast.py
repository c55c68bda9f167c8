"""The forecast: the current field every decision reads, beside the truth that moves the sea.

An AUV fleet plans on a forecast (a HYCOM or Copernicus product, say) and is moved by the true
current. :class:`~apaa_jax.env.params.EnvParams` carries both: the truth (``current_model``,
``current`` and the scenario's eddies, read by :func:`~apaa_jax.env.current.current_at`) and
an optional :class:`Forecast`. Observations, entity features, steering, the allocators, the
planner's bounds and the learned networks read :func:`forecast_at`; the dynamics read
:func:`world_at`, which is the truth unless ``params.moves_by == "forecast"`` (the model
world a planner imagines, :func:`forecast_world`). Without a forecast (``forecast=None``, the
default) :func:`forecast_at` *is* :func:`current_at`, so every result is bit-identical to a
perfect forecast.

A forecast is a field of its own (a second current spec or grid, or the truth's own model
with its eddies displaced and rescaled) plus an optional smooth random error
(:class:`ErrorModes`, drawn by :func:`draw_forecast`). ``docs/forecast.md`` gives the rules
and the study.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
from flax import struct

from apaa_jax.env.current import current_at

MOVES_BY = ("truth", "forecast")
"""What moves the AUVs and targets: the true field (every episode that is scored) or the
forecast (the model world a planner or a rollout search imagines, :func:`forecast_world`)."""


@struct.dataclass
class ErrorModes:
    """A smooth, divergence-free random velocity field: ``K`` Fourier modes of a stream function.

    ``psi(x, t) = A sqrt(2 / K) sum_k cos(k_k . (x - V t) + phi_k)`` and the error velocity is
    ``(-d psi / dy, d psi / dx)``. With the wavevectors drawn from ``N(0, I / l^2)`` the field's
    covariance is Gaussian with correlation length ``l``; ``A = rms sqrt(K / sum_k |k_k|^2)``
    makes the mean square error speed, averaged over the phases, exactly ``rms^2`` at every
    point (:func:`draw_forecast`).
    """

    wavevector: jnp.ndarray
    """``(K, 2)`` wavevectors ``k_k`` [rad/m]."""
    phase: jnp.ndarray
    """``(K,)`` phases ``phi_k`` [rad]."""
    amplitude: jnp.ndarray
    """``A`` [m^2/s]: the stream function's amplitude (0: no error)."""
    drift: jnp.ndarray
    """``(2,)`` velocity ``V`` [m/s] at which the error pattern moves (0: a frozen pattern)."""


@struct.dataclass
class Forecast:
    """The field decisions read: a model of its own and an optional random error on top."""

    eddy_center: jnp.ndarray
    """``(m, 2)`` the forecast's eddy centres [m] (the truth's, possibly displaced)."""
    eddy_strength: jnp.ndarray
    """``(m,)`` the forecast's vortex strengths ``G`` (the truth's, possibly rescaled)."""
    eddy_coef: jnp.ndarray
    """``(m, 2)`` the forecast's paper-model coefficients ``a`` (rescaled with ``G``)."""
    current: object = None
    """The forecast model's array parameters, as ``EnvParams.current`` (``None`` for the
    steady eddies)."""
    error: ErrorModes | None = None
    """A smooth random error added to the forecast model's field; ``None``: none."""
    current_model: str = struct.field(pytree_node=False, default="vortex")
    """The forecast's current model (one of ``apaa_jax.env.current.CURRENT_MODELS``)."""
    source: str = struct.field(pytree_node=False, default="")
    """The scenario file's ``forecast`` object (JSON) it was read from, so a scenario can be
    written back; empty for forecasts built in code."""


def perfect_forecast(params) -> Forecast:
    """A forecast equal to the truth of ``params`` (the same model, eddies and parameters, no
    error): every decision reads the same values as with ``forecast=None``."""
    sc = params.scenario
    return Forecast(eddy_center=sc.eddy_center, eddy_strength=sc.eddy_strength,
                    eddy_coef=sc.eddy_coef, current=params.current, error=None,
                    current_model=params.current_model)


def forecast_model(params):
    """``params`` with its truth replaced by the forecast's model (no error term, no
    forecast): what :func:`~apaa_jax.env.current.current_at` reads as the forecast's field."""
    fc = params.forecast
    sc = params.scenario.replace(eddy_center=fc.eddy_center, eddy_strength=fc.eddy_strength,
                                 eddy_coef=fc.eddy_coef)
    return params.replace(scenario=sc, current=fc.current, current_model=fc.current_model,
                          forecast=None, moves_by="truth")


def error_velocity(points, error: ErrorModes, t=None):
    """The error field of ``error`` at ``points`` (``(P, 2)`` -> ``(P, 2)``) and time ``t`` [s]."""
    t = jnp.asarray(0.0 if t is None else t, jnp.float32)
    k = error.wavevector
    shifted = points - t * error.drift
    # (P, K) phases; the modes are few and static, the points many.
    arg = shifted @ k.T + error.phase
    s = jnp.sin(arg) * (error.amplitude * math.sqrt(2.0 / k.shape[0]))
    # u = -d psi / dy = A' sum k_y sin,  v = d psi / dx = -A' sum k_x sin.
    return jnp.stack([s @ k[:, 1], -(s @ k[:, 0])], axis=-1)


def error_speed_bound(error: ErrorModes):
    """``max |error|`` over space and time is at most ``|A| sqrt(2 / K) sum_k |k_k|``."""
    k = error.wavevector
    return jnp.abs(error.amplitude) * math.sqrt(2.0 / k.shape[0]) * jnp.sum(
        jnp.linalg.norm(k, axis=-1))


def forecast_at(points, params, t=None):
    """The field every decision reads (``(P, 2)`` -> ``(P, 2)``): the truth when
    ``params.forecast`` is ``None``, else the forecast's model plus its error."""
    if params.forecast is None:
        return current_at(points, params, t)
    base = current_at(points, forecast_model(params), t)
    if params.forecast.error is None:
        return base
    return base + error_velocity(points, params.forecast.error, t)


def world_at(points, params, t=None):
    """The field that moves the AUVs and targets: the truth, or the forecast in the world a
    planner imagines (``params.moves_by == "forecast"``)."""
    if params.moves_by not in MOVES_BY:
        raise ValueError(f"EnvParams.moves_by must be one of {MOVES_BY}, got {params.moves_by!r}")
    if params.moves_by == "forecast":
        return forecast_at(points, params, t)
    return current_at(points, params, t)


def forecast_world(params):
    """``params`` in which the forecast also moves the sea: the model a planner or a rollout
    search simulates. Without a forecast this is ``params`` itself (bit-identical plans)."""
    if params.forecast is None:
        return params
    return params.replace(moves_by="forecast")


def world_model(params):
    """``(params, error)``: the params whose :func:`current_at` is the base of the field that
    moves the sea (:func:`world_at`) and the error on top of it (``None``: none), for bounds."""
    if params.moves_by == "forecast" and params.forecast is not None:
        return forecast_model(params), params.forecast.error
    return params.replace(forecast=None), None


MAX_MODES = 1024
"""The most Fourier modes a random error may have (each costs ``P`` sines per step)."""


@dataclasses.dataclass(frozen=True)
class ForecastErrorConfig:
    """How a forecast is drawn from the truth (:func:`draw_forecast`); all zero: perfect.

    Every parameter is a named scenario field (``docs/forecast.md``)."""

    rms: float = 0.0
    """RMS speed [m/s] of the smooth random error field (phase-averaged, at every point)."""
    correlation_length: float = 2.0
    """Correlation length ``l`` [m] of the random error (Gaussian covariance)."""
    drift_speed: float = 0.0
    """Speed [m/s] at which the error pattern drifts, in a direction drawn per forecast."""
    eddy_shift: float = 0.0
    """Standard deviation [m] of each eddy centre's displacement, per axis (eddy models)."""
    strength_error: float = 0.0
    """Log-normal spread of each eddy's strength: ``G_f = G exp(strength_error z)``, ``z ~
    N(0, 1)`` (eddy models; the sign, the turning sense, is kept)."""
    modes: int = 32
    """Fourier modes ``K`` of the random error (more: closer to a Gaussian field)."""

    def validate(self) -> ForecastErrorConfig:
        """Raise ``ValueError`` naming the first field out of its allowed range."""
        for name in ("rms", "drift_speed", "eddy_shift", "strength_error"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                    math.isfinite(v) and v >= 0):
                raise ValueError(f"forecast error field '{name}' must be a finite number >= 0, "
                                 f"got {v!r}")
        length = self.correlation_length
        if isinstance(length, bool) or not isinstance(length, (int, float)) or not (
                math.isfinite(length) and length > 0):
            raise ValueError(f"forecast error field 'correlation_length' must be a finite "
                             f"number > 0 [m], got {length!r}")
        if isinstance(self.modes, bool) or not isinstance(self.modes, int) or not (
                1 <= self.modes <= MAX_MODES):
            raise ValueError(f"forecast error field 'modes' must be an integer in 1..{MAX_MODES}, "
                             f"got {self.modes!r}")
        return self

    @property
    def is_perfect(self) -> bool:
        """Whether this config draws no error at all."""
        return self.rms == 0 and self.eddy_shift == 0 and self.strength_error == 0


EDDY_MODELS = ("vortex", "paper", "moving_eddies")
"""Current models whose field is made of the scenario's eddies (shifts and rescales apply)."""


def draw_error_modes(key, rms, config: ForecastErrorConfig) -> ErrorModes:
    """The random error of :class:`ErrorModes` with RMS speed ``rms`` (may be traced)."""
    k_wave, k_phase, k_dir = jax.random.split(key, 3)
    k = jax.random.normal(k_wave, (config.modes, 2), jnp.float32) / config.correlation_length
    phase = jax.random.uniform(k_phase, (config.modes,), jnp.float32, 0.0, 2.0 * math.pi)
    k2 = jnp.sum(k * k)
    amplitude = jnp.asarray(rms, jnp.float32) * jnp.sqrt(config.modes / jnp.maximum(k2, 1e-30))
    angle = jax.random.uniform(k_dir, (), jnp.float32, 0.0, 2.0 * math.pi)
    drift = config.drift_speed * jnp.stack([jnp.cos(angle), jnp.sin(angle)])
    return ErrorModes(wavevector=k, phase=phase, amplitude=amplitude, drift=drift)


def draw_forecast(key, params, config: ForecastErrorConfig, rms=None):
    """``params`` with a forecast drawn around its truth (jittable; vmappable over ``key`` and
    ``params``): the truth's model with each eddy centre displaced by ``N(0, eddy_shift^2)``
    per axis and each strength scaled by ``exp(strength_error z)``, plus the random error of
    RMS ``rms`` (default ``config.rms``; an array lets each episode draw its own level).

    Raises ``ValueError`` when ``config`` is out of range, or shifts or rescales eddies of a
    model that has none.
    """
    config.validate()
    if (config.eddy_shift or config.strength_error) and params.current_model not in EDDY_MODELS:
        raise ValueError(f"forecast error fields 'eddy_shift' and 'strength_error' act on eddies; "
                         f"the {params.current_model!r} current has none (use 'rms')")
    k_shift, k_scale, k_error = jax.random.split(key, 3)
    sc = params.scenario
    shift = config.eddy_shift * jax.random.normal(k_shift, sc.eddy_center.shape, jnp.float32)
    scale = jnp.exp(config.strength_error
                    * jax.random.normal(k_scale, sc.eddy_strength.shape, jnp.float32))
    error = draw_error_modes(k_error, config.rms if rms is None else rms, config)
    forecast = Forecast(eddy_center=sc.eddy_center + shift,
                        eddy_strength=sc.eddy_strength * scale,
                        eddy_coef=sc.eddy_coef * scale[..., None], current=params.current,
                        error=error, current_model=params.current_model)
    return params.replace(forecast=forecast)


FORECAST_SEED_STREAM = 0x46435354
"""Folded into a scenario's index to key its forecast, so the forecasts of one ``seed`` are a
stream apart from the scenarios themselves."""


def forecast_batch(params_batch, config: ForecastErrorConfig, seed: int = 0):
    """A batch of params (leading axis ``n``) with forecast ``i`` drawn from
    ``fold_in(fold_in(PRNGKey(seed), FORECAST_SEED_STREAM), i)`` (:func:`draw_forecast`): the
    same scenario index gets the same forecast error whatever the batch size."""
    n = jax.tree.leaves(params_batch.scenario)[0].shape[0]
    base = jax.random.fold_in(jax.random.PRNGKey(seed), FORECAST_SEED_STREAM)
    keys = jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.arange(n))
    return jax.vmap(lambda k, p: draw_forecast(k, p, config))(keys, params_batch)
