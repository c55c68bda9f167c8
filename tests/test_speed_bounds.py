"""The planner's bound on the current's speed (:func:`apaa_jax.planning.beam.model_speed_bound`
and ``current_speed_bound``): over the field on a fine lattice, under the analytic cap of
each eddy model, and on the lattice it is given."""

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
