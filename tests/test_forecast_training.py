"""The generalist trained under forecast error (docs/forecast.md): per-episode error levels,
the privileged teachers, and a start from shipped weights."""

from __future__ import annotations

import math
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from apaa_jax.env.entities import entity_observation
from apaa_jax.env.environment import reset
from apaa_jax.env.forecast import forecast_world
from apaa_jax.env.scenarios import paper_params
from apaa_jax.planning.improve import improve_choice, top_candidates
from apaa_jax.policies.coalition import coalition_plan
from apaa_jax.policies.macro import macro_from_targets
from apaa_jax.training.config import TrainConfig
from apaa_jax.training.generalist import make_generalist_train
from apaa_jax.training.generalist_loop import (
    SHIPPED_WEIGHTS,
    initial_weights,
    load_generalist,
    run_generalist,
)
from apaa_jax.training.rundir import RunDirError
from tests.trees import assert_trees_close, trees_close

TINY = dict(algo="ppo", network="attention", interface="macro", sizes="2x3", num_envs=4,
            rollout_steps=4, attention_dim=16, attention_heads=2, ppo_minibatches=2,
            ppo_epochs=1, lr=1e-3, eval_scenarios=4, iters_per_call=1, learn_iterations=0)


def _rms_of(error):
    """The RMS an error was drawn with: ``A = rms sqrt(K / sum |k|^2)`` inverted."""
    k2 = jnp.sum(error.wavevector**2, axis=(-2, -1))
    return error.amplitude * jnp.sqrt(k2 / error.wavevector.shape[-2])


def test_each_training_episode_draws_its_level_in_zero_to_the_maximum():
    train = make_generalist_train(TrainConfig(**TINY, imitation_iterations=1,
                                              forecast_error=0.4, forecast_length=3.0))
    template = train.templates[0]
    params = jax.jit(jax.vmap(lambda k: train._scenario(template, k)))(  # noqa: SLF001
        jax.random.split(jax.random.PRNGKey(0), 4000))
    rms = np.asarray(_rms_of(params.forecast.error))
    assert rms.min() >= 0.0 and rms.max() <= 0.4 * (1 + 1e-5)
    # Uniform on [0, 0.4]: mean 0.2, standard deviation 0.4 / sqrt(12) (4000 draws).
    assert abs(rms.mean() - 0.2) < 4 * 0.4 / math.sqrt(12 * 4000)
    assert abs(rms.std() - 0.4 / math.sqrt(12)) < 0.01
    # Wavevectors ~ N(0, 1 / l^2) per component: the correlation length is the config's.
    k = np.asarray(params.forecast.error.wavevector)
    assert k.std() == pytest.approx(1 / 3.0, rel=0.02)
    # The truth is the generator's scenario: the forecast does not move a single eddy.
    np.testing.assert_array_equal(params.forecast.eddy_center, params.scenario.eddy_center)


def test_a_training_scenario_and_its_forecast_take_their_own_keys():
    """The episode key splits in three: the scenario, the error level and the forecast's
    modes. The forecast drawn with the scenario's key would repeat the scenario's randomness
    in the error (a reused key)."""
    from apaa_jax.env.forecast import ForecastErrorConfig, draw_forecast
    from apaa_jax.training.generalist import random_params_like

    train = make_generalist_train(TrainConfig(**TINY, imitation_iterations=1,
                                              forecast_error=0.4, forecast_length=3.0))
    template, key = train.templates[0], jax.random.PRNGKey(7)
    got = jax.jit(lambda k: train._scenario(template, k))(key)  # noqa: SLF001
    k_scenario, k_level, k_forecast = jax.random.split(key, 3)
    rms = jax.random.uniform(k_level, (), jnp.float32, 0.0, 0.4)

    def drawn(k):
        return jax.jit(lambda: draw_forecast(
            k, random_params_like(template, k_scenario),
            ForecastErrorConfig(rms=0.4, correlation_length=3.0), rms=rms))()

    # Two programs (the trainer's and this one): floats within the cross-program tolerance,
    # and the reused key lands outside it.
    assert_trees_close(got, drawn(k_forecast))
    assert not trees_close(got, drawn(k_scenario))


def test_without_forecast_error_the_training_scenarios_are_perfect():
    train = make_generalist_train(TrainConfig(**TINY, imitation_iterations=1))
    envs = jax.jit(lambda k: train._fresh(train.templates[0], k))(jax.random.PRNGKey(1))  # noqa: SLF001
    assert envs.params.forecast is None


def _state_under_error(train, seed=2):
    template = train.templates[0]
    p = train._scenario(template, jax.random.PRNGKey(seed))  # noqa: SLF001
    _, s = reset(None, p)
    return s, p


