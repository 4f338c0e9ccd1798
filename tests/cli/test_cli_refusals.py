"""The command line refuses what it cannot do with one line ``locsec: error: ...`` and exit code 2
(never a traceback, never a touched folder of other files), and warns once about what it did.

The subprocess cases run in real subprocesses, all started at once by one module fixture
(a few at a time) so that the file stays fast; each test then checks its own case."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import tomli_w

from conftest import HORIZON_TEXT, ROOT, SMALL_TEXT, TAYLOR_TEXT, cli_subprocess, folder_bytes

INFEASIBLE = SMALL_TEXT + (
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


def _setup(root: Path) -> dict[str, tuple[list[str], dict]]:
    """Write the inputs; return each case's command (``sh -c`` text or argv) and options."""
    (root / "s.toml").write_text(TAYLOR_TEXT)
    (root / "h.toml").write_text(HORIZON_TEXT)
    (root / "inf.toml").write_text(INFEASIBLE)
    (root / "ragged.toml").write_text(
        TAYLOR_TEXT + "\n[dynamics]\nq = [[1.0, 0.0], [0.0, 1.0, 0.0]]\n"
    )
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
def batch(tmp_path_factory):
    """Every command-line case run once, four at a time: name -> (exit code, stdout, stderr)."""
    root = tmp_path_factory.mktemp("attack")
    cases = _setup(root)
    before = {
        name: folder_bytes(root / name) for name in ("dotfiles", "userdata", "site", "dirmanifest")
    }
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


def test_ragged_q_is_one_line_naming_dynamics_q(batch):
    """A ragged ``dynamics.q`` once reached NumPy's array constructor and came out as a traceback
    (an inhomogeneous shape); it is refused as one line naming the field and the 4x4 shape."""
    _, results, _ = batch
    for case in ("ragged_validate", "ragged_run"):
        _one_error(results[case], "dynamics.q", "4x4 matrix")


def test_unknown_user_in_out_is_one_line_naming_out(batch):
    """``--out ~nobody/x`` once raised from ``Path.expanduser`` (no such user) as a traceback."""
    _, results, _ = batch
    _one_error(results["tilde_out"], "--out", "~nonexistentuser_zz/x")


def test_scheduler_file_must_be_json_with_an_address(batch):
    """A ``--scheduler`` file that is not Dask's JSON (or has no address) once failed inside
    distributed's client with its own traceback; it is checked before connecting."""
    _, results, _ = batch
    _one_error(results["sched_text"], "--scheduler", "not a Dask scheduler file")
    _one_error(results["sched_empty"], "--scheduler", '"address"')


def test_closed_stdout_still_writes_results_and_exits_2(batch):
    """A closed standard output once broke the run at its first print (BrokenPipe/OSError); the
    results are written and the closed stream is one error line."""
    root, results, _ = batch
    _one_error(results["stdout_closed"], "standard output")
    assert (root / "o_closed" / "manifest.json").is_file()


def test_closed_stderr_exits_2_and_keeps_stdout_clean(batch):
    """A closed standard error once made the error handler itself fail while writing the message."""
    _, results, _ = batch
    code, out, _ = results["stderr_closed"]
    assert code == 2 and out == ""


def test_ascii_stdout_prints_the_report_escaped(batch):
    """An ASCII-only standard output once failed with UnicodeEncodeError on the report's Greek
    letters; they are printed escaped."""
    root, results, _ = batch
    code, out, err = results["ascii"]
    assert code == 0, err
    assert "\\u03b1" in out and "Traceback" not in err
    assert (root / "o_ascii" / "manifest.json").is_file()


@pytest.mark.parametrize("name", ["dotfiles", "userdata", "site", "dirmanifest"])
def test_out_folder_of_other_files_is_refused_and_untouched(batch, name):
    """``--out`` naming a folder of the user's own files once replaced it wholesale (the results
    folder was swapped in atomically); a folder that is not a locsec result is refused,
    untouched."""
    root, results, before = batch
    _one_error(results[f"out_{name}"], "not a locsec result", "choose another --out")
    assert folder_bytes(root / name) == before[name]


def test_sweep_into_a_folder_of_other_files_is_refused(batch):
    """A sweep once wrote its points into any folder; a folder that is not a sweep is refused."""
    root, results, before = batch
    _one_error(results["sweep_foreign"], "not a locsec sweep")
    assert folder_bytes(root / "userdata") == before["userdata"]


def test_compare_of_a_horizon_scenario_runs_every_default_controller(batch):
    """compare once gave a horizon scenario's options to every controller, so the other default
    controllers failed on options they do not have; each row now runs with its own."""
    root, results, _ = batch
    code, out, err = results["compare_horizon"]
    assert code == 0, err
    rows = (root / "o_cmp" / "compare.csv").read_text().splitlines()
    assert {r.split(",")[0] for r in rows[1:]} >= {"taylor", "exact", "horizon", "expected"}
    assert "horizon H=2 speed_max=2" in out  # the scenario's option shown on its rows


