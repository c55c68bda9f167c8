"""The learners of the generalist trainer: small sets of pure pieces that plug into its one
loop (:mod:`apaa_jax.training.generalist`).

A learner provides

- ``init(net_params, examples) -> LearnerState``: its own state, ``shared`` across sizes and
  one entry per size in ``sizes`` (``examples``: one observation of each size);
- ``act(shared, size_state, net_params, key, view, params) -> (action, aux)``: the
  actions of a batch of ``E`` episodes from their
  :class:`~apaa_jax.env.observation.AgentView` (``view.obs``: the entity observations), and
  what the update needs of them (``aux``);
- ``observe(size_state, state, reward, info, params, done) -> size_state``: after every step,
  what ``step`` returned (the amendment keeps its task sequences from ``info`` and learns
  from the episodes that just ended);
- ``update(net_params, opt_state, learner, key, rollouts, last_obs, imitation)``: the
  iteration's learning step, returning ``(net_params, opt_state, learner, metrics)``;
- ``log_fields``: the names of ``metrics``.

:class:`PPOLearner` is PPO-Clip (the shipped generalist). :class:`DQNLearner` is Double DQN
(Eq. 13) on the same network, whose logits head is read as Q-values (the value head is
unused), with a replay pool per size and epsilon-greedy exploration over the choices that are
open. :class:`APAALearner` adds the amendment (Sec. 5) keyed by target rank, so that its
matrices mean the same thing in every random scenario: macro actions are amended by
:func:`apaa_jax.amendment.macro.amended_macro_distributions`, motion actions by Eq. 33.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import optax
from flax import struct

from apaa_jax.amendment.action import amended_distributions
from apaa_jax.amendment.apam import apam_for_episode
from apaa_jax.amendment.keys import apam_by_target, target_ranks
from apaa_jax.amendment.macro import amended_macro_distributions, observe_finished
from apaa_jax.amendment.sequences import TaskSequences, init_sequences, record_step
from apaa_jax.amendment.state import AmendmentConfig, AmendmentState, init_amendment
from apaa_jax.env.entities import EntityObs, entity_observation
from apaa_jax.env.observation import agent_view
from apaa_jax.learners import replay_buffer as rb
from apaa_jax.learners.attention import NEG_INF, AllocationNet
from apaa_jax.learners.losses import batched_double_q_td_error, l2_loss, large_margin_loss
from apaa_jax.learners.ppo import clipped_surrogate, gae_advantages, squared_error
from apaa_jax.learners.schedules import decayed_epsilon, periodic_target, step_discounts
from apaa_jax.policies.macro import macro_to_motion


def sample_per_size(pools, key, batch_size: int) -> list:
    """One uniform minibatch of ``batch_size`` rows from each size's pool, each drawn with its
    own key (``key`` split in as many), so that pools of equal fill draw different rows."""
    keys = jax.random.split(key, len(pools))
    return [rb.sample_uniform(pool, k, batch_size) for pool, k in zip(pools, keys)]


@struct.dataclass
class LearnerState:
    shared: object
    """State common to every size (target network, epsilon, ...)."""
    sizes: tuple
    """One entry per size of the run (replay pool, amendment, ...)."""


def _valid(logits):
    """Choices a policy may take: masked logits sit at ``NEG_INF``."""
    return logits > 0.5 * NEG_INF


def _log_softmax_at(logits, action):
    logp = jax.nn.log_softmax(logits, axis=-1)
    return jnp.take_along_axis(logp, action[..., None], axis=-1)[..., 0]


ADVANTAGE_EPS = 1e-8
"""Added to the advantages' standard deviation before dividing: equal advantages give zeros."""


def standardize_advantages(advs, masks, eps: float = ADVANTAGE_EPS):
    """PPO's advantages standardised together over every real AUV-step of every size:
    ``(a - mean) / (std + eps)`` on the steps whose mask is set and 0 on padding, with the
    mean and the population standard deviation over the real steps only (one list entry
    per scenario size, any shapes)."""
    masks = [m.astype(jnp.float32) for m in masks]
    n = sum(jnp.sum(m) for m in masks)
    mean = sum(jnp.sum(a * m) for a, m in zip(advs, masks)) / n
    var = sum(jnp.sum(jnp.square(a - mean) * m) for a, m in zip(advs, masks)) / n
    return [(a - mean) / (jnp.sqrt(var) + eps) * m for a, m in zip(advs, masks)]


