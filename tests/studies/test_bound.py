"""locsec bound: the open-loop optimum of the adversary's posterior bound over the mission.

Checked against independent computations: finite differences of the recursion (the adjoint
gradient), position_pcrb along an independently rolled-out nominal path (budget 0), the
constraints and the dynamics (the answer's deltas rolled out again), a KKT residual that is
large away from optima, IPOPT from the same starts, and a brute-force grid on a 3-step mission.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from locsec.cli import main
from locsec.config.scenario import letter_scenario, load_scenario
from locsec.control.optimal import DEFAULT_NODE_CLEARANCE
from locsec.core.information import position_pcrb, position_pcrb_gradient
from locsec.errors import ValidationError
from locsec.studies import MissionBound, mission_bound
from locsec.studies.bound import KKT_TOL
from locsec.studies.bound_problem import BoundProblem, build_mission, target_value
from locsec.studies.bound_solve import Polar, sweep

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = {
    "letter": letter_scenario,
    "bearing": lambda: load_scenario(ROOT / "scenarios" / "bearing.toml"),
    "rss": lambda: load_scenario(ROOT / "scenarios" / "rss.toml"),
}


def _rolled_out(scenario, deltas=None) -> np.ndarray:
    """Positions (T+1, 2) of eq. (2) from the start, nominal inputs plus ``deltas``, by
    stepping the plant's dynamics with its policy (independently of the bound's code)."""
    plant = scenario.build_plant()
    x = scenario.build_start()[None]
    nominal = [x[0]]
    for t in range(plant.steps):
        x = plant.dynamics.step(x, plant.policy(t, x))
        nominal.append(x[0])
    nominal = np.array(nominal)
    if deltas is None:
        return nominal[:, :2]
    u = nominal[1:, 2:] - nominal[:-1, 2:]  # the nominal inputs (v_{t+1} = v_t + u_t)
    x = scenario.build_start()
    path = [x[:2]]
    for t in range(plant.steps):
        x = plant.dynamics.step(x, u[t] + deltas[t])
        path.append(x[:2])
    return np.array(path)


@pytest.fixture(scope="module")
def letter_bound() -> MissionBound:
    """The letter's frontier at a few budgets, with and without arrival within 1 m, with IPOPT
    from the same starts when CasADi is there. At 2 m the optimum touches a node's clearance
    (0.25 m): the augmented Lagrangian is at work."""
    try:
        import casadi  # noqa: F401

        ipopt = True
    except ImportError:  # pragma: no cover - the test extra has it
        ipopt = False
    return mission_bound(letter_scenario(), [0.0, 2.0, 5.0, 16.0], arrive_within=1.0, ipopt=ipopt)


# -- the adjoint gradient ----------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(SCENARIOS))
@pytest.mark.parametrize("weights", ["final", "mean", "random"])
@pytest.mark.parametrize("squared", [False, True])
def test_adjoint_gradient_matches_finite_differences(name, weights, squared):
    scenario = SCENARIOS[name]()
    plant = scenario.build_plant()
    rng = np.random.default_rng(3)
    nominal = _rolled_out(scenario)
    pos = nominal[None] + rng.normal(scale=2.0, size=(2, *nominal.shape))
    t1 = nominal.shape[0]
    w = {
        "final": np.eye(t1)[-1][None].repeat(2, 0),
        "mean": np.r_[0.0, np.full(t1 - 1, 1.0 / (t1 - 1))][None].repeat(2, 0),
        "random": rng.uniform(-1.0, 1.0, (2, t1)),
    }[weights]
    std = scenario.adversary.prior_std
    values, grad = position_pcrb_gradient(
        pos, plant.network, plant.dynamics, w, std, squared=squared
    )
    pcrb = position_pcrb(pos, plant.network, plant.dynamics, std)
    np.testing.assert_allclose(values, pcrb**2 if squared else pcrb, rtol=1e-13)

    def phi(p):
        v = position_pcrb(p, plant.network, plant.dynamics, std)
        return np.sum(w * (v**2 if squared else v), axis=1)

    h = 1e-6
    numeric = np.zeros_like(grad)
    for t in range(t1):
        for e in range(2):
            step = np.zeros_like(pos)
            step[:, t, e] = h
            numeric[:, t, e] = (phi(pos + step) - phi(pos - step)) / (2 * h)
    np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-8)
    assert np.all(grad[:, 0] == 0.0)  # no measurement at t = 0


@pytest.mark.parametrize("target", ["final", "mean"])
@pytest.mark.parametrize("arrive", [None, 1.0])
def test_scaled_and_polar_objectives_match_finite_differences(target, arrive):
    """The solver's objective in the scaled offsets and in polar coordinates (with the
    clearance's augmented-Lagrangian terms switched on) against central differences."""
    scenario = letter_scenario()
    mission = build_mission(scenario, DEFAULT_NODE_CLEARANCE)
    steps = mission.steps
    radii = np.full(steps - 1, 6.0)
    if arrive is not None:
        radii[-1] = arrive
    ref = float(target_value(mission.bounds(np.zeros((1, steps - 1, 2)))[0], target))
    problem = BoundProblem(mission, target, radii, 6.0, ref)
    rng = np.random.default_rng(5)
    z = rng.uniform(-0.5, 0.5, 2 * problem.free.sum()) * np.repeat(radii / 6.0, 2)
    f, g = problem.objective(z)
    numeric = np.array(
        [
            (problem.objective(z + 1e-6 * e)[0] - problem.objective(z - 1e-6 * e)[0]) / 2e-6
            for e in np.eye(z.size)
        ]
    )
    np.testing.assert_allclose(g, numeric, rtol=1e-6, atol=1e-9)
    assert f == pytest.approx(-problem.value(z[None])[0] / ref, rel=1e-14)
    # Polar coordinates, a point 0.1 m inside a node's clearance and a multiplier on it.
    polar = Polar(problem)
    zz = z.reshape(-1, 2).copy()
    node = mission.network.nodes[0]
    zz[3] = (node + np.array([0.1, 0.05]) - mission.nominal[5]) / 6.0  # p_5 near node (5, 3)
    x = polar.from_cartesian(zz.reshape(1, -1))
    assert polar.clearance(polar.to_cartesian(x)).max() > 0.1  # the penalty is on
    polar.multipliers = rng.uniform(0.0, 1.0, (1, polar.n_clearance))
    polar.penalty = 10.0
    rows = np.zeros(1, dtype=np.intp)
    _, gx = polar.fun(x, rows)
    numeric = np.array(
        [
            (polar.fun(x + 1e-6 * e, rows)[0] - polar.fun(x - 1e-6 * e, rows)[0])[0] / 2e-6
            for e in np.eye(x.shape[1])
        ]
    )
    np.testing.assert_allclose(gx[0], numeric, rtol=1e-6, atol=1e-8)


