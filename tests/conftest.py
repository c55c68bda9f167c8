"""Shared test fixtures.

One persistent XLA compilation cache serves the whole test session: both pytest-xdist
workers and every subprocess a test starts (``sweep`` workers, ``jax.distributed``
processes) read and write the same directory, so a program that several tests, modules or
processes build (a tiny training chunk, an allocator's rollout, the CLI's twin of a run) is
compiled once. Compilation dominates the suite at its small sizes. A cache entry is keyed by
the program and the compiler, so it cannot change a result; a racing or unreadable entry only
costs a recompilation.

The suite compiles with XLA's cheap optimisation tier (``jax_disable_most_optimizations``):
at test sizes a program runs in well under a second and compiles in seconds, so compiling
is most of the suite's CPU: the cheap tier cut the whole suite's CPU by a quarter
(docs/testing.md). It is set before
any test module is imported, and exported for the subprocesses tests start, so every
program of a test session (fixtures, test bodies, sweep workers) is built the same way and
bit-equality between them still holds. A test whose own cost is running long programs (the
real-length invariance runs, about 2.5x slower unoptimised) is marked ``full_optimization``
and runs, subprocesses included, under XLA's default optimisation, which is what users run.
"""

import os
from pathlib import Path

import jax
import pytest

OPT_FLAG = "jax_disable_most_optimizations"
OPT_ENV = "JAX_DISABLE_MOST_OPTIMIZATIONS"


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "full_optimization: compile this test's programs with XLA's default "
        "optimisation (the suite otherwise uses the cheap tier; see tests/conftest.py)")
    jax.config.update(OPT_FLAG, True)
    os.environ[OPT_ENV] = "1"


@pytest.fixture(autouse=True)
def _optimization_tier(request):
    if request.node.get_closest_marker("full_optimization") is None:
        yield
        return
    jax.config.update(OPT_FLAG, False)
    os.environ[OPT_ENV] = "0"
    try:
        yield
    finally:
        jax.config.update(OPT_FLAG, True)
        os.environ[OPT_ENV] = "1"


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
    old_dir = jax.config.jax_compilation_cache_dir
    old_env = os.environ.get("JAX_COMPILATION_CACHE_DIR")
    jax.config.update("jax_compilation_cache_dir", str(path))
    os.environ["JAX_COMPILATION_CACHE_DIR"] = str(path)  # for subprocesses
    cc.reset_cache()
    yield
    jax.config.update("jax_compilation_cache_dir", old_dir)
    if old_env is None:
        os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)
    else:
        os.environ["JAX_COMPILATION_CACHE_DIR"] = old_env
    cc.reset_cache()


@pytest.fixture(scope="module")
def compile_cache():
    """Kept for the tests that name it: the session-wide cache above already serves them."""
    yield
