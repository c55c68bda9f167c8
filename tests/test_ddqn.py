"""The DDQN learner's pieces on tiny arrays (docs/training.md), rlax-style.

Expected values are worked out by hand in the test or recomputed independently in numpy from
the network's own outputs; nothing is read back from the function under test.
"""

from __future__ import annotations

import dataclasses
import re

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from apaa_jax.env import EnvParams, make_scenario
from apaa_jax.learners import replay_buffer as rb
from apaa_jax.learners.ddqn import make_ddqn, make_optimizer
from apaa_jax.learners.losses import batched_double_q_td_error, double_q_td_error
from apaa_jax.learners.networks import MLP
from apaa_jax.training.config import TrainConfig
from apaa_jax.training.make_train import make_train

OBS, ACT = 4, 3
TINY = TrainConfig(hidden=8, layers=1, batch_size=8, buffer_size=64, gamma=0.9, target_period=3,
                   eps0=0.5, eps_decay=0.9, updates_per_round=2, lr=1e-2)


def tr(obs, action, reward, next_obs, discount):
    return rb.Transition(obs=jnp.asarray(obs, jnp.float32), action=jnp.asarray(action, jnp.int32),
                         reward=jnp.asarray(reward, jnp.float32),
                         next_obs=jnp.asarray(next_obs, jnp.float32),
                         discount=jnp.asarray(discount, jnp.float32))


def random_batch(seed: int, n: int) -> rb.Transition:
    rng = np.random.default_rng(seed)
    return tr(rng.normal(size=(n, OBS)), rng.integers(0, ACT, n), rng.normal(size=n),
              rng.normal(size=(n, OBS)), np.where(rng.random(n) < 0.3, 0.0, 0.9))


def filled_state(learner, seed=0):
    """A fresh learner state whose buffer holds 40 random transitions."""

    @jax.jit
    def make(key, batch):
        state = learner.init(key)
        return state.replace(buffer=rb.add_masked(state.buffer, batch, jnp.ones(40, bool)))

    return make(jax.random.PRNGKey(seed), random_batch(seed + 1, 40))


def leaves_equal(a, b) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


# ---------------------------------------------------------------- double-Q TD error (Eq. 13)

Q_TM1 = jnp.array([1.0, 2.0, 3.0])
Q_T_VALUE = jnp.array([4.0, 5.0, 6.0])
Q_T_SELECTOR = jnp.array([3.0, 1.0, 0.0])  # online net picks action 0 (target net would pick 2)


def test_double_q_td_error_non_terminal():
    td = double_q_td_error(Q_TM1, 1, 0.5, 0.9, Q_T_VALUE, Q_T_SELECTOR)
    # selector argmax = 0 -> target = 0.5 + 0.9 * q_t_value[0] = 0.5 + 3.6 = 4.1; q_tm1[1] = 2
    np.testing.assert_allclose(td, 4.1 - 2.0, rtol=1e-6)


def test_double_q_td_error_terminal_ignores_next_state():
    td = double_q_td_error(Q_TM1, 1, 0.5, 0.0, Q_T_VALUE, Q_T_SELECTOR)
    np.testing.assert_allclose(td, 0.5 - 2.0, rtol=1e-6)


def test_double_q_td_error_other_action_and_selector():
    # a = 2, selector argmax = 1 -> target = -1 + 0.5 * 5 = 1.5; q_tm1[2] = 3 -> td = -1.5
    td = double_q_td_error(Q_TM1, 2, -1.0, 0.5, Q_T_VALUE, jnp.array([0.0, 7.0, 2.0]))
    np.testing.assert_allclose(td, -1.5, rtol=1e-6)


def test_batched_td_error_matches_rows():
    q_tm1 = jnp.stack([Q_TM1, Q_TM1])
    td = batched_double_q_td_error(q_tm1, jnp.array([1, 1]), jnp.array([0.5, 0.5]),
                                   jnp.array([0.9, 0.0]), jnp.stack([Q_T_VALUE, Q_T_VALUE]),
                                   jnp.stack([Q_T_SELECTOR, Q_T_SELECTOR]))
    np.testing.assert_allclose(td, [2.1, -1.5], rtol=1e-6)


def test_no_gradient_through_the_target():
    def f(q_tm1, r, q_value, q_selector):
        return double_q_td_error(q_tm1, 1, r, 0.9, q_value, q_selector)

    g_tm1, g_r, g_value, g_sel = jax.grad(f, argnums=(0, 1, 2, 3))(Q_TM1, 0.5, Q_T_VALUE, Q_T_SELECTOR)
    np.testing.assert_array_equal(g_tm1, [0.0, -1.0, 0.0])
    assert float(g_r) == 0.0
    np.testing.assert_array_equal(g_value, np.zeros(3))
    np.testing.assert_array_equal(g_sel, np.zeros(3))