# -- the answers ---------------------------------------------------------------------------
def test_budget_zero_is_the_nominal_bound(letter_bound):
    scenario = letter_scenario()
    plant = scenario.build_plant()
    nominal = _rolled_out(scenario)
    pcrb = position_pcrb(nominal, plant.network, plant.dynamics, scenario.adversary.prior_std)
    np.testing.assert_array_equal(letter_bound.nominal_path, nominal)
    assert letter_bound.nominal_final == pcrb[-1]
    assert letter_bound.nominal_mean == pytest.approx(pcrb[1:].mean(), rel=1e-15)
    for arrive in (False, True):
        for target in ("final", "mean"):
            zero = letter_bound.frontier(target, arrive)[0]
            assert zero.deviation == 0.0 and zero.ratio == 1.0 and zero.effort == 0.0
            np.testing.assert_array_equal(zero.path, nominal)
            assert zero.final_bound == pcrb[-1]


def test_constraints_hold_and_the_path_is_the_deltas_path(letter_bound):
    scenario = letter_scenario()
    nodes = scenario.build_network().nodes
    nominal = _rolled_out(scenario)
    touching = [
        p
        for p in letter_bound.points
        if abs(np.linalg.norm(p.path[2:, None] - nodes, axis=-1).min() - DEFAULT_NODE_CLEARANCE)
        < 1e-6
    ]
    assert touching and all(p.deviation == 2.0 for p in touching)
    for p in letter_bound.points:
        offsets = np.linalg.norm(p.path - nominal, axis=1)
        assert offsets.max() <= p.deviation + 1e-7
        assert p.max_deviation == pytest.approx(offsets.max(), abs=1e-12)
        assert p.final_offset == pytest.approx(offsets[-1], abs=1e-12)
        if p.arrive_within is not None:
            assert offsets[-1] <= p.arrive_within + 1e-7
        clearance = np.linalg.norm(p.path[2:, None] - nodes, axis=-1).min()
        assert clearance >= DEFAULT_NODE_CLEARANCE - 1e-7
        np.testing.assert_allclose(_rolled_out(scenario, p.deltas), p.path, atol=1e-9)
        assert np.all(p.deltas[-1] == 0.0)
        assert p.effort == pytest.approx(np.sum(p.deltas**2), rel=1e-12)
        measured = position_pcrb(
            p.path, scenario.build_network(), scenario.build_plant().dynamics, [1, 1, 0.1, 0.1]
        )
        assert p.final_bound == pytest.approx(measured[-1], rel=1e-12)
        assert p.mean_bound == pytest.approx(measured[1:].mean(), rel=1e-12)
        assert p.bound == (p.final_bound if p.target == "final" else p.mean_bound)


