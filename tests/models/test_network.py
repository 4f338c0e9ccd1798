"""Range measurement model, eq. (1)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import norm

from conftest import LETTER_NODES
from locsec.errors import ValidationError
from locsec.models.network import Network


def test_ranges_and_sampling_statistics(rng):
    net = Network(LETTER_NODES, sigma=[0.5, 1.0, 2.0])
    p = np.array([1.0, 2.0])
    d = net.ranges(p)
    np.testing.assert_allclose(d, np.linalg.norm(LETTER_NODES - p, axis=1))
    draws = net.sample(np.broadcast_to(p, (40000, 2)), rng)
    np.testing.assert_allclose(draws.mean(axis=0), d, atol=0.05)
    np.testing.assert_allclose(draws.std(axis=0), [0.5, 1.0, 2.0], rtol=0.03)


def test_log_likelihood_matches_scipy(rng):
    net = Network(LETTER_NODES, sigma=[0.5, 1.0, 2.0])
    particles = rng.normal(size=(3, 5, 2))
    r = rng.normal(8, 2, size=(3, 3))
    ours = net.log_likelihood(r[:, None, :], particles)
    d = np.linalg.norm(particles[..., None, :] - LETTER_NODES, axis=-1)
    ref = norm.logpdf(r[:, None, :], loc=d, scale=net.sigma).sum(axis=-1)
    np.testing.assert_allclose(ours, ref, rtol=1e-12)


def test_particle_log_likelihood_equals_general_form(rng):
    net = Network(LETTER_NODES, sigma=[0.5, 1.0, 2.0])
    particles = rng.normal(3, 4, size=(4, 7, 4))
    r = rng.normal(8, 2, size=(4, 3))
    np.testing.assert_allclose(
        net.particle_log_likelihood(r, particles),
        net.log_likelihood(r[:, None, :], particles[..., :2]),
        rtol=1e-12,
    )


def test_default_rii_is_inverse_variance():
    net = Network(LETTER_NODES, sigma=[0.5, 1.0, 2.0])
    np.testing.assert_allclose(net.rii, [4.0, 1.0, 0.25])
    assert Network(LETTER_NODES, sigma=2.0, rii=1.0).rii.tolist() == [1.0, 1.0, 1.0]


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"nodes": np.zeros((0, 2))}, "nodes"),
        ({"nodes": [[0.0, 0.0], [1.0, np.nan]]}, "nodes[1][1]"),
        ({"nodes": [[0.0, 0.0], [0.0, 0.0]]}, "nodes[1]"),
        ({"nodes": [[0.0, 0.0]], "sigma": -1.0}, "sigma[0]"),
        ({"nodes": [[0.0, 0.0]], "sigma": 0.0}, "sigma[0]"),
        ({"nodes": [[0.0, 0.0]], "sigma": np.inf}, "sigma[0]"),
        ({"nodes": [[0.0, 0.0]], "rii": -1.0}, "rii[0]"),
        ({"nodes": [1.0, 2.0, 3.0]}, "nodes"),
    ],
)
def test_bad_networks_name_the_field(kwargs, field):
    with pytest.raises(ValidationError) as err:
        Network(**kwargs)
    assert err.value.field == field


def test_a_tdoa_reference_alone_is_refused():
    """A TDOA reference without partners was once accepted; it measures nothing (det J = 0
    everywhere)."""
    from locsec.core.sensing import TDOA, Range
    from locsec.models.network import Network

    with pytest.raises(ValidationError) as err:
        Network([[0.0, 0.0], [3.0, 1.0]], sensors=[TDOA(0.3, 0), Range(1.0)])
    assert err.value.field == "sensors[0].reference"
    Network([[0.0, 0.0], [3.0, 1.0]], sensors=[TDOA(0.3, 0), TDOA(0.3, 0)])
