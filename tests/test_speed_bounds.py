"""The planner's bounds by hand: the current's speed (:func:`apaa_jax.planning.beam.model_speed_bound`
and ``current_speed_bound``: over the field on a fine lattice, under the analytic cap of each
eddy model, on the lattice it is given) and a target's relaxed earliest completion."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
import pytest

from apaa_jax.env import paper_params
from apaa_jax.env.current import current_at
from apaa_jax.planning.beam import current_speed_bound, model_speed_bound


def _lattice_max(params, n: int = 201) -> float:
    axis = np.linspace(0.0, params.region, n)
    xx, yy = np.meshgrid(axis, axis)
    points = jnp.asarray(np.stack([xx.ravel(), yy.ravel()], -1), jnp.float32)
    return float(jnp.max(jnp.linalg.norm(current_at(points, params), axis=-1)))


@pytest.mark.parametrize("model", ["vortex", "paper"])
def test_each_eddy_models_bound_covers_the_field_under_its_analytic_cap(model):
    params = paper_params().replace(current_model=model)
    sc, delta = params.scenario, float(params.core_radius)
    if model == "vortex":  # peak speed of a Lamb-Oseen eddy: 0.6382 |G| / delta
        cap = 0.6382 * float(np.sum(np.abs(sc.eddy_strength))) / delta
    else:  # the paper's eddy: sqrt(2) (|a_x| + |a_y|) / delta
        cap = math.sqrt(2.0) * float(np.sum(np.abs(sc.eddy_coef))) / delta
    capped = cap * 1.001 + 1e-6
    fine = float(model_speed_bound(params))
    assert _lattice_max(params) <= fine < capped * (1 - 1e-4)  # the lattice beats the cap
    # A 3 x 3 lattice (h = 5 m) rests on its Lipschitz margin: the cap takes over.
    coarse = float(model_speed_bound(params, grid=3))
    assert coarse == pytest.approx(capped, rel=1e-6)
    # Without a forecast error the planner's bound is its model's, on the lattice it is given.
    assert float(current_speed_bound(params, grid=3)) == coarse
    assert float(current_speed_bound(params)) == fine


@pytest.mark.parametrize("model, lip", [("vortex", 3.0), ("paper", 4.0)])
def test_the_lattice_bound_by_hand_with_a_core_radius_of_two(model, lip):
    """``(max over the 801 x 801 lattice + L_ip h / sqrt(2)) * 1.001 + 1e-6``, with the
    gradient bound ``3 |G| / delta^2`` (Lamb-Oseen) or ``4 (|a_x| + |a_y|) / delta^2``
    (the paper's eddy) and ``h = L / 800``; a radius of 2 tells ``/ delta^2`` from ``* delta^2``."""
    params = paper_params().replace(current_model=model, core_radius=2.0)
    sc = params.scenario
    mag = float(np.sum(np.abs(sc.eddy_strength if model == "vortex" else sc.eddy_coef)))
    sampled = _lattice_max(params, 801) + lip * mag / 4.0 * (params.region / 800) * math.sqrt(0.5)
    assert float(model_speed_bound(params)) == pytest.approx(sampled * 1.001 + 1e-6, rel=1e-5)


def test_the_unsteady_and_gridded_models_take_their_own_bound_with_its_margin():
    from apaa_jax.env.current import DoubleGyre, speed_bound

    params = paper_params().replace(current_model="double_gyre",
                                    current=DoubleGyre(amplitude=0.1, epsilon=0.25, omega=0.2,
                                                       scale=5.0))
    assert float(model_speed_bound(params)) == pytest.approx(
        float(speed_bound(params)) * 1.001 + 1e-6, abs=5e-7)  # the margin is 1e-6


def test_earliest_completion_by_hand_in_still_water():
    """One AUV, one target 8 m away, still water (``cmax = 0``), energy and power to spare:
    the relaxed arrival is ``x = (|p - m| - R_c - 1e-4) / (v dt)`` steps (the 1e-4 m slack
    absorbs the rounding of distances, on the optimistic side) and the weight then is
    ``w - alpha w0 dt x``."""
    from apaa_jax.env.environment import reset
    from apaa_jax.planning.beam import _earliest_completion
    from apaa_jax.training.generalist import size_template

    p = size_template(1, 1)
    sc = p.scenario.replace(
        auv_pos=jnp.array([[1.0, 1.0]]), target_pos=jnp.array([[9.0, 1.0]]),
        auv_speed=jnp.array([0.5]), auv_power=jnp.array([50.0]),
        auv_energy=jnp.array([1e6]), target_weight=jnp.array([20.0]),
        eddy_strength=jnp.zeros_like(p.scenario.eddy_strength),
        eddy_coef=jnp.zeros_like(p.scenario.eddy_coef))
    params = p.replace(scenario=sc, current_model="vortex")
    _, state = reset(None, params)
    ok, s, w_at = _earliest_completion(state, params, 0.0)
    dt, radius = float(params.dt), float(params.salvage_radius)
    x = (8.0 - radius - 1e-4) / (0.5 * dt)
    assert bool(ok[0]) and float(s[0]) == pytest.approx(x, rel=1e-6)
    decay = float(params.decay) * 20.0 * dt
    assert float(w_at[0]) == pytest.approx(20.0 - decay * x, rel=1e-6)


@pytest.mark.parametrize("model, cap_per_unit", [("vortex", 0.6382), ("paper", math.sqrt(2.0))])
def test_a_coarse_lattice_is_capped_by_the_analytic_bound_at_a_core_radius_of_two(model,
                                                                                  cap_per_unit):
    # 3 x 3 lattice: a margin of L_ip * 5 / sqrt(2) m exceeds the cap, which is then the bound.
    params = paper_params().replace(current_model=model, core_radius=2.0)
    sc = params.scenario
    mag = float(np.sum(np.abs(sc.eddy_strength if model == "vortex" else sc.eddy_coef)))
    assert float(model_speed_bound(params, grid=3)) == pytest.approx(
        cap_per_unit * mag / 2.0 * 1.001 + 1e-6, rel=1e-6)


def test_the_lattice_spans_the_whole_region_from_its_origin():
    # One eddy at the corner (0, 0): its fastest ring (radius 1.12 m) lies in [0, 1]^2 only,
    # where a lattice that started at 1 m would never look.
    p = paper_params()
    sc = p.scenario.replace(eddy_center=jnp.zeros((1, 2)), eddy_strength=jnp.ones((1,)),
                            eddy_coef=jnp.ones((1, 2)))
    params = p.replace(scenario=sc, current_model="vortex")
    sampled = _lattice_max(params, 801) + 3.0 * (params.region / 800) * math.sqrt(0.5)
    assert float(model_speed_bound(params)) == pytest.approx(
        min(sampled, 0.6382) * 1.001 + 1e-6, rel=1e-5)
