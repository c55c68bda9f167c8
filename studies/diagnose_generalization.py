"""Why do learners trained on random scenarios end up staying put? Measure it.

    python studies/diagnose_generalization.py                # defaults: 2000 episodes, 200
    python studies/diagnose_generalization.py --episodes 300 --scenarios 50   # smoke run

Everything runs on the same ``--scenarios`` held-out random 3-AUV, 5-target scenarios
(``heldout_keys`` / ``scenario_batch`` around ``random_params(PRNGKey(0))``):

1. **Reward terms by policy.** For ``random``, ``stay`` (every action 0), ``heading``,
   ``greedy``, ``coalition`` and two epsilon-greedy mixtures (what an exploring learner's
   behaviour policy plays), the per-AUV per-episode sums of ``r_e``, ``r_m``, ``r_o``,
   ``r_c`` and their total, the discounted return (``gamma`` 0.99), salvage rate, steps, the
   action histogram, and the mean one-step reward by action class (stay / full / slow speed).
2. **Trained learners.** DDQN and PPO trained ``--episodes`` episodes on random scenarios
   (``TrainConfig(random_scenarios=True)``, one seed, ``make_train`` + ``jit``): the epsilon
   schedule, the training curve, the greedy policy's action histogram and reward terms, the
   DDQN Q-values at the initial states against the realised discounted return, and PPO's
   action distribution (entropy, probability of stay) and value at the initial states.

Writes ``--out`` (JSON) and prints a compact table.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from apaa_jax.env import random_params, reset, step
from apaa_jax.env.actions import NUM_ACTIONS
from apaa_jax.env.observation import observe, observe_view
from apaa_jax.named_policies import POLICIES
from apaa_jax.play.evaluation import agent_policy, heldout_keys, scenario_batch
from apaa_jax.training.config import TrainConfig
from apaa_jax.training.make_train import make_train, seed_keys

TERMS = ("r_e", "r_m", "r_o", "r_c")
GAMMA = 0.99
CLASSES = ("stay", "full", "slow")
"""Action classes: 0; 1..8 (full speed); 9..16 (``slow_fraction`` of full speed)."""


# --------------------------------------------------------------------------- rollouts


def stay_policy(key, state, params):
    """Every AUV takes action 0 (no propulsion, drift only)."""
    del key, params
    return jnp.zeros((state.auv_pos.shape[0],), jnp.int32)


def eps_mix(policy, eps: float):
    """``policy`` with each AUV's action replaced by a uniform one with probability ``eps``
    (the behaviour policy of an epsilon-greedy learner whose greedy policy is ``policy``)."""

    def mixed(key, state, params):
        k_pol, k_exp, k_act = jax.random.split(key, 3)
        n = state.auv_pos.shape[0]
        base = policy(k_pol, state, params)
        explore = jax.random.uniform(k_exp, (n,)) < eps
        rand = jax.random.randint(k_act, (n,), 0, NUM_ACTIONS, jnp.int32)
        return jnp.where(explore, rand, base)

    return mixed


def rollout_terms(key, params, policy):
    """One episode of ``policy`` as a ``lax.scan`` that also records the reward terms.

    Returns ``(state0, final, traj)`` with ``traj`` a dict of ``(T, N_u)`` arrays
    ``r_e, r_m, r_o, r_c, reward, action`` and ``(T,)`` ``valid`` (0 after done).
    """
    _, state0 = reset(key, params)

    def body(state, k):
        actions = policy(k, state, params)
        # As in training.rollout: keep the policy's arithmetic out of the step's fusions.
        state_b, actions = jax.lax.optimization_barrier((state, actions))
        _, nxt, rew, _, info = step(None, state_b, actions, params)
        # r_c is one team value per step (every AUV receives it): broadcast to (N_u,).
        rec = {t: jnp.broadcast_to(info[t], rew.shape) for t in TERMS}
        rec.update(reward=rew, action=actions, valid=info["valid"])
        return nxt, rec

    final, traj = jax.lax.scan(body, state0, jax.random.split(key, params.max_steps))
    return state0, final, traj


def episode_summary(key, params, policy):
    """Per-scenario statistics of one episode (everything averaged over the AUVs)."""
    _, final, tr = rollout_terms(key, params, policy)
    n_m = params.scenario.target_pos.shape[0]
    valid = tr["valid"].astype(jnp.float32)[:, None]  # (T, 1)
    out = {t: jnp.mean(jnp.sum(tr[t], axis=0)) for t in TERMS}
    out["total"] = jnp.mean(jnp.sum(tr["reward"], axis=0))
    disc = GAMMA ** jnp.arange(tr["reward"].shape[0], dtype=jnp.float32)
    out["discounted"] = jnp.mean(jnp.sum(disc[:, None] * tr["reward"], axis=0))
    out["salvage_rate"] = final.metrics.salvaged.astype(jnp.float32) / n_m
    out["steps"] = jnp.sum(tr["valid"].astype(jnp.float32))
    out["energy_used"] = final.metrics.energy_used
    out["collisions"] = final.metrics.collisions.astype(jnp.float32)
    onehot = (tr["action"][..., None] == jnp.arange(NUM_ACTIONS)).astype(jnp.float32)
    out["action_counts"] = jnp.sum(onehot * valid[..., None], axis=(0, 1))  # (17,)
    # One-step reward by action class: sums and counts over valid (step, AUV) entries.
    a = tr["action"]
    cls = jnp.stack([a == 0, (a >= 1) & (a <= 8), a >= 9], axis=-1).astype(jnp.float32)
    cls = cls * valid[..., None]  # (T, N_u, 3)
    out["class_count"] = jnp.sum(cls, axis=(0, 1))
    for name in (*TERMS, "reward"):
        out[f"class_sum_{name}"] = jnp.sum(cls * tr[name][..., None], axis=(0, 1))
    shaping = tr["r_e"] + tr["r_m"] + tr["r_o"]
    out["class_sum_shaping"] = jnp.sum(cls * shaping[..., None], axis=(0, 1))
    return out


def evaluate_policy(policy, params_batch, keys):
    """:func:`episode_summary` vmapped over scenarios, jitted; returns host arrays."""
    fn = jax.jit(jax.vmap(lambda k, p: episode_summary(k, p, policy)))
    return jax.tree.map(np.asarray, fn(keys, params_batch))


def ci95(x) -> float:
    x = np.asarray(x, np.float64)
    return float(1.96 * x.std(ddof=1) / math.sqrt(len(x))) if len(x) > 1 else 0.0


def reduce_summary(s: dict) -> dict:
    """Means over scenarios (with a 95 % CI for the returns), histogram, per-class means."""
    out = {k: float(np.mean(s[k])) for k in (*TERMS, "total", "discounted", "salvage_rate",
                                             "steps", "energy_used", "collisions")}
    out["total_ci95"] = ci95(s["total"])
    out["discounted_ci95"] = ci95(s["discounted"])
    out["shaping"] = out["r_e"] + out["r_m"] + out["r_o"]
    counts = s["action_counts"].sum(axis=0)
    hist = counts / max(counts.sum(), 1.0)
    out["action_hist"] = [round(float(h), 5) for h in hist]
    out["stay_fraction"] = float(hist[0])
    n = s["class_count"].sum(axis=0)
    per_class = {}
    for i, c in enumerate(CLASSES):
        entry = {"fraction": float(n[i] / max(n.sum(), 1.0))}
        for name in (*TERMS, "shaping", "reward"):
            tot = s[f"class_sum_{name}"].sum(axis=0)[i]
            entry[name] = float(tot / n[i]) if n[i] > 0 else None
        per_class[c] = entry
    out["per_step_by_action_class"] = per_class
    return out


# --------------------------------------------------------------------------- learners


def train_learner(algo: str, episodes: int, template, seed: int = 0):
    """One seed of ``algo`` on random scenarios; returns (train, agent_state, info dict)."""
    config = TrainConfig(algo=algo, episodes=episodes, random_scenarios=True, seed=seed)
    train = make_train(config, template)
    rs = train.init(seed_keys(config)[0])
    fn = jax.jit(lambda r: train.chunk(r, config.iterations))
    t0 = time.perf_counter()
    compiled = fn.lower(rs).compile()
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    rs, out = compiled(rs)
    jax.block_until_ready(out)
    run_s = time.perf_counter() - t0
    m = jax.tree.map(lambda x: np.asarray(x).reshape(-1), out["metrics"])
    eps = np.asarray(out["epsilon"]).reshape(-1)
    n_u, n_m = template.num_auvs, template.num_targets
    window = max(1, episodes // 8)
    curve = []
    for lo in range(0, episodes, window):
        sl = slice(lo, min(lo + window, episodes))
        curve.append({
            "episodes": [lo + 1, sl.stop],
            "epsilon": float(eps[sl].mean()),
            "return_per_auv": float(m.tcr[sl].mean() / n_u),
            "salvage_rate": float(m.salvaged[sl].mean() / n_m),
            "energy_used": float(m.energy_used[sl].mean()),
            "steps": float(m.time[sl].mean() / float(template.dt)),
        })
    info = {"config": {"algo": algo, "episodes": episodes, "random_scenarios": True,
                       "seed": seed, "gamma": config.gamma, "eps0": config.dqn.eps0,
                       "eps_decay": config.dqn.eps_decay},
            "compile_s": compile_s, "train_s": run_s, "training_curve": curve}
    if algo != "ppo":
        info["epsilon_schedule"] = epsilon_schedule(eps, config.dqn.eps0, config.dqn.eps_decay,
                                                    episodes)
    return train, rs.agent, info


def first_below(eps, thr):
    idx = np.nonzero(eps < thr)[0]
    return int(idx[0]) + 1 if len(idx) else None


def epsilon_schedule(eps_trace, eps0: float, decay: float, episodes: int) -> dict:
    """Episode (1-based) whose behaviour policy first uses ``eps`` below 0.05 / 0.01: from the
    recorded trace and from ``eps0 * decay^(n-1)`` (one round per episode at E = 1)."""
    out = {"eps_final": float(eps_trace[-1])}
    for thr in (0.05, 0.01):
        n = math.floor(math.log(thr / eps0) / math.log(decay)) + 2
        rec = first_below(eps_trace, thr)
        out[f"below_{thr}"] = {
            "episode_recorded": rec,
            "episode_formula": n,
            "fraction_of_run_after": None if rec is None else (episodes - rec + 1) / episodes,
        }
    return out


def initial_obs(params_batch):
    return jax.vmap(lambda p: observe(reset(None, p)[1], p))(params_batch)  # (B, N_u, D)


def ddqn_q_stats(train, agent_state, params_batch, greedy_disc) -> dict:
    """Q at the initial states against the greedy policy's realised discounted return."""
    q = np.asarray(jax.jit(lambda o: train.agent.learner.q_values(agent_state.params, o))(
        initial_obs(params_batch)))  # (B, N_u, 17)
    qmax = q.max(-1)
    best_move = q[..., 1:].max(-1)
    return {
        "mean_max_q": float(qmax.mean()),
        "mean_q_stay": float(q[..., 0].mean()),
        "mean_q_move": float(q[..., 1:].mean()),
        "mean_q_best_move": float(best_move.mean()),
        "mean_q_stay_minus_best_move": float((q[..., 0] - best_move).mean()),
        "argmax_is_stay_fraction": float((q.argmax(-1) == 0).mean()),
        "greedy_discounted_return": float(np.mean(greedy_disc)),
        "overestimate_max_q_minus_return": float(qmax.mean() - np.mean(greedy_disc)),
    }


