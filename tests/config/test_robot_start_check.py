"""A robot's start is checked beyond its first segment (issue 21: a guarantee from every start
the check accepts).

The check once asked only that the first segment ``p_0 -> p_1`` (fixed by the start) be clear,
so a robot heading fast at a zone under the box ``D`` was accepted and then entered it. Now the
start is accepted where the look-ahead's first step leads to a certified state
(:func:`locsec.models.robot_savable.certified_starts`). Independent of its code: noise-free
closed loops of the robots' filter from random moving starts near the zone, each segment's
distance to the disc measured by hand (``tests/sim/test_lookahead_robots.py``).
"""

from __future__ import annotations

import numpy as np
import pytest

from locsec.config.rules import start_step_problems
from locsec.config.scenario import load_scenario
from locsec.errors import ValidationError
from locsec.models.robot_savable import certified_starts
from sim.test_lookahead_robots import (
    ROBOT,
    closed_loop,
    disc_segment_distance,
    nominal,
    pulling,
    robot,
    starts_near_the_zone,
)


def starts_heading_at_the_zone(seed, n):
    """Random moving states 1.5 - 4 m in front of the disc, heading at it, at 0.6 - 1.4 m/s."""
    box = ((-4.0, -2.5), (-1.5, 2.5))
    return starts_near_the_zone(seed, n, box=box, spread=0.4, speeds=(0.6, 1.4))


def _first_segment_clear(plant, x):
    p1 = plant.dynamics.step(x, plant.policy(0, x))[:, :2]
    return disc_segment_distance(x[:, :2], p1) >= plant.safety.margin


@pytest.mark.parametrize("kind", ["bicycle", "unicycle"])
def test_every_accepted_start_is_kept_out_and_every_refused_one_is_lost(kind):
    plant, d_max = robot(kind)
    x = starts_heading_at_the_zone(7, 150)
    x = x[_first_segment_clear(plant, x)]  # the old check accepted all of these
    ok = certified_starts(plant.safety, plant.dynamics, x, plant.policy, plant.steps, d_max)
    # (seen: 135 and 125 of 136 accepted; the refused 1 and 11 come within the margin, 1 and 7
    # of them enter the disc)
    assert ok.sum() > 100 and (~ok).sum() >= 1, (ok.sum(), (~ok).sum())
    margin = plant.safety.margin - 1e-8
    for target in (nominal, pulling):
        kept, _ = closed_loop(plant, d_max, x[ok], target)
        assert kept.min() >= margin, (target.__name__, kept.min())
        # A refused start is no false alarm here: the look-ahead itself comes within the margin.
        lost, _ = closed_loop(plant, d_max, x[~ok], target)
        assert (lost < margin).all(), (target.__name__, lost)


def _refused_start(kind):
    plant, d_max = robot(kind)
    x = starts_heading_at_the_zone(7, 150)
    x = x[_first_segment_clear(plant, x)]
    ok = certified_starts(plant.safety, plant.dynamics, x, plant.policy, plant.steps, d_max)
    return [float(v) for v in x[np.flatnonzero(~ok)[0]]]


def test_the_scenario_check_refuses_such_a_start_naming_it():
    start = _refused_start("unicycle")
    base = load_scenario(ROBOT)
    moved = base.model_copy(update={"start": start})  # unvalidated: the old check on its own
    assert start_step_problems(moved) == []  # the first segment is clear
    with pytest.raises(ValidationError) as info:
        base.with_updates({"start": start})
    assert info.value.field == "start"
    assert "cannot be kept out of the keep-out zones" in info.value.reason
    assert "controller.d_max" in info.value.reason


def test_the_cli_refuses_it_with_one_message(tmp_path, cli):
    start = _refused_start("unicycle")
    code, out, err = cli("validate", ROBOT, "--set", f"start={start}")
    assert code == 2 and out == ""
    assert err.count("cannot be kept out") == 1 and "Traceback" not in err, err


def test_the_shipped_robot_scenarios_and_a_slow_start_are_accepted():
    for kind in ("unicycle", "bicycle"):
        load_scenario(ROBOT).with_updates({"dynamics.kind": kind})
        load_scenario(ROBOT).with_updates({"dynamics.kind": kind, "start": [9.0, 2.4, 0.0, 0.2]})


def test_no_start_is_accepted_where_no_state_is_certified(monkeypatch):
    """Where the look-ahead finds no certified candidate it keeps the nominal input: a start is
    accepted on the certificate, not on that input's clear segment."""
    from locsec.models import robot_savable

    plant, d_max = robot("unicycle")
    x = starts_heading_at_the_zone(7, 40)
    x = x[_first_segment_clear(plant, x)]
    monkeypatch.setattr(
        robot_savable, "certified_states", lambda s, m, x, *a: np.zeros(len(x), bool)
    )
    ok = certified_starts(plant.safety, plant.dynamics, x, plant.policy, plant.steps, d_max)
    assert not ok.any()


BICYCLE_LOST = [10.745462859554584, 3.076989480606136, -0.19559229839786296, 0.23040781668577942]


def test_samples_only_rows_do_not_skip_the_check():
    """An outside attack: with safety.segments = false the check was skipped, and this bicycle
    start entered the disc 0.64 m deep in noise-free runs (the look-ahead keeps segments
    either way)."""
    base = load_scenario(ROBOT).with_updates({"dynamics.kind": "bicycle"})
    for segments in (True, False):
        with pytest.raises(ValidationError, match="cannot be kept out"):
            base.with_updates({"safety.segments": segments, "start": BICYCLE_LOST})


def test_a_bad_controller_field_does_not_hide_the_start(cli):
    """The check reads controller.d_max only: a bad alpha once hid the start's refusal."""
    start = _refused_start("unicycle")
    code, _, err = cli("validate", ROBOT, "--set", f"start={start}", "--set", "controller.alpha=-1")
    assert code == 2 and "cannot be kept out" in err and "controller.alpha" in err, err


def test_a_start_the_speed_limit_cannot_hold_is_named_for_the_speed_limit():
    """A zone far out of reach and a start faster than a speed limit the box cannot brake to:
    refused for the speed limit, not called a zone that cannot be avoided."""
    far = {"safety.keep_out": [{"center": [100.0, 100.0], "radius": 1.0}]}
    base = load_scenario(ROBOT).with_updates(far)
    with pytest.raises(ValidationError) as info:
        base.with_updates({"safety.speed_max": 0.3})
    assert info.value.field == "start"
    assert "safety.speed_max = 0.3 m/s" in info.value.reason
    assert "cannot be kept out of the keep-out zones" not in info.value.reason
    base.with_updates({"safety.speed_max": 0.3, "start": [0.0, 0.0, 0.0, 0.2]})  # slow: kept
