"""Batch equivalence and property tests of the environment over random scenarios.

(a) ``jax.vmap`` of ``step`` over 1024 random scenarios equals stepping them one at a time.
(b) Hypothesis draws a random scenario (docs/model.md) and a random action sequence; the
    whole episode is one jitted ``lax.scan``, and every step is checked against the rules of
    docs/model.md, re-derived here in NumPy (float64) from the stacked states.
"""

from __future__ import annotations

import functools

import jax
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from apaa_jax.amendment.sequences import init_sequences, record_step
from apaa_jax.env import NUM_ACTIONS, random_params, reset, step

KEY = jax.random.PRNGKey(0)
N_U, N_M = 3, 5  # RandomScenarioConfig defaults
T = 30  # steps per hypothesis episode
MAX_STEPS = 25  # < T, so truncation happens inside the scan for slow-decaying episodes
K_DRAG = 3.425


@jax.jit
def _final_sequences(salvagers, rew, valid):
    """The amendment's task sequences at the end, folded over the steps' reports."""
    n_u, n_m = salvagers.shape[1:]
    body = lambda s, x: (record_step(s, *x), None)  # noqa: E731
    return jax.lax.scan(body, init_sequences(n_u, n_m), (salvagers, rew, valid))[0]


# --------------------------------------------------------------------------- (a) vmap == loop


def _as_np(tree):
    return jax.tree.map(np.asarray, tree)


def _index(tree, i):
    return jax.tree.map(lambda x: x[i], tree)


def _assert_trees_close(a, b, what):
    la, ta = jax.tree.flatten(a)
    lb, tb = jax.tree.flatten(b)
    assert ta == tb, what
    for x, y in zip(la, lb, strict=True):
        x, y = np.asarray(x), np.asarray(y)
        assert x.shape == y.shape and x.dtype == y.dtype, what
        if np.issubdtype(x.dtype, np.floating):
            np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-5, err_msg=what)
        else:
            np.testing.assert_array_equal(x, y, err_msg=what)


B = 1024


@functools.cache
def _random_batch():
    """``B`` random scenarios (docs/model.md), one ``random_params`` draw per key."""
    return jax.jit(jax.vmap(lambda k: random_params(k)))(jax.random.split(KEY, B))


@functools.cache
def _random_batch_np():
    return _as_np(_random_batch())


def test_vmap_step_equals_loop_over_1024_random_envs():
    b = B
    params = _random_batch()
    actions = np.asarray(jax.random.randint(jax.random.PRNGKey(1), (b, 2, N_U), 0, NUM_ACTIONS))
    # Batched: vmap of reset and of step over states and params (the key is shared).
    v_reset = jax.jit(jax.vmap(reset, in_axes=(None, 0)))
    v_step = jax.jit(jax.vmap(step, in_axes=(None, 0, 0, 0)))
    obs_v, state_v = v_reset(KEY, params)
    out1_v = v_step(KEY, state_v, actions[:, 0], params)
    out2_v = v_step(KEY, out1_v[1], actions[:, 1], params)
    batched = _as_np(((obs_v, state_v), out1_v, out2_v))
    # One by one: the unbatched programs (each compiled once) in a Python loop.
    one_reset, one_step = jax.jit(reset), jax.jit(step)
    params_np = _random_batch_np()
    loop = []
    for i in range(b):
        p = _index(params_np, i)
        r = one_reset(KEY, p)
        out1 = one_step(KEY, r[1], actions[i, 0], p)
        out2 = one_step(KEY, out1[1], actions[i, 1], p)
        loop.append((r, out1, out2))
    stacked = jax.tree.map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *loop)
    # Two programs (vmapped and single): floats within rounding, integer and boolean leaves
    # (salvages, counts, done flags) exactly. These hang on float thresholds (R_c, tau, the
    # dissolve threshold), so an ulp on a threshold could in principle flip one; two steps of
    # 1024 envs have not.
    for k, what in enumerate(("reset", "step 1", "step 2")):
        _assert_trees_close(stacked[k], batched[k], what)
    # The batch is not degenerate: the envs differ and something happened in them.
    assert np.unique(batched[2][1].auv_pos[:, 0, 0]).size > b // 2
    assert np.any(batched[2][2] != batched[2][2][:1])


# --------------------------------------------------------------------------- (b) properties


def _rollout(params, actions):
    obs0, s0 = reset(KEY, params)

    def body(s, a):
        obs, s1, r, d, info = step(KEY, s, a, params)
        return s1, (s1, obs, r, d, info)

    _, (states, obs, rew, done, info) = jax.lax.scan(body, s0, actions)
    return s0, obs0, states, obs, rew, done, info


