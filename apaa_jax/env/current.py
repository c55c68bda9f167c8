"""The eddy ocean-current field (Eqs. 1-4, SPEC section 2).

Both models are pure functions of query points and eddy parameters, so one call evaluates the
field at every AUV and every target of a step (the points are simply concatenated).
"""

from __future__ import annotations

import jax.numpy as jnp

CURRENT_MODELS = ("vortex", "paper")
"""``vortex``: regularised Lamb-Oseen eddies (SPEC default); ``paper``: Eqs. 2-3 as printed."""


def vortex_current(points, centers, strengths, core_radius):
    """Sum of Lamb-Oseen eddies (SPEC section 2, default reading of Eqs. 1-4).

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
      core_radius: ``delta``; ``f`` is replaced by ``max(f, delta^2)`` (SPEC section 2).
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


def current_at(points, params):
    """The field of ``params.current_model`` at ``points`` (``(P, 2)`` -> ``(P, 2)``)."""
    sc = params.scenario
    if params.current_model == "vortex":
        return vortex_current(points, sc.eddy_center, sc.eddy_strength, params.core_radius)
    if params.current_model == "paper":
        return paper_current(points, sc.eddy_center, sc.eddy_coef, params.core_radius)
    raise ValueError(
        f"current_model must be one of {CURRENT_MODELS}, got {params.current_model!r}"
    )
