"""The rank-keyed amendment: ranks, re-keyed sequences and APAM rows, and its equivalence with
the paper's index key on a fixed scenario."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from apaa_jax.amendment.keys import apam_by_target, sequences_to_ranks, target_ranks
from apaa_jax.env import make_scenario, paper_params
from apaa_jax.training.config import TrainConfig
from apaa_jax.training.make_train import make_train
from tests.trees import CROSS_PROGRAM_ATOL, CROSS_PROGRAM_RTOL


def _scenario(e0, w0):
    n = len(e0)
    return make_scenario(auv_pos=[[1, 1]], auv_speed=[1], auv_power=[1], auv_energy=[600],
                         target_pos=[[i, i] for i in range(n)], target_weight=w0,
                         target_emergency=e0, eddy_center=[[5, 5]], eddy_strength=[1.0])


def test_ranks_hand_computed():
    sc = _scenario([7.0, 9.0, 8.0, 9.0], [2.0, 5.0, 3.0, 4.0])
    # emergency, largest first, ties to the lower index: target 1 (9), 3 (9), 2 (8), 0 (7).
    np.testing.assert_array_equal(target_ranks(sc, "emergency"), [3, 0, 2, 1])
    np.testing.assert_array_equal(target_ranks(sc, "weight"), [3, 0, 2, 1])
    np.testing.assert_array_equal(target_ranks(sc, "index"), [0, 1, 2, 3])
    sc2 = _scenario([7.0, 9.0, 8.0], [5.0, 2.0, 3.0])
    np.testing.assert_array_equal(target_ranks(sc2, "weight"), [0, 2, 1])
    np.testing.assert_array_equal(target_ranks(sc2, "emergency"), [2, 0, 1])  # orders differ
    # A batch of scenarios (leading axis) is ranked scenario by scenario.
    sc3 = _scenario([9.0, 8.0, 7.0], [1.0, 2.0, 3.0])
    both = jax.tree.map(lambda a, b: jnp.stack([a, b]), sc2, sc3)
    for key in ("emergency", "weight", "index"):
        got = np.asarray(target_ranks(both, key))
        assert got.shape == (2, 3) and got.dtype == np.int32, key
        np.testing.assert_array_equal(got[0], target_ranks(sc2, key), err_msg=key)
        np.testing.assert_array_equal(got[1], target_ranks(sc3, key), err_msg=key)
    with pytest.raises(ValueError, match=r"amend key must be one of .*got 'rank'"):
        target_ranks(sc2, "rank")


def test_sequences_and_apam_rows_follow_the_ranks():
    ranks = jnp.array([2, 0, 1])
    seq = jnp.array([[0, 2, -1], [1, -1, -1]])
    np.testing.assert_array_equal(sequences_to_ranks(seq, ranks), [[2, 1, -1], [0, -1, -1]])
    # A batch of episodes (leading axis), each with its own ranks.
    other = jnp.array([0, 2, 1])
    batch = sequences_to_ranks(jnp.stack([seq, seq[::-1]]), jnp.stack([ranks, other]))
    np.testing.assert_array_equal(batch, [[[2, 1, -1], [0, -1, -1]],
                                          [[2, -1, -1], [0, 1, -1]]])
    apam = jnp.arange(18, dtype=jnp.float32).reshape(2, 3, 3)
    by_target = apam_by_target(apam, ranks)
    for t in range(3):
        np.testing.assert_array_equal(by_target[:, t], apam[:, int(ranks[t])])


def test_rank_key_is_a_relabelling_on_a_fixed_scenario():
    """On one fixed scenario a rank is a fixed relabelling of the indices, so the rank-keyed
    APAA plays the same episodes: its TSM holds the same rows with targets renamed."""
    params = paper_params()
    runs = {}
    for key in ("index", "emergency"):
        config = TrainConfig(algo="apaa", episodes=120, num_envs=4, amend_after=20,
                             updates_per_round=1, batch_size=32, apaa_key=key)
        train = make_train(config, params)
        rs, out = jax.jit(lambda k, t=train: t.train(k))(jax.random.PRNGKey(3))
        runs[key] = (rs.agent.amend, out["metrics"])
    ranks = target_ranks(params.scenario, "emergency")
    a, b = runs["index"][0], runs["emergency"][0]
    assert int(a.changes) > 3
    # Two programs (each key its own jitted train), so the floats (V_R, the APAM) agree within
    # the cross-program tolerance; the sequences and the salvage counts are integers: exact.
    np.testing.assert_array_equal(sequences_to_ranks(a.tsm.seq, ranks), b.tsm.seq)
    np.testing.assert_allclose(a.tsm.v_r, b.tsm.v_r, rtol=CROSS_PROGRAM_RTOL,
                               atol=CROSS_PROGRAM_ATOL)
    np.testing.assert_allclose(apam_by_target(b.apam, ranks), a.apam, atol=1e-6)
    np.testing.assert_array_equal(runs["index"][1].salvaged, runs["emergency"][1].salvaged)


def test_index_key_needs_no_scenario_and_rank_keys_say_they_do():
    """The index key never ranks (greedy evaluation may pass no params); a rank key ranks the
    scenario it is given and names what is missing without one."""
    from apaa_jax.env.actions import NUM_ACTIONS
    from apaa_jax.env.observation import obs_dim
    from apaa_jax.training.agents import make_agent

    params = paper_params()
    base = dict(algo="apaa", hidden=8, layers=1)
    index = make_agent(TrainConfig(**base, apaa_key="index"), obs_dim(3, 5), NUM_ACTIONS)
    assert index.ranks(None) is None and index.ranks(params) is None
    rank = make_agent(TrainConfig(**base, apaa_key="emergency"), obs_dim(3, 5), NUM_ACTIONS)
    np.testing.assert_array_equal(rank.ranks(params), target_ranks(params.scenario, "emergency"))
    with pytest.raises(ValueError, match="apaa_key='emergency' needs the scenario params"):
        rank.ranks(None)