ROLLOUT = jax.jit(_rollout)


def _draw_params(index, decay, radius, model):
    """Random scenario ``index`` of the shared batch (one ``random_params`` draw each)."""
    p = _index(_random_batch_np(), index)
    p = p.replace(
        decay=np.float32(decay), salvage_radius=np.float32(radius), current_model=model,
        max_steps=MAX_STEPS,
    )
    # Same leaf types on every call, so the rollout compiles once per current model.
    return jax.tree.map(lambda x: np.asarray(x, np.float32), p)


def _vortex_np(pts, centres, strength, delta):
    d = pts[:, None, :] - centres[None, :, :]
    r2 = np.sum(d * d, axis=-1)
    pos = r2 > 0
    safe = np.where(pos, r2, 1.0)
    s = np.where(pos, strength * (1.0 - np.exp(-safe / delta**2)) / safe, 0.0)
    return np.stack([np.sum(s * d[..., 1], 1), np.sum(-s * d[..., 0], 1)], -1)


def _paper_np(pts, centres, coef, delta):
    d = pts[:, None, :] - centres[None, :, :]
    f = np.maximum(np.sum(d * d, axis=-1), delta**2)
    ax, ay = np.abs(coef[:, 0]), coef[:, 1]
    cx = (-ax * d[..., 0] - np.abs(ay) * d[..., 1]) / f
    cy = (-np.sign(ay) * ax * d[..., 0] - np.abs(ay) * d[..., 1]) / f
    return np.stack([cx.sum(1), cy.sum(1)], -1)


def _dist(a, b):
    return np.sqrt(np.sum((a[:, None, :] - b[None, :, :]) ** 2, axis=-1))


