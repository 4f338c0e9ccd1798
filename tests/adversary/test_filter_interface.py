"""The adversary's two particle filters are siblings behind one interface (issue 20).

:class:`~locsec.adversary.ParticleFilter` and :class:`~locsec.adversary.RaoBlackwellisedFilter`
each subclass :class:`~locsec.adversary.AdversaryFilter` with their own state type; neither
subclasses the other. Code that runs either filter tells a locsec filter from another adversary
by ``isinstance(adversary, AdversaryFilter)``: the simulation's step must take the filter's own
(compiled) path for both, and the shared helpers must act on either state alike.
"""

from __future__ import annotations

import dataclasses
import inspect

import numpy as np
import pytest

from locsec.adversary import (
    AdversaryFilter,
    FilterState,
    ParticleFilter,
    RaoBlackwellisedFilter,
    RaoBlackwellisedState,
    kernels,
)
from locsec.adversary.base import resampled, reweighted_log_weights
from locsec.models.uncertain import RunNetwork
from locsec.sim import step as sim_step

KINDS = (ParticleFilter, RaoBlackwellisedFilter)


def _build(kind, plant, **settings):
    return kind(plant.dynamics, plant.network, n_particles=64, **settings)


def test_the_filters_are_siblings_not_parent_and_child():
    assert not issubclass(RaoBlackwellisedFilter, ParticleFilter)
    assert not issubclass(ParticleFilter, RaoBlackwellisedFilter)
    for kind in KINDS:
        assert issubclass(kind, AdversaryFilter)
        assert not inspect.isabstract(kind), kind.__abstractmethods__
    assert inspect.isabstract(AdversaryFilter)


def test_both_filters_have_the_same_settings(letter_plant):
    names = [f.name for f in dataclasses.fields(ParticleFilter)]
    assert names == [f.name for f in dataclasses.fields(RaoBlackwellisedFilter)]
    assert "network" in names and "_table" not in names  # the cached values are no settings
    bootstrap = _build(ParticleFilter, letter_plant, kernel="numpy")
    settings = {name: getattr(bootstrap, name) for name in names}
    assert isinstance(RaoBlackwellisedFilter(**settings), AdversaryFilter)


@pytest.mark.parametrize("kind", KINDS)
def test_the_simulation_step_takes_each_filters_own_step(kind, letter_plant, monkeypatch):
    """sim.step.step_and_moments and moments call the locsec filter's methods (the compiled
    kernel computes the moments in the step's pass), not the generic adversary's path."""
    calls = []
    own_step, own_moments = kind.step_and_moments, kind.moments

    def spy_step(self, *args, **kwargs):
        calls.append("step_and_moments")
        return own_step(self, *args, **kwargs)

    def spy_moments(self, *args, **kwargs):
        calls.append("moments")
        return own_moments(self, *args, **kwargs)

    monkeypatch.setattr(kind, "step_and_moments", spy_step)
    monkeypatch.setattr(kind, "moments", spy_moments)
    pf = _build(kind, letter_plant)
    rng = np.random.default_rng(3)
    belief = pf.init(rng, 2)
    ranges = np.full((2, letter_plant.network.n_nodes), 5.0)
    new, mean, cov = sim_step.step_and_moments(pf, belief, np.zeros((2, 2)), ranges, rng)
    assert calls[:1] == ["step_and_moments"] and type(new) is type(belief)
    calls.clear()
    again_mean, again_cov = sim_step.moments(pf, new)
    assert calls == ["moments"]
    np.testing.assert_array_equal(again_mean, mean)
    np.testing.assert_array_equal(again_cov, cov)


@pytest.mark.parametrize("kind", KINDS)
def test_uncertain_nodes_take_either_filter(kind, letter_plant):
    pf = _build(kind, letter_plant)
    nodes = np.broadcast_to(letter_plant.network.nodes, (3, *letter_plant.network.nodes.shape))
    moved = sim_step.with_true_nodes(pf, nodes)
    assert type(moved) is kind and isinstance(moved.network, RunNetwork)


def test_an_adversary_that_is_no_locsec_filter_is_refused_uncertain_nodes(letter_plant):
    class Other:
        network = letter_plant.network

    with pytest.raises(Exception, match="ParticleFilter or RaoBlackwellisedFilter"):
        sim_step.with_true_nodes(Other(), np.zeros((1, 3, 2)))