def test_converged_with_a_small_kkt_residual_that_is_large_elsewhere(letter_bound):
    assert letter_bound.converged
    for p in letter_bound.points:
        assert p.converged and p.kkt_residual <= KKT_TOL
    # The measure is not small everywhere: at the nominal path (z = 0) and at a point on the
    # budget's circles that is no optimum it is far above the tolerance.
    mission = build_mission(letter_scenario(), DEFAULT_NODE_CLEARANCE)
    radii = np.full(mission.steps - 1, 5.0)
    ref = float(target_value(mission.bounds(np.zeros((1, mission.steps - 1, 2)))[0], "final"))
    problem = BoundProblem(mission, "final", radii, 5.0, ref)
    assert problem.kkt_residual(np.zeros(2 * radii.size)) > 1e-2
    assert problem.kkt_residual(np.tile([1.0, 0.0], radii.size)) > 1e-3


def test_no_better_than_ipopt_from_the_same_starts(letter_bound):
    if not letter_bound.ipopt:
        pytest.skip("CasADi is not installed")
    for p in letter_bound.points:
        if p.deviation == 0.0:
            continue
        assert p.ipopt_bound is not None and p.ipopt_bound <= p.bound * (1 + 1e-8)
        assert p.ipopt_at_optimum == pytest.approx(p.ratio, rel=1e-8)  # IPOPT stays there
    assert letter_bound.ipopt_agreement() < 0.05
    assert letter_bound.ipopt_confirmation() < 1e-8


def test_monotone_in_the_budget_and_no_frontier_below_another_problems_path():
    """On the bearing network the optimum with arrival at 2 m lies in a basin the problem
    without arrival does not reach from its own starts (1.36 against 1.45 without the re-solve
    pass); on the RSS network at 3 m the mean-optimal path has a higher final bound than the
    final target's own local optimum (1.60 against 1.57)."""
    result = mission_bound(
        SCENARIOS["bearing"](), [0.0, 1.0, 2.0, 2.5], arrive_within=1.0, targets=["final"]
    )
    free = result.frontier("final", arrive=False)
    arrive = result.frontier("final", arrive=True)
    for frontier in (free, arrive):
        ratios = [p.ratio for p in frontier]
        assert ratios == sorted(ratios)
    for a, b in zip(free, arrive, strict=True):
        assert a.ratio >= b.ratio * (1 - 1e-12)
    result = mission_bound(SCENARIOS["rss"](), [3.0])
    (final,) = result.frontier("final")
    (mean,) = result.frontier("mean")
    assert final.ratio >= mean.final_ratio * (1 - 1e-12)
    assert mean.ratio >= final.mean_ratio * (1 - 1e-12)


