"""Plans (locsec.studies.plan): a study's settings checked once, before anything runs, and the
command validating each scenario it runs exactly once ("validate once, then trust")."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import letter_doc, set_path
from locsec import memory
from locsec import studies as experiments
from locsec.cli import main
from locsec.config import scenario as config
from locsec.config.scenario import parse_scenario_data
from locsec.errors import LocsecError, ValidationError
from locsec.studies import estimate

ROOT = Path(__file__).resolve().parents[2]
SMALL = ["--no-progress", "--no-figures"]


def test_run_file_validates_its_scenario_once(tmp_path, validated):
    file = ROOT / "scenarios" / "keep_out.toml"
    assert main(["run", str(file), *SMALL, "--runs", "2", "--out", str(tmp_path / "a")]) == 0
    # The file, then the file with --runs: two scenarios, each validated once.
    assert len(validated) == 2 and validated[0] != validated[1]
    validated.clear()
    assert main(["run", str(file), *SMALL, "--out", str(tmp_path / "b")]) == 0
    assert len(validated) == 1  # no override: the file's scenario is the one that runs


def test_run_with_every_override_validates_once_each(tmp_path, validated):
    argv = ["run", str(ROOT / "scenarios" / "letter.toml"), *SMALL, "--alphas", "1,2"]
    argv += ["--runs", "2", "--seed", "3", "--particles", "50", "--kernel", "numpy"]
    argv += ["--filter", "bootstrap", "--out", str(tmp_path / "o")]
    assert main(argv) == 0
    assert len(validated) == 2 and validated[0] != validated[1]


def test_reproduce_validates_the_letter_once_and_its_overrides_once(tmp_path, validated):
    argv = ["reproduce", "--runs", "2", "--particles", "20", *SMALL, "--out", str(tmp_path / "o")]
    assert main(argv) == 0
    assert len(validated) == 2 and validated[0] != validated[1]


def _nan_in_det_j(monkeypatch):
    """Every experiment the plan runs comes back with one NaN in the nominal det J."""
    from locsec.studies import plan

    real = plan.run_experiment

    def broken(*args, **kwargs):
        exp = real(*args, **kwargs)
        exp.nominal.det_j[0, 1] = float("nan")
        return exp

    monkeypatch.setattr(plan, "run_experiment", broken)


def test_a_non_finite_result_names_the_planned_scenarios_extreme_input(
    tmp_path, monkeypatch, capsys
):
    from locsec.studies.plan import plan_run

    _nan_in_det_j(monkeypatch)
    file = ROOT / "scenarios" / "keep_out.toml"
    argv = ["run", str(file), *SMALL, "--runs", "2", "--particles", "30"]
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    planned = plan_run(config.load_scenario(file), runs=2, particles=30).scenario
    field, value = planned.extreme_field()
    assert field is not None
    assert err.count("\n") == 1 and err.startswith("locsec: error: ")
    assert "a result left the range of floating-point numbers" in err
    assert err.endswith(f"; the most extreme input is {field} = {value!r}\n")


# -- the library: plan_run and plan_compare ---------------------------------------------------


OVERRIDES = {"runs": 3, "seed": 7, "particles": 40, "kernel": "numpy", "filter": "bootstrap"}
DOTTED = {
    "monte_carlo.runs": 3,
    "monte_carlo.seed": 7,
    "adversary.particles": 40,
    "adversary.kernel": "numpy",
    "adversary.filter": "bootstrap",
}


def test_plan_run_applies_the_overrides_builds_every_controller_and_estimates():
    from locsec.studies import estimate
    from locsec.studies.estimate import ROLLOUT_SECONDS, estimate_rollouts
    from locsec.studies.plan import plan_run

    letter = config.letter_scenario()
    plan = plan_run(letter, None, (1.0, 2.0), **OVERRIDES)
    assert plan.scenario == letter.with_updates(DOTTED)
    alpha = letter.controller.alpha
    assert list(plan.controllers) == [alpha, 1.0, 2.0]
    assert [c.settings.alpha for c in plan.controllers.values()] == [alpha, 1.0, 2.0]
    assert plan.total_runs == (2 + 3) * 3  # nominal, random and three alphas, 3 runs each
    nodes = len(letter.network.nodes)
    base = estimate_rollouts(5, 3, letter.steps, 40, nodes, what="run letter")
    # the rollouts' memory and work and a fixed time per rollout (Taylor adds nothing more), in
    # a process without numba (kernel numpy: its particle rate)
    assert plan.estimate.memory == base.memory - estimate.COMPILED_BYTES
    assert (plan.estimate.what, plan.estimate.particle_steps) == (base.what, base.particle_steps)
    numpy = base.particle_steps * estimate.NUMPY_PARTICLE_SECONDS
    assert plan.estimate.step_seconds == pytest.approx(
        base.step_seconds + 5 * ROLLOUT_SECONDS + numpy
    )


def test_a_plan_runs_the_experiment_the_direct_call_runs():
    from locsec.studies import run_experiment
    from locsec.studies.plan import plan_run

    letter = config.letter_scenario()
    planned = plan_run(letter, None, (1.0, 2.0), **OVERRIDES).run()
    direct = run_experiment(letter, None, (1.0, 2.0), **OVERRIDES)
    assert planned.scenario == direct.scenario
    assert planned.secrecy.keys() == direct.secrecy.keys()
    for a in direct.secrecy:
        assert (planned.secrecy[a].det_j == direct.secrecy[a].det_j).all()
        assert (planned.secrecy[a].states == direct.secrecy[a].states).all()
        assert (planned.secrecy[a].estimates == direct.secrecy[a].estimates).all()
    assert (planned.nominal.states == direct.nominal.states).all()


def test_plan_run_refuses_idle_alphas_and_work_over_the_memory_limit():
    from locsec import memory
    from locsec.errors import LocsecError
    from locsec.studies.plan import plan_run

    nominal = config.letter_scenario().with_updates({"controller.name": "nominal"})
    with pytest.raises(ValidationError, match="has no effect") as info:
        plan_run(nominal, None, (1.0,))
    assert info.value.field == "--alphas"
    plan_run(nominal)  # no alphas asked for: fine
    memory.set_memory_limit(0.01)
    try:
        with pytest.raises(LocsecError, match="run letter needs about"):
            plan_run(config.letter_scenario(), runs=2000)
    finally:
        memory.set_memory_limit(None)


def test_plan_compare_resolves_the_defaults_and_refuses_idle_options():
    from locsec.studies.compare import DEFAULT_HORIZONS
    from locsec.studies.plan import plan_compare

    letter = config.letter_scenario()
    plan = plan_compare(letter, ["taylor"], [1.0, 2.0], runs=2)
    assert plan.scenario == letter.with_updates({"monte_carlo.runs": 2})
    assert plan.horizons == tuple(DEFAULT_HORIZONS)
    assert plan.adversaries == (letter.adversary.input_knowledge,)
    assert plan.objectives == ("det_j",)
    assert plan.total_runs == (2 + 2) * 2  # nominal, random, taylor at two alphas
    for updates, field in (({"horizons": [3]}, "--horizons"), ({"posterior_alphas": [5.0]}, None)):
        with pytest.raises(ValidationError, match="has no effect") as info:
            plan_compare(letter, ["taylor"], [1.0], **updates)
        assert info.value.field == (field or "--posterior-alphas")
    with pytest.raises(ValidationError, match="unknown controller") as info:
        plan_compare(letter, ["taylor", "nope"], [1.0])
    assert info.value.field == "--controllers[1]"


def test_the_time_estimate_counts_the_steps_not_only_the_particles():
    """3 x 1e5 steps with 1 particle were once estimated at "~0 s" (the estimate counted
    particle-steps only; it takes minutes)."""
    from locsec.studies import estimate

    long = estimate.estimate_rollouts(3, 2, 100_000, 1, 3, workers=1)
    steps = 3 * 100_000
    nodes = 3 * 2 * 100_000 * 3 * estimate.RUN_NODE_SECONDS  # every run's ranges at every step
    assert long.step_seconds == pytest.approx(steps * estimate.STEP_SECONDS + nodes)
    assert "~2 min" in long.describe() or "~3 min" in long.describe(), long.describe()
    assert "particle-steps" not in estimate.estimate_sweep_points(4).describe()


@settings(max_examples=60)
@given(
    st.integers(1, 10**9),
    st.integers(1, 10**5),
    st.integers(1, 10**9),
    st.integers(1, 1000),
)
def test_memory_estimate_grows_with_the_request(runs, steps, particles, nodes):
    """The memory estimate once ignored some dimensions, so a bigger request could pass the
    limit."""
    small = estimate.estimate_rollouts(3, runs, steps, particles, nodes)
    for bigger in (
        estimate.estimate_rollouts(3, runs * 2, steps, particles, nodes),
        estimate.estimate_rollouts(3, runs, steps * 2, particles, nodes),
        estimate.estimate_rollouts(3, runs, steps, particles, nodes * 2),
    ):
        assert bigger.memory >= small.memory
    assert estimate.estimate_rollouts(3, runs, steps, particles * 2, nodes).particle_steps > (
        small.particle_steps
    )
    # More particles may mean smaller chunks (simulate's particle budget), but never less than
    # one block of runs with all its particles, nor than the stored rollouts.
    block = min(runs, 10)
    assert small.memory >= block * particles * memory.PARTICLE_BYTES
    assert small.memory >= 3 * runs * (steps + 1) * estimate.RUN_STEP_BYTES


def test_memory_limit_refuses_and_can_be_raised():
    """A request beyond memory was once a MemoryError (or the machine swapping) mid-run."""
    huge = estimate.estimate_rollouts(7, 10**9, 10, 8000, 3, what="run letter")
    with pytest.raises(LocsecError, match=r"run letter needs about .* GiB .* memory limit"):
        memory.check_memory(huge)
    small = estimate.estimate_rollouts(3, 10, 10, 100, 3)
    memory.check_memory(small)
    try:
        memory.set_memory_limit(1e-6)
        with pytest.raises(LocsecError, match="--max-memory"):
            memory.check_memory(small)
        memory.set_memory_limit(1e9)
        memory.check_memory(huge)
    finally:
        memory.set_memory_limit(None)


def test_memory_estimate_is_not_too_low():
    """The estimate is at least the arrays a rollout really keeps (measured)."""
    scenario = parse_scenario_data(set_path(letter_doc(), ("monte_carlo", "runs"), 40))
    exp = experiments.run_experiment(scenario, None, (), particles=200)
    stored = sum(
        sum(getattr(r, a).nbytes for a in ("states", "nominal", "deltas", "estimates", "det_j"))
        for r in (exp.nominal, exp.random, *exp.secrecy.values())
    )
    guess = estimate.estimate_rollouts(3, 40, scenario.steps, 200, 3)
    assert guess.memory - memory.BASE_BYTES >= stored
