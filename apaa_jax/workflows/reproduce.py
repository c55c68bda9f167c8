"""Re-run recorded results seed by seed and say whether they come out bit-identical
(``python experiments/run.py reproduce``).

A record (:func:`load_record`) comes from either

* a ``compare_results.json``, whose ``runs`` hold per algorithm the config, the scenario
  and each seed's fingerprint (:func:`~apaa_jax.training.fingerprint.run_record`), or
* a run directory of ``train`` or ``sweep`` (or its ``summary.json`` or ``config.json``):
  its ``config.json`` gives config and scenario, and its ``metrics.csv`` and ``eval.csv``
  the fingerprints.

:func:`reproduce` trains each chosen seed ``s`` alone (the config with ``seed_offset = s``
and ``num_seeds = 1``) and compares its fingerprint with the recorded one
(:func:`~apaa_jax.training.fingerprint.compare_fingerprints`).
"""

from __future__ import annotations

import contextlib
import json
import math
import tempfile
from pathlib import Path

import numpy as np

from apaa_jax.training.fingerprint import compare_fingerprints, seed_fingerprints


class RecordError(ValueError):
    """A file is no record that :func:`reproduce` can re-run (names the file and what it
    lacks)."""


def _read_json(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except OSError as err:
        raise RecordError(f"cannot read '{path}': {err.strerror or err}") from None
    except json.JSONDecodeError as err:
        raise RecordError(f"'{path}' is not JSON ({err})") from None
    if not isinstance(data, dict):
        raise RecordError(f"'{path}' holds no JSON object")
    return data


def _need(data: dict, key: str, path: Path, hint: str = ""):
    if not isinstance(data, dict) or key not in data:
        raise RecordError(f"'{path}' has no '{key}' key" + (f": {hint}" if hint else ""))
    return data[key]


OLD_COMPARE = ("it was written before compare recorded its runs; run its compare command "
               "again to record them")


def _compare_record(path: Path, data: dict) -> dict:
    runs = _need(data, "runs", path, OLD_COMPARE if "algos" in data else
                 "not a compare_results.json with its runs recorded, nor a run's "
                 "summary.json or config.json")
    if not isinstance(runs, dict) or not runs:
        raise RecordError(f"'{path}': 'runs' holds no algorithm")
    for algo, run in runs.items():
        for key in ("config", "scenario", "seeds"):
            _need(run, key, path, f"in runs.{algo}")
        for i, fp in enumerate(run["seeds"]):
            for key in ("seed", "metrics_sha256", "eval_sha256", "final", "last_eval"):
                _need(fp, key, path, f"in runs.{algo}.seeds[{i}]")
    if isinstance(data.get("provenance"), dict):
        # compare stores the setup once for all its runs: each run was made on it.
        for run in runs.values():
            run.setdefault("provenance", data["provenance"])
    return {"source": str(path), "command": data.get("command"), "runs": runs}


def _run_record(run: Path) -> dict:
    """The record of a run directory, its fingerprints read from its logs."""
    from apaa_jax.analysis.windows import final_window
    from apaa_jax.training import metrics_log

    cfg_path = run / "config.json"
    stored = _read_json(cfg_path)
    config = _need(stored, "config", cfg_path, "not a training run's config")
    scenario = _need(stored, "scenario", cfg_path, "not a training run's config")
    if not isinstance(config, dict):
        raise RecordError(f"'{cfg_path}' holds no config object")
    generalist = config.get("network", "mlp") == "attention"
    if generalist and "layout" not in stored:
        raise RecordError(f"'{run}' is a generalist run from before runs recorded their seed "
                          "layout; its trainer has changed since, so it cannot be re-run")
    summary = run / "summary.json"
    if not summary.exists():
        raise RecordError(f"'{run}' holds no summary.json: the run is not finished (resume it "
                          "first)")
    episodes = None if generalist else _need(_read_json(summary), "episodes", summary)
    log_name = "curve.csv" if generalist else "metrics.csv"
    if (run / log_name).exists():
        metrics = metrics_log.read_csv(run / log_name)
    else:
        raise RecordError(f"'{run}' holds no {log_name}")
    evals = metrics_log.read_csv(run / "eval.csv") if (run / "eval.csv").exists() else {}
    # A generalist's curve has one row per chunk: its final level is the last chunk's.
    window = 1 if generalist else final_window(int(episodes))
    algo = config.get("algo", "run")
    entry = {"config": config, "scenario": scenario, "final_episodes": window,
             "seeds": seed_fingerprints(metrics, evals, window, int(config.get("seed_offset", 0)))}
    if "provenance" in stored:
        entry["provenance"] = stored["provenance"]
    return {"source": str(run), "command": None, "runs": {algo: entry}}


def load_record(path) -> dict:
    """The record in ``path``: a ``compare_results.json`` (or a folder holding one), or a
    run directory, its ``summary.json`` or its ``config.json``.

    Returns ``{"source", "command", "runs": {algo: {"config", "scenario", "seeds",
    "final_episodes"?, "provenance"?}}}``. Raises :class:`RecordError` naming the file and
    the missing key for anything else (e.g. a ``compare_results.json`` written before the
    record was kept)."""
    path = Path(path)
    if path.is_dir():
        if (path / "config.json").exists():
            return _run_record(path)
        if (path / "compare_results.json").exists():
            return _compare_record(path / "compare_results.json",
                                   _read_json(path / "compare_results.json"))
        raise RecordError(f"'{path}' holds neither config.json (a run) nor compare_results.json")
    if not path.exists():
        raise RecordError(f"'{path}' does not exist")
    if path.name in ("summary.json", "config.json"):
        return _run_record(path.parent)
    return _compare_record(path, _read_json(path))


def _pick(record: dict, seeds, algos) -> list[tuple[str, dict]]:
    """``(algo, recorded fingerprint)`` of every chosen seed, refusing unknown choices."""
    runs = record["runs"]
    if algos:
        unknown = [a for a in algos if a not in runs]
        if unknown:
            raise RecordError(f"'{record['source']}' records no run of {unknown} (has "
                              f"{sorted(runs)})")
    chosen = []
    for algo in algos or list(runs):
        have = {int(fp["seed"]): fp for fp in runs[algo]["seeds"]}
        wanted = sorted(have) if seeds is None else [int(s) for s in seeds]
        missing = [s for s in wanted if s not in have]
        if missing:
            raise RecordError(f"'{record['source']}' records no seed {missing} of {algo} (has "
                              f"seeds {sorted(have)})")
        chosen += [(algo, have[s]) for s in wanted]
    return chosen


def reproduce(record: dict, seeds=None, algos=None, out_dir=None, *, progress: bool = True,
              log=print, level: float = 0.95) -> list[dict]:
    """Train every chosen seed of ``record`` (:func:`load_record`) alone and compare it with
    the recorded fingerprint.

    ``seeds``: global seed indices (default: every recorded one); ``algos``: the recorded
    runs to re-run (default: all). Each seed ``s`` trains with the recorded config,
    ``seed_offset = s``, ``num_seeds = 1`` (and ``log = "none"``) into
    ``out_dir/<algo>-seed<s>`` (default: a temporary folder, removed after).

    Before training it logs how this setup differs from the recorded one
    (:func:`setup_differences`). Returns one row per (algo, seed): ``{"algo", "seed",
    "recorded", "now", **comparison}``
    (:func:`~apaa_jax.training.fingerprint.compare_fingerprints`),
    ``"provenance_differences"`` where the record holds a provenance, and the ``"verdict"``
    of :func:`judge` at ``level``."""
    from apaa_jax.env.scenario_io import params_from_dict
    from apaa_jax.training.config import TrainConfig
    from apaa_jax.training.loop import run_training
    from apaa_jax.training.provenance import provenance

    chosen = _pick(record, seeds, algos)
    here = provenance()
    # One line per distinct recorded setup (a compare record holds one for all its runs).
    setups: dict = {}
    for algo in dict.fromkeys(a for a, _ in chosen):
        changed = tuple(setup_differences(record["runs"][algo].get("provenance"), here))
        if changed:
            setups.setdefault(changed, []).append(algo)
    for changed, names in setups.items():
        log(f"[{', '.join(names)}] recorded on another setup: " + "; ".join(changed))
    rows = []
    with contextlib.ExitStack() as stack:
        base = Path(out_dir) if out_dir is not None else Path(
            stack.enter_context(tempfile.TemporaryDirectory(prefix="apaa-reproduce-")))
        for n, (algo, fp) in enumerate(chosen, 1):
            run = record["runs"][algo]
            s = int(fp["seed"])
            try:
                config = TrainConfig.from_dict({**run["config"], "seed_offset": s,
                                                "num_seeds": 1, "log": "none"})
                params = params_from_dict(run["scenario"])
            except (TypeError, ValueError) as err:
                raise RecordError(f"'{record['source']}': the recorded config or scenario of "
                                  f"{algo} cannot be used: {err}") from None
            window = int(run.get("final_episodes") or _default_window(config))
            if config.network == "attention":
                from apaa_jax.training.generalist_loop import run_generalist as trainer

                length = (f"{config.generalist.iterations} "
                          "generalist iterations")
            else:
                trainer, length = run_training, f"{config.paper.episodes} episodes"
            log(f"[{algo} seed {s}] {n}/{len(chosen)}: training {length} alone")
            result = trainer(config, params, base / f"{algo}-seed{s}", overwrite=True,
                             progress=progress, log=log)
            now = seed_fingerprints(result.metrics, result.evaluations, window, s)[0]
            row = {"algo": algo, "seed": s, "recorded": fp, "now": now,
                   **compare_fingerprints(fp, now)}
            if "provenance" in run:
                row["provenance_differences"] = setup_differences(run["provenance"], here)
            rows.append(row)
    return judge(record, rows, level=level)


NOISE = ("not recorded", "unset -> ", " -> unset")
"""Setup differences that say nothing about the numbers: a key one record lacks, or a flag
unset on one side (its default) and named on the other."""


def setup_differences(stored, now) -> list[str]:
    """How setup ``now`` differs from the recorded one (CPU, ISA flags, versions, XLA flags,
    threads: :func:`~apaa_jax.training.provenance.provenance_differences`), without the
    entries in :data:`NOISE`; empty where the record holds no provenance."""
    from apaa_jax.training.provenance import provenance_differences

    if not stored:
        return []
    return [d for d in provenance_differences(stored, now) if not any(n in d for n in NOISE)]


VERDICTS = {"bit-identical": 0, "consistent": 3, "inconsistent": 1}
"""``reproduce``'s exit status for the worst verdict of its rows (2: a usage error)."""


def prediction_interval(values, level: float) -> tuple[float, float]:
    """Where one new draw from the distribution of ``values`` lies with probability
    ``level``: ``mean ± t(1 - (1 - level) / 2, n - 1) * sd * sqrt(1 + 1/n)`` (normal
    samples, ``sd`` with ``ddof = 1``, ``scipy.stats.t``). Needs ``n >= 2``."""
    from scipy import stats

    x = np.asarray(values, float)
    n = x.size
    if n < 2:
        raise ValueError(f"a prediction interval needs at least 2 values, got {n}")
    half = float(stats.t.ppf(0.5 + level / 2, n - 1) * x.std(ddof=1) * math.sqrt(1 + 1 / n))
    return float(x.mean()) - half, float(x.mean()) + half


def judge(record: dict, rows: list[dict], level: float = 0.95) -> list[dict]:
    """Each row's ``"verdict"`` (and ``"why"``):

    - ``bit-identical``: every logged number of the seed agrees to the bit;
    - ``consistent``: not bit-identical, on a setup that differs from the recorded one, and
      every final level and last evaluation of every re-run seed lies inside the recorded
      seeds' ``level`` prediction interval (:func:`prediction_interval`), Bonferroni-
      corrected over the numbers compared (each interval at ``1 - (1 - level) / m`` for
      ``m`` numbers), i.e. a draw from the recorded distribution;
    - ``inconsistent``: anything else: outside an interval, fewer than 2 recorded seeds to
      compare with, or not bit-identical on the recorded setup itself (the same program on
      the same inputs must give the same bits there).
    """
    for row in rows:
        row["verdict"], row["why"] = "bit-identical", ""
    by_algo: dict = {}
    for row in rows:
        if not row["identical"]:
            by_algo.setdefault(row["algo"], []).append(row)
    for algo, bad in by_algo.items():
        run = record["runs"][algo]
        if "provenance" in run and not bad[0].get("provenance_differences"):
            for row in bad:
                row["verdict"] = "inconsistent"
                row["why"] = "not bit-identical on the recorded setup"
            continue
        recorded = run["seeds"]
        fields = [(part, name) for part in ("final", "last_eval")
                  for name in sorted(recorded[0].get(part) or {})]
        if len(recorded) < 2 or not fields:
            for row in bad:
                row["verdict"] = "inconsistent"
                row["why"] = f"the record holds {len(recorded)} seed(s) of {algo}: no distribution"
            continue
        each = 1 - (1 - level) / (len(fields) * len(bad))
        for row in bad:
            outside = []
            for part, name in fields:
                values = [fp[part][name] for fp in recorded]
                got = (row["now"].get(part) or {}).get(name)
                lo, hi = prediction_interval(values, each)
                if got is None or not lo <= got <= hi:
                    outside.append(f"{part}.{name} {got:.6g} outside [{lo:.6g}, {hi:.6g}]"
                                   if got is not None else f"{part}.{name} missing")
            row["verdict"] = "inconsistent" if outside else "consistent"
            row["why"] = ("; ".join(outside) if outside else
                          f"{len(fields)} numbers inside the recorded {len(recorded)} seeds' "
                          f"{level:.0%} prediction intervals (Bonferroni)")
    return rows


def exit_status(rows: list[dict]) -> int:
    """The worst verdict's status (:data:`VERDICTS`): 1 if any is inconsistent, else 3 if
    any is only consistent, else 0."""
    verdicts = {r["verdict"] for r in rows}
    for v in ("inconsistent", "consistent"):
        if v in verdicts:
            return VERDICTS[v]
    return 0


def _default_window(config) -> int:
    from apaa_jax.analysis.windows import final_window

    # A generalist's curve has one row per chunk: its final level is the last chunk's.
    return 1 if config.network == "attention" else final_window(config.paper.episodes)


def format_table(rows: list[dict]) -> str:
    """The table ``reproduce`` prints: one line per (algo, seed), "bit-identical" or the
    largest difference and its field."""
    lines = ["| algo | seed | result |", "|---|---:|---|"]
    for r in rows:
        if r["identical"]:
            verdict = "bit-identical"
        elif r["field"] is None:
            logs = [n for n, same in (("metrics.csv", r["metrics_identical"]),
                                      ("eval.csv", r["eval_identical"])) if not same]
            verdict = ("differs in " + " and ".join(logs) + " rows; the final levels and "
                       "last evaluation agree")
        else:
            verdict = f"differs: largest |difference| {r['max_abs_diff']:.6g} in {r['field']}"
            if not r["metrics_identical"] or not r["eval_identical"]:
                logs = [n for n, same in (("metrics.csv", r["metrics_identical"]),
                                          ("eval.csv", r["eval_identical"])) if not same]
                verdict += " (" + ", ".join(logs) + " differ)"
        if r.get("verdict") and r["verdict"] != "bit-identical":
            verdict += f"; {r['verdict']}: {r['why']}"
        lines.append(f"| {r['algo']} | {r['seed']} | {verdict} |")
    notes = sorted({d for r in rows for d in r.get("provenance_differences", [])})
    if notes:
        lines += ["", "recorded on another setup: " + "; ".join(notes)]
    return "\n".join(lines)