# ------------------------------------------------------------------------- DDQN loss


@pytest.fixture(scope="module")
def learner():
    return make_ddqn(TINY, OBS, ACT)


def test_loss_is_mean_half_squared_double_q_error(learner):
    init = jax.jit(lambda k: learner.network.init(k, jnp.zeros((OBS,))))
    params = init(jax.random.PRNGKey(0))
    target = init(jax.random.PRNGKey(1))  # a different target network
    batch = random_batch(7, 6)
    loss_fn = jax.jit(learner.loss)
    loss, td = loss_fn(params, target, batch)

    q_tm1 = np.asarray(learner.q_values(params, batch.obs), np.float64)
    q_next_online = np.asarray(learner.q_values(params, batch.next_obs), np.float64)
    q_next_target = np.asarray(learner.q_values(target, batch.next_obs), np.float64)
    rows = np.arange(6)
    a = np.asarray(batch.action)
    best = np.argmax(q_next_online, axis=1)
    y = np.asarray(batch.reward) + np.asarray(batch.discount) * q_next_target[rows, best]
    td_np = y - q_tm1[rows, a]
    np.testing.assert_allclose(td, td_np, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(loss, np.mean(0.5 * td_np**2), rtol=1e-5)
    # The targets really differ from a single-network (vanilla DQN) target here.
    vanilla = np.asarray(batch.reward) + np.asarray(batch.discount) * q_next_target.max(axis=1)
    assert not np.allclose(y, vanilla)

    w = jnp.linspace(0.5, 2.0, 6)
    loss_w, _ = loss_fn(params, target, batch, weights=w)
    np.testing.assert_allclose(loss_w, np.mean(np.asarray(w) * 0.5 * td_np**2), rtol=1e-5)


def test_target_network_follows_only_at_its_period(learner):
    state = filled_state(learner)
    initial = state.params
    update = jax.jit(learner.update)
    keys = jax.random.split(jax.random.PRNGKey(3), 6)
    history = []
    for k in keys:
        prev = state.params
        state = update(state, k)
        assert not leaves_equal(state.params, prev), "an update must move the online network"
        history.append(state)
    s1, s2, s3, s4, s5, s6 = history
    assert [int(s.updates) for s in history] == [1, 2, 3, 4, 5, 6]
    assert leaves_equal(s1.target_params, initial)
    assert leaves_equal(s2.target_params, initial)
    assert leaves_equal(s3.target_params, s3.params)
    assert not leaves_equal(s3.target_params, initial)
    assert leaves_equal(s4.target_params, s3.params)
    assert leaves_equal(s5.target_params, s3.params)
    assert leaves_equal(s6.target_params, s6.params)


def test_epsilon_decays_once_per_round(learner):
    state = filled_state(learner)
    train_round = jax.jit(learner.train_round)
    assert float(state.epsilon) == pytest.approx(0.5)
    for n in range(1, 5):
        state = train_round(state, jax.random.PRNGKey(n))
        np.testing.assert_allclose(state.epsilon, 0.5 * 0.9**n, rtol=1e-6)
        assert int(state.updates) == 2 * n  # G = 2 updates per round


def test_epsilon_greedy_extremes(learner):
    pref = jnp.array([[0.0, 3.0, 1.0], [5.0, 0.0, 1.0], [0.0, 1.0, 2.0]])
    act = jax.jit(learner.epsilon_greedy)
    greedy = act(jax.random.PRNGKey(0), pref, 0.0)
    np.testing.assert_array_equal(greedy, [1, 0, 2])
    # eps = 1: uniform actions, whatever the preference (all 3 show up, not just the argmax).
    explore = np.concatenate([np.asarray(act(jax.random.PRNGKey(k), pref, 1.0))
                              for k in range(1, 40)])
    assert set(explore.tolist()) == {0, 1, 2}
    assert np.mean(explore == np.tile([1, 0, 2], 39)) < 0.6


# ---------------------------------------------------------------------------- replay buffer


def row_batch(values):
    """Rows whose every field encodes ``values`` (so a slot shows which row it holds)."""
    v = np.asarray(values, np.float32)
    return tr(np.stack([v] * OBS, 1), v.astype(np.int32), v, np.stack([-v] * OBS, 1), v / 10)


def empty(capacity):
    return rb.init_buffer(tr(np.zeros(OBS), 0, 0.0, np.zeros(OBS), 0.0), capacity)


def test_add_masked_writes_masked_rows_in_order():
    buf = rb.add_masked(empty(5), row_batch([1, 2, 3, 4]), jnp.array([True, False, True, True]))
    assert int(buf.ptr) == 3 and int(buf.size) == 3
    np.testing.assert_array_equal(buf.data.action, [1, 3, 4, 0, 0])
    np.testing.assert_array_equal(buf.data.obs[:, 0], [1, 3, 4, 0, 0])
    np.testing.assert_array_equal(buf.data.next_obs[:, 2], [-1, -3, -4, 0, 0])
    np.testing.assert_allclose(buf.data.discount, [0.1, 0.3, 0.4, 0, 0], rtol=1e-6)


def test_add_masked_wraps_around():
    buf = rb.add_masked(empty(5), row_batch([1, 2, 3]), jnp.ones(3, bool))
    buf = rb.add_masked(buf, row_batch([4, 5, 6, 7]), jnp.array([True, True, True, False]))
    # 4 -> slot 3, 5 -> slot 4, 6 wraps to slot 0; 7 is masked out.
    np.testing.assert_array_equal(buf.data.action, [6, 2, 3, 4, 5])
    assert int(buf.ptr) == 1 and int(buf.size) == 5
    buf = rb.add_masked(buf, row_batch([8]), jnp.ones(1, bool))
    np.testing.assert_array_equal(buf.data.action, [6, 8, 3, 4, 5])
    assert int(buf.ptr) == 2 and int(buf.size) == 5


def test_add_masked_more_rows_than_capacity_keeps_the_last():
    buf = rb.add_masked(empty(3), row_batch([9]), jnp.ones(1, bool))  # ptr = 1
    mask = jnp.array([True, True, False, True, True, True, False, True, True])
    buf = rb.add_masked(buf, row_batch([1, 2, 3, 4, 5, 6, 7, 8, 10]), mask)
    # Valid rows in order: 1 2 4 5 6 8 10 (7 of them); the last 3 are 6, 8, 10 with ranks
    # 4, 5, 6 -> slots (1 + 4) % 3 = 2, (1 + 5) % 3 = 0, (1 + 6) % 3 = 1.
    np.testing.assert_array_equal(buf.data.action, [8, 10, 6])
    np.testing.assert_array_equal(buf.data.reward, [8, 10, 6])
    assert int(buf.ptr) == (1 + 7) % 3 and int(buf.size) == 3


def test_add_masked_nothing_valid_changes_nothing():
    buf = rb.add_masked(empty(4), row_batch([1, 2]), jnp.ones(2, bool))
    after = rb.add_masked(buf, row_batch([5, 6, 7]), jnp.zeros(3, bool))
    np.testing.assert_array_equal(after.data.action, [1, 2, 0, 0])
    assert int(after.ptr) == 2 and int(after.size) == 2


def test_sample_uniform_only_returns_filled_slots():
    buf = rb.add_masked(empty(10), row_batch([1, 2, 3]), jnp.ones(3, bool))
    batch = rb.sample_uniform(buf, jax.random.PRNGKey(0), 600)
    got = np.asarray(batch.action)
    assert set(got.tolist()) == {1, 2, 3}
    counts = np.bincount(got, minlength=4)[1:]
    assert counts.min() > 150  # roughly uniform: 200 expected each
    np.testing.assert_array_equal(np.asarray(batch.obs)[:, 0], got)  # rows stay whole

    # One filled slot: every draw is that slot (the range is the size, at least 1, never 2).
    one = rb.add_masked(empty(10), row_batch([7]), jnp.ones(1, bool))
    np.testing.assert_array_equal(rb.sample_indices(one, jax.random.PRNGKey(1), 64), 0)
    np.testing.assert_array_equal(rb.sample_uniform(one, jax.random.PRNGKey(2), 64).action, 7)


# ------------------------------------------------------- the pool after one iteration's episodes


def far_away_scenario():
    """Two slow AUVs that never reach the one target: the episode ends only by dissolution or
    by the step limit."""
    return make_scenario(auv_pos=[[0, 0], [0, 1]], auv_speed=[0.1, 0.1], auv_power=[5, 5],
                         auv_energy=[600, 600], target_pos=[[10, 10]], target_weight=[2.0],
                         target_emergency=[8.0], eddy_center=np.zeros((0, 2)),
                         eddy_strength=np.zeros((0,)))


@pytest.fixture(scope="module")
def collected():
    """Collect E = 3 episodes and store them, for two decay rates in one compiled program.

    ``max_steps = 6``; weight 2 with ``decay`` 0.25 loses 0.5 a step: 1.5, 1.0, 0.5, 0 ->
    dissolved at step 4 -> terminated. With ``decay`` 0.1 it would last 10 steps, so the
    episode is truncated at step 6.
    """
    config = dataclasses.replace(TINY, num_envs=3)
    base = EnvParams(scenario=far_away_scenario(), max_steps=6)

    def run(params, key):
        train = make_train(config, params)
        agent_state = train.agent.init(jax.random.PRNGKey(0))
        batch = train.collect(agent_state, key, 0)
        return batch, train.agent.store(agent_state, batch)

    fn = jax.jit(run)
    out = {}
    for name, decay in (("terminated", 0.25), ("truncated", 0.1)):
        params = dataclasses.replace(base, decay=decay)
        out[name] = jax.tree.map(np.asarray, fn(params, jax.random.PRNGKey(5)))
    return out


@pytest.mark.parametrize("case,steps", [("terminated", 4), ("truncated", 6)])
def test_pool_holds_exactly_the_valid_steps(collected, case, steps):
    batch, state = collected[case]
    n_u, n_env = 2, 3
    expected_valid = np.zeros((n_env, 6), bool)
    expected_valid[:, :steps] = True
    np.testing.assert_array_equal(batch.valid, expected_valid)
    buf = state.buffer
    n = n_env * steps * n_u
    assert int(buf.size) == n and int(buf.ptr) == n
    # Rows in env, time, AUV order; beyond them the pool is untouched (zeros).
    want = jax.tree.map(lambda x: x[:, :steps].reshape((n, *x.shape[3:])), batch.transitions)
    for name in ("obs", "action", "reward", "next_obs", "discount"):
        np.testing.assert_array_equal(getattr(buf.data, name)[:n], getattr(want, name), err_msg=name)
        assert not np.any(getattr(buf.data, name)[n:]), name
    # Within an episode the next observation is the following step's observation.
    obs = buf.data.obs[:n].reshape(n_env, steps, n_u, -1)
    nxt = buf.data.next_obs[:n].reshape(n_env, steps, n_u, -1)
    np.testing.assert_array_equal(nxt[:, :-1], obs[:, 1:])
    # All AUVs act every step with epsilon-greedy: the actions are not all equal.
    assert len(np.unique(buf.data.action[:n])) > 1


def test_discount_is_zero_only_on_the_terminal_step(collected):
    _, state = collected["terminated"]
    disc = state.buffer.data.discount[: 3 * 4 * 2].reshape(3, 4, 2)
    np.testing.assert_allclose(disc[:, :3], 0.9, rtol=1e-7)
    np.testing.assert_array_equal(disc[:, 3], 0.0)


def test_truncation_keeps_gamma(collected):
    _, state = collected["truncated"]
    disc = state.buffer.data.discount[: 3 * 6 * 2]
    np.testing.assert_allclose(disc, 0.9, rtol=1e-7)


# --------------------------------------------------------------------------- Adam + L2


def mlp_params():
    params = MLP(outputs=2, hidden=3, layers=1).init(jax.random.PRNGKey(0), jnp.zeros((2,)))
    rng = np.random.default_rng(0)
    return jax.tree.map(lambda x: jnp.asarray(rng.normal(size=x.shape) + 1.0, jnp.float32), params)


def one_step(opt, params, grads):
    @jax.jit
    def run(params, grads):
        upd, _ = opt.update(grads, opt.init(params), params)
        return optax.apply_updates(params, upd)

    return run(params, grads)


def test_l2_moves_kernels_but_not_biases_on_zero_gradient():
    params = mlp_params()
    zero = jax.tree.map(jnp.zeros_like, params)
    plain = one_step(make_optimizer(0.1, 0.0), params, zero)
    assert leaves_equal(plain, params)  # Adam on a zero gradient does not move
    moved = one_step(make_optimizer(0.1, 0.5), params, zero)
    for name in ("Dense_0", "Dense_1"):
        w = np.asarray(params["params"][name]["kernel"], np.float64)
        # First Adam step on g = 0.5 w: m_hat = g, v_hat = g^2 -> step -lr g / (|g| + 1e-8).
        g = 0.5 * w
        np.testing.assert_allclose(moved["params"][name]["kernel"], w - 0.1 * g / (np.abs(g) + 1e-8),
                                   rtol=1e-5)
        np.testing.assert_array_equal(moved["params"][name]["bias"], params["params"][name]["bias"])


def test_l2_is_added_to_the_kernel_gradient_before_adam():
    params = mlp_params()
    rng = np.random.default_rng(1)
    grads = jax.tree.map(lambda x: jnp.asarray(rng.normal(size=x.shape), jnp.float32), params)
    got = one_step(make_optimizer(1e-2, 0.3), params, grads)
    # Independent: plain optax Adam on g + 0.3 w for kernels, g for biases.
    shifted = {"params": {
        name: {"kernel": grads["params"][name]["kernel"] + 0.3 * params["params"][name]["kernel"],
               "bias": grads["params"][name]["bias"]}
        for name in params["params"]}}
    want = one_step(optax.adam(1e-2), params, shifted)
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want)):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)


