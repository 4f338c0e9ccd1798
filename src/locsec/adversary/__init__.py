"""The adversary's filters and smoother (Section IV; issue 10).

- :mod:`locsec.adversary.base`: :class:`AdversaryFilter`, what both particle filters share (the
  settings and their checks, the update, the step, the moments), generic in the filter's state
  (a :class:`Belief`: particles and log-weights); ``isinstance(x, AdversaryFilter)`` tells a
  locsec filter from another adversary.
- :mod:`locsec.adversary.bootstrap`: :class:`ParticleFilter`, the bootstrap particle filter over
  ``(p, v)`` (the letter's adversary), its :class:`FilterState`, and the settings the letter
  leaves open with their defaults.
- :mod:`locsec.adversary.rbpf`: :class:`RaoBlackwellisedFilter`, the marginalised particle filter
  (particles for the position, a Kalman filter for the velocity), the bootstrap filter's sibling
  with the same settings and methods, the stronger adversary per particle.
- :mod:`locsec.adversary.smoother`: :func:`rts_smooth`, a Rauch-Tung-Striebel smoother on either
  filter's Gaussian approximation, the smoothing adversary.

:func:`belief_covariance` (``ParticleFilter.covariance``) is the one way to get the covariance
``(R, 4, 4)`` of either filter's state.
"""

from locsec.adversary.base import AdversaryFilter, Belief
from locsec.adversary.bootstrap import (
    FilterState,
    InputKnowledge,
    ParticleFilter,
    effective_sample_size,
    normalise_log_weights,
)
from locsec.adversary.bootstrap import FloatArray as FloatArray
from locsec.adversary.bootstrap import PriorCenter as PriorCenter
from locsec.adversary.rbpf import RaoBlackwellisedFilter, RaoBlackwellisedState
from locsec.adversary.smoother import Smoothed, motion_noise, rts_smooth

#: The weighted covariance ``(R, 4, 4)`` of a :class:`FilterState` or of a
#: :class:`RaoBlackwellisedState` (its velocity covariance included).
belief_covariance = ParticleFilter.covariance

__all__ = [
    "AdversaryFilter",
    "Belief",
    "FilterState",
    "InputKnowledge",
    "ParticleFilter",
    "RaoBlackwellisedFilter",
    "RaoBlackwellisedState",
    "Smoothed",
    "belief_covariance",
    "effective_sample_size",
    "motion_noise",
    "normalise_log_weights",
    "rts_smooth",
]
