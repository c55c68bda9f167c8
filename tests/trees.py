"""Pytree comparisons shared by the tests."""

from __future__ import annotations

import jax
import numpy as np


def host(tree):
    """Every leaf as a NumPy array."""
    return jax.tree.map(np.asarray, tree)


def assert_trees_equal(a, b):
    """The same structure and every leaf bit for bit."""
    la, ta = jax.tree.flatten(host(a))
    lb, tb = jax.tree.flatten(host(b))
    assert ta == tb
    for x, y in zip(la, lb):
        np.testing.assert_array_equal(x, y)
