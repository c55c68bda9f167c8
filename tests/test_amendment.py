"""APAA (Sec. 5, docs/apaa.md): the TSM (Eq. 19), the APAM (Eqs. 20-30), its momentum
(Eqs. 31-32), the amended action choice (Eq. 33), the batched update, and the APAA agent in
the training loop, the checkpoints and the CLI.

Expected values are written out by hand (numpy arithmetic on literal arrays) or come from the
independent numpy reference :func:`ref_apam`, never from the code under test. The training
tests switch on JAX's persistent compilation cache in a temporary folder, so the identical
chunk program of several tiny runs is compiled once.
"""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from apaa_jax.amendment import apam
from apaa_jax.amendment.action import (
    amended_distribution,
    amended_distributions,
    amendment_factors,
)
from apaa_jax.amendment.state import (
    AmendmentConfig,
    AmendmentState,
    init_amendment,
    observe_episode,
    observe_episodes,
)
from apaa_jax.amendment.tsm import TSM, choose_row, init_tsm, mean_reward, write_row
from apaa_jax.cli.run import main
from apaa_jax.env import agent_view, observe_view, paper_params, reset
from apaa_jax.training.checkpoint import Checkpointer
from apaa_jax.training.config import TrainConfig
from apaa_jax.training.loop import run_training
from apaa_jax.training.make_train import make_train, seed_keys
from apaa_jax.training.seed_blocks import blocked
from tests.trees import assert_trees_equal, host

pytestmark = pytest.mark.xdist_group("amendment")  # one worker builds the module's shared fixtures

ETA = 0.1
H = -(2 / 3 * np.log(2 / 3) + 1 / 3 * np.log(1 / 3))  # entropy of a (2/3, 1/3) column
C45 = np.sqrt(0.5)


def make_tsm(seq, v_r, v_sr, w_e, filled=None) -> TSM:
    seq = np.asarray(seq, np.int32)
    if filled is None:
        filled = np.ones(seq.shape[0], bool)
    return TSM(seq=jnp.asarray(seq), v_r=jnp.asarray(v_r, jnp.float32),
               v_sr=jnp.asarray(np.where(seq >= 0, v_sr, 0.0), jnp.float32),
               w_e=jnp.asarray(w_e, jnp.float32), filled=jnp.asarray(filled, bool))


def assert_finite(tree):
    for leaf in jax.tree.leaves(host(tree)):
        if np.issubdtype(leaf.dtype, np.floating):
            assert np.all(np.isfinite(leaf)), leaf


# ------------------------------------------------------------- a 3-row TSM, by hand
# Two AUVs, N_m = 3 targets. Matrices are [target i, position j].
SEQ = [
    [[0, 1, -1], [2, -1, -1]],  # row 0
    [[1, 0, 2], [-1, -1, -1]],  # row 1 (AUV 1 salvaged nothing)
    [[0, 2, -1], [1, -1, -1]],  # row 2
]
V_R = [10.0, 4.0, 7.0]
V_SR = [
    [[3.0, 2.5, 0.0], [4.0, 0.0, 0.0]],
    [[1.0, 2.3, 6.0], [0.0, 0.0, 0.0]],
    [[13.0, 2.1, 0.0], [8.0, 0.0, 0.0]],
]
W_E = [[1.0, 1.0], [2.0, 1.0], [0.5, 3.0]]  # (N, N_u)
MIN_R, MAX_R = 2.0, 12.0

# Eq. 20: w_tcr = (V_R - 2) / 10 = 0.8, 0.2, 0.5.
# AUV 0. Column 0: rows 0, 2 pick T0 (0.8 + 0.5), row 1 picks T1 (0.2). Column 1: row 1 T0,
# row 0 T1, row 2 T2. Column 2: only row 1 (T2).
P_TCR0 = np.array([[1.3 / 1.5, 0.2 / 1.5, 0.0],
                   [0.2 / 1.5, 0.8 / 1.5, 0.0],
                   [0.0, 0.5 / 1.5, 1.0]])
# w_e of AUV 0 per row: 1, 2, 0.5 (Eq. 26).
P_E0 = np.array([[1.5 / 3.5, 2.0 / 3.5, 0.0],
                 [2.0 / 3.5, 1.0 / 3.5, 0.0],
                 [0.0, 0.5 / 3.5, 1.0]])
# Eq. 27: w_sr = clip((V_SR - 2) / 10, 0, 1): row 0 (0.1, 0.05), row 1 (-0.1 -> 0, 0.03, 0.4),
# row 2 (1.1 -> 1, 0.01).
P_SR0 = np.array([[1.1 / 1.1, 0.03 / 0.09, 0.0],
                  [0.0 / 1.1, 0.05 / 0.09, 0.0],
                  [0.0, 0.01 / 0.09, 1.0]])
# Eq. 29: population variance of the V_SR of the rows holding a target in the column.
_VAR0 = ((3 - 17 / 3) ** 2 + (1 - 17 / 3) ** 2 + (13 - 17 / 3) ** 2) / 3  # 27.6 -> capped
_VAR1 = (0.2 ** 2 + 0.0 ** 2 + 0.2 ** 2) / 3  # 2.5, 2.3, 2.1
W1_0 = np.array([min(ETA, np.arctan(_VAR0) / np.pi), min(ETA, np.arctan(_VAR1) / np.pi), 0.0])
# AUV 1: only column 0 is defined: row 0 picks T2 (w_tcr 0.8, w_e 1, w_sr 0.2), row 2 T1
# (0.5, 3, 0.6).
P_TCR1 = np.array([[0.0, 0, 0], [0.5 / 1.3, 0, 0], [0.8 / 1.3, 0, 0]])
P_E1 = np.array([[0.0, 0, 0], [3 / 4, 0, 0], [1 / 4, 0, 0]])
P_SR1 = np.array([[0.0, 0, 0], [0.6 / 0.8, 0, 0], [0.2 / 0.8, 0, 0]])
W1_1 = np.array([min(ETA, np.arctan(((4 - 6) ** 2 + (8 - 6) ** 2) / 2) / np.pi), 0.0, 0.0])
# Eq. 30.
APAM0 = (W1_0 * P_SR0 + (1 - W1_0) * P_TCR0 + P_E0) / 2
APAM1 = (W1_1 * P_SR1 + (1 - W1_1) * P_TCR1 + P_E1) / 2
# Eqs. 23-24: counts, column-normalised: AUV 0 (2/3, 1/3), (1/3, 1/3, 1/3), (1); AUV 1 (1/2, 1/2).
IE0 = H + np.log(3.0)
IE1 = np.log(2.0)

HAND = make_tsm(SEQ, V_R, V_SR, W_E)

# The functions under test, each compiled once per shape (eager dispatch is slow here).
compute_apam = jax.jit(apam.compute_apam, static_argnames=("terms", "renormalize"))
auv_matrices = jax.jit(apam.auv_matrices)
combine = jax.jit(apam.combine, static_argnames=("terms", "renormalize"))
insert_episode = jax.jit(apam.insert_episode, static_argnames=("entropy_clip", "unique"))
entropy = jax.jit(apam.entropy, static_argnums=2)
observe = jax.jit(observe_episode, static_argnums=0)
amended = jax.jit(amended_distribution)
amended_all = jax.jit(amended_distributions)


def auv_slice(tsm: TSM, m: int):
    return tsm.seq[:, m], tsm.v_sr[:, m], tsm.w_e[:, m], tsm.v_r, tsm.filled


def test_range_weights_eqs_20_and_27():
    v = jnp.array([-4.0, 2.0, 7.0, 12.0, 15.0])
    np.testing.assert_allclose(apam.range_weights(v, MIN_R, MAX_R, clip=False),
                               [-0.6, 0.0, 0.5, 1.0, 1.3], rtol=1e-6)
    np.testing.assert_allclose(apam.range_weights(v, MIN_R, MAX_R, clip=True),
                               [0.0, 0.0, 0.5, 1.0, 1.0], rtol=1e-6)
    for clip in (False, True):  # MAX_R == MIN_R: every weight is 1
        np.testing.assert_array_equal(apam.range_weights(v, 3.0, 3.0, clip=clip), np.ones(5))
    # A span below one (the generalist's scores are fractions of the largest task reward)
    # is divided by like any other.
    np.testing.assert_allclose(apam.range_weights(jnp.array([0.1, 0.3, 0.5]), 0.1, 0.5, clip=False),
                               [0.0, 0.5, 1.0], rtol=1e-6)