@pytest.mark.parametrize("privileged", [True, False])
def test_imitation_teacher_allocates_on_the_truth_only_when_privileged(privileged):
    train = make_generalist_train(TrainConfig(**TINY, imitation_iterations=1,
                                              forecast_error=2.0,
                                              privileged_teacher=privileged))
    net = train.network.init(jax.random.PRNGKey(0), entity_observation(
        *_state_under_error(train)))
    teacher = train.teacher("imitation", net)
    for seed in range(6):
        s, p = _state_under_error(train, seed)
        seen = p.replace(forecast=None) if privileged else p
        np.testing.assert_array_equal(teacher(s, p),
                                      macro_from_targets(coalition_plan(s, seen)))


@pytest.mark.parametrize("privileged", [True, False])
def test_expert_teacher_plays_its_trials_in_the_truth_only_when_privileged(privileged):
    config = TrainConfig(**TINY, expert_iterations=1, search_budget=2, forecast_error=2.0,
                         privileged_teacher=privileged)
    train = make_generalist_train(config)
    s, p = _state_under_error(train)
    net = train.network.init(jax.random.PRNGKey(0), entity_observation(s, p))
    base = train.policy(net)
    cands = top_candidates(train.network.apply(net, entity_observation(s, p))[0], 2)
    got = jax.jit(train.teacher("expert", net))(s, p)
    # The privileged teacher's world: the truth moves the sea, decisions read the forecast.
    world = p if privileged else forecast_world(p)
    want = jax.jit(lambda s, w: improve_choice(s, w, cands, base, imagine=False))(s, world)
    np.testing.assert_array_equal(got, want)


def test_a_tiny_run_under_forecast_error_is_reproducible(tmp_path):
    config = TrainConfig(**TINY, imitation_iterations=2, forecast_error=0.3)
    a = run_generalist(config, paper_params(), tmp_path / "a", progress=False,
                       log=lambda *x: None)
    b = run_generalist(config, paper_params(), tmp_path / "b", progress=False,
                       log=lambda *x: None)
    assert np.isfinite(a.metrics["imitation_loss"]).all()
    for x, y in zip(jax.tree.leaves(a.metrics), jax.tree.leaves(b.metrics)):
        np.testing.assert_array_equal(x, y)
    # That the level reaches the episodes (and their draws) is the first test of this file;
    # a third run at another level, once here, cost a whole compiled training.


SHIPPED = dict(TINY, attention_dim=32, attention_heads=4)


def test_init_weights_learned_starts_from_the_shipped_network():
    config = TrainConfig(**SHIPPED, imitation_iterations=1, init_weights="learned")
    weights = initial_weights(config)
    _, _, shipped = load_generalist(SHIPPED_WEIGHTS)
    gs = jax.jit(make_generalist_train(config, initial_params=weights).init)(
        jax.random.PRNGKey(5))
    for x, y in zip(jax.tree.leaves(gs.params), jax.tree.leaves(shipped)):
        np.testing.assert_array_equal(x, y)
    assert initial_weights(TrainConfig(**SHIPPED, imitation_iterations=1)) is None


def test_init_weights_of_another_shape_or_no_folder_are_refused(tmp_path):
    with pytest.raises(ValueError, match=re.escape(
            "config field 'init_weights' names weights with attention_dim=32, but this run has "
            "attention_dim=16")):
        initial_weights(TrainConfig(**TINY, imitation_iterations=1, init_weights="learned"))
    with pytest.raises(RunDirError, match=re.escape(
            f"config field 'init_weights': '{tmp_path}' is not a finished generalist run")):
        initial_weights(TrainConfig(**TINY, imitation_iterations=1, init_weights=str(tmp_path)))
    _, _, shipped = load_generalist(SHIPPED_WEIGHTS)
    with pytest.raises(ValueError, match="names weights of another network shape"):
        make_generalist_train(TrainConfig(**TINY, imitation_iterations=1),
                              initial_params=shipped)


@pytest.mark.parametrize("field, value, message", [
    ("forecast_error", -0.1, "config field 'forecast_error' must be a finite number >= 0 [m/s], "
                             "got -0.1"),
    ("forecast_error", math.inf, "config field 'forecast_error' must be a finite number >= 0 "
                                 "[m/s], got inf"),
    ("forecast_length", 0.0, "config field 'forecast_length' must be a finite number > 0 [m], "
                             "got 0.0"),
    ("privileged_teacher", 1, "config field 'privileged_teacher' must be true or false, got 1"),
    ("init_weights", 3, "config field 'init_weights' must be a folder of a generalist's "
                        "weights, 'learned' or empty, got 3"),
])
def test_forecast_training_fields_are_checked(field, value, message):
    with pytest.raises(ValueError) as err:
        TrainConfig(**TINY, imitation_iterations=1, **{field: value})
    assert str(err.value) == message


def test_forecast_training_fields_do_not_apply_to_the_paper_trainer():
    with pytest.raises(ValueError, match="config field 'forecast_error' does not apply to "
                                         "network=mlp"):
        TrainConfig(forecast_error=0.1)
    TrainConfig(**TINY, imitation_iterations=1, forecast_error=0.0, forecast_length=1e-3)
