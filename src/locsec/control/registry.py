"""Controllers by name, as scenario files and the CLI select them."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from locsec.control.base import Controller, ControllerSettings
from locsec.control.baselines import NominalController, RandomController
from locsec.control.optimal import OptimalController
from locsec.control.taylor import TaylorController
from locsec.errors import ValidationError

__all__ = ["CONTROLLERS", "NO_ALPHA", "make_controller", "policy_label"]

#: name -> factory(settings, **options)
CONTROLLERS: dict[str, Callable[..., Controller]] = {
    "nominal": lambda settings, **kw: NominalController(settings, **kw),
    "random": lambda settings, **kw: RandomController(settings=settings, **kw),
    "taylor": lambda settings, **kw: TaylorController(settings, **kw),
    "exact": lambda settings, **kw: OptimalController(
        settings, **{"horizon": 1, **kw}, name="exact"
    ),
    "horizon": lambda settings, **kw: OptimalController(
        settings, **{"horizon": 5, **kw}, name="horizon"
    ),
    "expected": lambda settings, **kw: OptimalController(
        settings, **{"horizon": 1, "belief": "particles", **kw}, name="expected"
    ),
}


#: Controllers without a secrecy parameter: an alpha given to them would be ignored.
NO_ALPHA = frozenset({"nominal", "random"})


def policy_label(name: str, alpha: float) -> str:
    """``"taylor α=4.5"``; the bare name of a controller without a secrecy parameter."""
    return str(name) if name in NO_ALPHA else f"{name} α={float(alpha):g}"


def make_controller(name: str, settings: ControllerSettings, **options: Any) -> Controller:
    """Build the controller called ``name`` with shared ``settings`` and its own ``options``."""
    if name not in CONTROLLERS:
        raise ValidationError(
            "name", name, f"unknown controller; choose one of {sorted(CONTROLLERS)}"
        )
    try:
        return CONTROLLERS[name](settings, **options)
    except TypeError as exc:
        raise ValidationError("options", options, f"not options of {name!r} ({exc})") from None