# --------------------------------------------------------------------------------------- PPO
@dataclasses.dataclass(frozen=True)
class PPOLearner:
    """PPO-Clip with GAE on every real AUV-step of every size; during the warm start the
    loss is the imitation cross-entropy on the teacher's labels (DAgger) plus the value loss."""

    config: object
    network: AllocationNet
    optimizer: optax.GradientTransformation
    log_fields = ("policy_loss", "value_loss", "entropy", "imitation_loss")
    needs_next_obs = False

    def init(self, net_params, examples) -> LearnerState:
        del net_params
        return LearnerState(shared=(), sizes=tuple(() for _ in examples))

    def act(self, shared, size_state, net_params, key, view, params):
        del shared, size_state, params
        logits, value = jax.vmap(self.network.apply, in_axes=(None, 0))(net_params, view.obs)
        action = jax.random.categorical(key, logits).astype(jnp.int32)
        return action, {"logits": logits, "value": value}

    def observe(self, size_state, state, reward, info, params, done):
        del state, reward, info, params, done
        return size_state

    def _targets(self, rec, last_value):
        """GAE advantages and returns per (env, AUV), ``(T, E, U)``; ends of episodes cut the
        bootstrap (the next row already belongs to a new scenario)."""
        c = self.config
        value = rec.aux["value"]
        next_values = jnp.concatenate([value[1:], last_value[None]], axis=0)
        discounts = step_discounts(c.gamma, rec.done)[..., None]
        discounts = jnp.broadcast_to(discounts, rec.reward.shape)
        valid = jnp.ones(rec.reward.shape[:1], bool)
        gae = jax.vmap(jax.vmap(gae_advantages, in_axes=(1, 1, 1, 1, None, None), out_axes=1),
                       in_axes=(1, 1, 1, 1, None, None), out_axes=1)
        return gae(rec.reward, value, next_values, discounts, valid, c.ppo.lam)

    def _loss(self, net_params, batches, imitation: bool):
        """Mean over every real AUV-step of every size's minibatch slice."""
        c = self.config
        apply = jax.vmap(self.network.apply, in_axes=(None, 0))
        sums = {"pg": 0.0, "vf": 0.0, "ent": 0.0, "bc": 0.0, "n": 0.0}
        for b in batches:
            logits, value = apply(net_params, b["obs"])
            mask = b["obs"].auv_mask.astype(jnp.float32)
            logp_all = jax.nn.log_softmax(logits, axis=-1)
            logp = jnp.take_along_axis(logp_all, b["action"][..., None], axis=-1)[..., 0]
            # The paper learner's pieces, summed here: one mean over every size's AUV-steps.
            surr = clipped_surrogate(logp, b["logp"], b["adv"], c.ppo.clip)
            probs = jnp.exp(logp_all)
            ent = -jnp.sum(jnp.where(probs > 0, probs * logp_all, 0.0), axis=-1)
            bc = -jnp.take_along_axis(logp_all, b["teacher"][..., None], axis=-1)[..., 0]
            sums["pg"] += -jnp.sum(surr * mask)
            sums["vf"] += jnp.sum(squared_error(value, b["ret"]) * mask)
            sums["ent"] += jnp.sum(ent * mask)
            sums["bc"] += jnp.sum(bc * mask)
            sums["n"] += jnp.sum(mask)
        n = jnp.maximum(sums["n"], 1.0)
        pg, vf, ent, bc = (sums[k] / n for k in ("pg", "vf", "ent", "bc"))
        if imitation:
            total = bc + c.ppo.vf_coef * vf
        else:
            total = pg + c.ppo.vf_coef * vf - c.ppo.ent_coef * ent
        return total, {"policy_loss": pg, "value_loss": vf, "entropy": ent, "imitation_loss": bc}

    def update(self, net_params, opt_state, learner, key, rollouts, last_obs, imitation):
        c = self.config
        apply = jax.vmap(self.network.apply, in_axes=(None, 0))
        flat = lambda x: x.reshape((-1, *x.shape[2:]))  # noqa: E731
        data = []
        for rec, last in zip(rollouts, last_obs):
            _, last_value = apply(net_params, last)
            adv, ret = self._targets(rec, last_value)
            data.append({"obs": jax.tree.map(flat, rec.obs), "action": flat(rec.action),
                         "logp": flat(_log_softmax_at(rec.aux["logits"], rec.action)),
                         "adv": flat(adv), "ret": flat(ret), "teacher": flat(rec.teacher)})
        advs = standardize_advantages([d["adv"] for d in data],
                                      [d["obs"].auv_mask for d in data])
        data = [dict(d, adv=a) for d, a in zip(data, advs)]
        rows = c.generalist.rollout_steps * c.num_envs
        size = rows // c.ppo.minibatches
        grad_fn = jax.grad(self._loss, has_aux=True)

        def minibatch(carry, idx_per_size):
            params, opt = carry
            batches = [jax.tree.map(lambda x, i=i: x[i], d) for d, i in zip(data, idx_per_size)]
            grads, metrics = grad_fn(params, batches, imitation)
            upd, opt = self.optimizer.update(grads, opt, params)
            return (optax.apply_updates(params, upd), opt), metrics

        def epoch(carry, k):
            ks = jax.random.split(k, len(data))
            perms = tuple(jax.random.permutation(kk, rows)[: size * c.ppo.minibatches]
                          .reshape(c.ppo.minibatches, size) for kk in ks)
            return jax.lax.scan(minibatch, carry, perms)

        (net_params, opt_state), metrics = jax.lax.scan(
            epoch, (net_params, opt_state), jax.random.split(key, c.ppo.epochs))
        return net_params, opt_state, learner, jax.tree.map(jnp.mean, metrics)


