"""The public functions an outside attack found unchecked (issue 24, item 3): each refuses a bad
argument with a ``ValidationError`` naming it, before anything is computed or written; a flag is
True or False (``"no"`` is truthy), and 0 never means "the default"."""

from __future__ import annotations

from pathlib import Path

import pytest

from locsec import studies
from locsec.config.scenario import load_scenario
from locsec.errors import ValidationError
from locsec.output import animation, maps
from locsec.store import check_output_folder
from locsec.studies.sweep import load_sweep, run_sweep

SMALL = {"monte_carlo.runs": 2, "adversary.particles": 20}


@pytest.fixture
def scenario():
    return load_scenario("letter").with_updates(SMALL)


@pytest.fixture
def sweep(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(
        'scenario = "letter"\n[set]\n"monte_carlo.runs" = 2\n"adversary.particles" = 20\n'
        '[grid]\n"controller.alpha" = [0.5, 1.0]\n'
    )
    return load_sweep(path)


@pytest.mark.parametrize("force", ["no", "", 1, None])
def test_a_picture_never_takes_a_truthy_string_for_force(scenario, tmp_path, force):
    mine = tmp_path / "notmine.gif"
    mine.write_text("hi")
    with pytest.raises(ValidationError, match="force"):
        animation.animate(scenario, mine, particles=20, resolution=20, force=force)
    with pytest.raises(ValidationError, match="force"):
        maps.write_map(scenario, tmp_path / "m.png", runs=2, force=force)
    assert mine.read_text() == "hi"


@pytest.mark.parametrize("flag", ["replace", "force"])
def test_an_output_folder_s_flags_are_booleans(tmp_path, flag):
    with pytest.raises(ValidationError, match=flag):
        check_output_folder(tmp_path / "out", **{flag: "no"})


@pytest.mark.parametrize("path", [5, None, b"letter.toml", "x\0y.toml", 1.5])
def test_file_names_are_strings_or_paths(path, tmp_path):
    with pytest.raises(ValidationError):
        load_scenario(path)
    with pytest.raises(ValidationError):
        load_sweep(path)
    with pytest.raises(ValidationError):
        check_output_folder(path if path is not None else 5)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"workers": 0}, "workers"),
        ({"workers": -3}, "workers"),
        ({"workers": True}, "workers"),
        ({"workers": 1.5}, "workers"),
        ({"progress": 4}, "progress"),
        ({"notice": "x"}, "notice"),
        ({"scheduler": 5}, "scheduler"),
    ],
)
def test_run_sweep_checks_its_arguments(sweep, tmp_path, kwargs, field):
    with pytest.raises(ValidationError, match=field):
        run_sweep(sweep, tmp_path / "out", **kwargs)
    assert not (tmp_path / "out").exists()


def test_run_sweep_and_load_sweep_name_their_other_arguments(sweep, tmp_path):
    with pytest.raises(ValidationError, match="sweep"):
        run_sweep(None, tmp_path / "out")  # type: ignore[arg-type]  # the mistake tested
    with pytest.raises(ValidationError, match="out"):
        run_sweep(sweep, 5)  # type: ignore[arg-type]  # the mistake tested
    with pytest.raises(ValidationError, match="settings"):
        load_sweep(Path(tmp_path / "s.toml"), settings=5)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"alphas": "1,2"}, "alphas"),
        ({"alphas": 3.0}, "alphas"),
        ({"alphas": [True]}, r"alphas\[0\]"),
        ({"alphas": []}, "alphas"),
        ({"controllers": []}, "controllers"),
        ({"controllers": "taylor"}, "controllers"),
        ({"horizons": [2.5]}, r"horizons\[0\]"),
        ({"posterior_alphas": 7}, "posterior_alphas"),
        ({"bound": "yes"}, "bound"),
    ],
)
def test_compare_checks_its_lists_and_flags(scenario, kwargs, field):
    with pytest.raises(ValidationError, match=field):
        studies.compare(scenario, **kwargs)


def test_compare_names_a_missing_scenario():
    with pytest.raises(ValidationError, match="scenario"):
        studies.compare(None)  # type: ignore[arg-type]  # the mistake tested


@pytest.mark.parametrize("kwargs, field", [({"margin": "a"}, "margin"), ({"status": 3}, "status")])
def test_map_data_checks_its_arguments(scenario, kwargs, field):
    with pytest.raises(ValidationError, match=field):
        maps.map_data(scenario, runs=2, **kwargs)


def test_animation_data_checks_its_status(scenario):
    with pytest.raises(ValidationError, match="status"):
        animation.animation_data(scenario, status="x")
