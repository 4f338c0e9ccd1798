"""Regressions of the second outside attack on 0.4.0 (safety settings, NetCDF, maps): one test per
root cause, each seen failing with its fix reverted."""

from __future__ import annotations

import pytest

from locsec.config.scenario import parse_scenario
from locsec.errors import ValidationError

LETTER = """
steps = 6
[network]
nodes = [[5.0, 3.0], [5.0, 10.0], [10.0, 10.0]]
[nominal]
kind = "schedule"
schedule = [{start = 0, u = [0.5, 0.5]}]
[adversary]
particles = 100
[monte_carlo]
runs = 10
"""


def _problems(extra: str) -> list[ValidationError]:
    with pytest.raises(ValidationError) as err:
        parse_scenario(LETTER + extra)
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
    # was: accepted and ignored (a margin with no zone, polygon sides with no 2-norm limit)
    problems = _problems(extra)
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
    safety = parse_scenario(LETTER + extra).build_safety()
    for line in extra.splitlines():
        key, _, value = line.partition(" = ")
        if key in ("u_max", "speed_max", "margin", "sides"):
            assert getattr(safety, key) == float(value)


@pytest.mark.parametrize(
    ("zone", "margin", "refused"),
    [
        ("center = [1.2, 0.0]\nradius = 1.0", 0.5, True),  # 0.2 m away, margin 0.5
        ("center = [1.2, 0.0]\nradius = 1.0", 0.1, False),
        ("vertices = [[0.3, -1.0], [2.0, -1.0], [2.0, 1.0], [0.3, 1.0]]", 0.5, True),
    ],
)
def test_a_start_within_the_margin_is_refused(zone, margin, refused):
    # was: accepted; the barrier's guarantee needs h(p_0) = sd(p_0) - margin >= 0
    extra = f"[safety]\nmargin = {margin}\n[[safety.keep_out]]\n{zone}\n"
    if not refused:
        parse_scenario(LETTER + extra)
        return
    problems = _problems(extra)
    assert [p.field for p in problems] == ["start"]
    assert "within safety.margin" in problems[0].reason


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
    # was: accepted and ignored (samples without a particle belief, target without the
    # posterior objective, a terminal goal without a terminal radius)
    problems = _problems(f"[controller]\n{options}\n")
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
    scenario = parse_scenario(LETTER + f"[controller]\n{options}\n")
    given = scenario.controller.options
    assert given  # the options were read from the file, not dropped
    controller = scenario.build_controller()
    for key, value in given.items():
        assert getattr(controller, key) == (tuple(value) if isinstance(value, list) else value)


def test_a_bad_option_type_is_said_once_and_not_as_a_traceback():
    # was: a ValueError from float('abc'); and one bad belief said twice
    problems = _problems(
        '[controller]\nname = "horizon"\noptions = {terminal_goal = [1.0, 0.0], '
        'terminal_radius = "abc", belief = 3}\n'
    )
    described = [p.describe() for p in problems]
    assert len(described) == len(set(described)) == 2, described
    assert {p.field for p in problems} == {
        "controller.options.terminal_radius",
        "controller.options.belief",
    }


def test_an_alpha_for_nominal_is_kept_for_the_gymnasium_reward():
    # not refused in the file: the environment's reward reads controller.alpha
    pytest.importorskip("gymnasium")
    from locsec.envs.secrecy import make_setup

    scenario = parse_scenario(LETTER + '[controller]\nname = "nominal"\nalpha = 4.5\n')
    assert make_setup(scenario, n_particles=20).alpha == 4.5


@pytest.mark.parametrize(
    "argv",
    [
        ["map", "--controller", "nominal", "--alpha", "3", "--out", "m.png"],
        ["animate", "--controller", "random", "--alpha", "2", "--out", "a.gif"],
    ],
)
def test_cli_alpha_for_a_controller_without_one_is_refused(argv, tmp_path, capsys):
    from locsec.cli import main

    path = tmp_path / "s.toml"
    path.write_text(LETTER)
    argv = [argv[0], str(path), *argv[1:-1], str(tmp_path / argv[-1])]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "--alpha" in err and "no secrecy parameter" in err and "Traceback" not in err
    assert not list(tmp_path.glob("[ma].*"))


def test_cli_alphas_for_a_scenario_controller_without_one_is_refused(tmp_path, capsys):
    from locsec.cli import main

    path = tmp_path / "s.toml"
    path.write_text(LETTER + '[controller]\nname = "nominal"\nalpha = 4.5\n')
    out = tmp_path / "o"
    assert main(["run", str(path), "--alphas", "1,2", "--out", str(out), "--no-figures"]) == 2
    assert "--alphas" in capsys.readouterr().err and not out.exists()


