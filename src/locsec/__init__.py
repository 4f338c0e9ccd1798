"""locsec: location secrecy by trajectory control.

The names a user needs, importable from the package itself (each loaded on first use, so that
``import locsec`` stays fast and the command line's interrupt handlers come first)::

    import locsec

    scenario = locsec.letter_scenario()  # or locsec.load_scenario("my.toml")
    plant = scenario.build_plant()
    result = locsec.rollout(plant, scenario.build_controller(), scenario.build_adversary(plant),
                            scenario.build_start(), runs=100, seed=0)
    locsec.metrics.adversary_rmse(result)

``letter_scenario``, ``load_scenario``, ``parse_scenario``, ``Scenario``
(:mod:`locsec.config.scenario`); ``rollout``, ``observe`` (:mod:`locsec.sim.rollout`);
``Rollout`` (:mod:`locsec.sim.results`); ``metrics`` (:mod:`locsec.sim.metrics`); ``Network``
(:mod:`locsec.models.network`); the sensor models ``Range``, ``Bearing``, ``RSS``, ``TDOA``
(:mod:`locsec.core.sensing`); ``fisher`` (:mod:`locsec.core.fisher`); ``ValidationError``,
``LocsecError`` (:mod:`locsec.errors`); ``__version__`` (the package metadata).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from locsec.version import __version__

#: ``name -> (module, attribute)``; attribute None: the module itself.
_PUBLIC: dict[str, tuple[str, str | None]] = {
    "letter_scenario": ("locsec.config.scenario", "letter_scenario"),
    "load_scenario": ("locsec.config.scenario", "load_scenario"),
    "parse_scenario": ("locsec.config.scenario", "parse_scenario"),
    "Scenario": ("locsec.config.scenario", "Scenario"),
    "rollout": ("locsec.sim.rollout", "rollout"),
    "observe": ("locsec.sim.rollout", "observe"),
    "Rollout": ("locsec.sim.results", "Rollout"),
    "metrics": ("locsec.sim.metrics", None),
    "Network": ("locsec.models.network", "Network"),
    "Range": ("locsec.core.sensing", "Range"),
    "Bearing": ("locsec.core.sensing", "Bearing"),
    "RSS": ("locsec.core.sensing", "RSS"),
    "TDOA": ("locsec.core.sensing", "TDOA"),
    "fisher": ("locsec.core.fisher", None),
    "ValidationError": ("locsec.errors", "ValidationError"),
    "LocsecError": ("locsec.errors", "LocsecError"),
}

__all__ = [
    "RSS",
    "TDOA",
    "Bearing",
    "LocsecError",
    "Network",
    "Range",
    "Rollout",
    "Scenario",
    "ValidationError",
    "__version__",
    "fisher",
    "letter_scenario",
    "load_scenario",
    "metrics",
    "observe",
    "parse_scenario",
    "rollout",
]

if TYPE_CHECKING:  # what type checkers and IDEs see; at run time, __getattr__ loads them
    from locsec.config.scenario import Scenario, letter_scenario, load_scenario, parse_scenario
    from locsec.core import fisher
    from locsec.core.sensing import RSS, TDOA, Bearing, Range
    from locsec.errors import LocsecError, ValidationError
    from locsec.models.network import Network
    from locsec.sim import metrics
    from locsec.sim.results import Rollout
    from locsec.sim.rollout import observe, rollout


def __getattr__(name: str) -> Any:
    """Load a public name on first use (PEP 562)."""
    try:
        module, attribute = _PUBLIC[name]
    except KeyError:
        raise AttributeError(f"module 'locsec' has no attribute {name!r}") from None
    loaded = importlib.import_module(module)
    value = loaded if attribute is None else getattr(loaded, attribute)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_PUBLIC))
