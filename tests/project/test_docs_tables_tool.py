"""The reference's table tool is docs tooling, outside the package (issue 20).

``docs/docs_tables.py`` regenerates the option tables of ``docs/reference.md``; it is not a
module of ``locsec`` (so not in the wheel), runs as a script from a clone, and still finds the
marker the former ``python -m locsec.docs_tables`` wrote.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import locsec

ROOT = Path(__file__).resolve().parents[2]
TOOL = ROOT / "docs" / "docs_tables.py"


def _tool():
    spec = importlib.util.spec_from_file_location("docs_tables_tool", TOOL)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_tool_is_not_a_module_of_the_package():
    assert importlib.util.find_spec("locsec.docs_tables") is None
    package = Path(locsec.__file__).parent
    assert not any(package.rglob("docs_tables*.py"))
    assert TOOL.is_file()


def test_the_script_checks_the_reference_from_the_command_line(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    current = subprocess.run(
        [sys.executable, str(TOOL), "--check", str(ROOT / "docs" / "reference.md")],
        capture_output=True,
        text=True,
        env=env,
    )
    assert current.returncode == 0, current.stderr
    tool = _tool()
    stale = tmp_path / "page.md"
    stale.write_text(f"intro\n{tool.BEGIN}\nold\n{tool.END}\n", encoding="utf-8")
    done = subprocess.run(
        [sys.executable, str(TOOL), "--check", str(stale)], capture_output=True, text=True, env=env
    )
    assert done.returncode == 1
    assert "python docs/docs_tables.py" in done.stderr


def test_the_former_modules_marker_is_found_and_rewritten():
    tool = _tool()
    assert tool.OLD_BEGIN != tool.BEGIN and "python -m locsec.docs_tables" in tool.OLD_BEGIN
    new = tool.update_text(f"intro\n{tool.OLD_BEGIN}\nold\n{tool.END}\nrest\n")
    assert tool.OLD_BEGIN not in new
    assert new.startswith(f"intro\n{tool.BEGIN}\n\n") and new.endswith(f"{tool.END}\nrest\n")
    assert "old" not in new.split(tool.BEGIN)[1].split(tool.END)[0].split("\n")
