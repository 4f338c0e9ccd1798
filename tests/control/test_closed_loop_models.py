"""The optimal controllers' closed-loop prediction over every motion model.

:func:`locsec.control.prediction.closed_loop` takes eq. (2)'s constant ``A, B`` or, for any
other model, the Jacobians of a :class:`locsec.models.dynamics.JacobianModel` (the wheeled
robots), and refuses a motion model that has neither. Root cause guarded: the choice was made
with ``hasattr(dynamics, "input_jacobian")`` on an untyped ``dynamics``; it is now an
``isinstance`` that narrows the type, and must keep the robots' sensitivities exact.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from locsec.config.scenario import load_scenario
from locsec.control.prediction import closed_loop
from locsec.errors import ValidationError
from locsec.models.dynamics import DoubleIntegrator, MotionModel
from locsec.models.vehicles import KinematicBicycle, Unicycle

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def plant():
    return load_scenario(ROOT / "scenarios" / "unicycle.toml").build_plant()


class NoJacobians:
    """A motion model (eq. (2)'s step) that gives no Jacobians and is not the double integrator."""

    def __init__(self) -> None:
        self.inner = DoubleIntegrator()
        self.dt, self.q, self.noise_factor = self.inner.dt, self.inner.q, self.inner.noise_factor

    def step(self, x, u, noise=None):
        return self.inner.step(x, u, noise)

    def predict_position(self, x, u, steps=2):
        return self.inner.predict_position(x, u, steps)

    def position_jacobian(self, x, u):
        return self.inner.position_jacobian(x, u)


def test_a_motion_model_without_jacobians_is_refused(plant):
    model = NoJacobians()
    assert isinstance(model, MotionModel)
    x = np.array([[0.0, 0.0, 0.0, 1.0]])
    with pytest.raises(ValidationError, match="needs the dynamics' state and input Jacobians"):
        closed_loop(replace(plant, dynamics=model), 0, x, np.zeros((1, 2)), np.zeros((1, 3, 2)))


@pytest.mark.parametrize(
    "robot", [Unicycle(), KinematicBicycle(wheelbase=1.5)], ids=["unicycle", "bicycle"]
)
def test_a_robots_sensitivities_are_the_derivatives_of_its_path(plant, robot):
    """``d x_{t+k} / d delta_{t+i}`` against central differences of the noise-free closed loop
    (the heading tracker reacting from the next step on), at 3 random states."""
    plant = replace(plant, dynamics=robot)
    rng = np.random.default_rng(11)
    t, window = 4, 3
    x = np.column_stack(
        [
            rng.uniform(2, 6, 3),
            rng.uniform(-1, 1, 3),
            rng.uniform(-0.3, 0.3, 3),
            rng.uniform(0.8, 1.4, 3),
        ]
    )
    nominal = plant.policy(t, x)
    deltas = 0.05 * rng.standard_normal((3, window, 2))
    sens = closed_loop(plant, t, x, nominal, deltas)[1]
    h = 1e-6
    for i in range(window):
        for c in range(2):
            e = np.zeros_like(deltas)
            e[:, i, c] = h
            up = closed_loop(plant, t, x, nominal, deltas + e)[0]
            down = closed_loop(plant, t, x, nominal, deltas - e)[0]
            np.testing.assert_allclose(sens[:, :, i, :, c], (up - down) / (2 * h), atol=1e-5)
    assert np.abs(sens).max() > 0.1  # the inputs move the path