# -- the labelled export through the Python API ------------------------------------------------
def _speed_only_rollout():
    from locsec.studies import scenario_roller

    scenario = parse_scenario(LETTER + "[safety]\nspeed_max = 5.0\n")
    scenario = scenario.with_updates({"monte_carlo.runs": 2, "adversary.particles": 20})
    return scenario_roller(scenario, workers=1)(scenario.build_controller())


def test_to_xarray_of_a_speed_limit_only_rollout_is_written_by_plain_to_netcdf(tmp_path):
    # was: to_xarray() kept zone_clearance (run, zone=0), which NetCDF-3 cannot read back
    xr = pytest.importorskip("xarray")
    from locsec.sim.results import rollout_from_xarray

    result = _speed_only_rollout()
    assert result.zone_clearance.shape == (2, 0)
    result.to_xarray().to_netcdf(tmp_path / "r.nc", engine="scipy")
    back = rollout_from_xarray(xr.load_dataset(tmp_path / "r.nc", engine="scipy"))
    assert back.zone_clearance.shape == (2, 0)
    assert back.states.tobytes() == result.states.tobytes()


def test_a_damaged_dataset_is_refused_by_name():
    # was: a NaN in states, or states cut to 3 times for 10 steps, read without a word
    pytest.importorskip("xarray")
    import numpy as np

    from locsec.sim.results import rollout_from_xarray

    ds = _speed_only_rollout().to_xarray()
    bad = ds.copy(deep=True)
    bad["states"].values[1, 2, 0] = np.nan
    with pytest.raises(ValidationError) as err:
        rollout_from_xarray(bad)
    assert err.value.field == "ds.states[1, 2, 0]"
    with pytest.raises(ValidationError) as err:
        rollout_from_xarray(ds.isel(t=slice(0, 3)))
    assert err.value.field == "ds.t"
    minus = ds.copy(deep=True)
    minus["plan_clearance"].values[0, 0] = -np.inf
    with pytest.raises(ValidationError, match="plan_clearance"):
        rollout_from_xarray(minus)


@pytest.mark.parametrize(
    ("call", "field"),
    [
        (lambda r, e: r.to_xarray(note=float("nan")), "metadata.note"),
        (lambda r, e: r.to_xarray(timing="yes"), "timing"),
        (lambda r, e: e.cases_to_xarray(None), "labelled"),
        (lambda r, e: e.cases_to_xarray([("taylor", float("nan"), r)]), "labelled[0].alpha"),
    ],
)
def test_export_arguments_are_checked(call, field):
    pytest.importorskip("xarray")
    from locsec.sim import labelled as export

    with pytest.raises(ValidationError) as err:
        call(_speed_only_rollout(), export)
    assert err.value.field == field


def test_api_arguments_of_the_scenario_are_checked():
    # was: AttributeError / TypeError from deep inside
    from locsec.config.scenario import letter_scenario, load_scenario

    scenario = letter_scenario()
    for updates in ({3: 1.0}, {"a..b": 1.0}, [("steps", 3)]):
        with pytest.raises(ValidationError) as err:
            scenario.with_updates(updates)
        assert err.value.field == "updates"
    with pytest.raises(ValidationError) as err:
        load_scenario({"steps": 3})
    assert err.value.field == "path"
    with pytest.raises(ValidationError) as err:
        scenario.build_controller(name="horizon", samples=8)
    assert err.value.field == "controller.options.samples"


# -- estimates, messages, the environments --------------------------------------------------
def test_the_time_estimate_counts_the_steps_not_only_the_particles():
    # was: 3 x 1e5 steps with 1 particle estimated at "~0 s" (it takes minutes)
    from locsec.studies import estimate

    long = estimate.estimate_rollouts(3, 2, 100_000, 1, 3, workers=1)
    assert long.step_seconds == pytest.approx(3 * 100_000 * estimate.STEP_SECONDS)
    assert "~2 min" in long.describe() or "~3 min" in long.describe(), long.describe()
    assert "particle-steps" not in estimate.estimate_sweep_points(4).describe()


def test_a_failed_replace_names_the_target_not_the_temporary(tmp_path, monkeypatch):
    # was: "cannot write to .../.imm.png.<hex>.tmp.png" for an immutable imm.png
    import os

    from locsec import store as io

    def refuse(src, dst):
        raise PermissionError(1, "Operation not permitted", str(src), str(dst))

    monkeypatch.setattr(io.os, "replace", refuse)
    target = tmp_path / "imm.png"
    with pytest.raises(PermissionError) as err:
        with io.atomic_path(target, keep_suffix=True) as tmp:
            tmp.write_bytes(b"x")
    assert err.value.filename == str(target)
    assert os.listdir(tmp_path) == []  # the temporary file is gone


