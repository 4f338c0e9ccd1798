"""The locsec command: a small reproduce run, run/validate, and one-line errors with exit 2."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from conftest import cli_subprocess
from locsec.cli import main

ROOT = Path(__file__).resolve().parents[2]


def test_reproduce_small_run(tmp_path, capsys):
    out = tmp_path / "letter"
    code = main(
        ["reproduce", "--runs", "4", "--particles", "64", "--out", str(out), "--no-progress"]
    )
    assert code == 0
    names = {p.name for p in out.iterdir()}
    for stem in ("fig2a", "fig2b", "fig3"):
        assert {f"{stem}.png", f"{stem}.pdf"} <= names
    with open(out / "fig2.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == [
        "policy",
        "alpha",
        "t",
        "mean_x",
        "mean_y",
        "mean_det_j",
        "sem_det_j",
        "rmse",
        "rmse_se",
        "pcrb",
        "pcrb_se",
        "final_offset",
        "deviation",
        "deviation_p90",
        "arrived",
    ]
    assert {r["policy"] for r in rows} == {"nominal", "random", "taylor"}
    assert {r["alpha"] for r in rows if r["policy"] == "taylor"} == {"1.0", "4.5"}
    assert {r["alpha"] for r in rows if r["policy"] != "taylor"} == {""}
    assert len(rows) == 4 * 11
    with open(out / "fig3.csv") as fh:
        fig3 = list(csv.DictReader(fh))
    assert [float(r["alpha"]) for r in fig3] == [1, 2, 3, 4, 5]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seed"] == 0 and summary["runs"] == 4 and summary["particles"] == 64
    assert summary["locsec_version"] and "wall_seconds" not in summary  # see timing.json
    assert "wall_seconds" in json.loads((out / "timing.json").read_text())
    assert "wrote" in capsys.readouterr().out


def test_run_and_validate(tmp_path, capsys):
    scen = ROOT / "scenarios" / "waypoints.toml"
    assert main(["validate", str(scen)]) == 0
    assert "OK" in capsys.readouterr().out
    out = tmp_path / "wp"
    assert (
        main(
            [
                "run",
                str(scen),
                "--runs",
                "3",
                "--particles",
                "50",
                "--out",
                str(out),
                "--alphas",
                "0.5,1",
                "--no-progress",
                "--no-figures",
            ]
        )
        == 0
    )
    assert (out / "fig2.csv").exists() and (out / "fig3.csv").exists()


@pytest.mark.parametrize(
    "argv",
    [
        ["reproduce", "--runs", "0"],
        ["reproduce", "--runs", "many"],
        ["reproduce", "--seed", "-1"],
        ["run", "/no/such/file.toml"],
        ["run", "letter", "--alphas", "1,x"],
        ["run", "letter", "--alphas", "-1"],
        ["frobnicate"],
    ],
)
def test_user_errors_one_line_exit_2(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("locsec: error: ") and err.count("\n") == 1
    assert "Traceback" not in err


def test_bad_file_through_the_cli(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[network]\nnodes = [[1.0, 0.0]]\nsigma = -1.0\n")
    proc = cli_subprocess("validate", bad)
    assert proc.returncode == 2
    assert proc.stderr == f"locsec: error: {bad}: network.sigma = -1.0: must be in [1e-06, 1e+06]\n"
    debug = cli_subprocess("--debug", "validate", bad)
    assert debug.returncode != 0 and "Traceback" in debug.stderr


_EXAMPLES = sorted(
    p
    for p in (Path(__file__).resolve().parents[2] / "scenarios").glob("*.toml")
    if "[grid]" not in p.read_text(encoding="utf-8")
)


@pytest.mark.parametrize("scenario", _EXAMPLES, ids=lambda p: p.stem)
def test_every_example_scenario_runs_from_the_cli(scenario, tmp_path, capsys):
    """`locsec run` with overrides on every shipped scenario (a node table's with_updates once
    failed on its own default sigma)."""
    out = tmp_path / "out"
    argv = ["run", str(scenario), "--runs", "10", "--particles", "100", "--out", str(out)]
    assert main(argv) == 0, capsys.readouterr().err
    assert (out / "summary.json").exists()


@pytest.mark.parametrize(
    "argv",
    [
        ["compare", "--objective", "posterior", "--runs", "1"],
        ["reproduce", "--part", "5", "--runs", "1"],
    ],
)
def test_abbreviated_options_are_unknown_not_another_option(argv, capsys):
    """argparse once accepted ``--objective`` for ``--objectives`` and ``--part`` for ``--parts``
    (allow_abbrev), so a typo could mean another option."""
    from locsec.cli import main

    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "unrecognized arguments" in err and len(err.strip().splitlines()) == 1
