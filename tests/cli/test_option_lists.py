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
    ],
)
def test_a_value_given_twice_is_refused_naming_both_places(parse, text, where):
    with pytest.raises(argparse.ArgumentTypeError) as info:
        parse(text)
    assert where in str(info.value)


def test_distinct_values_are_kept_in_order():
    assert options.alphas("3,1,2") == [3.0, 1.0, 2.0]
    assert options.horizons("5,1") == [5, 1]
