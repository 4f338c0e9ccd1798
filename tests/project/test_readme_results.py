"""The measured tables and claims of the README and of the docs pages are the rendering of the
stored study results (``python docs/make_results.py --render-only``)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _make_results():
    spec = importlib.util.spec_from_file_location("make_results", ROOT / "docs/make_results.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


MAKE = _make_results()
PAGES = MAKE.pages()


def test_pages_are_the_readme_and_every_docs_page():
    names = {p.relative_to(ROOT).as_posix() for p in PAGES}
    assert "README.md" in names and "docs/results/letter.md" in names
    assert names == {"README.md"} | {
        p.relative_to(ROOT).as_posix() for p in ROOT.glob("docs/**/*.md")
    }


def test_every_study_has_its_block_in_exactly_one_page():
    texts = {p: p.read_text(encoding="utf-8") for p in PAGES}
    for name in MAKE.STUDIES:
        begin, end = MAKE.block(name)
        holders = [p for p, text in texts.items() if begin in text]
        assert len(holders) == 1, (name, holders)
        assert end in texts[holders[0]], name
        assert (MAKE.RESULTS / f"{name}.json").exists(), name


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_results_blocks_are_rendered_from_docs_results(page):
    text = page.read_text(encoding="utf-8")
    # Refresh with: python docs/make_results.py --render-only (or rerun the studies).
    assert MAKE.rendered_readme(text) == text


def test_rendering_depends_on_the_numbers():
    data = json.loads((MAKE.RESULTS / "emulation.json").read_text(encoding="utf-8"))
    before = MAKE.render_emulation(data)
    data["rows"][0]["sum_det_j"] += 0.01
    assert MAKE.render_emulation(data) != before


def test_a_block_in_a_docs_page_is_rewritten(tmp_path):
    begin, end = MAKE.block("emulation")
    stale = f"# A page\n\n{begin}\nold numbers\n{end}\n\nafter\n"
    text = MAKE.rendered_readme(stale)
    assert (
        "old numbers" not in text and text.startswith("# A page\n\n") and text.endswith("after\n")
    )
    data = json.loads((MAKE.RESULTS / "emulation.json").read_text(encoding="utf-8"))
    assert MAKE.render_emulation(data) in text