def test_brute_force_grid_on_a_three_step_mission():
    """T = 3: the offsets of p_2 and p_3 on a polar grid of both discs; nothing on the grid
    beats the optimum, and the best grid point is within the grid's resolution of it."""
    scenario = letter_scenario().with_updates(
        {"steps": 3, "nominal.schedule": [{"start": 0, "u": [0.5, 0.5]}]}
    )
    d = 3.0
    result = mission_bound(scenario, [d], arrive_within=1.0)
    mission = build_mission(scenario, DEFAULT_NODE_CLEARANCE)
    radii = np.linspace(0.0, 1.0, 9)
    angles = np.linspace(0.0, 2 * np.pi, 32, endpoint=False)
    ring = np.concatenate(
        [
            [[0.0, 0.0]],
            (radii[1:, None, None] * np.stack([np.cos(angles), np.sin(angles)], -1)).reshape(-1, 2),
        ]
    )
    for arrive in (False, True):
        r3 = 1.0 if arrive else d
        grid = np.stack(
            [np.repeat(d * ring, len(ring), 0), np.tile(r3 * ring, (len(ring), 1))], axis=1
        )  # (K, 2 steps, 2)
        p = mission.positions(grid)
        keep = (np.linalg.norm(p[:, 2:, None] - mission.network.nodes, axis=-1) >= 0.25).all(
            axis=(1, 2)
        )
        bounds = mission.bounds(grid[keep])
        for target in ("final", "mean"):
            (point,) = [q for q in result.frontier(target, arrive) if q.deviation == d]
            values = target_value(bounds, target)
            assert values.max() <= point.bound * (1 + 1e-12)
            assert values.max() >= point.bound * (1 - 0.02)


# -- arguments, files and figures -----------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"deviations": [1.0, float("nan")]}, "deviations[1]"),
        ({"deviations": [-1.0]}, "deviations[0]"),
        ({"deviations": []}, "deviations"),
        ({"arrive_within": float("inf")}, "arrive_within"),
        ({"targets": ["final", "median"]}, "targets[1]"),
        ({"starts": -1}, "starts"),
        ({"seed": 1.5}, "seed"),
        ({"node_clearance": -0.1}, "node_clearance"),
        ({"ipopt": "yes"}, "ipopt"),
    ],
)
def test_bad_arguments_name_the_field(kwargs, field):
    with pytest.raises(ValidationError) as err:
        mission_bound(letter_scenario(), **({"deviations": [0.0]} | kwargs))
    assert err.value.field == field


def test_the_sweep_moves_a_start_out_of_the_clearance_and_keeps_it():
    """The global step-by-step search: from the nominal path, which comes within 3 m of the
    nodes at t = 4, 5 and 7, a 3 m budget and a 3 m clearance, it ends outside every node's
    clearance and better than where it started among the paths that keep it."""
    mission = build_mission(letter_scenario(), 3.0)
    radii = np.full(mission.steps - 1, 3.0)
    ref = float(target_value(mission.bounds(np.zeros((1, mission.steps - 1, 2)))[0], "final"))
    problem = BoundProblem(mission, "final", radii, 3.0, ref)
    z0 = np.zeros(2 * radii.size)
    assert problem.shortfall(z0[None])[0] > 1.0
    z = sweep(problem, z0)
    assert problem.shortfall(z[None])[0] == 0.0 and problem.violation(z) == 0.0
    again = sweep(problem, z)  # from a point that keeps it: never worse, never inside
    assert problem.shortfall(again[None])[0] == 0.0
    assert problem.value(again[None])[0] >= problem.value(z[None])[0]


def test_a_clearance_no_path_keeps_is_refused_with_the_step():
    with pytest.raises(ValidationError) as err:
        mission_bound(letter_scenario(), [2.0], node_clearance=3.0)
    assert err.value.field == "node_clearance"
    assert "at t = 7" in str(err.value) and "0.707 m from node 2" in str(err.value)
    # Nominal positions inside the clearance are moved out when the budget allows it.
    result = mission_bound(letter_scenario(), [3.0], node_clearance=3.0, targets=["final"])
    nodes = letter_scenario().build_network().nodes
    (point,) = result.points
    assert np.linalg.norm(point.path[2:, None] - nodes, axis=-1).min() >= 3.0 - 1e-7
    assert point.converged


