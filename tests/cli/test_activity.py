"""``map`` and ``animate`` are never silent for long (issue 22, honest waits): they say what they
do (the rollout's runs, the grid, each frame, the writing) and a heartbeat says it again with the
seconds it has lasted (:func:`locsec.cli.common.activity`); ``--no-progress``: nothing."""

from __future__ import annotations

import io
import threading
import time

import pytest

from locsec.cli.common import activity
from locsec.config.scenario import letter_scenario
from locsec.output import animation, maps

SMALL = {"runs": 2, "particles": 30, "resolution": 12, "bound": False, "dpi": 20}


class _Log(io.StringIO):
    """A standard error that is not a terminal."""

    def isatty(self) -> bool:
        return False


def test_a_stage_is_said_once_and_again_with_its_seconds(monkeypatch):
    log = _Log()
    monkeypatch.setattr("sys.stderr", log)

    def again() -> list[str]:
        lines = log.getvalue().splitlines()[1:]
        return [line for line in lines if line.startswith("map letter: det J on the grid ... ")]

    with activity(True, "map letter", every=0.05) as status:
        status("det J on the grid")
        # A long stage: the heartbeat says it again (waited for, up to 20 s on a loaded machine).
        deadline = time.monotonic() + 20.0
        while len(again()) < 3 and time.monotonic() < deadline:
            time.sleep(0.05)
        status("det J on the grid")  # unchanged: not said again
    assert log.getvalue().splitlines()[0] == "map letter: det J on the grid ..."
    assert len(again()) >= 3 and all(line.endswith(" s") for line in again())
    assert not any(t.name == "locsec-activity" for t in threading.enumerate())  # joined


def test_a_log_gets_a_line_a_second_at_most_on_changes(monkeypatch):
    log = _Log()
    monkeypatch.setattr("sys.stderr", log)
    with activity(True, "animate letter", every=60.0) as status:
        for k in range(50):
            status(f"frame {k + 1} of 50")
    assert log.getvalue().splitlines() == ["animate letter: frame 1 of 50 ..."]


def test_disabled_says_nothing(monkeypatch):
    log = _Log()
    monkeypatch.setattr("sys.stderr", log)
    with activity(False, "map letter", every=0.01) as status:
        status("rollout")
        time.sleep(0.05)
    assert log.getvalue() == ""


def test_the_map_and_the_film_say_their_stages_in_order(tmp_path):
    said: list[str] = []
    maps.write_map(letter_scenario(), tmp_path / "m.png", **SMALL, status=said.append)
    stages = [s.split(":")[0] if s.startswith("rollout") else s for s in said]
    assert stages[0] == "rollout" and said[-1] == "writing m.png"
    assert "rollout: 2 of 2 runs of taylor" in said
    assert said.index("drawing the map") > said.index(
        "det J on the grid (12 points along the longer side)"
    )
    said.clear()
    animation.animate(letter_scenario(), tmp_path / "a.gif", resolution=10, particles=30, dpi=20,
                      status=said.append)  # fmt: skip
    steps = letter_scenario().steps
    assert [s for s in said if s.startswith("frame")] == [
        f"frame {k} of {steps + 1}" for k in range(1, steps + 2)
    ]


@pytest.mark.parametrize("quiet", [False, True])
def test_the_command_says_its_stages_unless_told_not_to(cli, tmp_path, quiet):
    argv = ["map", "letter", "--out", tmp_path / "m.png", "--runs", "2", "--resolution", "12"]
    argv += ["--particles", "30", "--no-bound"] + (["--no-progress"] if quiet else [])
    code, out, err = cli(*argv)
    assert code == 0 and "wrote" in out
    assert ("map letter: rollout: 0 of 2 runs of taylor ..." in err) is not quiet
    assert (err == "") is quiet
