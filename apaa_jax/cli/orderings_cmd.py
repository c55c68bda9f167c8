"""``orderings``: which orderings of several ``compare`` runs survive a change of scenario
(:mod:`apaa_jax.reports.orderings`)."""

from __future__ import annotations

import json
from pathlib import Path

from apaa_jax.cli.common import UsageError, write_json
from apaa_jax.reports.orderings import orderings, render


def _load(spec: str) -> tuple[str, Path, dict]:
    name, sep, where = spec.partition("=")
    if not sep or not name or not where:
        raise UsageError(f"--compare takes NAME=DIR, got '{spec}'")
    path = Path(where)
    if path.is_dir():
        path = path / "compare_results.json"
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise UsageError(f"--compare {name}: no compare_results.json at '{path}'") from None
    except json.JSONDecodeError as err:
        raise UsageError(f"--compare {name}: '{path}' is not valid JSON ({err})") from None
    missing = [k for k in ("algos", "table10", "table9", "convergence", "eval_tcr") if k not in data]
    if missing:
        raise UsageError(f"--compare {name}: '{path}' is not a compare_results.json "
                         f"(no {', '.join(missing)})")
    return name, path, data


def run_orderings(args) -> dict:
    loaded = [_load(s) for s in args.compare]
    names = [n for n, _, _ in loaded]
    if len(loaded) < 2:
        raise UsageError(f"--compare needs at least 2 runs, got {len(loaded)}")
    if len(set(names)) != len(names):
        raise UsageError(f"--compare names must differ, got {names}")
    out = Path(args.out)
    targets = [out / "orderings.md", out / "orderings.json"]
    if any(t.exists() for t in targets) and not args.overwrite:
        raise UsageError(f"'{out}' already holds orderings files; pass --overwrite to replace them")
    table = orderings({n: d for n, _, d in loaded})
    out.mkdir(parents=True, exist_ok=True)
    sources = {n: str(p) for n, p, _ in loaded}
    write_json(targets[1], {**table, "sources": sources,
                            "command": list(getattr(args, "_argv", None) or [])})
    targets[0].write_text(render(table, sources))
    for m in table["metrics"].values():
        kept = sum(p["everywhere"] for p in m["pairs"])
        print(f"{m['label']}: {kept}/{len(m['pairs'])} pairs hold on every scenario")
    print(f"wrote {targets[0]} and {targets[1]}")
    return table
