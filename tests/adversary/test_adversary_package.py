"""``locsec.adversary`` is a package whose top level gives every public name of its filters."""

from __future__ import annotations

import numpy as np
from scipy.special import logsumexp

import locsec.adversary as adversary
from locsec.adversary import bootstrap, rbpf, smoother


def test_the_package_gives_the_bootstrap_modules_public_names():
    for name in (
        "FilterState",
        "InputKnowledge",
        "ParticleFilter",
        "effective_sample_size",
        "PriorCenter",
        "FloatArray",
        "normalise_log_weights",
    ):
        assert getattr(adversary, name) is getattr(bootstrap, name), name
    assert set(bootstrap.__all__) <= set(adversary.__all__)


def test_new_names_are_exported():
    assert adversary.RaoBlackwellisedFilter is rbpf.RaoBlackwellisedFilter
    assert adversary.RaoBlackwellisedState is rbpf.RaoBlackwellisedState
    assert adversary.rts_smooth is smoother.rts_smooth
    assert adversary.motion_noise is smoother.motion_noise
    assert adversary.belief_covariance is adversary.ParticleFilter.covariance
    for name in adversary.__all__:
        assert hasattr(adversary, name), name


def test_normalise_is_logsumexp_normalisation():
    log_w = np.array([[0.0, -1.0, -1000.0], [5.0, 5.0, 5.0]])
    out = adversary.normalise_log_weights(log_w.copy())
    np.testing.assert_allclose(out, log_w - logsumexp(log_w, axis=1, keepdims=True))
