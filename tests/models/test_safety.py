"""Safety constraints (keep-out zones, speed and input limits) as HO-CBF rows of the QP."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from locsec.config.scenario import load_scenario, parse_scenario
from locsec.core.qp import row_violation, solve_p2, solve_qp
from locsec.errors import ValidationError
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.safety import Safety
from locsec.models.zones import Disc, Polygon

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
PENTAGON = np.array([[0.0, 0.0], [2.0, -0.5], [3.0, 1.0], [1.5, 2.5], [-0.5, 1.5]])


def brute_signed_distance(vertices, p, per_edge=4000):
    """Distance to a dense sampling of the boundary, negative inside (half-plane test)."""
    t = np.linspace(0.0, 1.0, per_edge, endpoint=False)
    nxt = np.roll(vertices, -1, axis=0)
    boundary = (vertices[:, None] + t[None, :, None] * (nxt - vertices)[:, None]).reshape(-1, 2)
    dist = np.min(np.linalg.norm(p[:, None] - boundary[None], axis=2), axis=1)
    edge = nxt - vertices
    cross = edge[:, 0] * (p[:, None, 1] - vertices[:, 1]) - edge[:, 1] * (
        p[:, None, 0] - vertices[:, 0]
    )
    inside = np.all(cross >= 0, axis=1)  # counter-clockwise vertices
    return np.where(inside, -dist, dist)


def test_polygon_signed_distance_against_brute_force(rng):
    poly = Polygon(PENTAGON)
    p = rng.uniform(-2.0, 4.0, (400, 2))
    np.testing.assert_allclose(
        poly.signed_distance(p), brute_signed_distance(PENTAGON, p), atol=2e-3
    )
    # Either orientation is the same polygon.
    np.testing.assert_array_equal(
        Polygon(PENTAGON[::-1]).signed_distance(p), poly.signed_distance(p)
    )


def test_disc_signed_distance_is_closed_form(rng):
    p = rng.uniform(-5.0, 5.0, (100, 2))
    disc = Disc((1.0, -2.0), 0.7)
    np.testing.assert_allclose(
        disc.signed_distance(p), np.linalg.norm(p - [1.0, -2.0], axis=1) - 0.7, rtol=1e-14
    )


@pytest.mark.parametrize("zone", [Disc((1.0, -2.0), 0.7), Polygon(PENTAGON)])
def test_barrier_derivatives_against_finite_differences(zone, rng):
    safety = Safety((zone,), margin=0.05)
    p = rng.uniform(-3.0, 4.0, (300, 2))
    h, grad, hess = safety.barrier_derivatives(p)
    np.testing.assert_allclose(h[:, 0], zone.signed_distance(p) - 0.05)
    step = 1e-6
    eye = np.eye(2)
    fd_grad = np.stack(
        [
            (safety.barrier(p + step * e) - safety.barrier(p - step * e))[:, 0] / (2 * step)
            for e in eye
        ],
        axis=1,
    )
    fd_hess = np.stack(
        [
            (
                safety.barrier_derivatives(p + step * e)[1]
                - safety.barrier_derivatives(p - step * e)[1]
            )[:, 0]
            / (2 * step)
            for e in eye
        ],
        axis=2,
    )
    # Away from the kinks (a vertex's region boundary, the medial axis inside a polygon).
    smooth = np.all(np.abs(fd_grad - grad[:, 0]) < 1e-4, axis=1)
    assert smooth.mean() > 0.95
    np.testing.assert_allclose(grad[smooth, 0], fd_grad[smooth], atol=1e-6)
    np.testing.assert_allclose(hess[smooth, 0], fd_hess[smooth], atol=1e-4)
    np.testing.assert_allclose(np.linalg.norm(grad[:, 0], axis=1), 1.0, rtol=1e-12)


def random_states(rng, n, zone_centre, distance=(2.0, 6.0), speed=(0.2, 2.0)):
    """States heading roughly at a zone, and nominal inputs pushing at it."""
    angle = rng.uniform(0, 2 * np.pi, n)
    r = rng.uniform(*distance, n)
    p = zone_centre + r[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    heading = zone_centre - p
    heading /= np.linalg.norm(heading, axis=1, keepdims=True)
    heading += rng.normal(0.0, 0.2, heading.shape)
    v = rng.uniform(*speed, n)[:, None] * heading
    pi = rng.uniform(0.0, 0.5, n)[:, None] * heading
    return np.hstack([p, v]), pi


@pytest.mark.parametrize("zone", [Disc((5.0, 5.0), 1.0), Polygon(PENTAGON + 4.0)])
@pytest.mark.parametrize("dt", [1.0, 0.5])
def test_rows_are_the_linearised_hocbf_condition(zone, dt, rng):
    """b - a . delta equals (h(p^) + dt g . delta - rhs) / dt, with g by finite differences."""
    g1, g2 = 0.3, 0.6
    safety = Safety((zone,), margin=0.2, gains=(g1, g2), segments=False)
    dyn = DoubleIntegrator(dt)
    centre = np.mean(zone.vertices, axis=0) if isinstance(zone, Polygon) else np.array(zone.center)
    x, pi = random_states(rng, 200, centre)
    cons = safety.constraints(x, pi, dyn)
    assert cons.A.shape == (200, 1, 2) and cons.labels == ("keep_out[0]",)

    def h(p):
        return zone.signed_distance(p) - 0.2

    p0, v0 = x[:, :2], x[:, 2:]
    p1 = p0 + dt * v0
    p_hat = p0 + 2 * dt * v0 + dt * pi
    rhs = (2 - g1 - g2) * h(p1) - (1 - g1) * (1 - g2) * h(p0)
    step = 1e-6
    g = np.stack(
        [(h(p_hat + step * e) - h(p_hat - step * e)) / (2 * step) for e in np.eye(2)], axis=1
    )
    delta = rng.normal(0.0, 0.3, (200, 2))
    linear = h(p_hat) + dt * np.einsum("rk,rk->r", g, delta) - rhs
    room = cons.b[:, 0] - np.einsum("rk,rk->r", cons.A[:, 0], delta)
    np.testing.assert_allclose(room * dt, linear, atol=1e-6)
    np.testing.assert_allclose(cons.scale, [dt])


@pytest.mark.parametrize("zone", [Disc((5.0, 5.0), 1.0), Polygon(PENTAGON + 4.0)])
def test_linearisation_is_conservative(zone, rng):
    """A delta on the linear row's boundary meets the exact HO-CBF condition (convexity)."""
    safety = Safety((zone,))
    dyn = DoubleIntegrator()
    x, pi = random_states(rng, 500, np.array([5.0, 5.0]))
    cons = safety.constraints(x, pi, dyn)
    a, b = cons.A[:, 0], cons.b[:, 0]
    # Points of the line a . delta = b, spread along it.
    along = np.stack([-a[:, 1], a[:, 0]], axis=1) * rng.normal(0.0, 1.0, (500, 1))
    delta = b[:, None] * a + along
    p0, v0 = x[:, :2], x[:, 2:]
    p2 = p0 + 2 * v0 + pi + delta
    exact = safety.barrier(p2)[:, 0]
    rhs = safety.hocbf_bound(safety.barrier(p0)[:, 0], safety.barrier(p0 + v0)[:, 0])
    assert np.all(exact >= rhs - 1e-12)


