"""Fisher information (Section II-A) against independent computations."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from conftest import LETTER_NODES
from locsec.core.fisher import (
    a_criterion,
    d_criterion,
    det_fim,
    det_fim_bound,
    det_fim_pairwise,
    det_fim_unchecked,
    det_grad_fim_unchecked,
    e_criterion,
    fim,
    grad_det_fim,
    grad_det_fim_unchecked,
    hess_det_fim,
)
from locsec.errors import ValidationError


def fim_by_loop(p, nodes, rii):
    """J(p) = sum_j lambda_j u_j u_j^T with explicit unit vectors, one node at a time."""
    out = np.zeros((2, 2))
    for q, lam in zip(nodes, np.broadcast_to(rii, len(nodes)), strict=True):
        u = (q - p) / np.linalg.norm(q - p)
        out += lam * np.outer(u, u)
    return out


def test_det_at_origin_letter_nodes():
    # Section IV network, agent at the start (0, 0). With cross products of the node vectors,
    # sin^2 of the pairwise angles are 35^2/(34*125), 20^2/(34*200) and 50^2/(125*200).
    exact = 35**2 / (34 * 125) + 20**2 / (34 * 200) + 50**2 / (125 * 200)
    assert det_fim([0.0, 0.0], LETTER_NODES) == pytest.approx(exact, abs=1e-12)
    assert det_fim([0.0, 0.0], LETTER_NODES) == pytest.approx(0.4471, abs=1e-4)
    # The foundation issue quotes 0.4468; the exact value is 0.447059 (2.6e-4 away).
    assert det_fim([0.0, 0.0], LETTER_NODES) == pytest.approx(0.4468, abs=5e-4)


def test_noise_free_nominal_trajectory_values():
    # Issue 2: det J along the noise-free nominal trajectory of Section IV, t = 0..10.
    expected = [0.447, 0.447, 0.527, 0.776, 1.660, 1.000, 2.000, 0.995, 0.461, 0.335, 0.242]
    p, v, values = np.zeros(2), np.zeros(2), []
    for t in range(11):
        values.append(det_fim(p, LETTER_NODES))
        u = np.array([0.5, 0.5]) if t <= 5 else np.array([0.9, -1.8])
        p, v = p + v, v + u
    np.testing.assert_allclose(values, expected, atol=6e-4)


@pytest.mark.parametrize("n_nodes", [2, 3, 5, 10, 50])
def test_eq3_equals_matrix_determinant(n_nodes, rng):
    nodes = rng.uniform(-20, 20, (n_nodes, 2))
    p = rng.uniform(-25, 25, (200, 2))
    np.testing.assert_allclose(det_fim(p, nodes), det_fim_pairwise(p, nodes), rtol=1e-9, atol=1e-9)
    rii = rng.uniform(0.1, 3.0, n_nodes)
    np.testing.assert_allclose(
        det_fim(p, nodes, rii), det_fim_pairwise(p, nodes, rii), rtol=1e-9, atol=1e-9
    )
    np.testing.assert_allclose(
        det_fim(p, nodes, rii), np.linalg.det(fim(p, nodes, rii)), rtol=1e-9, atol=1e-9
    )


def test_fim_equals_sum_of_outer_products(rng):
    nodes = rng.uniform(-5, 5, (7, 2))
    rii = rng.uniform(0.5, 2.0, 7)
    for p in rng.uniform(-6, 6, (20, 2)):
        np.testing.assert_allclose(fim(p, nodes, rii), fim_by_loop(p, nodes, rii), atol=1e-12)


def test_batched_shapes():
    p = np.zeros((4, 3, 2))
    assert fim(p, LETTER_NODES).shape == (4, 3, 2, 2)
    assert det_fim(p, LETTER_NODES).shape == (4, 3)
    assert grad_det_fim(p, LETTER_NODES).shape == (4, 3, 2)


@pytest.mark.parametrize("n_nodes", [2, 3, 10])
def test_gradient_equals_central_differences(n_nodes, rng):
    nodes = rng.uniform(-10, 10, (n_nodes, 2))
    rii = rng.uniform(0.2, 2.0, n_nodes)
    h = 1e-6
    for p in rng.uniform(-12, 12, (50, 2)):
        if np.min(np.linalg.norm(nodes - p, axis=1)) < 0.5:
            continue
        fd = [
            (det_fim(p + h * e, nodes, rii) - det_fim(p - h * e, nodes, rii)) / (2 * h)
            for e in np.eye(2)
        ]
        np.testing.assert_allclose(grad_det_fim(p, nodes, rii), fd, rtol=1e-5, atol=1e-7)


def test_gradient_equals_letter_eqs_11_12(rng):
    # Eqs. (11)-(12) written out literally with c = q - p_pred and arctan of c_y / c_x.
    nodes = rng.uniform(-10, 10, (4, 2))
    lam = 1.7
    for p in rng.uniform(-12, 12, (30, 2)):
        c = nodes - p
        d2 = (c**2).sum(axis=1)
        phi = np.arctan2(c[:, 1], c[:, 0])
        zx = zy = 0.0
        for i in range(4):
            for j in range(i + 1, 4):
                s2 = np.sin(2 * (phi[j] - phi[i]))
                zx += (c[j, 1] / d2[j] - c[i, 1] / d2[i]) * s2
                zy += (c[i, 0] / d2[i] - c[j, 0] / d2[j]) * s2
        np.testing.assert_allclose(
            grad_det_fim(p, nodes, lam), lam**2 * np.array([zx, zy]), rtol=1e-9, atol=1e-12
        )


def test_criteria_against_numpy(rng):
    nodes = rng.uniform(-5, 5, (4, 2))
    p = rng.uniform(-6, 6, (30, 2))
    j = fim(p, nodes)
    inv = np.linalg.inv(j)
    np.testing.assert_allclose(a_criterion(p, nodes), np.trace(inv, axis1=-2, axis2=-1), rtol=1e-9)
    np.testing.assert_allclose(d_criterion(p, nodes), np.linalg.det(inv), rtol=1e-9)
    np.testing.assert_allclose(e_criterion(p, nodes), np.linalg.eigvalsh(inv)[..., -1], rtol=1e-8)


# -- edges of the model (issue 5) -----------------------------------------------------------
def test_agent_exactly_on_a_node_is_finite():
    # The node under the agent carries no bearing and drops out; the others count in full.
    on = det_fim(LETTER_NODES[0], LETTER_NODES)
    others = det_fim(LETTER_NODES[0], LETTER_NODES[1:])
    assert on == pytest.approx(others)
    g = grad_det_fim(LETTER_NODES[0], LETTER_NODES)
    assert np.all(np.isfinite(g))
    assert np.all(np.isfinite(fim(LETTER_NODES[0], LETTER_NODES)))


def test_agent_within_coincidence_radius_counts_as_on_the_node():
    p = LETTER_NODES[0] + 1e-13
    assert det_fim(p, LETTER_NODES) == pytest.approx(det_fim(LETTER_NODES[0], LETTER_NODES))
    tiny = np.array([[0.0, 3.7e-160], [3.7e-160, 3.7e-160]])
    assert np.all(np.isfinite(grad_det_fim([0.0, 0.0], tiny)))


def test_agent_within_1e_9_of_a_node_is_finite():
    p = LETTER_NODES[1] + np.array([1e-9, -1e-9])
    assert np.isfinite(det_fim(p, LETTER_NODES))
    assert np.all(np.isfinite(grad_det_fim(p, LETTER_NODES)))
    assert 0 <= det_fim(p, LETTER_NODES) <= det_fim_bound(1.0, 3)


def test_collinear_nodes_give_zero_information():
    nodes = np.array([[1.0, 1.0], [2.0, 2.0], [5.0, 5.0], [-3.0, -3.0]])
    p = np.array([0.0, 0.0])
    assert det_fim(p, nodes) == pytest.approx(0.0, abs=1e-12)
    assert det_fim(p, nodes) >= 0.0
    assert np.all(np.isfinite(grad_det_fim(p, nodes)))
    assert d_criterion(p, nodes) > 1e12 or np.isinf(d_criterion(p, nodes))
    assert np.isinf(d_criterion(p, nodes[:1]))


def test_single_node():
    nodes = np.array([[3.0, 4.0]])
    assert det_fim([0.0, 0.0], nodes) == 0.0
    np.testing.assert_array_equal(grad_det_fim([0.0, 0.0], nodes), [0.0, 0.0])
    assert np.isinf(a_criterion([0.0, 0.0], nodes))
    assert det_fim_pairwise([0.0, 0.0], nodes) == 0.0


def test_far_nodes():
    nodes = LETTER_NODES * 1e6
    p = np.array([1.0, 2.0])
    np.testing.assert_allclose(det_fim(p, nodes), det_fim_pairwise(p, nodes), rtol=1e-6)
    g = grad_det_fim(p, nodes)
    assert np.all(np.isfinite(g)) and np.all(np.abs(g) < 1e-5)


# -- properties (hypothesis) ------------------------------------------------------------------
coords = st.floats(-100, 100, allow_nan=False, allow_infinity=False)
layouts = arrays(np.float64, st.tuples(st.integers(1, 12), st.just(2)), elements=coords)
points = arrays(np.float64, (2,), elements=coords)


def _clear(p, nodes, gap=1e-3):
    return np.min(np.linalg.norm(nodes - p, axis=1)) > gap


@settings(max_examples=200)
@given(layouts, points, points, st.floats(0, 2 * np.pi))
def test_invariant_to_translation_and_rotation(nodes, p, shift, angle):
    assume(_clear(p, nodes))
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    base = det_fim(p, nodes)
    moved = det_fim(rot @ (p + shift), (nodes + shift) @ rot.T)
    assert moved == pytest.approx(base, abs=1e-7 * max(1.0, len(nodes) ** 2))


@settings(max_examples=200)
@given(layouts, points, st.randoms(use_true_random=False))
def test_invariant_to_node_order(nodes, p, random):
    assume(_clear(p, nodes))
    order = list(range(len(nodes)))
    random.shuffle(order)
    assert det_fim(p, nodes[order]) == pytest.approx(det_fim(p, nodes), abs=1e-9)
    np.testing.assert_allclose(grad_det_fim(p, nodes[order]), grad_det_fim(p, nodes), atol=1e-9)


@settings(max_examples=300)
@given(layouts, points, st.floats(0.01, 100))
def test_det_bounds_and_psd(nodes, p, lam):
    rii = np.full(len(nodes), lam)
    det = det_fim(p, nodes, rii)
    assert 0.0 <= det <= det_fim_bound(rii)
    j = fim(p, nodes, rii)
    np.testing.assert_array_equal(j, j.T)
    assert np.linalg.eigvalsh(j).min() >= -1e-9 * lam * len(nodes)
    assert np.all(np.isfinite(grad_det_fim(p, nodes, rii)))


def test_single_position_path_equals_array_path(rng):
    # One position and a scalar RII take a plain-float path; batches take the array paths.
    nodes = rng.uniform(-10, 10, (6, 2))
    points = rng.uniform(-12, 12, (3000, 2))  # large enough for the node-by-node path
    batched = grad_det_fim(points, nodes, 1.3)
    small = grad_det_fim(points[:50], nodes, 1.3)  # the broadcast path
    singles = np.stack([grad_det_fim(q, nodes, 1.3) for q in points[:50]])
    np.testing.assert_allclose(singles, batched[:50], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(small, batched[:50], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(
        det_fim(points, nodes, 1.3)[:50], det_fim(points[:50], nodes, 1.3), rtol=1e-12, atol=1e-15
    )
    lam = rng.uniform(0.5, 2.0, 6)
    np.testing.assert_allclose(
        grad_det_fim(points[7], nodes, lam),
        grad_det_fim(points[:50], nodes, lam)[7],
        rtol=1e-12,
        atol=1e-15,
    )
    on = grad_det_fim(nodes[2], nodes, 1.3)
    np.testing.assert_allclose(on, grad_det_fim(nodes[2:3] + 0 * points[:1], nodes, 1.3)[0])


# -- invariants with per-node RIIs (hypothesis) -----------------------------------------------
riis = st.floats(0.05, 20, allow_nan=False)


def _rot(angle):
    return np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])


@settings(max_examples=40)
@given(layouts, points, points, st.floats(0, 2 * np.pi), st.data())
def test_fim_and_gradient_rotate_with_the_frame(nodes, p, shift, angle, data):
    # J(R (p + s); R (q + s)) = R J(p; q) R^T and grad det J rotates with R, per-node RIIs
    # travelling with their nodes.
    assume(_clear(p, nodes, gap=0.05))
    rii = np.array(data.draw(st.lists(riis, min_size=len(nodes), max_size=len(nodes))))
    rot = _rot(angle)
    p2, nodes2 = rot @ (p + shift), (nodes + shift) @ rot.T
    j, j2 = fim(p, nodes, rii), fim(p2, nodes2, rii)
    scale = rii.sum()
    np.testing.assert_allclose(j2, rot @ j @ rot.T, atol=1e-9 * scale)
    g, g2 = grad_det_fim(p, nodes, rii), grad_det_fim(p2, nodes2, rii)
    gscale = scale**2 / np.min(np.linalg.norm(nodes - p, axis=1))
    np.testing.assert_allclose(g2, rot @ g, atol=1e-8 * gscale)


@settings(max_examples=30)
@given(layouts, points, st.randoms(use_true_random=False), st.data())
def test_node_permutation_with_their_riis(nodes, p, random, data):
    assume(_clear(p, nodes))
    rii = np.array(data.draw(st.lists(riis, min_size=len(nodes), max_size=len(nodes))))
    order = list(range(len(nodes)))
    random.shuffle(order)
    scale = rii.sum() ** 2
    assert det_fim(p, nodes[order], rii[order]) == pytest.approx(
        det_fim(p, nodes, rii), abs=1e-12 * scale
    )
    np.testing.assert_allclose(
        fim(p, nodes[order], rii[order]), fim(p, nodes, rii), atol=1e-12 * scale
    )


@settings(max_examples=50)
@given(layouts, points, st.data())
def test_det_between_zero_and_the_rii_bound_and_equal_to_eq3(nodes, p, data):
    # 0 <= det J <= (sum_j lambda_j)^2 / 4, and det J is eq. (3) with per-node RIIs,
    # sum_{i<j} lambda_i lambda_j sin^2(phi_j - phi_i), computed here from the bearings.
    assume(_clear(p, nodes))
    rii = np.array(data.draw(st.lists(riis, min_size=len(nodes), max_size=len(nodes))))
    det = det_fim(p, nodes, rii)
    assert 0.0 <= det <= det_fim_bound(rii) * (1 + 1e-12)
    assert det_fim_bound(rii) == pytest.approx(rii.sum() ** 2 / 4)
    phi = np.arctan2(nodes[:, 1] - p[1], nodes[:, 0] - p[0])
    eq3 = sum(
        rii[i] * rii[j] * np.sin(phi[j] - phi[i]) ** 2
        for i in range(len(nodes))
        for j in range(i + 1, len(nodes))
    )
    assert det == pytest.approx(eq3, rel=1e-9, abs=1e-9 * rii.sum() ** 2)


@settings(max_examples=30)
@given(layouts, points, st.floats(1e-3, 1e3))
def test_scaling_the_plane(nodes, p, k):
    # Bearings do not change when the plane is scaled by k: det J is the same, its gradient
    # scales by 1/k and its Hessian by 1/k^2.
    assume(_clear(p, nodes, gap=0.05))
    lam = 1.3
    det, det_k = det_fim(p, nodes, lam), det_fim(k * p, k * nodes, lam)
    assert det_k == pytest.approx(det, abs=1e-9)
    g, g_k = grad_det_fim(p, nodes, lam), grad_det_fim(k * p, k * nodes, lam)
    gscale = 1.0 / np.min(np.linalg.norm(nodes - p, axis=1))
    np.testing.assert_allclose(k * g_k, g, rtol=1e-7, atol=1e-9 * gscale * len(nodes) ** 2)
    h, h_k = hess_det_fim(p, nodes, lam), hess_det_fim(k * p, k * nodes, lam)
    np.testing.assert_allclose(k * k * h_k, h, rtol=1e-7, atol=1e-9 * gscale**2 * len(nodes) ** 2)


def test_letter_gradient_by_hand():
    # Agent at (0, 0), Section IV network: grad det J = sum_j (C sin 2phi_j - S cos 2phi_j)
    # (q_yj, -q_xj) / |q_j|^2 with C, S the sums of cos 2phi_j, sin 2phi_j over the nodes,
    # every term written from the node coordinates (x, y): cos 2phi = (x^2 - y^2) / r^2,
    # sin 2phi = 2 x y / r^2.
    q = LETTER_NODES
    r2 = (q**2).sum(axis=1)  # 34, 125, 200
    cos2 = (q[:, 0] ** 2 - q[:, 1] ** 2) / r2  # 16/34, -75/125, 0
    sin2 = 2 * q[:, 0] * q[:, 1] / r2  # 30/34, 100/125, 200/200
    c, s = cos2.sum(), sin2.sum()
    coef = (c * sin2 - s * cos2) / r2
    expected = np.array([(coef * q[:, 1]).sum(), -(coef * q[:, 0]).sum()])
    np.testing.assert_allclose(grad_det_fim([0.0, 0.0], LETTER_NODES), expected, rtol=1e-12)
    # Against a central difference of the hand value of det J at (0, 0) (see above).
    h = 1e-6
    fd = [
        (det_fim_pairwise(h * e, LETTER_NODES) - det_fim_pairwise(-h * e, LETTER_NODES)) / (2 * h)
        for e in np.eye(2)
    ]
    np.testing.assert_allclose(expected, fd, rtol=1e-6)


def test_hessian_equals_second_differences_of_eq3(rng):
    # Second central differences of eq. (3) (the O(S^2) form, independent of the O(S) sums the
    # Hessian is built from), per-node RIIs, away from the nodes.
    nodes = rng.uniform(-10, 10, (5, 2))
    rii = rng.uniform(0.2, 2.0, 5)
    h = 1e-4
    e = np.eye(2) * h
    for p in rng.uniform(-12, 12, (20, 2)):
        if np.min(np.linalg.norm(nodes - p, axis=1)) < 1.0:
            continue
        fd = np.array(
            [
                [
                    (
                        det_fim_pairwise(p + e[i] + e[j], nodes, rii)
                        - det_fim_pairwise(p + e[i] - e[j], nodes, rii)
                        - det_fim_pairwise(p - e[i] + e[j], nodes, rii)
                        + det_fim_pairwise(p - e[i] - e[j], nodes, rii)
                    )
                    / (4 * h * h)
                    for j in range(2)
                ]
                for i in range(2)
            ]
        )
        scale = np.abs(fd).max()
        np.testing.assert_allclose(hess_det_fim(p, nodes, rii), fd, rtol=1e-4, atol=1e-4 * scale)


# -- near-singular J: the principal-frame fallback (attack 2, cases A1-A5) -------------------
def _exact_det(p, nodes, lam):
    """Eq. (3)'s pairwise sum in exact rationals: sin(phi_i - phi_j) is a cross product."""
    from fractions import Fraction

    px, py = Fraction(p[0]), Fraction(p[1])
    offsets = [(Fraction(q[0]) - px, Fraction(q[1]) - py) for q in nodes]
    total = Fraction(0)
    for i in range(len(nodes)):
        for j in range(i + 1, len(nodes)):
            (xi, yi), (xj, yj) = offsets[i], offsets[j]
            cross = xi * yj - yi * xj
            norm = (xi * xi + yi * yi) * (xj * xj + yj * yj)
            total += Fraction(lam[i]) * Fraction(lam[j]) * cross * cross / norm
    return total