def test_make_ddqn_passes_every_field_through():
    """Each learner field comes from its own config field (all set away from the defaults);
    PER anneals beta over ceil(30 / 4) = 8 iterations x 4 / 2 = 2 rounds x G = 3 updates."""
    cfg = TrainConfig(algo="per", hidden=12, layers=3, batch_size=7, gamma=0.77, buffer_size=99,
                      target_period=13, eps0=0.66, eps_decay=0.91, eps_min=0.03,
                      updates_per_round=3, per_alpha=0.55, per_beta0=0.2, per_beta1=0.8,
                      per_eps=0.02, episodes=1000, per_beta_episodes=30, num_envs=4,
                      train_every=2)
    ln = make_ddqn(cfg, OBS, ACT)
    got = {f: getattr(ln, f) for f in ("obs_dim", "num_actions", "batch_size", "gamma",
                                       "buffer_size", "target_period", "eps0", "eps_decay",
                                       "eps_min", "updates_per_round", "prioritized", "per_alpha",
                                       "per_beta0", "per_beta1", "per_eps", "total_updates")}
    assert got == {"obs_dim": OBS, "num_actions": ACT, "batch_size": 7, "gamma": 0.77,
                   "buffer_size": 99, "target_period": 13, "eps0": 0.66, "eps_decay": 0.91,
                   "eps_min": 0.03, "updates_per_round": 3, "prioritized": True,
                   "per_alpha": 0.55, "per_beta0": 0.2, "per_beta1": 0.8, "per_eps": 0.02,
                   "total_updates": 8 * 2 * 3}
    assert (ln.network.outputs, ln.network.hidden, ln.network.layers) == (ACT, 12, 3)
    assert not make_ddqn(TrainConfig(algo="ddqn"), OBS, ACT).prioritized
    # One update per run: beta's anneal is that one update long.
    one = TrainConfig(algo="per", episodes=1, num_envs=1, updates_per_round=1)
    assert make_ddqn(one, OBS, ACT).total_updates == 1
    # lr and l2 reach the optimizer: on a zero gradient only the decay moves a kernel, by
    # Adam's first step, lr in size.
    params = mlp_params()
    zero = jax.tree.map(jnp.zeros_like, params)
    moved = one_step(make_ddqn(dataclasses.replace(cfg, lr=0.1, l2=0.5), OBS, ACT).optimizer,
                     params, zero)
    w = np.asarray(params["params"]["Dense_0"]["kernel"], np.float64)
    np.testing.assert_allclose(moved["params"]["Dense_0"]["kernel"], w - 0.1 * np.sign(w),
                               rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize(("algo", "phases"), [
    ("ddqn", {"sample", "gradient", "optimizer", "target_copy"}),
    ("per", {"sample", "gradient", "optimizer", "target_copy", "priorities"}),
])
def test_a_round_is_attributed_to_the_profilers_phases(algo, phases):
    """``benchmarks/profile_train.py`` splits a round's time by these named scopes; every
    one the learner opens must reach the compiled program under its phase's name."""
    from benchmarks.profile_train import thunk_scopes

    ln = make_ddqn(TrainConfig(algo=algo, hidden=8, layers=1, batch_size=4, buffer_size=16),
                   OBS, ACT)
    state = ln.init(jax.random.PRNGKey(0))
    text = jax.jit(ln.train_round).lower(state, jax.random.PRNGKey(1)).compile().as_text()
    assert set(thunk_scopes(text).values()) - {None, "other"} == phases
    # "sample" is opened in two places for the uniform pool, each must keep its name: the
    # round's index draw before its scan, and each update's gather inside it.
    names = re.findall(r'op_name="([^"]*)"', text)
    in_scan = [n.split("/while/body/", 1)[1] for n in names if "/while/body/" in n]
    assert any(n.split("/")[-2:-1] == ["sample"] for n in in_scan)
    assert (algo == "per") or any(n.startswith("jit(train_round)/sample/") for n in names)
