"""The package-level import graph points down: no cycles, no upward imports (issue 12).

:data:`LAYERS` is the one statement of catchctl's layering (README, "Layout", points
here). A package may import only packages in layers strictly below its own; packages in
the same layer do not import each other. Every ``import`` counts, including those inside
functions: a deferred import still ties the packages together. The package root
(``catchctl/__init__.py``, which holds only ``__version__``) imports nothing and may be
imported from anywhere.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "catchctl"

LAYERS: tuple[tuple[str, ...], ...] = (
    ("core",),  # shared types, atomic writes, names, defaults: imports no catchctl package
    ("errors", "units"),
    ("model",),  # pure numerics of the plant
    ("recording",),  # MCAP logs of the core types
    ("sensing",),  # the fingertip model: what the controller and calibrate both read through
    ("materials", "control", "identification"),
    ("devices", "analysis"),
    ("runtime",),  # what owns time and files
    ("batch",),
    ("commands",),
    ("cli",),
)
"""catchctl's packages (and top-level modules), lowest layer first."""

CORE_FORBIDDEN = ("scipy", "matplotlib", "pandas", "statsmodels", "mcap", "rosbags", "typer")
"""Heavy or optional third-party packages the ground floor must not load."""


def _package_of(path: Path) -> str:
    """``catchctl/<package>/...`` → ``<package>``; ``catchctl/<module>.py`` → ``<module>``."""
    rel = path.relative_to(ROOT)
    return rel.parts[0].removesuffix(".py") if rel.parts != ("__init__.py",) else ""


def _module_of(path: Path) -> list[str]:
    parts = ["catchctl", *path.relative_to(ROOT).with_suffix("").parts]
    return parts[:-1] if parts[-1] == "__init__" else parts


def _imported_modules(path: Path) -> list[tuple[int, str]]:
    """Every catchctl module ``path`` imports (absolute or relative), with its line."""
    here = _module_of(path)
    is_package = path.name == "__init__.py"
    found: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here if is_package else here[:-1]
                base = base[: len(base) - (node.level - 1)]
                module = ".".join([*base, *([node.module] if node.module else [])])
            else:
                module = node.module or ""
            found.append((node.lineno, module))
    return [(line, m) for line, m in found if m == "catchctl" or m.startswith("catchctl.")]


def _edges() -> dict[tuple[str, str], list[str]]:
    """(importer, imported) package pairs, each with the import sites that make it."""
    edges: dict[tuple[str, str], list[str]] = defaultdict(list)
    for path in sorted(ROOT.rglob("*.py")):
        src = _package_of(path)
        for line, module in _imported_modules(path):
            parts = module.split(".")
            dst = parts[1] if len(parts) > 1 else ""
            if dst != src:
                edges[(src, dst)].append(f"{path.relative_to(ROOT.parent)}:{line} ({module})")
    return dict(edges)


def _rank() -> dict[str, int]:
    return {pkg: i for i, layer in enumerate(LAYERS) for pkg in layer}


def test_layers_name_every_package_once() -> None:
    listed = [pkg for layer in LAYERS for pkg in layer]
    assert len(listed) == len(set(listed))
    present = {_package_of(p) for p in ROOT.rglob("*.py")} - {""}
    assert present == set(listed), "a package is missing from LAYERS, or LAYERS names a gone one"


def test_no_upward_or_sideways_import() -> None:
    rank = _rank()
    bad = [
        f"{src} (layer {rank[src]}) imports {dst} (layer {rank[dst]}): {', '.join(sites)}"
        for (src, dst), sites in sorted(_edges().items())
        if dst and src and rank[dst] >= rank[src]
    ]
    assert not bad, "\n".join(bad)


def test_package_root_imports_nothing_of_catchctl() -> None:
    assert not [e for e in _edges() if e[0] == ""]


def _cycles(edges: set[tuple[str, str]]) -> list[list[str]]:
    """Strongly connected components of more than one package (Tarjan)."""
    graph: dict[str, list[str]] = defaultdict(list)
    for a, b in edges:
        graph[a].append(b)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(set(graph) | {b for _, b in edges}):
        if v not in index:
            visit(v)
    return found


def test_no_package_cycle() -> None:
    assert _cycles(set(_edges())) == []


def test_cycle_finder_finds_a_planted_cycle() -> None:
    # the two checks above pass vacuously if the graph reading is broken
    edges = set(_edges())
    assert ("runtime", "devices") in edges and ("devices", "core") in edges
    planted = _cycles(edges | {("core", "runtime")})
    assert any({"core", "devices", "runtime"} <= set(c) for c in planted)


@pytest.mark.parametrize("module", sorted(p.stem for p in (ROOT / "core").glob("*.py")))
def test_core_loads_nothing_heavy(module: str) -> None:
    code = (
        "import sys, importlib\n"
        f"importlib.import_module('catchctl.core.{module}')\n"
        f"heavy = [m for m in {CORE_FORBIDDEN!r} if m in sys.modules]\n"
        "others = sorted({m.split('.')[1] for m in sys.modules if m.startswith('catchctl.')}"
        " - {'core'})\n"
        "assert not heavy and not others, (heavy, others)\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