def test_linearisation_error_is_second_order(rng):
    """h(p^ + dt e d) - h(p^) - dt e g . d = dt^2 e^2 |d_perp|^2 / (2 dist) + O(e^3)."""
    disc = Disc((5.0, 5.0), 1.0)
    safety = Safety((disc,), margin=0.0, segments=False)
    dt = 0.5
    dyn = DoubleIntegrator(dt)
    x, pi = random_states(rng, 50, np.array([5.0, 5.0]), distance=(4.0, 6.0), speed=(0.1, 0.3))
    cons = safety.constraints(x, pi, dyn)
    g = -cons.A[:, 0]
    p_hat = x[:, :2] + 2 * dt * x[:, 2:] + dt * pi
    d = rng.normal(size=(50, 2))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    dist = np.linalg.norm(p_hat - disc.center, axis=1)
    perp = d - np.einsum("rk,rk->r", d, g)[:, None] * g
    curvature = dt**2 * np.sum(perp * perp, axis=1) / (2 * dist)
    for eps in (1e-1, 1e-2, 1e-3):
        error = (
            safety.barrier(p_hat + dt * eps * d)[:, 0]
            - safety.barrier(p_hat)[:, 0]
            - dt * eps * np.einsum("rk,rk->r", g, d)
        )
        assert np.all(error >= -1e-15)
        np.testing.assert_allclose(error / eps**2, curvature, rtol=3 * eps, atol=1e-9)


