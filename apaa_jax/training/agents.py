"""Learners adapted to the shared training loop.

An agent is a small set of pure functions that :func:`apaa_jax.training.make_train.make_train`
plugs into one loop:

- ``init(key) -> agent_state``
- ``act(agent_state, key, view, episode, params) -> actions``: one environment, ``view`` its
  :class:`~apaa_jax.env.observation.AgentView` (the observations and the few state fields
  the amendment reads, never the whole state), ``episode`` the 1-based number of the episode
  being played (docs/training.md), ``params`` its :class:`~apaa_jax.env.params.EnvParams`
  (the rank-keyed amendment reads the targets' ranks).
- ``draw(key, num_auvs)`` and ``act_drawn(agent_state, draw, view, episode, params)``: ``act``
  in two parts, ``act(s, key, ...) == act_drawn(s, draw(key, n), ...)``. ``draw`` depends on
  the key alone, so the loop draws every step's numbers in one batch before the step loop:
  on CPU each random draw is a small loop of its own, and a draw per step cost more than the
  environment step.
- ``learn(agent_state, key, batch: EpisodeBatch) -> agent_state``: after the ``E`` episodes.
- ``greedy(agent_state, view, params=None) -> actions``: evaluation policy (``eps = 0``).
- ``epsilon(agent_state) -> scalar``: for logging.
- ``records_tasks``: the loop keeps each episode's task sequences
  (:class:`~apaa_jax.amendment.sequences.TaskSequences`) from what ``step`` reports, for the
  amendment (APAA only).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from apaa_jax.amendment.action import amended_distributions
from apaa_jax.amendment.apam import apam_for_episode
from apaa_jax.amendment.config import AmendmentConfig
from apaa_jax.amendment.keys import apam_by_target, sequences_to_ranks, target_ranks
from apaa_jax.amendment.sequences import TaskSequences
from apaa_jax.amendment.state import AmendmentState, init_amendment, observe_episodes
from apaa_jax.env.observation import AgentView
from apaa_jax.learners import replay_buffer as rb
from apaa_jax.learners.ddqn import DDQN, DQNState, make_ddqn
from apaa_jax.learners.ppo import PPO, PPOState, make_ppo
from apaa_jax.training.config import ALGOS


@struct.dataclass
class EpisodeBatch:
    """What one iteration's ``E`` episodes hand to ``learn``."""

    transitions: rb.Transition
    """Leaves ``(E, T, N_u, ...)``: every AUV's step."""
    valid: jnp.ndarray
    """``(E, T)``: the step happened before its episode ended."""
    final_state: object
    """:class:`~apaa_jax.env.params.EnvState` with leading axis ``E`` at ``max_steps``."""
    episode: jnp.ndarray
    """``(E,)`` 1-based episode numbers."""
    scenario_key: jnp.ndarray | None = None
    """``(E, 2)`` keys of the random scenarios played (``random_scenarios``), else None."""
    target_rank: jnp.ndarray | None = None
    """``(E, N_m)`` each target's rank under the amendment's key (APAA), else None."""
    sequences: TaskSequences | None = None
    """Leading axis ``E``: each episode's task sequences and subtask rewards, for the
    amendment (agents with ``records_tasks``), else None."""


def flatten_valid(batch: EpisodeBatch):
    """Transitions as ``(E * T * N_u, ...)`` rows in env, time, AUV order, and their mask."""
    n_u = batch.transitions.action.shape[-1]
    flat = jax.tree.map(lambda x: x.reshape((-1, *x.shape[3:])), batch.transitions)
    mask = jnp.repeat(batch.valid.reshape(-1), n_u)
    return flat, mask


@dataclasses.dataclass(frozen=True)
class DQNAgent:
    """DDQN (Eq. 13) in the loop: epsilon-greedy on Q, every valid step into the pool, then
    ``E / L`` training rounds (docs/training.md)."""

    learner: DDQN
    rounds_per_iteration: int
    records_tasks = False

    def init(self, key) -> DQNState:
        return self.learner.init(key)

    def draw(self, key, num_auvs: int):
        return self.learner.exploration_draw(key, num_auvs)

    def act_drawn(self, state: DQNState, draw, view: AgentView, episode, params=None):
        del episode, params
        q = self.learner.q_values(state.params, view.obs)
        return self.learner.epsilon_greedy_drawn(draw, q, state.epsilon)

    def act(self, state: DQNState, key, view: AgentView, episode, params=None):
        return self.act_drawn(state, self.draw(key, view.obs.shape[0]), view, episode, params)

    def greedy(self, state: DQNState, view: AgentView, params=None):
        del params
        q = self.learner.q_values(state.params, view.obs)
        return jnp.argmax(q, axis=-1).astype(jnp.int32)

    def store(self, state: DQNState, batch: EpisodeBatch) -> DQNState:
        flat, mask = flatten_valid(batch)
        return self.learner.store(state, flat, mask)

    def learn(self, state: DQNState, key, batch: EpisodeBatch) -> DQNState:
        with jax.named_scope("store"):
            state = self.store(state, batch)
        keys = jax.random.split(key, self.rounds_per_iteration)
        state, _ = jax.lax.scan(lambda s, k: (self.learner.train_round(s, k), None), state, keys)
        return state

    def epsilon(self, state: DQNState):
        return state.epsilon


@struct.dataclass
class APAAState:
    dqn: DQNState
    """The DDQN learner underneath."""
    amend: AmendmentState
    """TSM, APAM, momentum and the running ``MIN_R``/``MAX_R``."""


