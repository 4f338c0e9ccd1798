"""The map's grid and ``locsec bound`` estimated by what they run (issue 24, item 1).

The grid: its memory against what :func:`locsec.output.maps.det_j_grid` allocates (tracemalloc,
on each of the engine's paths: node by node up to 64 nodes, node blocks beyond, the sensor
models' engine), and its terms by nodes and points. The bound: its largest evaluation against
the rows :meth:`BoundMission.evaluate` is really called with, its memory against the traced
peak of :func:`~locsec.studies.bound.mission_bound`, and its terms by starts, budgets, targets,
arrival, steps, nodes and IPOPT."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import traced_peak
from locsec.config.scenario import load_scenario, parse_scenario_data
from locsec.memory import BASE_BYTES
from locsec.output.maps import det_j_grid
from locsec.studies import bound_problem
from locsec.studies.bound import mission_bound
from locsec.studies.bound_estimate import bound_problems, estimate_bound
from locsec.studies.estimate import estimate_study
from locsec.studies.estimate_pictures import (
    FILM_PARTICLE_BYTES,
    PICTURE_BYTES,
    PICTURE_SECONDS,
    estimate_film,
    estimate_grid,
    estimate_picture,
)


def _letter(nodes: int = 3, **updates):
    scenario = load_scenario("letter")
    if nodes != 3:
        rng = np.random.default_rng(nodes)
        points = rng.uniform(-2.0, 14.0, (nodes, 2)).tolist()
        updates |= {"network.nodes": points, "network.sigma": [1.0] * nodes}
    return scenario.with_updates(updates) if updates else scenario


def _bearing(nodes: int):
    data = load_scenario("letter").data()
    rng = np.random.default_rng(nodes)
    table = [
        {"position": p, "kind": "bearing", "sigma": 0.1}
        for p in rng.uniform(-2.0, 14.0, (nodes, 2)).tolist()
    ]
    data["network"] = {"node": table}
    return parse_scenario_data(data)


# -- the grid ------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "scenario, resolution",
    [
        ("range 3", 200),  # node by node
        ("range 40", 200),
        ("range 100", 100),  # one block of 100 nodes
        ("range 300", 60),  # blocks of 256 nodes
        ("bearing 3", 150),  # the sensor models' engine
        ("bearing 40", 150),
    ],
)
def test_grid_memory_is_what_the_engine_allocates(scenario, resolution):
    kind, count = scenario.split()
    sc = _letter(int(count)) if kind == "range" else _bearing(int(count))
    network = sc.build_network()
    box = (-1.0, 13.0, -1.0, 13.0)  # square: resolution^2 points
    peak = traced_peak(lambda: det_j_grid(network, box, resolution))
    est = estimate_grid(resolution**2, network.n_nodes, "map", network.plain)
    assert 1 / 3 <= (est.memory - BASE_BYTES) / peak <= 3, (est.memory - BASE_BYTES, peak)


def test_grid_terms_follow_the_engine():
    def grid(points, nodes, plain=True):
        return estimate_grid(points, nodes, "map", plain)

    # Node by node (up to 64 nodes from 2048 points): the memory does not grow with nodes.
    assert grid(10**6, 64).memory == grid(10**6, 3).memory
    # Beyond: a block's nodes per point, up to the 256 of a block.
    block = grid(10**6, 65).memory - grid(10**6, 64).memory
    assert block >= 10**6 * 65 * 50
    assert grid(10**6, 256).memory == grid(10**6, 1000).memory > grid(10**6, 255).memory
    # Few points run on the broadcast path too.
    assert grid(1000, 30).memory > grid(1000, 3).memory
    # The sensor models' engine: fixed blocks, whatever the nodes.
    assert grid(10**6, 1000, False).memory == grid(10**6, 3, False).memory
    # Time: per point, and per point and node, on every path.
    for nodes, plain in ((30, True), (300, True), (300, False)):
        a, b = grid(10**5, nodes, plain).step_seconds, grid(4 * 10**5, nodes, plain).step_seconds
        assert b == pytest.approx(4 * a)
        assert grid(10**5, 2 * nodes, plain).step_seconds > a
    assert grid(10**5, 300).step_seconds > grid(10**5, 300, False).step_seconds  # page faults


def test_picture_counts_the_grid_and_its_figure():
    small = estimate_picture(_letter(), "map", 20, 200, 200, "map letter")
    large = estimate_picture(_letter(), "map", 20, 200, 1200, "map letter")
    many = estimate_picture(_letter(300), "map", 20, 200, 1200, "map letter")
    assert large.memory > small.memory and large.step_seconds > small.step_seconds
    assert many.memory > 10 * large.memory  # 300 nodes: the node blocks
    assert "1440000 grid points x 300 nodes" in many.what
    assert small.step_seconds > 1.5  # the figure's own time (PICTURE_SECONDS)
    # The parts: the rollout, matplotlib's share of the process and the grid.
    rollout = estimate_study(
        _letter().with_updates({"monte_carlo.runs": 20, "adversary.particles": 200}),
        1,
        [("taylor", {})],
        "map letter",
    )
    grid = estimate_grid(200**2, 3, "map letter")
    assert small.memory == rollout.memory + PICTURE_BYTES + grid.memory - BASE_BYTES
    assert small.step_seconds == pytest.approx(
        rollout.step_seconds + PICTURE_SECONDS + grid.step_seconds
    )


# -- the bound -----------------------------------------------------------------------------------
def test_bound_problems_are_counted():
    assert bound_problems([0.0, 2.5, 10.0], None, ["final", "mean"]) == 4  # 0: the nominal
    assert bound_problems([2.5, 10.0, 10.0], 1.0, ["final"]) == 4
    assert bound_problems([0.0], None, ["final", "mean"]) == 0


@pytest.mark.parametrize("steps, starts", [(12, 4), (16, 8)])
def test_bound_estimate_is_what_the_solver_evaluates(steps, starts, monkeypatch):
    """The largest evaluation (the Hessian's paths) and the traced peak within 3x of the
    estimate; the paths per call no more than the estimate's."""
    scenario = _letter(steps=steps)
    rows = []
    evaluate = bound_problem.BoundMission.evaluate

    def counted(self, offsets, target):
        rows.append(offsets.shape[0])
        return evaluate(self, offsets, target)

    monkeypatch.setattr(bound_problem.BoundMission, "evaluate", counted)
    est = estimate_bound(scenario, [10.0], None, ["final"], starts, figures=False)
    peak = traced_peak(lambda: mission_bound(scenario, [10.0], targets=["final"], starts=starts))
    paths = (starts + 1 + 3) * (2 * (steps - 1) + 1)  # R (2n + 1), R = swept + warm
    assert f"{paths} paths per Hessian" in est.what
    assert paths / 3 <= max(rows) <= paths
    assert 1 / 3 <= (est.memory - BASE_BYTES) / peak <= 3, (est.memory - BASE_BYTES, peak)


def test_bound_terms_grow_as_modelled():
    sc = _letter()

    def est(scenario=sc, deviations=(10.0,), arrive=None, targets=("final",), starts=0, **kw):
        return estimate_bound(scenario, deviations, arrive, targets, starts, figures=False, **kw)

    one = est()
    fixed = est(deviations=(0.0,)).step_seconds  # no problem: the command's fixed cost
    work = one.step_seconds - fixed
    assert work > 0
    # Problems: budgets, targets and arrival multiply the work; the memory is one problem's.
    assert est(deviations=(2.5, 10.0, 30.0)).step_seconds - fixed == pytest.approx(3 * work)
    assert est(targets=("final", "mean")).step_seconds - fixed == pytest.approx(2 * work)
    assert est(arrive=1.0).step_seconds - fixed == pytest.approx(2 * work)
    assert est(deviations=(2.5, 10.0, 30.0)).memory == one.memory
    # Starts: more sweeps and more rows per Hessian.
    assert est(starts=8).step_seconds - fixed > 5 * work  # 9 sweeps instead of 1
    assert est(starts=100).memory > est(starts=8).memory > one.memory
    # Steps: the Hessian's paths (2n + 1) times the steps of each.
    long = est(scenario=_letter(steps=40))
    assert long.step_seconds - fixed > 16 * work
    assert long.memory - BASE_BYTES > 10 * (one.memory - BASE_BYTES)
    # Nodes: the sweep's candidates and the per-node terms.
    many = est(scenario=_letter(300))
    assert many.memory - BASE_BYTES > 50 * (one.memory - BASE_BYTES)
    assert many.step_seconds - fixed > 5 * work
    # IPOPT: a solve per start and one more, per problem.
    assert est(ipopt=True).step_seconds > one.step_seconds
    assert est(ipopt=True).memory == one.memory
    figures = estimate_bound(sc, (10.0,), None, ("final",), 0, figures=True)
    assert figures.step_seconds > one.step_seconds


def test_film_terms_follow_frames_and_pixels():
    """Frames are streamed: their time grows with frames times pixels, their memory only by the
    particles kept per step."""
    base = estimate_film(20, 100, 616_000, "animate")
    assert estimate_film(80, 100, 616_000, "animate").step_seconds == pytest.approx(
        81 / 21 * base.step_seconds
    )
    assert estimate_film(20, 100, 2 * 616_000, "animate").step_seconds == pytest.approx(
        2 * base.step_seconds
    )
    grown = estimate_film(2000, 100, 616_000, "animate").memory - base.memory
    assert grown == 1980 * 100 * FILM_PARTICLE_BYTES


@pytest.mark.parametrize("nodes, resolution", [(300, 2000), (100, 1500)])
def test_map_10x_beyond_max_memory_is_refused_before_computing(
    nodes, resolution, tmp_path, capsys, monkeypatch
):
    """The grid driver: exit code 2, one line with the estimate, nothing computed (traps), in
    under 10 s (the issue's promise)."""
    import re
    import time

    import locsec.output.maps as maps
    from locsec.cli import main

    def trap(*args, **kwargs):
        raise AssertionError("computed before the estimate refused the request")

    monkeypatch.setattr(maps, "det_j_grid", trap)
    monkeypatch.setattr(maps, "controller_rollout", trap)
    points = [[float(k % 20), float(3 + k // 20)] for k in range(nodes)]
    out = tmp_path / "m.png"
    argv = ["map", "letter", "--out", str(out), "--resolution", str(resolution)]
    argv += ["--set", f"network.nodes={points}", "--set", f"network.sigma={[1.0] * nodes}"]
    tic = time.perf_counter()
    code = main([*argv, "--max-memory", "1"])
    seconds = time.perf_counter() - tic
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1, err
    found = re.search(
        rf"{resolution**2} grid points x {nodes} nodes.* needs about ([0-9.]+) GiB", err
    )
    assert found, err
    assert float(found.group(1)) >= 10, err
    assert "use a lower --resolution" in err
    assert not out.exists()
    assert seconds < 10
