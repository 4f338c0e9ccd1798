"""The motion models' one declared type, :class:`locsec.models.dynamics.MotionModel`.

``Plant.dynamics`` and the adversary's filters hold the double integrator of eq. (2) or a wheeled
robot; the protocol names what they all read. Root cause of the gap it closes (issue 20, item 5):
``Plant.dynamics`` was typed as the double integrator while a scenario put a robot in it, hidden by
a ``type: ignore[arg-type]`` in ``Scenario.build_plant``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from locsec.config.scenario import letter_scenario, load_scenario
from locsec.models.dynamics import DoubleIntegrator, JacobianModel, MotionModel
from locsec.models.vehicles import KinematicBicycle, Unicycle

ROOT = Path(__file__).resolve().parents[2]
MODELS = [DoubleIntegrator(), Unicycle(), KinematicBicycle(wheelbase=2.0)]


@pytest.mark.parametrize("model", MODELS, ids=lambda m: type(m).__name__)
def test_every_motion_model_is_a_motion_model(model):
    assert isinstance(model, MotionModel)


@pytest.mark.parametrize("model", MODELS, ids=lambda m: type(m).__name__)
def test_what_the_protocol_names_has_the_shapes_it_says(model):
    """Batched over two leading axes; the position of a noise-free step is what
    ``predict_position(steps=1)`` predicts, and ``Q = L L^T``."""
    rng = np.random.default_rng(3)
    x = rng.normal(size=(3, 5, 4)) + np.array([0.0, 0.0, 0.3, 1.0])
    u = rng.normal(size=(3, 5, 2))
    assert model.step(x, u).shape == (3, 5, 4)
    assert model.step(x, u, rng.normal(size=(3, 5, 4))).shape == (3, 5, 4)
    np.testing.assert_allclose(model.predict_position(x, u, steps=1), model.step(x, u)[..., :2])
    assert model.position_jacobian(x, u).shape == (3, 5, 2, 2)
    np.testing.assert_allclose(model.noise_factor @ model.noise_factor.T, model.q, atol=1e-15)
    assert model.q.shape == (4, 4)
    assert model.dt > 0


def test_an_object_without_a_member_is_not_a_motion_model():
    class NoJacobian:
        dt = 1.0
        q = np.eye(4)
        noise_factor = np.eye(4)

        def step(self, x, u, noise=None):
            return x

        def predict_position(self, x, u, steps=2):
            return x[..., :2]

    assert not isinstance(NoJacobian(), MotionModel)


@pytest.mark.parametrize("name", ["letter", "unicycle"])
def test_the_plant_and_the_filter_hold_a_motion_model(name):
    scenario = (
        letter_scenario()
        if name == "letter"
        else load_scenario(ROOT / "scenarios" / f"{name}.toml")
    )
    plant = scenario.build_plant()
    kind = DoubleIntegrator if name == "letter" else Unicycle
    assert type(plant.dynamics) is kind
    assert isinstance(plant.dynamics, MotionModel)
    assert isinstance(scenario.build_adversary(plant).dynamics, MotionModel)


def test_the_robots_give_their_jacobians_and_eq2_its_matrices():
    assert isinstance(Unicycle(), JacobianModel)
    assert isinstance(KinematicBicycle(), JacobianModel)
    assert not isinstance(DoubleIntegrator(), JacobianModel)