def test_auv_matrices_by_hand():
    for m, want in ((0, (P_TCR0, P_E0, P_SR0, W1_0)), (1, (P_TCR1, P_E1, P_SR1, W1_1))):
        got = auv_matrices(*auv_slice(HAND, m), MIN_R, MAX_R, ETA)
        for name, g, w in zip(("P_tcr", "P_e", "P_sr", "w1"), got, want):
            np.testing.assert_allclose(g, w, rtol=1e-5, atol=1e-6, err_msg=f"AUV {m} {name}")


def test_sr_mix_weight_eq_29():
    seq, v_sr, _, _, filled = auv_slice(HAND, 0)
    np.testing.assert_allclose(apam.sr_mix_weight(v_sr, seq, filled, ETA), W1_0, rtol=1e-5)
    # A larger eta uncaps column 0: arctan(var) / pi.
    np.testing.assert_allclose(apam.sr_mix_weight(v_sr, seq, filled, 0.9)[0],
                               np.arctan(_VAR0) / np.pi, rtol=1e-5)
    # Rows that are not filled do not count: with row 2 empty, column 0 has (3, 1), column 1
    # (2.5, 2.3) and column 2 one value.
    part = jnp.array([True, True, False])
    np.testing.assert_allclose(
        apam.sr_mix_weight(v_sr, seq, part, ETA),
        [min(ETA, np.arctan(1.0) / np.pi), np.arctan(0.01) / np.pi, 0.0], rtol=1e-5)


