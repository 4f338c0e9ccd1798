"""Regressions of the failures an attacker found (ragged inputs, closed streams, output folders
that are not locsec results, compare's options, messages, slow sweep checks).

The command-line cases run in real subprocesses, all started at once by one module fixture
(a few at a time) so that the file stays fast; each test then checks its own case.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from locsec.errors import LocsecError, ValidationError

SMALL = """\
name = "t"
steps = 4
start = [0.0, 0.0, 0.0, 0.0]

[network]
nodes = [[5.0, 3.0], [5.0, 10.0], [10.0, 10.0]]

[nominal]
kind = "schedule"
schedule = [{start = 0, u = [0.5, 0.5]}]

[adversary]
particles = 20

[monte_carlo]
runs = 2
"""
TAYLOR = SMALL + '\n[controller]\nname = "taylor"\nalpha = 1.0\n'
HORIZON = SMALL + (
    '\n[controller]\nname = "horizon"\noptions = {horizon = 3, speed_max = 2.0}\nalpha = 1.0\n'
)
INFEASIBLE = SMALL + (
    '\n[controller]\nname = "horizon"\nd_max = 0.0\n'
    "options = {horizon = 3, terminal_radius = 0.0, terminal_goal = [100.0, 100.0]}\n"
    "alpha = 1.0\n"
)
SWEEP = """\
scenario = "s.toml"
[grid]
"controller.alpha" = [1.0, 2.0]
"""
FAST = ("--no-progress", "--no-figures")
COMPARE = ("--runs", "2", "--alphas", "1", "--horizons", "2", "--horizon-d-max", "inf")
COMPARE += ("--horizon-alphas", "0.01")


def _files(folder: Path) -> dict[str, bytes]:
    return {
        p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*") if p.is_file()
    }


def _setup(root: Path) -> dict[str, tuple[list[str], dict]]:
    """Write the inputs; return each case's command (``sh -c`` text or argv) and options."""
    (root / "s.toml").write_text(TAYLOR)
    (root / "h.toml").write_text(HORIZON)
    (root / "inf.toml").write_text(INFEASIBLE)
    (root / "ragged.toml").write_text(TAYLOR + "\n[dynamics]\nq = [[1.0, 0.0], [0.0, 1.0, 0.0]]\n")
    (root / "sw.toml").write_text(SWEEP)
    (root / "hostname").write_text("myhost\n")
    (root / "empty.json").write_text("{}")
    for name, files in {
        "dotfiles": {".bashrc": "precious"},
        "userdata": {"experiment.csv": "a,b", "paper.pdf": "%PDF", "notes.txt": "notes"},
        "site": {"manifest.json": '{"name": "my-pwa"}', "index.html": "<html>"},
        "dirmanifest": {"manifest.json/keep.txt": "keep", "data.bin": "x"},
    }.items():
        for rel, text in files.items():
            (root / name / rel).parent.mkdir(parents=True, exist_ok=True)
            (root / name / rel).write_text(text)
    lc = [sys.executable, "-m", "locsec"]
    ascii_env = {**os.environ, "PYTHONIOENCODING": "ascii"}
    return {
        "ragged_validate": ([*lc, "validate", "ragged.toml"], {}),
        "ragged_run": ([*lc, "run", "ragged.toml", "--out", "o_ragged", *FAST], {}),
        "tilde_out": ([*lc, "run", "s.toml", "--out", "~nonexistentuser_zz/x", *FAST], {}),
        "sched_text": ([*lc, "sweep", "sw.toml", "--out", "sw1", "--scheduler", "hostname"], {}),
        "sched_empty": ([*lc, "sweep", "sw.toml", "--out", "sw2", "--scheduler", "empty.json"], {}),
        "stdout_closed": (f"{' '.join(lc)} run s.toml --out o_closed {' '.join(FAST)} >&-", {}),
        "stderr_closed": (f"{' '.join(lc)} validate /nonexist.toml 2>&-", {}),
        "ascii": ([*lc, "run", "s.toml", "--out", "o_ascii", *FAST], {"env": ascii_env}),
        **{
            f"out_{name}": ([*lc, "run", "s.toml", "--out", name, *FAST], {})
            for name in ("dotfiles", "userdata", "site", "dirmanifest")
        },
        "sweep_foreign": ([*lc, "sweep", "sw.toml", "--out", "userdata", "--no-progress"], {}),
        "compare_horizon": ([*lc, "compare", "h.toml", *COMPARE, "--out", "o_cmp", *FAST], {}),
        "horizon_alphas": ([*lc, "compare", "s.toml", "--horizon-alphas", "nan"], {}),
        "validate_empty": ([*lc, "validate", ""], {}),
        "infeasible": ([*lc, "run", "inf.toml", "--out", "o_inf", *FAST], {}),
    }


