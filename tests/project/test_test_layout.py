"""The tests mirror the package's layers (issue 20, item 7): one folder per layer, no test file at
the top, and every test file name unique (pytest's default import mode needs it)."""

from __future__ import annotations

import ast
import itertools
import re
from collections import Counter

from conftest import ROOT

#: One folder per layer of src/locsec (docs/development.md), and project for the docs and layout.
FOLDERS = {
    "core", "models", "adversary", "control", "sim", "config", "studies", "output", "cli", "envs",
    "interop", "project",
}  # fmt: skip


def test_every_test_file_lives_in_its_layers_folder() -> None:
    tests = ROOT / "tests"
    top = sorted(p.name for p in tests.glob("test_*.py"))
    assert top == [], f"test files at the top of tests/: {top}; move them to tests/<layer>/"
    folders = {p.parent.name for p in tests.rglob("test_*.py")}
    assert folders <= FOLDERS, f"test folders that are no layer: {sorted(folders - FOLDERS)}"


def test_the_layer_folders_match_the_package() -> None:
    package = {p.name for p in (ROOT / "src" / "locsec").iterdir() if (p / "__init__.py").exists()}
    # every package has its folder of tests, and every folder (but project) is a package
    assert FOLDERS - {"project"} == package


def test_test_file_names_are_unique_across_folders() -> None:
    names = Counter(p.name for p in (ROOT / "tests").rglob("test_*.py"))
    assert [n for n, k in names.items() if k > 1] == []


#: Words of a file named after its history (an attack, a release, a hardening round) rather than
#: after the behaviour its tests guard.
HISTORY = re.compile(r"regression|attack|hardening|_\d{3}\b|_v\d")


def test_no_test_file_is_named_after_its_history() -> None:
    """A regression test lives beside the behaviour it guards (its docstring says the root
    cause); files named after an attack or a release once held a quarter of the test lines."""
    named = sorted(
        p.relative_to(ROOT).as_posix()
        for p in (ROOT / "tests").rglob("test_*.py")
        if HISTORY.search(p.stem)
    )
    assert named == [], f"test files named after their history: {named}"


def _runs_locsec_itself(call: ast.Call) -> bool:
    """``subprocess.run([... "-m", "locsec" ...])``: a copy of conftest's ``cli_subprocess``."""
    func = call.func
    if not (isinstance(func, ast.Attribute) and func.attr == "run"):
        return False
    words = [n.value for n in ast.walk(call) if isinstance(n, ast.Constant)]
    return any(a == "-m" and b == "locsec" for a, b in itertools.pairwise(words))


def test_the_cli_is_called_through_the_shared_helpers() -> None:
    """One in-process helper (``cli``, catching SystemExit) and one subprocess helper
    (``cli_subprocess``) in tests/conftest.py, where five hand-written ways to call the CLI once
    differed (two caught SystemExit, the others not; one subprocess copy had a timeout, the others
    none). Tests that need the live process (signals, a batch started at once) use Popen."""
    copies = []
    for path in sorted((ROOT / "tests").rglob("test_*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and _runs_locsec_itself(node):
                copies.append(f"{path.relative_to(ROOT)}:{node.lineno} subprocess.run")
            caught = (
                ast.unparse(node.type) if isinstance(node, ast.ExceptHandler) and node.type else ""
            )
            if "SystemExit" in caught:
                copies.append(f"{path.relative_to(ROOT)}:{node.lineno} except SystemExit")
    assert copies == [], copies
