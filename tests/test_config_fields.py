"""Every :class:`~apaa_jax.training.config.TrainConfig` field that reaches a compiled
function of ``make_train`` changes its result when set away from its default.

A field dropped anywhere between the config and the function that reads it (``make_ddqn``,
``make_ppo``, ``config.amendment``, ``Train.collect``, ``agent.learn``) leaves the default in
place, and these tests see the default's result. The learners are compared on one shared
batch of episodes; the amendment on one shared list of episodes. Where the effect has a
simple closed form (a shape, a counter, an exploration rate) the expected value is stated.

Fields of the attention trainer (``network``, ``interface``, ``sizes``, ``rollout_steps``,
``attention_*``, ``imitation_*``, ``reward_*``, ``eval_scenarios``, ``learn_iterations``) and the
host loop (``eval_every``, ``iters_per_call``, ``keep_checkpoints``, ``log``) never reach
``make_train``'s programs and are not covered here.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from apaa_jax.amendment.state import init_amendment, observe_episodes
from apaa_jax.env import EnvParams, make_scenario
from apaa_jax.env.observation import AgentView, obs_dim
from apaa_jax.training.agents import make_agent
from apaa_jax.training.config import SHORT_NAMES, TrainConfig
from apaa_jax.training.make_train import make_train, seed_keys
from tests.trees import CROSS_PROGRAM_ATOL, CROSS_PROGRAM_RTOL, trees_close


def section_names(section: str) -> set:
    """The short names of a config section's fields."""
    return {name for name, (sec, _) in SHORT_NAMES.items() if sec == section}


pytestmark = pytest.mark.xdist_group("config_fields")  # one worker builds the module's shared fixtures

N_U, N_M, E, T = 2, 2, 2, 12
KEY = jax.random.PRNGKey(7)
BASE = TrainConfig(algo="ddqn", episodes=4, num_envs=E, hidden=8, layers=1, batch_size=8,
                   buffer_size=64, updates_per_round=2, target_period=50, eps0=0.6,
                   eps_decay=0.9, lr=1e-2, ppo_epochs=2, ppo_minibatches=2)


def _params():
    sc = make_scenario(auv_pos=[[3, 3], [7, 7]], auv_speed=[1, 1], auv_power=[3, 3],
                       auv_energy=[600, 600], target_pos=[[3, 5], [7, 5]], target_weight=[2, 2],
                       target_emergency=[3, 8], eddy_center=[[5.0, 5.0]], eddy_strength=[0.5])
    return EnvParams(scenario=sc, max_steps=T)


PARAMS = _params()
OBS_DIM = obs_dim(N_U, N_M)


def cfg(**kw) -> TrainConfig:
    return dataclasses.replace(BASE, **kw)


def leaves(tree):
    return [np.asarray(x) for x in jax.tree.leaves(tree)]


def same(a, b) -> bool:
    """Bit for bit: for a copy of the same arrays (the target network)."""
    la, lb = leaves(a), leaves(b)
    return len(la) == len(lb) and all(x.shape == y.shape and np.array_equal(x, y)
                                      for x, y in zip(la, lb))


def differ(a, b) -> bool:
    """Not within the cross-program tolerance (tests/trees.py). A config with a field changed
    compiles to another program, whose floats may differ from the base's in the last bits
    even where the field is dropped; a field that reaches the program must move the result
    by more than that."""
    return not trees_close(a, b)


@pytest.fixture(scope="module")
def batch():
    """One iteration's episodes (E = 2, 12 steps) of the base config at eps = 0.6."""
    train = make_train(BASE, PARAMS)
    rs = train.init(KEY)
    return jax.jit(train.collect)(rs.agent, jax.random.PRNGKey(1), rs.episodes)


def learned(config, batch):
    agent = make_agent(config, OBS_DIM, 17, N_U, N_M)
    state = agent.init(KEY)
    return agent, state, jax.jit(agent.learn)(state, jax.random.PRNGKey(2), batch)


@pytest.fixture(scope="module")
def base_ddqn(batch):
    return learned(BASE, batch)


@pytest.fixture(scope="module")
def base_per(batch):
    return learned(cfg(algo="per"), batch)