def test_horizon_alphas_message_names_horizon_alphas(batch):
    """A bad ``--horizon-alphas`` value was once reported as ``--alphas[...]`` (the shared parser
    named the wrong option)."""
    _, results, _ = batch
    err = _one_error(results["horizon_alphas"], "--horizon-alphas[0] = 'nan'")
    assert "--alphas[" not in err and "argument" not in err


def test_validate_empty_path_says_it_is_empty(batch):
    """``validate ''`` once resolved the empty path to the current folder and said "is a folder"."""
    _, results, _ = batch
    _one_error(results["validate_empty"], "''", "empty")


def test_infeasible_constraints_warn_about_convergence(batch):
    """An optimiser that never converged (infeasible terminal constraints) once ran silently; its
    share of unconverged decisions is one warning line."""
    root, results, _ = batch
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


MISMATCHED_ROBOT = """
steps = 8
start = [0.0, 0.0, 0.0, 1.0]
[network]
nodes = [[5.0, 4.0], [8.0, -3.0], [12.0, 5.0]]
[dynamics]
kind = "unicycle"
q = [1e-4, 1e-4, 1e-4, 1e-4]
[nominal]
kind = "heading"
waypoints = [[8.0, 1.0], [16.0, 1.0]]
arrive_by = [4, 8]
[adversary]
filter = "bootstrap"
particles = 50
motion = "double_integrator"
input_knowledge = "none"
[controller]
name = "taylor"
d_max = 0.15
[monte_carlo]
runs = 10
"""


def test_watchers_a_robot_model_does_not_allow_are_refused(tmp_path, cli):
    """A smoother adversary on a unicycle was once a traceback (no smoothed track for a nonlinear
    adversary); compare refuses it in its checks."""
    argv = ["compare", str(ROOT / "scenarios/unicycle.toml"), "--controllers", "taylor"]
    argv += ["--alphas", "1", "--adversaries", "smoother", "--runs", "10", "--particles", "50"]
    code, _, err = cli(*argv, "--out", tmp_path / "o")
    assert code == 2 and "adversaries = 'smoother'" in err and "Traceback" not in err


@pytest.mark.parametrize("command", ["compare", "map"])
def test_a_controller_named_on_the_command_line_is_checked_on_the_robot(tmp_path, cli, command):
    """A controller named on the command line was once planned in the wrong coordinates on a robot
    (only the scenario's own controller was checked)."""
    scenario = tmp_path / "r.toml"
    scenario.write_text(MISMATCHED_ROBOT)
    option = "--controllers" if command == "compare" else "--controller"
    out = tmp_path / ("o" if command == "compare" else "m.png")
    code, _, err = cli(command, scenario, option, "expected", "--out", out)
    # map applies --controller to the file as run does, and names it by its source
    named = "controller.name = 'expected'" if command == "compare" else "--controller = 'expected'"
    assert code == 2 and named in err and "adversary.motion" in err


def test_an_out_path_naming_a_folder_is_refused(tmp_path, cli):
    """``map --out t.png/`` once wrote a file named like a folder (or failed with an OSError)."""
    code, _, err = cli("map", "letter", "--out", str(tmp_path / "t.png") + "/")
    assert code == 2 and "names a folder" in err
    assert not (tmp_path / "t.png").exists()


@pytest.mark.parametrize(
    "argv",
    [
        ["map", "--controller", "nominal", "--alpha", "3", "--out", "m.png"],
        ["animate", "--controller", "random", "--alpha", "2", "--out", "a.gif"],
    ],
)
def test_cli_alpha_for_a_controller_without_one_is_refused(argv, tmp_path, cli, scenario_file):
    """``--alpha`` for a controller without a secrecy parameter was once accepted and ignored."""
    path = scenario_file()
    argv = [argv[0], str(path), *argv[1:-1], str(tmp_path / argv[-1])]
    code, _, err = cli(*argv)
    assert code == 2
    assert "--alpha" in err and "no secrecy parameter" in err and "Traceback" not in err
    assert not list(tmp_path.glob("[ma].*"))


def test_cli_alphas_for_a_scenario_controller_without_one_is_refused(tmp_path, cli, scenario_file):
    """``run --alphas`` for a scenario whose controller has no alpha was once accepted and
    ignored."""
    path = scenario_file('[controller]\nname = "nominal"\nalpha = 4.5\n')
    out = tmp_path / "o"
    code, _, err = cli("run", path, "--alphas", "1,2", "--out", out, "--no-figures")
    assert code == 2
    assert "--alphas" in err and not out.exists()