def _exact_grad(p, nodes, lam):
    from fractions import Fraction

    h = Fraction(1, 10**12)
    out = []
    for e in ((1, 0), (0, 1)):
        plus = [Fraction(p[0]) + h * e[0], Fraction(p[1]) + h * e[1]]
        minus = [Fraction(p[0]) - h * e[0], Fraction(p[1]) - h * e[1]]
        out.append(float((_exact_det(plus, nodes, lam) - _exact_det(minus, nodes, lam)) / (2 * h)))
    return np.array(out)


NEAR_SINGULAR = [
    ([1.0, 2.0], [[5.0, 3.0], [5.0, 10.0], [10.0, 10.0]], [1.0, 1e16, 1.0]),  # one node dominates
    ([1.0, 2.0], [[5.0, 3.0], [5.0, 10.0], [10.0, 10.0]], [1e12, 1.0, 1.0]),  # sigma = 1e-6
    ([-1.0, 0.0], [[0.0, 0.0], [1.0, 1e-9], [2.0, 0.0]], [1.0, 1.0, 1.0]),  # nearly collinear
    ([1e8, 0.0], [[5.0, 3.0], [5.0, 10.0], [10.0, 10.0]], [1.0, 1.0, 1.0]),  # far from the nodes
]


@pytest.mark.parametrize(("p", "nodes", "lam"), NEAR_SINGULAR)
def test_det_and_gradient_of_a_near_singular_fim_match_exact_arithmetic(p, nodes, lam):
    # was: det J = 0 (A1, A3), 3e-3 relative error (A4b), 2e-4 (A5); a wrong Taylor step (A2)
    exact = float(_exact_det(p, nodes, lam))
    grad = _exact_grad(p, nodes, lam)
    P, N, L = np.array(p), np.array(nodes), np.array(lam)
    assert det_fim(P, N, L) == pytest.approx(exact, rel=1e-12)
    batch = np.tile(P, (5000, 1))  # the node-by-node path; one position: the float path
    for got in (grad_det_fim(P, N, L), grad_det_fim(batch, N, L)[4321]):
        np.testing.assert_allclose(got, grad, rtol=1e-9, atol=1e-9 * np.abs(grad).max())
    np.testing.assert_allclose(det_fim(batch, N, L), exact, rtol=1e-12)
    from locsec.control import taylor_delta

    delta = taylor_delta(P, N, 1.0, np.inf, L)
    np.testing.assert_allclose(delta, -0.5 * grad, rtol=1e-9, atol=1e-9 * np.abs(grad).max())


