"""Proportional prioritized replay (Schaul et al. 2016; docs/training.md) on tiny buffers.

Expected values are worked out by hand or recomputed in numpy from the stored priorities; the
sampling test checks frequencies with a chi-square statistic and checks the statistic's power.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from apaa_jax.learners import prioritized as per
from apaa_jax.learners import replay_buffer as rb
from apaa_jax.learners.ddqn import make_ddqn
from apaa_jax.training.config import TrainConfig
from tests.trees import assert_trees_close, assert_trees_equal, trees_close

OBS = 3
# chi-square upper critical values at p = 0.001 (standard table).
CHI2_CRIT_0001 = {3: 16.27, 7: 24.32}

# Jitted once per shape: far fewer compilations than running the functions op by op.
add = jax.jit(per.add_masked_prioritized)
sample = jax.jit(per.sample_prioritized, static_argnums=2)
sample_many = jax.jit(jax.vmap(per.sample_prioritized, in_axes=(None, 0, None, None)),
                      static_argnums=2)
update = jax.jit(per.update_priorities)
ref_add = jax.jit(rb.add_masked)


def example() -> rb.Transition:
    return rb.Transition(obs=jnp.zeros((OBS,), jnp.float32), action=jnp.zeros((), jnp.int32),
                         reward=jnp.zeros((), jnp.float32),
                         next_obs=jnp.zeros((OBS,), jnp.float32),
                         discount=jnp.zeros((), jnp.float32))


def rows(start: int, n: int) -> rb.Transition:
    """``n`` rows whose action (and reward) is their id ``start, start + 1, ...``."""
    ids = np.arange(start, start + n)
    return rb.Transition(obs=jnp.asarray(np.tile(ids[:, None], (1, OBS)), jnp.float32),
                         action=jnp.asarray(ids, jnp.int32), reward=jnp.asarray(ids, jnp.float32),
                         next_obs=jnp.asarray(np.tile(-ids[:, None], (1, OBS)), jnp.float32),
                         discount=jnp.full((n,), 0.9, jnp.float32))


def buffer_with(priorities, capacity: int) -> per.PrioritizedBuffer:
    """A buffer whose first ``len(priorities)`` slots are filled (action = slot) with those p."""
    n = len(priorities)
    buf = add(per.init_prioritized(example(), capacity), rows(0, n),
                                     jnp.ones((n,), bool))
    p = np.zeros(capacity, np.float32)
    p[:n] = priorities
    return buf.replace(priorities=jnp.asarray(p))


def chi2(counts, expected) -> float:
    counts, expected = np.asarray(counts, float), np.asarray(expected, float)
    return float(np.sum((counts - expected) ** 2 / expected))


# --------------------------------------------------------------------------- sampling


def test_sampling_frequencies_follow_priorities_chi_square():
    prio = np.array([1.0, 2.0, 3.0, 4.0, 0.5, 6.0, 0.25, 8.0], np.float32)
    buf = buffer_with(prio, capacity=12)  # slots 8..11 empty
    n_batches, bsz = 200, 300
    keys = jax.random.split(jax.random.PRNGKey(0), n_batches)
    batch, idx, w = sample_many(buf, keys, bsz, 0.4)
    idx = np.asarray(idx).reshape(-1)
    assert idx.min() >= 0 and idx.max() < 8, "an empty slot was sampled"
    np.testing.assert_array_equal(np.asarray(batch.action).reshape(-1), idx)
    counts = np.bincount(idx, minlength=12)
    assert counts[8:].sum() == 0
    total = n_batches * bsz
    expected = total * prio / prio.sum()
    stat = chi2(counts[:8], expected)
    assert stat < CHI2_CRIT_0001[7], stat
    # Power: the same statistic rejects a uniform sampler, and rejects the observed counts as
    # uniform.
    uni = jax.jit(jax.vmap(lambda k: rb.sample_uniform(buf.pool, k, bsz).action))(keys)
    uni_counts = np.bincount(np.asarray(uni).reshape(-1), minlength=8)
    assert chi2(uni_counts, expected) > 100 * CHI2_CRIT_0001[7]
    assert chi2(counts[:8], np.full(8, total / 8)) > 100 * CHI2_CRIT_0001[7]
    assert np.all(np.isfinite(np.asarray(w))) and np.asarray(w).max() == pytest.approx(1.0)


def test_sampling_frequencies_after_wrap_chi_square():
    # Full buffer after a wrap: every slot is filled, P(i) = p_i / sum p over all of them.
    cap = 4
    buf = per.init_prioritized(example(), cap)
    buf = add(buf, rows(0, 6), jnp.ones((6,), bool))
    assert int(buf.pool.size) == cap and int(buf.pool.ptr) == 2
    prio = np.array([3.0, 1.0, 0.5, 2.0], np.float32)
    buf = buf.replace(priorities=jnp.asarray(prio))
    keys = jax.random.split(jax.random.PRNGKey(1), 100)
    _, idx, _ = sample_many(buf, keys, 200, 1.0)
    counts = np.bincount(np.asarray(idx).reshape(-1), minlength=cap)
    assert chi2(counts, 20000 * prio / prio.sum()) < CHI2_CRIT_0001[3]


def test_stratified_equal_priorities_one_draw_per_segment():
    # Equal priorities, B = N: segment k is [k, k+1) of the cumsum [1, 2, ..., N], so slot k.
    n = 16
    buf = buffer_with(np.ones(n, np.float32), capacity=20)
    for seed in range(5):
        _, idx, w = sample(buf, jax.random.PRNGKey(seed), n, 0.7)
        np.testing.assert_array_equal(np.asarray(idx), np.arange(n))
        np.testing.assert_allclose(np.asarray(w), np.ones(n), rtol=1e-6)


def test_each_segment_draws_its_own_uniform():
    # Draw k is u_k = (k + U_k) * total / B with U = uniform(key, (B,)), one per segment, found
    # by searchsorted(cumsum, u, side="right"): rebuilt in NumPy from the same uniforms. (One
    # uniform for every segment would put the draws at one offset in each.)
    prio = np.array([0.5, 2.0, 1.0, 3.0, 0.25, 1.25], np.float32)  # total 8, cumsum exact
    buf = buffer_with(prio, capacity=8)
    B = 4
    for seed in range(4):
        key = jax.random.PRNGKey(seed)
        _, idx, _ = sample(buf, key, B, 0.5)
        u = (np.arange(B, dtype=np.float32) + np.asarray(jax.random.uniform(key, (B,)))) * 2.0
        np.testing.assert_array_equal(np.asarray(idx),
                                      np.searchsorted(np.cumsum(prio), u, side="right"))


def test_importance_weights_when_the_priorities_sum_below_one():
    # p = [0.1, 0.3] (small TD errors), total 0.4: B = 4 segments of 0.1 on the cumsum
    # [0.1, 0.4] put draw 0 on slot 0 and draws 1-3 on slot 1, so N P = [0.5, 1.5] and
    # w = (N P)^-beta / max = [1, 3^-beta, 3^-beta, 3^-beta]: weights apply at any total.
    buf = buffer_with(np.array([0.1, 0.3], np.float32), capacity=4)
    _, idx, w = sample(buf, jax.random.PRNGKey(0), 4, 0.5)
    np.testing.assert_array_equal(np.asarray(idx), [0, 1, 1, 1])
    np.testing.assert_allclose(np.asarray(w), [1.0, *[3 ** -0.5] * 3], rtol=1e-6)


def test_zero_priority_slots_inside_filled_region_never_sampled():
    prio = np.array([0.0, 1.0, 0.0, 0.0, 2.0, 0.0], np.float32)
    buf = buffer_with(prio, capacity=8)
    keys = jax.random.split(jax.random.PRNGKey(3), 50)
    _, idx, _ = sample_many(buf, keys, 64, 0.4)
    assert set(np.unique(np.asarray(idx)).tolist()) <= {1, 4}


def test_large_buffer_indices_in_range():
    # A 100k pool 3/4 full: the per-call float32 cumsum keeps every index inside the filled part.
    cap, n = 100_000, 75_000
    prio = np.zeros(cap, np.float32)
    prio[:n] = np.random.default_rng(0).uniform(0.01, 2.0, n)
    buf = per.init_prioritized(example(), cap)
    buf = buf.replace(pool=buf.pool.replace(size=jnp.int32(n), ptr=jnp.int32(n)),
                      priorities=jnp.asarray(prio))
    keys = jax.random.split(jax.random.PRNGKey(4), 8)
    _, idx, w = sample_many(buf, keys, 256, 0.4)
    idx = np.asarray(idx)
    assert idx.min() >= 0 and idx.max() < n
    assert np.all(np.asarray(w) > 0) and np.all(np.asarray(w) <= 1.0)


# --------------------------------------------------------------------------- weights


def test_importance_weights_hand_computed():
    # p = [1, 2, 3, 4], N = 4: P = p / 10, N P = [0.4, 0.8, 1.2, 1.6].
    buf = buffer_with(np.array([1.0, 2.0, 3.0, 4.0], np.float32), capacity=6)
    # B = 10 segments of width 1 on the cumsum [1, 3, 6, 10]: the indices are fixed.
    batch, idx, w = sample(buf, jax.random.PRNGKey(0), 10, 0.5)
    np.testing.assert_array_equal(np.asarray(idx), [0, 1, 1, 2, 2, 2, 3, 3, 3, 3])
    np.testing.assert_array_equal(np.asarray(batch.action), np.asarray(idx))
    # w = (N P)^-0.5 / max = (N P / 0.4)^-0.5 = [1, 1/sqrt 2, 1/sqrt 3, 1/2].
    by_slot = np.array([1.0, 1 / np.sqrt(2), 1 / np.sqrt(3), 0.5])
    np.testing.assert_allclose(np.asarray(w), by_slot[np.asarray(idx)], rtol=1e-6)

    # A batch without slot 0 normalises by its own max: B = 2 draws from [0, 5) and [5, 10),
    # slots {0, 1, 2} then {2, 3}; raw weights [1.5811, 1.1180, 0.9129, 0.7906].
    raw = np.array([0.4, 0.8, 1.2, 1.6]) ** -0.5
    for seed in range(6):
        _, idx, w = sample(buf, jax.random.PRNGKey(seed), 2, 0.5)
        idx = np.asarray(idx)
        assert idx[0] in (0, 1, 2) and idx[1] in (2, 3)
        np.testing.assert_allclose(np.asarray(w), raw[idx] / raw[idx].max(), rtol=1e-6)


def test_importance_weights_beta_one_and_zero():
    buf = buffer_with(np.array([1.0, 2.0, 3.0, 4.0], np.float32), capacity=4)
    _, idx, w1 = sample(buf, jax.random.PRNGKey(0), 10, 1.0)
    np.testing.assert_allclose(np.asarray(w1), 1.0 / (np.asarray(idx) + 1.0), rtol=1e-6)
    _, _, w0 = sample(buf, jax.random.PRNGKey(0), 10, 0.0)
    np.testing.assert_allclose(np.asarray(w0), np.ones(10), rtol=1e-6)


def test_empty_buffer_sample_is_finite():
    buf = per.init_prioritized(example(), 5)
    _, idx, w = sample(buf, jax.random.PRNGKey(0), 4, 0.4)
    np.testing.assert_array_equal(np.asarray(idx), np.zeros(4))
    np.testing.assert_array_equal(np.asarray(w), np.ones(4))


# --------------------------------------------------------------------------- priorities


def test_update_priorities_formula_and_running_max():
    buf = buffer_with(np.ones(5, np.float32), capacity=6)
    alpha, eps = 0.6, 1e-6
    td = np.array([-2.0, 0.0, 0.5], np.float32)
    buf = update(buf, jnp.array([1, 3, 4]), jnp.asarray(td), alpha, eps)
    expected = np.array([1.0, (2.0 + eps) ** alpha, 1.0, eps ** alpha, (0.5 + eps) ** alpha, 0.0])
    np.testing.assert_allclose(np.asarray(buf.priorities), expected, rtol=1e-5)
    assert float(buf.max_priority) == pytest.approx((2.0 + eps) ** alpha, rel=1e-6)
    # Smaller errors lower the slot but not the running max.
    buf = update(buf, jnp.array([1]), jnp.array([0.1]), alpha, eps)
    assert float(buf.priorities[1]) == pytest.approx((0.1 + eps) ** alpha, rel=1e-5)
    assert float(buf.max_priority) == pytest.approx((2.0 + eps) ** alpha, rel=1e-6)
    # Larger ones raise it; the documented defaults are alpha 0.6, eps 1e-6.
    buf = update(buf, jnp.array([0]), jnp.array([9.0]))
    assert float(buf.max_priority) == pytest.approx((9.0 + 1e-6) ** 0.6, rel=1e-6)
    assert per.ALPHA == 0.6 and per.PRIORITY_EPS == 1e-6


def test_update_priorities_duplicate_index_takes_one_of_the_values():
    buf = buffer_with(np.ones(3, np.float32), capacity=3)
    buf = update(buf, jnp.array([2, 2, 0]), jnp.array([1.0, 3.0, 0.0]), 1.0, 0.0)
    assert float(buf.priorities[2]) in (pytest.approx(1.0), pytest.approx(3.0))
    assert float(buf.priorities[0]) == 0.0 and float(buf.max_priority) == 3.0


def test_new_rows_enter_with_max_priority():
    buf = per.init_prioritized(example(), 6)
    assert float(buf.max_priority) == 1.0
    np.testing.assert_array_equal(np.asarray(buf.priorities), np.zeros(6))
    buf = add(buf, rows(0, 3), jnp.ones((3,), bool))
    np.testing.assert_array_equal(np.asarray(buf.priorities), [1, 1, 1, 0, 0, 0])
    buf = update(buf, jnp.array([0, 1]), jnp.array([4.0, 0.0]), 0.5, 0.0)
    buf = add(buf, rows(3, 2), jnp.array([True, True]))
    np.testing.assert_allclose(np.asarray(buf.priorities), [2, 0, 1, 2, 2, 0])


@pytest.mark.parametrize(
    "cap, chunks",
    [
        (5, [(3, [1, 1, 1]), (4, [1, 0, 1, 1])]),            # wrap past the end
        (4, [(2, [0, 1]), (7, [1, 1, 0, 1, 1, 1, 1])]),       # more valid rows than capacity
        (6, [(4, [0, 0, 0, 0]), (3, [1, 0, 1])]),             # an all-masked chunk
        (3, [(3, [1, 1, 1]), (3, [1, 1, 1]), (2, [0, 1])]),   # exact fills
    ],
)
def test_add_semantics_match_add_masked(cap, chunks):
    buf = per.init_prioritized(example(), cap)
    ref = rb.init_buffer(example(), cap)
    start, mp = 1, 1.0  # row ids start at 1 so an empty slot (action 0) is never "new"
    for n, mask in chunks:
        batch, mask = rows(start, n), jnp.asarray(mask, bool)
        before = np.asarray(buf.priorities)
        buf = add(buf, batch, mask)
        ref = ref_add(ref, batch, mask)
        jax.tree.map(np.testing.assert_array_equal, buf.pool, ref)
        # Slots that now hold a row of this chunk carry max_priority, the others are unchanged.
        new = np.asarray(buf.pool.data.action) >= start
        np.testing.assert_array_equal(np.asarray(buf.priorities)[new], mp)
        np.testing.assert_array_equal(np.asarray(buf.priorities)[~new], before[~new])
        # Raise max_priority between chunks so the check tells old from new.
        mp *= 2.0
        buf = buf.replace(max_priority=jnp.asarray(mp, jnp.float32))
        start += n
    assert np.all((np.asarray(buf.priorities) > 0) == (np.arange(cap) < int(buf.pool.size)))


def test_write_slots_hand_computed():
    # ptr 3, capacity 5, mask [1, 0, 1, 1]: rows 0, 2, 3 -> slots 3, 4, 0; row 1 dropped (5).
    slots = per._write_slots(jnp.int32(3), jnp.array([1, 0, 1, 1], bool), 5)
    np.testing.assert_array_equal(np.asarray(slots), [3, 5, 4, 0])
    # 7 valid rows into capacity 4 from ptr 1: only the last 4 (ranks 3..6) are written.
    slots = per._write_slots(jnp.int32(1), jnp.ones((7,), bool), 4)
    np.testing.assert_array_equal(np.asarray(slots), [4, 4, 4, 0, 1, 2, 3])


# --------------------------------------------------------------------------- schedule


def test_beta_schedule():
    assert float(per.beta_schedule(0.0)) == pytest.approx(0.4)
    assert float(per.beta_schedule(1.0)) == pytest.approx(1.0)
    assert float(per.beta_schedule(0.5)) == pytest.approx(0.7)
    assert float(per.beta_schedule(-3.0)) == pytest.approx(0.4)
    assert float(per.beta_schedule(7.0)) == pytest.approx(1.0)
    assert float(per.beta_schedule(0.25, 0.0, 0.8)) == pytest.approx(0.2)
    out = jax.jit(jax.vmap(per.beta_schedule))(jnp.array([0.0, 0.5, 1.0]))
    np.testing.assert_allclose(np.asarray(out), [0.4, 0.7, 1.0], rtol=1e-6)


# --------------------------------------------------------------------------- jit + vmap


def test_jit_vmap_over_seed_axis():
    seeds, cap, n, bsz = 3, 16, 10, 8
    mask = jnp.asarray(np.arange(n) % 3 != 1)  # 7 valid rows

    def one(key, beta, data):
        k_sample, k_td = jax.random.split(key)
        buf = per.add_masked_prioritized(per.init_prioritized(example(), cap), data, mask)
        batch, idx, w = per.sample_prioritized(buf, k_sample, bsz, beta)
        buf = per.update_priorities(buf, idx, jax.random.normal(k_td, (bsz,)), per.ALPHA,
                                    per.PRIORITY_EPS)
        return buf, batch, idx, w

    keys = jax.random.split(jax.random.PRNGKey(7), seeds)
    betas = per.beta_schedule(jnp.linspace(0.0, 1.0, seeds))
    data = jax.tree.map(lambda *xs: jnp.stack(xs), *[rows(100 * s, n) for s in range(seeds)])
    buf, out, idx, w = jax.jit(jax.vmap(one))(keys, betas, data)
    assert buf.priorities.shape == (seeds, cap) and buf.priorities.dtype == jnp.float32
    assert buf.max_priority.shape == (seeds,) and idx.shape == (seeds, bsz)
    assert w.shape == (seeds, bsz) and w.dtype == jnp.float32
    assert out.obs.shape == (seeds, bsz, OBS)
    np.testing.assert_array_equal(np.asarray(buf.pool.size), 7)
    assert np.all(np.asarray(idx) < 7)
    # Each seed's slice equals the same computation run alone.
    one_jit = jax.jit(one)
    for s in range(seeds):
        b1, s1, i1, w1 = one_jit(keys[s], betas[s], jax.tree.map(lambda x, s=s: x[s], data))
        np.testing.assert_array_equal(np.asarray(idx[s]), np.asarray(i1))
        np.testing.assert_allclose(np.asarray(w[s]), np.asarray(w1), rtol=1e-6)
        np.testing.assert_allclose(np.asarray(buf.priorities[s]), np.asarray(b1.priorities),
                                   rtol=1e-6)
        np.testing.assert_array_equal(np.asarray(out.action[s]), np.asarray(s1.action))
        # Rows come from this seed's own data (ids 100 s ...).
        assert np.all(np.asarray(s1.action) // 100 == s)


def test_ddqn_weighted_loss_round_trip():
    # The pieces compose with DDQN.loss: weights in, td out, priorities back (one jitted step).
    cfg = TrainConfig(hidden=8, layers=1, batch_size=8, buffer_size=32, gamma=0.9,
                      target_period=3, eps0=0.5, eps_decay=0.9, updates_per_round=1, lr=1e-2)
    learner = make_ddqn(cfg, OBS, 4)
    params = learner.init(jax.random.PRNGKey(0)).params
    buf = per.init_prioritized(example(), cfg.dqn.buffer_size)
    data = rows(0, 20).replace(action=jnp.arange(20, dtype=jnp.int32) % 4)
    buf = add(buf, data, jnp.ones((20,), bool))

    @jax.jit
    def step(buf, key):
        batch, idx, w = per.sample_prioritized(buf, key, cfg.dqn.batch_size,
                                               per.beta_schedule(0.0))
        (loss, td) = learner.loss(params, params, batch, w)
        return update(buf, idx, td), loss, td, idx, w

    new, loss, td, idx, w = step(buf, jax.random.PRNGKey(1))
    assert np.isfinite(float(loss))
    expect = (np.abs(np.asarray(td)) + 1e-6) ** 0.6
    got = np.asarray(new.priorities)[np.asarray(idx)]
    # Duplicate indices keep one of their values; unique ones match exactly.
    uniq, first = np.unique(np.asarray(idx), return_index=True)
    counts = np.bincount(np.asarray(idx), minlength=cfg.dqn.buffer_size)[uniq]
    np.testing.assert_allclose(got[first][counts == 1], expect[first][counts == 1], rtol=1e-5)
    assert float(new.max_priority) == pytest.approx(max(1.0, expect.max()), rel=1e-6)


def test_per_learner_starts_with_an_empty_prioritized_pool():
    """``algo='per'`` builds the DDQN learner on a prioritized pool of ``buffer_size`` rows,
    each field the shape of one transition; plain DDQN gets the uniform pool."""
    cfg = TrainConfig(algo="per", hidden=8, layers=1, batch_size=8, buffer_size=24)
    state = make_ddqn(cfg, OBS, 4).init(jax.random.PRNGKey(0))
    buf = state.buffer
    assert isinstance(buf, per.PrioritizedBuffer)
    assert int(buf.pool.size) == 0 and int(buf.pool.ptr) == 0
    assert buf.priorities.shape == (24,) and float(buf.priorities.sum()) == 0.0
    assert buf.pool.data.obs.shape == buf.pool.data.next_obs.shape == (24, OBS)
    assert buf.pool.data.obs.dtype == jnp.float32
    # The update counter is an integer (the target copy and beta's schedule count it).
    assert state.updates.dtype == jnp.int32 and int(state.updates) == 0
    plain = make_ddqn(TrainConfig(algo="ddqn", hidden=8, layers=1, buffer_size=24), OBS, 4)
    assert isinstance(plain.init(jax.random.PRNGKey(0)).buffer, rb.ReplayBuffer)


def test_per_agent_trains_in_the_shared_loop():
    """``algo='per'``: the pool is prioritized, stored rows get priorities, updates rewrite them
    from |td|, and beta anneals over the run's updates."""
    from apaa_jax.env import paper_params
    from apaa_jax.training.config import TrainConfig
    from apaa_jax.training.make_train import make_train

    cfg = TrainConfig(algo="per", episodes=8, num_envs=2, buffer_size=2048, batch_size=32,
                      target_period=5)
    train = make_train(cfg, paper_params())
    assert train.agent.learner.prioritized
    assert train.agent.learner.total_updates == 4 * 2 * 3  # iterations x rounds x G
    final, _ = jax.jit(train.train)(jax.random.PRNGKey(0))
    buf = final.agent.buffer
    assert isinstance(buf, per.PrioritizedBuffer)
    size = int(buf.pool.size)
    pr = np.asarray(buf.priorities)
    assert size > 0 and np.all(pr[:size] > 0) and np.all(pr[size:] == 0)
    # Updated rows hold (|td| + eps)^alpha, which differ from the entry priority max_priority.
    assert len(np.unique(np.round(pr[:size], 6))) > 10
    assert int(final.agent.updates) == 24


