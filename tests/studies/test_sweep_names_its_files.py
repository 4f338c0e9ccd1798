"""A sweep's errors about the scenario file it names name the sweep file too, whatever the error
(issue 24, item 4): a missing or too big scenario was reported by its own name alone."""

from __future__ import annotations

import pytest

from locsec.checks import MAX_FILE_BYTES
from locsec.errors import LocsecError
from locsec.studies.sweep import load_sweep


@pytest.mark.parametrize("problem", ["missing", "too big", "invalid"])
def test_the_sweep_file_is_named_before_its_scenario(tmp_path, problem):
    sweep = tmp_path / "sub" / "s.toml"
    sweep.parent.mkdir()
    sweep.write_text('scenario = "../base.toml"\n[grid]\n"controller.alpha" = [1.0]\n')
    base = tmp_path / "base.toml"
    if problem == "too big":
        base.write_text("#" * (MAX_FILE_BYTES + 10))
    elif problem == "invalid":
        base.write_text("steps = 0\n[network]\nnodes = [[5.0, 3.0]]\n")
    with pytest.raises(LocsecError) as info:
        load_sweep(sweep)
    text = str(info.value)
    assert text.startswith(f"{sweep}: ") and text.count(f"{sweep}: ") == 1, text
    assert "base.toml" in text


def test_a_setting_no_point_reads_is_echoed_as_written(tmp_path):
    sweep = tmp_path / "s.toml"
    sweep.write_text(
        'scenario = "letter"\n[set]\n"controller.worst_power" = 2\n"monte_carlo.runs" = 2\n'
        '[grid]\n"controller.alpha" = [1.0, 2.0]\n'
    )
    with pytest.raises(LocsecError) as info:
        load_sweep(sweep)
    assert "controller.worst_power = 2: has no effect" in str(info.value), str(info.value)


def _bad_sigma_base(tmp_path, grid: str) -> object:
    (tmp_path / "base.toml").write_text(
        "[network]\nnodes = [[5.0, 3.0], [5.0, 10.0], [10.0, 10.0]]\n"
        "sigma = [1.0, 0.0, 1.0]\n[monte_carlo]\nruns = 2\n[adversary]\nparticles = 10\n"
    )
    sweep = tmp_path / "s.toml"
    sweep.write_text(f'scenario = "base.toml"\n[grid]\n{grid}\n')
    return sweep


def test_a_field_every_point_sets_is_not_the_base_file_s_problem(tmp_path):
    sweep = load_sweep(_bad_sigma_base(tmp_path, '"network.sigma" = [1.0, 2.0]'))
    assert [p.network.sigma for p in sweep.points] == [1.0, 2.0]


def test_a_bad_grid_value_is_named_and_the_base_file_s_value_is_not(tmp_path):
    with pytest.raises(LocsecError) as info:
        load_sweep(_bad_sigma_base(tmp_path, '"network.sigma" = [-2.0, 2.0]'))
    text = str(info.value)
    assert "grid.network.sigma[0]" in text and "-2.0" in text and "= 0.0" not in text, text


def test_a_bad_base_value_no_point_sets_is_still_the_file_s(tmp_path):
    with pytest.raises(LocsecError) as info:
        load_sweep(_bad_sigma_base(tmp_path, '"controller.alpha" = [1.0, 2.0]'))
    assert "base.toml: network.sigma[1] = 0.0" in str(info.value), str(info.value)