def closed_loop(safety, x, pi_of, steps, dyn, target=None, d_max=np.inf):
    """Noise-free rollout with the constrained P2: delta = projection of ``target`` (0: the
    smallest change that keeps the constraints). Returns the positions and the flags."""
    positions = [x[:, :2]]
    infeasible = np.zeros(x.shape[0], bool)
    speeds, inputs = [], []
    for _ in range(steps):
        pi = pi_of(x)
        cons = safety.constraints(x, pi, dyn, d_max)
        c = np.zeros_like(pi) if target is None else target(x)
        res = solve_qp(c, cons.A, cons.b, cons.lower, cons.upper)
        infeasible |= res.infeasible | cons.conflict
        u = pi + res.delta
        x = dyn.step(x, u)
        positions.append(x[:, :2])
        speeds.append(np.linalg.norm(x[:, 2:], axis=1))
        inputs.append(u)
    return np.stack(positions, axis=1), infeasible, np.stack(speeds, 1), np.stack(inputs, 1)


@pytest.mark.parametrize(
    ("zone", "gains"),
    [
        (Disc((5.0, 5.0), 1.0), (0.5, 0.5)),
        (Disc((5.0, 5.0), 1.0), (1.0, 0.2)),
        (Polygon(PENTAGON + 4.0), (0.5, 0.5)),
    ],
)
def test_hocbf_keeps_a_double_integrator_out(zone, gains, rng):
    safety = Safety((zone,), margin=0.0, gains=gains)
    dyn = DoubleIntegrator(1.0, 0.0)
    centre = np.array([5.0, 5.0])
    x, push = random_states(rng, 2000, centre, distance=(2.5, 8.0), speed=(0.1, 1.5))
    h0 = safety.barrier(x[:, :2])[:, 0]
    h1 = safety.barrier(x[:, :2] + x[:, 2:])[:, 0]
    ok = (h0 >= 0) & (h1 - (1 - gains[0]) * h0 >= 0)  # the theorem's starting conditions
    x, push = x[ok], push[ok]
    assert len(x) > 1000

    def pi_of(state):  # keep pushing at the zone's centre, and the secrecy target too
        return push

    def target(state):
        toward = centre - state[:, :2]
        return 0.5 * toward / np.linalg.norm(toward, axis=1, keepdims=True)

    pos, infeasible, _, _ = closed_loop(safety, x, pi_of, 25, dyn, target)
    assert not infeasible.any()
    h = safety.barrier(pos)[..., 0]
    assert h.min() >= -1e-9
    # Without the constraint most of these runs enter the zone.
    xs = x.copy()
    entered = np.zeros(len(x), bool)
    for _ in range(25):
        xs = dyn.step(xs, pi_of(xs) + target(xs))
        entered |= zone.signed_distance(xs[:, :2]) < 0
    assert entered.mean() > 0.5


def test_default_gains_brake_a_quarter_of_the_speed_per_step():
    """Head-on towards a wall at speed s, coasting: the HO-CBF asks at most s/4 per step."""
    wall = Polygon(np.array([[0.0, -1e3], [10.0, -1e3], [10.0, 1e3], [0.0, 1e3]]))
    safety = Safety((wall,), margin=0.0)
    dyn = DoubleIntegrator(1.0, 0.0)
    speed = np.array([0.5, 1.0, 2.0, 4.0])
    x = np.stack([-40.0 * speed, 0 * speed, speed, 0 * speed], axis=1)
    pos, infeasible, _, inputs = closed_loop(safety, x, lambda s: np.zeros((len(s), 2)), 60, dyn)
    assert not infeasible.any() and safety.barrier(pos).max() > 0
    assert pos[..., 0].max() <= 1e-9
    np.testing.assert_allclose(np.abs(inputs[..., 0]).max(axis=1) / speed, 0.25, rtol=1e-3)


