"""Forecast error: decisions read the forecast, the truth moves the sea (docs/forecast.md)."""

from __future__ import annotations

import dataclasses
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apaa_jax.env import ScenarioError, params_from_dict, params_to_dict, reset, step
from apaa_jax.env.current import DoubleGyre, current_at
from apaa_jax.env.entities import entity_observation
from apaa_jax.env.forecast import (
    ErrorModes,
    Forecast,
    ForecastErrorConfig,
    draw_error_modes,
    draw_forecast,
    error_speed_bound,
    error_velocity,
    forecast_at,
    forecast_batch,
    forecast_model,
    forecast_world,
    perfect_forecast,
    world_at,
)
from apaa_jax.env.observation import observe
from apaa_jax.env.scenarios import paper_params, random_params
from apaa_jax.planning.beam import beam_search, current_speed_bound, replay_check
from apaa_jax.planning.improve import improve_choice
from apaa_jax.play.rollout import replay, rollout
from apaa_jax.policies import CLASSICAL
from apaa_jax.policies.coalition import coalition_plan

KEY = jax.random.PRNGKey(0)


def _mode(k, phase, amplitude, drift=(0.0, 0.0)):
    return ErrorModes(wavevector=jnp.asarray(k, jnp.float32).reshape(-1, 2),
                      phase=jnp.asarray(phase, jnp.float32).reshape(-1),
                      amplitude=jnp.float32(amplitude), drift=jnp.asarray(drift, jnp.float32))


def _noisy(params, rms=1.0, seed=1, **fields):
    return draw_forecast(jax.random.PRNGKey(seed), params,
                         ForecastErrorConfig(rms=rms, **fields))


def _shifted(params, shift, seed):
    """A forecast of displaced eddies and no error term at all: it and a truth equal to it
    compile to the same operations, so they agree bit for bit on any CPU."""
    fc = _noisy(params, rms=0.0, eddy_shift=shift, seed=seed)
    return fc.replace(forecast=fc.forecast.replace(error=None))


# ------------------------------------------------------------------ the error field by hand
def test_one_mode_along_x_by_hand():
    # psi = A sqrt(2) cos(x): u = -dpsi/dy = 0, v = dpsi/dx = -A sqrt(2) sin(x).
    e = _mode([[1.0, 0.0]], [0.0], 0.5)
    pts = jnp.asarray([[math.pi / 2, 3.0], [0.0, 1.0], [math.pi / 6, 0.0]], jnp.float32)
    want = np.array([[0.0, -0.5 * math.sqrt(2)], [0.0, 0.0], [0.0, -0.25 * math.sqrt(2)]])
    np.testing.assert_allclose(error_velocity(pts, e), want, atol=1e-6)


def test_one_mode_along_y_with_phase_and_drift_by_hand():
    # psi = A sqrt(2) cos(2 (y - V_y t) + pi/2): u = -dpsi/dy = 2 A sqrt(2) sin(2 (y - V_y t)
    # + pi/2) = 2 A sqrt(2) cos(2 (y - V_y t)); v = 0. The pattern moves at V.
    e = _mode([[0.0, 2.0]], [math.pi / 2], 0.25, drift=(0.0, 0.5))
    pts = jnp.asarray([[1.0, 0.0], [4.0, 1.0]], jnp.float32)
    t = 2.0  # y - V_y t = -1 and 0
    want = np.array([[2 * 0.25 * math.sqrt(2) * math.cos(-2.0), 0.0],
                     [2 * 0.25 * math.sqrt(2), 0.0]])
    np.testing.assert_allclose(error_velocity(pts, e, t), want, atol=1e-6)
    # Frozen in its own frame: the point that moved with the drift sees what it saw at t = 0.
    np.testing.assert_allclose(error_velocity(pts + t * e.drift, e, t), error_velocity(pts, e),
                               atol=1e-6)


def test_two_modes_add_with_the_sqrt_two_over_k_norm():
    e = _mode([[1.0, 0.0], [0.0, 1.0]], [0.0, 0.0], 1.0)
    p = jnp.asarray([[math.pi / 2, math.pi / 2]], jnp.float32)
    # Each mode alone carries sqrt(2/1); together sqrt(2/2) = 1 each: u = sin(y), v = -sin(x).
    np.testing.assert_allclose(error_velocity(p, e), [[1.0, -1.0]], atol=1e-6)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), length=st.floats(0.3, 5.0))