# --------------------------------------------------------------------------------------- DQN
@struct.dataclass
class EntityTransition:
    """One episode-step of every AUV, as the replay pool stores it."""

    obs: EntityObs
    action: jnp.ndarray
    """``(N_u,)`` the choice each AUV executed."""
    reward: jnp.ndarray
    """``(N_u,)``."""
    next_obs: EntityObs
    discount: jnp.ndarray
    """``gamma``, or 0 where the step ended the episode."""
    teacher: jnp.ndarray
    """``(N_u,)`` the teacher's choice (warm start), else 0."""


@struct.dataclass
class QShared:
    target_params: dict
    """The target network ``theta^-`` (Eq. 13)."""
    epsilon: jnp.ndarray
    """Exploration rate, ``max(eps_min, eps0 * eps_decay^iteration)``."""
    updates: jnp.ndarray
    """Gradient updates so far (int32); the target follows every ``target_period``."""


def epsilon_greedy_masked(key, preference, valid, epsilon):
    """Per row: a uniformly random *valid* choice with probability ``epsilon``, else the
    argmax of ``preference`` over the valid ones. ``preference``/``valid``: ``(..., A)``."""
    k_explore, k_action = jax.random.split(key)
    explore = jax.random.uniform(k_explore, preference.shape[:-1]) < epsilon
    random_a = jax.random.categorical(k_action, jnp.where(valid, 0.0, NEG_INF))
    best = jnp.argmax(jnp.where(valid, preference, -jnp.inf), axis=-1)
    return jnp.where(explore, random_a, best).astype(jnp.int32)


