"""The README and the docs site stay true: every relative link and image of the README resolves
(anchors included), its own scenario loads and runs, and every ``python`` code block of the README
and of the docs pages runs (``text`` blocks after "It prints" are what they print).

Code blocks meant to run are fenced ```` ```python ````; a block that is not meant to run is
fenced otherwise (``text``, ``pycon``, ``toml``). ``mkdocs build --strict`` (``.ci/run``) checks the
links between the docs pages.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import unicodedata
from pathlib import Path

import pytest

from conftest import cli_subprocess
from locsec.config.scenario import parse_scenario
from locsec.sim.rollout import rollout

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
EXAMPLE = ROOT / "examples" / "api_example.py"
FENCE = re.compile(r"^```(\w*)\n(.*?)^```$", flags=re.S | re.M)
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:e[+-]?\d+)?")


def _prose(text: str) -> str:
    """``text`` without its fenced code blocks."""
    return FENCE.sub("", text)


def _slug(heading: str) -> str:
    """The anchor of a heading (Python-Markdown's ``toc`` slugify, which mkdocs uses; GitHub's
    agrees on ASCII headings without punctuation runs)."""
    text = re.sub(r"`", "", heading)
    text = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode("ascii")
    text = re.sub(r"[^\w\s-]", "", text).strip().lower()
    return re.sub(r"[-\s]+", "-", text)


def _anchors(path: Path) -> set[str]:
    text = _prose(path.read_text(encoding="utf-8"))
    return {_slug(h) for h in re.findall(r"^#+ (.*)$", text, flags=re.M)}


def _links(path: Path) -> list[str]:
    return [m.group(1) for m in LINK.finditer(_prose(path.read_text(encoding="utf-8")))]


def test_slug_matches_the_anchors_mkdocs_writes():
    assert _slug("What `locsec reproduce` writes") == "what-locsec-reproduce-writes"
    assert _slug("The adversary's real error") == "the-adversarys-real-error"
    assert _slug("Safety: keep-out zones, speed and input limits") == (
        "safety-keep-out-zones-speed-and-input-limits"
    )


def _broken_links(path: Path) -> list[str]:
    broken = []
    for target in _links(path):
        if re.match(r"[a-z]+:", target):
            continue  # an external address: not checked offline
        file, _, anchor = target.partition("#")
        resolved = (path.parent / file).resolve() if file else path
        if not resolved.is_file():
            broken.append(f"{target}: no file {resolved}")
        elif anchor and (resolved.suffix != ".md" or anchor not in _anchors(resolved)):
            broken.append(f"{target}: no heading #{anchor} in {resolved.name}")
    return broken


def test_every_readme_link_and_image_resolves():
    links = _links(README)
    assert any(link.endswith(".png") for link in links)  # the picture
    assert any("#" in link for link in links)  # an anchor into a page
    assert _broken_links(README) == []


def test_the_link_check_catches_a_missing_file_and_a_missing_heading(tmp_path):
    page = tmp_path / "page.md"
    (tmp_path / "other.md").write_text("# Other\n\n## A heading\n", encoding="utf-8")
    page.write_text(
        "# Page\n\n[ok](other.md#a-heading) [here](#page) [gone](missing.md) "
        "[no such heading](other.md#b-heading) ![pic](fig.png)\n\n```text\n[not a](link.md)\n```\n",
        encoding="utf-8",
    )
    assert [b.split(":")[0] for b in _broken_links(page)] == [
        "missing.md",
        "other.md#b-heading",
        "fig.png",
    ]


def test_readme_stays_short():
    assert len(README.read_text(encoding="utf-8").splitlines()) <= 300


# -- the README's own scenario ------------------------------------------------------------------
def _readme_scenario() -> str:
    blocks = [
        body for lang, body in FENCE.findall(README.read_text(encoding="utf-8")) if lang == "toml"
    ]
    assert len(blocks) == 1
    return blocks[0]


def test_readme_scenario_loads_and_runs():
    scenario = parse_scenario(_readme_scenario())
    assert scenario.name == "my_crossing"
    assert scenario.controller.name == "horizon" and scenario.mission.arrive_within == 1.0
    # Cheap: 4 runs, 200 particles (the README's run uses the file as written).
    small = scenario.with_updates({"adversary.particles": 200})
    plant, start = small.build_plant(), small.build_start()
    result = rollout(plant, small.build_controller(), small.build_adversary(plant), start, 4, 1)
    assert result.states.shape == (4, small.steps + 1, 4)


def test_readme_scenario_check_fails_on_a_bad_field():
    from locsec.errors import ValidationError

    with pytest.raises(ValidationError, match=r"network\.sigma"):
        parse_scenario(_readme_scenario().replace("sigma = 2.0", "sigma = -2.0"))


def test_guide_walk_through_is_the_readme_scenario():
    text = (ROOT / "docs/guide/scenarios.md").read_text(encoding="utf-8")
    pieces = [body for lang, body in FENCE.findall(text) if lang == "toml"]
    assert len(pieces) >= 4
    walked = parse_scenario("\n".join(pieces))
    assert walked.model_dump() == parse_scenario(_readme_scenario()).model_dump()


def test_readme_error_example_is_what_validate_prints(tmp_path):
    (shown,) = [
        body
        for lang, body in FENCE.findall(README.read_text(encoding="utf-8"))
        if lang == "text" and body.startswith("$ locsec validate bad.toml")
    ]
    (tmp_path / "bad.toml").write_text(
        "[network]\nnodes = [[5.0, 3.0], [5.0, 10.0], [10.0, 10.0]]\nsigma = [1.0, -1.0, 1.0]\n"
        "[controller]\nalpha = true\n",
        encoding="utf-8",
    )
    done = cli_subprocess("validate", "bad.toml", timeout=120, cwd=tmp_path)
    assert done.returncode == 2
    assert done.stderr == shown.split("\n", 1)[1]


# -- code blocks that run ---------------------------------------------------------------------
def _python_blocks() -> list[tuple[str, int, str, str | None]]:
    """``(page, index, code, printed)`` of every ``python`` block of the README (but the API
    example, which tests/project/test_readme.py runs as its file) and of every docs page;
    ``printed`` is the ``text`` block that follows the words "It prints", if any."""
    example = EXAMPLE.read_text(encoding="utf-8")
    found = []
    for path in [README, *sorted(ROOT.glob("docs/**/*.md"))]:
        text = path.read_text(encoding="utf-8")
        matches = list(FENCE.finditer(text))
        for i, match in enumerate(matches):
            if match.group(1) != "python" or match.group(2) == example:
                continue
            printed = None
            if i + 1 < len(matches) and matches[i + 1].group(1) == "text":
                between = text[match.end() : matches[i + 1].start()]
                if between.strip() == "It prints":
                    printed = matches[i + 1].group(2)
            found.append((path.relative_to(ROOT).as_posix(), i, match.group(2), printed))
    return found


BLOCKS = _python_blocks()


def test_the_guide_has_code_blocks_to_run():
    pages = {page for page, *_ in BLOCKS}
    assert {"README.md", "docs/guide/scenarios.md", "docs/guide/gymnasium.md"} <= pages


def _numbers_match(expected: str, actual: str) -> None:
    """Same text and the same numbers to the printed precision (one unit of the last digit)."""
    assert NUMBER.sub("#", expected) == NUMBER.sub("#", actual)
    for want, got in zip(NUMBER.findall(expected), NUMBER.findall(actual), strict=True):
        digits = len(want.partition(".")[2]) if "." in want and "e" not in want else 0
        assert float(got) == pytest.approx(float(want), abs=1.01 * 10.0**-digits), (want, got)


@pytest.mark.parametrize(
    ("code", "printed"), [pytest.param(c, p, id=f"{page}:{i}") for page, i, c, p in BLOCKS]
)
def test_python_block_runs(code, printed, tmp_path):
    if "gymnasium" in code:
        pytest.importorskip("gymnasium")
    (tmp_path / "scenarios").symlink_to(ROOT / "scenarios")  # the blocks' relative paths
    done = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
        env={**os.environ, "MPLBACKEND": "Agg"},
        check=False,
    )
    assert done.returncode == 0, done.stderr
    if printed is not None:
        _numbers_match(printed, done.stdout)
    if "gymnasium.make" in code:
        assert re.fullmatch(r"return -?\d+\.\d+, det J \d+\.\d+, error \d+\.\d+ m\n", done.stdout)
    if "savefig" in code:
        assert any(tmp_path.glob("*.png"))
