"""Numerics profiles (:mod:`apaa_jax.training.numerics`): which profile an ``XLA_FLAGS`` text
runs under, how a profile's flags are set, the refusal once JAX has started, and a fresh
process under ``--numerics portable`` recording it and reproducing itself."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import jax.numpy as jnp
import pytest

from apaa_jax.training import numerics
from apaa_jax.training.numerics import (
    PROFILES,
    apply_profile,
    current_profile,
    default_profile,
    profile_flags,
)

ROOT = Path(__file__).resolve().parent.parent
PORTABLE = " ".join(PROFILES["portable"])


@pytest.mark.parametrize("flags, profile", [
    (None, "native"),
    ("", "native"),
    ("--xla_cpu_use_fusion_emitters=false", "native"),  # a flag no profile sets
    (PORTABLE, "portable"),
    ("--xla_cpu_use_fusion_emitters=false " + PORTABLE, "portable"),
    # One flag of the profile, or all of them with one other value: neither profile.
    ("--xla_cpu_multi_thread_eigen=false", "custom"),
    (PORTABLE.replace("max_isa=AVX2", "max_isa=AVX"), "custom"),
])
def test_current_profile_reads_xla_flags(flags, profile):
    assert current_profile(flags) == profile


def test_profile_flags_replace_the_same_flag_and_keep_the_others():
    got = profile_flags("portable", "--xla_cpu_max_isa=SSE4_2 --xla_dump_to=/tmp/d")
    assert got.split() == ["--xla_dump_to=/tmp/d", *PROFILES["portable"]]
    assert current_profile(got) == "portable"
    assert profile_flags("native", "--a=1") == "--a=1"
    with pytest.raises(ValueError, match=r"numerics profile must be one of \['native', "
                                         r"'portable'\], got 'fast'"):
        profile_flags("fast", None)


def test_default_profile_reads_the_environment(monkeypatch):
    monkeypatch.delenv(numerics.ENV_VAR, raising=False)
    assert default_profile() == "native"
    monkeypatch.setenv(numerics.ENV_VAR, "portable")
    assert default_profile() == "portable"
    monkeypatch.setenv(numerics.ENV_VAR, "exact")
    with pytest.raises(ValueError, match="APAA_NUMERICS must be one of"):
        default_profile()


def test_a_profile_cannot_change_once_jax_has_started(monkeypatch):
    jnp.ones(1).block_until_ready()  # the backend has read its flags
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_use_fusion_emitters=false")
    with pytest.raises(ValueError, match="must be chosen before JAX starts its backend"):
        apply_profile("portable")
    assert os.environ["XLA_FLAGS"] == "--xla_cpu_use_fusion_emitters=false"  # untouched
    apply_profile("native")  # nothing to change: no error
    monkeypatch.setenv("XLA_FLAGS", PORTABLE)
    apply_profile("portable")  # already so
    apply_profile("native")  # native never touches the flags, even a portable process's
    assert os.environ["XLA_FLAGS"] == PORTABLE


def test_a_profile_refused_says_why_and_how(monkeypatch):
    jnp.ones(1).block_until_ready()
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    with pytest.raises(ValueError) as err:
        apply_profile("portable")
    assert str(err.value) == (
        "numerics profile 'portable' must be chosen before JAX starts its backend (XLA reads "
        "its flags once): pass --numerics to a fresh process or set APAA_NUMERICS=portable")


def test_apply_profile_before_jax_starts_sets_xla_flags(monkeypatch):
    """What a fresh process does (the CLI applies the profile before anything computes):
    the profile's flags appended to the ones already set, a flag it sets replaced."""
    from jax._src import xla_bridge

    monkeypatch.setattr(xla_bridge, "backends_are_initialized", lambda: False)
    monkeypatch.setenv("XLA_FLAGS", "--xla_dump_to=/tmp/d --xla_cpu_max_isa=SSE4_2")
    apply_profile("portable")
    assert os.environ["XLA_FLAGS"] == "--xla_dump_to=/tmp/d " + PORTABLE
    monkeypatch.delenv("XLA_FLAGS")
    apply_profile("portable")
    assert os.environ["XLA_FLAGS"] == PORTABLE


def test_flag_values_may_hold_an_equals_sign():
    # A flag's name ends at its first '=': the rest, '=' included, is its value.
    assert numerics._flag_names("--xla_dump_to=/tmp/a=b --x") == {"--xla_dump_to": "/tmp/a=b",
                                                                  "--x": ""}
    assert profile_flags("portable", "--xla_cpu_max_isa=A=B") == PORTABLE
    assert profile_flags("portable", None) == PORTABLE
    assert profile_flags("portable", "") == PORTABLE


def _cli(*args, env=None):
    return subprocess.run([sys.executable, "experiments/run.py", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600)


def test_portable_run_records_its_profile_and_reproduce_takes_it(tmp_path):
    """A fresh process under ``--numerics portable`` runs with the profile's flags and records
    it; ``reproduce`` of that run (no ``--numerics``) re-runs under the recorded profile and
    gets the same bits."""
    env = {k: v for k, v in os.environ.items() if k != numerics.ENV_VAR}
    run = tmp_path / "run"
    done = _cli("train", "--numerics", "portable", "--algo", "ddqn", "--episodes", "4",
                "--envs", "2", "--out", str(run), "--no-progress", env=env)
    assert done.returncode == 0, done.stderr
    stored = json.loads((run / "config.json").read_text())["provenance"]
    assert stored["numerics"] == "portable"
    assert all(flag in stored["xla_flags"] for flag in PROFILES["portable"])
    again = _cli("reproduce", str(run), "--no-progress", env=env)
    assert again.returncode == 0, again.stdout + again.stderr
    assert "re-running under it" in again.stdout and "bit-identical" in again.stdout
    # A bad profile is a usage error before anything runs.
    bad = _cli("train", "--numerics", "fast", "--out", str(tmp_path / "bad"), env=env)
    assert bad.returncode == 2 and "invalid choice: 'fast'" in bad.stderr
    assert not (tmp_path / "bad").exists()


def test_a_resumed_output_folder_names_its_profile(tmp_path):
    from types import SimpleNamespace

    from apaa_jax.cli.run import _resumed_profile

    def args(out, overwrite=False):
        return SimpleNamespace(out=str(out), overwrite=overwrite)

    assert _resumed_profile(args(tmp_path / "none")) is None
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"provenance": {"numerics": "portable"}}))
    assert _resumed_profile(args(run)) == "portable"
    assert _resumed_profile(args(run, overwrite=True)) is None  # replaced, not resumed
    cmp_dir = tmp_path / "cmp"
    cmp_dir.mkdir()
    (cmp_dir / "compare_results.json").write_text(json.dumps({"provenance": {"numerics":
                                                                             "custom"}}))
    assert _resumed_profile(args(cmp_dir)) is None  # flags no profile names: the user's own
    (cmp_dir / "compare_results.json").write_text("{not json")
    assert _resumed_profile(args(cmp_dir)) is None
    assert _resumed_profile(SimpleNamespace()) is None  # a command without --out