@pytest.fixture(scope="module")
def cli(tmp_path_factory):
    """Every command-line case run once, four at a time: name -> (exit code, stdout, stderr)."""
    root = tmp_path_factory.mktemp("attack")
    cases = _setup(root)
    before = {name: _files(root / name) for name in ("dotfiles", "userdata", "site", "dirmanifest")}
    results: dict[str, tuple[int, str, str]] = {}
    pending = list(cases.items())
    running: list[tuple[str, subprocess.Popen]] = []
    while pending or running:
        while pending and len(running) < 4:
            name, (cmd, extra) = pending.pop(0)
            proc = subprocess.Popen(
                cmd,
                shell=isinstance(cmd, str),
                cwd=root,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
                **extra,
            )
            running.append((name, proc))
        name, proc = running.pop(0)
        out, err = proc.communicate(timeout=120)
        results[name] = (proc.returncode, out, err)
    return root, results, before


def _one_error(result: tuple[int, str, str], *needles: str) -> str:
    code, _, err = result
    assert code == 2, result
    assert err.count("\n") == 1 and err.startswith("locsec: error: "), err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in err, (needle, err)
    return err


# -- A: inputs and streams ---------------------------------------------------------------------
def test_ragged_q_is_one_line_naming_dynamics_q(cli):
    _, results, _ = cli
    for case in ("ragged_validate", "ragged_run"):
        _one_error(results[case], "dynamics.q", "4x4 matrix")


@pytest.mark.parametrize(
    "q",
    [
        "[[1.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]",
        "[[1.0, 0.0], [0.0, 1.0, 0.0, 0.0]]",
        "[1.0, 2.0]",
        "[1.0, [1.0, 1.0, 1.0, 1.0], 1.0, 1.0]",
    ],
)
def test_ragged_or_misshaped_q_is_refused_by_the_model(q):
    from locsec.config.scenario import parse_scenario

    with pytest.raises(ValidationError, match=r"dynamics\.q"):
        parse_scenario(TAYLOR + f"\n[dynamics]\nq = {q}\n")


@pytest.mark.parametrize("q", ["2.0", "[1, 2, 3, 4]", "[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]"])
def test_well_shaped_q_is_accepted(q):
    from locsec.config.scenario import parse_scenario

    parse_scenario(TAYLOR + f"\n[dynamics]\nq = {q}\n")


def test_unknown_user_in_out_is_one_line_naming_out(cli):
    _, results, _ = cli
    _one_error(results["tilde_out"], "--out", "~nonexistentuser_zz/x")


def test_scheduler_file_must_be_json_with_an_address(cli):
    _, results, _ = cli
    _one_error(results["sched_text"], "--scheduler", "not a Dask scheduler file")
    _one_error(results["sched_empty"], "--scheduler", '"address"')


def test_closed_stdout_still_writes_results_and_exits_2(cli):
    root, results, _ = cli
    _one_error(results["stdout_closed"], "standard output")
    assert (root / "o_closed" / "manifest.json").is_file()


def test_closed_stderr_exits_2_and_keeps_stdout_clean(cli):
    _, results, _ = cli
    code, out, _ = results["stderr_closed"]
    assert code == 2 and out == ""


def test_ascii_stdout_prints_the_report_escaped(cli):
    root, results, _ = cli
    code, out, err = results["ascii"]
    assert code == 0, err
    assert "\\u03b1" in out and "Traceback" not in err
    assert (root / "o_ascii" / "manifest.json").is_file()


# -- B: an --out folder that is not locsec results is never replaced ---------------------------
@pytest.mark.parametrize("name", ["dotfiles", "userdata", "site", "dirmanifest"])
def test_out_folder_of_other_files_is_refused_and_untouched(cli, name):
    root, results, before = cli
    _one_error(results[f"out_{name}"], "not a locsec result", "choose another --out")
    assert _files(root / name) == before[name]


def test_sweep_into_a_folder_of_other_files_is_refused(cli):
    root, results, before = cli
    _one_error(results["sweep_foreign"], "not a locsec sweep")
    assert _files(root / "userdata") == before["userdata"]


def _results_folder(tmp_path: Path) -> Path:
    from locsec.store import output_folder

    out = tmp_path / "res"
    with output_folder(out) as stage:
        (stage / "fig.csv").write_text("a\n1\n")
        (stage / "timing.json").write_text("{}")
    return out


def test_a_locsec_results_folder_may_be_replaced(tmp_path):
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
    kept = _files(out)
    with pytest.raises(LocsecError, match="not a locsec result"):
        check_output_folder(out)
    assert _files(out) == kept


def test_sweep_folder_layout_errors_name_the_entry(tmp_path):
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


