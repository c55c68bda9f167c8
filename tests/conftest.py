"""Shared test fixtures.

One persistent XLA compilation cache serves the whole test session: both pytest-xdist
workers and every subprocess a test starts (``sweep`` workers, ``jax.distributed``
processes) read and write the same directory, so a program that several tests, modules or
processes build (a tiny training chunk, an allocator's rollout, the CLI's twin of a run) is
compiled once. Compilation dominates the suite at its small sizes. A cache entry is keyed by
the program and the compiler, so it cannot change a result; a racing or unreadable entry only
costs a recompilation.

The suite compiles with XLA's cheap tier: JAX's ``jax_disable_most_optimizations`` (the
backend at optimisation level 0, without its expensive LLVM passes) and XLA:CPU's classic
fusion code generator (``--xla_cpu_use_fusion_emitters=false``). At test sizes a program runs
in well under a second and compiles in seconds, so compiling is most of the suite's CPU: the
first cut the whole suite's CPU by a quarter, the second two compile-bound files' by 39 %
(docs/testing.md). Both are set
before any test module is imported and exported (``JAX_DISABLE_MOST_OPTIMIZATIONS``,
``XLA_FLAGS``) to the subprocesses tests start, so every program of a test session
(fixtures, test bodies, sweep workers) is built the same way and bit-equality between them
still holds. A test whose own cost is running long programs, or that must check what users
run (the real-length invariance runs), is marked ``full_optimization``: it runs alone in a
fresh interpreter with the environment the suite was started with, so XLA's defaults build
its programs and those of the processes it starts.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import pytest

OPT_FLAG = "jax_disable_most_optimizations"
OPT_ENV = "JAX_DISABLE_MOST_OPTIMIZATIONS"
CHEAP_XLA_FLAGS = "--xla_cpu_use_fusion_emitters=false"
# Set in the fresh interpreter that runs one ``full_optimization`` test: its node id.
CLEAN_RUN_ENV = "APAA_TEST_CLEAN_RUN"
# The variables the cheap tier sets, as the suite was started with them (JSON, null: unset).
# Kept in the environment because xdist workers start from the controller's, tier included.
TIER_VARS = (OPT_ENV, "XLA_FLAGS")
SAVED_ENV = "APAA_TEST_ENV_BEFORE_TIER"


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "full_optimization: run this test in a fresh interpreter with XLA's "
        "default optimisation (the suite otherwise uses the cheap tier; see tests/conftest.py)")
    if os.environ.get(CLEAN_RUN_ENV):
        return
    if SAVED_ENV not in os.environ:
        os.environ[SAVED_ENV] = json.dumps({k: os.environ.get(k) for k in TIER_VARS})
    jax.config.update(OPT_FLAG, True)
    os.environ[OPT_ENV] = "1"
    flags = os.environ.get("XLA_FLAGS", "")
    if CHEAP_XLA_FLAGS not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {CHEAP_XLA_FLAGS}".strip()


def clean_env() -> dict:
    """This process's environment with the cheap tier's variables as the suite found them."""
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("PYTEST_XDIST", "PYTEST_ADDOPTS", "PYTEST_CURRENT_TEST"))}
    for k, v in json.loads(os.environ.get(SAVED_ENV, "{}")).items():
        if v is None:
            env.pop(k, None)
        else:
            env[k] = v
    return env


@pytest.hookimpl(tryfirst=True)
def pytest_pyfunc_call(pyfuncitem):
    """A ``full_optimization`` test's body runs in a child ``pytest`` on its node id alone,
    started with the suite's original environment (XLA's flags, no cheap tier)."""
    if pyfuncitem.get_closest_marker("full_optimization") is None:
        return None
    if os.environ.get(CLEAN_RUN_ENV) == pyfuncitem.nodeid:
        return None  # the child: run the body here
    env = clean_env()
    env[CLEAN_RUN_ENV] = pyfuncitem.nodeid
    base = pyfuncitem.config._tmp_path_factory.mktemp("clean-run")  # noqa: SLF001
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:xdist",
         f"--basetemp={base}", pyfuncitem.nodeid],
        cwd=pyfuncitem.config.rootpath, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        pytest.fail(f"{pyfuncitem.nodeid} under XLA's defaults (exit {proc.returncode}):\n"
                    f"{proc.stdout[-6000:]}\n{proc.stderr[-3000:]}", pytrace=False)
    return True


def _session_cache_dir(config) -> Path:
    """A directory shared by the controller and every xdist worker of this run."""
    worker = os.environ.get("PYTEST_XDIST_TESTRUNUID")
    base = Path(config._tmp_path_factory.getbasetemp())  # noqa: SLF001
    # Workers get basetemp/popen-gwN; the controller's basetemp is their parent.
    root = base.parent if worker and base.name.startswith("popen-gw") else base
    return root / "xla_cache"


@pytest.fixture(scope="session", autouse=True)
def _shared_compile_cache(request):
    from jax.experimental.compilation_cache import compilation_cache as cc

    path = _session_cache_dir(request.config)
    path.mkdir(parents=True, exist_ok=True)
    # Every program is cached, not only those that took JAX's default 1 s to compile: under
    # the cheap tier most do not, and the subprocesses (sweep workers, CLI children) build
    # many of the same small programs (test_sweep.py + test_reproduce.py: 9 % less CPU).
    settings = {"jax_compilation_cache_dir": str(path),
                "jax_persistent_cache_min_compile_time_secs": 0.0}
    old = {name: (getattr(jax.config, name), os.environ.get(name.upper())) for name in settings}
    for name, value in settings.items():
        jax.config.update(name, value)
        os.environ[name.upper()] = str(value)  # for subprocesses
    cc.reset_cache()
    yield
    for name, (value, env) in old.items():
        jax.config.update(name, value)
        if env is None:
            os.environ.pop(name.upper(), None)
        else:
            os.environ[name.upper()] = env
    cc.reset_cache()


@pytest.fixture(scope="module")
def compile_cache():
    """Kept for the tests that name it: the session-wide cache above already serves them."""
    yield
