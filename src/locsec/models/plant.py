"""The plant: what a controller knows of the world (network, dynamics, nominal policy, the
mission's length and its constraints)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from locsec.models.dynamics import MotionModel
from locsec.models.network import Network
from locsec.models.policies import NominalPolicy

__all__ = ["Plant"]


@dataclass(frozen=True)
class Plant:
    """What a controller knows of the world: the network, the dynamics, the nominal policy.

    Parameters
    ----------
    network : Network
    dynamics : locsec.models.dynamics.MotionModel
        The agent's motion model: the double integrator of eq. (2) or a wheeled robot of
        :mod:`locsec.models.vehicles`.
    policy : NominalPolicy
    steps : int
        Number of control steps ``T`` of the mission (inputs ``u_0 .. u_{T-1}``).
    safety : locsec.models.safety.Safety, optional
        Keep-out zones, speed and input limits. The rollout applies them to every policy's
        change as a safety filter (:func:`locsec.sim.rollout.rollout`); None: none.
    node_uncertainty : locsec.models.uncertain.NodeUncertainty, optional
        How roughly the agent knows the nodes (footnote 1): ``network`` holds the nominal
        positions, and every Monte Carlo run draws its true nodes from this description.
        None: the nodes are known exactly (the letter).
    mission : locsec.models.mission.Mission, optional
        Where the mission must end (``arrive_within`` around ``goal``). The rollout keeps every
        controller to it (:func:`locsec.models.mission.mission_filter`); None: no requirement (the
        letter).
    """

    network: Network
    dynamics: MotionModel
    policy: NominalPolicy
    steps: int
    safety: Any = None
    node_uncertainty: Any = None
    mission: Any = None
