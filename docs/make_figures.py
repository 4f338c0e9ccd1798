"""Make the README's figures in ``docs/``.

``python docs/make_figures.py`` runs the letter's case study at its defaults (``locsec reproduce``:
100 runs, seed 0, 8000 particles; about 15 s) and copies ``fig2a.png``, ``fig2b.png`` and
``fig3.png`` here, and redraws ``pareto.png`` from the stored comparison table
``docs/compare-letter.csv`` (``locsec compare letter`` at its defaults; rerun that and copy its
``compare.csv`` here to refresh the numbers). ``--pareto-only`` skips the case study.
"""

from __future__ import annotations

import argparse
import csv
import math
import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path

from locsec import studies as experiments
from locsec.output import plotting, report

DOCS = Path(__file__).resolve().parent


#: compare.csv's text columns.
_TEXT = ("controller", "objective", "adversary")


def _number(text: str) -> float | None:
    return None if text == "" else float(text)


def comparison_from_csv(
    path: Path, d_max: float = math.inf
) -> tuple[dict[str, list[dict[str, float]]], dict[str, dict[str, float]]]:
    """The series and references of :func:`locsec.output.plotting.comparison_figure` from
    compare.csv.

    Parameters
    ----------
    path : Path
        A ``compare.csv`` written by ``locsec compare``.
    d_max : float
        The scenario's own box bound (a setting with another one is labelled with its ``D``).

    Returns
    -------
    tuple of dict
        ``series`` (label -> rows by alpha) and ``references`` (nominal, random).
    """
    series: dict[str, list[dict[str, float]]] = {}
    references: dict[str, dict[str, float]] = {}
    with path.open(newline="", encoding="utf-8") as handle:
        for row in csv.DictReader(handle):
            if row.get("adversary") not in (None, "", "applied"):
                continue  # the det J figure: the rows of the applied adversary (det J is shared)
            values = {k: _number(v) for k, v in row.items() if k not in _TEXT}
            name = row["controller"]
            if name in ("nominal", "random"):
                references[name] = values  # type: ignore[assignment]
                continue
            label = name if values["horizon"] is None else f"{name} H={values['horizon']:g}"
            if values["d_max"] is not None and values["d_max"] != d_max:
                label += f" D={values['d_max']:g}"
            series.setdefault(label, []).append(values)  # type: ignore[arg-type]
    return series, references


def main(argv: Sequence[str] | None = None) -> None:
    """Write the figures into ``docs/``."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--pareto-only", action="store_true")
    args = parser.parse_args(argv)
    series, references = comparison_from_csv(DOCS / "compare-letter.csv")
    fig = plotting.comparison_figure(series, references)
    fig.savefig(DOCS / "pareto.png", dpi=150, metadata={"Software": None})
    if args.pareto_only:
        return
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "letter"
        report.write_experiment(experiments.reproduce(), out)
        for stem in ("fig2a", "fig2b", "fig3"):
            shutil.copyfile(out / f"{stem}.png", DOCS / f"{stem}.png")


if __name__ == "__main__":
    main()
