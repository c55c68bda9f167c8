"""The import graph runs one way: from the CLI down to the model (docs/architecture.md).

The graph is read from the code's own ``import`` statements (deferred imports inside
functions included), so a new import from a lower layer to a higher one, or a new circle,
fails here before it can become a hidden dependency.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

LAYERS = (
    ("apaa_jax.env", "apaa_jax.progress", "apaa_jax.pretrained"),
    ("apaa_jax.amendment", "apaa_jax.learners", "apaa_jax.policies", "apaa_jax.adapters",
     "apaa_jax.analysis"),
    ("apaa_jax.play",),
    ("apaa_jax.planning",),
    ("apaa_jax.training",),
    ("apaa_jax.named_policies",),
    ("apaa_jax.reports",),
    ("apaa_jax.workflows",),
    ("apaa_jax.cli",),
    ("experiments",),
    ("apaa_jax",),
)
"""Bottom to top. A module may import its own unit and any unit of a lower layer. The top,
``apaa_jax`` itself (its ``__init__`` alone), is the public facade: it names what to load
lazily and imports nothing at import time."""


def _modules() -> dict[str, Path]:
    out = {}
    for path in [*ROOT.glob("apaa_jax/**/*.py"), *ROOT.glob("experiments/*.py")]:
        parts = path.relative_to(ROOT).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def import_graph(modules: dict[str, Path]) -> dict[str, set[str]]:
    """Module -> the project modules it imports. ``from pkg import sub`` counts as importing
    ``pkg.sub`` (not ``pkg``) where ``sub`` is a module."""
    graph = {}
    for name, path in modules.items():
        edges = set()
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                edges.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join([*up, base] if base else up)
                subs = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in modules]
                edges.update(subs if len(subs) == len(node.names) else [base, *subs])
        graph[name] = {m for m in edges if m in modules and m != name}
    return graph


def unit_of(module: str) -> str:
    """The layer table's entry holding ``module``."""
    for layer in LAYERS:
        for unit in layer:
            if module == unit or (unit != "apaa_jax" and module.startswith(unit + ".")):
                return unit
    raise AssertionError(f"{module} is in no layer of LAYERS: add it to the table and to "
                         "docs/architecture.md")


def layer_of(module: str) -> int:
    unit = unit_of(module)
    return next(i for i, layer in enumerate(LAYERS) if unit in layer)


def upward_imports(graph: dict[str, set[str]]) -> list[str]:
    """``a -> b`` for every import of a unit that is not ``a``'s own nor of a lower layer."""
    bad = []
    for a, targets in graph.items():
        for b in targets:
            if unit_of(a) != unit_of(b) and layer_of(b) >= layer_of(a):
                bad.append(f"{a} -> {b}")
    return sorted(bad)


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


@pytest.fixture(scope="module")
def graph():
    return import_graph(_modules())


def test_no_import_runs_upward(graph):
    assert upward_imports(graph) == []


def test_the_import_graph_has_no_circle(graph):
    assert cycles(graph) == []


def test_every_module_has_a_layer(graph):
    for module in graph:
        unit_of(module)


def test_the_checks_catch_what_they_are_for():
    # A planted upward import (training -> reports) and a planted circle of two modules.
    g = {"apaa_jax.training.loop": {"apaa_jax.reports.training"},
         "apaa_jax.reports.training": {"apaa_jax.training.loop"}}
    assert upward_imports(g) == ["apaa_jax.training.loop -> apaa_jax.reports.training"]
    assert cycles(g) == [["apaa_jax.reports.training", "apaa_jax.training.loop"]]
    # From-imports of submodules count as the submodules, so a package __init__ that
    # re-exports its modules makes no false circle.
    mods = {"apaa_jax.env": ROOT / "apaa_jax/env/__init__.py",
            "apaa_jax.env.environment": ROOT / "apaa_jax/env/environment.py",
            "apaa_jax.env.dynamics": ROOT / "apaa_jax/env/dynamics.py",
            "apaa_jax.env.rewards": ROOT / "apaa_jax/env/rewards.py"}
    sub = import_graph(mods)
    assert "apaa_jax.env.dynamics" in sub["apaa_jax.env.environment"]
    assert "apaa_jax.env" not in sub["apaa_jax.env.environment"]


def test_docs_state_the_same_layers():
    text = (ROOT / "docs" / "architecture.md").read_text()
    rows = re.findall(r"^\|\s*(\d+)\s*\|([^|]+)\|", text, flags=re.M)
    stated = {int(i): tuple(sorted(re.findall(r"`([a-z_.]+)`", units))) for i, units in rows}
    assert stated == {i: tuple(sorted(layer)) for i, layer in enumerate(LAYERS)}