@dataclasses.dataclass(frozen=True)
class APAAAgent:
    """DDQN whose action choice is amended by the APAM (Sec. 5, Algorithm 1).

    ``act``: ``p = softmax(Q)`` amended by Eq. 33 with the APAM of Eq. 32 for this episode,
    then epsilon-greedy on ``p``. ``learn``: the TSM/APAM update of the ``E`` episodes in
    env-index order, then the DDQN rounds.
    """

    dqn: DQNAgent
    amendment: AmendmentConfig
    num_auvs: int
    num_targets: int
    records_tasks = True

    def init(self, key) -> APAAState:
        return APAAState(dqn=self.dqn.init(key),
                         amend=init_amendment(self.amendment, self.num_auvs, self.num_targets))

    def ranks(self, params):
        """``(N_m,)`` rank of each target under the amendment's key (``index``: identity)."""
        if self.amendment.key == "index":
            return None
        if params is None:
            raise ValueError(f"apaa_key={self.amendment.key!r} needs the scenario params to rank "
                             "the targets")
        return target_ranks(params.scenario, self.amendment.key)

    def distribution(self, state: APAAState, view: AgentView, episode, amend: bool = True,
                     params=None):
        """The amended action distribution of every AUV, ``(N_u, 17)`` (Eqs. 32-33)."""
        q = self.dqn.learner.q_values(state.dqn.params, view.obs)
        apam, active = apam_for_episode(state.amend.apam, state.amend.momentum, episode,
                                        self.amendment.amend_after, self.amendment.momentum)
        ranks = self.ranks(params)
        if ranks is not None:
            apam = apam_by_target(apam, ranks)
        return amended_distributions(q, apam, view, active & amend)

    def draw(self, key, num_auvs: int):
        return self.dqn.draw(key, num_auvs)

    def act_drawn(self, state: APAAState, draw, view: AgentView, episode, params=None):
        p = self.distribution(state, view, episode, params=params)
        return self.dqn.learner.epsilon_greedy_drawn(draw, p, state.dqn.epsilon)

    def act(self, state: APAAState, key, view: AgentView, episode, params=None):
        return self.act_drawn(state, self.draw(key, view.obs.shape[0]), view, episode, params)

    def greedy(self, state: APAAState, view: AgentView, params=None):
        """The APAA policy at eps = 0: argmax of the amended distribution (APAM without the
        momentum term, i.e. an odd episode past ``M``)."""
        episode = jnp.asarray(greedy_episode(self.amendment.amend_after), jnp.int32)
        p = self.distribution(state, view, episode, params=params)
        return jnp.argmax(p, axis=-1).astype(jnp.int32)

    def plain_greedy(self, state: APAAState, view: AgentView, params=None):
        """The plain Q argmax, without amendment."""
        return self.dqn.greedy(state.dqn, view)

    def learn(self, state: APAAState, key, batch: EpisodeBatch) -> APAAState:
        """Eq. 19-31 on the ``E`` episodes (their task sequences from ``batch.sequences``),
        then the DDQN rounds."""
        seq = batch.sequences.seq
        if self.amendment.key != "index":
            seq = sequences_to_ranks(seq, batch.target_rank)
        with jax.named_scope("amendment"):
            amend = observe_episodes(self.amendment, state.amend, seq,
                                     batch.final_state.metrics.tcr, batch.sequences.subtask_reward)
        return APAAState(dqn=self.dqn.learn(state.dqn, key, batch), amend=amend)

    def epsilon(self, state: APAAState):
        return state.dqn.epsilon


@dataclasses.dataclass(frozen=True)
class PPOAgent:
    """PPO-Clip in the loop: sample from the shared actor, then one on-policy update of the
    iteration's ``E`` episodes (GAE, clipped surrogate, ``epochs`` x ``minibatches``)."""

    learner: PPO
    records_tasks = False

    def init(self, key) -> PPOState:
        return self.learner.init(key)

    def draw(self, key, num_auvs: int):
        # The categorical sample's noise is drawn inside distrax; only the key is hoisted.
        del num_auvs
        return key

    def act_drawn(self, state: PPOState, draw, view: AgentView, episode, params=None):
        return self.act(state, draw, view, episode, params)

    def act(self, state: PPOState, key, view: AgentView, episode, params=None):
        del episode, params
        return self.learner.act(state, key, view.obs)

    def greedy(self, state: PPOState, view: AgentView, params=None):
        del params
        return self.learner.greedy(state, view.obs)

    def learn(self, state: PPOState, key, batch: EpisodeBatch) -> PPOState:
        with jax.named_scope("ppo_update"):
            return self.learner.update(state, key, batch.transitions, batch.valid)[0]

    def epsilon(self, state: PPOState):
        del state
        return jnp.zeros((), jnp.float32)


def greedy_episode(amend_after: int) -> int:
    """The episode the greedy APAA policy plays as: the first odd one past ``M =
    amend_after``, where the choice is amended by the APAM alone (Eq. 33, no momentum)."""
    return amend_after + 1 if (amend_after + 1) % 2 else amend_after + 2


def make_agent(config, obs_dim: int, num_actions: int, num_auvs: int = 3, num_targets: int = 5):
    """The agent of ``config.algo``."""
    dqn = DQNAgent(make_ddqn(config, obs_dim, num_actions), config.rounds_per_iteration)
    if config.algo in ("ddqn", "per"):
        return dqn
    if config.algo == "ppo":
        return PPOAgent(make_ppo(config, obs_dim, num_actions))
    if config.algo == "apaa":
        return APAAAgent(dqn, config.amendment, num_auvs, num_targets)
    raise ValueError(f"config field 'algo' must be one of {list(ALGOS)}, got {config.algo!r}")
