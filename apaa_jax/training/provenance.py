"""Where a run's numbers were computed: library versions, XLA flags, JAX numerics flags and
the machine (:func:`provenance`), and what changed since (:func:`provenance_differences`).

Bit-identical results need the same program compiled by the same compiler for the same
machine: a different jaxlib, another ``XLA_FLAGS``, ``jax_enable_x64`` or a CPU with other
vector instructions (XLA's CPU backend compiles for the features it finds) may round some
operation differently, and training amplifies one ulp into a different run. A run records
its provenance so that a resume or a reproduction can say which of these changed.
"""

from __future__ import annotations

import hashlib
import os
import platform
import sys
from pathlib import Path

JAX_FLAGS = ("jax_enable_x64", "jax_default_matmul_precision", "jax_default_prng_impl",
             "jax_threefry_partitionable", "jax_numpy_dtype_promotion", "jax_disable_jit",
             "jax_disable_most_optimizations")
"""``jax.config`` flags that can change the numbers a program computes."""

CPUINFO = Path("/proc/cpuinfo")

_ORDER = ("python", "numpy", "jax", "jaxlib", "numerics", "xla_flags", "jax_config", "backend",
          "devices", "device_kind", "machine", "cpu_model", "cpu_flags_sha256", "cpu_flags")
"""The keys of :func:`provenance`, in the order differences are listed."""
_LABELS = {"numerics": "numerics profile", "xla_flags": "XLA_FLAGS", "device_kind": "device kind",
           "cpu_model": "CPU model", "cpu_flags_sha256": "CPU flags digest",
           "cpu_flags": "CPU flags"}


def _cpu(cpuinfo: Path = CPUINFO) -> tuple[str, list[str]]:
    """``(model name, sorted feature flags)`` of the first CPU: ``/proc/cpuinfo`` on Linux
    (``flags``, or ``Features`` on ARM), else ``platform.processor()`` and no flags."""
    model, flags = "", []
    try:
        text = cpuinfo.read_text(errors="replace")
    except OSError:
        text = ""
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip().lower()
        if key in ("model name", "hardware", "cpu model") and not model:
            model = value.strip()
        elif key in ("flags", "features") and not flags:
            flags = sorted(set(value.split()))
        if model and flags:
            break
    return model or platform.processor() or platform.machine(), flags


def jax_config() -> dict:
    """``{flag: value}`` of :data:`JAX_FLAGS` now (JSON values; ``None``: no such flag)."""
    return {name: _jsonable(_flag(name)) for name in JAX_FLAGS}


def _flag(name: str):
    """A ``jax.config`` flag's value, ``None`` if this JAX has no such flag. Attribute access
    first: ``jax.config.read`` refuses the flags that have a context manager
    (``jax_default_prng_impl``, ``jax_disable_jit``, ...). Then ``read``: attribute access
    misses flags defined outside ``jax.config``'s own module
    (``jax_disable_most_optimizations`` is defined by the compiler's)."""
    import jax

    try:
        return getattr(jax.config, name)
    except AttributeError:
        pass
    try:
        return jax.config.read(name)
    except (AttributeError, LookupError):
        return None


def provenance() -> dict:
    """What the numbers of a run computed now depend on, as JSON.

    Keys: ``python``, ``numpy``, ``jax``, ``jaxlib`` (versions); ``numerics`` (the
    profile ``XLA_FLAGS`` runs under, :func:`~apaa_jax.training.numerics.current_profile`:
    ``native``, ``portable`` or ``custom``); ``xla_flags`` (the
    ``XLA_FLAGS`` environment variable, ``None`` if unset); ``jax_config`` (``{flag: value}``
    of :data:`JAX_FLAGS`); ``backend`` (JAX's default backend, e.g. ``cpu``), ``devices``
    (how many), ``device_kind`` (of the first device); ``machine`` (``platform.machine()``);
    ``cpu_model``; ``cpu_flags`` (the CPU's feature flags, sorted) and ``cpu_flags_sha256``
    (the first 16 hex digits of the SHA-256 of the flags joined by spaces, to compare at a
    glance).

    Initialises JAX's backend (to name the device) if nothing has yet.
    """
    import jax
    import jaxlib
    import numpy as np

    from apaa_jax.training.numerics import current_profile

    devices = jax.devices()
    model, flags = _cpu()
    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "jax": jax.__version__,
        "jaxlib": getattr(jaxlib, "__version__", None) or jaxlib.version.__version__,
        "numerics": current_profile(os.environ.get("XLA_FLAGS")),
        "xla_flags": os.environ.get("XLA_FLAGS"),
        "jax_config": jax_config(),
        "backend": jax.default_backend(),
        "devices": len(devices),
        "device_kind": devices[0].device_kind if devices else None,
        "machine": platform.machine(),
        "cpu_model": model,
        "cpu_flags_sha256": hashlib.sha256(" ".join(flags).encode()).hexdigest()[:16],
        "cpu_flags": flags,
    }


def _jsonable(value):
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return str(value)


def _show(value) -> str:
    return "unset" if value is None else repr(value) if isinstance(value, str) and (
        value == "" or " " in value) else str(value)


def provenance_differences(stored: dict, now: dict) -> list[str]:
    """Human-readable differences between two :func:`provenance` records, e.g.
    ``["jaxlib 0.4.30 -> 0.4.31", "XLA_FLAGS unset -> '--xla_cpu_multi_thread_eigen=false'",
    "CPU flags: -avx512f"]``; empty if they agree. A key one record lacks (an older
    record) is listed as ``"<key> not recorded"``; ``cpu_flags`` are listed as the flags
    gained (``+``) and lost (``-``)."""
    stored, now = stored or {}, now or {}
    out = []
    keys = [k for k in _ORDER if k in stored or k in now]
    keys += sorted((set(stored) | set(now)) - set(_ORDER))
    for key in keys:
        if key == "cpu_flags_sha256" and "cpu_flags" in stored and "cpu_flags" in now:
            continue  # the flags themselves are compared below
        label = _LABELS.get(key, key)
        if key not in stored or key not in now:
            out.append(f"{label} not recorded " + ("before" if key not in stored else "now"))
            continue
        a, b = stored[key], now[key]
        if a == b:
            continue
        if key == "jax_config" and isinstance(a, dict) and isinstance(b, dict):
            for name in sorted(set(a) | set(b)):
                # A flag one record lacks reads as unset: "unset -> unset" would be noise.
                if a.get(name) != b.get(name):
                    out.append(f"jax.config.{name} {_show(a.get(name))} -> {_show(b.get(name))}")
        elif key == "cpu_flags" and isinstance(a, list) and isinstance(b, list):
            gained = sorted(set(b) - set(a))
            lost = sorted(set(a) - set(b))
            out.append("CPU flags: " + " ".join([f"+{f}" for f in gained] + [f"-{f}" for f in lost]))
        else:
            out.append(f"{label} {_show(a)} -> {_show(b)}")
    return out


if __name__ == "__main__":  # pragma: no cover - a quick look at this machine
    import json

    json.dump(provenance(), sys.stdout, indent=1)
    print()