# ------------------------------------------------------- the PER learner's own update

PER_CFG = TrainConfig(algo="per", hidden=8, layers=1, batch_size=6, buffer_size=16, gamma=0.9,
                      target_period=100, eps0=0.5, eps_decay=0.8, updates_per_round=3, lr=1e-2,
                      per_alpha=0.7, per_eps=0.05, per_beta0=0.3, per_beta1=0.9)


@pytest.fixture(scope="module")
def per_learner_state():
    """The PER learner on a pool of 12 stored rows of priorities 1..12, 5 updates into a
    20-update anneal, with a target network apart from the online one."""
    learner = dataclasses.replace(make_ddqn(PER_CFG, OBS, 4), total_updates=20)
    state = learner.init(jax.random.PRNGKey(0))
    data = rows(0, 12).replace(action=jnp.arange(12, dtype=jnp.int32) % 4)
    state = learner.store(state, data, jnp.ones((12,), bool))
    other = learner.network.init(jax.random.PRNGKey(9), jnp.zeros((OBS,)))
    # Unequal priorities, so the importance weights depend on beta (equal ones give 1s).
    pr = state.buffer.priorities.at[:12].set(jnp.arange(1.0, 13.0))
    return learner, state.replace(updates=jnp.asarray(5, jnp.int32), target_params=other,
                                  buffer=state.buffer.replace(priorities=pr))