# -- C: compare gives the scenario's options to its own controller only -------------------------
def test_compare_of_a_horizon_scenario_runs_every_default_controller(cli):
    root, results, _ = cli
    code, out, err = results["compare_horizon"]
    assert code == 0, err
    rows = (root / "o_cmp" / "compare.csv").read_text().splitlines()
    assert {r.split(",")[0] for r in rows[1:]} >= {"taylor", "exact", "horizon", "expected"}
    assert "horizon H=2 speed_max=2" in out  # the scenario's option shown on its rows


def test_compare_other_controllers_ignore_the_scenarios_options():
    from locsec import studies as experiments
    from locsec.config.scenario import parse_scenario

    args = (["exact"], [1.0], [2], [float("inf")])
    rows = {}
    for name, text in (("horizon", HORIZON), ("taylor", TAYLOR)):
        cmp = experiments.compare(parse_scenario(text), *args, horizon_alphas=())
        timed = experiments.COMPARE_COLUMNS.index("decision_us")  # a measured time
        rows[name] = [r[:timed] + r[timed + 1 :] for r in cmp.rows() if r[0] == "exact"]
        assert cmp.label("exact", None) == "exact"
    # "exact" ran with its defaults both times (NaN-aware: arrival is NaN without a mission)
    np.testing.assert_equal(rows["horizon"], rows["taylor"])


# -- D: messages --------------------------------------------------------------------------------
def test_horizon_alphas_message_names_horizon_alphas(cli):
    _, results, _ = cli
    err = _one_error(results["horizon_alphas"], "--horizon-alphas[0] = 'nan'")
    assert "--alphas[" not in err and "argument" not in err


def test_sweep_point_limit_message_gives_the_exact_count(tmp_path):
    from locsec.studies.sweep import load_sweep

    path = tmp_path / "sw.toml"
    path.write_text(f'scenario = "letter"\n[grid]\n"monte_carlo.seed" = {list(range(100001))}\n')
    with pytest.raises(ValidationError, match="makes 100001 points"):
        load_sweep(path)


def test_scenario_file_with_a_byte_order_mark_is_accepted(tmp_path):
    from locsec.config.scenario import load_scenario

    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + TAYLOR.encode())
    assert load_scenario(path).name == "t"


@pytest.mark.parametrize(
    ("extra", "field"),
    [
        ("\n[controller]\nalpha = 2.0\n", "controller: is given twice"),
        ("", "controller.alpha: is given twice"),
    ],
)
def test_key_given_twice_is_named(tmp_path, extra, field):
    from locsec.config.scenario import load_scenario

    path = tmp_path / "twice.toml"
    text = TAYLOR + extra if extra else TAYLOR.replace("alpha = 1.0", "alpha = 1.0\nalpha = 2.0")
    path.write_text(text)
    with pytest.raises(ValidationError, match=field):
        load_scenario(path)


def test_validate_empty_path_says_it_is_empty(cli):
    _, results, _ = cli
    _one_error(results["validate_empty"], "''", "empty")


# -- E: an optimiser that never converges is a warning -----------------------------------------
def test_infeasible_constraints_warn_about_convergence(cli):
    root, results, _ = cli
    code, _, err = results["infeasible"]
    assert code == 0, err
    lines = [line for line in err.splitlines() if "converged" in line]
    assert len(lines) == 1 and lines[0].startswith("locsec: warning: "), err
    assert "infeasible" in lines[0] and "max_iter" in lines[0]
    # No decision that could move the end meets the unreachable goal; the last one (which moves
    # only the velocity) has no terminal requirement left, so it may converge.
    (share,) = re.findall(r"\((\d+)%\)", lines[0])
    assert int(share) < 50, lines[0]
    summary = json.loads((root / "o_inf" / "summary.json").read_text())
    assert "converged_fraction" in json.dumps(summary)


# -- F: a bad grid value is found before the Cartesian product is built ------------------------
def test_bad_last_grid_value_is_found_before_building_points(tmp_path, monkeypatch):
    from locsec.config.scenario import Scenario
    from locsec.studies.sweep import load_sweep

    built = []
    original = Scenario.with_updates
    monkeypatch.setattr(
        Scenario, "with_updates", lambda self, u: built.append(u) or original(self, u)
    )
    values = [*range(20000), -1]
    path = tmp_path / "sw.toml"
    path.write_text(f'scenario = "letter"\n[grid]\n"monte_carlo.seed" = {values}\n')
    tic = time.perf_counter()
    with pytest.raises(ValidationError, match=r"grid\.monte_carlo\.seed\[20000\]"):
        load_sweep(path)
    assert len(built) <= 1  # the [set] only: no grid point was built
    assert time.perf_counter() - tic < 10
