"""The compiled kernel of the exact QP gives the NumPy path's bits (issue 21: >= 1e6 agents/s)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import locsec.core.qp as qp
from locsec.core.qp import COMPILED_MIN_RUNS, solve_p2, solve_qp
from locsec.errors import ValidationError

pytest.importorskip("numba")


def hard_batch(rng: np.random.Generator, runs: int, m: int) -> tuple[np.ndarray, ...]:
    """``runs`` problems of ``m`` rows built to hit every branch: rows of any scale, along an
    axis, zero, absent (+inf), duplicated, parallel and opposite (infeasible), boxes that are
    infinite, finite, thin or one point, and targets far outside."""
    c = rng.normal(0.0, 2.0, (runs, 2)) * rng.choice([1e-3, 1.0, 1e3], (runs, 1))
    a = rng.normal(size=(runs, m, 2)) * rng.choice([1e-6, 1e-3, 1.0, 50.0], (runs, m, 1))
    b = rng.uniform(-1.5, 2.0, (runs, m)) * np.linalg.norm(a, axis=2)
    if m:
        axis = rng.random((runs, m)) < 0.2
        a[axis, rng.integers(0, 2, axis.sum())] = 0.0
        a[rng.random((runs, m)) < 0.03] = 0.0  # zero rows: a condition on b alone
        b[rng.random((runs, m)) < 0.1] = np.inf  # absent rows
    if m >= 2:
        copy = rng.random(runs) < 0.1  # a duplicated row
        a[copy, 1], b[copy, 1] = a[copy, 0], b[copy, 0]
        flip = (rng.random(runs) < 0.1) & np.isfinite(b[:, 0])  # the opposite half-plane, shifted
        a[flip, 1] = -a[flip, 0]
        b[flip, 1] = -b[flip, 0] - rng.uniform(-0.5, 0.5, flip.sum())
    lo = np.full((runs, 2), -np.inf)
    hi = np.full((runs, 2), np.inf)
    kind = rng.integers(0, 4, runs)
    d = rng.uniform(0.05, 3.0, runs)[:, None]
    lo[kind == 1], hi[kind == 1] = -d[kind == 1], d[kind == 1]
    low = rng.uniform(-3.0, 0.5, (runs, 2))
    lo[kind == 2], hi[kind == 2] = low[kind == 2], (low + rng.uniform(0, 3.0, (runs, 2)))[kind == 2]
    lo[kind == 3] = hi[kind == 3] = low[kind == 3]  # the box is one point
    return c, a, b, lo, hi


def assert_same(problem: tuple[np.ndarray, ...]) -> qp.QPResult:
    reference = solve_qp(*problem, kernel="numpy")
    compiled = solve_qp(*problem, kernel="numba")
    for name, want, got in zip(reference._fields, reference, compiled, strict=True):
        np.testing.assert_array_equal(got, want, err_msg=name)
    return reference


def test_the_same_bits_as_numpy_on_40000_hard_problems():
    rng = np.random.default_rng(2112)
    infeasible = binding = 0
    for m in (0, 1, 2, 3, 4, 6, 9):
        res = assert_same(hard_batch(rng, 40_000 // 7, m))
        infeasible += int(res.infeasible.sum())
        binding += int(res.active.any(axis=1).sum())
    # every branch was reached: projections with active rows and least-violation answers
    assert infeasible > 500 and binding > 10_000


def test_the_same_bits_on_rows_along_the_box_and_at_the_tolerance():
    rng = np.random.default_rng(77)
    runs = 20_000
    d = rng.choice([0.5, 1.0, 2.0], runs)
    box = np.stack([d, d], axis=1)
    # Dyadic targets and offsets: a row on a box edge puts its foot exactly on the edge, where
    # the segment's bounds divide 0 by 0 (NumPy's NaN rules decide)...
    c = rng.integers(-12, 13, (runs, 2)) * 0.25
    axes = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    a_edge = axes[rng.integers(0, 4, (runs, 2))]
    b_edge = d[:, None] * rng.choice([1.0, -1.0, 0.5, -0.25], (runs, 2))
    # ... and a row that clip(c) misses or meets by a random multiple of the tolerance.
    start = np.clip(c, -box, box)
    a_near = rng.normal(size=(runs, 2))
    a_near /= np.linalg.norm(a_near, axis=1, keepdims=True)
    reach = np.einsum("rk,rk->r", a_near, start)
    size = np.abs(start).max(axis=1)
    b_near = reach.copy()
    for _ in range(3):  # solve b = reach - k * RTOL * (1 + |b| + size) for b
        b_near = reach - rng.uniform(0.5, 2.0, runs) * qp.FEASIBILITY_RTOL * (
            1.0 + np.abs(b_near) + size
        )
    a = np.concatenate([a_edge, a_near[:, None]], axis=1)
    b = np.concatenate([b_edge, b_near[:, None]], axis=1)
    res = assert_same((c, a, b, -box, box))
    assert res.active.any(axis=1).mean() > 0.5


@settings(max_examples=200, deadline=None)
@given(
    c=st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)),
    rows=st.lists(
        st.tuples(
            st.sampled_from([0.0, 1e-9, -1.0, 1.0, 0.5, 3.0]),
            st.sampled_from([0.0, 1e-9, -1.0, 1.0, -0.5, 2.0]),
            st.one_of(st.floats(-5.0, 5.0), st.just(np.inf)),
        ),
        max_size=6,
    ),
    box=st.one_of(st.none(), st.floats(0.0, 5.0)),
)
def test_the_same_bits_as_numpy_on_degenerate_rows(c, rows, box):
    a = np.array([r[:2] for r in rows], dtype=float).reshape(1, -1, 2)
    b = np.array([r[2] for r in rows], dtype=float).reshape(1, -1)
    bound = np.inf if box is None else box
    assert_same((np.array([c]), a, b, -bound, bound))


def test_auto_runs_the_kernel_on_large_batches_only(monkeypatch):
    rng = np.random.default_rng(5)
    calls = []
    module = qp._use_compiled("numba", COMPILED_MIN_RUNS)
    real = module.solve_chunk
    monkeypatch.setattr(module, "solve_chunk", lambda *p: calls.append(1) or real(*p))
    small = hard_batch(rng, COMPILED_MIN_RUNS - 1, 3)
    solve_qp(*small)
    assert calls == []
    large = hard_batch(rng, COMPILED_MIN_RUNS, 3)
    auto = solve_qp(*large)
    assert calls
    for got, want in zip(auto, solve_qp(*large, kernel="numpy"), strict=True):
        np.testing.assert_array_equal(got, want)


def test_solve_p2_passes_its_kernel_on():
    rng = np.random.default_rng(9)
    c, a, b, _, _ = hard_batch(rng, 500, 4)
    for got, want in zip(
        solve_p2(c, 3.0, a, b, 1.0, kernel="numba"),
        solve_p2(c, 3.0, a, b, 1.0, kernel="numpy"),
        strict=True,
    ):
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("kernel", ["fast", "", None, 1, "NUMBA"])
def test_an_unknown_kernel_is_named(kernel):
    with pytest.raises(ValidationError, match="kernel"):
        solve_qp(np.zeros((1, 2)), kernel=kernel)


def test_the_kernel_without_numba_says_how_to_install_it(monkeypatch):
    import sys

    monkeypatch.setattr(qp, "_compiled_module", None)
    monkeypatch.setitem(sys.modules, "locsec.core.qp_numba", None)  # the import fails
    with pytest.raises(ValidationError, match=r"kernel = 'numba': needs numba: pip install"):
        solve_qp(np.zeros((1, 2)), kernel="numba")
