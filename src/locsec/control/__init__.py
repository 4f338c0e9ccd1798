"""Secrecy controllers behind one interface (:class:`~locsec.control.base.Controller`)."""

from locsec.control.base import ControllerSettings, Decision
from locsec.control.baselines import NominalController, RandomController
from locsec.control.taylor import TaylorController, taylor_delta

__all__ = [
    "ControllerSettings",
    "Decision",
    "NominalController",
    "RandomController",
    "TaylorController",
    "taylor_delta",
]
