"""A scale-free alpha (issue 19): ``controller.alpha_scale = "nominal"`` divides alpha by the
mean det J of the nominal policy's noise-free path, so that one alpha means the same on every
network. Independent computation: the letter's pairwise formula of det J along the path
simulated by hand (eq. (2) without noise, the letter's schedule)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from locsec.config.scenario import letter_scenario
from locsec.errors import ValidationError

NODES = np.array([[5.0, 3.0], [5.0, 10.0], [10.0, 10.0]])


def pairwise_det_j(p, sigma):
    """The letter's det J: sum over node pairs of sin^2 of the angle between them over the
    product of their variances."""
    angle = np.arctan2(NODES[:, 1] - p[1], NODES[:, 0] - p[0])
    return sum(
        np.sin(angle[i] - angle[j]) ** 2 / (sigma[i] ** 2 * sigma[j] ** 2)
        for i, j in itertools.combinations(range(3), 2)
    )


def letter_path():
    """The letter's nominal inputs from rest at the origin, eq. (2), dt = 1, no noise."""
    x, positions = np.zeros(4), []
    for t in range(10):
        u = np.array([0.5, 0.5]) if t < 6 else np.array([0.9, -1.8])
        p, v = x[:2], x[2:]
        x = np.concatenate([p + v, v + u])
        positions.append(x[:2])
    return np.array(positions)


@pytest.mark.parametrize("sigma", [1.0, 2.0, 0.5])
def test_nominal_scale_divides_alpha_by_the_nominal_paths_mean_det_j(sigma):
    scenario = letter_scenario().with_updates(
        {"network.sigma": [sigma] * 3, "controller.alpha_scale": "nominal"}
    )
    mean = np.mean([pairwise_det_j(p, [sigma] * 3) for p in letter_path()])
    controller = scenario.build_controller(alpha=4.5)
    assert controller.settings.alpha == pytest.approx(4.5 / mean, rel=1e-12)


def test_one_alpha_means_the_same_at_every_noise_level():
    """det J goes with sigma^-4: the letter's alpha = 4.5 at sigma = 2 is 16 times weaker, the
    scale-free alpha is the same controller."""

    def built(sigma, scale):
        return (
            letter_scenario()
            .with_updates({"network.sigma": [sigma] * 3, "controller.alpha_scale": scale})
            .build_controller(alpha=4.5)
            .settings.alpha
        )

    assert built(2.0, "absolute") == built(1.0, "absolute") == 4.5
    assert built(2.0, "nominal") == pytest.approx(16 * built(1.0, "nominal"), rel=1e-12)


def test_alpha_scale_is_refused_where_nothing_reads_it():
    base = letter_scenario()
    for updates in (
        {"controller.name": "nominal"},
        {"controller.name": "horizon", "controller.options": {"objective": "posterior"}},
    ):
        with pytest.raises(ValidationError, match=r"alpha_scale.*has no effect") as info:
            base.with_updates({**updates, "controller.alpha_scale": "nominal"})
        assert info.value.kind == "no_effect"