def test_combine_and_compute_apam_eq_30():
    for renorm in (True, False):  # AUV 0: every column defined, both forms are Eq. 30
        got = combine(jnp.asarray(P_TCR0), jnp.asarray(P_E0), jnp.asarray(P_SR0),
                           jnp.asarray(W1_0), renormalize=renorm)
        np.testing.assert_allclose(got, APAM0, rtol=1e-5, atol=1e-6)
    full = compute_apam(HAND, MIN_R, MAX_R, ETA)
    assert full.shape == (2, 3, 3)
    np.testing.assert_allclose(full[0], APAM0, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(full[1], APAM1, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(full[0]).sum(axis=0), 1.0, rtol=1e-5)
    np.testing.assert_allclose(np.asarray(full[1]).sum(axis=0), [1, 0, 0], atol=1e-6)


@pytest.mark.parametrize("terms", ["tcr", "tcr+e", "tcr+sr"])
def test_ablation_terms(terms):
    want = {"tcr": P_TCR0, "tcr+e": (P_TCR0 + P_E0) / 2,
            "tcr+sr": W1_0 * P_SR0 + (1 - W1_0) * P_TCR0}[terms]
    for renorm in (True, False):
        got = combine(jnp.asarray(P_TCR0), jnp.asarray(P_E0), jnp.asarray(P_SR0),
                           jnp.asarray(W1_0), terms=terms, renormalize=renorm)
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
    got = compute_apam(HAND, MIN_R, MAX_R, ETA, terms=terms)
    np.testing.assert_allclose(got[0], want, rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="apaa_terms"):
        combine(jnp.asarray(P_TCR0), jnp.asarray(P_E0), jnp.asarray(P_SR0),
                     jnp.asarray(W1_0), terms="e+sr")


def test_renormalize_where_p_tcr_is_zero():
    # One AUV; rows 1 and 2 have V_R == MIN_R = 4, so column 2 (held only by them) has
    # P_tcr = 0, while P_e and P_sr are defined there.
    tsm = make_tsm([[[0, 1, -1]], [[1, 0, 2]], [[0, 2, 1]]], [10.0, 4.0, 4.0],
                   [[[5.0, 5.0, 0.0]], [[5.0, 6.0, 6.0]], [[9.0, 5.0, 7.0]]], np.ones((3, 1)))
    lo, hi = 4.0, 12.0
    p_tcr, p_e, p_sr, w1 = auv_matrices(*auv_slice(tsm, 0), lo, hi, ETA)
    np.testing.assert_array_equal(np.asarray(p_tcr)[:, 2], 0.0)
    np.testing.assert_allclose(p_e[:, 2], [0, 0.5, 0.5], rtol=1e-6)
    # w_sr = (6 - 4) / 8 = 0.25 (T2), (7 - 4) / 8 = 0.375 (T1); var(6, 7) = 0.25.
    np.testing.assert_allclose(p_sr[:, 2], [0, 0.375 / 0.625, 0.25 / 0.625], rtol=1e-5)
    w1_2 = np.arctan(0.25) / np.pi
    np.testing.assert_allclose(w1[2], w1_2, rtol=1e-5)
    mix = (w1_2 * np.array([0, 0.6, 0.4]) + np.array([0, 0.5, 0.5])) / 2  # Eq. 30 literally
    raw = np.asarray(combine(p_tcr, p_e, p_sr, w1, renormalize=False))
    np.testing.assert_allclose(raw[:, 2], mix, rtol=1e-5)
    np.testing.assert_allclose(raw[:, 2].sum(), (w1_2 * 1.0 + 0.0 + 1.0) / 2, rtol=1e-5)
    norm = np.asarray(combine(p_tcr, p_e, p_sr, w1, renormalize=True))
    np.testing.assert_allclose(norm[:, 2], mix / ((w1_2 + 1) / 2), rtol=1e-5)
    np.testing.assert_allclose(norm[:, 2].sum(), 1.0, rtol=1e-6)
    # Where all three are defined (columns 0, 1) renormalising changes nothing.
    np.testing.assert_allclose(norm[:, :2], raw[:, :2], rtol=1e-6)
    np.testing.assert_allclose(raw[:, :2].sum(axis=0), 1.0, rtol=1e-5)
    # Through compute_apam as well.
    np.testing.assert_allclose(compute_apam(tsm, lo, hi, ETA, renormalize=False)[0], raw,
                               rtol=1e-6)
    np.testing.assert_allclose(compute_apam(tsm, lo, hi, ETA)[0], norm, rtol=1e-6)


def test_p_tcr_weights_are_unclipped_and_combine_renormalises_by_default():
    # Eq. 20 has no clip (Eq. 27 does): with MIN_R, MAX_R = 4, 8 a row at V_R = 10 weighs
    # 1.5 against 0.5 for a row at 6, so position 0 is T0 with 0.75 and T1 with 0.25
    # (clipped weights 1 and 0.5 would give 2/3 and 1/3).
    tsm = make_tsm([[[0, 1]], [[1, 0]]], [10.0, 6.0], [[[5.0, 5.0]], [[5.0, 5.0]]],
                   np.ones((2, 1)))
    p_tcr, _, p_sr, w1 = auv_matrices(*auv_slice(tsm, 0), 4.0, 8.0, ETA)
    np.testing.assert_allclose(p_tcr, [[0.75, 0.25], [0.25, 0.75]], rtol=1e-6)
    np.testing.assert_array_equal(w1, [0.0, 0.0])  # var(5, 5) = 0
    # Renormalised by default, over the indicators whose column is defined: with P_e empty
    # (a direct call; the package's w_e = exp(.) > 0 never leaves it so) the mass is that of
    # the other two, 1/2, and the column is (w1 P_sr + (1 - w1) P_tcr) / 2 / (1/2) = P_tcr.
    got = combine(p_tcr, jnp.zeros_like(p_tcr), p_sr, w1)
    np.testing.assert_allclose(got, p_tcr, rtol=1e-6)
    np.testing.assert_allclose(combine(p_tcr, jnp.zeros_like(p_tcr), p_sr, w1,
                                       renormalize=False), p_tcr / 2, rtol=1e-6)


# ------------------------------------------------------------------ entropy, Eqs. 23-25


def test_entropy_eq_24():
    for m, want in ((0, IE0), (1, IE1)):
        seq, _, _, _, filled = auv_slice(HAND, m)
        np.testing.assert_allclose(entropy(seq, filled, 3), want, rtol=1e-6)
    seq, _, _, _, _ = auv_slice(HAND, 0)
    # Rows 0 and 1 only: every column (1/2, 1/2) or (1): 2 ln 2.
    np.testing.assert_allclose(entropy(seq, jnp.array([True, True, False]), 3),
                               2 * np.log(2.0), rtol=1e-6)
    # One row, or none, or an AUV that never salvaged: 0 (0 ln 0 = 0, no NaN).
    for filled in ([True, False, False], [False, False, False]):
        assert float(entropy(seq, jnp.array(filled), 3)) == 0.0
    assert float(entropy(jnp.full((3, 3), -1, jnp.int32), jnp.ones(3, bool), 3)) == 0.0


def test_entropy_weight_eq_25_and_its_clip():
    np.testing.assert_allclose(apam.entropy_weight(7.0, 7.5, 0.0, np.log(2.0)), np.sqrt(2.0),
                               rtol=1e-6)
    np.testing.assert_allclose(apam.entropy_weight(7.0, 8.5, IE0, H), np.exp(1.5 * (H - IE0)),
                               rtol=1e-6)
    assert float(apam.entropy_weight(0.0, 1e6, 0.0, 1.0)) == pytest.approx(np.exp(10.0), rel=1e-6)
    assert float(apam.entropy_weight(0.0, 1e6, 1.0, 0.0)) == pytest.approx(np.exp(-10.0), rel=1e-6)
    assert float(apam.entropy_weight(0.0, 1e30, 0.0, 1e30)) == pytest.approx(np.exp(10.0), rel=1e-6)
    assert float(apam.entropy_weight(0.0, 100.0, 0.0, 1.0, clip=3.0)) == pytest.approx(np.exp(3.0))


def test_w_e_of_a_row_that_fills_an_empty_one():
    part = make_tsm(SEQ, V_R, V_SR, W_E, filled=[True, True, False])
    part = part.replace(seq=part.seq.at[2].set(-1), v_sr=part.v_sr.at[2].set(0.0))
    new_seq = jnp.array(SEQ[2], jnp.int32)
    tsm, changed = insert_episode(part, new_seq, jnp.float32(8.5), jnp.asarray(V_SR[2]))
    assert bool(changed)
    # er: (10 + 4) / 2 = 7 -> (10 + 4 + 8.5) / 3 = 7.5. ie: AUV 0 2 ln 2 -> IE0, AUV 1 0 -> ln 2.
    want = np.exp([(7.5 - 7.0) * (IE0 - 2 * np.log(2.0)), (7.5 - 7.0) * (IE1 - 0.0)])
    np.testing.assert_allclose(tsm.w_e[2], want, rtol=1e-5)
    np.testing.assert_allclose(tsm.w_e[:2], W_E[:2])  # the old rows keep theirs
    np.testing.assert_array_equal(tsm.seq, np.asarray(SEQ))
    np.testing.assert_allclose(tsm.v_r, [10.0, 4.0, 8.5])
    np.testing.assert_allclose(tsm.v_sr[2], V_SR[2])
    assert np.all(np.asarray(tsm.filled))


def test_w_e_of_a_row_that_replaces_the_lowest():
    new_seq = jnp.array([[2, 1, 0], [1, -1, -1]], jnp.int32)
    sr = jnp.array([[1.0, 2.0, 3.0], [9.0, 9.0, 9.0]])
    tsm, changed = insert_episode(HAND, new_seq, jnp.float32(8.5), sr)
    assert bool(changed)
    # Row 1 (V_R 4) goes. er: 7 -> (10 + 8.5 + 7) / 3 = 8.5. AUV 0 columns become
    # (T0 2, T2 1), (T1 2, T2 1), (T0): 2 H; AUV 1 column 0 (T2 1, T1 2): H.
    want = np.exp([1.5 * (2 * H - IE0), 1.5 * (H - IE1)])
    np.testing.assert_allclose(want[0], 0.5, rtol=1e-6)  # 1.5 * (H - ln 3) = -ln 2
    np.testing.assert_allclose(tsm.w_e[1], want, rtol=1e-5)
    np.testing.assert_array_equal(tsm.seq[1], new_seq)
    np.testing.assert_allclose(tsm.v_r, [10.0, 8.5, 7.0])
    np.testing.assert_allclose(tsm.v_sr[1], [[1.0, 2.0, 3.0], [9.0, 0.0, 0.0]])  # 0 where -1


def test_first_row_has_w_e_one():
    tsm, changed = insert_episode(init_tsm(3, 2, 3), jnp.array(SEQ[0], jnp.int32),
                                    jnp.float32(5.0),
                                       jnp.asarray(V_SR[0]))
    assert bool(changed)
    np.testing.assert_array_equal(tsm.w_e[0], [1.0, 1.0])
    np.testing.assert_array_equal(tsm.filled, [True, False, False])
    np.testing.assert_array_equal(tsm.seq[0], SEQ[0])


def test_mean_reward_averages_the_filled_rows_and_is_0_when_empty():
    # er of Eq. 25: the mean V_R of the filled rows only; an empty TSM has none, and its er is
    # 0 (the first episode's entropy weight compares against that).
    empty = init_tsm(3, 2, 3)
    assert float(mean_reward(empty)) == 0.0
    seq, sr = jnp.array(SEQ[0], jnp.int32), jnp.asarray(V_SR[0])
    one = write_row(empty, 2, seq, jnp.float32(-6.0), sr, jnp.ones(2))
    assert float(mean_reward(one)) == -6.0  # rows 0 and 1 (V_R 0, unfilled) do not count
    two = write_row(one, 0, seq, jnp.float32(9.0), sr, jnp.ones(2))
    assert float(mean_reward(two)) == 1.5  # (9 - 6) / 2


# ------------------------------------------------------------------------- Eq. 19


def tsm_with(v_r, filled):
    n = len(v_r)
    return make_tsm(np.full((n, 2, 3), -1), v_r, np.zeros((n, 2, 3)), np.ones((n, 2)), filled)


@pytest.mark.parametrize("v_r, filled, tcr, row, goes", [
    ([9.0, 0.0, 0.0], [True, False, False], -100.0, 1, True),  # not full: even a low TCR
    ([9.0, 0.0, 5.0], [True, False, True], -100.0, 1, True),  # the first empty row
    ([0.0, 0.0, 0.0], [False, False, False], 1.0, 0, True),
    ([5.0, 2.0, 7.0], [True, True, True], 3.0, 1, True),  # full, lowest beaten
    ([5.0, 2.0, 7.0], [True, True, True], 1.0, None, False),  # full, not beaten
    ([5.0, 2.0, 2.0], [True, True, True], 3.0, 1, True),  # tied lowest: the first
    ([5.0, 2.0, 2.0], [True, True, True], 2.0, None, False),  # equal is not greater
])
def test_eq_19_choose_row_and_insert(v_r, filled, tcr, row, goes):
    tsm = tsm_with(v_r, filled)
    r, ok = choose_row(tsm, jnp.float32(tcr))
    assert bool(ok) == goes
    if goes:
        assert int(r) == row
    seq = jnp.array([[1, 0, -1], [2, -1, -1]], jnp.int32)
    new, changed = insert_episode(tsm, seq, jnp.float32(tcr), jnp.ones((2, 3)))
    assert bool(changed) == goes
    if goes:
        want_v = np.array(v_r, np.float32)
        want_v[row] = tcr
        np.testing.assert_array_equal(new.v_r, want_v)
        want_seq = np.full((3, 2, 3), -1)
        want_seq[row] = [[1, 0, -1], [2, -1, -1]]
        np.testing.assert_array_equal(new.seq, want_seq)
        want_f = np.array(filled)
        want_f[row] = True
        np.testing.assert_array_equal(new.filled, want_f)
    else:
        assert_trees_equal(new, tsm)


HELD = np.array([[[1, 0, -1], [2, -1, -1]],    # row 0
                 [[0, -1, -1], [1, 2, -1]],    # row 1
                 [[-1, -1, -1], [-1, -1, -1]]])  # row 2 (empty in the cases below)


@pytest.mark.parametrize("seq, filled, tcr, unique, goes", [
    ([[1, 0, -1], [2, -1, -1]], [True, True, False], 50.0, False, True),  # repeat admitted
    ([[1, 0, -1], [2, -1, -1]], [True, True, False], 50.0, True, False),  # repeat of row 0
    ([[0, -1, -1], [1, 2, -1]], [True, True, True], 50.0, True, False),  # of row 1, full TSM
    ([[1, 0, -1], [2, -1, -1]], [False, True, False], 50.0, True, True),  # row 0 not filled
    ([[1, 0, -1], [-1, -1, -1]], [True, True, False], 50.0, True, True),  # a prefix is new
    ([[0, 1, -1], [2, -1, -1]], [True, True, True], 50.0, True, True),  # new order, beats 3
    ([[0, 1, -1], [2, -1, -1]], [True, True, True], 1.0, True, False),  # new but not better
    # Equal to the padding of row 2, which is not filled: only filled rows count as held.
    ([[-1, -1, -1], [-1, -1, -1]], [True, True, False], 0.0, True, True),
])
def test_eq_19_unique_admits_only_new_sequences(seq, filled, tcr, unique, goes):
    tsm = make_tsm(HELD, [4.0, 3.0, 5.0], np.zeros((3, 2, 3)), np.ones((3, 2)), filled)
    seq = jnp.asarray(seq, jnp.int32)
    _, ok = choose_row(tsm, jnp.float32(tcr), seq, unique)
    assert bool(ok) == goes
    new, changed = insert_episode(tsm, seq, jnp.float32(tcr), jnp.ones((2, 3)), unique=unique)
    assert bool(changed) == goes
    if not goes:
        assert_trees_equal(new, tsm)
    else:
        assert int(jnp.sum(jnp.all(new.seq == seq, axis=(1, 2)) & new.filled)) >= 1


CFG3 = AmendmentConfig(tsm_size=3, tsm_unique=False)
"""Repeats admitted, so one sequence can walk through Eq. 19's cases (``tsm_unique`` has its
own cases above)."""


def test_observe_episode_min_max_and_changes():
    state = init_amendment(CFG3, 2, 3)
    seq = jnp.array([[0, 1, -1], [2, -1, -1]], jnp.int32)
    sr = jnp.array([[1.0, 2.0, 0.0], [3.0, 0.0, 0.0]])
    tcrs = [5.0, -3.0, 8.0, 1.0, 0.0, 9.0]
    # (MIN_R, MAX_R, changes, V_R) after each: fill x3, 1 beats -3, 0 < 1 no, 9 beats 1.
    want = [(5, 5, 1, [5, 0, 0]), (-3, 5, 2, [5, -3, 0]), (-3, 8, 3, [5, -3, 8]),
            (-3, 8, 4, [5, 1, 8]), (-3, 8, 4, [5, 1, 8]), (-3, 9, 5, [5, 9, 8])]
    for tcr, (lo, hi, n, v_r) in zip(tcrs, want):
        state = observe(CFG3, state, seq, jnp.float32(tcr), sr)
        assert float(state.min_r) == lo and float(state.max_r) == hi
        assert int(state.changes) == n
        np.testing.assert_array_equal(state.tsm.v_r, v_r)
        assert_finite(state)


# -------------------------------------------------------------------- Eqs. 31 and 32


def test_momentum_eq_31_by_hand():
    d = jnp.array([[0.1, -0.2]])
    new = jnp.array([[0.6, 0.0]])
    old = jnp.array([[0.2, 0.5]])
    # Changed: 0.7 d + 0.3 (new - old) = (0.07 + 0.12, -0.14 - 0.15). Unchanged: 0.9 d.
    np.testing.assert_allclose(apam.update_momentum(d, new, old, True, 0.9, 0.7),
                               [[0.19, -0.29]], rtol=1e-6)
    np.testing.assert_allclose(apam.update_momentum(d, new, old, False, 0.9, 0.7),
                               [[0.09, -0.18]], rtol=1e-6)


def test_momentum_through_observe_episode():
    cfg = CFG3  # w2 = 0.9, w3 = 0.7
    d0 = np.linspace(-0.3, 0.3, 18).reshape(2, 3, 3).astype(np.float32)
    old = np.full((2, 3, 3), 0.25, np.float32)
    state = AmendmentState(tsm=HAND, min_r=jnp.float32(MIN_R), max_r=jnp.float32(MAX_R),
                           apam=jnp.asarray(old), momentum=jnp.asarray(d0),
                           changes=jnp.int32(3))
    seq = jnp.array([[2, 1, 0], [1, -1, -1]], jnp.int32)
    sr = jnp.zeros((2, 3))
    up = observe(cfg, state, seq, jnp.float32(8.5), sr)  # replaces row 1
    assert int(up.changes) == 4
    np.testing.assert_allclose(up.momentum, 0.7 * d0 + 0.3 * (np.asarray(up.apam) - old),
                               rtol=1e-5, atol=1e-7)
    # A non-update (TSM full, 3 < lowest V_R 4) only decays d.
    same = observe(cfg, state, seq, jnp.float32(3.0), sr)
    assert int(same.changes) == 3
    assert_trees_equal(same.tsm, HAND)
    np.testing.assert_allclose(same.momentum, 0.9 * d0, rtol=1e-6)
    # A non-update with a new MIN_R changes the APAM (Eq. 20) but d still only decays.
    low = observe(cfg, state, seq, jnp.float32(-8.0), sr)
    assert float(low.min_r) == -8.0 and int(low.changes) == 3
    np.testing.assert_allclose(low.momentum, 0.9 * d0, rtol=1e-6)
    # Column 0 of AUV 0 with MIN_R = -8, MAX_R = 12: w_tcr = (V_R + 8) / 20 = 0.9, 0.6, 0.75;
    # w_sr = (3 + 8) / 20, (1 + 8) / 20, (13 + 8) / 20 -> 1; P_e and w1 = eta as before.
    p_tcr = np.array([0.9 + 0.75, 0.6, 0.0]) / 2.25
    p_sr = np.array([0.55 + 1.0, 0.45, 0.0]) / 2.0
    want = (ETA * p_sr + (1 - ETA) * p_tcr + P_E0[:, 0]) / 2
    np.testing.assert_allclose(np.asarray(low.apam)[0, :, 0], want, rtol=1e-5)
    assert not np.allclose(want, APAM0[:, 0])
    np.testing.assert_allclose(np.asarray(low.apam)[0].sum(axis=0), 1.0, rtol=1e-5)


def test_apam_for_episode_eq_32():
    a = jnp.array([[0.9, 0.1, 0.5]])
    d = jnp.array([[0.3, -0.4, 0.2]])
    even, active = apam.apam_for_episode(a, d, 52, 50)
    np.testing.assert_allclose(even, [[1.0, 0.0, 0.7]], rtol=1e-6)  # a + d, clipped to [0, 1]
    assert bool(active)
    odd, active = apam.apam_for_episode(a, d, 53, 50)
    np.testing.assert_allclose(odd, a)
    assert bool(active)
    for ep in (1, 49, 50):  # inactive while episode <= M
        assert not bool(apam.apam_for_episode(a, d, ep, 50)[1])
    assert bool(apam.apam_for_episode(a, d, 51, 50)[1])
    off, _ = apam.apam_for_episode(a, d, 52, 50, momentum=False)
    np.testing.assert_allclose(off, a)


# ---------------------------------------------------------------- degenerate inputs


def test_degenerate_inputs_are_finite():
    empty = init_tsm(3, 2, 3)
    for lo, hi in ((jnp.inf, -jnp.inf), (0.0, 0.0), (-1.0, 1.0)):
        out = np.asarray(compute_apam(empty, lo, hi, ETA))
        np.testing.assert_array_equal(out, 0.0)
    cfg = CFG3
    state = init_amendment(cfg, 2, 3)
    assert_finite(compute_apam(state.tsm, state.min_r, state.max_r, ETA))

    # One row: MIN_R == MAX_R, every weight 1; each held position is certain.
    one = observe(cfg, state, jnp.array([[1, 2, -1], [-1, -1, -1]], jnp.int32),
                          jnp.float32(-7.0), jnp.array([[3.0, 4.0, 0.0], [0.0, 0.0, 0.0]]))
    assert_finite(one)
    want = np.zeros((2, 3, 3))
    want[0, 1, 0] = want[0, 2, 1] = 1.0
    np.testing.assert_allclose(one.apam, want, atol=1e-6)
    np.testing.assert_allclose(one.momentum, 0.3 * want, atol=1e-6)

    # All TCRs equal: w_tcr = w_sr = 1 and w_e = 1 (er never moves), so APAM = C'.
    st_ = state
    for s in ([0, 1, 2], [1, 0, 2], [0, 2, 1]):
        st_ = observe(cfg, st_, jnp.array([s, [-1, -1, -1]], jnp.int32), jnp.float32(5.0),
                              jnp.full((2, 3), 5.0))
    assert float(st_.min_r) == float(st_.max_r) == 5.0
    np.testing.assert_array_equal(st_.tsm.w_e, 1.0)
    c = np.array([[2 / 3, 1 / 3, 0], [1 / 3, 1 / 3, 1 / 3], [0, 1 / 3, 2 / 3]])
    np.testing.assert_allclose(st_.apam[0], c, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(st_.apam[1], 0.0)  # the AUV that salvaged nothing
    assert_finite(st_)

    # Huge TCR jumps: the exponent of w_e is clipped (Eq. 25), everything stays finite.
    part = make_tsm(SEQ, V_R, V_SR, W_E, filled=[True, True, False])
    part = part.replace(seq=part.seq.at[2].set(-1))
    up, _ = insert_episode(part, jnp.array(SEQ[2], jnp.int32), jnp.float32(1e6),
                                jnp.asarray(V_SR[2]))
    np.testing.assert_allclose(up.w_e[2], np.exp([10.0, 10.0]), rtol=1e-6)  # entropy rose
    # The clip is the caller's (TrainConfig.entropy_clip), not only the default 10.
    up2, _ = insert_episode(part, jnp.array(SEQ[2], jnp.int32), jnp.float32(1e6),
                            jnp.asarray(V_SR[2]), entropy_clip=2.0)
    np.testing.assert_allclose(up2.w_e[2], np.exp([2.0, 2.0]), rtol=1e-6)
    # By default a sequence the TSM already holds is admitted again (Eq. 19 compares the TCR
    # only); tsm_unique refuses it.
    for unique, admitted in ((None, True), (True, False)):
        kw = {} if unique is None else {"unique": unique}
        _, changed = insert_episode(up, jnp.array(SEQ[2], jnp.int32), jnp.float32(2e6),
                                    jnp.asarray(V_SR[2]), **kw)
        assert bool(changed) == admitted, unique
    down, _ = insert_episode(HAND, jnp.array([[2, 1, 0], [1, -1, -1]], jnp.int32),
                                  jnp.float32(1e6), jnp.zeros((2, 3)))
    np.testing.assert_allclose(down.w_e[1], np.exp([-10.0, -10.0]), rtol=1e-6)  # it fell
    for tsm in (up, down):
        out = np.asarray(compute_apam(tsm, -1e6, 1e6, ETA))
        assert np.all(np.isfinite(out))
        np.testing.assert_allclose(out[0].sum(axis=0), 1.0, rtol=1e-5)
    big = AmendmentState(tsm=HAND, min_r=jnp.float32(MIN_R), max_r=jnp.float32(MAX_R),
                         apam=jnp.zeros((2, 3, 3)), momentum=jnp.zeros((2, 3, 3)),
                         changes=jnp.int32(3))
    for tcr in (1e30, -1e30):
        assert_finite(observe(cfg, big, jnp.array([[2, 1, 0], [1, -1, -1]], jnp.int32),
                                      jnp.float32(tcr), jnp.full((2, 3), tcr)))


# ----------------------------------------------------- property: every defined column sums to 1

PN, PU, PM = 4, 2, 4  # rows, AUVs, targets of the property test


def ref_apam(seq, v_r, v_sr, w_e, filled, min_r, max_r, eta):
    """Eq. 30 literally (no renormalisation), by loops, in float64."""
    span = max_r - min_r
    out = np.zeros((PU, PM, PM))
    for m in range(PU):
        mt, me, ms = np.zeros((PM, PM)), np.zeros((PM, PM)), np.zeros((PM, PM))
        w1 = np.zeros(PM)
        for j in range(PM):
            vals = []
            for k in range(PN):
                i = seq[k, m, j]
                if not filled[k] or i < 0:
                    continue
                vals.append(v_sr[k, m, j])
                mt[i, j] += (v_r[k] - min_r) / span if span > 0 else 1.0
                me[i, j] += w_e[k, m]
                ms[i, j] += min(max((v_sr[k, m, j] - min_r) / span, 0.0), 1.0) if span > 0 else 1.0
            if len(vals) >= 2:
                w1[j] = min(eta, np.arctan(np.var(vals)) / np.pi)
        p = []
        for mat in (mt, me, ms):
            tot = mat.sum(axis=0)
            p.append(np.where(tot > 0, mat / np.where(tot > 0, tot, 1.0), 0.0))
        out[m] = (w1 * p[2] + (1 - w1) * p[0] + p[1]) / 2
    return out


@st.composite
def tsm_cases(draw):
    seq = np.full((PN, PU, PM), -1, np.int32)
    for k in range(PN):
        for m in range(PU):
            perm = draw(st.permutations(range(PM)))
            n = draw(st.integers(0, PM))
            seq[k, m, :n] = perm[:n]
    filled = np.array(draw(st.lists(st.booleans(), min_size=PN, max_size=PN)))
    half = st.integers(-40, 40).map(lambda x: x / 2)
    v_r = np.array(draw(st.lists(st.one_of(half, st.sampled_from([0.0, 1.0])),
                                 min_size=PN, max_size=PN)))
    v_sr = np.array(draw(st.lists(half, min_size=PN * PU * PM, max_size=PN * PU * PM)))
    v_sr = np.where(seq >= 0, v_sr.reshape(PN, PU, PM), 0.0)
    w_e = np.exp(np.array(draw(st.lists(st.integers(-10, 10), min_size=PN * PU,
                                        max_size=PN * PU)), float)).reshape(PN, PU)
    gap = st.sampled_from([0.0, 0.5, 3.0])
    base = v_r[filled] if filled.any() else np.array([draw(half)])
    min_r, max_r = base.min() - draw(gap), base.max() + draw(gap)
    return seq, v_r, v_sr, w_e, filled, min_r, max_r


@settings(max_examples=30, deadline=None)
@given(tsm_cases())
def test_property_defined_columns_sum_to_one(case):
    seq, v_r, v_sr, w_e, filled, min_r, max_r = case
    tsm = make_tsm(seq, v_r, v_sr, w_e, filled)
    got = np.asarray(compute_apam(tsm, np.float32(min_r), np.float32(max_r), ETA))
    assert np.all(np.isfinite(got)) and np.all(got >= 0) and np.all(got <= 1 + 1e-6)
    # Column j of AUV m is defined when a filled row holds a target at position j.
    defined = np.any((seq >= 0) & filled[:, None, None], axis=0)  # (PU, PM)
    sums = got.sum(axis=1)
    np.testing.assert_allclose(sums[defined], 1.0, rtol=1e-5)
    np.testing.assert_array_equal(got.transpose(0, 2, 1)[~defined], 0.0)
    # Without renormalisation it is Eq. 30 literally (the numpy reference).
    raw = np.asarray(compute_apam(tsm, np.float32(min_r), np.float32(max_r), ETA, renormalize=False))
    want = ref_apam(seq, v_r, v_sr, w_e, filled, min_r, max_r, ETA)
    np.testing.assert_allclose(raw, want, rtol=1e-4, atol=1e-5)
    # and where all three indicators are defined (P_tcr, P_sr non-zero) both agree.
    full = np.isclose(want.sum(axis=1), 1.0, atol=1e-5)
    np.testing.assert_allclose(got.transpose(0, 2, 1)[full], raw.transpose(0, 2, 1)[full],
                               rtol=1e-4, atol=1e-5)


# ------------------------------------------------------------------ the action, Eq. 33

DIRS = np.array([[0, 0], [0, 1], [C45, C45], [1, 0], [C45, -C45], [0, -1], [-C45, -C45],
                 [-1, 0], [-C45, C45]] + [[0, 1], [C45, C45], [1, 0], [C45, -C45], [0, -1],
                                          [-C45, -C45], [-1, 0], [-C45, C45]])


def ref_factors(col, pos, targets, is_open):
    f = np.ones(17)
    for i, t in enumerate(targets):
        delta = np.asarray(t, float) - pos
        if not is_open[i] or np.linalg.norm(delta) == 0:
            continue
        cos = DIRS @ (delta / np.linalg.norm(delta))
        f += col[i] * np.maximum(0.0, cos)
    f[0] = 1.0
    return f


def softmax(q):
    e = np.exp(q - q.max())
    return e / e.sum()


def test_amendment_by_hand():
    pos = jnp.array([0.0, 0.0])
    targets = jnp.array([[0.0, 5.0], [5.0, 0.0], [0.0, -4.0]])
    is_open = jnp.array([True, False, True])  # T1 (east) is closed; T2 (south) has weight 0
    col = jnp.array([0.5, 0.9, 0.0])
    fac = np.asarray(amendment_factors(col, pos, targets, is_open))
    n, ne = 1.5, 1 + 0.5 * C45
    want = np.array([1, n, ne, 1, 1, 1, 1, 1, ne, n, ne, 1, 1, 1, 1, 1, ne])
    np.testing.assert_allclose(fac, want, rtol=1e-6)
    # In the distribution: APAM column 1 holds these weights, column 0 would favour south.
    table = jnp.stack([jnp.array([0.0, 0.0, 1.0]), col, jnp.zeros(3)], axis=1)  # [i, j]
    p = np.asarray(amended(jnp.zeros(17), table, 1, pos, targets, is_open, True))
    z = np.sum(want / 17)
    np.testing.assert_allclose(p, want / 17 / z, rtol=1e-6)
    np.testing.assert_allclose(p[0], (1 / 17) / z, rtol=1e-6)  # stay: factor 1
    np.testing.assert_allclose(p.sum(), 1.0, rtol=1e-6)
    assert p[1] == p[9] == p.max() and p[3] == p[0] and p[5] == p[0]
    # The last subtask (j = N_m - 1) reads the last column.
    last = jnp.stack([jnp.zeros(3), jnp.zeros(3), col], axis=1)
    np.testing.assert_allclose(amended(jnp.zeros(17), last, 2, pos, targets, is_open, True),
                               want / 17 / z, rtol=1e-6)
    # A target closer than a metre points the same way as a far one (the cosine of the unit
    # direction, whatever the distance): north alone is raised, by 1 + 0.6.
    near, far = (np.asarray(amendment_factors(jnp.array([0.6]), jnp.array([1.0, 1.0]),
                                              jnp.array([[1.0, y]]), jnp.array([True])))
                 for y in (1.5, 6.0))
    np.testing.assert_allclose(near, far, rtol=1e-6)
    assert near[1] == pytest.approx(1.6) and near[0] == 1.0 and near[5] == 1.0
    # Inactive, or past the last subtask (j >= N_m): softmax(Q) unchanged.
    q = jnp.asarray(np.linspace(-1, 2, 17))
    for j, active in ((1, False), (3, True), (7, True)):
        p = amended(q, table, j, pos, targets, is_open, active)
        np.testing.assert_allclose(p, softmax(np.asarray(q)), rtol=1e-6)


def test_amendment_only_raises_moves_toward_weighted_open_targets():
    rng = np.random.default_rng(7)
    q = rng.normal(size=17).astype(np.float32)
    pos = np.array([4.0, 6.0])
    targets = np.array([[9.0, 6.5], [4.0, 6.0], [1.0, 1.0], [8.0, 9.0], [2.0, 9.0]])
    is_open = np.array([True, True, False, True, True])
    col = np.array([0.7, 1.0, 1.0, 0.0, 0.2])  # T1 sits on the AUV, T2 closed, T3 weight 0
    p = np.asarray(amended(jnp.asarray(q), jnp.tile(col[:, None], (1, 5)), 2,
                                        jnp.asarray(pos), jnp.asarray(targets),
                                        jnp.asarray(is_open), True))
    f = ref_factors(col, pos, targets, is_open)
    base = softmax(q.astype(float))
    np.testing.assert_allclose(p, base * f / np.sum(base * f), rtol=1e-5)
    np.testing.assert_allclose(p.sum(), 1.0, rtol=1e-6)
    ratio = p / base
    # Pointing at T0 (east) or T4 (north-west) with positive cosine: raised above stay's ratio
    # 1 / Z; every other move has exactly stay's ratio.
    lifted = np.zeros(17, bool)
    for i in (0, 4):
        lifted |= DIRS @ (targets[i] - pos) > 1e-9
    assert lifted[1:].any() and (~lifted[1:]).any()
    assert np.all(ratio[lifted] > ratio[0] * (1 + 1e-4))
    np.testing.assert_allclose(ratio[~lifted], ratio[0], rtol=1e-5)
    np.testing.assert_allclose(ratio[0], 1 / np.sum(base * f), rtol=1e-5)


def test_amended_distributions_skip_completed_and_dissolved_targets():
    params = paper_params()
    _, state = jax.jit(lambda k: reset(k, params))(jax.random.PRNGKey(0))
    pos = np.array([[5.0, 5.0], [2.0, 2.0], [7.0, 3.0]], np.float32)
    tpos = np.array([[5.0, 9.0], [9.0, 5.0], [1.0, 5.0], [5.0, 1.0], [1.0, 1.0]], np.float32)
    state = state.replace(
        auv_pos=jnp.asarray(pos), target_pos=jnp.asarray(tpos),
        completed=jnp.array([True, False, False, False, False]),
        target_weight=state.target_weight.at[1].set(0.0),  # T1 dissolved
        salvages=jnp.array([1, 5, 2], jnp.int32))
    view = agent_view(state, None)
    is_open = np.array([False, False, True, True, True])
    rng = np.random.default_rng(3)
    table = rng.uniform(0, 1, (3, 5, 5)).astype(np.float32)
    q = rng.normal(size=(3, 17)).astype(np.float32)
    p = np.asarray(amended_all(jnp.asarray(q), jnp.asarray(table), view, True))
    for m, j in ((0, 1), (2, 2)):
        f = ref_factors(table[m, :, j], pos[m], tpos, is_open)
        base = softmax(q[m].astype(float))
        np.testing.assert_allclose(p[m], base * f / np.sum(base * f), rtol=1e-5)
    # AUV 0 at (5, 5): T0 (north) and T1 (east) are closed, the open ones lie W, S, SW:
    # N, NE, E keep stay's ratio; W, S, SW are raised.
    ratio = p[0] / softmax(q[0].astype(float))
    np.testing.assert_allclose(ratio[[1, 2, 3, 9, 10, 11]], ratio[0], rtol=1e-5)
    assert np.all(ratio[[5, 6, 7, 13, 14, 15]] > ratio[0] * 1.01)
    np.testing.assert_allclose(p[1], softmax(q[1].astype(float)), rtol=1e-6)  # j = N_m
    off = np.asarray(amended_all(jnp.asarray(q), jnp.asarray(table), view, False))
    np.testing.assert_allclose(off, np.stack([softmax(x.astype(float)) for x in q]), rtol=1e-6)


# --------------------------------------------------------- batched update, docs/training.md


def test_observe_episodes_equals_sequential_updates():
    cfg = CFG3
    rng = np.random.default_rng(0)

    def episode():
        seq = np.full((2, 3), -1, np.int32)
        for m in range(2):
            n = rng.integers(0, 4)
            seq[m, :n] = rng.permutation(3)[:n]
        return seq, rng.normal(size=(2, 3)).astype(np.float32) * 5

    state = init_amendment(cfg, 2, 3)
    for tcr in (1.0, 4.0):
        s, r = episode()
        state = observe(cfg, state, jnp.asarray(s), jnp.float32(tcr), jnp.asarray(r))
    # V_R (1, 4, -) -> fill (1, 4, 2); -5 no; 6 beats 1 (6, 4, 2); 6 beats 2 (6, 4, 6); 3 no;
    # 6 beats 4 (6, 6, 6); 6 ties the lowest: no; 9 replaces the first 6 (9, 6, 6).
    tcrs = np.array([2.0, -5.0, 6.0, 6.0, 3.0, 6.0, 6.0, 9.0], np.float32)
    eps = [episode() for _ in tcrs]
    seqs = jnp.asarray(np.stack([e[0] for e in eps]))
    srs = jnp.asarray(np.stack([e[1] for e in eps]))
    batched = jax.jit(observe_episodes, static_argnums=0)(cfg, state, seqs, jnp.asarray(tcrs), srs)
    seq_state = state
    for e in range(len(tcrs)):
        seq_state = observe(cfg, seq_state, seqs[e], jnp.asarray(tcrs[e]), srs[e])
    la, ta = jax.tree.flatten(host(batched))
    lb, tb = jax.tree.flatten(host(seq_state))
    assert ta == tb
    for a, b in zip(la, lb):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)
    assert int(batched.changes) == 2 + 5
    np.testing.assert_array_equal(batched.tsm.v_r, [9.0, 6.0, 6.0])
    assert float(batched.min_r) == -5.0 and float(batched.max_r) == 9.0


# ------------------------------------------------------- the agent in the training loop

PARAMS = paper_params()
# 16 episodes = 8 iterations of E = 2, chunks of K = 2; amendment from episode 4 on.
CFG = TrainConfig(algo="apaa", episodes=16, num_envs=2, num_seeds=2, seed=1, hidden=8, layers=1,
                  batch_size=16, buffer_size=512, target_period=4, updates_per_round=1, eps0=0.8,
                  eps_decay=0.9, eval_every=8, iters_per_call=2, amend_after=3, tsm_size=3)
CLI_SETS = ["hidden=8", "layers=1", "batch_size=16", "buffer_size=512", "target_period=4",
            "updates_per_round=1", "eps0=0.8", "eps_decay=0.9", "eval_every=8", "iters_per_call=2",
            "amend_after=3", "tsm_size=3"]
QUIET = {"progress": False, "log": lambda *a, **k: None}


def restore(run, config=CFG):
    train = make_train(config, PARAMS)
    template = jax.vmap(train.init)(seed_keys(config))
    ck = Checkpointer(Path(run) / "checkpoints")
    state = ck.restore(template)
    ck.close()
    return state


@pytest.fixture(scope="module")
def direct(compile_cache):
    """make_train's chunk program, the run_training way (one seed-block program per block):
    4 calls of K = 2, twice per seed set."""
    train = make_train(CFG, PARAMS)
    fn = blocked(lambda r: train.chunk(r, 2), CFG.seed_block)

    def run(config):
        rs = blocked(train.init, CFG.seed_block)(seed_keys(config))
        outs = []
        for _ in range(4):
            rs, out = fn(rs)
            outs.append(out)
        return host(rs), host(jax.tree.map(lambda *x: np.concatenate(x, axis=1), *outs))

    return {"a": run(CFG), "b": run(CFG), "c": run(dataclasses.replace(CFG, seed=2))}


@pytest.fixture(scope="module")
def runs(compile_cache, tmp_path_factory):
    """CFG uninterrupted through the CLI (``run.py train``, which calls run_training), and
    run_training for 8 episodes then resumed to 16."""
    base = tmp_path_factory.mktemp("apaa_runs")
    argv = ["train", "--algo", "apaa", "--scenario", "paper", "--episodes", "16", "--envs", "2",
            "--seeds", "2", "--seed", "1", "--out", str(base / "full"), "--no-progress"]
    for item in CLI_SETS:
        argv += ["--set", item]
    rc = main(argv)
    run_training(dataclasses.replace(CFG, episodes=8), PARAMS, base / "resumed", **QUIET)
    half = restore(base / "resumed")
    run_training(CFG, PARAMS, base / "resumed", resume=True, **QUIET)
    return {"base": base, "half": half, "cli_rc": rc}


def test_apaa_run_is_reproducible_and_seeds_differ(direct):
    (rs_a, out_a), (rs_b, out_b), (rs_c, out_c) = direct["a"], direct["b"], direct["c"]
    assert_trees_equal(rs_a, rs_b)  # same seed: identical TSM, APAM, momentum, networks...
    assert_trees_equal(out_a, out_b)
    amend = rs_a.agent.amend
    tcr = out_a["metrics"].tcr.reshape(2, -1)  # (S, episodes)
    assert tcr.shape == (2, 16) and np.all(np.isfinite(tcr))
    assert np.all(rs_a.episodes == 16)
    for s in range(2):
        # The amendment ran: the TSM is full of N = 3 different sequences (Eq. 19 with
        # tsm_unique), each row's V_R is the TCR of one of the run's episodes, MIN_R /
        # MAX_R are the run's extremes, and the APAM is column-stochastic where defined.
        assert amend.tsm.filled[s].all() and amend.changes[s] >= 3
        rows = {amend.tsm.seq[s, k].tobytes() for k in range(3)}
        assert len(rows) == 3
        for v in amend.tsm.v_r[s]:
            assert np.isclose(tcr[s], v, rtol=1e-6).any(), v
        assert amend.min_r[s] == tcr[s].min() and amend.max_r[s] == tcr[s].max()
        sums = amend.apam[s].sum(axis=1)
        defined = np.any(amend.tsm.seq[s] >= 0, axis=0)
        np.testing.assert_allclose(sums[defined], 1.0, rtol=1e-5)
        np.testing.assert_array_equal(sums[~defined], 0.0)
    assert amend.apam.any()
    # The two seeds of a run differ, and so does another base seed.
    assert not np.array_equal(tcr[0], tcr[1])
    assert not np.array_equal(amend.tsm.v_r[0], amend.tsm.v_r[1])
    assert not np.array_equal(out_c["metrics"].tcr, out_a["metrics"].tcr)
    assert not np.array_equal(rs_c.agent.amend.tsm.v_r, amend.tsm.v_r)


def test_agent_distribution_applies_eqs_32_and_33(direct):
    """APAAAgent.act's distribution after training: softmax(Q) while episode <= M, amended by
    APAM + d (clipped) in even episodes and by APAM in odd ones; greedy = its odd-episode
    argmax, plain_greedy = argmax Q."""
    agent = make_train(CFG, PARAMS).agent
    state = jax.tree.map(lambda x: x[0], direct["a"][0].agent)
    _, env = jax.jit(lambda k: reset(k, PARAMS))(jax.random.PRNGKey(5))
    view = observe_view(env, PARAMS)
    obs = view.obs
    q = np.asarray(agent.dqn.learner.q_values(state.dqn.params, obs), float)
    a, d = np.asarray(state.amend.apam, float), np.asarray(state.amend.momentum, float)
    assert a[:, :, 0].any()  # a non-trivial case
    pos, tpos = np.asarray(env.auv_pos, float), np.asarray(env.target_pos, float)
    dist = jax.jit(agent.distribution)
    got = {}
    for ep, table in ((3, None), (4, np.clip(a + d, 0, 1)), (5, a)):  # M = 3
        got[ep] = p = np.asarray(dist(state, view, jnp.int32(ep)))
        for m in range(3):
            base = softmax(q[m])
            if table is None:
                want = base
            else:  # subtask j = 0 at reset, every target open
                f = ref_factors(table[m, :, 0], pos[m], tpos, np.ones(5, bool))
                want = base * f / np.sum(base * f)
            np.testing.assert_allclose(p[m], want, rtol=1e-5, atol=1e-7, err_msg=f"ep {ep} AUV {m}")
    assert not np.allclose(got[3], got[5])
    if np.abs(np.clip(a + d, 0, 1) - a)[:, :, 0].max() > 1e-3:
        assert not np.allclose(got[4], got[5])
    np.testing.assert_array_equal(jax.jit(agent.greedy)(state, view), np.argmax(got[5], axis=1))
    np.testing.assert_array_equal(agent.plain_greedy(state, view), np.argmax(q, axis=1))


def test_greedy_plays_the_first_odd_episode_past_m():
    from apaa_jax.training.agents import greedy_episode

    assert [greedy_episode(m) for m in (0, 3, 4, 49, 50)] == [1, 5, 5, 51, 51]


def test_resume_restores_the_amendment_state(runs, direct):
    base = runs["base"]
    full, resumed = base / "full", base / "resumed"
    assert (resumed / "metrics.csv").read_text() == (full / "metrics.csv").read_text()
    assert (resumed / "eval.csv").read_text() == (full / "eval.csv").read_text()
    a, b = restore(full), restore(resumed)
    assert_trees_equal(a.agent.amend, b.agent.amend)  # TSM, APAM, momentum, MIN_R / MAX_R
    assert_trees_equal(a, b)
    # Same config and seed as the make_train runs: the same final state.
    assert_trees_equal(a, direct["a"][0])
    # The halfway checkpoint already held a working amendment (full TSM, an APAM, finite
    # MIN_R / MAX_R), which the resumed half carried on.
    half = host(runs["half"].agent.amend)
    assert np.all(np.asarray(runs["half"].episodes) == 8)
    assert half.tsm.filled.all() and half.apam.any() and np.isfinite(half.min_r).all()
    assert np.all(half.changes <= np.asarray(a.agent.amend.changes))


def test_cli_train_writes_tables_and_eval_reports_both_policies(runs, capsys):
    base = runs["base"]
    out = base / "full"
    assert runs["cli_rc"] == 0
    for name in ("tsm.md", "tsm.csv", "apam.md", "apam.csv"):
        assert (out / name).stat().st_size > 0, name
    amend = host(restore(out).agent.amend)
    with (out / "tsm.csv").open(newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0][:2] == ["seed", "row"] and rows[0][-1] == "V_R" and len(rows[0]) == 3 + 3 * 5
    assert len(rows) == 1 + 2 * 3
    for r in rows[1:]:
        s, k = int(r[0]), int(r[1]) - 1
        names = ["-" if t < 0 else f"T{t + 1}" for t in amend.tsm.seq[s, k].reshape(-1)]
        assert r[2:-1] == names
        assert float(r[-1]) == pytest.approx(float(amend.tsm.v_r[s, k]), abs=1e-3)
    with (out / "apam.csv").open(newline="") as f:
        rows = list(csv.reader(f))
    assert len(rows) == 1 + 2 * 3 * 5
    for r in rows[1:]:
        s, m, i = int(r[0]), int(r[1]) - 1, int(r[2][1:]) - 1
        np.testing.assert_allclose([float(x) for x in r[3:]], amend.apam[s, m, i], atol=1e-4)
    assert "T" in (out / "tsm.md").read_text() and "|" in (out / "apam.md").read_text()
    capsys.readouterr()
    assert main(["eval", "--run", str(out)]) == 0
    text = capsys.readouterr().out
    assert "APAA policy" in text and "plain Q argmax" in text


def test_state_after_recomputes_the_runs_early_state(runs):
    # Tables 1-2 after the paper's episode: the finished 16-episode run's state after 8
    # episodes, recomputed, is the checkpoint the interrupted run wrote at episode 8.
    from apaa_jax.training.runs import load_run
    from apaa_jax.workflows.snapshot import state_after

    result = load_run(runs["base"] / "full")
    early, matches = state_after(result, 8)
    assert matches
    assert_trees_equal(early, runs["half"])
    # 6 episodes = 3 iterations: one chunk of the run's K = 2, then one of 1, each chunk's
    # rows numbered from where it starts.
    assert state_after(result, 6)[1]
    # A run whose log disagrees with its program is reported as such.
    metrics = dict(result.metrics)
    metrics["tcr"] = metrics["tcr"] + (metrics["episode"] == 3)
    assert not state_after(dataclasses.replace(result, metrics=metrics), 8)[1]
    with pytest.raises(ValueError, match="multiple of num_envs = 2 in 1..16"):
        state_after(result, 7)
    # The edges of the range: the whole run is its final state, no episode is refused.
    whole, matches = state_after(result, 16)
    assert matches
    assert_trees_equal(whole, result.state)
    with pytest.raises(ValueError, match=r"in 1..16 \(the run's length\), got 0"):
        state_after(result, 0)
    # The log's row order does not matter: rows are compared by (seed, episode).
    reversed_log = {c: v[::-1] for c, v in result.metrics.items()}
    assert state_after(dataclasses.replace(result, metrics=reversed_log), 8)[1]


def test_tsm_table_counts_distinct_rows_and_shows_the_top_ones():
    import types

    from apaa_jax.reports.apaa_tables import distinct_rows, tsm_table

    seq = np.array([SEQ[0], SEQ[1], SEQ[0]])  # rows 1 and 3 hold the same sequences
    tsm = make_tsm(seq, [4.0, 9.0, 6.0], np.zeros((3, 2, 3)), np.ones((3, 2)), [True, True, True])
    amend = types.SimpleNamespace(tsm=jax.tree.map(lambda x: np.asarray(x)[None], tsm))
    assert distinct_rows(amend, 0) == 2
    lines = tsm_table(amend, 0, top=2)
    assert lines[0] == "3 filled rows, 2 different sequences."
    # Highest V_R first, 2 rows: row 2 (9.00), then row 3 (6.00); row 1 (4.00) cut.
    assert lines[4:] == ["| 2 | T2 T1 T3 | - - - | 9.00 |", "| 3 | T1 T2 - | T3 - - | 6.00 |"]
    half = make_tsm(seq, [4.0, 9.0, 6.0], np.zeros((3, 2, 3)), np.ones((3, 2)),
                    [True, False, False])
    amend = types.SimpleNamespace(tsm=jax.tree.map(lambda x: np.asarray(x)[None], half))
    assert distinct_rows(amend, 0) == 1 and tsm_table(amend, 0)[0] == "1 filled row, 1 different sequence."


def test_record_step_writes_each_subtask_reward_at_its_own_slot():
    """An AUV that salvages target 1 and then target 0: slot 0 holds T1 with the reward up
    to that step (1 + 2), slot 1 holds T0 with the reward since (0.5 + 4)."""
    from apaa_jax.amendment.sequences import init_sequences, record_step

    none, t1, t0 = (jnp.asarray(x) for x in ([[False, False]], [[False, True]], [[True, False]]))
    seqs = init_sequences(1, 2)
    for salvaged, r in ((none, 1.0), (t1, 2.0), (none, 0.5), (t0, 4.0)):
        seqs = record_step(seqs, salvaged, jnp.asarray([r]), jnp.asarray(True))
    np.testing.assert_array_equal(seqs.seq, [[1, 0]])
    np.testing.assert_array_equal(seqs.count, [2])
    np.testing.assert_allclose(seqs.subtask_reward, [[3.0, 4.5]], rtol=1e-6)
    np.testing.assert_array_equal(seqs.since, [0.0])
