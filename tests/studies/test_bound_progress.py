"""``locsec bound`` is never silent for long (issue 22, honest waits): ``mission_bound`` reports
each problem's first solve (and each IPOPT solve) to ``progress``, as many as ``bound_tasks``
says, and the command draws them as a bar (``--no-progress``: none)."""

from __future__ import annotations

import pytest

from locsec.config.scenario import letter_scenario
from locsec.errors import ValidationError
from locsec.studies.bound import bound_tasks, mission_bound


@pytest.mark.parametrize(
    ("deviations", "arrive", "targets"),
    [((0.0, 3.0), None, ("final",)), ((2.0, 4.0, 6.0), 1.0, ("final", "mean"))],
)
def test_progress_counts_every_problem_once(deviations, arrive, targets):
    calls: list[int] = []
    result = mission_bound(
        letter_scenario(), deviations, arrive_within=arrive, targets=targets, progress=calls.append
    )
    assert calls == [1] * bound_tasks(deviations, arrive, targets, False)
    assert len(calls) == len(result.points)


def test_ipopt_solves_are_counted_too():
    pytest.importorskip("casadi")
    calls: list[int] = []
    mission_bound(
        letter_scenario(), (0.0, 3.0), targets=("final",), ipopt=True, progress=calls.append
    )
    assert sum(calls) == bound_tasks((0.0, 3.0), None, ("final",), True) == 4


def test_a_progress_that_is_not_callable_is_named():
    with pytest.raises(ValidationError, match="progress"):
        mission_bound(letter_scenario(), (3.0,), progress=3)


def test_the_command_draws_a_bar_or_none(cli, tmp_path):
    argv = ["bound", "letter", "--deviations", "2,4", "--targets", "final", "--no-figures"]
    code, _, err = cli(*argv, "--out", tmp_path / "a")
    assert code == 0 and "problem" in err  # tqdm's bar on stderr, its unit named
    code, _, err = cli(*argv, "--out", tmp_path / "b", "--no-progress")
    assert code == 0 and "problem" not in err
