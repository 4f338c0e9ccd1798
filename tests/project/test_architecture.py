"""The house's rules, checked (issue 20): no import cycle, no module over 700 lines, no import of
another module's underscore names, and the layers of pyproject.toml's import-linter contract.

The contract itself is checked by ``lint-imports`` in .ci/run; these tests keep the rules that
import-linter does not express.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2] / "src" / "locsec"
MAX_LINES = 700
#: Modules still over the limit while the house is rebuilt, with their size at that time: they
#: may only shrink, and this table must end empty (issue 20).
STILL_LONG: dict[str, int] = {}


def _modules() -> dict[str, Path]:
    out = {}
    for path in SRC.rglob("*.py"):
        parts = path.relative_to(SRC.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def _imports(path: Path) -> list[tuple[str, str, int]]:
    """``(module, name, line)`` of every ``from locsec... import name`` in ``path``, lazy or not."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("locsec"):
            found += [(node.module, alias.name, node.lineno) for alias in node.names]
    return found


def test_no_module_imports_another_modules_underscore_names():
    bad = [
        f"{path.relative_to(SRC.parent)}:{line}: from {module} import {name}"
        for path in _modules().values()
        for module, name, line in _imports(path)
        if name.startswith("_") and not name.startswith("__")
    ]
    assert bad == []


def test_no_module_is_over_700_lines():
    long = {
        name: n
        for name, path in _modules().items()
        if (n := len(path.read_text(encoding="utf-8").splitlines())) > MAX_LINES
        and n > STILL_LONG.get(name, 0)
    }
    assert long == {}


def test_no_import_cycle():
    grimp = pytest.importorskip("grimp")  # installed with import-linter (the test extra)
    graph = grimp.build_graph("locsec", exclude_type_checking_imports=True)
    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.find_modules_directly_imported_by(v):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for module in sorted(graph.modules):
        if module not in index:
            visit(module)
    assert cycles == []


def test_the_package_gives_the_names_a_user_needs():
    """``import locsec`` gives the curated names (issue 20), each the object of its home module,
    loaded on first use: importing the package alone loads none of the layers above it."""
    import subprocess

    import locsec

    code = "import sys, locsec; print(sorted(m for m in sys.modules if m.startswith('locsec.')))"
    loaded = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    assert loaded.stdout.strip() == "['locsec.version']"
    assert set(locsec.__all__) == set(locsec._PUBLIC) | {"__version__"}
    for name, (module, attribute) in locsec._PUBLIC.items():
        home = __import__(module, fromlist=["_"])
        assert getattr(locsec, name) is (home if attribute is None else getattr(home, attribute))
    with pytest.raises(AttributeError):
        locsec.no_such_name  # noqa: B018
