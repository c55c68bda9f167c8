"""Scenario presets (Tables 6-8) and the random generator of Sec. 6.1 (docs/model.md)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from apaa_jax.env.params import EnvParams, Scenario


def make_scenario(auv_pos, auv_speed, auv_power, auv_energy, target_pos, target_weight,
                  target_emergency, eddy_center, eddy_strength, eddy_coef=None) -> Scenario:
    """Build a :class:`Scenario` of float32 arrays; ``eddy_coef`` defaults to ``(G, G)``.

    With ``a = (G, G)`` the paper model turns the same way as the vortex model
    (``sgn(a_y) = sgn(G)``) with ``|a_x| = |G|``.
    """
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    strength = np.ravel(np.asarray(eddy_strength, np.float32))  # one eddy may come as a scalar
    if eddy_coef is None:
        eddy_coef = np.stack([strength, strength], axis=-1)
    return Scenario(
        auv_pos=f(np.reshape(auv_pos, (-1, 2))),
        auv_speed=f(auv_speed),
        auv_power=f(auv_power),
        auv_energy=f(auv_energy),
        target_pos=f(np.reshape(target_pos, (-1, 2))),
        target_weight=f(target_weight),
        target_emergency=f(target_emergency),
        eddy_center=f(np.reshape(eddy_center, (-1, 2))),
        eddy_strength=f(strength),
        eddy_coef=f(np.reshape(eddy_coef, (-1, 2))),
    )


def paper_scenario() -> Scenario:
    """Tables 6-7 with the project's four eddies (the paper gives none)."""
    return make_scenario(
        auv_pos=[[5, 1], [10, 3], [3, 6]],
        auv_speed=[1, 3, 3],
        auv_power=[5, 2, 2],
        auv_energy=[600, 600, 600],
        target_pos=[[5, 7], [4, 9], [6, 2], [8, 10], [2, 1]],
        target_weight=[4, 2, 2, 3, 2],
        target_emergency=[9.7894, 7.3135, 8.66, 7.3227, 8.405],
        eddy_center=[[3, 3], [7, 7], [2, 8], [8, 2]],
        eddy_strength=[1.0, -1.0, 0.8, -0.8],
    )


def paper_params(**overrides) -> EnvParams:
    """The paper scenario with Table 8's constants; keyword overrides replace any field."""
    return dataclasses.replace(EnvParams(scenario=paper_scenario()), **overrides)


EDDY_LAYOUT_PREFIX = "paper-eddies-"
"""``paper-eddies-K`` names the paper scenario with eddy layout ``K`` (:func:`paper_eddy_layout`)."""


def paper_eddy_layout(layout: int, **overrides) -> EnvParams:
    """The paper scenario with its eddy centres redrawn: layout ``K >= 1`` draws the four
    centres uniformly in ``[0, region]^2`` from ``PRNGKey(K)``; every AUV, target, eddy
    strength and turning sense, and every constant, stays the paper's. Layout 0 is the
    paper scenario itself. For asking which conclusions depend on where the eddies are (the
    paper gives no positions)."""
    if isinstance(layout, bool) or not isinstance(layout, int) or layout < 0:
        raise ValueError(f"eddy layout must be an integer >= 0, got {layout!r}")
    params = paper_params(**overrides)
    if layout == 0:
        return params
    sc = params.scenario
    centres = jax.random.uniform(jax.random.PRNGKey(layout), sc.eddy_center.shape, jnp.float32,
                                 0.0, float(params.region))
    return params.replace(scenario=sc.replace(eddy_center=centres))


@dataclasses.dataclass(frozen=True)
class RandomScenarioConfig:
    """Ranges of the random generator (Sec. 6.1, docs/model.md)."""

    num_auvs: int = 3
    """``N_u`` (Sec. 6.1: three AUVs)."""
    num_targets: int = 5
    """``N_m`` (Sec. 6.1: five targets)."""
    num_eddies: int = 4
    """Eddies in the field (four, as in the paper scenario)."""
    region: float = 10.0
    """Positions and eddy centres are uniform in ``[0, region]^2`` [m]."""
    weight: tuple[float, float] = (2.0, 5.0)
    """Target weight ``w0 ~ U[2, 5]`` [kg]."""
    emergency: tuple[float, float] = (7.0, 10.0)
    """Initial emergency ``e0 ~ U[7, 10]``."""
    power: tuple[float, float] = (1.0, 4.0)
    """AUV power ``~ U[1, 4]`` [kg]."""
    speed: tuple[float, float] = (1.0, 3.0)
    """AUV maximum speed ``~ U[1, 3]`` [m/s]."""
    energy: float = 600.0
    """AUV energy ``MAXE`` (Table 6) [J]."""
    strength: tuple[float, float] = (0.5, 1.5)
    """Eddy ``|G| ~ U[0.5, 1.5]`` with a uniform sign (docs/model.md)."""


def random_scenario(key, config: RandomScenarioConfig = RandomScenarioConfig()) -> Scenario:
    """Draw a scenario from the ranges of ``config``; jittable and vmappable over ``key``."""
    n_u, n_m, n_e = config.num_auvs, config.num_targets, config.num_eddies
    ks = jax.random.split(key, 9)

    def u(k, shape, lo_hi):
        lo, hi = lo_hi
        return jax.random.uniform(k, shape, jnp.float32, lo, hi)

    strength = u(ks[7], (n_e,), config.strength) * jnp.where(
        jax.random.bernoulli(ks[8], 0.5, (n_e,)), 1.0, -1.0
    )
    return Scenario(
        auv_pos=u(ks[0], (n_u, 2), (0.0, config.region)),
        auv_speed=u(ks[1], (n_u,), config.speed),
        auv_power=u(ks[2], (n_u,), config.power),
        auv_energy=jnp.full((n_u,), config.energy, jnp.float32),
        target_pos=u(ks[3], (n_m, 2), (0.0, config.region)),
        target_weight=u(ks[4], (n_m,), config.weight),
        target_emergency=u(ks[5], (n_m,), config.emergency),
        eddy_center=u(ks[6], (n_e, 2), (0.0, config.region)),
        eddy_strength=strength,
        eddy_coef=jnp.stack([strength, strength], axis=-1),
    )


def random_params(key, config: RandomScenarioConfig = RandomScenarioConfig(), **overrides):
    """:class:`EnvParams` around :func:`random_scenario`, with ``region`` taken from ``config``."""
    return dataclasses.replace(
        EnvParams(scenario=random_scenario(key, config), region=config.region), **overrides
    )


def random_config_like(params: EnvParams) -> RandomScenarioConfig:
    """The generator's ranges (Sec. 6.1) at the sizes and region of ``params``."""
    return RandomScenarioConfig(num_auvs=params.num_auvs, num_targets=params.num_targets,
                                num_eddies=params.scenario.num_eddies, region=float(params.region))


def random_params_like(template: EnvParams, key) -> EnvParams:
    """``template`` with its scenario replaced by a random one of the same sizes (jittable,
    vmappable over ``key``): the constants and static fields stay the template's."""
    return template.replace(scenario=random_scenario(key, random_config_like(template)))
