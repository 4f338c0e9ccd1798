"""One Monte Carlo run is a valid request on every command that computes one (issue 19,
item 7: with one run, standard errors are NaN, never 0): the results are written, their standard
errors NaN. Root cause of the failure this guards: the finite check of results files knew a
standard error only by a name that starts with ``sem_`` or ends with ``_se``, not by
``nominal_sem_det_j_per_step`` (run and reproduce then refused their results after computing,
naming an unrelated input)."""

from __future__ import annotations

import json
import math

import pytest

from locsec.store import _nan_ok


@pytest.mark.parametrize(
    "argv",
    [
        ["reproduce", "--runs", "1", "--particles", "30"],
        ["run", "letter", "--runs", "1", "--particles", "30"],
        ["run", "scenarios/waypoints.toml", "--runs", "1", "--particles", "30"],
    ],
)
def test_one_run_writes_its_results_with_nan_standard_errors(argv, cli, tmp_path, monkeypatch):
    from conftest import ROOT

    monkeypatch.chdir(ROOT)
    out = tmp_path / "o"
    code, _, err = cli(*argv, "--no-figures", "--no-progress", "--out", out)
    assert code == 0, err
    summary = json.loads((out / "summary.json").read_text())
    found = []

    def walk(node, key=""):
        if isinstance(node, dict):
            for k, v in node.items():
                walk(v, k)
        elif isinstance(node, list):
            for v in node:
                walk(v, key)
        elif _nan_ok(key) and key != "arrived":
            found.append(node)

    walk(summary)  # (JSON holds NaN as the string "nan")
    assert found and all(math.isnan(float(v)) for v in found), found[:5]


@pytest.mark.parametrize(
    ("name", "ok"),
    [
        ("final_rmse_se", True),
        ("sem_det_j", True),
        ("findings.nominal_sem_det_j_per_step[3]", True),
        ("se_mean", True),
        ("arrived", True),
        ("rmse", False),
        ("sensed", False),
        ("mean_det_j", False),
    ],
)
def test_standard_errors_are_told_by_their_words(name, ok):
    assert _nan_ok(name) is ok
