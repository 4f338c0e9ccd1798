"""``locsec compare`` validates each scenario it runs once (issue 20: "validate once, then
trust"): the plan builds every per-controller variant, and the comparison runs those same
variants instead of validating them again (:func:`locsec.studies.compare.compare_variant`)."""

from __future__ import annotations

from locsec.cli import main
from locsec.config import scenario as config
from locsec.studies.compare import compare, compare_options, compare_variant

SMALL = ["--no-progress", "--no-figures", "--runs", "2", "--particles", "20"]


def test_a_two_controller_compare_validates_each_scenario_once(tmp_path, validated):
    argv = ["compare", "letter", "--controllers", "taylor,horizon", "--alphas", "1"]
    argv += ["--horizons", "3", "--horizon-d-max", "inf,0.5", *SMALL, "--out", str(tmp_path)]
    assert main(argv) == 0
    # The letter, the letter with --runs/--particles (whose d_max inf and no options make it
    # the variant of taylor and of the horizon controller at inf) and the variant at d_max 0.5:
    # each once, none twice.
    assert len(validated) == 3
    assert len(set(validated)) == len(validated)


def test_the_library_compare_validates_each_variant_once(validated):
    scenario = config.letter_scenario().with_updates(
        {"monte_carlo.runs": 2, "adversary.particles": 20}
    )
    validated.clear()
    compare(
        scenario,
        controllers=("taylor", "horizon"),
        alphas=(1.0,),
        horizons=(2, 3),  # two horizons at each d_max: still one variant per d_max
        horizon_d_max=(0.5, 0.3),
        horizon_alphas=(),
        bound=False,
    )
    # taylor runs on the scenario itself (its d_max inf, no options): the variants at 0.5, 0.3.
    assert len(validated) == len(set(validated)) == 2


def test_a_variant_is_the_scenario_with_its_controllers_settings():
    """The reused variant is the one a fresh validation gives, per scenario and setting."""
    letter = config.letter_scenario()
    other = letter.with_updates({"controller.alpha": 2.0})
    for scenario in (letter, other, letter):
        for name, d_max in (("taylor", 0.5), ("horizon", 0.3), ("taylor", float("inf"))):
            got = compare_variant(scenario, name, d_max)
            assert got is compare_variant(scenario, name, d_max)
            fresh = scenario.with_updates(
                {
                    "controller.d_max": d_max,
                    "controller.options": compare_options(scenario, name),
                }
            )
            assert got.model_dump() == fresh.model_dump()
    assert compare_variant(other, "taylor", 0.5).controller.alpha == 2.0