def test_error_is_divergence_free_and_below_its_bound(seed, length):
    cfg = ForecastErrorConfig(rms=0.3, correlation_length=length, modes=8)
    e = draw_error_modes(jax.random.PRNGKey(seed), 0.3, cfg)
    f = lambda p: error_velocity(p[None], e, 1.5)[0]  # noqa: E731
    pts = jax.random.uniform(jax.random.PRNGKey(seed + 1), (16, 2), jnp.float32, 0.0, 10.0)
    jac = jax.vmap(jax.jacfwd(f))(pts)  # (16, 2, 2): d(u, v) / d(x, y)
    scale = float(jnp.max(jnp.abs(jac))) + 1e-6
    np.testing.assert_allclose(jac[:, 0, 0] + jac[:, 1, 1], 0.0, atol=1e-5 * scale + 1e-6)
    speed = jnp.linalg.norm(error_velocity(pts, e, 1.5), axis=-1)
    assert float(jnp.max(speed)) <= float(error_speed_bound(e)) * (1 + 1e-5)


def test_amplitude_makes_the_phase_averaged_mean_square_speed_rms_squared():
    cfg = ForecastErrorConfig(rms=0.2, correlation_length=1.5, modes=16)
    e = draw_error_modes(jax.random.PRNGKey(3), 0.2, cfg)
    k2 = float(jnp.sum(e.wavevector**2))
    assert float(e.amplitude) == pytest.approx(0.2 * math.sqrt(16 / k2), rel=1e-6)
    # Over the phases (uniform, independent) the cross terms vanish at any point: average the
    # squared speed at one point over many phase draws with the wavevectors kept.
    phases = jax.random.uniform(jax.random.PRNGKey(4), (20000, 16), jnp.float32, 0.0,
                                2 * math.pi)
    point = jnp.asarray([[3.0, 7.0]], jnp.float32)
    sq = jax.vmap(lambda ph: jnp.sum(error_velocity(point, e.replace(phase=ph)) ** 2))(phases)
    assert float(jnp.mean(sq)) == pytest.approx(0.04, rel=0.03)


def test_correlation_length_scales_the_wavevectors():
    a = draw_error_modes(KEY, 0.1, ForecastErrorConfig(correlation_length=1.0, modes=4))
    b = draw_error_modes(KEY, 0.1, ForecastErrorConfig(correlation_length=4.0, modes=4))
    np.testing.assert_allclose(b.wavevector * 4.0, a.wavevector, rtol=1e-6)
    np.testing.assert_array_equal(a.phase, b.phase)
    # The same RMS: the amplitude grows with the length, A = rms sqrt(K / sum |k|^2).
    assert float(b.amplitude) == pytest.approx(4.0 * float(a.amplitude), rel=1e-5)


def test_speed_bound_by_hand():
    # One mode k = (3, 4): |error| <= |A| sqrt(2 / 1) 5; three modes: |A| sqrt(2 / 3) sum |k|.
    one = _mode([[3.0, 4.0]], [0.0], -0.5)
    assert float(error_speed_bound(one)) == pytest.approx(0.5 * math.sqrt(2.0) * 5.0, rel=1e-6)
    three = _mode([[3.0, 4.0], [1.0, 0.0], [0.0, 2.0]], [0.0, 1.0, 2.0], 0.5)
    assert float(error_speed_bound(three)) == pytest.approx(
        0.5 * math.sqrt(2.0 / 3.0) * 8.0, rel=1e-6)
    # The single mode reaches it where sin = 1: at k . x = pi / 2.
    x = jnp.asarray([[math.pi / 2 / 3.0, 0.0]], jnp.float32)
    assert float(jnp.linalg.norm(error_velocity(x, one))) == pytest.approx(
        float(error_speed_bound(one)), rel=1e-5)


def test_drift_directions_cover_the_circle():
    cfg = ForecastErrorConfig(drift_speed=1.0, modes=2)
    drift = jax.vmap(lambda k: draw_error_modes(k, 0.1, cfg).drift)(
        jax.random.split(KEY, 400))
    angle = np.mod(np.arctan2(drift[:, 1], drift[:, 0]), 2 * math.pi)
    # Uniform on [0, 2 pi): every quarter of the circle holds about a quarter of the draws.
    counts = np.histogram(angle, bins=4, range=(0, 2 * math.pi))[0]
    assert counts.min() > 70, counts


