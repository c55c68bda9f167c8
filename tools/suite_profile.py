"""Where the test suite's time goes: a pytest plugin and its summary.

Run the suite with the plugin (``tools`` on the path), then summarise::

    PYTHONPATH=tools SUITE_PROFILE=/tmp/prof/run .venv/bin/python -m pytest -q -n 2 \\
        --dist loadgroup -p suite_profile tests
    .venv/bin/python tools/suite_profile.py /tmp/prof/run --out docs/suite_time/DATE.json

Per test it records the wall time, the process's CPU time, and JAX's own compile events in
that process (``jax.monitoring``: tracing, lowering to MLIR, XLA's backend compile, and the
compile time the persistent cache saved). Subprocesses a test starts (sweep workers, the
fresh interpreter of a ``full_optimization`` test) are not seen: their time shows only as the
test's wall time.
"""

from __future__ import annotations

import argparse
import collections
import glob
import json
import os
import sys
import time

import pytest

EVENTS = {"/jax/core/compile/backend_compile_duration": "backend_compile_s",
          "/jax/core/compile/jaxpr_trace_duration": "trace_s",
          "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower_s",
          "/jax/compilation_cache/compile_time_saved_sec": "cache_saved_s"}
_acc: collections.Counter = collections.Counter()
_rows: list = []


def _listener(event, duration, **_):
    name = EVENTS.get(event)
    if name:
        _acc[name] += duration


def pytest_configure(config):
    import jax.monitoring

    jax.monitoring.register_event_duration_secs_listener(_listener)


@pytest.hookimpl(hookwrapper=True, tryfirst=True)
def pytest_runtest_protocol(item, nextitem):
    _acc.clear()
    t, c = time.perf_counter(), time.process_time()
    yield
    _rows.append({"test": item.nodeid, "wall_s": time.perf_counter() - t,
                  "cpu_s": time.process_time() - c, **dict(_acc)})


def pytest_sessionfinish(session):
    prefix = os.environ.get("SUITE_PROFILE")
    if not prefix or not _rows:
        return
    worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
    with open(f"{prefix}.{worker}.jsonl", "w") as f:
        for r in _rows:
            f.write(json.dumps(r) + "\n")


def summarize(prefix: str) -> dict:
    """Per-file and total sums of every worker's rows under ``prefix``."""
    rows = [json.loads(line) for p in sorted(glob.glob(f"{prefix}.*.jsonl")) for line in open(p)]
    keys = ("wall_s", "cpu_s", *EVENTS.values())
    files: dict = collections.defaultdict(lambda: dict.fromkeys(("tests", *keys), 0))
    for r in rows:
        f = files[r["test"].split("::")[0]]
        f["tests"] += 1
        for k in keys:
            f[k] += r.get(k, 0.0)
    total = {k: sum(f[k] for f in files.values()) for k in ("tests", *keys)}
    order = sorted(files, key=lambda name: -files[name]["wall_s"])
    return {"files": {n: files[n] for n in order}, "total": total}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("prefix", help="the SUITE_PROFILE prefix the suite ran with")
    ap.add_argument("--out", help="write the summary here (JSON)")
    ap.add_argument("--note", default="", help="stored with the summary (commit, machine)")
    args = ap.parse_args(argv)
    res = summarize(args.prefix)
    if not res["files"]:
        print(f"no profile rows under '{args.prefix}'", file=sys.stderr)
        return 2
    cols = ("tests", "wall_s", "cpu_s", "backend_compile_s", "trace_s", "lower_s", "cache_saved_s")
    print(f"{'file':44s}" + "".join(f"{c:>18s}" for c in cols))
    for name, f in [*res["files"].items(), ("TOTAL", res["total"])]:
        print(f"{name:44s}" + "".join(f"{f[c]:>18.1f}" if c != "tests" else f"{f[c]:>18d}"
                                       for c in cols))
    if args.out:
        res["note"] = args.note
        with open(args.out, "w") as fh:
            json.dump(res, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