def test_speed_and_input_limits_hold():
    rng = np.random.default_rng(4)
    safety = Safety(speed_max=2.0, u_max=1.5, sides=16)
    x = np.hstack([rng.normal(0, 1, (500, 2)), rng.normal(0, 1.0, (500, 2))])
    pi = rng.normal(0, 0.7, (500, 2))
    cons = safety.constraints(x, pi, DoubleIntegrator(), d_max=1.0)
    res = solve_p2(rng.normal(0, 4, (500, 2)), 1.0, cons.A, cons.b, 1.0, cons.lower, cons.upper)
    ok = ~(res.infeasible | cons.conflict)
    assert ok.mean() > 0.9
    u = pi + res.delta
    speed = np.linalg.norm(x[:, 2:] + u, axis=1)
    assert np.all(speed[ok] <= 2.0 * (1 + 1e-9))
    assert np.all(np.abs(u[ok]) <= 1.5 + 1e-12) and np.all(np.abs(res.delta) <= 1.0)
    # The inscribed 16-gon allows at least cos(pi/16) of the limit in every direction.
    assert safety.polygon_factor == pytest.approx(np.cos(np.pi / 16))
    # The 2-norm input limit, through the same polygon.
    round_ = Safety(u_max=1.5, u_norm="2", sides=16)
    cons = round_.constraints(x, pi, DoubleIntegrator())
    res = solve_qp(rng.normal(0, 4, (500, 2)), cons.A, cons.b, cons.lower, cons.upper)
    assert not res.infeasible.any() and not cons.conflict.any()
    assert np.all(np.linalg.norm(pi + res.delta, axis=1) <= 1.5 * (1 + 1e-9))


def test_infeasible_moments_are_flagged_with_their_slack():
    # Moving at 3 m/s with a 1 m/s speed limit and |u_i| <= 1: v_{t+1} can only reach 2 m/s.
    safety = Safety(speed_max=1.0, u_max=1.0, sides=4)
    x = np.array([[0.0, 0.0, 3.0, 0.0]])
    pi = np.zeros((1, 2))
    cons = safety.constraints(x, pi, DoubleIntegrator())
    res = solve_qp(np.zeros((1, 2)), cons.A, cons.b, cons.lower, cons.upper)
    assert res.infeasible[0]
    np.testing.assert_allclose(res.delta, [[-1.0, 0.0]], atol=1e-9)
    # The square's side is at cos(pi/4) * 1: the speed row misses by 2 - 0.7071.
    np.testing.assert_allclose(res.slack, [2.0 - np.cos(np.pi / 4)], rtol=1e-9)
    violation = row_violation(res.delta, cons.A, cons.b) * cons.scale
    assert violation.max() == pytest.approx(res.slack[0])
    # The nominal beyond u_max + D: the input limit wins, flagged as a conflict.
    lower, upper, conflict = Safety(u_max=1.0).input_box(np.array([[2.5, 0.2]]), d_max=1.0)
    np.testing.assert_array_equal(conflict, [True])
    np.testing.assert_allclose(lower, [[-1.5, -1.0]])
    np.testing.assert_allclose(upper, [[-1.5, 0.8]])


def test_no_constraints_without_zones_or_limits():
    safety = Safety()
    assert safety.is_empty and safety.n_rows == 0
    cons = safety.constraints(np.zeros((3, 4)), np.ones((3, 2)), DoubleIntegrator(), 0.5)
    assert cons.A.shape == (3, 0, 2) and cons.b.shape == (3, 0)
    np.testing.assert_array_equal(cons.lower, -0.5)
    np.testing.assert_array_equal(cons.upper, 0.5)


@pytest.mark.parametrize(
    ("build", "field"),
    [
        (lambda: Disc((0.0, 0.0), -1.0), "radius"),
        (lambda: Disc((np.nan, 0.0), 1.0), "center[0]"),
        (lambda: Polygon(np.array([[0.0, 0.0], [1.0, 0.0]])), "vertices"),
        (lambda: Polygon(np.array([[0, 0], [2, 0], [1, 0.5], [2, 2], [0, 2]], float)), "vertices"),
        (lambda: Polygon(np.array([[0, 0], [1, 1], [2, 2]], float)), "vertices"),
        (lambda: Safety(gains=(0.0, 0.5)), "gains[0]"),
        (lambda: Safety(gains=(0.5, 1.5)), "gains[1]"),
        (lambda: Safety(margin=-0.1), "margin"),
        (lambda: Safety(speed_max=np.nan), "speed_max"),
        (lambda: Safety(u_norm="1"), "u_norm"),
        (lambda: Safety(sides=2), "sides"),
        (lambda: Safety(keep_out=("disc",)), "keep_out[0]"),
    ],
)
def test_bad_settings_name_the_field(build, field):
    with pytest.raises(ValidationError) as info:
        build()
    assert info.value.field == field


