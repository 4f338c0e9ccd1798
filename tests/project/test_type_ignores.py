"""No ``type: ignore`` left unexplained (issue 20, item 5).

mypy runs on the whole package with ``warn_unused_ignores`` (pyproject ``[tool.mypy]``): an ignore
that is no longer needed fails it. This test checks the rest: each ignore names its error codes
and says why, after it on its line or in a comment on the line above.
"""

from __future__ import annotations

import re
from pathlib import Path

SRC = Path(__file__).resolve().parents[2] / "src" / "locsec"
IGNORE = re.compile(r"#\s*type:\s*ignore(?P<codes>\[[a-z0-9_,\- ]+\])?(?P<rest>.*)$")


def unexplained(text: str) -> list[tuple[int, str]]:
    """The lines of ``text`` with an ignore that names no error code or gives no reason."""
    lines = text.splitlines()
    bad = []
    for k, line in enumerate(lines):
        match = IGNORE.search(line)
        if match is None:
            continue
        said_after = re.match(r"\s*#\s*\S", match.group("rest")) is not None
        said_above = k > 0 and lines[k - 1].strip().startswith("#")
        if match.group("codes") is None or not (said_after or said_above):
            bad.append((k + 1, line.strip()))
    return bad


def test_every_ignore_has_a_code_and_a_reason() -> None:
    found = {
        str(path.relative_to(SRC)): bad
        for path in sorted(SRC.rglob("*.py"))
        if (bad := unexplained(path.read_text(encoding="utf-8")))
    }
    assert found == {}


def test_the_check_catches_a_bare_or_silent_ignore() -> None:
    assert unexplained("x = f()  # type: ignore\n") == [(1, "x = f()  # type: ignore")]
    assert unexplained("x = f()  # type: ignore[arg-type]\n") == [
        (1, "x = f()  # type: ignore[arg-type]")
    ]
    assert unexplained("x = f()  # type: ignore[arg-type]  # a RunStreams\n") == []
    assert unexplained("# why it is needed\nx = f()  # type: ignore[arg-type]\n") == []
