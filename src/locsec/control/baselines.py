"""Reference policies that are not optimisers: the nominal policy and the letter's random one."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from locsec.control.base import ControllerSettings, Decision
from locsec.core.streams import RandomSource
from locsec.errors import ValidationError, require_finite
from locsec.models.plant import Plant

__all__ = ["NominalController", "RandomController"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class NominalController:
    """No secrecy change: ``delta = 0`` (the nominal policy of Section II)."""

    settings: ControllerSettings = field(default_factory=lambda: ControllerSettings(alpha=0.0))
    name: str = "nominal"
    #: It never looks at the (emulated) adversary, so a rollout need not emulate it.
    uses_emulation = False

    def decide(
        self,
        plant: Plant,
        t: int,
        x_ce: FloatArray,
        nominal: FloatArray,
        rng: RandomSource,
        memory: Any = None,
        belief: Any = None,
    ) -> Decision:
        return Decision(np.zeros_like(nominal))


@dataclass(frozen=True)
class RandomController:
    """The letter's random policy (Section IV): IID Gaussian changes of the nominal input.

    Parameters
    ----------
    mean : (float, float)
        Mean of the change in x and y (the letter: ``(-0.5, 0)``).
    variance : (float, float)
        Variances of the change in x and y (the letter: ``(0.25, 0.01)``).
    """

    mean: tuple[float, float] = (-0.5, 0.0)
    variance: tuple[float, float] = (0.25, 0.01)
    settings: ControllerSettings = field(default_factory=lambda: ControllerSettings(alpha=0.0))
    name: str = "random"
    uses_emulation = False

    def __post_init__(self) -> None:
        mean = tuple(float(m) for m in self.mean)
        var = tuple(float(v) for v in self.variance)
        if len(mean) != 2 or len(var) != 2:
            raise ValidationError("random.mean/variance", (mean, var), "need two entries each")
        require_finite("random.mean", mean)
        require_finite("random.variance", var)
        if min(var) < 0:
            raise ValidationError("random.variance", var, "must be non-negative")
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "variance", var)

    def decide(
        self,
        plant: Plant,
        t: int,
        x_ce: FloatArray,
        nominal: FloatArray,
        rng: RandomSource,
        memory: Any = None,
        belief: Any = None,
    ) -> Decision:
        z = rng.standard_normal(np.shape(nominal))
        return Decision(np.asarray(self.mean) + np.sqrt(self.variance) * z)