def test_drawn_forecast_follows_its_key_rule():
    """Each part of a forecast is drawn from its own third of ``split(key, 3)``: the eddy
    shift (added), the strength scale, the error modes."""
    params = paper_params()
    cfg = ForecastErrorConfig(rms=0.2, eddy_shift=0.7, strength_error=0.3, modes=4)
    key = jax.random.PRNGKey(21)
    fc = draw_forecast(key, params, cfg).forecast
    k_shift, k_scale, k_error = jax.random.split(key, 3)
    sc = params.scenario
    np.testing.assert_allclose(
        fc.eddy_center, sc.eddy_center + 0.7 * jax.random.normal(k_shift, (4, 2)), rtol=1e-6)
    np.testing.assert_allclose(
        fc.eddy_strength, sc.eddy_strength * jnp.exp(0.3 * jax.random.normal(k_scale, (4,))),
        rtol=1e-6)
    want = draw_error_modes(k_error, 0.2, cfg)
    for x, y in zip(jax.tree.leaves(fc.error), jax.tree.leaves(want)):
        np.testing.assert_array_equal(x, y)


def test_forecast_batch_key_rule_and_default_seed():
    batch = jax.vmap(lambda k: random_params(k))(jax.random.split(KEY, 3))
    cfg = ForecastErrorConfig(rms=0.2, modes=4)
    got = forecast_batch(batch, cfg)
    stream = jax.random.fold_in(jax.random.PRNGKey(0), 0x46435354)
    for i in range(3):
        one = draw_forecast(jax.random.fold_in(stream, i),
                            jax.tree.map(lambda x, i=i: x[i], batch), cfg).forecast
        np.testing.assert_array_equal(got.forecast.error.phase[i], one.error.phase)
        np.testing.assert_array_equal(got.forecast.error.wavevector[i], one.error.wavevector)


def test_drift_has_the_configured_speed_and_zero_rms_gives_zero_error():
    e = draw_error_modes(KEY, 0.0, ForecastErrorConfig(drift_speed=0.3, modes=4))
    assert float(jnp.linalg.norm(e.drift)) == pytest.approx(0.3, rel=1e-6)
    pts = jnp.asarray([[1.0, 2.0], [9.0, 0.5]], jnp.float32)
    np.testing.assert_array_equal(error_velocity(pts, e, 4.0), 0.0)


# -------------------------------------------------------------------------- the forecast
def test_perfect_forecast_reads_the_truth_bit_for_bit_for_every_model():
    base = paper_params()
    pts = jax.random.uniform(KEY, (64, 2), jnp.float32, 0.0, 10.0)
    gyre = DoubleGyre(amplitude=jnp.float32(0.3), epsilon=jnp.float32(0.25),
                      omega=jnp.float32(0.2), scale=jnp.float32(5.0))
    for params in (base, base.replace(current_model="paper"),
                   base.replace(current_model="double_gyre", current=gyre)):
        fc = params.replace(forecast=perfect_forecast(params))
        np.testing.assert_array_equal(forecast_at(pts, fc, 3.0), current_at(pts, params, 3.0))
        np.testing.assert_array_equal(world_at(pts, forecast_world(fc), 3.0),
                                      current_at(pts, params, 3.0))


def test_perfect_forecast_plays_every_allocator_bit_for_bit():
    params = random_params(jax.random.PRNGKey(5))
    fc = params.replace(forecast=perfect_forecast(params))
    for name in ("greedy", "assign", "coalition"):
        a = rollout(KEY, params, CLASSICAL[name])
        b = rollout(KEY, fc, CLASSICAL[name])
        for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
            np.testing.assert_array_equal(x, y)


def test_forecast_is_its_model_plus_the_error():
    params = paper_params()
    fc = _noisy(params, rms=0.3, eddy_shift=0.5, strength_error=0.2, drift_speed=0.4)
    pts = jax.random.uniform(KEY, (32, 2), jnp.float32, 0.0, 10.0)
    model = forecast_model(fc)
    assert model.forecast is None and model.moves_by == "truth"
    np.testing.assert_allclose(forecast_at(pts, fc, 2.0),
                               current_at(pts, model, 2.0)
                               + error_velocity(pts, fc.forecast.error, 2.0), rtol=1e-6)
    # The truth is untouched.
    np.testing.assert_array_equal(current_at(pts, fc, 2.0), current_at(pts, params, 2.0))


