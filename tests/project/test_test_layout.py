"""The tests mirror the package's layers (issue 20, item 7): one folder per layer, no test file at
the top, and every test file name unique (pytest's default import mode needs it)."""

from __future__ import annotations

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