@pytest.mark.parametrize(
    ("name", "field"),
    [
        ("keep_out.toml", "safety.keep_out"),
        ("unicycle.toml", "dynamics.kind"),
        ("uncertain_nodes.toml", "network"),
    ],
)
def test_scenarios_it_does_not_bound_are_refused_by_field(name, field):
    with pytest.raises(ValidationError) as err:
        mission_bound(load_scenario(ROOT / "scenarios" / name), [0.0, 1.0])
    assert err.value.field.startswith(field)
    if name == "keep_out.toml":  # its one disc, counted in words
        assert err.value.value == "1 zone"


def test_cli_writes_the_files_the_same_for_the_same_seed(tmp_path, capsys):
    outs = [tmp_path / "a", tmp_path / "b"]
    for k, out in enumerate(outs):
        argv = ["bound", "letter", "--deviations", "0,4", "--arrive-within", "1.5"]
        argv += ["--targets", "final", "--starts", "1", "--out", str(out)]
        assert main(argv + (["--no-figures"] if k else [])) == 0, capsys.readouterr().err
    names = {p.name for p in outs[0].iterdir()}
    assert names == {"bound.json", "bound.png", "bound.pdf", "timing.json", "manifest.json"}
    assert {p.name for p in outs[1].iterdir()} == names - {"bound.png", "bound.pdf"}
    data = json.loads((outs[0] / "bound.json").read_text())
    assert data["arrive_within"] == 1.5 and data["targets"] == ["final"]
    assert len(data["points"]) == 4 and data["converged"] is True
    assert "wall_seconds" not in data and data["scenario_file"]["name"] == "letter"
    assert (outs[0] / "bound.json").read_bytes() == (outs[1] / "bound.json").read_bytes()
    out = capsys.readouterr().out
    assert "final R=1.5" in out and "wrote" in out


@pytest.mark.parametrize(
    ("argv", "names"),
    [
        (["--deviations", "-1"], "--deviations[0] = '-1': must be in [0, 1e+06]"),
        (["--deviations", "0,nan"], "--deviations[1] = 'nan'"),
        (["--deviations", "1,x"], "--deviations[1] = 'x': not a number"),
        (["--arrive-within", "-1"], "--arrive-within = '-1': must be in [0, 1e+06]"),
        (["--arrive-within", "inf"], "--arrive-within = 'inf'"),
        (["--targets", "final,median"], "--targets[1] = 'median': must be one of final, mean"),
        (["--starts", "-1"], "--starts = '-1'"),
        (["--deviations", "0", "KEEP_OUT"], "safety.keep_out"),
        (["/no/such/file.toml"], "no such scenario file"),
    ],
)
def test_cli_bad_input_one_line_exit_2(argv, names, capsys, tmp_path):
    if "KEEP_OUT" in argv:
        argv = [str(ROOT / "scenarios" / "keep_out.toml"), *argv[:-1]]
    elif not argv[0].endswith(".toml"):
        argv = ["letter", *argv]
    assert main(["bound", *argv, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("locsec: error: ") and err.count("\n") == 1
    assert names in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_draw_bound_frontier_from_the_result_and_its_json(letter_bound):
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    from locsec.output.plotting import bound_figure, draw_bound_frontier

    data = json.loads(json.dumps(letter_bound.to_json()))
    for source in (letter_bound, data):
        fig, ax = plt.subplots()
        ax.plot([3.0], [1.1], "o")  # a closed-loop point drawn first
        line = draw_bound_frontier(ax, source, "final", arrive=True)
        expected = [p.ratio for p in letter_bound.frontier("final", arrive=True)]
        np.testing.assert_allclose(line.get_ydata(), expected)
        np.testing.assert_allclose(line.get_xdata(), letter_bound.deviations)
        shades = [c for c in ax.collections if isinstance(c, PolyCollection)]
        assert len(shades) == 1 and "beyond reach" in shades[0].get_label()
        assert ax.get_ylim()[1] < 10.0  # the shade does not widen the axes
        plt.close(fig)
    fig = bound_figure(letter_bound)
    assert len(fig.axes) == 2
    plt.close(fig)
    with pytest.raises(ValueError):
        draw_bound_frontier(plt.gca(), {**data, "arrive_within": None}, arrive=True)
