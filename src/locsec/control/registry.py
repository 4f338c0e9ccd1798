"""Controllers by name, as scenario files and the CLI select them."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

from locsec.control.base import Controller, ControllerSettings
from locsec.control.baselines import NominalController, RandomController
from locsec.control.optimal import OptimalController
from locsec.control.taylor import TaylorController
from locsec.errors import ValidationError

__all__ = [
    "CONTROLLERS",
    "NO_ALPHA",
    "PLANNING_CONTROLLERS",
    "controller_options",
    "make_controller",
    "policy_label",
]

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

#: Controllers that plan the mission's arrival themselves (a terminal constraint of their plan).
PLANNING_CONTROLLERS = frozenset({"exact", "horizon", "expected"})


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


def controller_options(controller: Any) -> dict[str, Any]:
    """What a controller actually runs with, beyond its name and alpha: its own options that
    differ from their defaults (a dataclass controller's fields), its box ``d_max`` and, for the
    controllers that have one, its ``objective`` (and ``target`` with the posterior objective).

    Rows of results are labelled from this, never from the request that built them (issue 19:
    a scenario's own ``objective = "posterior"`` once ran in rows labelled ``det_j``).
    """
    out: dict[str, Any] = {}
    if dataclasses.is_dataclass(controller):
        for f in dataclasses.fields(controller):
            if f.name in ("settings", "name") or not f.init:
                continue
            value = getattr(controller, f.name)
            default = f.default
            if default is dataclasses.MISSING and f.default_factory is not dataclasses.MISSING:
                default = f.default_factory()
            if isinstance(value, float) and isinstance(default, float):
                same = value == default or (math.isnan(value) and math.isnan(default))
            else:
                same = value == default
            if not same:
                out[f.name] = list(value) if isinstance(value, tuple) else value
        if hasattr(controller, "objective"):
            out["objective"] = controller.objective
            if controller.objective == "posterior":
                out["target"] = getattr(controller, "target", "final")
            else:
                out.pop("target", None)
    settings = getattr(controller, "settings", None)
    if settings is not None:
        out["d_max"] = float(settings.d_max)
    return out