def test_constraints_check_their_arguments():
    safety = Safety(speed_max=1.0)
    with pytest.raises(ValidationError, match="x"):
        safety.constraints(np.zeros((2, 3)), np.zeros((2, 2)), DoubleIntegrator())
    with pytest.raises(ValidationError, match="nominal"):
        safety.constraints(np.zeros((2, 4)), np.zeros((3, 2)), DoubleIntegrator())


def test_keep_out_scenario_loads_and_round_trips():
    scenario = load_scenario(SCENARIOS / "keep_out.toml")
    safety = scenario.build_safety()
    assert safety.keep_out == (Disc((5.0, 5.0), 1.0),)
    assert safety.speed_max == 5.0 and safety.u_max == 3.0 and safety.margin == 0.1
    assert parse_scenario(scenario.to_toml()) == scenario
    # The nominal path goes through the zone: p_5 = (5, 5).
    plant = scenario.build_plant()
    x = np.array([scenario.build_start()])
    for t in range(5):
        x = plant.dynamics.step(x, plant.policy(t, x))
    assert safety.signed_distance(x[:, :2])[0, 0] < 0


@pytest.mark.parametrize(
    ("table", "message"),
    [
        (
            "[[safety.keep_out]]\ncenter = [1.0, 1.0]\nradius = 1.0\n"
            "[[safety.keep_out]]\ncenter = [1.0, 1.0]\nradius = -2.0\n",
            "safety.keep_out[1].radius = -2.0",
        ),
        ("[[safety.keep_out]]\ncenter = [1.0, 1.0]\n", "safety.keep_out[0].radius: is missing"),
        (
            "[[safety.keep_out]]\nvertices = [[0, 0], [2, 0], [1, 0.5], [2, 2], [0, 2]]\n",
            "safety.keep_out[0].vertices = ",
        ),
        (
            "[[safety.keep_out]]\ncenter = [1, 1]\nradius = 1\n"
            "vertices = [[0, 0], [1, 0], [1, 1]]\n",
            "not both",
        ),
        ("[safety]\ngains = [0.5, true]\n", "safety.gains[1] = true: must be a number"),
        ("[safety]\nmargin = -1\n", "safety.margin = -1"),
        ("[safety]\nspeed_limit = 3\n", "safety.speed_limit = 3: is not a known field"),
    ],
)
def test_scenario_safety_table_is_validated_strictly(table, message):
    text = (SCENARIOS / "letter.toml").read_text(encoding="utf-8") + "\n" + table
    with pytest.raises(ValidationError) as info:
        parse_scenario(text)
    assert message in str(info.value)


@pytest.mark.parametrize("offset", [0.0, 12.0, 5e5, 999_999.0])
@pytest.mark.parametrize("size", [1e-6, 0.5, 3.0])
def test_a_polygon_is_judged_by_its_own_size_not_its_place(offset, size):
    """An outside attack: a 0.5 m square at 5e5 and a 1e-6 m square at 12 were refused as
    "collinear" (the area was compared with the coordinates' magnitude squared)."""
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]) * size + offset
    zone = Polygon(square)
    assert zone.signed_distance(np.array([offset + 2 * size, offset]))[()] > 0
    with pytest.raises(ValidationError, match=r"no area \(collinear points\)"):  # still not
        Polygon(np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]) * size + offset)
    # A bow tie's two loops cancel: no area, for its crossing edges (it was called collinear).
    with pytest.raises(ValidationError, match=r"no area \(its edges cross each other\)"):
        Polygon(np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0], [2.0, 2.0]]) * size + offset)
    with pytest.raises(ValidationError, match="bends inwards"):
        Polygon(np.array([[0.0, 0.0], [2.0, 0.0], [1.0, 0.3], [1.0, 2.0]]) * size + offset)
