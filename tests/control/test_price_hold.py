"""A secrecy target at a held price (``price_hold``, issue 19): later decisions pay at most the
price (effort per metre of bound) the first decision set.

Root cause it guards: re-targeting the bound at every decision made the last decisions, short of
the target with few steps left, pay 10-40 times the first price, so the target cost 1.2-2.4 times
the effort of the alpha whose plans reach the same bound (letter, 40 runs)."""

from __future__ import annotations

import numpy as np
import pytest
from test_posterior_objective import _letter_decisions
from test_secrecy_target import _kkt

from locsec.config.scenario import letter_scenario
from locsec.control.posterior import TARGET_PRICE_MAX
from locsec.errors import ValidationError

RUNS, STEPS = 6, 8


def _target_controller(**options):
    base = {"horizon": 10, "objective": "posterior", "terminal_radius": 1.0, "final_bound": 0.8}
    return letter_scenario().build_controller(name="horizon", **{**base, **options})


def _prices(steps):
    return np.array([d.memory["multipliers"]["bound_multipliers"][:, 0] for *_, d in steps])


def test_the_first_price_is_held_for_every_later_decision():
    _, held = _letter_decisions(_target_controller(price_hold=1.0), RUNS, STEPS, seed=1)
    first = held[0][5].memory["multipliers"]["bound_multipliers"]
    assert np.all(first > 0)  # the target binds at the first decision
    for *_, decision in held:
        np.testing.assert_array_equal(decision.memory["target_price"], first)
    prices = _prices(held)
    assert np.all(prices <= first[:, 0] * (1 + 1e-12))
    assert np.any(np.isclose(prices[1:], first[:, 0]))  # the hold binds somewhere
    # Without the hold the same runs pay more than twice the first price later on.
    _, free = _letter_decisions(_target_controller(), RUNS, STEPS, seed=1)
    assert np.any(_prices(free)[1:] > 2 * _prices(free)[0])


def test_held_decisions_are_kkt_points_at_their_price():
    # Independent optimality (finite differences, NNLS multipliers): a converged decision is
    # stationary for the least-effort problem with its target met, or, short of the target at
    # the held price p, for min effort - p g (best effort, as an alpha plan).
    ctrl = _target_controller(price_hold=1.0)
    plant, steps = _letter_decisions(ctrl, RUNS, STEPS, seed=1)
    priced = checked = 0
    for t, x_ce, nominal, belief, memory, decision in steps[1:]:
        objective = ctrl.build_objective(
            plant,
            t,
            x_ce,
            nominal,
            np.random.default_rng(0),
            belief,
            decision.memory["goal"],
            target_price=memory["target_price"],
        )
        delta = decision.memory["previous"]
        for r in np.flatnonzero(decision.converged):
            part = objective.take(np.array([r]))
            if decision.memory["target_met"][r]:
                assert _kkt(part, delta[r : r + 1])[0] <= 1e-4
            else:
                price = float(memory["target_price"][r, 0])
                assert price < TARGET_PRICE_MAX
                assert _kkt(part, delta[r : r + 1], price=price)[0] <= 1e-4
                priced += 1
            checked += 1
    assert checked >= 30 and priced >= 3


@pytest.mark.parametrize(
    ("options", "words"),
    [
        ({"price_hold": 0.5}, "must be 0 (no hold) or a number >= 1"),
        ({"price_hold": float("nan")}, "must be 0 (no hold) or a number >= 1"),
        ({"price_hold": 1.0, "final_bound": 0.0}, "needs a secrecy target"),
    ],
)
def test_bad_price_holds_are_refused(options, words):
    with pytest.raises(ValidationError, match="price_hold") as err:
        _target_controller(**options)
    assert words in str(err.value)


def test_a_run_whose_target_cost_nothing_yet_sets_its_price_when_it_first_pays():
    # Root cause (review): a first decision that met the target at no cost held the price at 0,
    # which dropped the target for the rest of the run (a short window: H = 3 of T = 10).
    ctrl = _target_controller(price_hold=1.0, horizon=3, final_bound=0.7)
    _, steps = _letter_decisions(ctrl, RUNS, STEPS, seed=1)
    prices = _prices(steps)  # (decisions, runs): each decision's multiplier
    held = np.array([d.memory["target_price"][:, 0] for *_, d in steps])
    assert np.any(prices[0] == 0)  # some run's first decision paid nothing (the case)
    for r in range(RUNS):
        paying = np.flatnonzero((prices[:, r] > 0) & (prices[:, r] < TARGET_PRICE_MAX))
        first = paying[0] if paying.size else len(steps)
        assert np.all(held[:first, r] == TARGET_PRICE_MAX)  # no price held before it pays
        assert np.all(held[first:, r] == prices[first, r] if paying.size else True)


def test_price_hold_is_refused_with_the_ipopt_reference():
    with pytest.raises(ValidationError, match="price_hold"):
        _target_controller(price_hold=1.0, solver="ipopt")
    with pytest.raises(ValidationError, match="price_hold"):
        _target_controller(price_hold="2")
