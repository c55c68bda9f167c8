"""The optimal-assignment allocator's solver (:func:`optax.assignment.hungarian_algorithm`)
keeps the assignments of the hand-written Hungarian solver it replaced, ties included.

The expected assignments below were computed with that earlier solver. The matrices are
tie-heavy on purpose (costs in {0, 1, 2}): among several optimal matchings, the one chosen
must not change, or committed allocator results would. The brute-force optimality tests
stay in ``tests/test_allocators.py``.
"""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np

from apaa_jax.policies.assign import assign_targets, solve_assignment

SQUARE = [  # (5x5 costs in {0, 1, 2}, row by row; expected column of each row)
    ("10220 00011 10221 00202 20111", [4, 2, 1, 0, 3]),
    ("02011 01212 20010 22221 22200", [2, 0, 1, 4, 3]),
    ("22010 22120 22210 22020 12200", [2, 4, 3, 1, 0]),
    ("21011 01001 02212 02211 22111", [2, 3, 0, 4, 1]),
    ("22202 01222 21022 21210 22212", [3, 0, 2, 4, 1]),
    ("12221 01100 22210 21021 21200", [0, 3, 4, 2, 1]),
    ("22222 02000 00122 01220 22020", [3, 2, 1, 0, 4]),
    ("20101 20022 01110 10121 22122", [3, 2, 0, 1, 4]),
    ("02110 22010 00001 02212 00021", [4, 2, 3, 0, 1]),
    ("20221 01021 02210 00021 02010", [1, 2, 4, 0, 3]),
    ("20101 21221 00221 10221 20200", [2, 4, 0, 1, 3]),
    ("21010 21101 01201 12002 00221", [4, 3, 0, 2, 1]),
]
WIDE = [  # (3x5 costs, open mask, expected target of each agent)
    ("02112 11200 11012", "00000", [-1, -1, -1]),
    ("00020 10122 10101", "00101", [4, 2, -1]),
    ("20210 20021 12100", "11100", [1, 2, 0]),
    ("00011 01202 02022", "00011", [4, 3, -1]),
    ("11212 11122 01002", "01101", [1, 4, 2]),
    ("01020 21001 20210", "00110", [2, 3, -1]),
    ("12010 21002 10202", "11111", [2, 3, 1]),
    ("02211 11020 21220", "11001", [0, 4, 1]),
]
TALL = [  # (5x3 costs, open mask, expected target of each agent)
    ("212 200 022 212 211", "011", [1, 2, -1, -1, -1]),
    ("202 100 012 110 122", "110", [1, -1, 0, -1, -1]),
    ("120 212 222 212 222", "101", [2, 0, -1, -1, -1]),
    ("202 001 202 102 222", "010", [1, -1, -1, -1, -1]),
    ("111 021 200 121 122", "011", [-1, 2, 1, -1, -1]),
    ("102 122 211 001 011", "111", [1, -1, 2, 0, -1]),
    ("212 020 121 212 202", "111", [-1, 0, 2, -1, 1]),
    ("121 111 011 212 112", "010", [-1, 1, -1, -1, -1]),
]


def _cost(s):
    return np.array([[int(ch) for ch in row] for row in s.split()], np.float32)


def _mask(s):
    return np.array([ch == "1" for ch in s])


def test_square_ties_match_the_earlier_solver():
    cost = jnp.asarray(np.stack([_cost(c) for c, _ in SQUARE]))
    got = np.asarray(jax.jit(jax.vmap(solve_assignment))(cost))
    np.testing.assert_array_equal(got, np.array([e for _, e in SQUARE]))


def test_square_ties_are_optimal():
    # Same check as the brute force in test_allocators, on these tie-heavy matrices.
    cost = np.stack([_cost(c) for c, _ in SQUARE])
    got = np.asarray(jax.jit(jax.vmap(solve_assignment))(jnp.asarray(cost)))
    for c, col in zip(cost, got):
        best = min(c[np.arange(5), list(p)].sum() for p in itertools.permutations(range(5)))
        assert sorted(col) == list(range(5))
        assert c[np.arange(5), col].sum() == best


def test_all_equal_costs_give_the_identity():
    got = np.asarray(jax.jit(solve_assignment)(jnp.ones((8, 8))))
    np.testing.assert_array_equal(got, np.arange(8))


def test_rectangular_masked_ties_match_the_earlier_solver():
    run = jax.jit(jax.vmap(assign_targets))
    for table in (WIDE, TALL):
        cost = jnp.asarray(np.stack([_cost(c) for c, _, _ in table]))
        mask = jnp.asarray(np.stack([_mask(m) for _, m, _ in table]))
        np.testing.assert_array_equal(np.asarray(run(cost, mask)),
                                      np.array([e for _, _, e in table]))
