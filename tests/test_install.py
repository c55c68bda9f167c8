"""The base install stays light: what ``pip install -e .`` brings in, read from the installed
packages' own metadata (docs/install/install_weight.json).

``requirement_closure`` walks the project's base requirements (``[project] dependencies`` in
pyproject.toml) through each installed package's ``Requires-Dist``, following the extras each
requirement asks for (``etils[epath-gcs]`` brings what etils lists under ``extra ==
"epath-gcs"``) and evaluating markers for this interpreter, the way pip resolves them. So an
upgrade of a dependency that starts to pull a heavy stack back in fails here, naming the chain.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parent.parent

DESIGN = ("jax", "flax", "optax", "chex", "distrax", "orbax-checkpoint")
"""The design's packages (README, "What command 1 installs"): base requirements, never an
extra."""

HEAVY = ("gcsfs", "google-cloud-storage", "grpcio", "aiohttp", "cryptography")
"""Google Cloud Storage support (gs:// paths), which orbax-checkpoint 0.12.12 and later pull
through ``etils[epath-gcs]``: about 34 packages the base install does without."""


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _installed_requires(name: str) -> list[str] | None:
    try:
        return metadata.requires(name) or []
    except metadata.PackageNotFoundError:
        return None


def requirement_closure(roots: list[str],
                        requires: Callable[[str], list[str] | None] = _installed_requires,
                        ) -> dict[str, list[str]]:
    """Every package ``roots`` bring in, each with one chain that brings it
    (``["orbax-checkpoint", "etils[epath-gcs]", "gcsfs"]``). ``requires(name)`` gives a
    package's ``Requires-Dist`` lines, or None where it is not installed (then its own
    requirements are unknown and it ends its chain)."""
    chains: dict[str, list[str]] = {}
    todo: list[tuple[Requirement, list[str]]] = [(Requirement(r), []) for r in roots]
    seen: set[tuple[str, frozenset]] = set()
    while todo:
        req, via = todo.pop(0)
        name = _norm(req.name)
        label = name + (f"[{','.join(sorted(req.extras))}]" if req.extras else "")
        chains.setdefault(name, [*via, label])
        key = (name, frozenset(req.extras))
        if key in seen:
            continue
        seen.add(key)
        for line in requires(name) or []:
            child = Requirement(line)
            wanted = child.marker is None or any(
                child.marker.evaluate({"extra": extra}) for extra in ("", *req.extras))
            if wanted:
                todo.append((child, [*via, label]))
    return chains


def base_requirements() -> list[str]:
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]


def test_design_packages_are_base_requirements():
    names = {_norm(Requirement(r).name) for r in base_requirements()}
    assert set(DESIGN) <= names, set(DESIGN) - names


def test_base_install_brings_no_cloud_storage_stack():
    roots = base_requirements()
    missing = [r for r in roots if _installed_requires(_norm(Requirement(r).name)) is None]
    if missing:
        pytest.skip(f"base requirements not installed: {missing}")
    chains = requirement_closure(roots)
    pulled = [" -> ".join(chains[name]) for name in HEAVY if name in chains]
    assert not pulled, "heavy packages in the base install:\n" + "\n".join(pulled)


def test_the_closure_follows_extras_and_markers():
    """The walk is the check's whole content: on a hand-made index shaped like
    orbax-checkpoint 0.12.12's metadata it finds gcsfs through etils's ``epath-gcs`` extra,
    and on 0.12.8's (no such extra asked for) it finds none of it."""
    etils = ['fsspec ; extra == "epath"', 'typing_extensions ; extra == "epy"',
             'gcsfs>=2026.4.0 ; extra == "epath-gcs"', 'etils[epath] ; extra == "epath-gcs"',
             's3fs ; extra == "epath-s3"']
    gcsfs = ["aiohttp!=4.0.0a0,>=3.9.0", "google-cloud-storage", "fsspec"]
    never = 'nest_asyncio; python_version < "3"'  # a marker false for this interpreter
    index = {"etils": etils, "gcsfs": gcsfs, "fsspec": [], "aiohttp": [],
             "google-cloud-storage": ["grpcio"], "grpcio": [], "typing-extensions": []}

    def new(name):
        return {"orbax-checkpoint": ["etils[epath, epath-gcs, epy] >= 1.15.0", never],
                **index}.get(name)

    def old(name):
        return {"orbax-checkpoint": ["etils[epath, epy]", never], **index}.get(name)

    chains = requirement_closure(["orbax-checkpoint>=0.5.20"], new)
    assert chains["gcsfs"] == ["orbax-checkpoint", "etils[epath,epath-gcs,epy]", "gcsfs"]
    assert chains["grpcio"][-2:] == ["google-cloud-storage", "grpcio"]
    assert {"aiohttp", "fsspec", "typing-extensions"} <= set(chains)
    assert "s3fs" not in chains and "nest-asyncio" not in chains
    chains = requirement_closure(["orbax-checkpoint>=0.5.20"], old)
    assert set(chains) == {"orbax-checkpoint", "etils", "fsspec", "typing-extensions"}
