"""Every public function checks its arguments (issue 24): a ValidationError naming the argument,
never a raw TypeError or ValueError, and 0 never silently "the default"."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from locsec.config.scenario import letter_scenario, parse_scenario
from locsec.errors import ValidationError
from locsec.sim.rollout import rollout

SCENARIO = letter_scenario().with_updates({"adversary.particles": 20})
PLANT = SCENARIO.build_plant()
BAD_COUNTS = st.one_of(
    st.integers(max_value=0),
    st.floats(allow_nan=True),
    st.booleans(),
    st.text(max_size=3),
    st.just([1]),
)


@pytest.mark.parametrize("name", ["chunk_runs", "workers"])
@given(value=BAD_COUNTS)
def test_rollout_refuses_a_bad_count_naming_it(name, value):
    with pytest.raises(ValidationError, match=rf"^{name} = "):
        rollout(
            PLANT,
            SCENARIO.build_nominal(),
            SCENARIO.build_adversary(PLANT),
            SCENARIO.build_start(),
            runs=2,
            **{name: value},
        )


@pytest.mark.parametrize("name", ["chunk_runs", "workers"])
def test_rollout_accepts_none_and_a_positive_count(name):
    for value in (None, 1, np.int64(3)):
        result = rollout(
            PLANT,
            SCENARIO.build_nominal(),
            SCENARIO.build_adversary(PLANT),
            SCENARIO.build_start(),
            runs=2,
            **{name: value},
        )
        assert result.runs == 2


def test_parse_scenario_reads_bytes_as_a_file_is_read():
    text = SCENARIO.to_toml()
    assert parse_scenario(text.encode("utf-8")) == parse_scenario(text)
    with pytest.raises(ValidationError, match="not UTF-8"):
        parse_scenario(b"\xff\xfe")
    with pytest.raises(ValidationError, match="must be TOML text"):
        parse_scenario(5)
