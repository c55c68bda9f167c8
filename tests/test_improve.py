"""Policy improvement by rollouts (:mod:`apaa_jax.planning.improve`) and ``learned-search``:
never worse than the base from any state, budget 1 is the base itself, candidates by hand."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from apaa_jax.env.environment import reset, step
from apaa_jax.planning.improve import improve_choice, play_out, top_candidates, trial_value
from apaa_jax.play.evaluation import evaluation_scenarios
from apaa_jax.play.rollout import rollout
from apaa_jax.policies import coalition_policy
from apaa_jax.policies.coalition import coalition_plan
from apaa_jax.policies.macro import macro_from_targets, macro_to_motion
from apaa_jax.training.generalist import size_template
from tests.trees import CROSS_PROGRAM_ATOL, CROSS_PROGRAM_RTOL

SIZE = (2, 3)


def test_top_candidates_by_hand():
    logits = jnp.array([[0.0, 3.0, 1.0, 3.0], [5.0, -1.0, 2.0, 4.0]])
    # Ties go to the lower index, as argmax's do: the argmax is always column 0.
    np.testing.assert_array_equal(top_candidates(logits, 2), [[1, 3], [0, 3]])
    np.testing.assert_array_equal(top_candidates(logits, 1)[:, 0], jnp.argmax(logits, -1))
    assert top_candidates(logits, 9).shape == (2, 4)  # at most every choice


def _coalition_macro(state, params):
    return macro_from_targets(coalition_plan(state, params))


def _every_choice(state, params):
    n_u, n_m = state.auv_pos.shape[0], state.target_pos.shape[0]
    base = _coalition_macro(state, params)
    return jnp.concatenate([base[:, None], jnp.broadcast_to(jnp.arange(n_m + 1, dtype=jnp.int32),
                                                            (n_u, n_m + 1))], axis=1)


@pytest.fixture(scope="module")
def scenarios():
    return evaluation_scenarios(size_template(*SIZE), 6, 17)


def test_play_out_is_the_rollout_of_the_policy(scenarios):
    """The while loop from reset ends where the fixed-length episode scan does (two
    programs: within the cross-program tolerance)."""
    def both(p):
        _, s0 = reset(None, p)
        return (play_out(s0, p, coalition_policy).metrics.task_reward,
                rollout(jax.random.PRNGKey(0), p, coalition_policy)[1].metrics.task_reward)

    a, b = jax.jit(jax.vmap(both))(scenarios)
    np.testing.assert_allclose(a, b, rtol=CROSS_PROGRAM_RTOL, atol=CROSS_PROGRAM_ATOL)
    assert float(jnp.max(a)) > 0  # the episodes salvage something


def test_the_improved_choice_is_never_worse_than_the_base(scenarios):
    """From the start of every scenario, and from a state 8 steps into the coalition episode:
    the improved joint choice's value is at least the base's (the base's own value is the
    first trial), and on some state it is strictly better."""
    def values(p):
        _, s0 = reset(None, p)

        def advance(s, _):
            return step(None, s, coalition_policy(None, s, p), p)[1], None

        s8, _ = jax.lax.scan(advance, s0, None, length=8)

        # The two states and the two choices are vmapped, not looped: each rollout is traced
        # once (tracing the searches is most of this test's cost).
        def at(s):
            base = _coalition_macro(s, p)
            better = improve_choice(s, p, _every_choice(s, p), coalition_policy)
            return jax.vmap(lambda m: trial_value(s, p, m, coalition_policy))(
                jnp.stack([base, better]))

        return jax.vmap(at)(jax.tree.map(lambda a, b: jnp.stack([a, b]), s0, s8))

    v = np.asarray(jax.jit(jax.vmap(values))(scenarios))  # (scenarios, 2 states, base/better)
    assert (v[..., 1] >= v[..., 0]).all(), v
    assert (v[..., 1] > v[..., 0] + 1e-3).any(), v
    # The base's trial is its own episode: playing its choice then itself is playing itself.
    _, s0 = jax.vmap(lambda p: reset(None, p))(scenarios)
    own = jax.jit(jax.vmap(lambda s, p: play_out(s, p, coalition_policy).metrics.task_reward))(
        s0, scenarios)
    np.testing.assert_allclose(v[:, 0, 0], own, rtol=CROSS_PROGRAM_RTOL, atol=CROSS_PROGRAM_ATOL)


def test_one_candidate_is_the_base_itself(scenarios):
    """With only the base's choice to try, the improved joint choice is the base's."""
    def same(p):
        _, s0 = reset(None, p)
        base = _coalition_macro(s0, p)
        chosen = improve_choice(s0, p, base[:, None], coalition_policy)
        return jnp.all(chosen == base), jnp.all(macro_to_motion(s0, p, chosen)
                                                == coalition_policy(None, s0, p))

    ok = jax.jit(jax.vmap(same))(scenarios)
    assert bool(jnp.all(ok[0])) and bool(jnp.all(ok[1]))


def test_learned_search_budget_one_plays_learned_and_bad_budgets_are_refused():
    from apaa_jax.named_policies import POLICIES, policy_from_spec

    p = jax.tree.map(lambda x: x[0], evaluation_scenarios(size_template(*SIZE), 1, 3))
    one = policy_from_spec("learned-search", search_budget=1)
    a = jax.jit(lambda q: rollout(jax.random.PRNGKey(0), q, one)[2].actions)(p)
    b = jax.jit(lambda q: rollout(jax.random.PRNGKey(0), q, POLICIES["learned"])[2].actions)(p)
    np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="--search-budget must be >= 1"):
        policy_from_spec("learned-search", search_budget=0)


def test_learned_search_from_the_command_line(tmp_path):
    from apaa_jax.cli.run import main

    out = tmp_path / "roll"
    assert main(["rollout", "--scenario", "random", "--auvs", "2", "--targets", "3",
                 "--policy", "learned-search", "--search-budget", "2", "--out", str(out)]) == 0
    assert (out / "trajectory.json").exists()
    assert main(["rollout", "--scenario", "random", "--policy", "learned-search",
                 "--search-budget", "0", "--out", str(tmp_path / "bad")]) == 2
    assert not (tmp_path / "bad").exists()
