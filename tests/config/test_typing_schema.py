"""The type checker's view of the scenario schema matches the declared settings (issue 20).

A table's declared fields are built at run time (``kind: declared("dynamics.kind")``), which a type
checker cannot evaluate; each such block of :mod:`locsec.config.schema` and
:class:`locsec.config.scenario.Scenario` has an ``if TYPE_CHECKING:`` twin that spells the value
type out. These tests hold the twin equal to the declaration, so that mypy checks the code that
reads a scenario against the types pydantic actually validates.
"""

from __future__ import annotations

import ast
import types
import typing
from pathlib import Path
from typing import Annotated, Literal, get_args, get_origin

import pydantic
import pytest

from locsec.config import scenario, schema
from locsec.config.settings import SETTINGS


def _static(tp: object) -> str:
    """The plain type a pydantic field type validates to, spelt as ``ast.unparse`` does."""
    origin = get_origin(tp)
    if origin is Annotated:
        return _static(get_args(tp)[0])
    if origin is Literal:
        return "Literal[" + ", ".join(repr(a) for a in get_args(tp)) + "]"
    if origin in (types.UnionType, typing.Union):
        return " | ".join(_static(a) for a in get_args(tp))
    if origin in (list, tuple, dict):
        return f"{origin.__name__}[" + ", ".join(_static(a) for a in get_args(tp)) + "]"
    if tp is type(None):
        return "None"
    if tp is pydantic.StrictBool:
        return "bool"
    assert isinstance(tp, type), tp
    return tp.__name__


def _declared_path(node: ast.expr | None) -> str | None:
    """``"dynamics.kind"`` of ``declared("dynamics.kind")``; None for anything else."""
    if (
        isinstance(node, ast.Call)
        and isinstance(node.func, ast.Name)
        and node.func.id == "declared"
        and isinstance(node.args[0], ast.Constant)
    ):
        return str(node.args[0].value)
    return None


def _twins(module: types.ModuleType) -> list[tuple[str, list[ast.stmt], list[ast.stmt]]]:
    """Each ``if TYPE_CHECKING: ... else: ...`` block in a class body of ``module``."""
    tree = ast.parse(Path(str(module.__file__)).read_text())
    found = []
    for cls in (n for n in ast.walk(tree) if isinstance(n, ast.ClassDef)):
        for stmt in cls.body:
            if (
                isinstance(stmt, ast.If)
                and isinstance(stmt.test, ast.Name)
                and stmt.test.id == "TYPE_CHECKING"
            ):
                found.append((cls.name, stmt.body, stmt.orelse))
    return found


TWINS = [(m, *t) for m in (schema, scenario) for t in _twins(m)]


def test_every_declared_field_has_a_twin() -> None:
    """Every ``declared(...)`` field of the schema sits in a checked twin block (none missed)."""
    in_twins = {
        _declared_path(s.annotation)
        for _, _, _, runtime in TWINS
        for s in runtime
        if isinstance(s, ast.AnnAssign)
    }
    everywhere = set()
    for module in (schema, scenario):
        tree = ast.parse(Path(str(module.__file__)).read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.AnnAssign) and _declared_path(node.annotation):
                everywhere.add(_declared_path(node.annotation))
    assert everywhere and everywhere == in_twins


@pytest.mark.parametrize(
    ("module", "cls", "static", "runtime"), TWINS, ids=[f"{t[1]}:{i}" for i, t in enumerate(TWINS)]
)
def test_twin_matches_declaration(module, cls, static, runtime) -> None:
    """The twin names the same fields, in order, each with its declared setting's value type
    and ``declared(path)`` as its default (so that mypy sees it optional, as pydantic does)."""
    assert all(isinstance(s, ast.AnnAssign) for s in static + runtime)
    run = [(s.target.id, _declared_path(s.annotation)) for s in runtime]
    seen = [(s.target.id, _declared_path(s.value)) for s in static]
    assert seen == run
    for stmt, (name, path) in zip(static, run, strict=True):
        assert path is not None and path.rsplit(".", 1)[-1] == name
        expected = _static(SETTINGS[path].value_type())
        assert ast.unparse(stmt.annotation) == expected, (cls, name)
        assert name in getattr(module, cls).model_fields
