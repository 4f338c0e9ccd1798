"""Controllers by name, as scenario files and the CLI select them.

A name is one of the built-in controllers (:data:`CONTROLLERS`), the name of a plugin (an entry
point of the group :data:`ENTRY_POINT_GROUP`, ``locsec.controllers``, in an installed package), or
``"package.module:Class"``. A plugin is called as ``Class(settings, **options)``
(:class:`~locsec.control.base.ControllerSettings` and the scenario's ``controller.options``) and
must return a controller (``name``, ``settings``, ``decide``:
:class:`~locsec.control.base.Controller`); it runs wrapped in :class:`PluginController`, which
checks every decision's shape.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from locsec.control.base import Controller, ControllerSettings, Decision
from locsec.control.baselines import NominalController, RandomController
from locsec.control.optimal import OptimalController
from locsec.control.taylor import TaylorController
from locsec.core.streams import RandomSource
from locsec.errors import ValidationError

__all__ = [
    "CONTROLLERS",
    "ENTRY_POINT_GROUP",
    "NO_ALPHA",
    "PLANNING_CONTROLLERS",
    "PluginController",
    "check_controller_name",
    "controller_factory",
    "controller_options",
    "make_controller",
    "plugin_names",
    "policy_label",
    "probe_controller",
]

#: The entry-point group of controller plugins (``[project.entry-points."locsec.controllers"]``).
ENTRY_POINT_GROUP = "locsec.controllers"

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


def plugin_names() -> list[str]:
    """The names of the installed controller plugins (entry points of :data:`ENTRY_POINT_GROUP`)."""
    from importlib.metadata import entry_points

    return sorted({ep.name for ep in entry_points(group=ENTRY_POINT_GROUP)})


def _unknown(name: str) -> ValidationError:
    plugins = plugin_names()
    return ValidationError(
        "name",
        name,
        f"unknown controller; choose one of {sorted(CONTROLLERS)}, an installed plugin "
        f"({', '.join(plugins) if plugins else f'none in the entry points {ENTRY_POINT_GROUP!r}'})"
        " or package.module:Class",
    )


@functools.lru_cache(maxsize=64)  # a sweep parses the same name at every point (errors: not cached)
def controller_factory(name: str) -> Callable[..., Any]:
    """What builds the controller ``name``: ``factory(settings, **options)``.

    Raises
    ------
    ValidationError
        ``name`` (field ``"name"``) is no built-in controller nor an installed plugin, its module
        cannot be imported, it has no such attribute, or that is not a controller class (no
        ``decide`` method).
    """
    if name in CONTROLLERS:
        return CONTROLLERS[name]
    if not isinstance(name, str) or not name.strip():
        raise _unknown(name)
    if ":" in name:
        module, _, attribute = name.partition(":")
        if not module or not attribute:
            raise ValidationError("name", name, "give a plugin as package.module:Class")
        try:
            found: Any = importlib.import_module(module)
        except Exception as exc:  # a user's module: any error of its import is its own
            raise ValidationError(
                "name", name, f"cannot import module {module!r} ({type(exc).__name__}: {exc})"
            ) from None
        for part in attribute.split("."):
            if not hasattr(found, part):
                raise ValidationError("name", name, f"module {module!r} has no {attribute!r}")
            found = getattr(found, part)
    else:
        from importlib.metadata import entry_points

        points = [ep for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name == name]
        if not points:
            raise _unknown(name)
        try:
            found = points[0].load()
        except Exception as exc:
            raise ValidationError(
                "name",
                name,
                f"the plugin {points[0].value!r} does not load ({type(exc).__name__}: {exc})",
            ) from None
    if not callable(found) or not callable(getattr(found, "decide", None)):
        raise ValidationError(
            "name",
            name,
            f"not a controller class: {getattr(found, '__name__', type(found).__name__)} has "
            "no decide method (a plugin is called as Class(settings, **options) and has name, "
            "settings and decide(plant, t, x_ce, nominal, rng, memory, belief) -> Decision)",
        )
    return found


def check_controller_name(name: str, field: str = "name") -> None:
    """Refuse (``ValidationError`` naming ``field``) a name :func:`controller_factory` cannot
    resolve."""
    try:
        controller_factory(name)
    except ValidationError as exc:
        raise exc.renamed(field) from None


def make_controller(name: str, settings: ControllerSettings, **options: Any) -> Controller:
    """Build the controller called ``name`` with shared ``settings`` and its own ``options``
    (a plugin: wrapped in :class:`PluginController`)."""
    factory = controller_factory(name)
    try:
        controller = factory(settings, **options)
    except TypeError as exc:
        raise ValidationError("options", options, f"not options of {name!r} ({exc})") from None
    except ValidationError:
        raise
    except Exception as exc:  # a plugin's own refusal
        if name in CONTROLLERS:
            raise
        raise ValidationError(
            "name", name, f"{name}(settings, **options) failed: {type(exc).__name__}: {exc}"
        ) from None
    if name in CONTROLLERS:
        return controller
    if not isinstance(getattr(controller, "settings", None), ControllerSettings):
        raise ValidationError(
            "name", name, "the plugin's controller has no settings (a ControllerSettings)"
        )
    if not callable(getattr(controller, "decide", None)):
        raise ValidationError("name", name, "the plugin's controller has no decide method")
    return PluginController(controller, name)


class PluginController:
    """A plugin's controller, its decisions checked: a :class:`~locsec.control.base.Decision`
    whose ``delta`` has one finite change per run, shape ``(R, 2)``; anything else is a
    ``ValidationError`` naming ``controller.name`` (not a broadcast into the wrong runs).

    Its ``name`` is the name it was selected by (the scenario's ``controller.name``); every
    other attribute is the plugin controller's own.
    """

    def __init__(self, inner: Any, name: str) -> None:
        self.inner = inner
        self.name = name

    @property
    def settings(self) -> ControllerSettings:
        return self.inner.settings

    def __getattr__(self, attribute: str) -> Any:
        if attribute == "inner":  # not yet set (e.g. while unpickling)
            raise AttributeError(attribute)
        return getattr(self.inner, attribute)

    def decide(
        self,
        plant: Any,
        t: int,
        x_ce: Any,
        nominal: Any,
        rng: RandomSource,
        memory: Any = None,
        belief: Any = None,
        **extra: Any,
    ) -> Decision:
        """The plugin's decision, checked (see the class)."""
        decision = self.inner.decide(plant, t, x_ce, nominal, rng, memory, belief, **extra)
        where = f"{self.name}: decide at t = {t}"
        if not isinstance(decision, Decision):
            raise ValidationError(
                "controller.name",
                self.name,
                f"{where} returned a {type(decision).__name__}, not a locsec.control.Decision",
            )
        runs = np.shape(x_ce)[0]
        try:
            delta = np.asarray(decision.delta, dtype=float)
        except (TypeError, ValueError):
            delta = np.asarray(None)
        if delta.shape != (runs, 2):
            raise ValidationError(
                "controller.name",
                self.name,
                f"{where} returned a delta of shape {delta.shape}, not ({runs}, 2) "
                "(one change of the nominal input per run)",
            )
        if not np.all(np.isfinite(delta)):
            raise ValidationError(
                "controller.name", self.name, f"{where} returned a non-finite delta"
            )
        return decision._replace(delta=delta)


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


def probe_controller(controller: Any, plant: Any, state: Any, runs: int = 3) -> None:
    """One decision of a plugin's controller at ``t = 0`` from ``state`` (for ``runs`` runs at
    once), before a study starts: a decision of the wrong shape fails now (the
    :class:`PluginController` check), not after the other controllers' rollouts. The built-in
    controllers are not probed."""
    if not isinstance(controller, PluginController):
        return
    x_ce = np.repeat(np.asarray(state, dtype=float).reshape(1, -1), runs, axis=0)
    controller.decide(plant, 0, x_ce, np.zeros((runs, 2)), np.random.default_rng(0))
