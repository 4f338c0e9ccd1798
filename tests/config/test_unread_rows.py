"""Settings nothing reads are refused on every path (issue 24, item 5): compare's rows and a
sweep's [grid] and [set], by the declared "read only when" conditions
(:func:`locsec.config.settings.study_conditions`), as a scenario file's are."""

from __future__ import annotations

import pytest
from test_settings import UNREAD

from conftest import LETTER_TEXT, ROOT
from locsec.cli import main
from locsec.config.scenario import letter_scenario, load_scenario, parse_scenario
from locsec.config.settings import SETTINGS, study_conditions
from locsec.errors import ValidationError
from locsec.studies.plan import plan_compare
from locsec.studies.sweep import SweepSpec, build_sweep

#: The settings whose study condition is narrower than their file's: (value, where unread,
#: where read), as UNREAD of test_settings.
STUDY_UNREAD = {
    "controller.alpha": (2.0, {"controller.name": "nominal"}, {"controller.name": "taylor"}),
    # a sweep point rolls out no random baseline: only the random controller reads these
    "random.mean": ([1.0, 0.0], {"controller.name": "taylor"}, {"controller.name": "random"}),
    "random.variance": ([1.0, 1.0], {"controller.name": "taylor"}, {"controller.name": "random"}),
    "adversary.unknown_input_std": (
        0.3,
        {"adversary.input_knowledge": "applied"},
        {"adversary.input_knowledge": "none"},
    ),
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


@pytest.mark.parametrize(
    ("extra", "field"),
    [
        ('[controller]\nnodes = "worst"\n', "controller.nodes"),
        ("[controller]\nnode_draws = 8\n", "controller.node_draws"),
        (
            '[controller]\nname = "horizon"\noptions = {plan_constraints = true}\n',
            "controller.options.plan_constraints",
        ),
        (
            '[controller]\nname = "horizon"\n'
            'options = {solver = "ipopt", plan_constraints = true}\n'
            "[safety]\nspeed_max = 5.0\n",
            "controller.options.plan_constraints",
        ),
        ("[safety]\n[[safety.keep_out]]\ncenter = [0.0, 0.0]\nradius = 2.0\n", "start"),
    ],
)
def test_settings_without_effect_are_refused(extra, field):
    """Settings the chosen controller never reads (node draws, plan constraints without the
    constraints they plan) were once accepted and ignored, and a start inside a zone accepted."""
    with pytest.raises(ValidationError) as err:
        parse_scenario(LETTER_TEXT + extra)
    assert any(p.field == field for p in err.value.problems), str(err.value)


@pytest.mark.parametrize(
    ("kind", "field", "value"),
    [("waypoints", "turn_max", 0.5), ("heading", "gain", 5.0), ("heading", "damping", 0.0)],
)
def test_nominal_fields_of_the_other_tracker_are_refused(kind, field, value):
    """A field of the other tracker (turn_max on a waypoint nominal, gain or damping on a heading
    one) was once accepted and ignored."""
    base = load_scenario(
        ROOT / "scenarios" / ("unicycle.toml" if kind == "heading" else "waypoints.toml")
    )
    with pytest.raises(ValidationError) as err:
        base.with_updates({f"nominal.{field}": value})
    assert any(p.field == f"nominal.{field}" for p in err.value.problems), str(err.value)


def _refused(extra: str) -> list[ValidationError]:
    with pytest.raises(ValidationError) as err:
        parse_scenario(LETTER_TEXT + extra)
    return err.value.problems


@pytest.mark.parametrize(
    ("extra", "field"),
    [
        ("[safety]\nmargin = 0.3\n", "safety.margin"),
        ("[safety]\nspeed_max = 3.0\ngains = [0.3, 0.3]\n", "safety.gains"),
        ("[safety]\nspeed_max = 3.0\nu_norm = '2'\n", "safety.u_norm"),
        ("[safety]\nu_max = 2.0\nsides = 12\n", "safety.sides"),
    ],
)
def test_safety_settings_no_constraint_reads_are_refused(extra, field):
    """Safety settings no constraint reads (a margin with no zone, polygon sides with no 2-norm
    limit) were once accepted and ignored."""
    problems = _refused(extra)
    assert [p.field for p in problems] == [field], problems
    assert "has no effect" in problems[0].reason


@pytest.mark.parametrize(
    "extra",
    [
        "[safety]\nu_max = 2.0\nu_norm = '2'\nsides = 12\n",
        "[safety]\nspeed_max = 3.0\nsides = 12\n",
        "[safety]\nmargin = 0.3\ngains = [0.3, 0.3]\n[[safety.keep_out]]\ncenter = [5.0, 5.0]\n"
        "radius = 1.0\n",
    ],
)
def test_safety_settings_that_are_read_are_accepted(extra):
    """Each setting is read, so it is accepted and carried into the constraints (a scenario
    always has a safety table, so ``is not None`` would hold whatever was parsed)."""
    safety = parse_scenario(LETTER_TEXT + extra).build_safety()
    for line in extra.splitlines():
        key, _, value = line.partition(" = ")
        if key in ("u_max", "speed_max", "margin", "sides"):
            assert getattr(safety, key) == float(value)


@pytest.mark.parametrize(
    ("options", "field"),
    [
        ('name = "horizon"\noptions = {samples = 8}', "controller.options.samples"),
        (
            'name = "expected"\noptions = {belief = "point", samples = 8}',
            "controller.options.samples",
        ),
        ('name = "horizon"\noptions = {target = "mean"}', "controller.options.target"),
        (
            'name = "exact"\noptions = {terminal_goal = [10.0, 0.0]}',
            "controller.options.terminal_goal",
        ),
    ],
)
def test_options_another_option_leaves_unread_are_refused(options, field):
    """Options another option leaves unread (samples without a particle belief, target without the
    posterior objective, a terminal goal without a radius) were once accepted and ignored."""
    problems = _refused(f"[controller]\n{options}\n")
    assert [p.field for p in problems] == [field], problems
    assert "has no effect" in problems[0].reason


@pytest.mark.parametrize(
    "options",
    [
        'name = "expected"\noptions = {samples = 8}',
        'name = "horizon"\noptions = {belief = "particles", samples = 8}',
        'name = "horizon"\noptions = {target = "mean", objective = "posterior"}',
        'name = "exact"\noptions = {terminal_goal = [10.0, 0.0], terminal_radius = 1.0}',
    ],
)
def test_options_that_are_read_are_accepted(options):
    """Accepted, and the controller built from them carries every option given."""
    scenario = parse_scenario(LETTER_TEXT + f"[controller]\n{options}\n")
    given = scenario.controller.options
    assert given  # the options were read from the file, not dropped
    controller = scenario.build_controller()
    for key, value in given.items():
        assert getattr(controller, key) == (tuple(value) if isinstance(value, list) else value)


@pytest.mark.parametrize(
    ("extra", "field"),
    [
        ('[adversary]\nmotion = "double_integrator"\n', "adversary.motion"),
        (
            '[adversary]\nresampling = "residual"\ness_threshold = 0.0\n',
            "adversary.resampling",
        ),
        (
            "[adversary]\nroughening = 0.1\ness_threshold = 0.0\nfilter = 'bootstrap'\n",
            "adversary.roughening",
        ),
        (
            '[controller]\nname = "horizon"\noptions = {plan_constraints = false}\n',
            "controller.options.plan_constraints",
        ),
    ],
)
def test_more_settings_without_effect_are_refused(extra, field):
    """Adversary settings of another filter, and ``plan_constraints = false``, were once accepted
    and ignored."""
    base = LETTER_TEXT.replace("[adversary]\nparticles = 100\n", "")
    with pytest.raises(ValidationError) as err:
        parse_scenario(base + extra.replace("[adversary]\n", "[adversary]\nparticles = 100\n"))
    assert [p.field for p in err.value.problems] == [field], err.value.problems