def test_eddy_shift_and_strength_error_keep_the_turning_sense():
    params = paper_params()
    fc = _noisy(params, rms=0.0, eddy_shift=0.5, strength_error=0.3, seed=7).forecast
    g0, g1 = np.asarray(params.scenario.eddy_strength), np.asarray(fc.eddy_strength)
    assert np.all(np.sign(g1) == np.sign(g0)) and not np.allclose(g0, g1)
    np.testing.assert_allclose(np.asarray(fc.eddy_coef), np.asarray(params.scenario.eddy_coef)
                               * (g1 / g0)[:, None], rtol=1e-6)
    shift = np.asarray(fc.eddy_center) - np.asarray(params.scenario.eddy_center)
    assert 0 < np.abs(shift).max() < 5 * 0.5
    # Zero shift and zero spread: the eddies are the truth's exactly.
    same = _noisy(params, rms=0.1).forecast
    np.testing.assert_array_equal(same.eddy_center, params.scenario.eddy_center)
    np.testing.assert_array_equal(same.eddy_strength, params.scenario.eddy_strength)


@pytest.mark.parametrize("fields, message", [
    ({"rms": -0.1}, "forecast error field 'rms' must be a finite number >= 0, got -0.1"),
    ({"rms": math.nan}, "forecast error field 'rms' must be a finite number >= 0, got nan"),
    ({"drift_speed": -1}, "forecast error field 'drift_speed' must be a finite number >= 0, "
                          "got -1"),
    ({"eddy_shift": True}, "forecast error field 'eddy_shift' must be a finite number >= 0, "
                           "got True"),
    ({"strength_error": "x"}, "forecast error field 'strength_error' must be a finite number "
                              ">= 0, got 'x'"),
    ({"correlation_length": 0.0}, "forecast error field 'correlation_length' must be a finite "
                                  "number > 0 [m], got 0.0"),
    ({"modes": 0}, "forecast error field 'modes' must be an integer in 1..1024, got 0"),
    ({"modes": 1025}, "forecast error field 'modes' must be an integer in 1..1024, got 1025"),
    ({"modes": 2.0}, "forecast error field 'modes' must be an integer in 1..1024, got 2.0"),
])
def test_bad_error_config_names_the_field_and_range(fields, message):
    with pytest.raises(ValueError) as err:
        ForecastErrorConfig(**fields).validate()
    assert str(err.value) == message


def test_edges_of_the_error_config_are_accepted():
    ForecastErrorConfig(rms=0.0, modes=1).validate()
    ForecastErrorConfig(modes=1024, correlation_length=1e-3).validate()
    assert ForecastErrorConfig().is_perfect
    assert not ForecastErrorConfig(strength_error=0.1).is_perfect


def test_eddy_errors_on_a_field_without_eddies_are_refused():
    gyre = DoubleGyre(amplitude=jnp.float32(0.3), epsilon=jnp.float32(0.25),
                      omega=jnp.float32(0.2), scale=jnp.float32(5.0))
    params = paper_params(current_model="double_gyre", current=gyre)
    with pytest.raises(ValueError, match="'eddy_shift' and 'strength_error' act on eddies; "
                                         "the 'double_gyre' current has none"):
        _noisy(params, eddy_shift=0.5)
    fc = _noisy(params, rms=0.1)
    assert fc.forecast.current_model == "double_gyre"
    # The forecast is the gyre (its own parameters) plus the error.
    pts = jnp.asarray([[2.0, 3.0], [8.0, 1.0]], jnp.float32)
    np.testing.assert_allclose(forecast_at(pts, fc, 4.0), current_at(pts, params, 4.0)
                               + error_velocity(pts, fc.forecast.error, 4.0), rtol=1e-6)