def _check_episode(params, s0, obs0, states, obs, rew, done, info):
    f64 = lambda x: np.asarray(x, np.float64)  # noqa: E731
    sc = jax.tree.map(f64, params.scenario)
    L, dt = float(params.region), float(params.dt)
    alpha, r_c_radius = float(params.decay), float(params.salvage_radius)
    delta = float(params.core_radius)
    sum_e0 = float(np.sum(sc.target_emergency))
    # Stack the initial state in front: S.x[t] is the state after t steps.
    S = jax.tree.map(lambda a, b: np.concatenate([np.asarray(a)[None], np.asarray(b)]), s0, states)
    rew, done = np.asarray(rew), np.asarray(done)
    info = jax.tree.map(np.asarray, info)

    # No NaN / inf anywhere.
    for leaf in jax.tree.leaves((S, obs0, obs, rew, info)):
        leaf = np.asarray(leaf)
        if np.issubdtype(leaf.dtype, np.floating):
            assert np.all(np.isfinite(leaf))
    assert obs.shape == (T, N_U, 6 + 4 * (N_U - 1) + 5 * N_M + 2)

    # Energy never increases and never goes negative; weights likewise, and never exceed w0.
    assert np.all(np.diff(S.auv_energy, axis=0) <= 0) and np.all(S.auv_energy >= 0)
    assert np.all(np.diff(S.target_weight, axis=0) <= 0) and np.all(S.target_weight >= 0)
    assert np.all(S.target_weight <= np.asarray(params.scenario.target_weight))
    # Positions stay in [0, L].
    for pos in (S.auv_pos, S.target_pos):
        assert np.all(pos >= 0.0) and np.all(pos <= L)
    # Completed stays completed, frozen in place and weight; dissolved stays dissolved.
    c = S.completed
    assert np.all(c[1:] >= c[:-1])
    frozen = c[:-1]
    assert np.all(np.where(frozen[..., None], S.target_pos[1:] == S.target_pos[:-1], True))
    assert np.all(np.where(frozen, S.target_weight[1:] == S.target_weight[:-1], True))
    dissolved = ~c & (S.target_weight == 0)
    assert np.all(dissolved[1:] >= dissolved[:-1])
    assert not np.any(dissolved & c)

    # Rewards: per AUV per step in [-2 - 0.5 - 2, sum(e0)]; terms take their allowed values.
    assert np.all(rew >= -4.5 - 1e-5) and np.all(rew <= sum_e0 + 1e-4)
    assert np.all((info["r_e"] >= -2.0 - 1e-5) & (info["r_e"] <= 0.0))
    assert np.all(np.isin(info["r_m"], [0.0, -0.5])) and np.all(np.isin(info["r_o"], [0.0, -2.0]))
    assert np.all((info["r_c"] >= 0.0) & (info["r_c"] <= sum_e0 + 1e-4))
    terms = info["r_e"] + info["r_m"] + info["r_o"] + info["r_c"][:, None]
    np.testing.assert_allclose(rew, terms, atol=1e-5)

    # done is monotone; a step after done changes nothing and pays nothing.
    assert np.all(done[1:] >= done[:-1])
    prev_done = S.done[:-1]
    assert np.array_equal(info["valid"], ~prev_done)
    assert np.all(rew[prev_done] == 0.0)
    for leaf in jax.tree.leaves(S):
        leaf = np.asarray(leaf)
        if leaf.ndim >= 1 and leaf.shape[0] == T + 1:
            same = leaf[1:] == leaf[:-1]
            assert np.all(same.reshape(T, -1)[prev_done])
    assert np.array_equal(S.t[1:], np.cumsum(~prev_done))
    assert np.all(info["terminated"] <= ~prev_done) and not np.any(info["terminated"] & info["truncated"])

    # Running metrics equal sums of the per-step values.
    m = S.metrics
    np.testing.assert_allclose(m.tcr[1:], np.cumsum(rew.sum(1)), atol=1e-3, rtol=1e-5)
    np.testing.assert_allclose(m.task_reward[1:], N_U * np.cumsum(info["r_c"]), atol=1e-3,
                               rtol=1e-5)
    np.testing.assert_allclose(
        m.energy_used, np.sum(S.auv_energy[0] - S.auv_energy, axis=1), atol=1e-3, rtol=1e-5
    )
    assert np.array_equal(m.collisions[1:], np.cumsum(info["collisions"]))
    assert np.array_equal(m.salvaged, c.sum(1))
    np.testing.assert_allclose(m.time, S.t * dt, rtol=1e-6)
    # The salvagers each step reports are in range and complete exactly that step's targets;
    # the amendment's task sequences kept from them hold every completed target at least
    # once, each at most once per AUV, as many as the AUV's salvage count.
    salv = info["salvagers"]
    assert np.array_equal(np.any(salv, axis=1), info["completed_now"])
    assert np.array_equal(S.salvages[1:], np.cumsum(salv.sum(-1), axis=0))
    seq = np.asarray(_final_sequences(salv, rew, info["valid"]).seq)
    for j in np.flatnonzero(c[-1]):
        assert np.any(seq == j)
    for i in range(N_U):
        row = seq[i][seq[i] >= 0]
        assert len(set(row.tolist())) == len(row) == S.salvages[-1, i]

    # Each valid step against docs/model.md, recomputed in float64.
    current = _vortex_np if params.current_model == "vortex" else _paper_np
    eddy_arg = sc.eddy_strength if params.current_model == "vortex" else sc.eddy_coef
    for t in range(T):
        if prev_done[t]:
            continue
        up, mp = f64(S.auv_pos[t]), f64(S.target_pos[t])
        up1, mp1 = f64(S.auv_pos[t + 1]), f64(S.target_pos[t + 1])
        w, w1 = f64(S.target_weight[t]), f64(S.target_weight[t + 1])
        vel = f64(S.auv_vel[t + 1])
        was_open = ~S.completed[t] & (S.target_weight[t] > 0)
        speed = np.linalg.norm(vel, axis=1)
        # 1. Energy: LE = k |v|^3 dt; |v| is 0 (stay or refused), vmax or 0.7 vmax.
        cost = f64(S.auv_energy[t]) - f64(S.auv_energy[t + 1])
        np.testing.assert_allclose(cost, K_DRAG * speed**3 * dt, atol=2e-4, rtol=1e-5)
        frac = speed / sc.auv_speed
        assert np.all(np.min(np.abs(frac[:, None] - [0.0, 0.7, 1.0]), axis=1) < 1e-5)
        np.testing.assert_allclose(info["r_e"][t], -2.0 * frac**3, atol=1e-5)
        # 2. AUVs move with v + C(up(t)), clipped.
        c_auv = current(up, sc.eddy_center, eddy_arg, delta)
        np.testing.assert_allclose(up1, np.clip(up + dt * (vel + c_auv), 0, L), atol=1e-4)
        # 3. Open targets drift and decay; closed ones stay.
        c_tgt = current(mp, sc.eddy_center, eddy_arg, delta)
        exp_mp = np.where(was_open[:, None], np.clip(mp + dt * c_tgt, 0, L), mp)
        np.testing.assert_allclose(mp1, exp_mp, atol=1e-4)
        w0 = sc.target_weight
        exp_w = np.maximum(0.0, w - alpha * w0 * dt)
        exp_w = np.where(was_open, exp_w, w)
        np.testing.assert_allclose(w1, exp_w, atol=2e-5)
        assert np.all(np.where(was_open & (exp_w < 0.5e-6 * w0), w1 == 0, True))
        # 4. Salvage: completes iff the power within R_c reaches the weight (margins for float).
        dist1 = _dist(up1, mp1)
        now = info["completed_now"][t]
        assert np.array_equal(now, S.completed[t + 1] & ~S.completed[t])
        p_strict = np.sum(np.where(dist1 < r_c_radius - 1e-4, sc.auv_power[:, None], 0), 0)
        p_loose = np.sum(np.where(dist1 < r_c_radius + 1e-4, sc.auv_power[:, None], 0), 0)
        cand = was_open & (w1 > 0)
        assert not np.any(now & ~cand)
        assert np.all(np.where(now, p_loose >= w1 - 1e-4, True))
        assert np.all(np.where(cand & ~now, p_strict < w1 + 1e-4, True))
        # 5. r_c = sum of e0 w / w0 over the targets completed now.
        np.testing.assert_allclose(
            info["r_c"][t], np.sum(np.where(now, sc.target_emergency * w1 / w0, 0)), atol=1e-4
        )
        # r_m: nearest open target (open at t), before and after.
        if np.any(was_open):
            before = _dist(up, mp)[:, was_open].min(1)
            after = dist1[:, was_open].min(1)
            assert np.all(np.where(after < before - 1e-5, info["r_m"][t] == 0.0, True))
            assert np.all(np.where(after > before + 1e-5, info["r_m"][t] == -0.5, True))
            # An AUV that did not move, among open targets that did not move, is not closer.
            still = np.all(up1 == up, 1) & np.all(mp1[was_open] == mp[was_open])
            assert np.all(np.where(still, info["r_m"][t] == -0.5, True))
        else:
            assert np.all(info["r_m"][t] == 0.0)
        # r_o and the pair count.
        dd = _dist(up1, up1) + np.diag(np.full(N_U, np.inf))
        assert np.all(np.where(dd.min(1) < 0.1 - 1e-5, info["r_o"][t] == -2.0, True))
        assert np.all(np.where(dd.min(1) > 0.1 + 1e-5, info["r_o"][t] == 0.0, True))
        iu = np.triu_indices(N_U, 1)
        pair_d = dd[iu]
        assert np.sum(pair_d < 0.1 - 1e-5) <= info["collisions"][t] <= np.sum(pair_d < 0.1 + 1e-5)
        # 6. done: terminated when nothing is open at t+1, truncated at max_steps.
        open1 = ~S.completed[t + 1] & (S.target_weight[t + 1] > 0)
        assert bool(info["terminated"][t]) == (not np.any(open1))
        assert bool(info["truncated"][t]) == (np.any(open1) and S.t[t + 1] >= MAX_STEPS)
        assert bool(done[t]) == bool(info["terminated"][t] or info["truncated"][t])


