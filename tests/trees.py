"""Pytree comparisons shared by the tests.

Two kinds of equality (docs/testing.md, "Exact and toleranced equalities"):

- ``assert_trees_equal``: bit for bit. For the *same* compiled program on the same inputs
  (a rerun, a resume, a seed alone against the same seed in a block), which XLA computes
  identically by construction.
- ``assert_trees_close``: within ``CROSS_PROGRAM_RTOL`` / ``CROSS_PROGRAM_ATOL``. For two
  *different* programs that compute the same numbers (a fused iteration against its parts,
  ``jit`` against a Python loop, ``vmap`` against a loop). XLA fuses each program on its own
  and may contract ``a * b + c`` into a fused multiply-add in one and not the other (it does
  on AVX2-only CPUs where it does not on AVX-512 ones), so the last bits of a float32 result
  may differ. Integer and boolean leaves are still compared exactly.
"""

from __future__ import annotations

import jax
import numpy as np

# float32 has a 2^-24 ~ 6e-8 unit roundoff. A few hundred operations of one step, or a few
# optimiser updates, each contracted or reassociated differently, move a result by at most
# some tens of ulps: 1e-5 relative is a hundred times that and still far below any change a
# wrong key, index or formula makes (those move results by 1e-3 and more; each toleranced
# test also checks that its planted alternative lands outside this tolerance).
CROSS_PROGRAM_RTOL = 1e-5
# For values that are sums of terms cancelling to near 0 (a gradient step on a parameter
# that started at 0, a reward that is a difference of distances).
CROSS_PROGRAM_ATOL = 1e-6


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


def _is_float(x: np.ndarray) -> bool:
    return np.issubdtype(x.dtype, np.floating)


def assert_trees_close(a, b, *, rtol: float = CROSS_PROGRAM_RTOL,
                       atol: float = CROSS_PROGRAM_ATOL):
    """The same structure; float leaves within ``rtol``/``atol``, every other leaf exact."""
    la, ta = jax.tree.flatten(host(a))
    lb, tb = jax.tree.flatten(host(b))
    assert ta == tb
    for i, (x, y) in enumerate(zip(la, lb)):
        if _is_float(x) or _is_float(y):
            np.testing.assert_allclose(x, y, rtol=rtol, atol=atol, err_msg=f"leaf {i}")
        else:
            np.testing.assert_array_equal(x, y, err_msg=f"leaf {i}")


def trees_close(a, b, *, rtol: float = CROSS_PROGRAM_RTOL,
                atol: float = CROSS_PROGRAM_ATOL) -> bool:
    """``assert_trees_close`` as a predicate, for checking that a wrong alternative is *not*
    within the tolerance (so the tolerance cannot hide the bug a test is there for)."""
    try:
        assert_trees_close(a, b, rtol=rtol, atol=atol)
    except AssertionError:
        return False
    return True
