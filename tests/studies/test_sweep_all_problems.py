"""A sweep file with several mistakes is answered with all of them, the file named once (issue
24, item 2), as a scenario file is. Root cause guarded: the sweep re-raised only the first
problem of its [set] and stopped at the first bad grid value."""

from __future__ import annotations

import pytest

from locsec.errors import ValidationError
from locsec.studies.sweep import load_sweep


@pytest.mark.parametrize(
    ("text", "fields"),
    [
        (
            '[set]\n"dynamics.dt" = -1.0\n"controller.alpha" = -1.0\n'
            '[grid]\n"monte_carlo.seed" = [0]\n',
            ["set: dynamics.dt", "set: controller.alpha"],
        ),
        (
            '[grid]\n"controller.alpha" = [1.0, -1.0, -2.0]\n"network.sigma" = [-2.0]\n',
            [
                "grid.controller.alpha[1]: controller.alpha",
                "grid.controller.alpha[2]: controller.alpha",
                "grid.network.sigma[0]: network.sigma",
            ],
        ),
        (
            '[set]\n"network.sigma" = -3.0\n[grid]\n"controller.alpha" = [1.0, -1.0]\n',
            ["set: network.sigma", "grid.controller.alpha[1]: controller.alpha"],
        ),
    ],
)
def test_every_problem_of_a_sweep_file_is_named(tmp_path, text, fields):
    path = tmp_path / "sweep.toml"
    path.write_text('scenario = "letter"\n' + text)
    with pytest.raises(ValidationError) as info:
        load_sweep(path)
    named = [p.field for p in info.value.problems]
    assert named == [f"{path}: {fields[0]}", *fields[1:]]
    assert str(info.value).count(str(path)) == 1
