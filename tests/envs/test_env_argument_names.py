"""The environment's keyword arguments are named by themselves in its errors (``n_particles``,
not the scenario field ``adversary.particles`` it sets), the scenario's own fields by theirs."""

from __future__ import annotations

import pytest

from locsec.envs import SecrecyEnv
from locsec.errors import ValidationError


@pytest.mark.parametrize(
    ("argument", "value"),
    [("n_particles", 0), ("alpha", -1.0), ("emulation", "bogus"), ("self_localization_std", -1.0)],
)
def test_a_bad_argument_is_named_by_its_keyword(argument, value):
    with pytest.raises(ValidationError) as info:
        SecrecyEnv(scenario="letter", **{argument: value})
    assert info.value.field == argument


def test_only_the_bad_argument_is_named(tmp_path):
    text = "[network]\nnodes = [[5.0, 3.0], [5.0, 10.0]]\n[controller]\nname = 'nominal'\n"
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(ValidationError) as info:
        SecrecyEnv(scenario=str(path), n_particles=0)
    assert [p.field for p in info.value.problems] == ["n_particles"]
