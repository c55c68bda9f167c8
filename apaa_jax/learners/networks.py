"""The MLP shared by every AUV (Table 3: two hidden layers, tanh; docs/training.md)."""

from __future__ import annotations

import flax.linen as nn
import jax.numpy as jnp


class MLP(nn.Module):
    """``obs -> outputs``: ``layers`` hidden ``Dense(hidden) + tanh``, then a linear head."""

    outputs: int
    hidden: int
    layers: int

    @nn.compact
    def __call__(self, x: jnp.ndarray) -> jnp.ndarray:
        for _ in range(self.layers):
            x = jnp.tanh(nn.Dense(self.hidden)(x))
        return nn.Dense(self.outputs)(x)