@pytest.fixture(scope="module")
def base_ppo(batch):
    return learned(cfg(algo="ppo"), batch)


# ------------------------------------------------------------------ the collect loop


@pytest.fixture(scope="module")
def variant_batch():
    """The collection of a config with a non-default gamma and random scenarios: each has
    its own visible effect (the discounts, the scenarios played)."""
    train = make_train(cfg(gamma=0.7, random_scenarios=True), PARAMS)
    rs = train.init(KEY)
    return jax.jit(train.collect)(rs.agent, jax.random.PRNGKey(1), rs.episodes)


def test_gamma_reaches_the_transitions(batch, variant_batch):
    # discount = gamma on every step but a terminating one (0).
    d = np.asarray(variant_batch.transitions.discount)[np.asarray(variant_batch.valid)]
    d0 = np.asarray(batch.transitions.discount)[np.asarray(batch.valid)]
    np.testing.assert_allclose(d0[d0 > 0], 0.99, rtol=1e-6)
    np.testing.assert_allclose(d[d > 0], 0.7, rtol=1e-6)
    assert (d > 0).sum() >= 10


def test_random_scenarios_draws_a_scenario_per_episode(batch, variant_batch):
    assert batch.scenario_key is None
    keys = np.asarray(variant_batch.scenario_key)
    assert keys.shape == (E, 2) and not np.array_equal(keys[0], keys[1])
    # The episodes start from the drawn scenarios, not the run scenario.
    first = np.asarray(variant_batch.transitions.obs[:, 0, :, 0:2])  # own position at step 0
    run = 2.0 * np.asarray(PARAMS.scenario.auv_pos) / 10.0 - 1.0
    np.testing.assert_allclose(np.asarray(batch.transitions.obs[0, 0, :, 0:2]), run, atol=1e-6)
    assert not np.allclose(first[0], run) and not np.allclose(first[0], first[1])


def test_seed_fields_reach_the_seed_keys():
    base = np.asarray(seed_keys(TrainConfig(num_seeds=3)))
    assert base.shape == (3, 2)
    assert not np.array_equal(np.asarray(seed_keys(TrainConfig(num_seeds=3, seed=1))), base)
    shifted = np.asarray(seed_keys(TrainConfig(num_seeds=2, seed_offset=1)))
    np.testing.assert_array_equal(shifted, base[1:])


# ------------------------------------------------------------------ DDQN and PER


def learned_init(config):
    agent = make_agent(config, OBS_DIM, 17, N_U, N_M)
    return agent, agent.init(KEY), None


def test_network_shape_fields(base_ddqn):
    _, s0, _ = base_ddqn
    kernels = [x.shape for x in jax.tree.leaves(s0.params) if x.ndim == 2]
    assert kernels == [(OBS_DIM, 8), (8, 17)]
    _, s1, _ = learned_init(cfg(hidden=16, layers=2))
    kernels = [x.shape for x in jax.tree.leaves(s1.params) if x.ndim == 2]
    assert kernels == [(OBS_DIM, 16), (16, 16), (16, 17)]
    # The PPO actor-critic takes its widths from the same fields.
    _, p0, _ = learned_init(cfg(algo="ppo"))
    _, p1, _ = learned_init(cfg(algo="ppo", hidden=16, layers=2))
    k0 = sorted(x.shape for x in jax.tree.leaves(p0.params) if x.ndim == 2)
    k1 = sorted(x.shape for x in jax.tree.leaves(p1.params) if x.ndim == 2)
    assert (OBS_DIM, 8) in k0 and (OBS_DIM, 16) in k1 and (16, 16) in k1 and (16, 16) not in k0


def test_buffer_size_and_eps0_reach_the_initial_state(base_ddqn):
    _, s0, _ = base_ddqn
    assert s0.buffer.data.obs.shape[0] == 64 and float(s0.epsilon) == pytest.approx(0.6)
    _, s1, _ = learned_init(cfg(buffer_size=96, eps0=0.3))
    assert s1.buffer.data.obs.shape[0] == 96 and float(s1.epsilon) == pytest.approx(0.3)


