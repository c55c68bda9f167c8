"""Mutation testing of one module with its fast test subset (docs/testing.md).

    python tools/mutation.py rewards            # mutate apaa_jax/env/rewards.py
    python tools/mutation.py amendment --max-children 1
    python tools/mutation.py --list

The module names and their test subsets are ``[tool.apaa_mutation.modules]`` of
``pyproject.toml``. The run happens in a scratch copy of the project (``--workdir``, default
``/tmp/apaa-mutmut/<module>``): ``mutmut`` 3 copies that into its own ``mutants/`` and the
working tree is never touched. The copy gets a root ``conftest.py`` that clears JAX's trace
caches before every test of mutmut's in-process runs (its coverage "stats" run and its
"forced fail" check): a jitted function traced by an
earlier test is not traced again, so without it mutmut would not see that a later test calls
the code and would skip that test for the function's mutants.

Two runners:

* ``--runner inprocess`` (the default): mutmut generates the mutants, then one long-lived
  Python process tests them all. mutmut's trampolines pick the active mutant at call time
  (``set_mutant_under_test``), so between mutants it only clears JAX's trace caches and calls
  ``pytest.main`` on the subset again: no JAX import and no test collection per mutant, about
  20x faster than a fresh process each. A watchdog kills a mutant that runs past
  ``--timeout`` (a mutated loop bound can spin inside a compiled program, where no Python
  signal reaches it), records it as a timeout (which mutmut counts as killed) and restarts
  the process at the next mutant. A clean run must pass and a forced failure must fail
  first, or the run stops.
* ``--runner mutmut``: ``mutmut run``, a fresh process per mutant (spawn).

At the end it prints mutants, killed and survived per file and the diff of every survivor,
and writes them to ``<workdir>/summary.json``; the exit codes are also written into
mutmut's ``.meta`` files, so ``mutmut results`` and ``mutmut show`` read them.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent
COPY = ("apaa_jax", "tests", "benchmarks", "experiments", "docs", "README.md")
"""What the scratch copy holds: the package, its tests, and what tests read (docs, README)."""
CONFTEST = '''"""Written by tools/mutation.py: fresh traces for mutmut's in-process runs."""

import os

import pytest


@pytest.fixture(autouse=True)
def _fresh_jax_traces():
    if os.environ.get("MUTANT_UNDER_TEST") in ("stats", "fail"):
        import jax

        jax.clear_caches()
    yield
