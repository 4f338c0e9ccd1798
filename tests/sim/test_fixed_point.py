"""The samples-only zone rows linearised at the planned position, to a fixed point (issue 21,
item 4).

Independent computation: the exact nonlinear projection of the target onto the true barrier
condition ``h(p^ + dt delta) >= (2 - g1 - g2) h(p_{t+1}) - (1 - g1)(1 - g2) h(p_t)`` (the disc's
signed distance, no linearisation) and the speed polygon, by SciPy's SLSQP from several starts.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from locsec.control.base import Decision
from locsec.core.qp import solve_qp
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.safety import Safety
from locsec.models.zones import Disc
from locsec.sim.step import safety_filter

CENTRE, RADIUS = np.array([5.0, 5.0]), 1.0
DYN = DoubleIntegrator(dt=1.0, q=1e-4)


def instances(rng, n):
    """States approaching the disc, nominal inputs, targets pulling at the centre."""
    angle = rng.uniform(0, 2 * np.pi, n)
    dist = rng.uniform(2.0, 4.5, n)
    p = CENTRE + dist[:, None] * np.column_stack([np.cos(angle), np.sin(angle)])
    towards = (CENTRE - p) / dist[:, None]
    v = towards * rng.uniform(0.2, 1.2, (n, 1)) + rng.normal(0, 0.3, (n, 2))
    pi = rng.normal(0, 0.4, (n, 2))
    target = towards * rng.uniform(0.5, 3.0, (n, 1)) + rng.normal(0, 0.5, (n, 2))
    return np.column_stack([p, v]), pi, target


def exact_projection(safety, x, pi, target, starts=()):
    """argmin ||d - target||^2 over the exact barrier condition and the speed rows: SLSQP's
    best feasible local minimum from ``starts`` (default: the target, 0 and two shifts)."""
    dt = DYN.dt
    p0, v0 = x[:2], x[2:]
    p1 = p0 + dt * v0
    p_hat = p1 + dt * (v0 + pi)
    bound = safety.hocbf_bound(safety.barrier(p0), safety.barrier(p1))[0]
    cons = [
        {
            "type": "ineq",
            "fun": lambda d: (
                np.linalg.norm(p_hat + dt * d - CENTRE) - RADIUS - safety.margin - bound
            ),
        }
    ]
    if np.isfinite(safety.speed_max):
        normals = safety.polygon_normals()
        limit = safety.speed_max * safety.polygon_factor
        cons.append({"type": "ineq", "fun": lambda d: limit - normals @ (v0 + pi + d)})
    best = None
    for start in starts or (target, np.zeros(2), target + 1.0, target - 1.0):
        res = minimize(
            lambda d: np.sum((d - target) ** 2),
            start,
            jac=lambda d: 2 * (d - target),
            constraints=cons,
            method="SLSQP",
            options={"ftol": 1e-15, "maxiter": 500},
        )
        worst = min(c["fun"](res.x).min() for c in cons)
        # status 8 (no descent in the line search) is SLSQP stopping at its optimum.
        if res.status in (0, 8) and worst > -1e-9 and (best is None or res.fun < best.fun):
            best = res
    return None if best is None else best.x


@pytest.mark.parametrize("speed_max", [np.inf, 3.0])
def test_fixed_point_is_the_exact_nonlinear_projection(rng, speed_max):
    safety = Safety((Disc(CENTRE, RADIUS),), speed_max=speed_max, margin=0.1, segments=False)
    x, pi, target = instances(rng, 300)
    cons = safety.constraints(x, pi, DYN)
    first = solve_qp(target, cons.A, cons.b, cons.lower, cons.upper)
    fixed, infeasible, _ = safety_filter(safety, x, pi, DYN, np.inf, Decision(target))
    # The instances where a zone row binds (the answer is not the target itself).
    active = ~infeasible & ~first.infeasible & (np.linalg.norm(fixed - target, axis=1) > 1e-6)
    assert active.sum() > 50
    # The exact problem is not convex (the outside of a disc has two sides): the "before" error
    # is against its local minimum next to the first change (SLSQP started there); the fixed
    # point must be a local minimum itself (SLSQP started there does not move) and no farther
    # from the target than that one (the first step at the target may take the nearer side).
    errors_first, errors_fixed, nearer, farther, failed = [], [], 0, 0, 0
    for r in np.flatnonzero(active):
        local = exact_projection(safety, x[r], pi[r], target[r], (first.delta[r],))
        at_fixed = exact_projection(safety, x[r], pi[r], target[r], (fixed[r],))
        if local is None or at_fixed is None:  # SLSQP did not converge from there
            failed += 1
            continue
        errors_first.append(np.linalg.norm(first.delta[r] - local))
        errors_fixed.append(np.linalg.norm(fixed[r] - at_fixed))
        gain = np.linalg.norm(local - target[r]) - np.linalg.norm(fixed[r] - target[r])
        nearer += int(gain > 1e-6)
        farther += int(gain < -1e-7)
    errors_first, errors_fixed = np.array(errors_first), np.array(errors_fixed)
    print(
        f"speed_max {speed_max}: {active.sum()} instances, first change's error max "
        f"{errors_first.max():.3g} median {np.median(errors_first):.3g}; fixed point moved by "
        f"SLSQP at most {errors_fixed.max():.3g}; nearer the target than the local minimum in "
        f"{nearer}, farther in {farther}; SLSQP failed in {failed}"
    )
    assert failed <= 0.05 * active.sum()
    assert errors_first.max() > 0.05  # the nominal prediction's tangent is off ...
    assert errors_fixed.max() < 1e-6 and farther == 0  # ... the fixed point is exact
    # and it is safe: the exact barrier condition holds at the applied change.
    p1 = x[:, :2] + x[:, 2:]
    p2 = p1 + x[:, 2:] + pi + fixed
    bound = safety.hocbf_bound(safety.barrier(x[:, :2]), safety.barrier(p1))
    margin = (safety.barrier(p2) - bound)[:, 0]
    assert margin[~infeasible].min() >= -1e-9
    # Where the zone's row binds at the fixed point, the exact condition holds with equality:
    # the tangent is taken at the change itself, so the row is not conservative there.
    rows = safety.constraints(x, pi, DYN, at=fixed)
    binds = ~infeasible & (np.einsum("ri,ri->r", rows.A[:, 0], fixed) - rows.b[:, 0] > -1e-9)
    assert binds.sum() > 50
    assert np.abs(margin[binds]).max() < 1e-8


def test_segment_rows_are_untouched(rng):
    # With segments (the default) the rows are exact in delta: the filter's answer is the QP's.
    safety = Safety((Disc(CENTRE, RADIUS),), margin=0.1)
    x, pi, target = instances(rng, 200)
    cons = safety.constraints(x, pi, DYN)
    qp = solve_qp(target, cons.A, cons.b, cons.lower, cons.upper)
    fixed = safety_filter(safety, x, pi, DYN, np.inf, Decision(target))[0]
    ok = ~qp.infeasible
    np.testing.assert_array_equal(fixed[ok], qp.delta[ok])