def _hand_update(learner, state, key, progress=5 / 20):
    """One PER update from its pieces: beta at 5/20 of the anneal, a prioritized batch with
    its importance weights, the weighted double-Q gradient, the new priorities."""
    beta = per.beta_schedule(progress, PER_CFG.per.beta0, PER_CFG.per.beta1)
    batch, idx, w = per.sample_prioritized(state.buffer, key, PER_CFG.dqn.batch_size, beta)
    grads, td = jax.grad(learner.loss, has_aux=True)(state.params, state.target_params, batch, w)
    pool = per.update_priorities(state.buffer, idx, td, PER_CFG.per.alpha, PER_CFG.per.eps)
    return learner.apply_gradients(state.replace(buffer=pool), grads), idx, td


def test_per_update_is_its_pieces_composed(per_learner_state):
    learner, state = per_learner_state
    key = jax.random.PRNGKey(4)
    got = jax.jit(learner.update)(state, key)
    want, idx, td = jax.jit(lambda s, k: _hand_update(learner, s, k))(state, key)
    # Two programs (the learner's update and its pieces jitted apart), each fused on its own:
    # floats within the cross-program tolerance, the update count and the pool's rows exact.
    assert_trees_close(got, want)
    # The sampled rows now hold (|td| + eps)^alpha with this config's alpha and eps.
    idx, td = np.asarray(idx), np.asarray(td)
    uniq, first = np.unique(idx, return_index=True)
    once = np.bincount(idx, minlength=16)[uniq] == 1
    np.testing.assert_allclose(np.asarray(got.buffer.priorities)[uniq[once]],
                               (np.abs(td[first[once]]) + 0.05) ** 0.7, rtol=1e-5)
    assert int(got.updates) == 6
    # beta is read at 5/20 of the anneal: at its end (beta1) the weighted gradient, kept in
    # Adam's first moment, differs (Adam's first step itself is lr * sign(g) either way).
    late = jax.jit(lambda s, k: _hand_update(learner, s, k, progress=1.0))(state, key)[0]
    assert not trees_close(late.opt_state, got.opt_state)  # outside the tolerance above
    # The online network moved; the target network did not (its period is 100).
    assert not np.allclose(np.asarray(jax.tree.leaves(got.params)[0]),
                           np.asarray(jax.tree.leaves(state.params)[0]))
    assert_trees_equal(got.target_params, state.target_params)  # untouched: no arithmetic


def test_per_round_is_g_updates_on_the_split_keys_then_the_decay(per_learner_state):
    learner, state = per_learner_state
    key = jax.random.PRNGKey(5)

    def by_hand(s, k):
        for kk in jax.random.split(k, 3):  # G = 3 updates_per_round
            s = learner.update(s, kk)
        return s.replace(epsilon=jnp.maximum(s.epsilon * 0.8, learner.eps_min))

    got, want = jax.jit(learner.train_round)(state, key), jax.jit(by_hand)(state, key)
    # A scan and the unrolled loop may round the Adam step differently in the last bit.
    for x, y in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-6, atol=1e-8)
    assert_trees_equal(got.buffer.pool, want.buffer.pool)  # stored rows, copied: exact
    assert int(got.updates) == 8
