"""The 17 discrete actions of Sec. 4.2 (docs/model.md).

``0`` = stay (no propulsion, drift only); ``1..8`` = N, NE, E, SE, S, SW, W, NW at the AUV's
maximum speed; ``9..16`` = the same eight directions at ``slow_fraction * vmax``.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

NUM_ACTIONS = 17
"""Size of every AUV's action space (stay + 8 directions x 2 speeds)."""

STAY = 0

DIAGONAL = float(np.float32(np.sqrt(0.5)))
"""Each component of a diagonal unit direction, ``sqrt(1/2)`` in float32."""
# Unit vectors d^1..d^8 of Fig. 2 (x east, y north), clockwise from north.
DIRECTIONS = np.array(
    [[0.0, 1.0], [DIAGONAL, DIAGONAL], [1.0, 0.0], [DIAGONAL, -DIAGONAL], [0.0, -1.0],
     [-DIAGONAL, -DIAGONAL], [-1.0, 0.0], [-DIAGONAL, DIAGONAL]],
    dtype=np.float32,
)
DIRECTION_NAMES = ("N", "NE", "E", "SE", "S", "SW", "W", "NW")


def action_directions() -> jnp.ndarray:
    """Unit direction of every action, shape ``(17, 2)``; the stay action has ``(0, 0)``."""
    return jnp.asarray(np.concatenate([np.zeros((1, 2), np.float32), DIRECTIONS, DIRECTIONS]))


def action_speed_fractions(slow_fraction: float | jnp.ndarray) -> jnp.ndarray:
    """Fraction of ``vmax`` commanded by every action, shape ``(17,)``: 0, 1 (x8), slow (x8)."""
    slow = jnp.asarray(slow_fraction, jnp.float32)
    return jnp.concatenate(
        [jnp.zeros((1,), jnp.float32), jnp.ones((8,), jnp.float32), jnp.full((8,), 1.0) * slow]
    )


def check_actions(actions, num_auvs: int) -> np.ndarray:
    """Host-side validation of a batch of joint actions; returns them as an int32 array.

    ``actions`` is one joint action of shape ``(num_auvs,)`` or a sequence of them of shape
    ``(T, num_auvs)``. The compiled step cannot raise, so callers that take actions from a user
    (replay, the CLI) pass them through here first.
    """
    arr = np.asarray(actions, dtype=object)
    if arr.ndim not in (1, 2) or arr.shape[-1] != num_auvs:
        raise ValueError(
            f"actions must have {num_auvs} entries per step (one per AUV), got shape {arr.shape}"
        )
    flat = arr.reshape(-1)
    for idx, a in enumerate(flat):
        if isinstance(a, bool) or not isinstance(a, (int, np.integer)):
            if isinstance(a, (float, np.floating)) and float(a).is_integer():
                continue
            row, col = divmod(idx, num_auvs)
            raise ValueError(f"action at step {row}, AUV {col} must be an integer in 0..16, got {a!r}")
        if not 0 <= int(a) < NUM_ACTIONS:
            row, col = divmod(idx, num_auvs)
            raise ValueError(
                f"action at step {row}, AUV {col} must be in 0..{NUM_ACTIONS - 1}, got {int(a)}"
            )
    return np.asarray(flat.astype(np.int64), dtype=np.int32).reshape(arr.shape)