def test_round_counts_and_exploration_decay(base_ddqn, batch):
    # E / L = 2 rounds of G = 2 updates; eps <- 0.9 eps after each round.
    _, _, s = base_ddqn
    assert int(s.updates) == 4
    assert float(s.epsilon) == pytest.approx(0.6 * 0.9**2)
    # L = 2: one round of G = 3 updates; eps = max(0.58, 0.6 * 0.9).
    _, _, s = learned(cfg(train_every=2, updates_per_round=3, eps_min=0.58), batch)
    assert int(s.updates) == 3 and float(s.epsilon) == pytest.approx(0.58)


def test_target_period_and_eps_decay(base_ddqn, batch):
    _, s0, s = base_ddqn
    # Exact: the target network is a copy of the initial one, never updated.
    assert same(s.target_params, s0.params)  # period 50 > 4 updates: never copied
    _, _, s = learned(cfg(target_period=2, eps_decay=0.5), batch)
    assert same(s.target_params, s.params)  # copied after update 4
    assert float(s.epsilon) == pytest.approx(0.6 * 0.25)


@pytest.mark.parametrize(("field", "value"), [("lr", 3e-2), ("l2", 0.5), ("batch_size", 5)])
def test_ddqn_fields_change_the_learned_network(base_ddqn, batch, field, value):
    # (gamma reaches the learner through the transitions' discounts, above.)
    _, _, s = base_ddqn
    _, _, s1 = learned(cfg(**{field: value}), batch)
    assert differ(s1.params, s.params), field


# episodes sets the run's total updates, over which beta anneals from beta0 to beta1.
PER_VALUES = {"per_alpha": 0.2, "per_beta0": 0.9, "per_beta1": 0.5, "per_eps": 0.5,
              "per_beta_episodes": 40, "episodes": 40}


def test_every_per_field_is_covered():
    assert section_names("per") <= set(PER_VALUES)


@pytest.mark.parametrize("field", list(PER_VALUES))
def test_per_fields_change_the_learned_network(base_per, batch, field):
    _, _, s = base_per
    _, _, s1 = learned(cfg(algo="per", **{field: PER_VALUES[field]}), batch)
    assert differ(s1.params, s.params) or differ(s1.buffer, s.buffer), field


# ------------------------------------------------------------------ PPO


PPO_VALUES = {"ppo_lambda": 0.5, "ppo_clip": 0.05, "ppo_epochs": 1, "ppo_minibatches": 1,
              "ppo_ent_coef": 0.5, "ppo_vf_coef": 2.0, "ppo_max_grad_norm": 50.0, "lr": 3e-2}


def test_every_ppo_field_is_covered():
    assert section_names("ppo") <= set(PPO_VALUES)


@pytest.mark.parametrize("field", list(PPO_VALUES))
def test_ppo_fields_change_the_learned_network(base_ppo, batch, field):
    _, _, s = base_ppo
    _, _, s1 = learned(cfg(algo="ppo", **{field: PPO_VALUES[field]}), batch)
    assert differ(s1.params, s.params), field


# ------------------------------------------------------------------ the amendment


def _episodes(n=18):
    """``n`` episodes of 2 AUVs and 2 targets: varied task sequences, team rewards and
    subtask rewards; the last two score below every other, so once the 15-row TSM is full
    they do not enter it (the momentum then decays by w2)."""
    rng = np.random.default_rng(0)
    seqs = rng.integers(-1, N_M, (n, N_U, N_M)).astype(np.int32)
    tcr = rng.uniform(-20.0, 40.0, n).astype(np.float32)
    tcr[-2:] = [-100.0, -90.0]
    sr = rng.uniform(-30.0, 30.0, (n, N_U, N_M)).astype(np.float32)
    return jnp.asarray(seqs), jnp.asarray(tcr), jnp.asarray(sr)


@functools.cache
def amended(config):
    acfg = config.amendment
    run = jax.jit(lambda s, q, t, r: observe_episodes(acfg, s, q, t, r))
    return run(init_amendment(acfg, N_U, N_M), *_episodes())


@pytest.fixture(scope="module")
def base_amend():
    return amended(cfg(algo="apaa"))


AMEND_VALUES = {"tsm_size": 4, "eta": 0.4, "w2": 0.3, "w3": 0.2, "apaa_terms": "tcr+sr",
                "apam_renormalize": False, "entropy_clip": 0.05}