def ppo_stats(train, agent_state, params_batch, greedy_disc, sample_disc) -> dict:
    logits, value = jax.jit(lambda o: train.agent.learner.apply(agent_state.params, o))(
        initial_obs(params_batch))
    logp = np.asarray(jax.nn.log_softmax(logits, axis=-1), np.float64)
    p = np.exp(logp)
    ent = -(p * logp).sum(-1)
    return {
        "mean_entropy_nats": float(ent.mean()),
        "max_entropy_nats": math.log(NUM_ACTIONS),
        "mean_p_stay": float(p[..., 0].mean()),
        "min_p_stay": float(p[..., 0].min()),
        "mean_p_max": float(p.max(-1).mean()),
        "argmax_is_stay_fraction": float((p.argmax(-1) == 0).mean()),
        "mean_value": float(np.asarray(value).mean()),
        "sampled_policy_discounted_return": float(np.mean(sample_disc)),
        "greedy_discounted_return": float(np.mean(greedy_disc)),
    }


# --------------------------------------------------------------------------- main


def print_table(rows: dict) -> None:
    head = (f"{'policy':<20}{'r_e':>8}{'r_m':>8}{'r_o':>7}{'r_c':>8}{'total':>8}{'disc':>8}"
            f"{'salv':>6}{'steps':>6}{'stay':>6}")
    print(head)
    print("-" * len(head))
    for name, r in rows.items():
        print(f"{name:<20}{r['r_e']:8.2f}{r['r_m']:8.2f}{r['r_o']:7.2f}{r['r_c']:8.2f}"
              f"{r['total']:8.2f}{r['discounted']:8.2f}{r['salvage_rate']:6.3f}"
              f"{r['steps']:6.1f}{r['stay_fraction']:6.2f}")


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=2000, help="training episodes per learner")
    ap.add_argument("--scenarios", type=int, default=200, help="held-out random scenarios")
    ap.add_argument("--out", default="docs/generalization/diagnosis.json")
    ap.add_argument("--seed", type=int, default=0, help="training seed")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()

    template = random_params(jax.random.PRNGKey(0))
    params_batch = scenario_batch(template, heldout_keys(args.scenarios))
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(1), i))(
        jnp.arange(args.scenarios))

    # 1. Fixed policies.
    policies = {
        "stay": stay_policy,
        "random": POLICIES["random"],
        "heading": POLICIES["heading"],
        "greedy": POLICIES["greedy"],
        "coalition": POLICIES["coalition"],
        "stay+eps0.8": eps_mix(stay_policy, 0.8),
        "coalition+eps0.8": eps_mix(POLICIES["coalition"], 0.8),
        "coalition+eps0.05": eps_mix(POLICIES["coalition"], 0.05),
    }
    rows, raw_disc = {}, {}
    t0 = time.perf_counter()
    for name, pol in policies.items():
        s = evaluate_policy(pol, params_batch, keys)
        rows[name] = reduce_summary(s)
        raw_disc[name] = s["discounted"]
    policies_s = time.perf_counter() - t0

    # 2. Learners.
    learners = {}
    for algo in ("ddqn", "ppo"):
        train, agent_state, info = train_learner(algo, args.episodes, template, args.seed)
        greedy = agent_policy(train.agent, agent_state)
        s = evaluate_policy(greedy, params_batch, keys)
        info["greedy"] = reduce_summary(s)
        rows[f"{algo} (greedy)"] = info["greedy"]
        if algo == "ddqn":
            info["q_at_initial_states"] = ddqn_q_stats(train, agent_state, params_batch,
                                                       s["discounted"])
        else:
            def sampled(key, state, params, _train=train, _st=agent_state):
                return _train.agent.act(_st, key, observe_view(state, params), 0)

            s2 = evaluate_policy(sampled, params_batch, keys)
            info["sampled"] = reduce_summary(s2)
            rows["ppo (sampled)"] = info["sampled"]
            info["policy_at_initial_states"] = ppo_stats(train, agent_state, params_batch,
                                                         s["discounted"], s2["discounted"])
        learners[algo] = info

    # Paired differences of the per-scenario discounted return against "stay".
    paired = {}
    for name in ("random", "coalition", "stay+eps0.8", "coalition+eps0.8"):
        d = raw_disc[name] - raw_disc["stay"]
        paired[name] = {"mean": float(d.mean()), "ci95": ci95(d),
                        "fraction_of_scenarios_above_stay": float((d > 0).mean())}

    p = template
    vmax_term = -float(p.energy_reward_coef)
    result = {
        "command": "python studies/diagnose_generalization.py --episodes "
                   f"{args.episodes} --scenarios {args.scenarios}",
        "scenarios": args.scenarios,
        "template": "random_params(PRNGKey(0)): 3 AUVs, 5 targets, 4 eddies, max_steps "
                    f"{p.max_steps}",
        "reward_constants": {
            "r_e_full_speed": vmax_term,
            "r_e_slow": vmax_term * float(p.slow_fraction) ** 3,
            "r_m_not_closer": -float(p.move_penalty),
            "r_o_collision": -float(p.collision_penalty),
            "stay_forever_value_bootstrapped": -float(p.move_penalty) / (1 - GAMMA),
            "stay_100_steps_discounted": -float(p.move_penalty) * (1 - GAMMA ** p.max_steps)
            / (1 - GAMMA),
        },
        "units": "reward terms: mean over scenarios and AUVs of the per-episode sum; "
                 "discounted: sum_t 0.99^t r_t from the initial state, per AUV",
        "policies": {k: v for k, v in rows.items() if k in policies},
        "discounted_minus_stay": paired,
        "learners": learners,
        "timing_s": {"policies": policies_s, "total": time.perf_counter() - t_start},
        "platform": {"jax": jax.__version__, "backend": jax.default_backend()},
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))

    print(f"{args.scenarios} held-out random 3x5 scenarios; per-AUV per-episode sums "
          "(disc = discounted return, gamma 0.99)")
    print_table(rows)
    print("\nmean one-step reward by action class (shaping = r_e + r_m + r_o; reward adds r_c)")
    for name in ("random", "stay+eps0.8", "coalition+eps0.8", "coalition"):
        pc = rows[name]["per_step_by_action_class"]
        cells = [f"{c} {pc[c]['fraction']:.2f}: {pc[c]['shaping']:6.3f} / {pc[c]['reward']:6.3f}"
                 for c in CLASSES if pc[c]["shaping"] is not None]
        print(f"  {name:<18}" + "   ".join(cells))
    for algo, info in learners.items():
        print(f"\n{algo}: train {info['train_s']:.1f} s (+ compile {info['compile_s']:.1f} s)")
        if "epsilon_schedule" in info:
            es = info["epsilon_schedule"]
            print(f"  eps < 0.05 from episode {es['below_0.05']['episode_recorded']}, "
                  f"< 0.01 from {es['below_0.01']['episode_recorded']}")
        for c in info["training_curve"]:
            print(f"  ep {c['episodes'][0]:>5}-{c['episodes'][1]:<5} eps {c['epsilon']:.3f} "
                  f"return {c['return_per_auv']:7.2f} salvage {c['salvage_rate']:.3f} "
                  f"energy {c['energy_used']:6.1f}")
        extra = info.get("q_at_initial_states") or info.get("policy_at_initial_states")
        print("  " + ", ".join(f"{k} {v:.3f}" for k, v in extra.items()))
    print(f"\nwrote {out} in {result['timing_s']['total']:.1f} s")
    return result


if __name__ == "__main__":
    main()