def test_det_fim_bound_refuses_a_node_count_beyond_floats():
    """``det_fim_bound`` once raised a raw OverflowError for 10**400 nodes."""
    from locsec.core import fisher

    with pytest.raises(ValidationError) as err:
        fisher.det_fim_bound(1.0, 10**400)
    assert err.value.field == "n_nodes"
    assert fisher.det_fim_bound(1.0, 3) == 2.25


# -- the objective's combined kernel ---------------------------------------------------------
@pytest.mark.parametrize(
    ("positions", "node_count"),
    [((3, 4), 6), ((1,), 6), ((1, 1), 6), ((2, 3), 300), ((3000,), 6), ((7,), 80)],
)
def test_det_and_gradient_together_give_the_separate_kernels_bits(positions, node_count):
    """det_grad_fim_unchecked equals det_fim_unchecked and grad_det_fim_unchecked bit for bit,
    on every path (one position, node blocks, the node loop, many nodes), with positions on a
    node, on the line of three nodes and far away (the last two: recomputed in J's frame)."""
    rng = np.random.default_rng(node_count)
    nodes = rng.uniform(-50.0, 50.0, (node_count, 2))
    nodes[1] = [nodes[0, 0] + 10.0, nodes[0, 1]]  # nodes 0, 1, 2 on one horizontal line
    nodes[2] = [nodes[0, 0] - 7.0, nodes[0, 1]]
    p = rng.uniform(-60.0, 60.0, (*positions, 2))
    flat = p.reshape(-1, 2)
    flat[0] = nodes[3]  # on a node
    if flat.shape[0] > 2:
        flat[1] = [nodes[0, 0] + 3.0, nodes[0, 1]]  # on the line of nodes 0-2
        flat[2] = [1e7, -3e6]  # far from every node: J nearly singular
    for count in (3, node_count):  # the three collinear nodes alone, and all
        for rii in (2.5, rng.uniform(0.1, 3.0, count)):
            det, grad = det_grad_fim_unchecked(p, nodes[:count], rii)
            assert np.array_equal(det, det_fim_unchecked(p, nodes[:count], rii))
            assert np.array_equal(grad, grad_det_fim_unchecked(p, nodes[:count], rii))
            assert det.shape == positions and grad.shape == (*positions, 2)