EPISODE = st.tuples(
    st.integers(0, B - 1),
    st.lists(st.integers(0, NUM_ACTIONS - 1), min_size=T * N_U, max_size=T * N_U),
    st.sampled_from([0.01, 0.05, 0.2]),
    st.floats(0.5, 3.0),
)


def _run_and_check(episode, model):
    index, acts, decay, radius = episode
    params = _draw_params(index, decay, radius, model)
    actions = np.asarray(acts, np.int32).reshape(T, N_U)
    out = ROLLOUT(params, actions)
    _check_episode(params, *out)


@settings(max_examples=25, deadline=None)
@given(EPISODE)
def test_episode_properties_vortex(episode):
    _run_and_check(episode, "vortex")


@settings(max_examples=6, deadline=None)
@given(EPISODE)
def test_episode_properties_paper_current(episode):
    _run_and_check(episode, "paper")


def test_properties_see_salvages_refusals_and_done():
    # The strategy above must reach the interesting branches; check them on fixed draws.
    rng = np.random.default_rng(0)
    salvaged = refused = terminated = truncated = 0
    for seed in range(12):
        decay = [0.01, 0.2][seed % 2]
        params = _draw_params(seed, decay, 3.0, "vortex")
        actions = rng.integers(1, 9, (T, N_U)).astype(np.int32)  # full speed: energy runs out
        out = ROLLOUT(params, actions)
        _check_episode(params, *out)
        s0, _, states, _, _, _, info = out
        salvaged += int(np.asarray(states.metrics.salvaged)[-1])
        vel = np.linalg.norm(np.asarray(states.auv_vel), axis=-1)
        refused += int(np.sum((vel == 0) & np.asarray(info["valid"])[:, None]))
        terminated += int(np.sum(np.asarray(info["terminated"])))
        truncated += int(np.sum(np.asarray(info["truncated"])))
    assert salvaged > 0 and refused > 0 and terminated > 0 and truncated > 0
