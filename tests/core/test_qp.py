"""The exact batched QP of the constrained P2 (13) against general QP and LP solvers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

import locsec.core.qp as qp
from conftest import LETTER_NODES
from locsec.control import taylor_delta
from locsec.core.fisher import grad_det_fim
from locsec.core.qp import FALLBACK_RADIUS, row_violation, solve_p2, solve_qp
from locsec.errors import ValidationError

qpsolvers = pytest.importorskip("qpsolvers")
pytest.importorskip("daqp")


def daqp_projection(c, a, b, lo, hi, slack=0.0):
    """min ||d - c||^2 s.t. a d <= b + slack ||a||, lo <= d <= hi by DAQP (None: infeasible)."""
    keep = np.isfinite(b)
    norm = np.linalg.norm(a[keep], axis=1)
    a, b = (
        a[keep] / norm[:, None],
        b[keep] / norm + slack,
    )  # unit rows: DAQP's tolerance is absolute
    problem = qpsolvers.Problem(
        2.0 * np.eye(2),
        -2.0 * c,
        a if len(a) else None,
        b if len(b) else None,
        lb=np.where(np.isfinite(lo), lo, -1e30),
        ub=np.where(np.isfinite(hi), hi, 1e30),
    )
    solution = qpsolvers.solve_problem(problem, solver="daqp", primal_tol=1e-13)
    return solution.x if solution.found else None


def random_instances(rng, n):
    """``n`` random problems with 0..6 rows of any scale, some padding, mixed boxes."""
    out = []
    for _ in range(n):
        m = int(rng.integers(0, 7))
        c = rng.normal(0.0, 2.0, 2)
        a = rng.normal(size=(m, 2)) * rng.choice([1e-3, 1.0, 50.0], size=(m, 1))
        snap = rng.random(m) < 0.2  # rows along an axis, like the box's
        a[snap, rng.integers(0, 2, m)[snap]] = 0.0
        b = rng.uniform(-1.5, 2.0, m) * np.linalg.norm(a, axis=1)
        if m and rng.random() < 0.1:
            b[rng.integers(m)] = np.inf  # an absent row (padding)
        kind = rng.integers(3)
        if kind == 0:
            lo, hi = np.full(2, -np.inf), np.full(2, np.inf)
        elif kind == 1:
            d = rng.uniform(0.05, 3.0)
            lo, hi = np.full(2, -d), np.full(2, d)
        else:
            lo = rng.uniform(-3.0, 0.5, 2)
            hi = lo + rng.uniform(0.0, 3.0, 2)
        out.append((c, a, b, lo, hi))
    return out


def batch(instances):
    """Instances of one row count as one batch."""
    c, a, b, lo, hi = (np.stack(x) for x in zip(*instances, strict=True))
    return c, a, b, lo, hi


def test_equals_daqp_on_10000_random_instances():
    rng = np.random.default_rng(12)
    instances = random_instances(rng, 10_000)
    by_rows: dict[int, list] = {}
    for inst in instances:
        by_rows.setdefault(len(inst[2]), []).append(inst)
    feasible = infeasible = binding = 0
    for group in by_rows.values():
        res = solve_qp(*batch(group))
        assert np.all(np.isfinite(res.delta))
        for k, (c, a, b, lo, hi) in enumerate(group):
            ref = daqp_projection(c, a, b, lo, hi)
            if ref is None:
                infeasible += 1
                assert res.infeasible[k], (c, a, b, lo, hi)
            else:
                feasible += 1
                binding += bool(res.active[k].any())
                assert not res.infeasible[k], (c, a, b, lo, hi)
                np.testing.assert_allclose(res.delta[k], ref, rtol=0, atol=1e-8)
    # The instances exercise every case: unconstrained, binding rows, infeasible.
    assert feasible > 5000 and infeasible > 1000 and binding > 2000


def test_unconstrained_rows_equal_the_letters_closed_form_exactly(rng):
    p = rng.uniform(-3.0, 12.0, (500, 2))
    z = grad_det_fim(p, LETTER_NODES)
    for d_max in (np.inf, 0.3, 2.0):
        expected = taylor_delta(p, LETTER_NODES, 4.5, d_max)
        no_rows = solve_p2(z, 4.5, d_max=d_max)
        assert np.array_equal(no_rows.delta, expected)
        assert np.array_equal(no_rows.delta, np.clip(-4.5 * z / 2, -d_max, d_max))
        # Rows that hold at the box projection, and absent rows, change nothing, bit for bit.
        a = rng.normal(size=(500, 3, 2))
        b = np.abs(a).sum(axis=2) * (np.abs(expected).max() + 1.0)
        b[:, 1] = np.inf
        far = solve_p2(z, 4.5, a, b, d_max)
        assert np.array_equal(far.delta, expected)
        assert not far.infeasible.any() and not far.active.any()
        assert np.all(far.slack == 0.0)


def test_one_row_has_the_closed_form_projection(rng):
    c = rng.normal(0.0, 3.0, (200, 2))
    a = rng.normal(size=(200, 2))
    b = rng.normal(size=200)
    res = solve_qp(c, a[:, None], b[:, None])
    excess = np.maximum(np.einsum("rk,rk->r", a, c) - b, 0.0) / np.sum(a * a, axis=1)
    np.testing.assert_allclose(res.delta, c - excess[:, None] * a, atol=1e-12)
    np.testing.assert_array_equal(res.active[:, 0], excess > 0)


def lp_least_violation(c, a, b, lo, hi):
    """s* = min over the box (within FALLBACK_RADIUS of clip(c)) of max_i (a_i d - b_i)/||a_i||
    by HiGHS."""
    keep = np.isfinite(b)
    norm = np.linalg.norm(a[keep], axis=1)
    an, bn = a[keep] / norm[:, None], b[keep] / norm
    centre = np.clip(c, lo, hi)
    bounds = [
        (max(lo[k], centre[k] - FALLBACK_RADIUS), min(hi[k], centre[k] + FALLBACK_RADIUS))
        for k in range(2)
    ]
    res = linprog(
        [0.0, 0.0, 1.0],
        A_ub=np.hstack([an, -np.ones((len(an), 1))]),
        b_ub=bn,
        bounds=[*bounds, (None, None)],
        method="highs",
    )
    assert res.status == 0
    return res.x[2]


def test_infeasible_runs_get_the_least_violation_answer():
    rng = np.random.default_rng(5)
    checked = 0
    for c, a, b, lo, hi in random_instances(rng, 3000):
        if len(b) < 2:
            continue
        res = solve_qp(c[None], a[None], b[None], lo[None], hi[None])
        if not res.infeasible[0]:
            continue
        checked += 1
        s_star = lp_least_violation(c, a, b, lo, hi)
        assert s_star > 0
        np.testing.assert_allclose(res.slack[0], s_star, rtol=1e-7, atol=1e-9)
        # Stage 2: the point nearest c that violates no row by more than s* (this solver's s*,
        # relaxed by its tolerance: a sliver polygon's projection is sensitive to the slack).
        relax = res.slack[0] + qp.FEASIBILITY_RTOL * (1 + res.slack[0])
        ref = daqp_projection(c, a, b, lo, hi, slack=relax)
        assert ref is not None
        np.testing.assert_allclose(res.delta[0], ref, atol=1e-8)
        assert np.all(res.delta[0] >= lo) and np.all(res.delta[0] <= hi)
        assert row_violation(res.delta, a[None], b[None]).max() <= s_star * (1 + 1e-7) + 1e-9
    assert checked > 200


def test_contradicting_rows_meet_halfway():
    # x <= -1 and x >= 1: every x violates one of them by at least 1, at x = 0 exactly 1.
    a = np.array([[[1.0, 0.0], [-2.0, 0.0]]])
    b = np.array([[-1.0, -2.0]])
    res = solve_qp(np.array([[3.0, 0.7]]), a, b)
    assert res.infeasible[0]
    np.testing.assert_allclose(res.slack, [1.0], rtol=1e-12)
    np.testing.assert_allclose(res.delta, [[0.0, 0.7]], atol=1e-9)
    np.testing.assert_allclose(row_violation(res.delta, a, b), [[1.0, 1.0]], atol=1e-9)


def test_a_zero_row_is_a_condition_on_b():
    c = np.array([[0.4, -0.2], [0.4, -0.2]])
    a = np.zeros((2, 1, 2))
    res = solve_qp(c, a, np.array([[0.5], [-2.0]]))
    np.testing.assert_array_equal(res.delta, c)
    np.testing.assert_array_equal(res.infeasible, [False, True])
    np.testing.assert_allclose(res.slack, [0.0, 2.0])


def test_degenerate_polygons():
    c = np.array([[2.0, 2.0]])
    # The polygon is one point: x <= 0.5, x >= 0.5, y <= 0.25, y >= 0.25.
    a = np.array([[[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]])
    b = np.array([[0.5, -0.5, 0.25, -0.25]])
    res = solve_qp(c, a, b)
    np.testing.assert_allclose(res.delta, [[0.5, 0.25]], atol=1e-12)
    assert not res.infeasible[0]
    # A row along a box edge, a duplicated row, and a box that is one point.
    a2 = np.array([[[1.0, 0.0], [1.0, 1.0], [1.0, 1.0]]])
    b2 = np.array([[1.0, 0.5, 0.5]])
    res = solve_qp(c, a2, b2, -1.0, 1.0)
    np.testing.assert_allclose(res.delta, [[0.25, 0.25]], atol=1e-12)
    res = solve_qp(c, a2, b2, 0.2, 0.2)
    np.testing.assert_array_equal(res.delta, [[0.2, 0.2]])
    res = solve_qp(c, a2, b2, 0.3, 0.3)  # the only point of the box violates the rows
    assert res.infeasible[0]
    np.testing.assert_array_equal(res.delta, [[0.3, 0.3]])
    np.testing.assert_allclose(res.slack, [0.1 / np.sqrt(2)])


def test_a_far_vertex_does_not_loosen_the_test_of_a_near_candidate():
    # y <= 0, 3y <= 1 and y >= -4e-7 x: the projection of (-1, 0) is the vertex (0, 0); the
    # segment point (-1, 4e-7) violates y <= 0, and a far vertex (x = -8e5) must not hide it.
    a = np.array([[[0.0, 1.0], [0.0, 3.0], [-3.9986875552373993e-07, -1.0]]])
    res = solve_qp(np.array([[-1.0, 0.0]]), a, np.array([[0.0, 1.0, 0.0]]))
    np.testing.assert_allclose(res.delta, [[0.0, 0.0]], atol=1e-12)
    assert not res.infeasible[0]


def test_batched_equals_one_at_a_time_and_chunks_change_nothing(monkeypatch):
    rng = np.random.default_rng(8)
    instances = [inst for inst in random_instances(rng, 400) if len(inst[2]) == 4]
    c, a, b, lo, hi = batch(instances)
    whole = solve_qp(c, a, b, lo, hi)
    single = [solve_qp(c[k : k + 1], a[k : k + 1], b[k : k + 1], lo[k], hi[k]) for k in range(3)]
    for k in range(3):
        np.testing.assert_array_equal(single[k].delta[0], whole.delta[k])
    monkeypatch.setattr(qp, "_CHUNK_ENTRIES", 50)
    chunked = solve_qp(c, a, b, lo, hi)
    for got, want in zip(chunked, whole, strict=True):
        np.testing.assert_array_equal(got, want)


def test_active_and_bound_flags_describe_the_answer():
    rng = np.random.default_rng(3)
    instances = [inst for inst in random_instances(rng, 2000) if len(inst[2]) == 3]
    c, a, b, lo, hi = batch(instances)
    res = solve_qp(c, a, b, lo, hi)
    ok = ~res.infeasible[:, None]
    norm = np.linalg.norm(a, axis=2)
    gap = (np.einsum("rmk,rk->rm", a, res.delta) - b) / norm
    assert np.all(np.abs(gap[ok & res.active]) <= 1e-8)
    assert np.all(gap[ok & ~res.active] < 0)
    np.testing.assert_array_equal(res.bound == -1, res.delta <= lo)
    np.testing.assert_array_equal(res.bound == 1, res.delta >= hi)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"A": [[np.nan, 1.0]], "b": [1.0]}, "A[0][0][0]"),
        ({"A": [[1.0, 1.0]], "b": [-np.inf]}, "b"),
        ({"A": [[1.0, 1.0]], "b": [np.nan]}, "b[0][0]"),
        ({"A": [[1.0, 1.0]], "b": [1.0, 2.0]}, "b"),
        ({"A": [[1.0, 1.0]]}, "b"),
        ({"lower": 1.0, "upper": 0.0}, "lower[0][0]"),
        ({"lower": np.inf}, "lower"),
        ({"A": [[1e-300, 0.0]], "b": [1.0]}, "b[0][0]"),
    ],
)
def test_bad_arguments_name_the_field(kwargs, field):
    with pytest.raises(ValidationError) as info:
        solve_qp(np.zeros((1, 2)), **kwargs)
    assert info.value.field == field


def test_solve_p2_checks_its_scalars():
    with pytest.raises(ValidationError, match="alpha"):
        solve_p2(np.zeros((1, 2)), -1.0)
    with pytest.raises(ValidationError, match="d_max"):
        solve_p2(np.zeros((1, 2)), 1.0, d_max=np.nan)
    with pytest.raises(ValidationError, match="target"):
        solve_qp(np.array([[np.inf, 0.0]]))


def strictly(c, a, b, lo, hi):
    """Largest t with a d + t ||a|| <= b inside the box and the solver's search region (within
    FALLBACK_RADIUS of clip(c)); > 0: strictly feasible. By HiGHS."""
    keep = np.isfinite(b)
    a, b = a[keep], b[keep]
    if not len(a):
        return np.inf
    norm = np.linalg.norm(a, axis=1)
    centre = np.clip(c, lo, hi)
    bounds = [
        (max(lo[k], centre[k] - FALLBACK_RADIUS), min(hi[k], centre[k] + FALLBACK_RADIUS))
        for k in (0, 1)
    ]
    # Unit rows: HiGHS drops matrix entries below 1e-9, which a short row's small entry can be.
    res = linprog(
        [0.0, 0.0, -1.0],
        A_ub=np.hstack([a / norm[:, None], np.ones((len(a), 1))]),
        b_ub=b / norm,
        bounds=[*bounds, (None, 10.0)],
        method="highs",
    )
    return -res.fun if res.status == 0 else -np.inf


finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)


@settings(max_examples=300)
# Found by hypothesis: a row whose edge is 1e6 m away, met to rounding at that scale.
@example(c=(1e-05, 0.0), rows=[(0.0, 1.0, 0.0), (1e-05, 0.0, -10.0)], box=None)
# Found by hypothesis: a short row with an entry 5e-7 of its length (the reference LP dropped it).
@example(c=(0.0, 0.0), rows=[(0.0, 1.0, 0.0), (1e-09, -0.001953125, -1e-09)], box=None)
@given(
    c=st.tuples(finite, finite),
    rows=st.lists(st.tuples(finite, finite, finite), min_size=0, max_size=5),
    box=st.one_of(st.none(), st.floats(0.0, 5.0)),
)
def test_output_is_finite_and_feasible_when_the_problem_is(c, rows, box):
    a = np.array([r[:2] for r in rows], dtype=float).reshape(-1, 2)
    b = np.array([r[2] for r in rows], dtype=float)
    keep = np.linalg.norm(a, axis=1) > 1e-6  # a zero row is a condition on b only
    a, b = a[keep], b[keep]
    # An entry below 1e-9 of its row's length is below the reference LP's resolution: 0 for both.
    a = np.where(np.abs(a) < 1e-9 * np.linalg.norm(a, axis=1, keepdims=True), 0.0, a)
    bound = np.inf if box is None else box
    lo, hi = np.full(2, -bound), np.full(2, bound)
    res = solve_qp(np.array([c]), a[None], b[None], lo, hi)
    assert np.all(np.isfinite(res.delta)) and np.isfinite(res.slack).all()
    assert np.all(res.delta >= lo) and np.all(res.delta <= hi)
    margin = strictly(np.array(c), a, b, lo, hi)
    # Rounding scales with the problem's magnitude in metres: the rows' offsets |b| / ||a||
    # (a row 1e-5 x <= -10 puts its edge 1e6 away) and the answer's size. A margin inside that
    # band is undecidable in floating point (the LP reference's own tolerance), so not tested.
    norm = np.linalg.norm(a, axis=1)
    scale = 1.0 + np.max(np.abs(b) / norm, initial=0.0) + np.abs(res.delta[0]).max()
    if margin > 1e-7 * scale:
        assert not res.infeasible[0]
        assert np.all((a @ res.delta[0] - b) / norm <= 1e-9 * scale)
    elif margin < -1e-7 * scale:
        assert res.infeasible[0] and res.slack[0] > 0
