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

At the end it prints mutants, killed and survived per file and the diff of every survivor,
and writes them to ``<workdir>/summary.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent
COPY = ("apaa_jax", "tests", "benchmarks", "experiments")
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
        shutil.copytree(ROOT / d, workdir / d, ignore=ignore)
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("module", nargs="?")
    ap.add_argument("--list", action="store_true", help="list the modules and their tests")
    ap.add_argument("--max-children", type=int, default=1)
    ap.add_argument("--workdir", type=Path)
    args = ap.parse_args(argv)
    if args.list or not args.module:
        base = tomllib.loads((ROOT / "pyproject.toml").read_text())
        for k, v in base["tool"]["apaa_mutation"]["modules"].items():
            print(f"{k:12s} {' '.join(v['mutate'])}  <-  {' '.join(v['tests'])}")
        return 0
    workdir = args.workdir or Path("/tmp/apaa-mutmut") / args.module
    prepare(args.module, workdir)
    mutmut = Path(sys.executable).with_name("mutmut")
    env = dict(os.environ, PYTHONHASHSEED="0")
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
        for name, s in f["other"].items():
            print(f"    {name}: {s}")
    (workdir / "summary.json").write_text(json.dumps(files, indent=1))
    return rc


if __name__ == "__main__":
    sys.exit(main())
