"""Segment safety (issue 21): the whole segment between samples stays out of every zone.

Independent computations: the segments sampled densely (the signed distance at evenly spaced
points of each), and noise-free closed loops of the constrained step checked on those samples.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from locsec.core.qp import solve_qp
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.safety import Safety
from locsec.models.zones import Disc, Polygon

PENTAGON = np.array([[0.0, 0.0], [2.0, -0.5], [3.0, 1.0], [1.5, 2.5], [-0.5, 1.5]]) + 4.0
ZONES = [Disc((5.0, 5.0), 1.0), Polygon(PENTAGON)]


def sampled_segment_distance(zone, a, b, n=201):
    """The smallest signed distance of ``n`` evenly spaced points of each segment ``a -> b``:
    an upper bound of the true minimum, within ``|b - a| / (2 (n - 1))`` of it (the distance
    is 1-Lipschitz)."""
    s = np.linspace(0.0, 1.0, n)
    points = a[:, None] + s[None, :, None] * (b - a)[:, None]
    return zone.signed_distance(points).min(axis=1)


@pytest.mark.parametrize("zone", ZONES, ids=["disc", "polygon"])
def test_segment_distance_against_dense_sampling(zone, rng):
    a = rng.uniform(1.0, 9.0, (400, 2))
    b = a + rng.normal(0.0, 3.0, (400, 2))
    b[:20] = a[:20]  # degenerate segments: the point itself
    found = Safety((zone,)).segment_distance(a, b)[:, 0]
    sampled = sampled_segment_distance(zone, a, b, n=4001)
    slack = np.linalg.norm(b - a, axis=1) / 8000 + 1e-9
    assert np.all(found <= sampled + 1e-9)
    assert np.all(found >= sampled - slack)
    # Some of these segments cross the zone with both ends outside: the samples miss them.
    ends = np.minimum(zone.signed_distance(a), zone.signed_distance(b))
    assert np.any((ends > 0) & (found < -0.1))


def test_polygon_segment_distance_is_the_minimum_along_the_segment(rng):
    """Random convex polygons (3 - 8 vertices): the closed form against a bounded scalar
    minimisation of the signed distance along each segment (convex in the parameter) and against
    dense sampling; segments that cross, miss, end inside, lie on an edge or are points."""
    from scipy.optimize import minimize_scalar

    checked = {"crossing": 0, "apart": 0}
    for _ in range(12):
        angles = np.sort(rng.uniform(0.0, 2 * np.pi, rng.integers(3, 9)))
        stretch = rng.uniform(0.5, 2.0)
        zone = Polygon(np.column_stack([stretch * np.cos(angles), np.sin(angles)]) * 2.0)
        a = rng.normal(0.0, 3.0, (30, 2))
        b = a + rng.normal(0.0, 3.0, (30, 2))
        b[:3] = a[:3]  # points
        a[3], b[3] = zone.vertices[0], zone.vertices[1]  # along an edge: 0
        a[4], b[4] = zone.vertices[0] * 3.0, zone.vertices[0]  # ending at a vertex: 0
        found = Safety((zone,)).segment_distance(a, b)[:, 0]
        for k in range(len(a)):
            start, step = a[k], b[k] - a[k]

            def line(s, start=start, step=step, zone=zone):
                return float(zone.signed_distance(start + s * step))

            best = minimize_scalar(line, bounds=(0, 1), method="bounded", options={"xatol": 1e-12})
            least = min(best.fun, line(0.0), line(1.0))
            assert least - 1e-7 <= found[k] <= least + 1e-9, (found[k], least)
        np.testing.assert_allclose(found[3:5], 0.0, atol=1e-12)
        assert np.all(found <= sampled_segment_distance(zone, a, b, n=2001) + 1e-12)
        checked["crossing"] += int(np.sum(found < 0))
        checked["apart"] += int(np.sum(found > 0))
    assert min(checked.values()) > 20, checked  # both branches of the closed form


def random_approach(rng, n, zone):
    """States near the zone heading roughly at it, with nominal inputs pushing at it."""
    centre = np.mean(zone.vertices, axis=0) if isinstance(zone, Polygon) else np.array(zone.center)
    angle = rng.uniform(0, 2 * np.pi, n)
    p = centre + rng.uniform(2.0, 8.0, n)[:, None] * np.stack([np.cos(angle), np.sin(angle)], 1)
    heading = (centre - p) / np.linalg.norm(centre - p, axis=1, keepdims=True)
    heading += rng.normal(0.0, 0.6, heading.shape)  # also grazing approaches
    v = rng.uniform(0.1, 2.5, n)[:, None] * heading
    return np.hstack([p, v]), rng.uniform(0.0, 0.8, n)[:, None] * heading, centre


def closed_loop(safety, x, push, centre, steps, dyn):
    """Noise-free runs of the constrained P2 with a secrecy target that pulls at the zone."""
    path, infeasible = [x[:, :2]], np.zeros(len(x), bool)
    for _ in range(steps):
        toward = centre - x[:, :2]
        target = 0.6 * toward / np.linalg.norm(toward, axis=1, keepdims=True)
        cons = safety.constraints(x, push, dyn)
        res = solve_qp(target, cons.A, cons.b, cons.lower, cons.upper)
        infeasible |= res.infeasible
        x = dyn.step(x, push + res.delta)
        path.append(x[:, :2])
    return np.stack(path, axis=1), infeasible


@pytest.mark.parametrize("zone", ZONES, ids=["disc", "polygon"])
def test_every_accepted_start_stays_out_on_every_segment(zone, rng):
    """2000 random moving starts: every start the check accepts is kept out by the margin on
    every segment of a noise-free run (the samples alone would not be)."""
    margin, dyn = 0.1, DoubleIntegrator(1.0, 0.0)
    x, push, centre = random_approach(rng, 2000, zone)
    safety = Safety((zone,), margin=margin)
    accepted = np.array([safety.start_problem(s, dyn.dt) is None for s in x])
    assert 500 < accepted.sum() < 2000  # both kinds of start are drawn
    path, infeasible = closed_loop(safety, x[accepted], push[accepted], centre, 12, dyn)
    assert not infeasible.any()
    a, b = path[:, :-1].reshape(-1, 2), path[:, 1:].reshape(-1, 2)
    assert sampled_segment_distance(zone, a, b, n=101).min() >= margin - 1e-9
    # Contrast: the samples-only rows let some of the same runs cross the zone between samples.
    samples_only = Safety((zone,), margin=margin, segments=False)
    both = accepted & np.array([samples_only.start_problem(s, dyn.dt) is None for s in x])
    path, _ = closed_loop(samples_only, x[both], push[both], centre, 12, dyn)
    a, b = path[:, :-1].reshape(-1, 2), path[:, 1:].reshape(-1, 2)
    assert safety.barrier(path).min() >= -1e-9  # the samples keep the margin
    assert sampled_segment_distance(zone, a, b, n=101).min() < margin - 0.05  # the segments not


@pytest.mark.parametrize("zone", ZONES, ids=["disc", "polygon"])
def test_every_refused_start_is_one_no_input_saves(zone, rng):
    """The first segment ``p_0 -> p_0 + dt v_0`` is fixed before any input acts: each refused
    start comes within the margin on it, whatever the inputs (a grid of 441 inputs, each
    simulated two steps, all within the margin on a sampled segment)."""
    margin, dyn = 0.1, DoubleIntegrator(1.0, 0.0)
    x, _, _ = random_approach(rng, 600, zone)
    safety = Safety((zone,), margin=margin)
    refused = [s for s in x if safety.start_problem(s, dyn.dt) is not None]
    assert len(refused) > 20
    grid = np.stack(np.meshgrid(*[np.linspace(-20, 20, 21)] * 2), -1).reshape(-1, 2)
    for state in refused[:25]:
        states = np.repeat(state[None], len(grid), 0)
        path = [states[:, :2]]
        for u in (grid, np.zeros_like(grid)):
            states = dyn.step(states, u)
            path.append(states[:, :2])
        closest = np.minimum(
            sampled_segment_distance(zone, path[0], path[1]),
            sampled_segment_distance(zone, path[1], path[2]),
        )
        assert np.all(closest < margin + 1e-9)


def test_start_problem_names_what_fails():
    disc, dt = Disc((5.0, 5.0), 1.0), 1.0
    safety = Safety((disc,), margin=0.1)
    assert safety.start_problem([0.0, 0.0, 0.0, 0.0], dt) is None
    assert "inside" in safety.start_problem([5.0, 5.0, 0.0, 0.0], dt)[1]
    assert "margin" in safety.start_problem([5.0, 3.95, 0.0, 0.0], dt)[1]
    # The case: start (3, 5) moving at (2, 0) puts p_1 on the centre.
    k, reason = safety.start_problem([3.0, 5.0, 2.0, 0.0], dt)
    assert k == 0 and "p_1" in reason and "(5, 5)" in reason
    # Samples only: the HO-CBF's psi_1(0) >= 0 is the condition.
    samples = Safety((disc,), margin=0.1, segments=False)
    assert "psi_1(0)" in samples.start_problem([3.0, 5.0, 1.5, 0.0], dt)[1]


@pytest.mark.parametrize("dt", [1.0, 0.5])
def test_segment_row_is_the_supporting_half_plane_at_the_next_position(dt, rng):
    """For a disc: ``b - a . delta`` equals ``(n . (p_{t+2} - c) - r - m - max(rhs, 0)) / dt``
    with ``n`` the unit vector from the centre to ``p_{t+1}`` and ``rhs`` the HO-CBF bound of
    the exact barriers at ``p_t`` and ``p_{t+1}``."""
    disc, margin, (g1, g2) = Disc((5.0, 5.0), 1.0), 0.2, (0.3, 0.6)
    safety = Safety((disc,), margin=margin, gains=(g1, g2))
    x, push, centre = random_approach(rng, 300, disc)
    cons = safety.constraints(x, push, DoubleIntegrator(dt))
    p0, v0 = x[:, :2], x[:, 2:]
    p1 = p0 + dt * v0
    n = (p1 - centre) / np.linalg.norm(p1 - centre, axis=1, keepdims=True)
    h0 = np.linalg.norm(p0 - centre, axis=1) - 1.0 - margin
    h1 = np.linalg.norm(p1 - centre, axis=1) - 1.0 - margin
    floor = np.maximum((2 - g1 - g2) * h1 - (1 - g1) * (1 - g2) * h0, 0.0)
    delta = rng.normal(0.0, 0.5, (300, 2))
    p2 = p1 + dt * (v0 + push + delta)
    expected = (np.einsum("rk,rk->r", n, p2 - centre) - 1.0 - margin - floor) / dt
    room = cons.b[:, 0] - np.einsum("rk,rk->r", cons.A[:, 0], delta)
    np.testing.assert_allclose(room, expected, atol=1e-9)


def test_scenario_refuses_a_moving_start_whose_first_segment_enters(tmp_path):
    """The issue's case: ``start = [3, 5, 2, 0]`` puts p_1 on the disc's centre; the check
    names the start, the zone and the segment. ``segments = false`` is read (samples only),
    and then the HO-CBF's psi_1(0) >= 0 refuses it."""
    from locsec.config.scenario import load_scenario
    from locsec.errors import ValidationError

    text = (Path(__file__).resolve().parents[2] / "scenarios" / "keep_out.toml").read_text()
    moving = text.replace("start = [0.0, 0.0, 0.0, 0.0]", "start = [3.0, 5.0, 2.0, 0.0]")
    path = tmp_path / "moving.toml"
    path.write_text(moving)
    with pytest.raises(ValidationError, match=r"start.*keep_out\[0\].*enters the zone 1 m deep"):
        load_scenario(path)
    path.write_text(moving.replace("[safety]", "[safety]\nsegments = false"))
    with pytest.raises(ValidationError, match=r"psi_1\(0\)"):
        load_scenario(path)
    path.write_text(text.replace("[safety]", "[safety]\nsegments = false"))
    assert load_scenario(path).build_safety_or_none().segments is False


def test_every_zone_at_once_is_each_zone_alone_bit_for_bit(rng):
    """The discs are computed as one block (a robot's look-ahead asks at every step of every
    escape rule): the same bits as one disc at a time, in the zones' order, polygons between."""
    from locsec.models.zones import segment_distance, segment_distances

    discs = [Disc((float(x), float(y)), float(r)) for x, y, r in rng.uniform(0, [9, 9, 2], (12, 3))]
    zones = [*discs[:5], Polygon(PENTAGON), *discs[5:], Polygon(PENTAGON + 2.0)]
    for shape in [(2,), (7, 2), (5, 9, 2)]:
        a = rng.normal(5.0, 3.0, shape)
        b = a + rng.normal(0.0, 2.0, shape)
        alone = np.stack([segment_distance(zone, a, b) for zone in zones], axis=-1)
        np.testing.assert_array_equal(segment_distances(zones, a, b), alone)
