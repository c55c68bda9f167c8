"""``evaluate --forecast-error``: every policy decides on a forecast, the truth scores it."""

from __future__ import annotations

import json

import pytest

from apaa_jax.cli.run import main
from apaa_jax.env import paper_params, params_to_dict

POLICIES = ["--policy", "coalition", "--policy", "heading"]


def _evaluate(tmp_path, name, *extra):
    out = tmp_path / f"{name}.json"
    assert main(["evaluate", *POLICIES, "--scenarios", "3", "--scenario-seed", "5",
                 "--no-progress", *extra, "--out", str(out)]) == 0
    return json.loads(out.read_text())


def test_forecast_error_changes_decisions_not_the_floor(tmp_path):
    perfect = _evaluate(tmp_path, "perfect")
    zero = _evaluate(tmp_path, "zero", "--forecast-error", "0")
    big = _evaluate(tmp_path, "big", "--forecast-error", "1.0", "--forecast-set",
                    "correlation_length=3", "--forecast-seed", "2")
    # RMS 0 is the perfect forecast bit for bit.
    assert zero["policies"] == perfect["policies"]
    # heading never reads the current: the forecast cannot change it.
    assert big["policies"]["heading"] == perfect["policies"]["heading"]
    assert big["policies"]["coalition"] != perfect["policies"]["coalition"]
    s = big["settings"]
    assert s["forecast_error"] == {"rms": 1.0, "correlation_length": 3.0, "drift_speed": 0.0,
                                   "eddy_shift": 0.0, "strength_error": 0.0, "modes": 32}
    assert s["forecast_seed"] == 2
    assert s["scenarios"] == ("3 random 3x5 scenarios (seed 5), forecast error 1 m/s RMS "
                              "(seed 2)")
    assert perfect["settings"]["forecast_error"] is None


@pytest.mark.parametrize("extra, message", [
    (["--forecast-set", "modes=3"], "--forecast-set needs --forecast-error RMS (give 0 for none)"),
    (["--forecast-error", "-1"], "--forecast-error: forecast error field 'rms' must be a finite "
                                 "number >= 0, got -1.0"),
    (["--forecast-error", "0.1", "--forecast-set", "rms=2"],
     "--forecast-set rms=2: give FIELD=VALUE with FIELD one of correlation_length, "
     "drift_speed, eddy_shift, strength_error, modes"),
    (["--forecast-error", "0.1", "--forecast-set", "modes=2.5"],
     "--forecast-set modes=2.5: 'modes' must be an integer"),
    (["--forecast-error", "0.1", "--forecast-set", "drift_speed=fast"],
     "--forecast-set drift_speed=fast: 'drift_speed' must be a number"),
    (["--forecast-error", "0.1", "--forecast-set", "modes=2", "--forecast-set", "modes=3"],
     "--forecast-set sets 'modes' twice"),
    (["--forecast-error", "0.1", "--forecast-set", "correlation_length=0"],
     "--forecast-error: forecast error field 'correlation_length' must be a finite number > 0 "
     "[m], got 0.0"),
])
def test_bad_forecast_options_are_refused_before_anything_is_written(tmp_path, capsys, extra,
                                                                     message):
    out = tmp_path / "x" / "e.json"
    assert main(["evaluate", *POLICIES, "--scenarios", "2", *extra, "--out", str(out)]) == 2
    assert capsys.readouterr().err.strip() == f"error: {message}"
    assert not (tmp_path / "x").exists()


def test_a_scenario_file_with_its_own_forecast_refuses_a_second_one(tmp_path, capsys):
    data = params_to_dict(paper_params())
    data["forecast"] = {"error": {"rms": 0.2}}
    path = tmp_path / "s.json"
    path.write_text(json.dumps(data))
    out = tmp_path / "e.json"
    assert main(["evaluate", *POLICIES, "--scenario", str(path), "--forecast-error", "0.1",
                 "--out", str(out)]) == 2
    assert capsys.readouterr().err.strip() == (
        f"error: --scenario {path} has its own 'forecast'; drop --forecast-error or the "
        "file's forecast")
    # The file's forecast alone is played (and written nowhere else).
    assert main(["evaluate", *POLICIES, "--scenario", str(path), "--no-progress",
                 "--out", str(out)]) == 0
    assert json.loads(out.read_text())["policies"]["coalition"]["n"] == 1


def test_forecast_seed_picks_the_drawn_forecasts():
    """``--forecast-seed K`` draws the batch's forecasts with :func:`forecast_batch`'s seed
    ``K``: seed 3 is that batch, and another seed another one."""
    import argparse

    import jax
    import numpy as np

    from apaa_jax.cli.evaluate_cmd import with_forecast
    from apaa_jax.env.forecast import ForecastErrorConfig, forecast_batch
    from apaa_jax.play.evaluation import evaluation_scenarios

    batch = evaluation_scenarios(paper_params(), 3, 5)
    config = ForecastErrorConfig(rms=0.3, modes=4)
    got = with_forecast(batch, config, argparse.Namespace(scenario=None, forecast_seed=3))
    for x, y in zip(jax.tree.leaves(got.forecast),
                    jax.tree.leaves(forecast_batch(batch, config, 3).forecast)):
        np.testing.assert_array_equal(x, y)
    other = forecast_batch(batch, config, 0).forecast.error.phase
    assert not np.array_equal(got.forecast.error.phase, other)