@dataclasses.dataclass(frozen=True)
class DQNLearner:
    """Double DQN (Eq. 13) on the attention network, one replay pool per size.

    Each iteration appends every step of every size to its pool, then runs
    ``updates_per_round`` updates, each on ``batch_size`` rows of every size (the loss is the
    mean over their real AUVs), and decays epsilon once. During the warm start the actions mix
    in the teacher's (as PPO's), and a large-margin loss (``imitation_margin``) pulls the
    teacher's choice above the others.
    """

    config: object
    network: AllocationNet
    optimizer: optax.GradientTransformation
    log_fields = ("td_loss", "imitation_loss", "epsilon")
    needs_next_obs = True

    def _pool(self, example_obs):
        n_u = example_obs.auv.shape[0]
        ints = jnp.zeros((n_u,), jnp.int32)
        example = EntityTransition(obs=example_obs, action=ints,
                                   reward=jnp.zeros((n_u,), jnp.float32), next_obs=example_obs,
                                   discount=jnp.zeros((), jnp.float32), teacher=ints)
        return rb.init_buffer(example, self.config.dqn.buffer_size)

    def init(self, net_params, examples) -> LearnerState:
        shared = QShared(target_params=net_params,
                         epsilon=jnp.asarray(self.config.dqn.eps0, jnp.float32),
                         updates=jnp.zeros((), jnp.int32))
        return LearnerState(shared=shared, sizes=tuple(self._pool(e) for e in examples))

    def _pool_of(self, size_state):
        return size_state

    def _with_pool(self, size_state, pool):
        del size_state
        return pool

    def preference(self, size_state, q, view, params):
        """What epsilon-greedy maximises: the Q-values (DDQN)."""
        del size_state, view, params
        return q

    def act(self, shared, size_state, net_params, key, view, params):
        q, _ = jax.vmap(self.network.apply, in_axes=(None, 0))(net_params, view.obs)
        pref = self.preference(size_state, q, view, params)
        action = epsilon_greedy_masked(key, pref, _valid(q), shared.epsilon)
        return action, {}

    def observe(self, size_state, state, reward, info, params, done):
        del state, reward, info, params, done
        return size_state

    def _loss(self, net_params, target_params, batches, imitation: bool):
        c = self.config
        apply = jax.vmap(self.network.apply, in_axes=(None, 0))
        td_sum, margin_sum, count = 0.0, 0.0, 0.0
        for b in batches:
            q, _ = apply(net_params, b.obs)  # (B, U, A)
            q_next_online, _ = apply(net_params, b.next_obs)
            q_next_target, _ = apply(target_params, b.next_obs)
            n_b, n_u, n_a = q.shape
            mask = b.obs.auv_mask.astype(jnp.float32).reshape(-1)
            discount = jnp.broadcast_to(b.discount[:, None], (n_b, n_u)).reshape(-1)
            td = batched_double_q_td_error(
                q.reshape(-1, n_a), b.action.reshape(-1), b.reward.reshape(-1), discount,
                jax.lax.stop_gradient(q_next_target).reshape(-1, n_a),
                jax.lax.stop_gradient(q_next_online).reshape(-1, n_a))
            margin = jax.vmap(large_margin_loss, in_axes=(0, 0, 0, None))(
                q.reshape(-1, n_a), b.teacher.reshape(-1), _valid(q).reshape(-1, n_a),
                c.generalist.imitation_margin)
            td_sum += jnp.sum(l2_loss(td) * mask)
            margin_sum += jnp.sum(margin * mask)
            count += jnp.sum(mask)
        count = jnp.maximum(count, 1.0)
        td_loss, margin_loss = td_sum / count, margin_sum / count
        total = td_loss + (margin_loss if imitation else 0.0)
        return total, {"td_loss": td_loss, "imitation_loss": margin_loss}

    def transitions(self, rec) -> EntityTransition:
        """One size's rollout (leading axes ``T, E``) as pool rows (``T * E``), the discount 0
        after a step that ended its episode (the next observation is that episode's last)."""
        flat = lambda x: x.reshape((-1, *x.shape[2:]))  # noqa: E731
        return EntityTransition(
            obs=jax.tree.map(flat, rec.obs), action=flat(rec.action), reward=flat(rec.reward),
            next_obs=jax.tree.map(flat, rec.next_obs),
            discount=flat(step_discounts(self.config.gamma, rec.done)),
            teacher=flat(rec.teacher))

    def update(self, net_params, opt_state, learner, key, rollouts, last_obs, imitation):
        del last_obs
        c = self.config
        sizes = []
        for size_state, rec in zip(learner.sizes, rollouts):
            rows = self.transitions(rec)
            pool = rb.add_masked(self._pool_of(size_state), rows,
                                 jnp.ones(rows.action.shape[:1], bool))
            sizes.append(self._with_pool(size_state, pool))
        pools = [self._pool_of(s) for s in sizes]
        grad_fn = jax.grad(self._loss, has_aux=True)

        def one(carry, k):
            params, opt, shared = carry
            batches = sample_per_size(pools, k, c.dqn.batch_size)
            grads, metrics = grad_fn(params, shared.target_params, batches, imitation)
            upd, opt = self.optimizer.update(grads, opt, params)
            params = optax.apply_updates(params, upd)
            updates = shared.updates + 1
            target = periodic_target(params, shared.target_params, updates, c.dqn.target_period)
            return (params, opt, shared.replace(target_params=target, updates=updates)), metrics

        (net_params, opt_state, shared), metrics = jax.lax.scan(
            one, (net_params, opt_state, learner.shared),
            jax.random.split(key, c.dqn.updates_per_round))
        metrics = jax.tree.map(jnp.mean, metrics)
        metrics["epsilon"] = shared.epsilon
        shared = shared.replace(
            epsilon=decayed_epsilon(shared.epsilon, c.dqn.eps_decay, c.dqn.eps_min))
        return net_params, opt_state, LearnerState(shared=shared, sizes=tuple(sizes)), metrics


# -------------------------------------------------------------------------------------- APAA
@struct.dataclass
class APAASize:
    pool: rb.ReplayBuffer
    amend: AmendmentState
    """TSM and APAM of this size, rows keyed by target rank."""
    episodes: jnp.ndarray
    """Episodes of this size observed so far (int32): the amendment starts after
    ``amend_after`` of them, and the APAM's momentum term alternates with their parity."""
    sequences: TaskSequences
    """Leading axis ``E``: the task sequences of the episodes in flight, kept from what
    ``step`` reports and restarted when an episode ends (auto-reset)."""


