"""The letter's defaults (Section IV): what a file leaves out is the case study's.

A scenario file without a ``[nominal]`` table gets the letter's schedule, and ``[random]`` is the
letter's random baseline; the built-in scenario ``letter`` is the file ``scenarios/letter.toml``
shipped with the package (read by :func:`locsec.config.scenario.letter_scenario`).
"""

from __future__ import annotations

from importlib import resources

__all__ = ["LETTER_SCHEDULE", "RANDOM_MEAN", "RANDOM_VARIANCE", "letter_text"]

#: The nominal input schedule of Section IV: ``(start, (u_x, u_y))`` segments, (0.5, 0.5) from
#: step 0 and (0.9, -1.8) from step 6.
LETTER_SCHEDULE: tuple[tuple[int, tuple[float, float]], ...] = ((0, (0.5, 0.5)), (6, (0.9, -1.8)))
#: The random baseline's mean change of Section IV: N(-0.5, .) on pi_x, N(0, .) on pi_y.
RANDOM_MEAN: tuple[float, float] = (-0.5, 0.0)
#: ... and its variances: 0.25 on pi_x, 0.01 on pi_y.
RANDOM_VARIANCE: tuple[float, float] = (0.25, 0.01)


def letter_text() -> str:
    """The TOML text of the built-in scenario ``letter`` (the case study of Section IV)."""
    return resources.files("locsec").joinpath("scenarios/letter.toml").read_text(encoding="utf-8")
