"""Every cost driver of issue 24 is counted before anything runs: a request about 10x beyond
``--max-memory`` is refused by the command, with its estimate in the one-line message, and
nothing is computed (the rollout and the map's grid are replaced by traps).

The drivers: the planning window (``horizon`` H over T steps), belief samples and node draws
times nodes (``nodes = "expected"``), the nodes themselves (every run's ranges, the filter's
likelihood), zones (the safety filter's least-violation search over row triples), the map's
grid points times nodes, and a film's frames."""

from __future__ import annotations

import re

import pytest

from locsec.cli import main
from locsec.studies import estimate, estimate_pictures

LIMIT_GIB = 1.0


def _toml(
    tmp_path, body: str, steps: int = 10, nodes: int = 3, extra: str = "", runs: int = 10
) -> str:
    node_list = ", ".join(f"[{5.0 + 3 * k}, {3.0 + (k % 7)}]" for k in range(nodes))
    sigma = ", ".join("1.0" for _ in range(nodes))
    text = f"""
name = "cost"
steps = {steps}
start = [0.0, 0.0, 0.0, 0.0]
[network]
nodes = [{node_list}]
sigma = [{sigma}]
{extra}
[dynamics]
dt = 1.0
q = 1e-4
[nominal]
kind = "schedule"
schedule = [{{ start = 0, u = [0.5, 0.5] }}]
[adversary]
particles = 100
[monte_carlo]
runs = {runs}
seed = 0
{body}
"""
    path = tmp_path / "cost.toml"
    path.write_text(text)
    return str(path)


def _zones(count: int) -> str:
    # discs far from the path (x from 1000 m): never reached, but every one a row
    return "\n".join(
        f"[[safety.keep_out]]\ncenter = [{1000.0 + 10 * k}, 500.0]\nradius = 1.0"
        for k in range(count)
    )


CASES = {
    "window": dict(steps=300, body='[controller]\nname = "horizon"\noptions = { horizon = 300 }'),
    "belief_samples_and_draws": dict(
        steps=50,
        nodes=200,
        extra="position_std = 0.5",
        body='[controller]\nname = "expected"\nnodes = "expected"\nnode_draws = 4096',
    ),
    "node_draws": dict(
        steps=10,
        nodes=1000,
        runs=100,
        extra="position_std = 0.5",
        body='[controller]\nname = "taylor"\nnodes = "expected"\nnode_draws = 4096',
    ),
    "zones": dict(body="[safety]\nmargin = 0.1\n" + _zones(500)),
    # the filter's likelihood, the true ranges and their stored noise: per node
    "nodes": dict(nodes=40_000, runs=500, body=""),
}


@pytest.fixture
def traps(monkeypatch):
    """Anything that computes fails the test: the rollout and the map's grid."""
    import locsec.output.maps as maps
    import locsec.sim.rollout as rollout
    import locsec.studies.letter as letter

    def trap(*args, **kwargs):
        raise AssertionError("computed before the estimate refused the request")

    monkeypatch.setattr(rollout, "rollout", trap)
    monkeypatch.setattr(letter, "rollout", trap)
    monkeypatch.setattr(maps, "det_j_grid", trap)
    monkeypatch.setattr(maps, "controller_rollout", trap)