def test_a_second_field_as_forecast():
    """A forecast of another model: the decisions read a double gyre, the sea is the eddies."""
    params = paper_params()
    gyre = DoubleGyre(amplitude=jnp.float32(0.3), epsilon=jnp.float32(0.0),
                      omega=jnp.float32(0.0), scale=jnp.float32(10.0))
    fc = params.replace(forecast=Forecast(
        eddy_center=params.scenario.eddy_center, eddy_strength=params.scenario.eddy_strength,
        eddy_coef=params.scenario.eddy_coef, current=gyre, current_model="double_gyre"))
    pts = jnp.asarray([[2.0, 3.0], [8.0, 1.0]], jnp.float32)
    np.testing.assert_array_equal(
        forecast_at(pts, fc, 1.0),
        current_at(pts, params.replace(current_model="double_gyre", current=gyre), 1.0))
    np.testing.assert_array_equal(world_at(pts, fc, 1.0), current_at(pts, params))


def test_forecast_batch_draws_by_scenario_index():
    batch = jax.vmap(lambda k: random_params(k))(jax.random.split(KEY, 5))
    cfg = ForecastErrorConfig(rms=0.2, modes=4)
    big = forecast_batch(batch, cfg, seed=3)
    small = forecast_batch(jax.tree.map(lambda x: x[:2], batch), cfg, seed=3)
    np.testing.assert_array_equal(big.forecast.error.phase[:2], small.forecast.error.phase)
    other = forecast_batch(batch, cfg, seed=4)
    assert not np.array_equal(big.forecast.error.phase, other.forecast.error.phase)
    # Each scenario its own error, each drawn around its own eddies.
    assert not np.array_equal(big.forecast.error.phase[0], big.forecast.error.phase[1])


# --------------------------------------------------- decisions change, the physics does not
def _strong(params):
    return _noisy(params, rms=1.0, seed=11, eddy_shift=2.0)


def test_step_with_the_same_actions_ignores_the_forecast():
    params = random_params(jax.random.PRNGKey(8))
    fc = _strong(params)
    _, s0 = reset(None, params)
    actions = jnp.asarray([3, 9, 14], jnp.int32)
    _, a, ra, da, _ = step(None, s0, actions, params)
    obs_f, b, rb, db, _ = step(None, s0, actions, fc)
    for x, y in zip(jax.tree.leaves((a, ra, da)), jax.tree.leaves((b, rb, db))):
        np.testing.assert_array_equal(x, y)
    # ... while what the AUVs observe (the current at them) is the forecast's.
    assert not np.array_equal(obs_f, observe(b, params))


def test_replay_of_actions_stays_on_the_truth():
    params = random_params(jax.random.PRNGKey(9))
    acts = rollout(KEY, params, CLASSICAL["coalition"])[2].actions
    _, truth, _ = replay(params, acts)
    _, with_fc, _ = replay(_strong(params), acts)
    for x, y in zip(jax.tree.leaves(truth.metrics), jax.tree.leaves(with_fc.metrics)):
        np.testing.assert_array_equal(x, y)


def test_every_decision_reads_the_forecast():
    params = random_params(jax.random.PRNGKey(10))
    fc = _strong(params)
    _, s0 = reset(None, params)
    # The entity features and the steering of every current-aware allocator change ...
    assert not np.array_equal(entity_observation(s0, params).target,
                              entity_observation(s0, fc).target)
    # (their actions are 17 headings, so compare whole episodes, not one step)
    for name in ("greedy", "assign", "coalition"):
        a = rollout(KEY, params, CLASSICAL[name])[2].actions
        b = rollout(KEY, fc, CLASSICAL[name])[2].actions
        assert not np.array_equal(a, b), name
    # ... and heading, which never reads the current, does not.
    np.testing.assert_array_equal(rollout(KEY, params, CLASSICAL["heading"])[2].actions,
                                  rollout(KEY, fc, CLASSICAL["heading"])[2].actions)
    # With a perfect forecast the allocation is the truth's, target for target.
    np.testing.assert_array_equal(
        coalition_plan(s0, params),
        coalition_plan(s0, fc.replace(forecast=perfect_forecast(params))))


def test_rollout_search_imagines_the_forecast():
    """Trials in the forecast world equal trials in a truth that *is* that forecast."""
    params = random_params(jax.random.PRNGKey(12))
    fc = _shifted(params, 3.0, seed=2)  # a displaced field, no error term
    as_truth = forecast_model(fc)
    _, s0 = reset(None, params)
    base = CLASSICAL["greedy"]
    cands = jnp.tile(jnp.arange(4, dtype=jnp.int32)[None], (3, 1))
    np.testing.assert_array_equal(improve_choice(s0, fc, cands, base),
                                  improve_choice(s0, as_truth, cands, base))
    # A privileged search (imagine=False) plays its trials in the truth instead.
    truth_choice = improve_choice(s0, params, cands, base)
    privileged = improve_choice(s0, fc.replace(forecast=perfect_forecast(params)), cands, base,
                                imagine=False)
    np.testing.assert_array_equal(truth_choice, privileged)


