"""The results folders (:mod:`locsec.store`): which folders may be replaced, atomic writes, and
no NaN or infinity in a results file."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import folder_bytes, letter_doc, set_path
from locsec import store as io
from locsec import studies as experiments
from locsec.config.scenario import parse_scenario_data
from locsec.errors import LocsecError
from locsec.output import report


def _results_folder(tmp_path: Path) -> Path:
    from locsec.store import output_folder

    out = tmp_path / "res"
    with output_folder(out) as stage:
        (stage / "fig.csv").write_text("a\n1\n")
        (stage / "timing.json").write_text("{}")
    return out


def test_a_locsec_results_folder_may_be_replaced(tmp_path):
    """The check that protects foreign folders must still let a locsec results folder (or an empty
    one) be replaced by the next run."""
    from locsec.store import check_output_folder

    out = _results_folder(tmp_path)
    assert check_output_folder(out) == out.resolve()
    (tmp_path / "empty").mkdir()
    check_output_folder(tmp_path / "empty")


@pytest.mark.parametrize(
    "damage",
    [
        "extra file",
        "extra folder",
        "foreign manifest",
        "manifest not json",
        "manifest a folder",
        "no format",
    ],
)
def test_results_folder_with_unlisted_files_or_bad_manifest_is_refused(tmp_path, damage):
    """A results folder was once recognised by the name ``manifest.json`` alone, so a folder with
    extra files, a foreign or broken manifest was replaced; each is refused, kept as it was."""
    from locsec.store import check_output_folder

    out = _results_folder(tmp_path)
    manifest = out / "manifest.json"
    data = json.loads(manifest.read_text())
    if damage == "extra file":
        (out / "mine.txt").write_text("x")
    elif damage == "extra folder":
        (out / "sub").mkdir()
        (out / "sub" / "fig.csv").write_text("x")
    elif damage == "foreign manifest":
        manifest.write_text('{"name": "my-pwa", "files": []}')
    elif damage == "manifest not json":
        manifest.write_text("{")
    elif damage == "manifest a folder":
        manifest.unlink()
        manifest.mkdir()
    else:
        del data["format"]
        manifest.write_text(json.dumps(data))
    kept = folder_bytes(out)
    with pytest.raises(LocsecError, match="not a locsec result"):
        check_output_folder(out)
    assert folder_bytes(out) == kept


def test_sweep_folder_layout_errors_name_the_entry(tmp_path):
    """A sweep folder whose ``points`` is a file (or ``sweep.json`` a folder) once failed with an
    OSError naming the temporary staging path."""
    from locsec.store import check_output_folder

    points = tmp_path / "a"
    points.mkdir()
    (points / "points").write_text("x")
    with pytest.raises(LocsecError, match=r"points is a file, not a folder"):
        check_output_folder(points, replace=False)
    manifest = tmp_path / "b"
    (manifest / "sweep.json").mkdir(parents=True)
    with pytest.raises(LocsecError, match=r"sweep\.json is a folder, not a file") as caught:
        check_output_folder(manifest, replace=False)
    assert ".tmp" not in str(caught.value)


def test_a_failed_replace_names_the_target_not_the_temporary(tmp_path, monkeypatch):
    """A failed replace once said "cannot write to .../.imm.png.<hex>.tmp.png" (the temporary
    file) for an immutable imm.png."""

    from locsec import store as io

    def refuse(src, dst):
        raise PermissionError(1, "Operation not permitted", str(src), str(dst))

    monkeypatch.setattr(io.os, "replace", refuse)
    target = tmp_path / "imm.png"
    with pytest.raises(PermissionError) as err:
        with io.atomic_path(target, keep_suffix=True) as tmp:
            tmp.write_bytes(b"x")
    assert err.value.filename == str(target)
    assert os.listdir(tmp_path) == []  # the temporary file is gone


NON_FINITE = st.sampled_from([math.nan, math.inf, -math.inf, np.float64("nan"), np.float32("inf")])


JSONISH = st.recursive(
    st.one_of(st.floats(-1e6, 1e6), st.integers(), st.text(max_size=3), st.none()),
    lambda inner: st.one_of(
        st.lists(inner, max_size=3), st.dictionaries(st.sampled_from("abc"), inner, max_size=3)
    ),
    max_leaves=12,
)


@settings(max_examples=100)
@given(JSONISH, NON_FINITE, st.sampled_from(["psi", "mean_det_j", "x"]))
def test_results_with_nan_or_inf_are_never_written(tmp_path_factory, data, bad, key):
    """NaN or infinity once reached the JSON and CSV results (``json.dumps`` writes ``NaN``)."""
    folder = tmp_path_factory.mktemp("out")
    io.write_json(folder / "ok.json", {"data": data, "d_max": math.inf})
    with pytest.raises(io.NonFiniteResult, match=key):
        io.write_json(folder / "bad.json", {"data": data, key: [1.0, bad]})
    with pytest.raises(io.NonFiniteResult, match=key):
        io.write_csv(folder / "bad.csv", ["alpha", key], [[1.0, 2.0], [None, bad]])
    assert not (folder / "bad.json").exists() and not (folder / "bad.csv").exists()
    io.write_csv(folder / "ok.csv", ["alpha", "d_max"], [[None, math.inf]])


def test_an_experiment_with_nan_writes_no_folder(tmp_path):
    """A NaN in a rollout once left a half-written results folder behind."""
    exp = experiments.run_experiment(
        parse_scenario_data(set_path(letter_doc(), ("monte_carlo", "runs"), 10)),
        None,
        (),
        particles=50,
    )
    exp.nominal.det_j[3, 4] = math.nan
    with pytest.raises(io.NonFiniteResult, match=r"summary\.json|fig2\.csv"):
        report.write_experiment(exp, tmp_path / "out", figures=False)
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
