"""``evaluate``: several policies on the same scenarios, one table and one JSON.

    python experiments/run.py evaluate --policy learned --policy coalition --scenarios 1000 \
        --scenario-seed 7 [--auvs 3 --targets 5 | --scenario paper|FILE] \
        [--forecast-error RMS [--forecast-set FIELD=VALUE]] --out F.json
"""

from __future__ import annotations

import dataclasses
import sys
import time

import jax

from apaa_jax.cli.common import UsageError, check_new_file, policies_from_specs, write_json
from apaa_jax.env.forecast import ForecastErrorConfig, forecast_batch
from apaa_jax.env.scenario_io import resolve_scenario
from apaa_jax.env.scenarios import RandomScenarioConfig, random_params
from apaa_jax.play.evaluation import (
    evaluate_policy,
    evaluation_scenarios,
    summarize_evaluation,
)
from apaa_jax.reports.evaluate import render_table


def scenarios_from_args(args):
    """The batch ``evaluate`` plays, and its label."""
    if not 1 <= args.auvs <= 16 or not 1 <= args.targets <= 24:
        raise UsageError(f"--auvs must be in 1..16 and --targets in 1..24, got {args.auvs}x{args.targets}")
    if args.scenario is not None:
        if (args.auvs, args.targets) != (3, 5):
            raise UsageError("--auvs and --targets size random scenarios; drop them with --scenario")
        one = resolve_scenario(args.scenario, 0, RandomScenarioConfig())
        return jax.tree.map(lambda x: jax.numpy.asarray(x)[None], one), f"scenario '{args.scenario}'"
    if args.scenarios < 1:
        raise UsageError(f"--scenarios must be >= 1, got {args.scenarios}")
    template = random_params(jax.random.PRNGKey(0),
                             RandomScenarioConfig(num_auvs=args.auvs, num_targets=args.targets))
    batch = evaluation_scenarios(template, args.scenarios, args.scenario_seed)
    return batch, (f"{args.scenarios} random {args.auvs}x{args.targets} scenarios "
                   f"(seed {args.scenario_seed})")


FORECAST_FIELDS = ("correlation_length", "drift_speed", "eddy_shift", "strength_error", "modes")
"""The forecast error fields ``--forecast-set`` may set (``rms`` is ``--forecast-error``)."""


def forecast_config_from_args(args) -> ForecastErrorConfig | None:
    """The forecast error of ``--forecast-error`` and ``--forecast-set``; None: perfect."""
    if args.forecast_error is None:
        if args.forecast_set:
            raise UsageError("--forecast-set needs --forecast-error RMS (give 0 for none)")
        return None
    fields = {"rms": args.forecast_error}
    for item in args.forecast_set:
        name, sep, raw = item.partition("=")
        name = name.strip()
        if not sep or name not in FORECAST_FIELDS:
            raise UsageError(f"--forecast-set {item}: give FIELD=VALUE with FIELD one of "
                             f"{', '.join(FORECAST_FIELDS)}")
        if name in fields:
            raise UsageError(f"--forecast-set sets '{name}' twice")
        try:
            fields[name] = int(raw) if name == "modes" else float(raw)
        except ValueError:
            kind = "an integer" if name == "modes" else "a number"
            raise UsageError(f"--forecast-set {item}: '{name}' must be {kind}") from None
    try:
        return ForecastErrorConfig(**fields).validate()
    except ValueError as err:
        raise UsageError(f"--forecast-error: {err}") from None


def with_forecast(batch, config, args):
    """``batch`` with its forecasts drawn (or as it is, for a perfect forecast: an error of
    RMS 0 draws nothing, so its numbers are the perfect forecast's bit for bit)."""
    if config is None or config.is_perfect:
        return batch
    if args.scenario is not None and batch.forecast is not None:
        raise UsageError(f"--scenario {args.scenario} has its own 'forecast'; drop "
                         "--forecast-error or the file's forecast")
    try:
        return forecast_batch(batch, config, args.forecast_seed)
    except ValueError as err:
        raise UsageError(f"--forecast-set: {err}") from None


def run_evaluate(args) -> dict:
    specs = args.policy or ["learned", "coalition", "greedy", "random-macro", "random"]
    if len(set(specs)) != len(specs):
        raise UsageError(f"--policy names a policy twice: {specs}")
    forecast = forecast_config_from_args(args)
    batch, label = scenarios_from_args(args)
    batch = with_forecast(batch, forecast, args)
    if forecast is not None:
        label += f", forecast error {forecast.rms:g} m/s RMS (seed {args.forecast_seed})"
    size = (batch.scenario.auv_pos.shape[-2], batch.scenario.target_pos.shape[-2])
    policies = policies_from_specs(specs, args.search_budget, [size])
    # Checked now, created only when it is written: a policy can still be refused while it
    # plays (a run of another size), and a refused command leaves no folder behind.
    out = check_new_file(args.out, args.overwrite, create=False)
    result = {"policies": {}, "ci95": {}, "settings": {
        "scenarios": label, "policies": specs, "scenario_seed": args.scenario_seed,
        "auvs": args.auvs, "targets": args.targets, "scenario": args.scenario,
        "search_budget": args.search_budget,
        "forecast_error": None if forecast is None else dataclasses.asdict(forecast),
        "forecast_seed": args.forecast_seed}, "wall_s": {}}
    print(f"evaluating {len(specs)} policies on {label}")
    for spec, policy in policies.items():
        t0 = time.perf_counter()

        def progress(done, total, spec=spec, t0=t0):
            print(f"\r  {spec}: {done}/{total} scenarios, {time.perf_counter() - t0:.0f} s",
                  end="", file=sys.stderr, flush=True)

        shown = not args.no_progress  # the per-policy progress line on stderr
        try:
            per = evaluate_policy(policy, batch, progress=progress if shown else None)
        except ValueError as err:
            raise UsageError(f"--policy {spec}: {err}") from None
        if shown:
            print(file=sys.stderr)
        # Compile included: what a user waits for, per policy.
        result["wall_s"][spec] = time.perf_counter() - t0
        means, cis = summarize_evaluation(per, batch)
        result["policies"][spec], result["ci95"][spec] = means, cis
    out.parent.mkdir(parents=True, exist_ok=True)
    write_json(out, result)
    print(render_table(result))
    print(f"wrote {out}")
    return result