def test_planner_plans_on_the_forecast_and_replays_in_the_truth():
    params = paper_params(max_steps=12)
    fc = _shifted(params, 3.0, seed=4)
    plan = beam_search(fc, width=4, objective="task")
    imagined = beam_search(forecast_model(fc), width=4, objective="task")
    np.testing.assert_array_equal(plan.actions, imagined.actions)
    for x, y in zip(jax.tree.leaves(replay_check(fc, plan)), jax.tree.leaves(plan.metrics)):
        np.testing.assert_array_equal(x, y)
    _, truth_final, _ = replay(params, plan.actions)
    assert float(truth_final.metrics.tcr) != float(plan.metrics.tcr)


def test_planner_speed_bound_covers_the_forecast_world():
    params = paper_params()
    fc = forecast_world(_noisy(params, rms=0.5, seed=6))
    pts = jax.random.uniform(KEY, (4096, 2), jnp.float32, 0.0, 10.0)
    speed = jnp.linalg.norm(world_at(pts, fc), axis=-1)
    bound = float(current_speed_bound(fc))
    assert float(jnp.max(speed)) <= bound
    # The bound is the truth's model bound plus the error's.
    assert bound == pytest.approx(float(current_speed_bound(forecast_model(fc)))
                                  + float(error_speed_bound(fc.forecast.error)) * 1.001,
                                  rel=1e-6)
    # Scoring in the truth keeps the truth's bound.
    assert float(current_speed_bound(fc.replace(moves_by="truth"))) == pytest.approx(
        float(current_speed_bound(params)))


def test_unknown_moves_by_is_refused():
    with pytest.raises(ValueError, match=r"EnvParams.moves_by must be one of \('truth', "
                                         r"'forecast'\), got 'model'"):
        world_at(jnp.zeros((1, 2)), paper_params(moves_by="model"))


# ------------------------------------------------------------------------- scenario files
def _with(forecast):
    data = params_to_dict(paper_params())
    data["forecast"] = forecast
    return data


def test_scenario_file_forecast_round_trips():
    data = _with({"error": {"rms": 0.1, "eddy_shift": 0.5, "modes": 8, "seed": 3}})
    p = params_from_dict(data)
    direct = _noisy(paper_params(), rms=0.1, eddy_shift=0.5, modes=8, seed=3)
    for x, y in zip(jax.tree.leaves(p.forecast), jax.tree.leaves(direct.forecast)):
        np.testing.assert_array_equal(x, y)
    again = params_from_dict(json.loads(json.dumps(params_to_dict(p))))
    for x, y in zip(jax.tree.leaves(again), jax.tree.leaves(p)):
        np.testing.assert_array_equal(x, y)
    assert params_to_dict(p)["forecast"] == data["forecast"]
    # All three keys at once are written back as they were read.
    full = _with({"eddies": [{"center": [4, 6], "strength": 1.5}],
                  "current": {"model": "double_gyre", "A": 0.2},
                  "error": {"rms": 0.05, "modes": 4, "seed": 1}})
    written = params_to_dict(params_from_dict(full))["forecast"]
    assert set(written) == {"eddies", "current", "error"}
    assert written["eddies"] == full["forecast"]["eddies"]
    assert written["error"] == full["forecast"]["error"]
    assert written["current"]["model"] == "double_gyre"


def test_scenario_file_empty_forecast_is_perfect_and_own_eddies_are_read():
    p = params_from_dict(_with({}))
    for x, y in zip(jax.tree.leaves(p.forecast), jax.tree.leaves(perfect_forecast(p))):
        np.testing.assert_array_equal(x, y)
    q = params_from_dict(_with({"eddies": [{"center": [5, 5], "strength": -2.0}]}))
    np.testing.assert_array_equal(q.forecast.eddy_center, [[5.0, 5.0]])
    np.testing.assert_array_equal(q.forecast.eddy_coef, [[-2.0, -2.0]])
    assert q.scenario.num_eddies == 4  # the truth keeps its four
    r = params_from_dict(_with({"current": {"model": "double_gyre", "A": 0.2}}))
    assert r.forecast.current_model == "double_gyre" and r.current_model == "vortex"
    assert float(r.forecast.current.amplitude) == pytest.approx(0.2)


