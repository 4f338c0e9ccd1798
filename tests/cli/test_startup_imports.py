"""What ``locsec reproduce`` imports: the letter's study needs no SciPy optimiser (issue 23:
start-up time is part of the default run's 2.5 s budget)."""

from __future__ import annotations

import subprocess
import sys


def test_reproduce_does_not_import_scipy_optimize(tmp_path):
    code = (
        "import sys\n"
        "from locsec.cli.program import main\n"
        "try:\n"
        f"    main(['reproduce', '--runs', '2', '--particles', '16', '--out', r'{tmp_path}'])\n"
        "except SystemExit as exc:\n"
        "    assert exc.code in (0, None), exc.code\n"
        "print(sorted(m for m in sys.modules if m.startswith('scipy.optimize')))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=600, check=True
    )
    assert done.stdout.strip().splitlines()[-1] == "[]", done.stdout
    # The bound's names still load on first use.
    from locsec.studies import MissionBound, mission_bound

    assert MissionBound.__name__ == "MissionBound" and callable(mission_bound)
