"""Numerics profiles: the XLA flags a process runs under, named (``--numerics``).

XLA's CPU backend compiles each program for the machine it runs on. Two choices in that
compilation change the last bits of some results, and training amplifies one changed bit
into a different run (docs/reproducibility.md, "Across machines"):

- the instruction set: with fused multiply-add (AVX2 and up) a multiply and an add round
  once, without it twice; AVX-512 also changes the vector width of reductions;
- the kernel libraries XLA hands fusions to (YNNPACK, XNNPACK), which pick their kernels,
  and so their summation order, for the CPU they find at run time;
- and, for large products, how many threads split the work.

A profile fixes those choices by name:

- ``native`` (the default): XLA's own choices for this CPU, the fastest.
- ``portable``: compile for AVX2 at most, keep fusions out of YNNPACK and XNNPACK, and run
  XLA's kernels on one thread, so that no choice left is one XLA makes by CPU (whether two
  CPUs then give the same bits is what ``benchmarks/bench_reproducibility.py --against``
  measures). Its numbers differ from ``native`` ones in the last bits, so a result made
  under one profile is reproduced bit for bit only under the same profile.

XLA reads its flags once, when the first computation starts the backend: a profile must be
chosen before that (:func:`apply_profile` refuses afterwards). The profile a process runs
under is read back from ``XLA_FLAGS`` (:func:`current_profile`) and recorded in every
run's provenance.
"""

from __future__ import annotations

import os
import shlex

SINGLE_THREAD_FLAGS = ("--xla_cpu_multi_thread_eigen=false", "intra_op_parallelism_threads=1")
"""XLA's kernels on one thread (``sweep``'s workers run so, one per core)."""

PROFILES = {
    "native": (),
    "portable": (
        "--xla_cpu_max_isa=AVX2",
        "--xla_cpu_experimental_ynn_fusion_type=",
        "--xla_cpu_use_xnnpack=false",
        *SINGLE_THREAD_FLAGS,
    ),
}
"""The XLA flags of each profile (appended to ``XLA_FLAGS``)."""

ENV_VAR = "APAA_NUMERICS"
"""The environment variable that names the default profile of ``--numerics``."""


def check_profile(name: str) -> str:
    if name not in PROFILES:
        raise ValueError(f"numerics profile must be one of {list(PROFILES)}, got {name!r}")
    return name


def default_profile() -> str:
    """``$APAA_NUMERICS`` if set (checked), else ``native``."""
    value = os.environ.get(ENV_VAR) or "native"
    if value not in PROFILES:
        raise ValueError(f"{ENV_VAR} must be one of {list(PROFILES)}, got {value!r}")
    return value


def _flag_names(flags) -> dict:
    """``{flag name: value}`` of an ``XLA_FLAGS`` text or flag sequence."""
    items = shlex.split(flags) if isinstance(flags, str) else list(flags)
    out = {}
    for item in items:
        name, _, value = item.partition("=")
        out[name] = value
    return out


def current_profile(xla_flags: str | None) -> str:
    """The profile that ``xla_flags`` (an ``XLA_FLAGS`` text) runs under: ``portable`` when
    it holds every flag of that profile with the profile's value, ``native`` when it holds
    none of the flags any profile sets, else ``custom``."""
    have = _flag_names(xla_flags or "")
    for name, flags in PROFILES.items():
        if flags and all(have.get(k) == v for k, v in _flag_names(flags).items()):
            return name
    profiled = {k for flags in PROFILES.values() for k in _flag_names(flags)}
    return "custom" if profiled & set(have) else "native"


def profile_flags(name: str, xla_flags: str | None) -> str:
    """``xla_flags`` with profile ``name``'s flags set (a flag it sets replaces the same flag
    already there)."""
    check_profile(name)
    wanted = _flag_names(PROFILES[name])
    kept = [f for f in shlex.split(xla_flags or "") if f.partition("=")[0] not in wanted]
    return " ".join([*kept, *PROFILES[name]]).strip()


def apply_profile(name: str) -> None:
    """Run this process under profile ``name``: set its flags in ``XLA_FLAGS``.

    Raises ``ValueError`` if JAX's backend already started under another profile (XLA has
    read its flags; the profile needs a fresh process). ``native`` leaves ``XLA_FLAGS`` as
    it is."""
    check_profile(name)
    if name == "native" or current_profile(os.environ.get("XLA_FLAGS")) == name:
        return
    from jax._src import xla_bridge

    if xla_bridge.backends_are_initialized():
        raise ValueError(f"numerics profile {name!r} must be chosen before JAX starts its "
                         "backend (XLA reads its flags once): pass --numerics to a fresh "
                         f"process or set {ENV_VAR}={name}")
    os.environ["XLA_FLAGS"] = profile_flags(name, os.environ.get("XLA_FLAGS"))
