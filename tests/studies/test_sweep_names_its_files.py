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
