"""Sensor models (locsec.core.sensing) and the networks that mix them (locsec.models.network).

Independent references: the Slepian-Bangs formula for the FIM of a Gaussian measurement vector,
``J = dmu^T S^-1 dmu + 1/2 tr(S^-1 dS S^-1 dS)``, with the measurement Jacobian written out by
hand and the full (correlated) covariance solved by a dense solver; finite differences of the
expected log-likelihood; Monte Carlo of the network's own log-likelihood; finite differences of
det J and its gradient.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from locsec.core import fisher
from locsec.core.sensing import RSS, TDOA, Bearing, Range
from locsec.errors import ValidationError
from locsec.models.network import Network

LN10 = np.log(10.0)


def random_sensors(rng: np.random.Generator, n: int, kinds: tuple[str, ...]) -> list:
    """One model per node, kinds drawn from ``kinds``; TDOA nodes all refer to the first one
    (a lone TDOA pick becomes a range node: a reference alone measures nothing, and is refused)."""
    picks = rng.choice(kinds, n)
    tdoa = [j for j, k in enumerate(picks) if k == "tdoa"]
    if len(tdoa) == 1:
        picks[tdoa[0]], tdoa = "range", []
    ref = tdoa[0] if tdoa else None
    out = []
    for kind in picks:
        if kind == "range":
            out.append(Range(rng.uniform(0.3, 2.0), rng.uniform(0.0, 4.0), rng.uniform(0.5, 5)))
        elif kind == "bearing":
            out.append(Bearing(rng.uniform(0.01, 0.5)))
        elif kind == "rss":
            out.append(
                RSS(rng.uniform(1.0, 8.0), rng.uniform(1.5, 5.0), -40.0, rng.uniform(0.5, 2))
            )
        else:
            out.append(TDOA(rng.uniform(0.2, 2.0), ref))
    return out


def slepian_bangs(p: np.ndarray, nodes: np.ndarray, sensors: list) -> np.ndarray:
    """FIM of the measurement vector at one position ``p``, from first principles."""
    rows, var, dvar = [], [], []  # independent measurements: gradient of mean, variance, dvar
    groups: dict[int, list[int]] = {}
    for j, (q, m) in enumerate(zip(nodes, sensors, strict=True)):
        diff = p - q
        d = np.linalg.norm(diff)
        grad_d = diff / d
        if isinstance(m, Range):
            v = m.sigma**2 * (d / m.d0) ** m.exponent
            rows.append(grad_d)
            var.append(v)
            dvar.append(m.exponent * v / d * grad_d)
        elif isinstance(m, Bearing):
            rows.append(np.array([-diff[1], diff[0]]) / d**2)  # d atan2(dy, dx) / dp
            var.append(m.sigma**2)
            dvar.append(np.zeros(2))
        elif isinstance(m, RSS):
            rows.append(-10.0 * m.exponent / (LN10 * d) * grad_d)
            var.append(m.sigma_db**2)
            dvar.append(np.zeros(2))
        else:
            groups.setdefault(m.reference, []).append(j)
    info = np.zeros((2, 2))
    for g, v, dv in zip(rows, var, dvar, strict=True):
        info += np.outer(g, g) / v + 0.5 * np.outer(dv, dv) / v**2
    for ref, members in groups.items():
        others = [j for j in members if j != ref]
        if not others:
            continue
        grads = {j: (p - nodes[j]) / np.linalg.norm(p - nodes[j]) for j in members}
        h = np.array([grads[j] - grads[ref] for j in others])
        cov = np.diag([sensors[j].sigma ** 2 for j in others]) + sensors[ref].sigma ** 2
        info += h.T @ np.linalg.solve(cov, h)
    return info


def layout(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    nodes = rng.uniform(-20, 20, (n, 2))
    p = rng.uniform(-25, 25, (5, 2))
    return nodes, p


ALL = ("range", "bearing", "rss", "tdoa")


@pytest.mark.parametrize("kinds", [("range",), ("bearing",), ("rss",), ("tdoa",), ALL])
@pytest.mark.parametrize("n", [2, 3, 7, 20, 50])
def test_fim_equals_slepian_bangs(kinds, n):
    rng = np.random.default_rng(n * 31 + len(kinds))
    nodes, p = layout(rng, n)
    sensors = random_sensors(rng, n, kinds)
    net = Network(nodes, sensors=sensors)
    got = net.fim(p)
    for k in range(len(p)):
        ref = slepian_bangs(p[k], nodes, sensors)
        np.testing.assert_allclose(got[k], ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())
        det = np.linalg.det(ref)
        assert net.det_fim(p[k]) == pytest.approx(det, rel=1e-9, abs=1e-12 * np.abs(ref).max() ** 2)
    np.testing.assert_array_equal(net.measurement_fim(p), got)


@pytest.mark.parametrize("kind", ALL)
def test_fim_is_minus_the_expected_hessian_of_the_log_likelihood(kind):
    """Finite differences of ``E_{r ~ p(.|p0)} log p(r | p)`` in p, Gaussian formula for E."""
    rng = np.random.default_rng(7)
    nodes, p = layout(rng, 5)
    sensors = random_sensors(rng, 5, (kind,))
    if kind == "tdoa":
        sensors = [TDOA(s.sigma, 0) for s in sensors]
    net = Network(nodes, sensors=sensors)
    p0 = p[0]
    # The measurement as a Gaussian vector: mean mu(p) and covariance S(p) (TDOA: correlated).
    idx = [j for j in range(5) if not (kind == "tdoa" and j == 0)]

    def moments(x):
        mean = net.mean_measurement(x)[idx]
        if kind == "tdoa":
            s = np.array([m.sigma for m in sensors])
            cov = np.diag(s[idx] ** 2) + s[0] ** 2
        elif kind == "range":
            d = net.ranges(x)
            s = np.array(
                [m.sigma * (d[j] / m.d0) ** (m.exponent / 2) for j, m in enumerate(sensors)]
            )
            cov = np.diag(s**2)
        else:
            s = np.array([getattr(m, "sigma", getattr(m, "sigma_db", 0.0)) for m in sensors])
            cov = np.diag(s**2)
        return mean, cov

    mu0, cov0 = moments(p0)

    def expected_loglik(x):
        mu, cov = moments(x)
        diff = mu - mu0
        if kind == "bearing":
            diff = (diff + np.pi) % (2 * np.pi) - np.pi
        inv = np.linalg.inv(cov)
        return -0.5 * (np.trace(inv @ cov0) + diff @ inv @ diff + np.linalg.slogdet(cov)[1])

    h = 1e-4
    hess = np.empty((2, 2))
    for a in range(2):
        for b in range(2):
            ea, eb = np.eye(2)[a] * h, np.eye(2)[b] * h
            hess[a, b] = (
                expected_loglik(p0 + ea + eb)
                - expected_loglik(p0 + ea - eb)
                - expected_loglik(p0 - ea + eb)
                + expected_loglik(p0 - ea - eb)
            ) / (4 * h * h)
    np.testing.assert_allclose(-hess, net.fim(p0), rtol=1e-5, atol=1e-6 * np.abs(hess).max())


@pytest.mark.parametrize("kind", ALL)
def test_fim_is_the_covariance_of_the_score_of_the_network_likelihood(kind):
    """Monte Carlo: the score of ``log_likelihood`` (finite differences) has covariance J."""
    rng = np.random.default_rng(11)
    nodes, p = layout(rng, 4)
    sensors = random_sensors(rng, 4, (kind,))
    if kind == "tdoa":
        sensors = [TDOA(s.sigma, 1) for s in sensors]
    net = Network(nodes, sensors=sensors)
    p0 = p[1]
    draws = net.sample(np.broadcast_to(p0, (40000, 2)), rng)
    h = 1e-6
    score = np.stack(
        [
            (net.log_likelihood(draws, p0 + e) - net.log_likelihood(draws, p0 - e)) / (2 * h)
            for e in np.eye(2) * h
        ],
        axis=-1,
    )
    assert np.abs(score.mean(axis=0)).max() < 0.05 * np.sqrt(np.abs(net.fim(p0)).max())
    cov = score.T @ score / len(score)
    np.testing.assert_allclose(cov, net.fim(p0), rtol=0.05, atol=0.03 * np.abs(cov).max())


def finite_difference(f, p, h=1e-6):
    return np.stack([(f(p + e) - f(p - e)) / (2 * h) for e in np.eye(2) * h], axis=-1)


@pytest.mark.parametrize("kinds", [("range",), ("bearing",), ("rss",), ("tdoa",), ALL])
def test_gradient_and_hessian_of_det_agree_with_finite_differences(kinds):
    rng = np.random.default_rng(3)
    nodes, p = layout(rng, 9)
    net = Network(nodes, sensors=random_sensors(rng, 9, kinds))
    grad, hess = net.grad_det_fim(p), net.hess_det_fim(p)
    np.testing.assert_allclose(
        grad, finite_difference(net.det_fim, p), rtol=1e-5, atol=1e-7 * np.abs(grad).max()
    )
    np.testing.assert_allclose(
        hess, finite_difference(net.grad_det_fim, p), rtol=1e-5, atol=1e-7 * np.abs(hess).max()
    )
    np.testing.assert_allclose(hess, np.swapaxes(hess, -1, -2), rtol=1e-12)
    djac = net.fim_derivative(p)  # (..., e, 2, 2)
    fd = finite_difference(net.fim, p)  # (..., 2, 2, e)
    np.testing.assert_allclose(
        djac, np.moveaxis(fd, -1, -3), rtol=1e-5, atol=1e-7 * np.abs(djac).max()
    )


def test_range_models_are_todays_range_network_bit_for_bit():
    rng = np.random.default_rng(5)
    nodes, p = layout(rng, 6)
    sigma = rng.uniform(0.5, 2, 6)
    plain = Network(nodes, sigma)
    models = Network(nodes, sensors=[Range(float(s)) for s in sigma])
    assert models.plain and plain.plain
    for name in ("fim", "det_fim", "grad_det_fim", "hess_det_fim", "ranges"):
        np.testing.assert_array_equal(getattr(models, name)(p), getattr(plain, name)(p))
    np.testing.assert_array_equal(plain.det_fim(p), fisher.det_fim(p, nodes, (1 / sigma) ** 2))
    np.testing.assert_array_equal(plain.hess_det_fim(p), fisher.hess_det_fim(p, nodes, plain.rii))
    z = rng.standard_normal((5, 6))
    np.testing.assert_array_equal(models.sample(p, noise=z), plain.sample(p, noise=z))


def test_general_kernel_matches_fisher_on_range_information():
    """The sensor-model engine with ``a = 1 / sigma^2``, ``b = 0`` reproduces locsec.core.fisher."""
    rng = np.random.default_rng(8)
    nodes, p = layout(rng, 12)
    lam = rng.uniform(0.2, 3, 12)
    plain = Network(nodes, rii=lam)
    engine = plain._plain_engine(lam)
    fim, _, _, det, grad, hess = engine._evaluate(p, 2)
    np.testing.assert_allclose(fim, fisher.fim(p, nodes, lam), rtol=1e-12)
    np.testing.assert_allclose(det, fisher.det_fim(p, nodes, lam), rtol=1e-10)
    np.testing.assert_allclose(grad, fisher.grad_det_fim(p, nodes, lam), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(hess, fisher.hess_det_fim(p, nodes, lam), rtol=1e-9, atol=1e-12)
    # A Range node with exponent > 0 mixed into range nodes leaves the fast path.
    assert not Network(nodes[:2], sensors=[Range(1.0), Range(1.0, exponent=2.0)]).plain


def test_model_information_terms_by_hand():
    d = np.array([0.5, 2.0, 7.0])
    a, b = Range(0.5, 2.0, 2.0).information(d)
    np.testing.assert_allclose(a, 1 / (0.25 * (d / 2.0) ** 2) + 4.0 / (2 * d**2), rtol=1e-14)
    assert np.all(b == 0)
    a, b = Bearing(0.1).information(d)
    np.testing.assert_allclose(b, 1 / (0.01 * d**2), rtol=1e-14)
    a, _ = RSS(4.0, 3.0).information(d)
    np.testing.assert_allclose(a, (30 / (4 * LN10)) ** 2 / d**2, rtol=1e-14)
    for model in (Range(0.7, 3.0, 1.5), Bearing(0.2), RSS(3.0, 2.5, d0=2.0)):
        t = model.information_derivatives(d)
        h = 1e-6
        up, dn = model.information_derivatives(d + h), model.information_derivatives(d - h)
        for f, df in (("a", "da"), ("da", "d2a"), ("b", "db"), ("db", "d2b")):
            ref = (getattr(up, f) - getattr(dn, f)) / (2 * h)
            np.testing.assert_allclose(getattr(t, df), ref, rtol=1e-6, atol=1e-9)
        q = np.array([1.0, -2.0])
        pts = q + np.array([[0.3, 0.4], [-3.0, 1.0]])
        ref = np.stack([slepian_bangs(x, q[None], [model]) for x in pts])
        np.testing.assert_allclose(model.node_information(pts, q), ref, rtol=1e-12)


def test_sampling_statistics_and_tdoa_reference_entry():
    rng = np.random.default_rng(2)
    nodes = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0], [8.0, 9.0], [-4.0, 5.0]])
    sensors = [TDOA(0.5, 0), TDOA(0.3, 0), TDOA(0.4, 0), Bearing(0.05), RSS(4.0, 3.0)]
    net = Network(nodes, sensors=sensors)
    p = np.array([3.0, 2.0])
    draws = net.sample(np.broadcast_to(p, (200000, 2)), rng)
    assert np.all(draws[:, 0] == 0.0)  # the reference's entry
    mean = net.mean_measurement(p)
    np.testing.assert_allclose(draws.mean(axis=0), mean, atol=0.02)
    cov = np.cov(draws[:, 1:3].T)
    expected = np.diag([0.3**2, 0.4**2]) + 0.5**2
    np.testing.assert_allclose(cov, expected, rtol=0.02)
    assert np.std(draws[:, 3]) == pytest.approx(0.05, rel=0.02)
    assert np.std(draws[:, 4]) == pytest.approx(4.0, rel=0.02)


def test_bearing_residual_is_wrapped():
    net = Network([[0.0, 0.0], [5.0, 5.0]], sensors=Bearing(0.1))
    p = np.array([-3.0, 1e-9])  # bearing from node 0 close to pi
    r = net.mean_measurement(p)
    r_wrapped = r.copy()
    r_wrapped[0] -= 2 * np.pi
    assert net.log_likelihood(r_wrapped, p) == pytest.approx(net.log_likelihood(r, p), abs=1e-9)
    samples = net.sample(np.broadcast_to(p, (1000, 2)), np.random.default_rng(0))
    assert samples[:, 0].min() >= -np.pi and samples[:, 0].max() < np.pi


@pytest.mark.parametrize("kinds", [("range",), ("bearing",), ("rss",), ("tdoa",), ALL])
def test_particle_log_likelihood_equals_general_form_and_dense_gaussian(kinds):
    rng = np.random.default_rng(4)
    nodes, _ = layout(rng, 6)
    sensors = random_sensors(rng, 6, kinds)
    net = Network(nodes, sensors=sensors)
    particles = rng.uniform(-20, 20, (3, 7, 4))
    truth = rng.uniform(-20, 20, (3, 2))
    r = net.sample(truth, rng)
    got = net.particle_log_likelihood(r, particles)
    np.testing.assert_allclose(
        got, net.log_likelihood(r[:, None, :], particles[..., :2]), rtol=1e-12
    )
    # Dense multivariate normal for run 0, particle 0 (bearing residual wrapped).
    from scipy.stats import multivariate_normal

    x = particles[0, 0, :2]
    mean = net.mean_measurement(x)
    resid = r[0] - mean
    keep = []
    for j, m in enumerate(sensors):
        if isinstance(m, TDOA) and m.reference == j:
            continue
        keep.append(j)
    resid = resid[keep]
    for k, j in enumerate(keep):
        if isinstance(sensors[j], Bearing):
            resid[k] = (resid[k] + np.pi) % (2 * np.pi) - np.pi
    d = net.ranges(x)
    cov = np.zeros((len(keep), len(keep)))
    for a, i in enumerate(keep):
        m = sensors[i]
        if isinstance(m, Range):
            cov[a, a] = m.sigma**2 * (d[i] / m.d0) ** m.exponent
        elif isinstance(m, RSS):
            cov[a, a] = m.sigma_db**2
        else:
            cov[a, a] = m.sigma**2
        for b, k in enumerate(keep):
            if isinstance(m, TDOA) and isinstance(sensors[k], TDOA):
                cov[a, b] += (
                    sensors[m.reference].sigma ** 2 if m.reference == sensors[k].reference else 0
                )
    ref = multivariate_normal(np.zeros(len(keep)), cov).logpdf(resid)
    assert got[0, 0] == pytest.approx(ref, rel=1e-10)


# -- invariances (hypothesis) ------------------------------------------------------------------
coords = st.floats(-30, 30, allow_nan=False)


@settings(max_examples=40)
@given(
    seed=st.integers(0, 10**6),
    n=st.integers(2, 8),
    shift=st.tuples(coords, coords),
    angle=st.floats(-np.pi, np.pi),
)
def test_det_invariant_under_translation_rotation_and_permutation(seed, n, shift, angle):
    rng = np.random.default_rng(seed)
    nodes, p = layout(rng, n)
    sensors = random_sensors(rng, n, ALL)
    net = Network(nodes, sensors=sensors)
    det = net.det_fim(p)
    scale = float(np.abs(net.fim(p)).max()) ** 2  # det J's scale (rounding of J_xx J_yy)
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    moved = Network(nodes @ rot.T + shift, sensors=sensors)
    np.testing.assert_allclose(moved.det_fim(p @ rot.T + shift), det, rtol=1e-7, atol=1e-9 * scale)
    # The gradient rotates with the layout.
    np.testing.assert_allclose(
        moved.grad_det_fim(p @ rot.T + shift),
        net.grad_det_fim(p) @ rot.T,
        rtol=1e-6,
        atol=1e-9 * scale,
    )
    perm = rng.permutation(n)
    where = {int(old): new for new, old in enumerate(perm)}
    permuted = [
        TDOA(m.sigma, where[m.reference]) if isinstance(m, TDOA) else m
        for m in (sensors[k] for k in perm)
    ]
    shuffled = Network(nodes[perm], sensors=permuted)
    np.testing.assert_allclose(shuffled.det_fim(p), det, rtol=1e-9, atol=1e-12 * scale)


# -- validation --------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: Range(True), "sigma"),
        (lambda: Range(-1.0), "sigma"),
        (lambda: Range(1.0, exponent=np.nan), "exponent"),
        (lambda: Range(1.0, d0="1"), "d0"),
        (lambda: Bearing(2.0), "sigma"),
        (lambda: RSS(4.0, 0.0), "exponent"),
        (lambda: RSS(4.0, 3.0, p0_dbm=np.inf), "p0_dbm"),
        (lambda: RSS(False, 3.0), "sigma_db"),
        (lambda: TDOA(1.0, True), "reference"),
        (lambda: TDOA(1.0, 1.5), "reference"),
        (lambda: Network([[0, 0], [1, 1]], sensors=[Range(1.0)]), "sensors"),
        (lambda: Network([[0, 0], [1, 1]], sensors=[Range(1.0), "range"]), "sensors[1]"),
        (
            lambda: Network([[0, 0], [1, 1]], sensors=[TDOA(1.0, 2), TDOA(1.0, 2)]),
            "sensors[0].reference",
        ),
        (
            lambda: Network([[0, 0], [1, 1]], sensors=[TDOA(1.0, 1), Range(1.0)]),
            "sensors[0].reference",
        ),
        (lambda: Network([[0, 0], [1, 1]], sigma=1.0, sensors=Bearing(0.1)), "sigma"),
        (lambda: Network([[0, 0], [1, 1]], rii=1.0, sensors=Bearing(0.1)), "rii"),
    ],
)
def test_bad_models_name_the_field(make, field):
    with pytest.raises(ValidationError) as err:
        make()
    assert err.value.field == field, str(err.value)


def test_sensor_network_has_no_range_sigma_and_kinds():
    net = Network([[0, 0], [1, 1], [2, 0]], sensors=[Range(1.0), Bearing(0.1), RSS(4, 3)])
    assert net.sigma is None and net.rii is None and not net.plain
    assert net.kinds == ("range", "bearing", "rss")
    assert Network([[0, 0]]).kinds == ("range",)
