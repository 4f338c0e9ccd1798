"""Public numerical functions validate their arguments and are scale-safe (issue 9, item 11)."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from conftest import LETTER_NODES
from locsec.checks import COORD_MAX, RII_SUM_MAX
from locsec.control import taylor_delta
from locsec.core import fisher
from locsec.errors import ValidationError
from locsec.models.network import Network

FAST = settings(max_examples=25)

#: Every checked (p, nodes, rii) function of locsec.core.fisher, with the name it gives ``p``.
FUNCTIONS = {
    "fim": fisher.fim,
    "det_fim": fisher.det_fim,
    "det_fim_pairwise": fisher.det_fim_pairwise,
    "grad_det_fim": fisher.grad_det_fim,
    "hess_det_fim": fisher.hess_det_fim,
    "a_criterion": fisher.a_criterion,
    "d_criterion": fisher.d_criterion,
    "e_criterion": fisher.e_criterion,
}

BAD_ENTRIES = st.sampled_from([np.nan, np.inf, -np.inf, None, "1.0", True, 1e301, 1j])


def _poison(base: np.ndarray, index: tuple[int, ...], bad: object) -> object:
    """``base`` as nested lists with one entry replaced by ``bad``."""
    out = base.tolist()
    cell = out
    for i in index[:-1]:
        cell = cell[i]
    cell[index[-1]] = bad
    return out


def _raises_naming(name: str, fn, *args, **kwargs) -> None:
    with pytest.raises(ValidationError) as err:
        fn(*args, **kwargs)
    assert isinstance(err.value, ValueError)
    assert str(err.value).startswith(name), str(err.value)


# -- bad arguments ------------------------------------------------------------------------------
@FAST
@given(st.sampled_from(sorted(FUNCTIONS)), BAD_ENTRIES, st.integers(0, 2), st.integers(0, 1))
def test_bad_entry_in_nodes_is_named(fn_name, bad, row, col):
    nodes = _poison(LETTER_NODES, (row, col), bad)
    _raises_naming("nodes", FUNCTIONS[fn_name], [1.0, 2.0], nodes)


@FAST
@given(st.sampled_from(sorted(FUNCTIONS)), BAD_ENTRIES, st.integers(0, 3), st.integers(0, 1))
def test_bad_entry_in_positions_is_named(fn_name, bad, row, col):
    points = _poison(np.arange(8.0).reshape(4, 2), (row, col), bad)
    _raises_naming("p", FUNCTIONS[fn_name], points, LETTER_NODES)
    _raises_naming("p", FUNCTIONS[fn_name], points[row], LETTER_NODES)  # the one-position path


@FAST
@given(
    st.sampled_from(sorted(FUNCTIONS)),
    st.sampled_from([np.nan, np.inf, -1.0, -1e-300, None, "2", True, 1e200]),
    st.booleans(),
)
def test_bad_rii_is_named(fn_name, bad, per_node):
    rii = _poison(np.ones(3), (1,), bad) if per_node else bad
    for p in ([1.0, 2.0], [[1.0, 2.0], [3.0, 4.0]]):
        _raises_naming("rii", FUNCTIONS[fn_name], p, LETTER_NODES, rii)


@pytest.mark.parametrize("fn_name", sorted(FUNCTIONS))
def test_wrong_shapes_are_named(fn_name):
    fn = FUNCTIONS[fn_name]
    _raises_naming("p", fn, [1.0, 2.0, 3.0], LETTER_NODES)
    _raises_naming("p", fn, 1.0, LETTER_NODES)
    _raises_naming("p", fn, [[1.0, 2.0], [3.0]], LETTER_NODES)  # ragged
    _raises_naming("nodes", fn, [1.0, 2.0], LETTER_NODES.ravel())
    _raises_naming("nodes", fn, [1.0, 2.0], LETTER_NODES[None])
    _raises_naming("rii", fn, [1.0, 2.0], LETTER_NODES, [1.0, 2.0])
    _raises_naming("rii", fn, [1.0, 2.0], LETTER_NODES, np.ones((3, 1)))


def test_rii_sum_bound_is_enforced():
    # Each RII is fine but their sum is not: (sum)^2 / 4 and the derivatives would overflow.
    _raises_naming("rii", fisher.det_fim, [1.0, 2.0], LETTER_NODES, [1e120, 1e120, 1.0])
    _raises_naming("rii", fisher.det_fim, [1.0, 2.0], LETTER_NODES, RII_SUM_MAX)  # times 3
    _raises_naming("rii", fisher.grad_det_fim_one, 1.0, 2.0, LETTER_NODES, 1e300)
    _raises_naming("rii", fisher.det_fim_bound, [1e300, 1.0])
    _raises_naming("n_nodes", fisher.det_fim_bound, 1.0)


def test_grad_det_fim_one_names_its_arguments():
    _raises_naming("px", fisher.grad_det_fim_one, np.nan, 1.0, LETTER_NODES)
    _raises_naming("py", fisher.grad_det_fim_one, 1.0, None, LETTER_NODES)
    _raises_naming("px", fisher.grad_det_fim_one, True, 1.0, LETTER_NODES)
    _raises_naming("nodes", fisher.grad_det_fim_one, 1.0, 1.0, _poison(LETTER_NODES, (2, 1), None))
    _raises_naming("rii", fisher.grad_det_fim_one, 1.0, 1.0, LETTER_NODES, [1.0, np.nan, 1.0])


ALPHA_BAD = st.one_of(
    st.floats(max_value=-1e-300, allow_nan=False),
    st.sampled_from([np.nan, np.inf, -4.5, True, False, None, "1"]),
)
D_MAX_BAD = st.one_of(
    st.floats(max_value=-1e-300, allow_nan=False), st.sampled_from([np.nan, True, None, "1"])
)
P_ONE = np.array([1.0, 0.5])
P_MANY = np.array([[1.0, 0.5], [2.0, -3.0], [0.0, 4.0]])


@FAST
@given(ALPHA_BAD, st.sampled_from([P_ONE, P_MANY]))
def test_taylor_delta_refuses_bad_alpha(alpha, p):
    _raises_naming("alpha", taylor_delta, p, LETTER_NODES, alpha, 1.0)


@FAST
@given(D_MAX_BAD, st.sampled_from([P_ONE, P_MANY]))
def test_taylor_delta_refuses_bad_d_max(d_max, p):
    _raises_naming("d_max", taylor_delta, p, LETTER_NODES, 1.0, d_max)


@FAST
@given(BAD_ENTRIES, st.integers(0, 2), st.integers(0, 1), st.sampled_from([P_ONE, P_MANY]))
def test_taylor_delta_names_bad_arrays(bad, row, col, p):
    _raises_naming("nodes", taylor_delta, p, _poison(LETTER_NODES, (row, col), bad), 1.0)
    _raises_naming("rii", taylor_delta, p, LETTER_NODES, 1.0, 1.0, _poison(np.ones(3), (row,), bad))
    bad_p = _poison(p, (col,) if p.ndim == 1 else (row, col), bad)
    _raises_naming("predicted_position", taylor_delta, bad_p, LETTER_NODES, 1.0)


def test_taylor_delta_issue_examples():
    # Issue 9 item 11: these were accepted (uphill step, NaN, [-1, -1]).
    for alpha in (-4.5, np.nan, np.inf):
        _raises_naming("alpha", taylor_delta, P_ONE, LETTER_NODES, alpha)
    _raises_naming("d_max", taylor_delta, P_ONE, LETTER_NODES, 1.0, -1.0)
    _raises_naming("d_max", taylor_delta, P_ONE, LETTER_NODES, 1.0, np.nan)
    _raises_naming("d_max", taylor_delta, P_MANY, LETTER_NODES, 1.0, np.nan)
    np.testing.assert_array_equal(taylor_delta(P_ONE, LETTER_NODES, 0.0), [0.0, 0.0])
    np.testing.assert_array_equal(taylor_delta(P_MANY, LETTER_NODES, 1.0, 0.0), 0 * P_MANY)


def test_network_methods_check_positions():
    net = Network(LETTER_NODES)
    for method in (net.fim, net.det_fim, net.grad_det_fim):
        _raises_naming("p", method, [np.nan, 1.0])
        _raises_naming("p", method, [[1.0, 2.0], [None, 1.0]])
    _raises_naming("rii", Network, LETTER_NODES, 1.0, [1e100, 1e100, -1.0])


# -- scale safety ---------------------------------------------------------------------------------
def _layout(seed: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    nodes = rng.uniform(-10, 10, (n, 2))
    p = rng.uniform(-12, 12, 2)
    return p, nodes


def _exact_det_and_grad(p, nodes, rii) -> tuple[Fraction, tuple[Fraction, Fraction]]:
    """Eq. (3) and its gradient in exact rational arithmetic on the float inputs.

    ``sin^2(phi_j - phi_i) = cross_ij^2 / (d_i^2 d_j^2)`` with ``cross_ij = dx_i dy_j - dy_i dx_j``
    (``(dx, dy) = q - p``), a rational function of the coordinates: no rounding at all.
    """
    px, py = (Fraction(float(v)) for v in p)
    d = [(Fraction(float(qx)) - px, Fraction(float(qy)) - py) for qx, qy in nodes]
    lam = [Fraction(float(v)) for v in np.broadcast_to(rii, len(nodes))]
    det = gx = gy = Fraction(0)
    for i in range(len(d)):
        for j in range(i + 1, len(d)):
            (xi, yi), (xj, yj) = d[i], d[j]
            cross = xi * yj - yi * xj
            di2, dj2 = xi * xi + yi * yi, xj * xj + yj * yj
            den = di2 * dj2
            w = lam[i] * lam[j]
            det += w * cross * cross / den
            # d/dp of cross, d_i^2, d_j^2 (dx = qx - px, so d dx / d px = -1)
            dcross = (yi - yj, xj - xi)
            ddi2, ddj2 = (-2 * xi, -2 * yi), (-2 * xj, -2 * yj)
            g = [
                w
                * (2 * cross * dcross[k] * den - cross * cross * (ddi2[k] * dj2 + di2 * ddj2[k]))
                / (den * den)
                for k in range(2)
            ]
            gx += g[0]
            gy += g[1]
    return det, (gx, gy)


SCALES = st.integers(-150, 150)


def _check_scaled(value, base, s, power, tol):
    """``value * s**power == base`` within ``tol``, or saturated where beyond the float range."""
    with np.errstate(over="ignore", under="ignore"):
        exact = base / s / s if power == 2 else base / s
        fits = np.abs(exact) < fisher.FLOAT_MAX
        back = value[fits] * s**power  # |k| <= 150: s**2 is within the float range
        # A result below 2.2e-308 is subnormal: it carries an absolute error of a few 5e-324.
        tol = tol + 64 * 5e-324 * s**power
    assert np.all(np.abs(back - base[fits]) <= tol), (np.abs(back - base[fits]).max(), tol)
    # Beyond the float range, entries above the noise level (tol) saturate with their sign;
    # the rest is rounding noise of a (near-)zero derivative and only needs to be finite.
    big = ~fits & (np.abs(base) > tol)
    np.testing.assert_array_equal(value[big], np.sign(base[big]) * fisher.FLOAT_MAX)
    assert np.all(np.isfinite(value))


@FAST
@given(st.integers(0, 10_000), st.integers(2, 5), SCALES, st.floats(-30, 30))
def test_scaled_inputs_agree_with_exact_rational_reference(seed, n, k, log_rii):
    p, nodes = _layout(seed, n)
    assume(np.min(np.linalg.norm(nodes - p, axis=1)) > 1e-2)
    s = 10.0**k
    ps, qs = s * p, s * nodes
    rii = 10.0**log_rii
    det, (gx, gy) = _exact_det_and_grad(ps, qs, rii)
    bound = fisher.det_fim_bound(rii, n)
    assert abs(float(fisher.det_fim(ps, qs, rii)) - float(det)) <= 1e-9 * bound
    assert abs(float(fisher.det_fim_pairwise(ps, qs, rii)) - float(det)) <= 1e-9 * bound
    # Gradient error scale: (sum lambda)^2 / (closest node distance).
    d_min = float(np.min(np.linalg.norm(qs - ps, axis=1)))
    tol = 1e-9 * 4 * bound / d_min
    exact = np.array([float(gx), float(gy)])
    assert np.all(np.isfinite(exact))
    np.testing.assert_allclose(fisher.grad_det_fim(ps, qs, rii), exact, rtol=0, atol=tol)
    np.testing.assert_allclose(fisher.grad_det_fim(ps[None], qs, rii)[0], exact, rtol=0, atol=tol)
    np.testing.assert_allclose(
        taylor_delta(ps, qs, 2.0, np.inf, rii), -exact, rtol=0, atol=tol
    )  # alpha = 2: delta = -z


@FAST
@given(st.integers(0, 10_000), st.integers(1, 8), SCALES, st.floats(-50, 50))
def test_results_scale_with_the_unit_of_length(seed, n, k, log_rii):
    p, nodes = _layout(seed, n)
    points = np.stack([p, p + 1.0, -p])
    assume(np.min(np.linalg.norm(nodes[None] - points[:, None], axis=-1)) > 1e-2)
    rii = np.full(n, 10.0**log_rii)
    s = 10.0**k
    bound = fisher.det_fim_bound(rii)
    base_det = fisher.det_fim(points, nodes, rii)
    base_grad = fisher.grad_det_fim(points, nodes, rii)
    base_hess = fisher.hess_det_fim(points, nodes, rii)
    det = fisher.det_fim(s * points, s * nodes, rii)
    grad = fisher.grad_det_fim(s * points, s * nodes, rii)
    hess = fisher.hess_det_fim(s * points, s * nodes, rii)
    assert np.all(np.isfinite(det)) and np.all(np.isfinite(grad)) and np.all(np.isfinite(hess))
    assert np.all((det >= 0) & (det <= bound))
    np.testing.assert_allclose(det, base_det, rtol=0, atol=1e-9 * bound)
    # Natural error scales: (sum lambda)^2 / d_min for the gradient, / d_min^2 for the Hessian.
    d_min = float(np.min(np.linalg.norm(nodes[None] - points[:, None], axis=-1)))
    _check_scaled(grad, base_grad, s, 1, 1e-9 * 4 * bound / d_min)
    _check_scaled(hess, base_hess, s, 2, 1e-9 * 16 * bound / d_min**2)
    one = np.array([fisher.grad_det_fim_one(*(s * q), s * nodes, rii) for q in points])
    np.testing.assert_allclose(one, grad, rtol=1e-12, atol=1e-12 * 4 * bound / (s * d_min))


@FAST
@given(
    st.lists(st.floats(-300, 300), min_size=2, max_size=4),
    st.lists(st.floats(-100, 20), min_size=4, max_size=4),
    st.integers(0, 1000),
)
def test_any_valid_input_gives_finite_results_within_the_bound(log_coords, log_rii, seed):
    # Coordinates from 1e-300 to 1e300 mixed in one call, RIIs from 1e-100 to 1e20.
    rng = np.random.default_rng(seed)
    mags = 10.0 ** np.array(log_coords)
    nodes = rng.choice([-1.0, 1.0], (4, 2)) * rng.choice(mags, (4, 2))
    p = rng.choice([-1.0, 1.0], (3, 2)) * rng.choice(mags, (3, 2))
    rii = 10.0 ** np.array(log_rii)
    with np.errstate(over="raise", invalid="raise"):  # no overflow or NaN along the way
        det = fisher.det_fim(p, nodes, rii)
    grad = fisher.grad_det_fim(p, nodes, rii)
    hess = fisher.hess_det_fim(p, nodes, rii)
    for out in (det, grad, hess, fisher.fim(p, nodes, rii)):
        assert np.all(np.isfinite(out))
    assert np.all((det >= 0) & (det <= fisher.det_fim_bound(rii)))
    for alpha, d_max in ((1e300, np.inf), (0.0, np.inf), (1.0, 1.0)):
        delta = taylor_delta(p, nodes, alpha, d_max, rii)
        assert np.all(np.isfinite(delta)) and np.all(np.abs(delta) <= d_max)
        one = taylor_delta(p[0], nodes, alpha, d_max, rii)
        np.testing.assert_allclose(one, delta[0], rtol=1e-12)


def test_issue_example_far_position_and_extreme_ranges():
    nodes = np.array(LETTER_NODES, dtype=float)
    det = fisher.det_fim([1e155, 1e155], nodes)
    assert np.isfinite(det) and 0.0 <= det <= fisher.det_fim_bound(1.0, 3)
    assert np.all(np.isfinite(fisher.grad_det_fim([1e155, 1e155], nodes)))
    # The whole picture at 1e155 or 1e-200: the same determinant as at 1.
    for s in (1e155, 1e-200, 2.0**-1000):
        assert fisher.det_fim([s, 2 * s], s * nodes) == pytest.approx(
            fisher.det_fim([1.0, 2.0], nodes), rel=1e-12
        )
    # Largest coordinates and RIIs accepted: finite everywhere, derivatives saturate at worst.
    big = fisher.det_fim([COORD_MAX, -COORD_MAX], nodes * 1e299, RII_SUM_MAX / 3)
    assert np.isfinite(big) and big <= fisher.det_fim_bound(RII_SUM_MAX / 3, 3)
    tiny = np.array([[5e-324, 0.0], [0.0, 5e-324], [-5e-324, 0.0]])
    for fn in (fisher.grad_det_fim, fisher.hess_det_fim):
        out = fn([0.0, 0.0], tiny, 1e30)
        assert np.all(np.isfinite(out)), out
    assert np.all(np.isfinite(taylor_delta([0.0, 0.0], tiny, 1.0, np.inf, 1e30)))
    with pytest.raises(ValidationError, match="nodes"):
        fisher.det_fim([0.0, 0.0], nodes * 1e301)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, 1e301])
def test_one_agent_float_path_screens_float_arrays(bad):
    # Float64 arrays skip the conversion on the one-agent path: the float screens must see them.
    nodes = LETTER_NODES.astype(float)
    nodes[1, 0] = bad
    rii = np.ones(3)
    rii[2] = bad if bad != 1e301 else -1.0
    for fn, args in (
        (fisher.grad_det_fim, ([1.0, 2.0],)),
        (fisher.grad_det_fim_one, (1.0, 2.0)),
        (taylor_delta, (P_ONE,)),
    ):
        extra = (1.0, 1.0) if fn is taylor_delta else ()
        with pytest.raises(ValidationError, match=r"^nodes\[1\]\[0\]"):
            fn(*args, nodes, *extra)
        with pytest.raises(ValidationError, match=r"^rii\[2\]"):
            fn(*args, LETTER_NODES, *extra, rii) if extra else fn(*args, LETTER_NODES, rii)


def test_derivatives_beyond_the_float_range_saturate():
    # Lengths ~1e-220 and RIIs 1e46: |grad| ~ 1e93 / 1e-220 and |hess| ~ 1e93 / 1e-440 overflow.
    s = 1e-220
    points = s * np.array([[1.0, 2.0], [-3.0, 0.5]])
    grad = fisher.grad_det_fim(points, s * LETTER_NODES, 1e46)
    hess = fisher.hess_det_fim(points, s * LETTER_NODES, 1e46)
    one = fisher.grad_det_fim_one(*points[0], s * LETTER_NODES, 1e46)
    for out in (grad, hess, np.array(one)):
        assert np.all(np.isfinite(out))
        assert np.any(np.abs(out) == fisher.FLOAT_MAX)
    # Signs are kept: the saturated gradient points as the representable one does.
    base = fisher.grad_det_fim(points / s, LETTER_NODES, 1.0)
    np.testing.assert_array_equal(np.sign(grad), np.sign(base))
    np.testing.assert_array_equal(np.sign(one), np.sign(base[0]))
    delta = taylor_delta(points, s * LETTER_NODES, 1.0, np.inf, 1e46)
    assert np.all(np.isfinite(delta))


def test_controller_decide_checks_the_prediction(letter_plant, rng):
    from locsec.control.base import ControllerSettings
    from locsec.control.taylor import TaylorController

    ctrl = TaylorController(ControllerSettings(alpha=1.0))
    for runs in (1, 3):
        x = np.zeros((runs, 4))
        x[-1, 0] = np.nan  # e.g. a diverged estimate
        # One agent: the float path names the prediction; batched: the dynamics name the state.
        with pytest.raises(ValidationError, match=r"^(predicted_position|x)\["):
            ctrl.decide(letter_plant, 0, x, np.zeros((runs, 2)), rng)
    x = np.zeros((3, 4))  # and the unchecked controller path equals the public function
    p_pred = x[:, :2] + 0.1
    np.testing.assert_allclose(
        ctrl.decide(letter_plant, 0, x, np.full((3, 2), 0.1), rng).delta,
        taylor_delta(p_pred, letter_plant.network.nodes, 1.0, np.inf, letter_plant.network.rii),
        rtol=1e-12,
    )


def test_network_and_dynamics_arguments_are_strict():
    from locsec.models.dynamics import DoubleIntegrator

    _raises_naming("nodes", Network, [[0.0, "1"], [2.0, 3.0]])
    _raises_naming("nodes", Network, [[0.0, True], [2.0, 3.0]])
    _raises_naming("nodes", Network, [[0.0, 1e301], [2.0, 3.0]])
    _raises_naming("sigma", Network, LETTER_NODES, "1.0")
    _raises_naming("p", Network(LETTER_NODES).ranges, [1.0, np.inf])
    dyn = DoubleIntegrator()
    _raises_naming("x", dyn.step, [0.0, 0.0, np.nan, 0.0], [0.0, 0.0])
    _raises_naming("u", dyn.step, np.zeros(4), [0.0, None])
    _raises_naming("u", dyn.predict_position, np.zeros((2, 4)), np.zeros((2, 3)))
    _raises_naming("rii", fisher.det_fim, [0.0, 0.0], LETTER_NODES, 10**400)
    _raises_naming("alpha", taylor_delta, P_ONE, LETTER_NODES, 10**400)


@pytest.mark.parametrize("k", [-150, -100, -40, -17, -14, -8, 0, 8, 17, 40, 100, 150])
def test_scale_invariance_and_coincidence_at_fixed_scales(k):
    # Both length modes of the kernels (unscaled for 1/s in [2^-64, 2^64], scaled outside).
    s = 10.0**k
    points = np.array([[1.0, 2.0], [-3.0, 0.5], [7.0, 7.0]])
    rii = np.array([1.0, 2.0, 0.5])
    base = fisher.det_fim(points, LETTER_NODES, rii)
    np.testing.assert_allclose(fisher.det_fim(s * points, s * LETTER_NODES, rii), base, rtol=1e-12)
    g = fisher.grad_det_fim(s * points, s * LETTER_NODES, rii) * s
    np.testing.assert_allclose(g, fisher.grad_det_fim(points, LETTER_NODES, rii), rtol=1e-9)
    # Coincidence is relative to the length scale (here s * 16, the power of two above 10 s).
    node = LETTER_NODES[0]
    near = fisher.det_fim(s * (node + 1e-13), s * LETTER_NODES, rii)
    on = fisher.det_fim(s * node, s * LETTER_NODES, rii)
    assert near == pytest.approx(on, rel=1e-9)  # 1e-13 s: inside the radius, left out
    off = fisher.det_fim(s * (node + np.array([1e-9, 0.0])), s * LETTER_NODES, rii)
    assert off > on * 1.01  # 1e-9 s: outside, its bearing counts in full