@dataclasses.dataclass(frozen=True)
class APAALearner(DQNLearner):
    """DDQN whose epsilon-greedy maximises the amended distribution (Sec. 5) instead of Q.

    The TSM of each size takes every episode that ends (Eq. 19), with its team reward and
    subtask rewards divided by the episode's largest task reward so that scenarios compare,
    and its task sequences written as target ranks (``apaa_key``)."""

    amendment: AmendmentConfig = None
    log_fields = ("td_loss", "imitation_loss", "epsilon", "tsm_entries")

    def init(self, net_params, examples) -> LearnerState:
        base = super().init(net_params, examples)
        sizes = tuple(APAASize(pool=pool, amend=init_amendment(self.amendment, e.auv.shape[0],
                                                               e.target.shape[1]),
                               episodes=jnp.zeros((), jnp.int32),
                               sequences=self._fresh_sequences(e.auv.shape[0], e.target.shape[1]))
                      for pool, e in zip(base.sizes, examples))
        return LearnerState(shared=base.shared, sizes=sizes)

    def _fresh_sequences(self, num_auvs: int, num_targets: int) -> TaskSequences:
        """Empty task sequences of the ``E`` episodes of one size."""
        return jax.tree.map(lambda x: jnp.broadcast_to(x, (self.config.num_envs, *x.shape)),
                            init_sequences(num_auvs, num_targets))

    def _pool_of(self, size_state):
        return size_state.pool

    def _with_pool(self, size_state, pool):
        return size_state.replace(pool=pool)

    def amended(self, size_state: APAASize, q, view, params, amend: bool = True):
        """``(E, N_u, A)`` amended distributions of a batch of episodes."""
        cfg = self.amendment
        apam, active = apam_for_episode(size_state.amend.apam, size_state.amend.momentum,
                                        size_state.episodes + 1, cfg.amend_after, cfg.momentum)
        active = active & amend
        interface = self.config.interface

        def one(q1, v, p):
            ranks = target_ranks(p.scenario, cfg.key)
            if interface == "macro":
                return amended_macro_distributions(q1, apam, ranks, v.salvages, v.target_open,
                                                   active)
            return amended_distributions(q1, apam_by_target(apam, ranks), v, active)

        return jax.vmap(one)(q, view, params)

    def preference(self, size_state, q, view, params):
        return self.amended(size_state, q, view, params)

    def observe(self, size_state: APAASize, state, reward, info, params, done):
        """Extend the task sequences by this step (``info["salvagers"]``, ``reward``), feed
        the episodes that ended to the amendment (Eqs. 19-31), and restart their sequences."""
        seqs = jax.vmap(record_step)(size_state.sequences, info["salvagers"], reward,
                                     info["valid"])
        amend = observe_finished(self.amendment, size_state.amend, state.metrics.tcr, seqs,
                                 params, done)
        n_u, n_m = seqs.seq.shape[-2:]
        fresh = self._fresh_sequences(n_u, n_m)
        seqs = jax.tree.map(
            lambda a, b: jnp.where(done.reshape(done.shape + (1,) * (a.ndim - 1)), a, b),
            fresh, seqs)
        return size_state.replace(amend=amend, sequences=seqs,
                                  episodes=size_state.episodes + jnp.sum(done.astype(jnp.int32)))

    def update(self, net_params, opt_state, learner, key, rollouts, last_obs, imitation):
        out = super().update(net_params, opt_state, learner, key, rollouts, last_obs, imitation)
        metrics = dict(out[3])
        metrics["tsm_entries"] = sum(s.amend.changes for s in out[2].sizes).astype(jnp.float32)
        return (*out[:3], metrics)


def amended_policy(learner: APAALearner, net_params, size_state: APAASize):
    """``policy(key, state, params)`` of one size: the argmax of the amended distribution
    (APAM without the momentum term, amendment on), for measuring what the amendment adds to
    the plain greedy network. It needs the size the APAM was learned on."""

    def policy(key, state, params):
        del key
        obs = entity_observation(state, params)
        q, _ = learner.network.apply(net_params, obs)
        frozen = size_state.replace(
            episodes=jnp.asarray(max(learner.amendment.amend_after + 1, 2) | 1, jnp.int32) - 1)
        batch = jax.tree.map(lambda x: x[None], (q, agent_view(state, obs), params))
        p = learner.amended(frozen, *batch)[0]
        choice = jnp.argmax(jnp.where(_valid(q), p, -1.0), axis=-1).astype(jnp.int32)
        if learner.config.interface == "macro":
            return macro_to_motion(state, params, choice)
        return choice

    return policy