def test_the_shared_reweighting_is_bayes_rule_in_log_space():
    log_w = np.log(np.array([[0.5, 0.25, 0.25], [0.2, 0.3, 0.5]]))
    loglik = np.array([[0.0, np.log(2.0), -np.inf], [-np.inf, -np.inf, -np.inf]])
    out = reweighted_log_weights(log_w.copy(), loglik)
    np.testing.assert_allclose(np.exp(out[0]), [0.5, 0.5, 0.0], atol=1e-15)
    np.testing.assert_allclose(out[1], log_w[1])  # a run that sees nothing keeps its weights


@pytest.mark.parametrize("kind", KINDS)
def test_resampling_moves_the_particles_of_either_state_alike(kind, letter_plant):
    """The two filters resample through one helper: the same ancestors for the same uniforms,
    and the Rao-Blackwellised state keeps its velocity covariance."""
    pf = _build(kind, letter_plant, ess_threshold=0.9)
    rng = np.random.default_rng(11)
    x = rng.standard_normal((2, 64, 4))
    log_w = np.log(np.full((2, 64), 1.0 / 64))
    log_w[1] = np.log(rng.dirichlet(np.full(64, 0.05)))  # run 1 degenerates: it resamples
    state: FilterState | RaoBlackwellisedState
    if kind is RaoBlackwellisedFilter:
        state = RaoBlackwellisedState(x.copy(), log_w.copy(), np.broadcast_to(np.eye(2), (2, 2, 2)))
    else:
        state = FilterState(x.copy(), log_w.copy())
    out = pf.resample(state, np.random.default_rng(5))
    want = resampled(pf, x.copy(), log_w.copy(), np.random.default_rng(5), False, False)
    assert want is not None
    np.testing.assert_array_equal(out.particles, want[0])
    np.testing.assert_array_equal(out.log_weights, want[1])
    np.testing.assert_array_equal(out.particles[0], x[0])  # run 0 (ESS = N) kept as it was
    assert not np.array_equal(out.particles[1], x[1])
    if isinstance(out, RaoBlackwellisedState):
        assert out.velocity_covariance is state.velocity_covariance
    # No run below the threshold: nothing resampled, the helper says so.
    assert resampled(pf, x, np.log(np.full((2, 64), 1.0 / 64)), rng, False, False) is None


def test_sample_states_draws_velocities_with_the_shared_psd_factor():
    """The Rao-Blackwellised filter's velocity draws use locsec.core.linalg.psd_root:
    ``m + L z`` with ``L L^T = P`` (a rank-one ``P`` included)."""
    rng = np.random.default_rng(2)
    cov = np.array([[[0.04, 0.01], [0.01, 0.09]], [[0.01, 0.01], [0.01, 0.01]]])
    x = rng.standard_normal((2, 5, 4))
    state = RaoBlackwellisedState(x, np.log(np.full((2, 5), 0.2)), cov)
    out = RaoBlackwellisedFilter.sample_states(state, np.random.default_rng(9))
    z = np.random.default_rng(9).standard_normal((2, 5, 2))
    for r in range(2):
        w, v = np.linalg.eigh(cov[r])
        factor = v @ np.diag(np.sqrt(np.clip(w, 0.0, None)))
        np.testing.assert_allclose(factor @ factor.T, cov[r], atol=1e-15)
        np.testing.assert_allclose(out.particles[r, :, 2:], x[r, :, 2:] + z[r] @ factor.T)
    np.testing.assert_array_equal(out.particles[..., :2], x[..., :2])


@pytest.mark.skipif(not kernels.available(), reason="numba not installed")
@pytest.mark.parametrize("kind", KINDS)
def test_the_compiled_step_is_the_shared_steps_compiled_path(kind, letter_plant):
    """With kernel="numba" the shared step runs the filter's compiled pass; its moments equal
    (to rounding) the NumPy moments of the state it returns."""
    pf = _build(kind, letter_plant, kernel="numba")
    rng = np.random.default_rng(4)
    belief = pf.init(rng, 3)
    ranges = np.full((3, letter_plant.network.n_nodes), 6.0)
    new, mean, cov = pf.step_and_moments(belief, np.ones((3, 2)), ranges, rng)
    np.testing.assert_allclose(mean, AdversaryFilter.estimate(new), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(cov, AdversaryFilter.covariance(new), rtol=1e-8, atol=1e-12)
