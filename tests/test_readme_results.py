"""The README's measured tables and claims are the rendering of the stored study results."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _make_results():
    spec = importlib.util.spec_from_file_location("make_results", ROOT / "docs/make_results.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_readme_results_blocks_are_rendered_from_docs_results():
    make = _make_results()
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    for name in make.STUDIES:
        begin, end = make.block(name)
        assert begin in text and end in text, name
        assert (make.RESULTS / f"{name}.json").exists(), name
    # Refresh with: python docs/make_results.py --render-only (or rerun the studies).
    assert make.rendered_readme(text) == text


def test_rendering_depends_on_the_numbers():
    make = _make_results()
    data = json.loads((make.RESULTS / "emulation.json").read_text(encoding="utf-8"))
    before = make.render_emulation(data)
    data["rows"][0]["sum_det_j"] += 0.01
    assert make.render_emulation(data) != before