'''


GENERATE = """
import os
from mutmut.__main__ import create_mutants, store_lines_covered_by_tests
from mutmut.configuration import config, get_mutants_dir
from mutmut.mutation.trampoline import set_mutant_under_test
from mutmut.utils.file_utils import copy_also_copy_files, copy_src_dir, setup_source_paths
set_mutant_under_test("mutant_generation")
config()
os.makedirs(get_mutants_dir(), exist_ok=True)
copy_src_dir()
copy_also_copy_files()
setup_source_paths()
store_lines_covered_by_tests()
create_mutants(1)
"""
"""mutmut's own mutant generation, the first stage of ``mutmut run``."""

RUNNER = """
import json, os, sys, time
sys.path.insert(0, os.getcwd())
import jax
import pytest
from mutmut.mutation.trampoline import set_dependency_tracking_depth, set_mutant_under_test
from mutmut.configuration import config
from mutmut.state import state
# mutmut reads its config on the first hit, from the working directory: a test that changes
# directory first (the README example runs in a temporary one) would leave it unfound, and
# mutmut then records no hit for the rest of the process. Read here, it is cached.
config()
tests, names, log, select = json.loads(sys.argv[1])
opts = ["-x", "-q", "-p", "no:cacheprovider", "-p", "no:randomly", "-W", "ignore",
        "--no-header", "-o", "addopts="]


class Watch:
    def __init__(self):
        self.ids, self.failed, self.hits = [], None, {}

    def pytest_collection_finish(self, session):
        self.ids = [item.nodeid for item in session.items]

    def pytest_runtest_logstart(self, nodeid, location):
        state()._stats.clear()

    def pytest_runtest_logfinish(self, nodeid, location):
        self.hits[nodeid] = set(state()._stats)

    def pytest_runtest_logreport(self, report):
        if report.failed and self.failed is None:
            self.failed = report.nodeid


def _recorded():
    # The coverage and the killers an earlier process of this run logged: after a timeout
    # the process restarts, and the coverage run is not repeated.
    cov, kills = None, {}
    with open(log) as f:
        for line in f:
            rec = json.loads(line)
            if "covering" in rec:
                cov = rec
            elif rec.get("by"):
                kills[rec["name"].rsplit("__mutmut_", 1)[0]] = rec["by"]
    return cov, kills


cov, killer = _recorded() if os.path.exists(log) else (None, {})
if cov is None:
    seen = Watch()
    set_mutant_under_test("")
    pytest.main([*tests, "--collect-only", *opts], plugins=[seen])
    order = seen.ids
    cover = Watch()
    set_mutant_under_test("stats")
    set_dependency_tracking_depth(-1)
    t0 = time.time()
    # In "stats" mode every trampoline runs the unmutated code, so this run is also the
    # clean run: its exit code is the "clean" result.
    stats_rc = int(pytest.main([*order, *(o for o in opts if o != "-x")], plugins=[cover]))
    covering = {}
    for nodeid in order:
        for fn in cover.hits.get(nodeid, ()):
            covering.setdefault(fn, []).append(nodeid)
    cov = {"covering": covering, "order": order, "stats_rc": stats_rc, "s": time.time() - t0}
    with open(log, "a") as out:
        out.write(json.dumps(cov) + "\\n")
order, covering = cov["order"], cov["covering"]
with open(log, "a") as out:
    if "clean" in names:
        out.write(json.dumps({"name": "clean", "rc": cov["stats_rc"], "s": cov["s"], "by": None,
                              "tests": len(order)}) + "\\n")
        names = [n for n in names if n != "clean"]
    for name in names:
        out.write(json.dumps({"start": name, "t": time.time()}) + "\\n")
        out.flush()
        fn = name.rsplit("__mutmut_", 1)[0]
        ids = order if name in ("clean", "fail") or not select else covering.get(fn, [])
        first = killer.get(fn)
        if first is not None:
            ids = [first, *(i for i in ids if i != first)]
        if not ids:
            out.write(json.dumps({"name": name, "rc": 33, "s": 0.0, "by": None}) + "\\n")
            continue
        set_mutant_under_test(name if name != "clean" else "")
        jax.clear_caches()
        watch = Watch()
        t0 = time.time()
        # No tracebacks: pytest renders one through the whole mutated module (100,000 lines
        # for a large one), about 20 s a killed mutant; only the exit code is kept.
        rc = int(pytest.main([*ids, *opts, "--tb=no"], plugins=[watch]))
        if watch.failed:
            killer[fn] = watch.failed
        out.write(json.dumps({"name": name, "rc": rc, "s": time.time() - t0,
                              "by": watch.failed, "tests": len(ids)}) + "\\n")
        out.flush()
"""
"""The long-lived test process of ``--runner inprocess``: ``[tests, mutant names, log,
select]``.

The subset is collected once into node ids and run once with mutmut's trampolines recording
which mutated functions each test calls (``stats``; the copy's conftest clears JAX's trace
caches before each test, so a jitted function is traced, and seen, in every test that calls
it); that run is also the clean run, and its coverage is logged, so a process restarted
after a timeout does not repeat it. A mutant then runs only the tests that call its
function (none: mutmut's "no tests", 33), and the test that killed the function's last
mutant runs first: mutants of one function mostly fall to the same test, so with ``-x`` a
killed mutant costs one test. A function that only a module fixture calls is credited to the first test that builds the fixture, so a
mutant there may be reported surviving that a later test would kill; rerunning the
survivors with ``--every-test`` settles those (it can only under-count kills)."""

TIMEOUT_EXIT_CODE = 36
"""mutmut's exit code for a timeout (counted as killed)."""
CLEAN_TIMEOUT_FACTOR = 20
"""The clean and forced-fail runs may take this many ``--timeout``s."""


def _toml_list(items) -> str:
    return "[" + ", ".join(json.dumps(str(x)) for x in items) + "]"


def _pyproject(base: dict, module: dict) -> str:
    mm = dict(base["tool"]["mutmut"])
    mm["only_mutate"] = module["mutate"]
    mm["pytest_add_cli_args_test_selection"] = module["tests"]
    mm["also_copy"] = [*mm.get("also_copy", []), "conftest.py"]
    lines = ["[tool.pytest.ini_options]"]
    for k, v in base["tool"]["pytest"]["ini_options"].items():
        lines.append(f"{k} = {_toml_list(v) if isinstance(v, list) else json.dumps(v)}")
    lines += ["", "[tool.mutmut]"]
    for k, v in mm.items():
        lines.append(f"{k} = {_toml_list(v) if isinstance(v, list) else json.dumps(v)}")
    return "\n".join(lines) + "\n"


def prepare(name: str, workdir: Path) -> Path:
    base = tomllib.loads((ROOT / "pyproject.toml").read_text())
    modules = base["tool"]["apaa_mutation"]["modules"]
    if name not in modules:
        raise SystemExit(f"unknown module {name!r}; one of {sorted(modules)}")
    if workdir.exists():
        shutil.rmtree(workdir)
    workdir.mkdir(parents=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "mutants")
    for d in COPY:
        if (ROOT / d).is_dir():
            shutil.copytree(ROOT / d, workdir / d, ignore=ignore)
        else:
            shutil.copy2(ROOT / d, workdir / d)
    (workdir / "pyproject.toml").write_text(_pyproject(base, modules[name]))
    (workdir / "conftest.py").write_text(CONFTEST)
    return workdir


def summarize(workdir: Path) -> dict:
    from mutmut.stats import status_by_exit_code  # noqa: PLC0415

    files = {}
    for meta in sorted((workdir / "mutants").rglob("*.py.meta")):
        data = json.loads(meta.read_text())
        codes = data.get("exit_code_by_key", {})
        status = {k: status_by_exit_code.get(v, str(v)) for k, v in codes.items()}
        rel = str(meta.relative_to(workdir / "mutants"))[: -len(".meta")]
        files[rel] = {
            "mutants": len(status),
            "killed": sum(s == "killed" for s in status.values()),
            "survived": sorted(k for k, s in status.items() if s == "survived"),
            "other": {k: s for k, s in status.items() if s not in ("killed", "survived")},
        }
    return files


def _meta_files(workdir: Path) -> list[Path]:
    return sorted((workdir / "mutants").rglob("*.py.meta"))


def sample_mutants(names: list[str], fraction: float, seed: int) -> list[str]:
    """A uniform random share of each file's mutants, the same for the same seed: a file
    too slow to test whole is measured on this sample (``--sample``), and its score gets a
    binomial interval (:func:`score_interval`)."""
    import random
    import re

    by_file: dict[str, list[str]] = {}
    for n in names:
        by_file.setdefault(re.split(r"\.x[_\u01c1]", n, maxsplit=1)[0], []).append(n)
    rng = random.Random(seed)
    picked = set()
    for group in by_file.values():
        picked.update(rng.sample(group, max(1, round(fraction * len(group)))))
    return [n for n in names if n in picked]


def score_interval(killed: int, scored: int, level: float = 0.95) -> tuple[float, float]:
    """Clopper-Pearson interval of the kill rate behind ``killed`` of ``scored`` sampled
    non-equivalent mutants."""
    from scipy.stats import binomtest  # noqa: PLC0415

    ci = binomtest(killed, scored).proportion_ci(confidence_level=level, method="exact")
    return float(ci.low), float(ci.high)


def _clean_failed(rc: int, workdir: Path) -> SystemExit:
    return SystemExit(f"the unmutated code fails its tests (pytest exit {rc}); run the subset "
                      f"in {workdir / 'mutants'} to see which test")


def run_inprocess(workdir: Path, tests: list[str], timeout: float, env: dict,
                  patterns: list[str] | None = None, select: bool = True,
                  sample: float | None = None, sample_seed: int = 0) -> int:
    """Generate the mutants with mutmut, then test them all in one process (module doc).
    With ``patterns``, only the mutants whose names match one; with ``sample``, that share
    of each file's (:func:`sample_mutants`). The others are left out of the ``.meta``
    files' results (``not checked``)."""
    import fnmatch

    subprocess.run([sys.executable, "-c", GENERATE], cwd=workdir, env=env, check=True)
    metas = {m: json.loads(m.read_text()) for m in _meta_files(workdir)}
    names = [k for d in metas.values() for k in d["exit_code_by_key"]]
    if patterns:
        names = [n for n in names if any(fnmatch.fnmatch(n, p) or n.endswith(p) for p in patterns)]
        if not names:
            raise SystemExit(f"no mutant matches {patterns}")
    if sample is not None:
        names = sample_mutants(names, sample, sample_seed)
    print(f"{len(names)} mutants in {len(metas)} files; tests: {' '.join(tests)}", flush=True)
    log = workdir / "inprocess.jsonl"
    log.unlink(missing_ok=True)
    results: dict[str, int] = {}
    todo = ["clean", "fail", *names]
    t_start = time.time()
    while todo:
        proc = subprocess.Popen([sys.executable, "-c", RUNNER, json.dumps([tests, todo, str(log), select])],
                                cwd=workdir / "mutants", env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        current, started = None, time.time()
        while proc.poll() is None:
            time.sleep(0.5)
            for line in log.read_text().splitlines() if log.exists() else []:
                rec = json.loads(line)
                if "rc" in rec and rec["name"] not in results:
                    results[rec["name"]] = rec["rc"]
                    if rec["name"] == "clean" and rec["rc"] != 0:
                        # Every kill after a failing clean run would be the clean failure's.
                        proc.kill()
                        proc.wait()
                        raise _clean_failed(rec["rc"], workdir)
                    done = len([n for n in results if n not in ("clean", "fail")])
                    if done and done % 10 == 0:
                        print(f"  {done}/{len(names)} tested, {time.time() - t_start:.0f} s",
                              flush=True)
                elif "start" in rec and rec["start"] not in results:
                    if rec["start"] != current:
                        current, started = rec["start"], rec["t"]
            # The forced-fail run (and the clean run, when its result is not the coverage
            # run's) covers the whole subset: it gets what that may need on a busy machine.
            limit = timeout * CLEAN_TIMEOUT_FACTOR if current in ("clean", "fail") else timeout
            if current is not None and current not in results and time.time() - started > limit:
                proc.kill()
                proc.wait()
                if current in ("clean", "fail"):
                    raise SystemExit(f"the {current} run took over {limit:.0f} s: raise --timeout")
                results[current] = TIMEOUT_EXIT_CODE
                print(f"  {current}: timeout after {timeout:.0f} s", flush=True)
        for line in log.read_text().splitlines() if log.exists() else []:
            rec = json.loads(line)
            if "rc" in rec:
                results.setdefault(rec["name"], rec["rc"])
        if proc.returncode not in (0, -9) and current is not None and current not in results:
            results[current] = proc.returncode  # the process died on this mutant
        if results.get("clean", 0) != 0:
            raise _clean_failed(results["clean"], workdir)
        if "fail" in results and results["fail"] == 0:
            raise SystemExit("the forced failure passed: the tests do not run the mutated code")
        todo = [n for n in todo if n not in results]
    for meta, data in metas.items():
        for k in data["exit_code_by_key"]:
            data["exit_code_by_key"][k] = results.get(k)
        meta.write_text(json.dumps(data, indent=4))
    print(f"{len(names)} mutants tested in {time.time() - t_start:.0f} s", flush=True)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("module", nargs="?")
    ap.add_argument("--list", action="store_true", help="list the modules and their tests")
    ap.add_argument("--max-children", type=int, default=1)
    ap.add_argument("--workdir", type=Path)
    ap.add_argument("--runner", choices=("inprocess", "mutmut"), default="inprocess")
    ap.add_argument("--mutants", nargs="+", default=None, metavar="PATTERN",
                    help="test only the mutants whose names match (fnmatch), e.g. the "
                         "survivors of a previous run (inprocess runner)")
    ap.add_argument("--tests", nargs="+", default=None, metavar="ARG",
                    help="pytest arguments that replace the module's test subset, e.g. whole "
                         "files to check the survivors of a fast run (inprocess runner)")
    ap.add_argument("--every-test", action="store_true",
                    help="run every test of the subset for each mutant, not only the tests "
                         "that call its function (inprocess runner)")
    ap.add_argument("--sample", type=float, default=None, metavar="FRACTION",
                    help="test only this random share (0 < FRACTION <= 1) of each file's "
                         "mutants, e.g. 0.25 where a whole file does not fit the machine "
                         "(inprocess runner)")
    ap.add_argument("--sample-seed", type=int, default=0,
                    help="the seed that picks --sample's mutants")
    ap.add_argument("--timeout", type=float, default=120.0,
                    help="seconds one mutant's tests may take (inprocess runner)")
    args = ap.parse_args(argv)
    if args.sample is not None and not 0 < args.sample <= 1:
        ap.error(f"--sample must be in (0, 1], got {args.sample}")
    if args.list or not args.module:
        base = tomllib.loads((ROOT / "pyproject.toml").read_text())
        for k, v in base["tool"]["apaa_mutation"]["modules"].items():
            print(f"{k:12s} {' '.join(v['mutate'])}  <-  {' '.join(v['tests'])}")
        return 0
    workdir = args.workdir or Path("/tmp/apaa-mutmut") / args.module
    prepare(args.module, workdir)
    mutmut = Path(sys.executable).with_name("mutmut")
    env = dict(os.environ, PYTHONHASHSEED="0")
    if args.runner == "inprocess":
        base = tomllib.loads((ROOT / "pyproject.toml").read_text())
        tests = args.tests or base["tool"]["apaa_mutation"]["modules"][args.module]["tests"]
        rc = run_inprocess(workdir, tests, args.timeout, env, args.mutants,
                           select=not args.every_test, sample=args.sample,
                           sample_seed=args.sample_seed)
    else:
        rc = subprocess.call([str(mutmut), "run", "--max-children", str(args.max_children)],
                             cwd=workdir, env=env)
    files = summarize(workdir)
    for path, f in files.items():
        print(f"{path}: {f['mutants']} mutants, {f['killed']} killed, "
              f"{len(f['survived'])} survived, {len(f['other'])} other")
        for name in f["survived"]:
            diff = subprocess.run([str(mutmut), "show", name], cwd=workdir, env=env,
                                  capture_output=True, text=True).stdout
            print(diff)
        unchecked = sum(s == "not checked" for s in f["other"].values())
        if unchecked:
            tested = f["mutants"] - unchecked
            print(f"    {unchecked} not checked (left out by --mutants or --sample)")
            if tested:
                low, high = score_interval(f["killed"], tested)
                print(f"    kill rate of the {tested} tested: {f['killed'] / tested:.1%} "
                      f"(95% interval {low:.1%}-{high:.1%}, before equivalents)")
        for name, s in f["other"].items():
            if s != "not checked":
                print(f"    {name}: {s}")
    (workdir / "summary.json").write_text(json.dumps(files, indent=1))
    return rc


if __name__ == "__main__":
    sys.exit(main())