def test_forecast_built_in_code_cannot_be_written():
    with pytest.raises(ScenarioError, match="a forecast built in code"):
        params_to_dict(_noisy(paper_params()))


@pytest.mark.parametrize("forecast, message", [
    ([], "scenario field 'forecast' must be an object, got []"),
    ({"errors": {}}, "scenario field 'forecast' has unknown key 'errors' (allowed: current, "
                     "eddies, error)"),
    ({"error": 0.1}, "scenario field 'forecast.error' must be an object, got 0.1"),
    ({"error": {"rmse": 1}}, "scenario field 'forecast.error' has unknown key 'rmse' (allowed: "
                             "rms, correlation_length, drift_speed, eddy_shift, strength_error, "
                             "modes, seed)"),
    ({"error": {"rms": -1}}, "scenario field 'forecast.error.rms' must be a finite number >= 0, "
                             "got -1"),
    ({"error": {"modes": 0}}, "scenario field 'forecast.error.modes' must be an integer in "
                              "1..1024, got 0"),
    ({"error": {"seed": 2**31}}, "scenario field 'forecast.error.seed' must be an integer in "
                                 "0..2147483647, got 2147483648"),
    ({"error": {"seed": 1.5}}, "scenario field 'forecast.error.seed' must be an integer in "
                               "0..2147483647, got 1.5"),
    ({"eddies": [{"center": [1, 20], "strength": 1}]},
     "scenario field 'forecast.eddies[0].center' must lie in the region [0, 10] x [0, 10], "
     "got [1, 20]"),
    ({"eddies": [{"centre": [1, 2], "strength": 1}]},
     "scenario field 'forecast.eddies[0]' has unknown key 'centre' (allowed: center, strength, a)"),
    ({"current": {"model": "double_gyre", "A": "x"}},
     "scenario field 'forecast.current.A' must be a finite number, got 'x'"),
    ({"current": {"model": "double_gyre"}, "error": {"eddy_shift": 1}},
     "scenario field 'forecast.error': forecast error fields 'eddy_shift' and 'strength_error' "
     "act on eddies; the 'double_gyre' current has none (use 'rms')"),
])
def test_bad_forecast_objects_name_the_field(forecast, message):
    with pytest.raises(ScenarioError) as err:
        params_from_dict(_with(forecast))
    assert str(err.value) == message


def test_error_config_fields_are_the_file_keys():
    keys = [f.name for f in dataclasses.fields(ForecastErrorConfig)]
    assert keys == ["rms", "correlation_length", "drift_speed", "eddy_shift", "strength_error",
                    "modes"]


def test_a_grid_file_as_forecast_round_trips_with_its_path(tmp_path):
    pytest.importorskip("xarray")
    from apaa_jax.cli import make_current_file
    from apaa_jax.env import load_scenario, save_scenario
    from apaa_jax.env.current_io import load_grid

    grid = tmp_path / "data" / "forecast.nc"
    grid.parent.mkdir()
    assert make_current_file.main(["--field", "eddies", "--resolution", "0.5",
                                   "--out", str(grid)]) == 0
    scenario = tmp_path / "data" / "s.json"
    scenario.write_text(json.dumps(_with({"current": {"model": "grid", "path": "forecast.nc"}})))
    p = load_scenario(scenario)
    assert p.current_model == "vortex" and p.forecast.current_model == "grid"
    pts = jnp.asarray([[2.25, 3.5], [7.0, 7.75]], jnp.float32)
    want = current_at(pts, paper_params(current_model="grid", current=load_grid(
        {"model": "grid", "path": str(grid)}, region=10.0)))
    np.testing.assert_array_equal(forecast_at(pts, p), want)
    # Written elsewhere, the grid's path is relative to the new file and reads back the same.
    moved = tmp_path / "elsewhere" / "s.json"
    moved.parent.mkdir()
    save_scenario(moved, p)
    assert json.loads(moved.read_text())["forecast"]["current"]["path"] == "../data/forecast.nc"
    np.testing.assert_array_equal(forecast_at(pts, load_scenario(moved)), want)