def _refused(argv, capsys) -> float:
    """The command's exit code 2 and one line naming the estimate; the estimated GiB."""
    assert main([*argv, "--max-memory", str(LIMIT_GIB)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    found = re.search(r"needs about ([0-9.e+]+) (GiB|MiB)", err)
    assert found, err
    assert "more than the memory limit" in err
    gib = float(found.group(1)) / (1 if found.group(2) == "GiB" else 1024)
    assert gib >= 10 * LIMIT_GIB, err  # the request is at least 10x beyond the limit
    return gib


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("command", ["run", "compare"])
def test_run_and_compare_refuse_each_driver(case, command, tmp_path, capsys, traps):
    path = _toml(tmp_path, **CASES[case])
    argv = [command, path, "--out", str(tmp_path / "out")]
    if command == "compare":
        argv += ["--controllers", _toml_controller(path)]
        if case == "window":  # compare's horizon rows have their own lengths
            argv += ["--horizons", "300"]
    _refused(argv, capsys)
    assert not (tmp_path / "out").exists()


def _toml_controller(path: str) -> str:
    text = open(path).read()
    found = re.search(r'name = "(horizon|expected|taylor)"', text)
    return found.group(1) if found else "taylor"


def test_map_grid_times_nodes_is_refused(tmp_path, capsys, traps):
    path = _toml(tmp_path, "", nodes=300)  # beyond 64 nodes: the engine's node blocks
    gib = _refused(["map", path, "--out", str(tmp_path / "m.png"), "--resolution", "2000"], capsys)
    assert gib >= 2000**2 * 256 * estimate_pictures.GRID_BLOCK_NODE_BYTES / 2**30
    assert not list(tmp_path.glob("*.png"))


def test_animate_frames_are_refused(tmp_path, capsys, traps):
    path = _toml(tmp_path, "", steps=100_000)
    out = tmp_path / "a.gif"
    _refused(["animate", path, "--out", str(out), "--particles", "5000"], capsys)
    assert not out.exists()


def test_the_window_grows_with_h_squared_per_decision():
    # the estimate counts what the Hessian sandwich allocates: rows K (2W)^2 entries
    from locsec.config.scenario import letter_scenario

    s = letter_scenario().with_updates({"steps": 100, "controller.name": "horizon"})
    small = estimate.controller_cost(s, "horizon", {"horizon": 10})
    large = estimate.controller_cost(s, "horizon", {"horizon": 40})
    assert large[0] > 40 * small[0] and large[1] > 10 * small[1]


def test_least_violation_candidates_are_counted():
    # 4 box corners, 4 edges per row pair, one point per row triple (locsec.core.qp._minimax)
    for m in (3, 5, 12):
        pairs = m * (m - 1) // 2
        triples = m * (m - 1) * (m - 2) // 6
        assert estimate.least_violation_candidates(m) == 4 + 4 * pairs + triples


@pytest.mark.parametrize(("command", "suffix"), [("map", ".png"), ("animate", ".gif")])
def test_a_too_long_output_name_is_refused_before_computing(
    command, suffix, tmp_path, capsys, traps
):
    # was: refused after computing, naming the hidden temporary file (issue 24)
    name = "m" * (250 - len(suffix)) + suffix
    assert main([command, "letter", "--out", str(tmp_path / name)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "the file name is too long" in err, err
    assert ".tmp" not in err
    assert not list(tmp_path.iterdir())
    ok = "m" * 100 + suffix  # a name that fits, temporary included, is not refused by the check
    from locsec.output.maps import check_output_file

    assert check_output_file(tmp_path / ok, (suffix,)).name == ok


def test_a_robots_look_ahead_is_counted_as_steps_squared_times_zones():
    """An outside attack: a robot crossing 21 zones over 50 steps was estimated at ~1 s and
    took 36 s (each decision certifies its next state to the mission's end, zone by zone)."""
    from pathlib import Path

    from locsec.config.scenario import load_scenario

    robot = load_scenario(Path(__file__).resolve().parents[2] / "scenarios/unicycle_keep_out.toml")
    zone = robot.data()["safety"]["keep_out"]
    discs = [{"center": [40.0 + 3 * k, 30.0], "radius": 0.5} for k in range(9)]
    triangles = [{"vertices": [[40.0 + 3 * k, 20.0], [41.0 + 3 * k, 20.0], [40.5 + 3 * k, 21]]}
                 for k in range(9)]  # fmt: skip
    more_discs = robot.with_updates({"safety.keep_out": [*zone, *discs]})
    many = robot.with_updates({"safety.keep_out": [*zone, *triangles]})
    longer = many.with_updates({"steps": 40, "nominal.arrive_by": [16, 30, 40]})
    one, ten, long_ten = (estimate.look_ahead_seconds(s) for s in (robot, many, longer))
    # The discs are one block (zones.segment_distances), each polygon its own.
    assert estimate.look_ahead_seconds(more_discs) == one
    assert ten == pytest.approx(one * (9 + estimate.DISC_BLOCK_UNITS) / estimate.DISC_BLOCK_UNITS)
    assert long_ten == pytest.approx(ten * (40 * 41) / (20 * 21))
    study = estimate.estimate_study(many, 2, [("taylor", {})]).step_seconds
    assert study - estimate.estimate_study(robot, 2, [("taylor", {})]).step_seconds >= 2 * (
        ten - one
    )
    point_mass = load_scenario(Path(__file__).resolve().parents[2] / "scenarios/keep_out.toml")
    assert estimate.look_ahead_seconds(point_mass) == 0.0


def test_a_window_refusal_advises_a_shorter_horizon(tmp_path, capsys, traps):
    path = _toml(tmp_path, **CASES["window"])
    assert main(["run", path, "--out", str(tmp_path / "out"), "--max-memory", "1"]) == 2
    assert "use a shorter horizon (controller.options.horizon)" in capsys.readouterr().err
    path = _toml(tmp_path, **CASES["nodes"])  # no window: the runs, steps or particles
    assert main(["run", path, "--out", str(tmp_path / "out"), "--max-memory", "1"]) == 2
    assert "; use fewer runs, steps or particles" in capsys.readouterr().err
