"""``locsec bound --max-memory``: a request about 10x beyond the limit is refused before anything
is computed, on one line with its estimate and exit code 2 (issue 24, item 1); a feasible one
runs under the same option."""

from __future__ import annotations

import re
import time

import pytest

from locsec.cli import main

LIMIT_GIB = 1.0


@pytest.fixture
def traps(monkeypatch):
    """Anything that computes the bound fails the test."""
    import locsec.studies as studies
    import locsec.studies.bound as bound
    import locsec.studies.bound_problem as bound_problem

    def trap(*args, **kwargs):
        raise AssertionError("computed before the estimate refused the request")

    monkeypatch.setattr(studies, "mission_bound", trap, raising=False)
    monkeypatch.setattr(bound, "mission_bound", trap)
    monkeypatch.setattr(bound, "build_mission", trap)
    monkeypatch.setattr(bound_problem.BoundMission, "bounds", trap)
    monkeypatch.setattr(bound_problem.BoundMission, "evaluate", trap)


def _nodes(count: int) -> list[str]:
    nodes = [[float(k % 20), float(3 + k // 20)] for k in range(count)]
    return ["--set", f"network.nodes={nodes}", "--set", f"network.sigma={[1.0] * count}"]


@pytest.mark.parametrize(
    "driver, options",
    [
        ("starts x steps", ["--starts", "1000", "--set", "steps=300"]),
        ("steps", ["--set", "steps=2000"]),
        ("nodes x steps", [*_nodes(2000), "--set", "steps=300"]),
    ],
)
def test_bound_10x_beyond_max_memory_is_refused_before_computing(
    driver, options, tmp_path, capsys, traps
):
    out = tmp_path / "bound"
    tic = time.perf_counter()
    code = main(["bound", "letter", "--out", str(out), *options, "--max-memory", str(LIMIT_GIB)])
    seconds = time.perf_counter() - tic
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1, err
    found = re.search(
        r"bound letter \((\d+) problems x (\d+) starts.* needs about ([0-9.e+]+) "
        r"(GiB|MiB) \(~",
        err,
    )
    assert found, err
    gib = float(found.group(3)) / (1 if found.group(4) == "GiB" else 1024)
    assert gib >= 10 * LIMIT_GIB, err
    assert "more than the memory limit 1 GiB" in err
    assert "use fewer starts, budgets or steps" in err
    assert not out.exists()
    assert seconds < 10, driver  # the promise; nothing is computed (the traps)


def test_feasible_bound_runs_under_the_limit(tmp_path, capsys):
    out = tmp_path / "bound"
    argv = ["bound", "letter", "--deviations", "0,2.5", "--targets", "final", "--no-figures"]
    assert main([*argv, "--out", str(out), "--max-memory", str(LIMIT_GIB)]) == 0
    assert (out / "bound.json").exists()
    assert "2 problems" not in capsys.readouterr().err


def test_bound_refusal_names_the_time(tmp_path, capsys, traps):
    """The estimate's time is in the message: more starts, more time."""
    times = []
    for starts in ("10", "100"):
        argv = ["bound", "letter", "--out", str(tmp_path / starts), "--starts", starts]
        assert main([*argv, "--set", "steps=300", "--max-memory", "0.2"]) == 2
        err = capsys.readouterr().err
        found = re.search(r"\(~([0-9.]+) (s|min|h|days)\)", err)
        assert found, err
        unit = {"s": 1, "min": 60, "h": 3600, "days": 86400}[found.group(2)]
        times.append(float(found.group(1)) * unit)
    assert times[1] > 5 * times[0]
