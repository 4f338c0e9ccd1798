"""A list option gives each value once (issue 24: ``--alphas 1,1`` made two identical rows)."""

from __future__ import annotations

import argparse

import pytest

from locsec.cli import options


@pytest.mark.parametrize(
    ("parse", "text", "where"),
    [
        (options.alphas, "1,2,1", "--alphas[2] = '1': is given twice (also --alphas[0])"),
        (options.deviations, "5,5.0", "--deviations[1] = '5.0': is given twice"),
        (options.horizons, "3,4,3", "--horizons[2] = '3': is given twice (also --horizons[0])"),
        (options.controller_names, "taylor,taylor", "--controllers[1] = 'taylor': is given twice"),
        (options.controller_names, "taylor,,exact", "--controllers[1]: an empty name"),
    ],
)
def test_a_value_given_twice_is_refused_naming_both_places(parse, text, where):
    with pytest.raises(argparse.ArgumentTypeError) as info:
        parse(text)
    assert where in str(info.value)


def test_distinct_values_are_kept_in_order():
    assert options.alphas("3,1,2") == [3.0, 1.0, 2.0]
    assert options.horizons("5,1") == [5, 1]


@pytest.mark.parametrize(
    "argv",
    [
        ["bound", "letter", "--targets", "final,final"],
        ["compare", "letter", "--objectives", "det_j,det_j"],
        ["compare", "letter", "--adversaries", "applied,applied"],
    ],
)
def test_a_choice_given_twice_is_refused_by_the_command(cli, argv):
    code, _, err = cli(*argv)
    assert code == 2 and "is given twice" in err and err.count("\n") == 1


def test_bound_refuses_an_unread_table_given_inline(cli, tmp_path):
    code, _, err = cli("bound", "letter", "--set", "monte_carlo={runs=3}", "--out", tmp_path / "b")
    assert code == 2 and "--set monte_carlo.runs" in err and "has no effect on bound" in err
