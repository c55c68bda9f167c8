"""Hand-computed one-step cases of the environment (docs/model.md).

Every expected value below is worked out from the model's formulas (docs/model.md) in the test itself (the
arithmetic is written out), never read back from the code under test.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from apaa_jax.amendment.sequences import init_sequences, record_step
from apaa_jax.env import (
    EnvParams,
    make_scenario,
    obs_dim,
    paper_params,
    paper_scenario,
    reset,
    step,
)
from apaa_jax.env.current import current_at
from apaa_jax.env.current import paper_current as _paper_current
from apaa_jax.env.current import vortex_current as _vortex_current

KEY = jax.random.PRNGKey(0)
STEP = jax.jit(step)
RESET = jax.jit(reset)
vortex_current = jax.jit(_vortex_current)
paper_current = jax.jit(_paper_current)
K_DRAG = 3.425  # k of Eq. 5 (Table 8)
S2 = math.sqrt(0.5)

# Action indices (docs/model.md): 0 stay, 1..8 N NE E SE S SW W NW at vmax, 9..16 at 0.7 vmax.
STAY, N, NE, E, SE, S, SW, W, NW = range(9)
SLOW = 8  # slow version of direction a is a + SLOW


def scenario(auv_pos, target_pos, *, speed=1.0, power=1.0, energy=600.0, weight=2.0,
             emergency=8.0, eddy_center=(), eddy_strength=()):
    """A scenario with scalars broadcast per AUV / target; no eddies unless given."""
    n_u, n_m = len(auv_pos), len(target_pos)

    def per(v, n):
        return np.broadcast_to(np.asarray(v, np.float32), (n,)).copy()

    return make_scenario(
        auv_pos=np.asarray(auv_pos, np.float32).reshape(n_u, 2),
        auv_speed=per(speed, n_u),
        auv_power=per(power, n_u),
        auv_energy=per(energy, n_u),
        target_pos=np.asarray(target_pos, np.float32).reshape(n_m, 2),
        target_weight=per(weight, n_m),
        target_emergency=per(emergency, n_m),
        eddy_center=np.asarray(eddy_center, np.float32).reshape(-1, 2),
        eddy_strength=np.asarray(eddy_strength, np.float32).reshape(-1),
    )


def run(params, action_seq, state=None):
    """Step through ``action_seq`` (a list of joint actions); returns the list of step outputs."""
    if state is None:
        _, state = RESET(KEY, params)
    out = []
    for a in action_seq:
        obs, state, rew, done, info = STEP(KEY, state, jnp.asarray(a, jnp.int32), params)
        out.append((obs, state, np.asarray(rew), bool(done), jax.tree.map(np.asarray, info)))
    return out


def sequences(out, seqs=None):
    """The amendment's task sequences after each step of ``out``, kept (as in training) from
    what ``step`` reports: ``info["salvagers"]``, the rewards and ``info["valid"]``."""
    n_u, n_m = out[0][4]["salvagers"].shape
    seqs = init_sequences(n_u, n_m) if seqs is None else seqs
    res = []
    for _, _, rew, _, info in out:
        seqs = record_step(seqs, jnp.asarray(info["salvagers"]), jnp.asarray(rew),
                           jnp.asarray(info["valid"]))
        res.append(seqs)
    return res


def vortex_ref(p, centres, strengths, delta):
    """docs/model.md written out in plain Python (independent of apaa_jax.env.current)."""
    cx = cy = 0.0
    for (px, py), g in zip(centres, strengths, strict=True):
        dx, dy = p[0] - px, p[1] - py
        r2 = dx * dx + dy * dy
        if r2 == 0.0:
            continue
        s = g * (1.0 - math.exp(-r2 / delta**2)) / r2
        cx += s * dy
        cy += -s * dx
    return np.array([cx, cy])


def close(a, b, atol=1e-5, rtol=1e-5):
    np.testing.assert_allclose(np.asarray(a, np.float64), np.asarray(b, np.float64), rtol=rtol,
                               atol=atol)


# --------------------------------------------------------------------------- energy (step 1)


def test_energy_refusal():
    # Every AUV tries to move; no current, one far target.
    sc = scenario(
        [[2, 2], [4, 4], [6, 6], [8, 8], [1, 8]],
        [[9, 1]],
        speed=[1.0, 1.0, 2.0, 2.0, 1.0],
        energy=[3.0, 3.425, 10.0, 20.0, 0.0],
    )
    p = EnvParams(scenario=sc)
    (obs1, s1, _, _, i1), (_, s2, _, _, i2) = run(
        p, [[E, E, N + SLOW, N, STAY], [STAY, STAY, N + SLOW, STAY, STAY]]
    )
    # AUV0: LE = 3.425 * 1^3 * 1 = 3.425 > 3.0 -> refused: no motion, no cost, r_e = 0.
    # AUV1: LE = 3.425 == eg = 3.425 -> not refused (refusal needs LE > eg): moves 1 east, eg -> 0.
    # AUV2: slow N at 0.7*2 = 1.4 m/s: LE = 3.425 * 1.4^3 = 9.3982 <= 10 -> moves to y = 7.4.
    # AUV3: full N: LE = 3.425 * 8 = 27.4 > 20 -> refused (no fallback to the slow speed).
    # AUV4: no energy at all; staying costs 0 <= 0, so it is not "refused" into anything.
    close(s1.auv_pos, [[2, 2], [5, 4], [6, 7.4], [8, 8], [1, 8]])
    close(s1.auv_energy, [3.0, 0.0, 10.0 - K_DRAG * 1.4**3, 20.0, 0.0], atol=1e-5)
    close(s1.auv_vel, [[0, 0], [1, 0], [0, 1.4], [0, 0], [0, 0]])
    close(i1["r_e"], [0.0, -2.0, -2.0 * 0.7**3, 0.0, 0.0])
    close(s1.metrics.energy_used, K_DRAG + K_DRAG * 1.4**3)
    # The observed own velocity is the velocity actually used (0 when refused), / 3.
    close(obs1[:, 2:4], np.array([[0, 0], [1, 0], [0, 1.4], [0, 0], [0, 0]]) / 3.0)
    # Step 2: AUV2 has 0.6018 J < 9.3982 J left -> refused now; staying is free.
    close(s2.auv_pos, s1.auv_pos)
    close(s2.auv_energy, [3.0, 0.0, 10.0 - K_DRAG * 1.4**3, 20.0, 0.0], atol=1e-5)
    close(i2["r_e"], [0, 0, 0, 0, 0])


def test_refused_auv_still_drifts():
    # One eddy G = 1 at the origin, delta = 1; AUV at (3, 4): r2 = 25,
    # s = (1 - e^-25) / 25, c = (s * dy, -s * dx) = (4 s, -3 s).
    sc = scenario([[3, 4]], [[9, 9], [9, 1]], energy=1.0, eddy_center=[[0, 0]],
                  eddy_strength=[1.0])
    p = EnvParams(scenario=sc)
    [(_, s1, _, _, i1)] = run(p, [[N]])
    s = (1.0 - math.exp(-25.0)) / 25.0
    close(s1.auv_pos, [[3 + 4 * s, 4 - 3 * s]])
    close(s1.auv_energy, [1.0])
    close(i1["r_e"], [0.0])


@pytest.mark.parametrize("dt", [1.0, 0.5])
def test_energy_cost_full_slow_stay(dt):
    sc = scenario(
        [[2, 2], [5, 5], [8, 8], [2, 6], [8, 2]],
        [[9.5, 0.5]],
        speed=[2.0, 2.0, 1.5, 3.0, 3.0],
    )
    p = EnvParams(scenario=sc, dt=dt)
    [(_, s1, _, _, i1)] = run(p, [[N, E + SLOW, STAY, NE, NW + SLOW]])
    v = [2.0, 1.4, 0.0, 3.0, 2.1]  # |v| = frac * vmax: 1*2, 0.7*2, 0, 1*3, 0.7*3
    cost = [K_DRAG * x**3 * dt for x in v]  # LE = k |v|^3 dt: 27.4 dt, 9.3982 dt, 0, 92.475 dt, 31.71 dt
    close(s1.auv_energy, [600.0 - c for c in cost], atol=1e-4)
    close(s1.metrics.energy_used, sum(cost), atol=1e-3)
    close(
        s1.auv_pos,
        [[2, 2 + 2 * dt], [5 + 1.4 * dt, 5], [8, 8], [2 + 3 * S2 * dt, 6 + 3 * S2 * dt],
         [8 - 2.1 * S2 * dt, 2 + 2.1 * S2 * dt]],
    )
    # r_e = -2 (|v| / vmax)^3, independent of dt and vmax: -2 full, -2 * 0.343 slow, 0 stay.
    close(i1["r_e"], [-2.0, -0.686, 0.0, -2.0, -0.686])


# --------------------------------------------------------------------------- walls (steps 2-3)


@pytest.mark.parametrize("region", [10.0, 6.0])
def test_wall_clipping_auvs(region):
    L = region
    sc = scenario(
        [[0.5, L - 0.5], [L - 0.2, 0.3], [0, 3], [L, L], [L - 0.5, 1]],
        [[3, 3]],
        speed=[1.0, 3.0, 1.0, 1.0, 1.0],
    )
    p = EnvParams(scenario=sc, region=region)
    [(obs1, s1, _, _, i1)] = run(p, [[NW, SE, W, STAY, E]])
    # AUV0: (0.5 - 0.7071, L - 0.5 + 0.7071) -> (0, L); AUV1: (L - 0.2 + 2.1213, 0.3 - 2.1213)
    # -> (L, 0); AUV2: (-1, 3) -> (0, 3); AUV3 stays on the corner; AUV4: (L + 0.5, 1) -> (L, 1).
    close(s1.auv_pos, [[0, L], [L, 0], [0, 3], [L, L], [L, 1]])
    # Clipping does not refund energy: LE = k |v|^3 dt.
    close(s1.auv_energy, [600 - K_DRAG, 600 - K_DRAG * 27, 600 - K_DRAG, 600, 600 - K_DRAG],
          atol=1e-4)
    # Own position in the observation is 2 pos / L - 1.
    close(obs1[:, 0:2], [[-1, 1], [1, -1], [-1, 2 * 3 / L - 1], [1, 1], [1, 2 / L - 1]])


def test_wall_clipping_targets_and_drift():
    # Eddy A: G = +1 at (0, 5.5); eddy B: G = -1 at (10, 4.5); delta = 1.
    centres, strengths = [[0.0, 5.5], [10.0, 4.5]], [1.0, -1.0]
    sc = scenario([[0, 5], [5, 9]], [[0, 5], [10, 4]], eddy_center=centres,
                  eddy_strength=strengths, weight=[2.0, 2.0], power=0.1)
    p = EnvParams(scenario=sc)
    [(_, s1, _, _, _)] = run(p, [[STAY, STAY]])
    # Target 0 at (0, 5): eddy A gives dx = 0, dy = -0.5, r2 = 0.25, s = (1 - e^-0.25)/0.25 = 0.8848,
    # c_x = s dy = -0.4424 (into the wall); eddy B: dx = -10, dy = 0.5, r2 = 100.25,
    # s = -(1 - e^-100.25)/100.25, c = (0.5 s, 10 s) = (-0.0050, -0.0998).
    sa = (1 - math.exp(-0.25)) / 0.25
    sb = -(1 - math.exp(-100.25)) / 100.25
    c0 = np.array([sa * -0.5 + sb * 0.5, -sa * 0.0 - sb * -10.0])
    assert c0[0] < 0
    t0 = np.array([0.0, 5.0]) + c0
    # Target 1 at (10, 4): eddy A: dx = 10, dy = -1.5, r2 = 102.25; eddy B: dx = 0, dy = -0.5,
    # s = -0.8848 -> c_x = +0.4424 (into the wall at x = L).
    sa1 = (1 - math.exp(-102.25)) / 102.25
    c1 = np.array([sa1 * -1.5 + -sa * -0.5, -sa1 * 10.0 - 0.0])
    assert c1[0] > 0
    t1 = np.array([10.0, 4.0]) + c1
    close(s1.target_pos, [[0.0, t0[1]], [10.0, t1[1]]])
    # The AUV at (0, 5) drifts like target 0 (same point, same current) and is clipped too.
    close(s1.auv_pos[0], [0.0, t0[1]])


# --------------------------------------------------------------------------- salvage (step 4)


def _two_auv_salvage(auv1_x):
    # T0 at (5, 5), w0 = 3, e0 = 8; T1 far at (9, 9). AUV0 at 0.2 from T0, AUV2 far, powers 2.
    sc = scenario([[5.2, 5], [auv1_x, 5], [1, 1]], [[5, 5], [9, 9]], power=2.0,
                  weight=[3.0, 2.0], emergency=[8.0, 7.0])
    return EnvParams(scenario=sc)


def test_salvage_one_auv_alone_is_not_enough():
    # AUV1 at (4.4, 5) is 0.6 > R_c = 0.5 away. w(1) = 3 - 0.01 * 3 = 2.97 > pow_0 = 2.
    out = run(_two_auv_salvage(4.4), [[STAY, STAY, STAY]])
    [(_, s1, r1, done, i1)] = out
    assert not bool(s1.completed[0])
    close(s1.target_weight, [2.97, 1.98])
    close(i1["r_c"], 0.0)
    close(r1, [-0.5, -0.5, -0.5])  # staying, no nearer: r_m = -0.5 only
    assert not np.any(i1["salvagers"]) and np.all(np.asarray(s1.salvages) == 0)
    assert np.all(np.asarray(sequences(out)[0].seq) == -1)
    assert int(s1.metrics.salvaged) == 0 and not done


def test_salvage_needs_two_auvs_power():
    # AUV1 at (4.6, 5): 0.4 < R_c. Power in range 2 + 2 = 4 >= 2.97 -> T0 completes.
    out = run(_two_auv_salvage(4.6), [[STAY, STAY, STAY]])
    [(obs1, s1, r1, done, i1)] = out
    assert list(np.asarray(s1.completed)) == [True, False]
    assert list(np.asarray(i1["completed_now"])) == [True, False]
    # r_c = e0 * w(1) / w0 = 8 * 2.97 / 3 = 7.92, paid to every AUV (also the far AUV2).
    close(i1["r_c"], 7.92)
    close(r1, [7.92 - 0.5] * 3)
    # Both salvagers record T0; AUV2 (not in range) records nothing.
    assert i1["salvagers"].tolist() == [[True, False], [True, False], [False, False]]
    assert np.asarray(s1.salvages).tolist() == [1, 1, 0]
    [q1] = sequences(out)
    assert np.asarray(q1.seq).tolist() == [[0, -1], [0, -1], [-1, -1]]
    assert np.asarray(q1.count).tolist() == [1, 1, 0]
    close(q1.subtask_reward, [[7.42, 0], [7.42, 0], [0, 0]])
    close(q1.since, [0.0, 0.0, 7.42])
    close(s1.metrics.task_reward, 3 * 7.92)
    assert int(s1.metrics.salvaged) == 1 and not done
    # Observation: target 0's completed flag is 1, its emergency entry 7.92 / 10.
    close(obs1[:, 6 + 4 * 2 + 4], [1.0] * 3)
    close(obs1[:, 6 + 4 * 2 + 3], [0.792] * 3)


def test_a_step_after_done_reports_no_salvage_and_keeps_the_sequences():
    # Everything salvaged at once (done), then a step more: info["salvagers"] is all False
    # and the amendment's sequences (and the env's salvage counts) stay as they were.
    sc = scenario([[5, 5]], [[5, 5]], power=5.0, weight=[2.0], emergency=[8.0])
    out = run(EnvParams(scenario=sc), [[STAY], [STAY]])
    (_, s1, _, done1, i1), (_, s2, r2, _, i2) = out
    assert done1 and i1["salvagers"].tolist() == [[True]] and not np.any(i2["salvagers"])
    q1, q2 = sequences(out)
    for a, b in zip(jax.tree.leaves(q1), jax.tree.leaves(q2)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert np.asarray(s2.salvages).tolist() == [1] and np.all(r2 == 0.0)


@pytest.mark.parametrize(
    ("auv1_x", "expect"),
    [(5.5, False), (4.9, True)],  # (5.5, 5) is exactly R_c = 0.5 from T0: not "< R_c"
)
def test_salvage_boundaries(auv1_x, expect):
    # decay 0 so w(1) = w0 = 4 = 2 + 2 exactly: "sum pow >= w" completes on equality.
    sc = scenario([[5.2, 5], [auv1_x, 5], [1, 1]], [[5, 5], [1, 9]], power=2.0,
                  weight=[4.0, 2.0])
    [(_, s1, _, _, _)] = run(EnvParams(scenario=sc, decay=0.0), [[STAY, STAY, STAY]])
    assert bool(s1.completed[0]) is expect


def test_two_targets_complete_in_one_step():
    # AUV0 (power 5, speed 1) from (5, 3) goes N twice to (5, 5); T0 (5, 5.2) w0 2 e0 8,
    # T1 (1, 1) far, T2 (5.3, 5.1) w0 3 e0 9. AUV1 (power 1) stays far at (9, 1).
    sc = scenario([[5, 3], [9, 1]], [[5, 5.2], [1, 1], [5.3, 5.1]], power=[5.0, 1.0],
                  weight=[2.0, 2.0, 3.0], emergency=[8.0, 7.0, 9.0])
    p = EnvParams(scenario=sc)
    out = run(p, [[N, STAY], [N, STAY]])
    (_, s1, r1, _, i1), (_, s2, r2, done2, i2) = out
    _, q2 = sequences(out)
    # Step 1: AUV0 at (5, 4): 1.2 from T0, 1.14 from T2 -> nothing completes; it got closer
    # (min 2.12 -> 1.14): r = r_e = -2. AUV1: r_m = -0.5.
    assert not np.any(np.asarray(s1.completed))
    close(r1, [-2.0, -0.5])
    # Step 2: AUV0 at (5, 5): 0.2 from T0, sqrt(0.09 + 0.01) = 0.316 from T2, both < R_c,
    # w(2) = 2 - 2*0.02 = 1.96 <= 5 and 3 - 2*0.03 = 2.94 <= 5: both complete.
    assert list(np.asarray(i2["completed_now"])) == [True, False, True]
    r_c = 8 * 1.96 / 2 + 9 * 2.94 / 3  # = 7.84 + 8.82 = 16.66
    close(i2["r_c"], r_c)
    close(r2, [-2.0 + r_c, -0.5 + r_c])
    # Task sequence: lower target index first.
    assert np.asarray(q2.seq).tolist() == [[0, 2, -1], [-1, -1, -1]]
    assert np.asarray(q2.count).tolist() == [2, 0]
    assert np.asarray(s2.salvages).tolist() == [2, 0]
    # Subtask reward: the first salvage of the step gets the reward since the episode start
    # (both steps), the second salvage of the same step covers no steps and gets 0.
    close(q2.subtask_reward, [[-2.0 + (-2.0 + r_c), 0.0, 0.0], [0.0, 0.0, 0.0]])
    close(q2.since, [0.0, -0.5 + (-0.5 + r_c)])
    close(s2.metrics.task_reward, 2 * r_c)
    assert int(s2.metrics.salvaged) == 2 and not done2
    # Step 3: AUV0 stays (r_m = -0.5, only T1 open); its next salvage would be entry 2.
    out3 = run(p, [[STAY, STAY]], state=s2)
    [(_, s3, r3, _, _)] = out3
    [q3] = sequences(out3, q2)
    close(r3, [-0.5, -0.5])
    close(q3.since, [-0.5, -0.5 + (-0.5 + r_c) - 0.5])
    close(q3.subtask_reward, q2.subtask_reward)


def test_completed_target_frozen_while_open_target_drifts():
    # Eddy G = 1 at the origin. T0 and AUV0 (power 5) share (3, 4): both drift by
    # c = (4 s, -3 s), s = (1 - e^-25)/25, stay together -> T0 completes at step 1.
    sc = scenario([[3, 4]], [[3, 4], [6, 8]], power=5.0, eddy_center=[[0, 0]],
                  eddy_strength=[1.0])
    p = EnvParams(scenario=sc)
    (_, s1, _, _, i1), (_, s2, _, _, _) = run(p, [[STAY], [STAY]])
    s = (1 - math.exp(-25.0)) / 25.0
    t0 = [3 + 4 * s, 4 - 3 * s]
    assert list(np.asarray(i1["completed_now"])) == [True, False]
    close(s1.target_pos[0], t0)
    # T1 at (6, 8): r2 = 100, s = (1 - e^-100)/100 -> (6 + 8 s, 8 - 6 s) = (6.08, 7.94).
    s_b = (1 - math.exp(-100.0)) / 100.0
    t1 = [6 + 8 * s_b, 8 - 6 * s_b]
    close(s1.target_pos[1], t1)
    # Step 2: T0 stays at its salvage point with weight frozen at 2 - 0.02 = 1.98; T1 drifts
    # again from (6.08, 7.94) and decays to 2 - 0.04 = 1.96.
    close(s2.target_pos[0], t0)
    close(s2.target_weight, [1.98, 1.96])
    s_c = (1 - math.exp(-(t1[0] ** 2 + t1[1] ** 2))) / (t1[0] ** 2 + t1[1] ** 2)
    close(s2.target_pos[1], [t1[0] + s_c * t1[1], t1[1] - s_c * t1[0]])
    # The AUV keeps drifting (from t0, r2 = 25 - ...).
    a2 = vortex_ref(t0, [[0, 0]], [1.0], 1.0)
    close(s2.auv_pos[0], [t0[0] + a2[0], t0[1] + a2[1]])


# --------------------------------------------------------------------------- decay (step 3)


def test_dissolved_target_cannot_be_salvaged():
    # w0 = 2, alpha = 0.25: w = 1.5, 1.0, 0.5, 0.0 (exact in float). The AUV sitting on it has
    # power 0.4 < every positive weight; at step 4 w = 0 <= 0.4 but the target has dissolved.
    sc = scenario([[5, 5]], [[5, 5]], power=0.4, weight=2.0, emergency=8.0)
    p = EnvParams(scenario=sc, decay=0.25)
    out = run(p, [[STAY]] * 5)
    weights = [float(o[1].target_weight[0]) for o in out]
    assert weights[:4] == [1.5, 1.0, 0.5, 0.0]
    assert all(not bool(o[1].completed[0]) for o in out)
    assert all(float(o[4]["r_c"]) == 0.0 for o in out)
    dones = [o[3] for o in out]
    assert dones == [False, False, False, True, True]
    assert bool(out[3][4]["terminated"]) and not bool(out[3][4]["truncated"])
    assert not bool(out[3][1].open_targets()[0])
    assert int(out[3][1].metrics.salvaged) == 0
    # Observed weight w / 5 and emergency e0 w / w0 / 10: 0.5 / 5 = 0.1 and 8 * 0.5 / 2 / 10 = 0.2
    # at step 3, both 0 at step 4.
    close(out[2][0][0, 6 + 2 : 6 + 4], [0.1, 0.2])
    close(out[3][0][0, 6 + 2 : 6 + 4], [0.0, 0.0])


def test_weight_decays_to_exactly_zero_after_one_over_alpha_steps():
    # alpha = 0.01, dt = 1: w(n) = w0 (1 - 0.01 n); w(100) = 0 exactly (threshold 1e-6 w0).
    sc = scenario([[9, 9]], [[1, 1], [2, 1]], weight=[2.0, 4.0])
    p = EnvParams(scenario=sc)
    out = run(p, [[STAY]] * 100)
    for n, (_, s, _, done, info) in enumerate(out, start=1):
        w = np.asarray(s.target_weight)
        if n < 100:
            close(w, [2.0 * (1 - 0.01 * n), 4.0 * (1 - 0.01 * n)], atol=2e-5)
            assert np.all(w > 0) and not done
        else:
            assert w.tolist() == [0.0, 0.0]
            assert not np.any(np.asarray(s.open_targets()))
            # Termination (no target open) wins over truncation at t = max_steps = 100.
            assert done and bool(info["terminated"]) and not bool(info["truncated"])
    close(out[49][1].target_weight, [1.0, 2.0], atol=1e-5)


@pytest.mark.parametrize("w0", [3.7, 2.3, 4.9, 2.0])
def test_every_weight_dissolves_by_step_100(w0):
    # docs/model.md: with alpha = 0.01 every target has dissolved by step 100; 100 float32
    # subtractions of 0.01 w0 alone leave ~1e-6 w0 for w0 = 3.7, the exact schedule does not.
    sc = scenario([[9, 9]], [[1, 1]], weight=[w0])
    out = run(EnvParams(scenario=sc), [[STAY]] * 100)
    assert float(out[-1][1].target_weight[0]) == 0.0
    assert bool(out[-1][4]["terminated"])
    # ... and not one step earlier: w(99) = 0.01 w0.
    np.testing.assert_allclose(float(out[-2][1].target_weight[0]), 0.01 * w0, rtol=1e-3)


@pytest.mark.parametrize(
    ("w_start", "expect_open"),
    [
        # w0 = 1 and w0 = 100 lose 0.5 and 50 per step (alpha = 0.5).
        # 0.5000005 - 0.5 = 4.8e-7 < 1e-6 * 1 -> 0;  50.0002 - 50 = ~2e-4 >= 1e-4 -> kept.
        ((0.5 + 5e-7, 50.0 + 2e-4), [False, True]),
        # 0.500002 - 0.5 = 2.0e-6 >= 1e-6 -> kept;  50.00005 - 50 = ~5e-5 < 1e-6 * 100 -> 0
        # (an absolute threshold of 1e-6 would keep it).
        ((0.5 + 2e-6, 50.0 + 5e-5), [True, False]),
    ],
)
def test_dissolve_threshold_is_relative_to_w0(w_start, expect_open):
    sc = scenario([[9, 9]], [[1, 1], [2, 2]], weight=[1.0, 100.0])
    p = EnvParams(scenario=sc, decay=0.5)
    _, s0 = RESET(KEY, p)
    w_start = np.asarray(w_start, np.float32)
    s0 = s0.replace(target_weight=jnp.asarray(w_start))
    [(_, s1, _, _, _)] = run(p, [[STAY]], state=s0)
    w1 = np.asarray(s1.target_weight)
    exact = w_start.astype(np.float64) - [0.5, 50.0]  # float32 subtraction is exact here
    assert np.asarray(s1.open_targets()).tolist() == expect_open
    for j in range(2):
        if expect_open[j]:
            close(w1[j], exact[j], atol=0, rtol=1e-6)
            assert w1[j] >= 1e-6 * [1.0, 100.0][j]
        else:
            assert w1[j] == 0.0


def test_emergency_scales_with_weight_at_salvage_step():
    # w0 = 4, e0 = 10, alpha = 0.1: w(n) = 4 - 0.4 n. AUV power 1.25 sits on T0:
    # w(6) = 1.6 > 1.25, w(7) = 1.2 <= 1.25 -> salvage at step 7, r_c = 10 * 1.2 / 4 = 3.0.
    sc = scenario([[5, 5]], [[5, 5], [1, 9]], power=1.25, weight=[4.0, 4.0],
                  emergency=[10.0, 9.0])
    p = EnvParams(scenario=sc, decay=0.1)
    out = run(p, [[STAY]] * 9)
    r_c = [float(o[4]["r_c"]) for o in out]
    close(r_c[:6], [0.0] * 6)
    close(r_c[6], 10.0 * 1.2 / 4.0)
    close(r_c[7:], [0.0, 0.0])
    close(out[6][2], [3.0 - 0.5])
    assert np.asarray(sequences(out)[6].seq).tolist() == [[0, -1]]
    # The weight is frozen at 1.2 once salvaged, T1 keeps decaying: 4 - 0.4 * 9 = 0.4.
    close(out[8][1].target_weight, [1.2, 0.4], atol=1e-5)
    close(out[8][1].metrics.task_reward, 3.0)


def test_paper_task_reward_of_salvaging_everything_at_once():
    # Tables 6-7 (docs/model.md) typed in by hand.
    powers, speeds = [5.0, 2.0, 2.0], [1.0, 3.0, 3.0]
    weights = [4.0, 2.0, 2.0, 3.0, 2.0]
    e0 = [9.7894, 7.3135, 8.66, 7.3227, 8.405]
    ps = paper_scenario()
    close(ps.auv_power, powers, atol=0)
    close(ps.auv_speed, speeds, atol=0)
    close(ps.auv_pos, [[5, 1], [10, 3], [3, 6]], atol=0)
    close(ps.target_pos, [[5, 7], [4, 9], [6, 2], [8, 10], [2, 1]], atol=0)
    close(ps.target_weight, weights, atol=0)
    close(ps.target_emergency, e0, atol=0)
    close(ps.auv_energy, [600.0] * 3, atol=0)
    # Everything at one point, no eddies, no decay: power 9 >= every weight.
    sc = scenario([[5, 5]] * 3, [[5, 5]] * 5, speed=speeds, power=powers, weight=weights,
                  emergency=e0)
    p = EnvParams(scenario=sc, decay=0.0)
    out = run(p, [[STAY, STAY, STAY]])
    [(_, s1, r1, done, info)] = out
    total = 3 * sum(e0)  # 3 * 41.4906 = 124.4718
    assert abs(float(s1.metrics.task_reward) - total) < 1e-3
    assert abs(float(s1.metrics.task_reward) - 124.5) < 0.05
    assert done and bool(info["terminated"])
    assert int(s1.metrics.salvaged) == 5
    assert np.asarray(sequences(out)[0].seq).tolist() == [[0, 1, 2, 3, 4]] * 3
    # Each AUV: r_c = 41.4906, r_o = -2 (all at one point), r_m = -0.5 (distance 0 -> 0).
    close(r1, [sum(e0) - 2.5] * 3, atol=1e-4)
    close(s1.metrics.collisions, 3, atol=0)


# --------------------------------------------------------------------------- rewards (step 5)


def test_collision_three_auvs_together():
    sc = scenario([[5, 5], [5.05, 5], [5, 5.05]], [[1, 1]])
    p = EnvParams(scenario=sc)
    (_, s1, r1, _, i1), (_, s2, _, _, i2) = run(p, [[STAY] * 3, [STAY] * 3])
    # Pairwise distances 0.05, 0.05, 0.0707 < tau = 0.1: 3 unordered pairs per step.
    close(i1["r_o"], [-2.0, -2.0, -2.0])
    close(r1, [-2.5, -2.5, -2.5])
    assert int(i1["collisions"]) == 3 and int(s1.metrics.collisions) == 3
    assert int(i2["collisions"]) == 3 and int(s2.metrics.collisions) == 6


def test_collision_pairs_and_free_auv():
    # Two separate pairs (0.05 apart); AUV4 is 0.15 from AUV3 and 0.2 from AUV2: no collision.
    sc = scenario([[1, 1], [1.05, 1], [8, 8], [8, 8.05], [8, 8.2]], [[9, 1]])
    [(_, s1, _, _, i1)] = run(EnvParams(scenario=sc), [[STAY] * 5])
    close(i1["r_o"], [-2, -2, -2, -2, 0])
    assert int(s1.metrics.collisions) == 2 and int(i1["collisions"]) == 2


def test_collision_after_moving():
    # AUV0 at (5, 4) goes N 1 m to (5, 5) where AUV1 sits: collision at t+1 counts.
    sc = scenario([[5, 4], [5, 5.05]], [[1, 1]])
    [(_, s1, _, _, i1)] = run(EnvParams(scenario=sc), [[N, STAY]])
    close(i1["r_o"], [-2, -2])
    assert int(s1.metrics.collisions) == 1


@pytest.mark.parametrize(
    ("action", "expect"),
    [
        (N, 0.0),  # (5, 2) -> (5, 3): 3 -> 2 from T0, strictly closer
        (STAY, -0.5),  # distance unchanged: not strictly closer
        (S, -0.5),  # away from T0 (3 -> 4); T1 at (9.5, 2) is 4.5 -> 4.61
        (N + SLOW, 0.0),  # 0.7 m closer
    ],
)
def test_move_reward(action, expect):
    sc = scenario([[5, 2]], [[5, 5], [9.5, 2]])
    [(_, _, r1, _, i1)] = run(EnvParams(scenario=sc), [[action]])
    close(i1["r_m"], [expect])
    r_e = {N: -2.0, STAY: 0.0, S: -2.0, N + SLOW: -0.686}[action]
    close(r1, [r_e + expect])


def test_move_reward_nearest_target_switches():
    # AUV (5, 3); T0 (5, 5) at 2, T1 (5, 0) at 3. S 1 m: T0 at 3, T1 at 2 -> min 2 == 2: -0.5.
    sc = scenario([[5, 3]], [[5, 5], [5, 0]])
    [(_, _, _, _, i1)] = run(EnvParams(scenario=sc), [[S]])
    close(i1["r_m"], [-0.5])


def test_move_reward_ignores_closed_targets():
    # T0 at (5, 1) already completed; T1 at (5, 6) open. AUV (5, 3) goes S to (5, 2):
    # closer to T0 (2 -> 1) but T0 is not open; away from T1 (3 -> 4): r_m = -0.5.
    sc = scenario([[5, 3]], [[5, 1], [5, 6]])
    p = EnvParams(scenario=sc)
    _, s0 = RESET(KEY, p)
    s0 = s0.replace(completed=jnp.asarray([True, False]))
    [(_, _, _, _, i1)] = run(p, [[S]], state=s0)
    close(i1["r_m"], [-0.5])
    # Same move with T0 open: closer to the nearest open target -> 0.
    [(_, _, _, _, i2)] = run(p, [[S]])
    close(i2["r_m"], [0.0])


def test_move_reward_zero_when_no_target_open():
    # A state with every target closed (one completed, one dissolved) but not yet done.
    sc = scenario([[5, 3]], [[5, 5], [1, 1]])
    p = EnvParams(scenario=sc)
    _, s0 = RESET(KEY, p)
    s0 = s0.replace(completed=jnp.asarray([True, False]),
                    target_weight=jnp.asarray([2.0, 0.0], jnp.float32))
    [(_, s1, r1, done, i1)] = run(p, [[STAY]], state=s0)
    close(i1["r_m"], [0.0])
    close(r1, [0.0])
    assert done and bool(i1["terminated"])


# --------------------------------------------------------------------------- done (step 6)


def test_termination_when_last_target_salvaged():
    sc = scenario([[5, 4.7], [1, 1]], [[5, 5]], power=3.0, eddy_center=[[9, 9]],
                  eddy_strength=[0.0])
    [(_, s1, _, done, info)] = run(EnvParams(scenario=sc), [[STAY, STAY]])
    assert done and bool(s1.done)
    assert bool(info["terminated"]) and not bool(info["truncated"])


def test_truncation_at_max_steps():
    sc = scenario([[5, 5]], [[1, 1]])
    p = EnvParams(scenario=sc, max_steps=3)
    out = run(p, [[STAY]] * 3)
    assert [o[3] for o in out] == [False, False, True]
    assert [bool(o[4]["truncated"]) for o in out] == [False, False, True]
    assert not any(bool(o[4]["terminated"]) for o in out)
    assert int(out[-1][1].t) == 3
    close(out[-1][1].metrics.time, 3.0)


def test_step_after_done_changes_nothing():
    sc = scenario([[5, 4.7], [4, 4]], [[5, 5]], power=3.0, eddy_center=[[3, 3]],
                  eddy_strength=[1.0])
    p = EnvParams(scenario=sc)
    [(_, s1, _, done, _)] = run(p, [[STAY, STAY]])
    assert done
    (obs2, s2, r2, done2, i2), (_, s3, r3, _, _) = run(p, [[N, NE], [E + SLOW, W]], state=s1)
    for a, b in zip(jax.tree.leaves(s1), jax.tree.leaves(s2), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    for a, b in zip(jax.tree.leaves(s1), jax.tree.leaves(s3), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert r2.tolist() == [0.0, 0.0] and r3.tolist() == [0.0, 0.0]
    assert done2
    assert not bool(i2["valid"]) and not bool(i2["terminated"]) and not bool(i2["truncated"])
    for k in ("r_e", "r_m", "r_o"):
        assert np.asarray(i2[k]).tolist() == [0.0, 0.0]
    assert float(i2["r_c"]) == 0.0 and int(i2["collisions"]) == 0


# --------------------------------------------------------------------------- metrics


def test_metrics_are_sums_of_step_values():
    # AUV0 and AUV1 start 0.05 apart (collide at step 1 while staying); AUV2 (power 3) sits
    # on T0 and salvages it at step 1; T1 stays open. One weak eddy; dt = 0.5.
    sc = scenario([[5, 5], [5.05, 5], [2, 2]], [[2, 2], [8, 1]], speed=[1.0, 2.0, 3.0],
                  power=[1.0, 1.0, 3.0], eddy_center=[[8, 8]], eddy_strength=[0.5])
    dt = 0.5
    p = EnvParams(scenario=sc, dt=dt)
    actions = [[STAY, STAY, STAY], [N, E + SLOW, SW], [SE, S, STAY], [NW + SLOW, STAY, E],
               [STAY, W, N + SLOW]]
    out = run(p, actions)
    speeds = [1.0, 2.0, 3.0]
    frac = {STAY: 0.0, N: 1.0, SE: 1.0, SW: 1.0, S: 1.0, E: 1.0, W: 1.0,
            E + SLOW: 0.7, NW + SLOW: 0.7, N + SLOW: 0.7}
    energy_hand = sum(K_DRAG * (frac[a] * v) ** 3 * dt
                      for row in actions for a, v in zip(row, speeds, strict=True))
    s_T = out[-1][1]
    m = s_T.metrics
    close(m.tcr, sum(float(np.sum(o[2])) for o in out), atol=1e-4)
    close(s_T.auv_return, np.sum([o[2] for o in out], axis=0), atol=1e-4)
    close(m.task_reward, 3 * sum(float(o[4]["r_c"]) for o in out), atol=1e-4)
    close(m.task_reward, 3 * 8.0 * (2.0 - 0.01 * 2.0 * dt) / 2.0, atol=1e-4)  # w(1) = 1.99
    close(m.energy_used, energy_hand, atol=1e-3)
    close(m.energy_used, float(np.sum(sc.auv_energy - s_T.auv_energy)), atol=1e-3)
    assert int(m.collisions) == sum(int(o[4]["collisions"]) for o in out) >= 1
    close(m.time, len(actions) * dt)
    assert int(m.salvaged) == int(np.sum(np.asarray(s_T.completed))) == 1
    # Per step, the reward is the sum of its four terms.
    for o in out:
        info = o[4]
        close(o[2], info["r_e"] + info["r_m"] + info["r_o"] + info["r_c"], atol=1e-5)


# --------------------------------------------------------------------------- current field


def test_vortex_finite_everywhere_including_centre():
    centres = np.asarray([[0.0, 0.0], [3.0, 3.0]], np.float32)
    g = np.asarray([1.0, -1.5], np.float32)
    xs = np.linspace(-2.0, 12.0, 141, dtype=np.float32)
    grid = np.stack(np.meshgrid(xs, xs), -1).reshape(-1, 2)
    pts = np.concatenate(
        [grid, centres, np.asarray([[1e-20, 0.0], [0.0, -1e-20], [1e-20, 1e-20], [3.0, 3.0 + 1e-6]],
                                   np.float32)]
    )
    c = np.asarray(vortex_current(pts, centres, g, 1.0))
    assert c.shape == pts.shape
    assert np.all(np.isfinite(np.asarray(c)))
    # At 1e-20 from the G = 1 centre (other eddy at r = sqrt(18)): the local part is at most
    # |G| r / delta^2 = 1e-20, so the value is the other eddy's.
    other = vortex_ref((0.0, 0.0), [[3.0, 3.0]], [-1.5], 1.0)
    close(c[-4], other, atol=1e-6)
    # The Jacobian is finite at the centre too (training differentiates nothing through the
    # env, but NaN gradients would poison any caller that does).
    jac = jax.jit(jax.jacfwd(lambda p: _vortex_current(p[None], centres, g, 1.0)[0]))(centres[0])
    assert np.all(np.isfinite(np.asarray(jac)))


def test_vortex_continuous_near_centre():
    # Near the centre the field is a solid-body rotation: |c| ~ |G| r / delta^2 -> 0, and the
    # field is Lipschitz with constant about |G| / delta^2 (never a jump).
    g, delta = 1.3, 0.7
    centre = np.asarray([[4.0, 6.0]], np.float32)
    h = 1e-3
    xs = (4.0 + np.arange(-20, 21) * h).astype(np.float32)
    ys = (6.0 + np.arange(-20, 21) * h).astype(np.float32)
    grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1)  # (41, 41, 2)
    c = np.asarray(vortex_current(grid.reshape(-1, 2), centre, np.asarray([g], np.float32), delta))
    c = c.reshape(41, 41, 2)
    dx_step = np.abs(np.diff(c, axis=0)).max()
    dy_step = np.abs(np.diff(c, axis=1)).max()
    lip = g / delta**2  # 2.65
    assert dx_step <= 1.2 * lip * h + 1e-5
    assert dy_step <= 1.2 * lip * h + 1e-5
    # The centre value is 0 and its neighbours at distance h are tiny.
    assert np.abs(c[20, 20]).max() == 0.0
    assert np.abs(c[21, 20]).max() <= 1.2 * lip * h + 1e-5


def test_vortex_positive_strength_turns_clockwise():
    centre = jnp.asarray([[5.0, 5.0]])
    pts = jnp.asarray([[5.0, 6.0], [6.0, 5.0], [5.0, 4.0], [4.0, 5.0]])  # N, E, S, W of centre
    c = np.asarray(vortex_current(pts, centre, jnp.asarray([1.0]), 1.0))
    # Clockwise (viewed with y north): north -> east, east -> south, south -> west, west -> north.
    assert c[0, 0] > 0 and abs(c[0, 1]) < 1e-7
    assert c[1, 1] < 0 and abs(c[1, 0]) < 1e-7
    assert c[2, 0] < 0 and abs(c[2, 1]) < 1e-7
    assert c[3, 1] > 0 and abs(c[3, 0]) < 1e-7
    # G < 0 turns the other way.
    c_neg = np.asarray(vortex_current(pts, centre, jnp.asarray([-1.0]), 1.0))
    close(c_neg, -c, atol=1e-7)
    # |c| at r = 1, delta = 1: (1 - e^-1) / 1 = 0.6321.
    close(np.linalg.norm(c, axis=1), [1 - math.exp(-1)] * 4)


def test_vortex_hand_value():
    # G = 1.5, delta = 2, centre (1, 2), point (2.5, 1): dx = 1.5, dy = -1, r2 = 3.25,
    # s = 1.5 (1 - exp(-3.25 / 4)) / 3.25 = 1.5 * 0.55626 / 3.25 = 0.25674,
    # c = (s dy, -s dx) = (-0.25674, -0.38511).
    s = 1.5 * (1 - math.exp(-3.25 / 4.0)) / 3.25
    c = vortex_current(jnp.asarray([[2.5, 1.0]]), jnp.asarray([[1.0, 2.0]]), jnp.asarray([1.5]), 2.0)
    close(c[0], [s * -1.0, -s * 1.5], atol=1e-6)
    close(c[0], [-0.25674, -0.38511], atol=1e-4)


def test_vortex_peak_speed():
    # |c(r)| = |G| (1 - exp(-r^2/delta^2)) / r, max about 0.638 |G| / delta at r = 1.12 delta.
    g, delta = -1.3, 0.7
    r = np.linspace(1e-3, 5.0, 50001)
    ang = 0.3
    pts = np.stack([2.0 + r * math.cos(ang), 3.0 + r * math.sin(ang)], -1).astype(np.float32)
    c = vortex_current(pts, np.asarray([[2.0, 3.0]], np.float32), np.asarray([g], np.float32),
                       delta)
    speed = np.linalg.norm(np.asarray(c), axis=1)
    peak = 0.638 * abs(g) / delta
    assert abs(speed.max() - peak) <= 0.01 * peak
    r_peak = float(r[int(np.argmax(speed))])
    assert abs(r_peak - 1.1209 * delta) < 0.02


def test_vortex_superposition():
    centres = np.asarray([[2.0, 3.0], [7.0, 6.5]], np.float32)
    g = np.asarray([0.9, -1.2], np.float32)
    pts = np.random.default_rng(3).uniform(0.0, 10.0, (64, 2)).astype(np.float32)
    both = np.asarray(vortex_current(pts, centres, g, 1.0))
    one = np.asarray(vortex_current(pts, centres[:1], g[:1], 1.0))
    two = np.asarray(vortex_current(pts, centres[1:], g[1:], 1.0))
    close(both, one + two, atol=1e-6)
    close(one[5], vortex_ref(np.asarray(pts[5], np.float64), [[2.0, 3.0]], [0.9], 1.0), atol=1e-5)
    none = vortex_current(pts, np.zeros((0, 2), np.float32), np.zeros((0,), np.float32), 1.0)
    assert np.asarray(none).tolist() == np.zeros((64, 2)).tolist()


def test_paper_current_hand_value():
    # Eqs. 2-3: c_x = (-|a_x| dx - |a_y| dy) / f, c_y = (-sgn(a_y) |a_x| dx - |a_y| dy) / f.
    # a = (0.5, -1.2), centre (2, 3), point (4, 2): dx = 2, dy = -1, f = 5 (> delta^2 = 1):
    # c_x = (-1 + 1.2) / 5 = 0.04;  c_y = (+1 + 1.2) / 5 = 0.44.
    c = paper_current(jnp.asarray([[4.0, 2.0]]), jnp.asarray([[2.0, 3.0]]),
                      jnp.asarray([[0.5, -1.2]]), 1.0)
    close(c[0], [0.04, 0.44], atol=1e-6)
    # a = (-0.8, 0.6), point (3, 3.5): dx = 1, dy = 0.5, f = 1.25:
    # c_x = (-0.8 - 0.3) / 1.25 = -0.88; c_y = (-0.8 - 0.3) / 1.25 = -0.88.
    c2 = paper_current(jnp.asarray([[3.0, 3.5]]), jnp.asarray([[2.0, 3.0]]),
                       jnp.asarray([[-0.8, 0.6]]), 1.0)
    close(c2[0], [-0.88, -0.88], atol=1e-6)


def test_paper_current_floor_at_centre():
    a = jnp.asarray([[1.0, 1.0]])
    centre = jnp.asarray([[5.0, 5.0]])
    # At the centre f = 0 -> delta^2: c = 0, finite. At dx = 0.5, dy = 0: f = 0.25 -> floored
    # to 1, so c = (-|a_x| 0.5, -sgn(a_y) |a_x| 0.5) / 1 = (-0.5, -0.5) (not / 0.25 = -2).
    pts = jnp.asarray([[5.0, 5.0], [5.5, 5.0], [5.0 + 1e-20, 5.0]])
    c = np.asarray(paper_current(pts, centre, a, 1.0))
    assert np.all(np.isfinite(c))
    close(c[0], [0.0, 0.0], atol=0)
    close(c[1], [-0.5, -0.5], atol=1e-6)
    # delta = 2 floors f at 4: the same point gives (-0.125, -0.125).
    c4 = np.asarray(paper_current(pts[1:2], centre, a, 2.0))
    close(c4[0], [-0.125, -0.125], atol=1e-6)


def test_current_at_dispatch():
    sc = scenario([[5, 5]], [[4.0, 2.0]], eddy_center=[[2.0, 3.0]], eddy_strength=[0.5],)
    sc = sc.replace(eddy_coef=jnp.asarray([[0.5, -1.2]], jnp.float32))
    pts = jnp.asarray([[4.0, 2.0]])
    close(current_at(pts, EnvParams(scenario=sc, current_model="paper"))[0], [0.04, 0.44],
          atol=1e-6)
    close(current_at(pts, EnvParams(scenario=sc))[0],
          vortex_ref((4.0, 2.0), [[2.0, 3.0]], [0.5], 1.0), atol=1e-6)
    with pytest.raises(ValueError):
        current_at(pts, EnvParams(scenario=sc, current_model="nope"))


def test_paper_model_moves_targets_in_step():
    # The same hand value drives a target in a step with current_model = "paper".
    sc = scenario([[9, 9]], [[4.0, 2.0]], eddy_center=[[2.0, 3.0]], eddy_strength=[0.5])
    sc = sc.replace(eddy_coef=jnp.asarray([[0.5, -1.2]], jnp.float32))
    [(_, s1, _, _, _)] = run(EnvParams(scenario=sc, current_model="paper"), [[STAY]])
    close(s1.target_pos[0], [4.04, 2.44], atol=1e-6)


# --------------------------------------------------------------------------- observation


def test_obs_dim_is_the_width_of_the_observation():
    # Hand counts: own 6 + others 4 (N_u - 1) + targets 5 N_m + current 2.
    for (n_u, n_m), width in {(1, 1): 13, (2, 1): 17, (3, 5): 41, (4, 2): 30}.items():
        assert obs_dim(n_u, n_m) == width
        sc = scenario([[1.0 + i, 1.0] for i in range(n_u)], [[1.0 + j, 8.0] for j in range(n_m)])
        obs, _ = RESET(KEY, EnvParams(scenario=sc))
        assert obs.shape == (n_u, width)


def test_observation_at_reset_paper():
    p = paper_params()
    obs, _ = RESET(KEY, p)
    obs = np.asarray(obs)
    assert obs.shape == (3, 41)
    assert np.all(np.isfinite(obs)) and np.all(np.abs(obs) <= 1.5)
    # Own position 2 pos / L - 1: (5, 1) -> (0, -0.8), (10, 3) -> (1, -0.4), (3, 6) -> (-0.4, 0.2).
    close(obs[:, 0:2], [[0.0, -0.8], [1.0, -0.4], [-0.4, 0.2]], atol=1e-6)
    close(obs[:, 2:4], np.zeros((3, 2)), atol=0)  # v = 0 at reset
    close(obs[:, 4], [1.0, 0.4, 0.4], atol=1e-6)  # power / 5
    close(obs[:, 5], [1.0, 1.0, 1.0], atol=1e-6)  # energy / 600
    # Others in index order: AUV0 sees AUV1 then AUV2; AUV2 sees AUV0 then AUV1.
    close(obs[0, 6:14], [1.0, -0.4, 0, 0, -0.4, 0.2, 0, 0], atol=1e-6)
    close(obs[2, 6:14], [0.0, -0.8, 0, 0, 1.0, -0.4, 0, 0], atol=1e-6)
    # Target 0: (5, 7) -> (0, 0.4), w 4/5, emergency 9.7894/10, not completed; same for all.
    for i in range(3):
        close(obs[i, 14:19], [0.0, 0.4, 0.8, 0.97894, 0.0], atol=1e-6)
        close(obs[i, 29:34], [0.6, 1.0, 0.6, 0.73227, 0.0], atol=1e-6)  # target 3 at (8, 10)
        close(obs[i, 34:39], [-0.6, -0.8, 0.4, 0.8405, 0.0], atol=1e-6)  # target 4 at (2, 1)
    # Current at own position (the project's four eddies), scale 1.
    centres, g = [[3, 3], [7, 7], [2, 8], [8, 2]], [1.0, -1.0, 0.8, -0.8]
    for i, pos in enumerate([(5, 1), (10, 3), (3, 6)]):
        close(obs[i, 39:41], vortex_ref(pos, centres, g, 1.0), atol=1e-5)


def test_observation_shape_small():
    sc = scenario([[1, 1], [2, 2]], [[3, 3]])
    obs, _ = RESET(KEY, EnvParams(scenario=sc))
    assert obs.shape == (2, 6 + 4 * 1 + 5 * 1 + 2)


def test_motionless_auv_is_never_closer():
    # Regression: with no current an AUV that stays does not move, so its distance to the
    # target is unchanged and r_m must be -0.5. Two compiled evaluations of the same distance
    # once differed by an ulp and gave r_m = 0 to about 5% of such AUVs.
    rng = np.random.default_rng(7)
    sc = scenario(rng.uniform(0, 10, (3, 2)).round(2), [[1.0, 1.0]], power=0.01)
    p = EnvParams(scenario=sc)
    _, s0 = RESET(KEY, p)
    stay = jnp.zeros((3,), jnp.int32)
    for _ in range(150):
        s = s0.replace(auv_pos=jnp.asarray(rng.uniform(0, 10, (3, 2)).round(2), jnp.float32),
                       target_pos=jnp.asarray(rng.uniform(0, 10, (1, 2)).round(2), jnp.float32))
        info = STEP(KEY, s, stay, p)[4]
        assert np.asarray(info["r_m"]).tolist() == [-0.5, -0.5, -0.5]


def test_reset_state_is_the_scenario_with_the_documented_dtypes():
    # The state is float32 apart from int32 counters and bool flags (docs/model.md), and one
    # step keeps every leaf's dtype and shape (a lax.scan carry must not change type).
    params = paper_params()
    sc = params.scenario
    _, s = RESET(KEY, params)
    n_u, n_m = params.num_auvs, params.num_targets
    want = {"t": (jnp.int32, ()), "auv_pos": (jnp.float32, (n_u, 2)),
            "auv_vel": (jnp.float32, (n_u, 2)), "auv_energy": (jnp.float32, (n_u,)),
            "target_pos": (jnp.float32, (n_m, 2)), "target_weight": (jnp.float32, (n_m,)),
            "completed": (jnp.bool_, (n_m,)), "done": (jnp.bool_, ()),
            "auv_return": (jnp.float32, (n_u,)), "salvages": (jnp.int32, (n_u,))}
    for name, (dtype, shape) in want.items():
        leaf = getattr(s, name)
        assert leaf.dtype == dtype and leaf.shape == shape, (name, leaf.dtype, leaf.shape)
    assert int(s.t) == 0 and not bool(s.done) and not np.asarray(s.completed).any()
    np.testing.assert_array_equal(s.auv_pos, sc.auv_pos)
    np.testing.assert_array_equal(s.auv_energy, sc.auv_energy)
    np.testing.assert_array_equal(s.target_pos, sc.target_pos)
    np.testing.assert_array_equal(s.target_weight, sc.target_weight)
    for z in (s.auv_vel, s.auv_return, s.salvages):
        np.testing.assert_array_equal(z, np.zeros_like(z))
    _, s1, _, _, _ = STEP(KEY, s, jnp.asarray([N, E, STAY]), params)
    for a, b in zip(jax.tree.leaves(s), jax.tree.leaves(s1)):
        assert a.dtype == b.dtype and a.shape == b.shape
    assert int(s1.t) == 1


def test_a_target_lighter_than_one_can_be_salvaged():
    # Weight 0.5 under an AUV of power 1 (still water): salvaged at the first step. Any
    # positive remaining weight makes a target a candidate, not a weight above 1.
    p = EnvParams(scenario=scenario([[5.0, 5.0]], [[5.0, 5.0], [9.0, 9.0]], weight=0.5))
    (_, s, _, _, info), = run(p, [[STAY]])
    np.testing.assert_array_equal(info["completed_now"], [True, False])
    assert int(s.metrics.salvaged) == 1


def test_the_step_reads_a_moving_field_at_the_episode_time():
    # Drifting eddies: at step t the AUV drifts with the field of the centres moved by
    # t dt V, as docs/currents.md has it (checked against the plain-Python eddy formula).
    from apaa_jax.env.current import MovingEddies

    sc = scenario([[4.0, 5.0]], [[9.0, 9.0]], eddy_center=[[5.0, 5.0]], eddy_strength=[1.5])
    vel = np.asarray([[0.2, -0.1]], np.float32)
    p = EnvParams(scenario=sc, current_model="moving_eddies", current=MovingEddies(
        velocity=jnp.asarray(vel)))
    _, s0 = RESET(KEY, p)
    for t in (0, 7):
        s = s0.replace(t=jnp.int32(t))
        s1 = STEP(KEY, s, jnp.asarray([STAY]), p)[1]
        centre = np.asarray([5.0, 5.0]) + t * p.dt * vel[0]
        c = vortex_ref([4.0, 5.0], [centre], [1.5], p.core_radius)
        close(s1.auv_pos[0], np.asarray([4.0, 5.0]) + p.dt * c, atol=1e-5)


def test_moving_closer_is_not_standing_still():
    # Still water: an AUV that moves NE towards a target is strictly closer, so r_m = 0 even
    # though both its coordinates changed; one that stays gets the penalty.
    p = EnvParams(scenario=scenario([[1.0, 1.0], [8.0, 1.0]], [[5.0, 5.0]], power=0.01))
    (_, _, _, _, info), = run(p, [[NE, STAY]])
    np.testing.assert_array_equal(info["r_m"], [0.0, -p.move_penalty])


def test_a_target_drifting_closer_to_a_pinned_auv_is_closer():
    # An AUV pinned in the corner (0, 0) by a current pushing it south (clipped: it does not
    # move) and a target the current carries towards it: the AUV is strictly closer, r_m = 0.
    # Only a step in which neither the AUV nor any open target moved is "standing still".
    sc = scenario([[0.0, 0.0]], [[3.0, 1.0]], power=0.01, eddy_center=[[5.0, 0.0]],
                  eddy_strength=[-2.0])
    p = EnvParams(scenario=sc)
    _, s0 = RESET(KEY, p)
    (_, s1, _, _, info), = run(p, [[STAY]])
    np.testing.assert_array_equal(s1.auv_pos, s0.auv_pos)  # pinned
    before = np.linalg.norm(np.asarray(s0.target_pos[0]))
    after = np.linalg.norm(np.asarray(s1.target_pos[0]))
    assert after < before  # the target drifted closer
    np.testing.assert_array_equal(info["r_m"], [0.0])
