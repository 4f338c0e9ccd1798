"""An example locsec controller plugin: push the agent away from the node nearest to where the
adversary thinks it is (the README's ``AwayFromNearestNode``, as an installable package).

Installed (``pip install examples/locsec_plugin_example``), it is the controller ``keep-away``
of the entry-point group ``locsec.controllers``; without installing, a scenario can name it
``controller.name = "locsec_keepaway:KeepAway"`` with this folder's ``src`` on ``PYTHONPATH``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from locsec.control import ControllerSettings, Decision

__all__ = ["KeepAway"]


@dataclass(frozen=True)
class KeepAway:
    """``delta_t = alpha * gain * (p - s_nearest) / |p - s_nearest|`` for every run at once.

    locsec builds it as ``KeepAway(settings, **controller.options)``: ``settings.alpha`` is the
    scenario's ``controller.alpha`` (``--alpha``), ``gain`` an option (m/s^2 per unit of alpha).
    """

    settings: ControllerSettings = field(default_factory=ControllerSettings)
    gain: float = 0.1
    name: str = "keep-away"

    def __post_init__(self) -> None:
        if not np.isfinite(self.gain) or self.gain < 0:
            raise ValueError(f"gain must be a finite number >= 0, not {self.gain!r}")

    def decide(self, plant, t, x_ce, nominal, rng, memory=None, belief=None):
        nodes = np.asarray(plant.network.nodes, dtype=float)  # (S, 2)
        offsets = x_ce[:, None, :2] - nodes[None]  # (R, S, 2)
        nearest = offsets[np.arange(len(x_ce)), np.argmin(np.sum(offsets**2, axis=-1), axis=1)]
        norm = np.maximum(np.linalg.norm(nearest, axis=1, keepdims=True), 1e-9)
        return Decision(delta=self.settings.alpha * self.gain * nearest / norm)
