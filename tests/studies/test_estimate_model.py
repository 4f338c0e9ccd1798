"""The structure of the pre-run time and memory model (:mod:`locsec.studies.estimate`, issues 22
and 24): what is paid once per process, per rollout, per step of the safety filter and per
planning solve. The constants themselves are measured by ``benchmarks/estimate_calibration.py``;
these tests check that each cost is counted where it occurs, and only there."""

from __future__ import annotations

import pytest

from locsec.config.scenario import letter_scenario, load_scenario
from locsec.memory import duration_text
from locsec.studies import estimate
from locsec.studies.plan import plan_run


def _discs(count: int) -> list[dict]:
    # discs of radius 0.3 m on a 2 m grid over the letter's path (benchmarks/bench_extreme.py)
    return [
        {"center": [1.0 + 2 * (k % 10), 1.0 + 2 * (k // 10)], "radius": 0.3} for k in range(count)
    ]


def _keep_out(count: int, steps: int = 10):
    return load_scenario("scenarios/keep_out.toml").with_updates(
        {"safety.keep_out": _discs(count), "steps": steps}
    )


@pytest.fixture
def cached(monkeypatch):
    """numba's cache taken as present (the compile is tested on its own)."""
    monkeypatch.setattr(estimate, "compiled_cache_missing", lambda: False)


@pytest.mark.parametrize("rollouts", [1, 3, 30])
def test_the_compiled_filters_first_call_is_counted_once_whatever_the_rollouts(
    rollouts, cached, monkeypatch
):
    letter = letter_scenario()
    first, per_rollout = estimate.FIRST_CALL_SECONDS, estimate.ROLLOUT_SECONDS
    assert estimate.filter_kernel(letter) == "numba"
    controlled = [("taylor", {})] * max(0, rollouts - 2)
    with_once = estimate.estimate_study(letter, rollouts, controlled).step_seconds
    monkeypatch.setattr(estimate, "FIRST_CALL_SECONDS", 0.0)
    without = estimate.estimate_study(letter, rollouts, controlled).step_seconds
    assert with_once - without == pytest.approx(first, abs=1e-12)
    assert first > 0 and estimate.one_off_seconds(letter) == 0.0  # patched
    # ... and each rollout adds its own fixed cost
    monkeypatch.setattr(estimate, "ROLLOUT_SECONDS", 1.0)
    more = estimate.estimate_study(letter, rollouts, controlled).step_seconds
    assert more - without == pytest.approx(rollouts * (1.0 - per_rollout), rel=1e-9)


def test_no_first_call_for_the_numpy_kernel_and_its_process_is_smaller(cached):
    unicycle = load_scenario("scenarios/unicycle.toml")
    numpy_letter = letter_scenario().with_updates({"adversary.kernel": "numpy"})
    letter = letter_scenario()
    for scenario in (unicycle, numpy_letter):
        assert estimate.filter_kernel(scenario) == "numpy"
        assert estimate.one_off_seconds(scenario) == 0.0
    fast = estimate.estimate_study(letter, 3, [("taylor", {})])
    slow = estimate.estimate_study(numpy_letter, 3, [("taylor", {})])
    # the same work without numba: its interpreter, and the NumPy kernel's particle rate
    assert fast.memory - slow.memory == estimate.COMPILED_BYTES
    assert slow.particle_steps == fast.particle_steps
    gap = slow.step_seconds - (fast.step_seconds - estimate.FIRST_CALL_SECONDS)
    assert gap == pytest.approx(fast.particle_steps * estimate.NUMPY_PARTICLE_SECONDS, rel=1e-9)


def test_the_compile_is_counted_only_without_numbas_cache(monkeypatch, tmp_path):
    letter = letter_scenario()
    monkeypatch.setattr(estimate, "compiled_cache_missing", lambda: True)
    cold = estimate.one_off_seconds(letter)
    assert cold == estimate.FIRST_CALL_SECONDS + estimate.COMPILE_SECONDS
    assert "~26 s" in plan_run(letter, runs=2, particles=50).estimate.describe()
    monkeypatch.setattr(estimate, "compiled_cache_missing", lambda: False)
    assert estimate.one_off_seconds(letter) == estimate.FIRST_CALL_SECONDS


def test_the_cache_is_looked_up_in_numbas_own_place(monkeypatch, tmp_path):
    import importlib.util

    fake = tmp_path / "numba_filter.py"
    fake.write_text("")
    spec = importlib.util.spec_from_file_location("locsec.adversary.numba_filter", fake)
    monkeypatch.setattr(importlib.util, "find_spec", lambda name: spec)
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    assert estimate.compiled_cache_missing()  # no __pycache__ yet, its folder writable
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    (cache / "numba_filter.other-1.py311.nbi").write_text("")
    assert not estimate.compiled_cache_missing()
    (cache / "numba_filter.other-1.py311.nbi").unlink()
    assert estimate.compiled_cache_missing()
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "elsewhere"))
    assert not estimate.compiled_cache_missing()  # a cache of one's own: not looked into


def test_the_safety_filters_time_grows_with_rows_runs_and_steps(cached, monkeypatch):
    rows = [estimate.safety_rows(_keep_out(k)) for k in (1, 10, 30, 100)]
    assert rows == [9, 18, 38, 108]  # each disc a row, the 8-gon's sides besides
    times = [estimate.safety_cost(_keep_out(k), 20)[1] for k in (1, 10, 30, 100)]
    assert times == sorted(times) and times[-1] > 10 * times[0]
    # per chunk (its Python work) and per run (its rows and candidates)
    scenario = _keep_out(30)
    one, two = estimate.safety_cost(scenario, 20)[1], estimate.safety_cost(scenario, 40)[1]
    m = 38
    per_run = m * estimate.SAFETY_RUN_ROW_SECONDS + m * m * estimate.SAFETY_RUN_PAIR_SECONDS
    assert two - one == pytest.approx(20 * per_run, rel=1e-9)
    chunked = estimate.safety_cost(scenario, 20, chunks=3)[1]
    per_chunk = estimate.SAFETY_STEP_SECONDS + m * estimate.SAFETY_STEP_ROW_SECONDS
    assert chunked - one == pytest.approx(2 * per_chunk, rel=1e-9)
    # every step of every rollout (nominal, random, taylor) filters
    short = estimate.estimate_study(_keep_out(30, steps=10), 3, [("taylor", {})])
    long = estimate.estimate_study(_keep_out(30, steps=20), 3, [("taylor", {})])
    no_zones = [
        estimate.estimate_study(
            letter_scenario().with_updates({"steps": steps}), 3, [("taylor", {})]
        ).step_seconds
        for steps in (10, 20)
    ]
    safety = [short.step_seconds - no_zones[0], long.step_seconds - no_zones[1]]
    runs = 100  # the scenario's: 2 chunks of 50
    assert safety[0] == pytest.approx(3 * 10 * estimate.safety_cost(scenario, runs, 2)[1])
    assert safety[1] == pytest.approx(2 * safety[0])


def test_the_least_violation_search_is_named_at_its_worst_but_not_counted_as_run():
    # It runs only where a run's rows contradict; the 100 discs of bench_extreme never do
    # (3.1 s measured against the 105 s once estimated from its worst case).
    scenario = _keep_out(100)
    est = plan_run(scenario, runs=2, particles=100).estimate
    worst = 3 * scenario.steps * estimate.least_violation_seconds(scenario, 2)
    assert worst > 60
    assert est.step_seconds < worst / 10
    from locsec.memory import duration_text

    assert f"up to {duration_text(worst)} more where every run's rows contradict" in est.what
    # its memory still counts the worst case (a search that cannot fit is refused)
    search, _ = estimate.safety_cost(scenario, 2)
    assert search == 2 * estimate.least_violation_candidates(108) * 96
    assert est.memory >= search


def test_planning_solves_count_the_relinearisation_rounds(cached, monkeypatch):
    letter = letter_scenario()
    waypoints = load_scenario("scenarios/waypoints.toml")
    unicycle = load_scenario("scenarios/unicycle.toml")
    assert estimate.planning_solves(letter, 5) == 1.0  # an open-loop nominal: one solve
    assert estimate.planning_solves(waypoints, 1) == 1.0  # one step: the feedback not reached
    assert estimate.planning_solves(waypoints, 5) == estimate.FEEDBACK_SOLVES > 1
    assert estimate.planning_solves(unicycle, 1) == estimate.ROBOT_SOLVES > 1
    assert estimate.planning_solves(unicycle, 5) == estimate.ROBOT_WINDOW_SOLVES > 1
    # the decisions' time is that many solves (every row solved again: RESOLVED_SHARE = 1) ...
    for scenario, name in ((waypoints, "horizon"), (unicycle, "exact"), (unicycle, "horizon")):
        monkeypatch.setattr(estimate, "RESOLVED_SHARE", 1.0)
        before = estimate.controller_cost(scenario, name)[1]
        monkeypatch.setattr(estimate, "FEEDBACK_SOLVES", 2 * estimate.FEEDBACK_SOLVES)
        monkeypatch.setattr(estimate, "ROBOT_SOLVES", 2 * estimate.ROBOT_SOLVES)
        monkeypatch.setattr(estimate, "ROBOT_WINDOW_SOLVES", 2 * estimate.ROBOT_WINDOW_SOLVES)
        assert estimate.controller_cost(scenario, name)[1] == pytest.approx(2 * before)
        monkeypatch.undo()
        # ... and the rounds after the first solve a share of the rows again
        shares = []
        for share in (0.0, 0.5, 1.0):
            monkeypatch.setattr(estimate, "RESOLVED_SHARE", share)
            shares.append(estimate.controller_cost(scenario, name)[1])
        monkeypatch.undo()
        assert shares[0] < shares[1] < shares[2]
        assert shares[1] == pytest.approx((shares[0] + shares[2]) / 2)


def test_a_robots_window_solves_grow_with_its_box_up_to_the_rounds_it_has():
    from locsec.control import optimal

    unicycle = load_scenario("scenarios/unicycle.toml")
    assert unicycle.controller.d_max == estimate.ROBOT_BOX  # where the constant was measured

    def solves(d_max):
        return estimate.planning_solves(unicycle.with_updates({"controller.d_max": d_max}), 5)

    assert solves(0.5) == pytest.approx(estimate.ROBOT_WINDOW_SOLVES * 0.5 / 0.15)
    assert solves(0.01) == estimate.ROBOT_SOLVES  # a round or two, at least one step's
    assert solves(1e3) == estimate.ROBOT_MAX_SOLVES == optimal._REFINE_ROBOT + 1
    assert estimate.planning_solves(unicycle.with_updates({"controller.d_max": 0.5}), 1) == (
        estimate.ROBOT_SOLVES  # one step: the box does not change its rounds (measured)
    )


def test_a_plan_that_carries_the_safety_rows_costs_more_per_row():
    letter = letter_scenario().with_updates({"controller.name": "exact"})
    zones = [_keep_out(k).with_updates({"controller.name": "exact"}) for k in (1, 30)]
    plain = estimate.controller_cost(letter)[1]
    planned = [estimate.controller_cost(z)[1] for z in zones]
    m = [estimate.safety_rows(z) for z in zones]
    steps, chunks = letter.steps, 2  # exact: a window of 1, 100 runs in 2 chunks
    per_row = chunks * steps * (estimate.PLAN_ROW_SECONDS + estimate.PLAN_ROW_STEP_SECONDS)
    per_row *= 1 + 5 * 50 / estimate.PLAN_ROW_DOUBLING  # 5 starts x 50 runs of a chunk
    assert planned[0] - plain == pytest.approx(m[0] * per_row, rel=1e-9)
    assert planned[1] - plain == pytest.approx(m[1] * per_row, rel=1e-9)
    # not planned, not counted
    off = estimate.controller_cost(zones[0], "exact", {"plan_constraints": False})[1]
    assert off == pytest.approx(plain, rel=1e-9)


def test_the_solvers_work_budget_bounds_the_decisions_time():
    # the extreme scales of issue 24 spend every solve's budget (bench_extreme.py): the
    # estimate counts the typical solve and names the budget's bound
    from locsec.memory import duration_text

    letter = letter_scenario().with_updates({"controller.name": "exact"})
    typical = estimate.controller_cost(letter)[1]
    bound = estimate.budget_seconds(letter)
    ratio = estimate.solver_budget(100) / estimate.TYPICAL_EVALUATIONS
    assert bound == pytest.approx(typical * ratio, rel=1e-12) and bound > 10 * typical
    more = estimate.budget_seconds(letter, "exact", {"max_iter": 1000})
    assert more / bound == pytest.approx(estimate.solver_budget(1000) / estimate.solver_budget(100))
    est = plan_run(letter, runs=2, particles=50).estimate
    small = estimate.budget_seconds(plan_run(letter, runs=2, particles=50).scenario)
    assert f"(up to {duration_text(small)} per rollout if every solve spends them)" in est.what
    assert est.step_seconds < small  # the bound is named, the typical time counted


def test_a_taylor_decision_over_node_sets_costs_a_call_per_set_and_a_term_per_run_and_node():
    """Each drawn node set is one call per chunk and step (a fixed part and one per node) plus
    the vectorised terms per run and node: the fit of the constants' comment, term by term."""
    scenario = load_scenario("scenarios/uncertain_nodes.toml").with_updates(
        {"controller.nodes": "worst", "controller.node_draws": 64, "monte_carlo.runs": 1}
    )
    n, steps = len(scenario.network.nodes), scenario.steps
    _, seconds, phrase = estimate.controller_cost(scenario, "taylor", {})
    per_set = estimate.TAYLOR_SET_SECONDS + n * estimate.TAYLOR_SET_NODE_SECONDS
    expected = steps * 64 * per_set + steps * 64 * n * estimate.TAYLOR_NODE_SECONDS
    assert seconds == pytest.approx(expected)
    assert "64 node sets" in phrase
    more = scenario.with_updates({"monte_carlo.runs": 10})
    _, seconds_10, _ = estimate.controller_cost(more, "taylor", {})
    assert seconds_10 - seconds == pytest.approx(9 * steps * 64 * n * estimate.TAYLOR_NODE_SECONDS)


def test_each_rollout_process_counts_its_own_interpreter_and_work_but_not_the_results():
    """Rollouts side by side in P processes: every process but the first adds the memory of one
    (its interpreter, chunk and controller), and the stored results are counted once."""
    scenario = letter_scenario().with_updates({"monte_carlo.runs": 40})
    controlled = [("horizon", {"horizon": 5})] * 6
    one = estimate.estimate_study(scenario, 8, controlled)
    two = estimate.estimate_study(scenario, 8, controlled, processes=2)
    stored = estimate.stored_bytes(8, 40, scenario.steps, len(scenario.network.nodes))
    assert two.memory == 2 * one.memory - stored
    assert two.step_seconds == one.step_seconds and two.particle_steps == one.particle_steps
    # The work is the same; the time shown is shared among the processes.
    assert two.seconds == pytest.approx(one.seconds / 2)
    assert one.seconds == pytest.approx(one.particle_steps / 1e7 + one.step_seconds)
    assert duration_text(two.seconds) in two.describe()
