"""Provenance of a run (:mod:`apaa_jax.training.provenance`): what is recorded, and the
differences a resume or a reproduction lists."""

from __future__ import annotations

import json

import jax
import jaxlib
import numpy as np

from apaa_jax.training import provenance as prov
from apaa_jax.training.provenance import provenance, provenance_differences

KEYS = {"python", "numpy", "jax", "jaxlib", "numerics", "xla_flags", "jax_config", "backend", "devices",
        "device_kind", "machine", "cpu_model", "cpu_flags_sha256", "cpu_flags"}


def test_provenance_records_versions_flags_and_machine(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")
    p = provenance()
    assert set(p) == KEYS
    assert p["jax"] == jax.__version__ and p["jaxlib"] == jaxlib.__version__
    assert p["numpy"] == np.__version__
    assert p["xla_flags"] == "--xla_cpu_multi_thread_eigen=false"
    assert p["numerics"] == "custom"  # one of the portable profile's flags, not all
    assert p["jax_config"]["jax_enable_x64"] is False
    # Flags with a context manager, which jax.config.read refuses (they once read None).
    assert p["jax_config"]["jax_default_prng_impl"] == "threefry2x32"
    assert p["jax_config"]["jax_disable_jit"] is False
    assert p["jax_config"]["jax_threefry_partitionable"] is True
    assert p["jax_config"]["jax_numpy_dtype_promotion"] == "standard"
    assert "jax_default_matmul_precision" in p["jax_config"]
    # The optimisation tier changes a run's numbers: its actual value, both ways.
    tier = jax.config.read("jax_disable_most_optimizations")
    assert p["jax_config"]["jax_disable_most_optimizations"] is tier
    jax.config.update("jax_disable_most_optimizations", not tier)
    try:
        assert provenance()["jax_config"]["jax_disable_most_optimizations"] is (not tier)
    finally:
        jax.config.update("jax_disable_most_optimizations", tier)
    assert p["backend"] == jax.default_backend() and p["devices"] >= 1
    assert p["cpu_model"] and len(p["cpu_flags_sha256"]) == 16
    assert p["cpu_flags"] == sorted(p["cpu_flags"])
    assert json.loads(json.dumps(p)) == p  # config.json stores it as it is
    monkeypatch.delenv("XLA_FLAGS")
    assert provenance()["xla_flags"] is None


def test_cpu_model_and_flags_from_cpuinfo(tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nmodel name\t: Test CPU @ 3GHz\nflags\t\t: sse2 avx2 fma\n\n"
                    "processor\t: 1\nmodel name\t: Other\nflags\t\t: sse2\n")
    assert prov._cpu(info) == ("Test CPU @ 3GHz", ["avx2", "fma", "sse2"])
    arm = tmp_path / "arm"
    arm.write_text("processor\t: 0\nFeatures\t: fp asimd sve\n")
    model, flags = prov._cpu(arm)
    assert flags == ["asimd", "fp", "sve"] and model  # platform fallback for the model
    model, flags = prov._cpu(tmp_path / "missing")
    assert flags == [] and isinstance(model, str)
    # A byte that is not UTF-8 (some firmware writes Latin-1 names) is replaced, not fatal.
    latin = tmp_path / "latin"
    latin.write_bytes(b"model name\t: Caf\xe9 CPU\nflags\t: avx2 sse2\n")
    assert prov._cpu(latin) == ("Caf\ufffd CPU", ["avx2", "sse2"])


def test_no_differences_against_itself():
    p = provenance()
    assert provenance_differences(p, json.loads(json.dumps(p))) == []


def test_differences_listed_readably():
    old = {"python": "3.11.7", "jax": "0.4.30", "jaxlib": "0.4.30", "xla_flags": None,
           "jax_config": {"jax_enable_x64": False, "jax_default_matmul_precision": None},
           "cpu_model": "A", "cpu_flags_sha256": "1", "cpu_flags": ["avx2", "avx512f", "sse2"]}
    new = {**old, "jaxlib": "0.4.31", "xla_flags": "--xla_cpu_multi_thread_eigen=false",
           "jax_config": {"jax_enable_x64": True, "jax_default_matmul_precision": None},
           "cpu_model": "B", "cpu_flags_sha256": "2", "cpu_flags": ["avx2", "fma", "sse2"],
           "machine": "x86_64"}
    diffs = provenance_differences(old, new)
    assert "jaxlib 0.4.30 -> 0.4.31" in diffs
    assert "XLA_FLAGS unset -> --xla_cpu_multi_thread_eigen=false" in diffs
    assert "jax.config.jax_enable_x64 False -> True" in diffs
    assert "CPU model A -> B" in diffs
    assert "CPU flags: +fma -avx512f" in diffs
    assert "machine not recorded before" in diffs
    assert not any("jax " in d or "python" in d for d in diffs)
    assert not any("digest" in d for d in diffs)  # the flags themselves are listed
    assert provenance_differences({}, new)  # an older record: every key is new


def test_a_flag_one_record_lacks_reads_as_unset():
    old = {"jax_config": {"jax_a": None, "jax_b": False}}
    new = {"jax_config": {"jax_b": False, "jax_c": True}}
    # jax_a: unset in one, absent in the other (no entry); jax_c: absent, then set.
    assert provenance_differences(old, new) == ["jax.config.jax_c unset -> True"]
    assert provenance_differences(new, old) == ["jax.config.jax_c True -> unset"]