@pytest.mark.parametrize(
    "extra",
    [
        ["--horizons", "3"],
        ["--horizon-d-max", "0.5"],
        ["--horizon-alphas", "0.5"],
        ["--posterior-alphas", "5"],
    ],
)
def test_compare_options_for_rows_that_do_not_run_are_refused(extra, tmp_path, cli, scenario_file):
    """compare's horizon and posterior options were once accepted and ignored with ``--controllers
    taylor`` (or without ``--objectives posterior``)."""
    path = scenario_file()
    out = tmp_path / "o"
    argv = ["compare", str(path), "--controllers", "taylor", "--alphas", "1", *extra]
    code, _, err = cli(*argv, "--runs", "2", "--no-figures", "--out", out)
    assert code == 2
    assert extra[0] in err and "has no effect" in err and not out.exists()


@pytest.mark.parametrize("extra", [["--alphas", "1"], ["--horizon-d-max", "0.3"]])
def test_compare_det_j_options_without_the_det_j_objective_are_refused(
    extra, tmp_path, cli, scenario_file
):
    """With ``--objectives posterior`` only, the det_j rows' options were once ignored."""
    path = scenario_file()
    argv = ["compare", str(path), "--controllers", "horizon", "--objectives", "posterior"]
    argv += ["--horizons", "2", "--posterior-alphas", "10", *extra, "--runs", "2"]
    code, _, err = cli(*argv, "--no-figures", "--out", tmp_path / "o")
    assert code == 2
    assert extra[0] in err


def _write(folder: Path, name: str, text: str) -> str:
    path = folder / name
    path.write_text(text)
    return str(path)


def test_cli_bad_inputs_one_line_exit_2(tmp_path):
    """Each class of bad input once reached the command line as a traceback, a message naming
    ``locsec`` twice, or a hang; each is one line with exit code 2."""
    minimal = "[network]\nnodes = [[5.0, 3.0], [5.0, 10.0]]\n"
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    huge_grid = tomli_w.dumps(
        {"scenario": "letter", "grid": {"controller.alpha": list(range(1000)), "a.b": [1] * 1000}}
    )
    cases = [  # (argv, words the one line must contain)
        (
            ["validate", _write(tmp_path, "a.toml", minimal + "[controller]\nalpha = 1e300\n")],
            "controller.alpha = 1e+300",
        ),
        (
            ["validate", _write(tmp_path, "b.toml", minimal + "[dynamics]\ndt = 1e300\n")],
            "dynamics.dt",
        ),
        (["validate", _write(tmp_path, "c.toml", minimal + "sigma = 1e-45\n")], "network.sigma"),
        (
            ["validate", _write(tmp_path, "d.toml", "start = [1e200, 0, 0, 0]\n" + minimal)],
            "start[0]",
        ),
        (
            ["validate", _write(tmp_path, "e.toml", minimal + '"d max" = 0.5\nfloat = 3.0\n')],
            'network."d max"',
        ),
        (["validate", _write(tmp_path, "f.toml", minimal + "sigma = true\n")], "not a boolean"),
        (
            ["validate", _write(tmp_path, "g.toml", "x = " + "[" * 3000 + "]" * 3000 + "\n")],
            "levels deep",
        ),
        (["validate", str(fifo)], "not a regular file"),
        (["validate", "/dev/zero"], "not a regular file"),
        (["validate", str(ROOT / "scenarios" / "sweep_alpha.toml")], "is a sweep file"),
        (["run", "letter", "--alphas", "1e300", "--no-progress"], "--alphas[0]"),
        (["run", "letter", "--runs", "1" + "0" * 400], "--runs"),
        (["run", "letter", "--particles", "1000000000"], "memory limit"),
        (["sweep", _write(tmp_path, "h.toml", huge_grid)], "points"),
        (["sweep", str(ROOT / "scenarios" / "letter.toml")], "is a scenario file"),
        (["sweep", "x.toml", "--scheduler", "tcp://:::"], "--scheduler"),
        (["reproduce", "--runs", "many"], "reproduce: --runs = 'many'"),
        (["validate", str(tmp_path / "new\nline.toml")], "no such scenario file"),
        ([], "no command"),
    ]
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "locsec", *argv],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=tmp_path,
        )
        for argv, _ in cases
    ]
    for (argv, words), proc in zip(cases, procs, strict=True):
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 2, (argv, err)
        assert err.count("\n") == 1 and err.startswith("locsec: error: "), (argv, err)
        assert "Traceback" not in err and "locsec: error: locsec" not in err, (argv, err)
        assert words in err, (argv, err)
        if not argv:
            assert "usage: locsec" in out


def test_cli_debug_after_the_command():
    """``--debug`` after the command name was once an unknown argument (it was a top-level
    option only)."""
    proc = cli_subprocess("validate", "letter", "--debug")
    assert proc.returncode == 0 and "OK" in proc.stdout and "needs about" in proc.stdout