@pytest.mark.parametrize("field", list(AMEND_VALUES))
def test_amendment_fields_change_the_amendment_state(base_amend, field):
    s1 = amended(cfg(algo="apaa", **{field: AMEND_VALUES[field]}))
    assert differ(s1, base_amend), field


def test_amendment_field_effects(base_amend):
    assert base_amend.tsm.seq.shape[0] == 15 and int(base_amend.changes) == 16
    assert amended(cfg(algo="apaa", tsm_size=4)).tsm.seq.shape[0] == 4
    # entropy_clip bounds the exponent of w_e: every w_e in [e^-c, e^c].
    w_e = np.asarray(amended(cfg(algo="apaa", entropy_clip=0.05)).tsm.w_e)
    assert np.all(w_e >= np.exp(-0.05) - 1e-6) and np.all(w_e <= np.exp(0.05) + 1e-6)
    assert np.max(np.abs(np.log(np.asarray(base_amend.tsm.w_e)))) > 0.05


def test_every_amendment_field_is_covered():
    # The act-side fields are checked by the distribution test below.
    assert section_names("amendment") == set(AMEND_VALUES) | {"amend_after", "apaa_momentum",
                                                            "apaa_key", "tsm_unique"}


def test_tsm_unique_reaches_the_tsm():
    # The fixture's episodes never repeat a sequence; here episode 2 repeats episode 0.
    seqs, tcr, sr = _episodes(3)
    seqs = seqs.at[2].set(seqs[0])
    states = {}
    for unique in (False, True):
        acfg = cfg(algo="apaa", tsm_unique=unique).amendment
        run = jax.jit(lambda s, q, t, r, a=acfg: observe_episodes(a, s, q, t, r))
        states[unique] = run(init_amendment(acfg, N_U, N_M), seqs, tcr, sr)
    assert int(states[False].changes) == 3 and int(states[True].changes) == 2
    assert int(states[True].tsm.filled.sum()) == 2


def _distribution(config, episode):
    agent = make_agent(config, OBS_DIM, 17, N_U, N_M)
    state = agent.init(KEY)
    # An APAM that sends each AUV's first subtask to target 1, and a momentum toward 0.
    apam = jnp.asarray([[[0.1, 0.5], [0.9, 0.5]]] * N_U, jnp.float32)
    d = jnp.asarray([[[0.8, 0.0], [-0.8, 0.0]]] * N_U, jnp.float32)
    state = state.replace(amend=state.amend.replace(apam=apam, momentum=d))
    view = AgentView(obs=jnp.zeros((N_U, OBS_DIM)), auv_pos=jnp.asarray([[5.0, 5.0], [5.0, 5.0]]),
                     target_pos=jnp.asarray([[5.0, 8.0], [8.0, 5.0]]),
                     target_open=jnp.asarray([True, True]), salvages=jnp.zeros((N_U,), jnp.int32))
    fn = jax.jit(lambda s, v, e: agent.distribution(s, v, e, params=PARAMS))
    return np.asarray(fn(state, view, jnp.asarray(episode, jnp.int32)))


def test_act_side_amendment_fields():
    base = cfg(algo="apaa", amend_after=2)
    plain = _distribution(cfg(algo="apaa"), 3)  # default M = 50: episode 3 not amended
    odd = _distribution(base, 3)
    assert not np.allclose(odd, plain)  # amend_after reaches the action choice
    even = _distribution(base, 4)
    assert not np.allclose(even, odd)  # momentum added in even episodes
    no_momentum = _distribution(cfg(algo="apaa", amend_after=2, apaa_momentum=False), 4)
    # Two programs (momentum on and off, episodes 4 and 3): equal to the cross-program
    # tolerance.
    np.testing.assert_allclose(no_momentum, odd, rtol=CROSS_PROGRAM_RTOL, atol=CROSS_PROGRAM_ATOL)
    # Keyed by emergency (3, 8): target 1 is rank 0, so the APAM's rows swap targets.
    keyed = _distribution(cfg(algo="apaa", amend_after=2, apaa_key="emergency"), 3)
    assert not np.allclose(keyed, odd)