def test_environments_refuse_a_batch_beyond_memory_and_unknown_reset_options():
    pytest.importorskip("gymnasium")
    from locsec.envs import SecrecyEnv, SecrecyVectorEnv
    from locsec.errors import LocsecError

    with pytest.raises(LocsecError, match="memory limit"):
        SecrecyVectorEnv(10**9, "letter", n_particles=20)  # was: MemoryError on reset
    with pytest.raises(LocsecError, match="memory limit"):
        SecrecyEnv("letter", n_particles=10**9)
    with pytest.raises(ValidationError) as err:  # was: ignored
        SecrecyEnv("letter", n_particles=20).reset(seed=0, options={"start": [9.0, 9.0, 0, 0]})
    assert err.value.field == "options.start"
    vec = SecrecyVectorEnv(2, "letter", n_particles=20)
    with pytest.raises(ValidationError) as err:
        vec.reset(seed=0, options={"frobnicate": 1})
    assert err.value.field == "options.frobnicate"
    vec.reset(seed=0, options={"reset_mask": [True, True]})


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
    # was: accepted and ignored
    base = LETTER.replace("[adversary]\nparticles = 100\n", "")
    with pytest.raises(ValidationError) as err:
        parse_scenario(base + extra.replace("[adversary]\n", "[adversary]\nparticles = 100\n"))
    assert [p.field for p in err.value.problems] == [field], err.value.problems


def test_a_tdoa_reference_alone_is_refused():
    # was: accepted; a reference without partners measures nothing (det J = 0 everywhere)
    from locsec.core.sensing import TDOA, Range
    from locsec.models.network import Network

    with pytest.raises(ValidationError) as err:
        Network([[0.0, 0.0], [3.0, 1.0]], sensors=[TDOA(0.3, 0), Range(1.0)])
    assert err.value.field == "sensors[0].reference"
    Network([[0.0, 0.0], [3.0, 1.0]], sensors=[TDOA(0.3, 0), TDOA(0.3, 0)])


