"""The Rao-Blackwellised filter needs eq. (2): it refuses a wheeled robot when it is built.

Root cause guarded: the refusal moved into the filter's narrowing of ``dynamics`` (typed
:class:`locsec.models.dynamics.MotionModel`) to the double integrator whose ``A`` it propagates
with; the filter must still refuse a robot at construction, not at its first prediction.
"""

from __future__ import annotations

import numpy as np
import pytest

from locsec.adversary import RaoBlackwellisedFilter
from locsec.errors import ValidationError
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.network import Network
from locsec.models.vehicles import KinematicBicycle, Unicycle

NETWORK = Network(np.array([[0.0, 10.0], [10.0, 0.0], [-10.0, -5.0]]), 1.0)


@pytest.mark.parametrize("robot", [Unicycle(), KinematicBicycle()], ids=["unicycle", "bicycle"])
def test_a_robot_is_refused_when_the_filter_is_built(robot):
    with pytest.raises(ValidationError, match="double-integrator motion model") as info:
        RaoBlackwellisedFilter(robot, NETWORK, n_particles=10)
    assert info.value.field == "filter"
    assert type(robot).__name__ in str(info.value)


def test_the_double_integrator_is_taken_and_predicts_with_its_a():
    dyn = DoubleIntegrator(dt=0.5, q=0.0)
    filt = RaoBlackwellisedFilter(dyn, NETWORK, n_particles=6, prior_std=np.zeros(4))
    rng = np.random.default_rng(0)
    state = filt.init(rng, 2, center=np.array([[1.0, 2.0, 3.0, 4.0], [0.0, 0.0, -1.0, 2.0]]))
    moved = filt.predict(state, np.array([[0.5, -0.5], [1.0, 0.0]]), rng)
    # With no disturbance and no prior spread: every particle at A x + B u (eq. (2)).
    expect = state.particles @ dyn.a.T + np.array([[[0, 0, 0.5, -0.5]], [[0, 0, 1.0, 0.0]]])
    np.testing.assert_allclose(moved.particles, expect, atol=1e-12)
