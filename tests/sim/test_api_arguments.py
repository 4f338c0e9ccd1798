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


def _parts():
    return PLANT, SCENARIO.build_nominal(), SCENARIO.build_adversary(PLANT), SCENARIO.build_start()


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"plant": None}, "plant"),
        ({"plant": "letter"}, "plant"),
        ({"controller": "taylor"}, "controller"),
        ({"controller": None}, "controller"),
        ({"adversary": None}, "adversary"),
        ({"progress": 3}, "progress"),
        ({"self_localization_std": "0"}, "self_localization_std"),
        ({"self_localization_std": float("nan")}, "self_localization_std"),
        ({"self_localization_std": 1e7}, "self_localization_std"),
        ({"seed": 2**70}, "seed"),
        ({"runs": 10**10}, "runs"),
        ({"workers": 10**9}, "workers"),
    ],
)
def test_rollout_names_a_bad_argument(change, field):
    """Root cause guarded: rollout checked only its counts; other arguments failed deep inside
    (AttributeError, TypeError) or were accepted beyond the file's and the CLI's bounds."""
    plant, controller, adversary, start = _parts()
    args = {"plant": plant, "controller": controller, "adversary": adversary, "start": start}
    with pytest.raises(ValidationError) as err:
        rollout(**(args | {"runs": 2} | change))
    assert err.value.field == field


@pytest.fixture(scope="module")
def recorded():
    plant, controller, adversary, start = _parts()
    return rollout(plant, controller, adversary, start, runs=2, seed=0)


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"result": None}, "result"),
        ({"result": {}}, "result"),
        ({"plant": None}, "plant"),
        ({"adversary": "rbpf"}, "adversary"),
        ({"seed": 1.5}, "seed"),
        ({"seed": "0"}, "seed"),
        ({"seed": -1}, "seed"),
        ({"smooth": "yes"}, "smooth"),
    ],
)
def test_observe_names_a_bad_argument(recorded, change, field):
    from locsec.sim.rollout import observe

    args = {"result": recorded, "plant": PLANT, "adversary": SCENARIO.build_adversary(PLANT)}
    with pytest.raises(ValidationError) as err:
        observe(**(args | {"seed": 0} | change))
    assert err.value.field == field


def test_observe_refuses_a_world_other_than_the_recorded_one(recorded):
    """A filter of other nodes would weigh another network's ranges, and another plant's steps
    other steps: both were accepted and returned an RMSE."""
    from locsec.sim.rollout import observe

    other = SCENARIO.with_updates({"network.nodes": [[1.0, 1.0], [2.0, 8.0]], "network.sigma": 1.0})
    other_plant = other.build_plant()
    with pytest.raises(ValidationError, match="other nodes") as err:
        observe(recorded, PLANT, other.build_adversary(other_plant), 0)
    assert err.value.field == "adversary"
    longer = SCENARIO.with_updates({"steps": SCENARIO.steps + 1}).build_plant()
    with pytest.raises(ValidationError, match="other steps"):
        observe(recorded, longer, SCENARIO.build_adversary(longer), 0)
    same = observe(recorded, PLANT, SCENARIO.build_adversary(PLANT), 0)
    np.testing.assert_array_equal(same.estimates, recorded.estimates)  # the same filter and seed