@pytest.mark.parametrize(
    "extra",
    [
        ["--horizons", "3"],
        ["--horizon-d-max", "0.5"],
        ["--horizon-alphas", "0.5"],
        ["--posterior-alphas", "5"],
    ],
)
def test_compare_options_for_rows_that_do_not_run_are_refused(extra, tmp_path, capsys):
    # was: accepted and ignored with --controllers taylor (or without --objectives posterior)
    from locsec.cli import main

    path = tmp_path / "s.toml"
    path.write_text(LETTER)
    out = tmp_path / "o"
    argv = ["compare", str(path), "--controllers", "taylor", "--alphas", "1", *extra]
    assert main([*argv, "--runs", "2", "--no-figures", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert extra[0] in err and "has no effect" in err and not out.exists()


def test_a_sweep_field_both_set_and_swept_is_refused(tmp_path, capsys):
    # was: the grid overrode [set] without a word
    from locsec.cli import main

    (tmp_path / "s.toml").write_text(LETTER)
    sweep = tmp_path / "w.sweep.toml"
    sweep.write_text(
        'scenario = "s.toml"\n[set]\n"monte_carlo.runs" = 2\n[grid]\n"monte_carlo.runs" = [2, 3]\n'
    )
    assert main(["sweep", str(sweep), "--out", str(tmp_path / "o")]) == 2
    assert "set.monte_carlo.runs" in capsys.readouterr().err


def test_a_rollout_read_without_timing_can_be_exported_and_read_again(tmp_path):
    # review: the reader's own "not timed" NaN marker was refused on the second read
    xr = pytest.importorskip("xarray")
    from locsec.sim.labelled import write_netcdf
    from locsec.sim.results import rollout_from_xarray, rollout_to_xarray

    write_netcdf(tmp_path / "a.nc", rollout_to_xarray(_speed_only_rollout(), timing=False))
    once = rollout_from_xarray(xr.load_dataset(tmp_path / "a.nc", engine="scipy"))
    twice = rollout_from_xarray(once.to_xarray())
    assert twice.decision_seconds.shape == once.decision_seconds.shape
    assert twice.states.tobytes() == once.states.tobytes()


def test_another_controller_does_not_inherit_the_files_options():
    # review: map --controller horizon on an "expected" file with samples = 32 was refused
    # ("samples has no effect with belief = 'point'"); the options are the file controller's
    scenario = parse_scenario(
        LETTER + '[controller]\nname = "expected"\noptions = {samples = 32}\n'
    )
    assert scenario.build_controller().samples == 32
    horizon = scenario.build_controller(name="horizon")
    assert horizon.samples == type(horizon)().samples and horizon.horizon == 5


def _sweep(tmp_path, body: str, capsys) -> tuple[int, str]:
    from locsec.cli import main

    (tmp_path / "s.toml").write_text(LETTER.replace("runs = 10", "runs = 2"))
    sweep = tmp_path / "w.sweep.toml"
    sweep.write_text('scenario = "s.toml"\n' + body)
    code = main(["sweep", str(sweep), "--out", str(tmp_path / "o"), "--no-progress"])
    return code, capsys.readouterr().err


def test_a_sweep_setting_idle_at_some_points_is_accepted(tmp_path, capsys):
    # review: [set] resampling with ess_threshold swept over 0 was refused at point 0; and a
    # [set] field read only with a grid value was refused on [set] alone
    body = (
        '[set]\n"adversary.particles" = 20\n"adversary.filter" = "bootstrap"\n'
        '"adversary.resampling" = "multinomial"\n[grid]\n"adversary.ess_threshold" = [0.0, 0.5]\n'
    )
    code, err = _sweep(tmp_path, body, capsys)
    assert code == 0, err


def test_a_sweep_setting_idle_at_every_point_is_refused(tmp_path, capsys):
    body = (
        '[set]\n"adversary.particles" = 20\n"adversary.filter" = "bootstrap"\n'
        '"adversary.resampling" = "multinomial"\n"adversary.ess_threshold" = 0.0\n'
        '[grid]\n"controller.alpha" = [1.0, 2.0]\n'
    )
    code, err = _sweep(tmp_path, body, capsys)
    assert code == 2 and "every grid point: adversary.resampling" in err, err


@pytest.mark.parametrize("extra", [["--alphas", "1"], ["--horizon-d-max", "0.3"]])
def test_compare_det_j_options_without_the_det_j_objective_are_refused(extra, tmp_path, capsys):
    # review: with --objectives posterior only, the det_j rows' options were ignored
    from locsec.cli import main

    path = tmp_path / "s.toml"
    path.write_text(LETTER)
    argv = ["compare", str(path), "--controllers", "horizon", "--objectives", "posterior"]
    argv += ["--horizons", "2", "--posterior-alphas", "10", *extra, "--runs", "2"]
    assert main([*argv, "--no-figures", "--out", str(tmp_path / "o")]) == 2
    assert extra[0] in capsys.readouterr().err


# -- attack 2 (numerical, Python API) --------------------------------------------------------
def test_node_draws_and_filters_check_their_arguments():
    # was: raw ValueError/TypeError, NaN nodes, the last candidate for a negative uniform, a
    # raw MemoryError, and a NaN measurement that left the weights as they were, unseen
    import numpy as np

    from locsec.config.scenario import letter_scenario
    from locsec.errors import LocsecError
    from locsec.models.uncertain import NodeUncertainty

    scenario = letter_scenario()
    plant = scenario.build_plant()
    nodes = plant.network.nodes
    cands = (None, np.array([[5.0, 10.0], [6.0, 10.0]]), None)
    draws = NodeUncertainty(np.array([0.5, 0.0, 0.5]), cands)
    for count in (-1, 2.5, True):
        with pytest.raises(ValidationError) as err:
            draws.sample(nodes, np.random.default_rng(0), count)
        assert err.value.field == "count"
    with pytest.raises(ValidationError, match="normal"):
        draws.draw(nodes, np.full((3, 2), np.nan), np.zeros(3))
    with pytest.raises(ValidationError, match="uniform"):
        draws.draw(nodes, np.zeros((3, 2)), np.array([0.0, -0.5, 0.0]))
    for name in ("rbpf", "bootstrap"):
        variant = scenario.with_updates({"adversary.filter": name})
        with pytest.raises(LocsecError, match="memory limit"):
            variant.build_adversary(plant, particles=10**12).init(np.random.default_rng(0), 1)
        adv = variant.build_adversary(plant, particles=50)
        state = adv.init(np.random.default_rng(0), 2)
        with pytest.raises(ValidationError) as err:
            adv.step(state, np.zeros((2, 2)), np.full((2, 3), np.nan), np.random.default_rng(1))
        assert err.value.field.startswith("ranges")


def test_det_fim_bound_refuses_a_node_count_beyond_floats():
    # was: a raw OverflowError for 10**400 nodes
    from locsec.core import fisher

    with pytest.raises(ValidationError) as err:
        fisher.det_fim_bound(1.0, 10**400)
    assert err.value.field == "n_nodes"
    assert fisher.det_fim_bound(1.0, 3) == 2.25
