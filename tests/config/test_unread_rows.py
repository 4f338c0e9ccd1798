"""Settings nothing reads are refused on every path (issue 24, item 5): compare's rows and a
sweep's [grid] and [set], by the declared "read only when" conditions
(:func:`locsec.config.settings.study_conditions`), as a scenario file's are."""

from __future__ import annotations

import pytest
from test_settings import UNREAD

from locsec.cli import main
from locsec.config.scenario import letter_scenario
from locsec.config.settings import SETTINGS, study_conditions
from locsec.errors import ValidationError
from locsec.studies.plan import plan_compare
from locsec.studies.sweep import SweepSpec, build_sweep

#: The settings whose study condition is narrower than their file's: (value, where unread,
#: where read), as UNREAD of test_settings.
STUDY_UNREAD = {
    "controller.alpha": (2.0, {"controller.name": "nominal"}, {"controller.name": "taylor"}),
}


def _valid(context: dict) -> dict:
    """A context of test_settings made a whole valid scenario (waypoints with their steps)."""
    if "nominal.waypoints" in context:
        return {"nominal.arrive_by": [8], **context}
    return context


EXAMPLES = {
    path: (value, _valid(unread), _valid(read))
    for path, (value, unread, read) in {**UNREAD, **STUDY_UNREAD}.items()
}
SMALL = {"monte_carlo.runs": 2, "adversary.particles": 20}


def test_every_setting_with_a_condition_has_an_example():
    assert set(EXAMPLES) == {p for p in SETTINGS if study_conditions(p)}


@pytest.mark.parametrize("path", sorted(EXAMPLES))
def test_a_grid_over_a_setting_no_point_reads_is_refused_naming_the_grid_field(path):
    value, unread, read = EXAMPLES[path]
    default = SETTINGS[path].default_value()
    grid = {path: [default, value]}
    with pytest.raises(ValidationError) as info:
        build_sweep(SweepSpec(scenario="letter", set={**SMALL, **unread}, grid=grid))
    assert info.value.field == f"grid.{path}", str(info.value)
    assert info.value.kind == "no_effect"
    assert "has no effect" in info.value.reason
    # where some point reads it, it is not refused (another rule may refuse the example)
    try:
        build_sweep(SweepSpec(scenario="letter", set={**SMALL, **read}, grid={path: [value]}))
    except ValidationError as exc:
        assert not str(exc).startswith(f"grid.{path} "), str(exc)


@pytest.mark.parametrize("path", sorted(EXAMPLES))
def test_a_set_field_no_point_reads_is_refused_even_at_its_default(path):
    _, unread, _ = EXAMPLES[path]
    if path in unread:
        pytest.skip("the unread context sets the field itself")
    default = SETTINGS[path].default_value()
    with pytest.raises(ValidationError) as info:
        build_sweep(SweepSpec(scenario="letter", set={**SMALL, **unread, path: default}))
    assert info.value.field == f"set.{path}", str(info.value)


def test_a_grid_read_at_some_points_is_accepted():
    grid = {"controller.name": ["nominal", "taylor"], "controller.alpha": [1.0, 2.0]}
    assert len(build_sweep(SweepSpec(scenario="letter", set=SMALL, grid=grid)).points) == 4


@pytest.mark.parametrize(
    ("controllers", "index"),
    [(["nominal"], 0), (["random"], 0), (["taylor", "random"], 1), (["nominal", "taylor"], 0)],
)
def test_compare_refuses_rows_of_a_controller_without_alpha(controllers, index):
    with pytest.raises(ValidationError) as info:
        plan_compare(letter_scenario(), controllers=controllers, runs=2, particles=20)
    assert info.value.field == f"--controllers[{index}]"
    assert info.value.kind == "no_effect"
    with pytest.raises(ValidationError):
        plan_compare(letter_scenario(), controllers=controllers, alphas=[1.0, 2.0], runs=2)


def test_compare_of_secrecy_controllers_is_planned():
    plan = plan_compare(letter_scenario(), controllers=["taylor"], runs=2, particles=20)
    assert plan.controllers == ("taylor",)


def test_the_cli_refuses_in_one_line_with_exit_2(capsys, tmp_path):
    code = main(
        ["compare", "letter", "--controllers", "random", "--runs", "2", "--out", str(tmp_path)]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and err[0].startswith("locsec: error: --controllers[0] = 'random'")
    sweep = tmp_path / "sweep.toml"
    margin = SETTINGS["safety.margin"].default  # the default among the values: was accepted
    sweep.write_text(f'scenario = "letter"\n[grid]\n"safety.margin" = [{margin}, 0.5]\n')
    code = main(["sweep", str(sweep), "--out", str(tmp_path / "s")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and err[0].startswith(f"locsec: error: {sweep}: grid.safety.margin = ")
