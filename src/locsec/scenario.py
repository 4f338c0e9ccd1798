"""Scenario files (TOML, validated at load) and the built-in ``letter`` scenario (Section IV).

A scenario file has these tables (every field but ``network.nodes`` has a default; see
``scenarios/letter.toml`` for a complete example)::

    name = "letter"
    steps = 10                       # control steps T
    start = [0.0, 0.0, 0.0, 0.0]     # (px, py, vx, vy)

    [network]
    nodes = [[5.0, 3.0], [5.0, 10.0], [10.0, 10.0]]
    sigma = 1.0                      # range noise std: one value or one per node

    [dynamics]
    dt = 1.0
    q = 1e-4                         # Q: scalar (x I), 4 diagonal entries or a 4x4 matrix

    [nominal]
    kind = "schedule"                # or "waypoints"
    schedule = [{start = 0, u = [0.5, 0.5]}, {start = 6, u = [0.9, -1.8]}]

    [adversary]
    particles = 1000
    ...

    [controller]
    name = "taylor"
    alpha = 1.0
    d_max = inf

    [random]                         # the letter's random baseline
    [monte_carlo]
    runs = 100
    seed = 0

Loading raises :class:`locsec.errors.ValidationError` naming the first bad field with its path in
the file (e.g. ``network.sigma[1]``) and its value.
"""

from __future__ import annotations

import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import pydantic
import tomli_w
from pydantic import BaseModel, ConfigDict, Field, StrictInt, field_validator

from locsec.adversary import ParticleFilter
from locsec.control.base import Controller, ControllerSettings, Plant
from locsec.control.baselines import NominalController, RandomController
from locsec.control.registry import CONTROLLERS, make_controller
from locsec.dynamics import DoubleIntegrator
from locsec.errors import MISSING, LocsecError, ValidationError
from locsec.network import Network
from locsec.policies import NominalPolicy, Schedule, WaypointTracker

__all__ = ["Scenario", "letter_scenario", "load_scenario", "parse_scenario"]

Finite = Annotated[float, Field(allow_inf_nan=False)]
Vec2 = tuple[Finite, Finite]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class NetworkSpec(_Model):
    """``[network]``: node positions and range noise (eq. (1))."""

    nodes: list[Vec2]
    sigma: Finite | list[Finite] = 1.0
    rii: Finite | list[Finite] | None = None


class DynamicsSpec(_Model):
    """``[dynamics]``: eq. (2)."""

    dt: Finite = 1.0
    q: Finite | list[Finite] | list[list[Finite]] = 1e-4


class SegmentSpec(_Model):
    start: StrictInt
    u: Vec2


class NominalSpec(_Model):
    """``[nominal]``: a time schedule (the letter) or waypoint-tracking state feedback."""

    kind: Literal["schedule", "waypoints"] = "schedule"
    schedule: list[SegmentSpec] = Field(
        default_factory=lambda: [
            SegmentSpec(start=0, u=(0.5, 0.5)),
            SegmentSpec(start=6, u=(0.9, -1.8)),
        ]
    )
    waypoints: list[Vec2] = Field(default_factory=list)
    arrive_by: list[StrictInt] = Field(default_factory=list)
    gain: Finite = 0.3
    damping: Finite = 0.8
    u_max: Finite = 2.0


class AdversarySpec(_Model):
    """``[adversary]``: the particle filter's settings (see :mod:`locsec.adversary`)."""

    particles: StrictInt = 8000
    prior_mean: list[Finite] | None = None
    prior_std: list[Finite] = Field(default_factory=lambda: [1.0, 1.0, 0.1, 0.1])
    input_knowledge: Literal["applied", "nominal", "none"] = "applied"
    unknown_input_std: Finite = 0.5
    resampling: Literal["systematic", "multinomial", "residual"] = "systematic"
    ess_threshold: Finite = 0.5
    roughening: Finite = 0.0
    kernel: Literal["numpy", "numba"] = "numpy"


class ControllerSpec(_Model):
    """``[controller]``: which secrecy controller, and its settings."""

    name: str = "taylor"
    alpha: Finite = 1.0
    d_max: Annotated[float, Field(allow_inf_nan=True)] = math.inf
    certainty_equivalent: Literal["adversary", "own"] = "adversary"
    options: dict[str, Any] = Field(default_factory=dict)

    @field_validator("name")
    @classmethod
    def _known(cls, name: str) -> str:
        if name not in CONTROLLERS:
            raise ValueError(f"unknown controller; choose one of {sorted(CONTROLLERS)}")
        return name

    @field_validator("d_max")
    @classmethod
    def _not_nan(cls, value: float) -> float:
        if math.isnan(value):
            raise ValueError("must be a number >= 0 (inf for no bound), not nan")
        return value


class RandomSpec(_Model):
    """``[random]``: the letter's random baseline (mean and variance of the change)."""

    mean: Vec2 = (-0.5, 0.0)
    variance: Vec2 = (0.25, 0.01)


class MonteCarloSpec(_Model):
    """``[monte_carlo]``: runs, seed and the agent's own localisation error."""

    runs: StrictInt = 100
    seed: StrictInt = 0
    self_localization_std: Finite = 0.0


class Scenario(_Model):
    """A whole scenario: the network, the agent, the adversary, the controller, the runs."""

    name: str = "scenario"
    description: str = ""
    steps: StrictInt = 10
    start: list[Finite] = Field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])
    network: NetworkSpec
    dynamics: DynamicsSpec = Field(default_factory=DynamicsSpec)
    nominal: NominalSpec = Field(default_factory=NominalSpec)
    adversary: AdversarySpec = Field(default_factory=AdversarySpec)
    controller: ControllerSpec = Field(default_factory=ControllerSpec)
    random: RandomSpec = Field(default_factory=RandomSpec)
    monte_carlo: MonteCarloSpec = Field(default_factory=MonteCarloSpec)

    # -- building the library objects ---------------------------------------------------------
    def build_network(self) -> Network:
        with _field_prefix("network"):
            return Network(
                np.array(self.network.nodes, dtype=float).reshape(-1, 2),
                self.network.sigma,
                self.network.rii,
            )

    def build_dynamics(self) -> DoubleIntegrator:
        with _field_prefix("dynamics"):
            return DoubleIntegrator(self.dynamics.dt, np.array(self.dynamics.q, dtype=float))

    def build_policy(self) -> NominalPolicy:
        spec = self.nominal
        with _field_prefix("nominal"):
            if spec.kind == "schedule":
                if not spec.schedule:
                    raise ValidationError("schedule", [], "needs at least one segment")
                starts = [seg.start for seg in spec.schedule]
                if starts[0] != 0:
                    raise ValidationError(
                        "schedule[0].start",
                        starts[0],
                        "must be 0 so that the schedule covers step 0",
                    )
                for k, s in enumerate(starts):
                    if s >= self.steps:
                        raise ValidationError(
                            f"schedule[{k}].start",
                            s,
                            f"is beyond the horizon (steps = {self.steps})",
                        )
                return Schedule(tuple(starts), np.array([seg.u for seg in spec.schedule]))
            if not spec.waypoints:
                raise ValidationError("waypoints", [], "needs at least one waypoint")
            return WaypointTracker(
                np.array(spec.waypoints), tuple(spec.arrive_by), spec.gain, spec.damping, spec.u_max
            )

    def build_plant(self) -> Plant:
        """Network, dynamics and nominal policy for :func:`locsec.simulate.rollout`."""
        if self.steps < 1:
            raise ValidationError("steps", self.steps, "must be a positive integer")
        return Plant(self.build_network(), self.build_dynamics(), self.build_policy(), self.steps)

    def build_start(self) -> np.ndarray:
        if len(self.start) != 4:
            raise ValidationError("start", self.start, "must have 4 entries (px, py, vx, vy)")
        return np.array(self.start, dtype=float)

    def build_adversary(
        self, plant: Plant | None = None, particles: int | None = None
    ) -> ParticleFilter:
        """The adversary's particle filter (prior mean: the true start unless given)."""
        plant = plant or self.build_plant()
        spec = self.adversary
        mean = self.build_start() if spec.prior_mean is None else spec.prior_mean
        with _field_prefix("adversary"):
            return ParticleFilter(
                plant.dynamics,
                plant.network,
                n_particles=spec.particles if particles is None else particles,
                prior_mean=np.array(mean, dtype=float),
                prior_std=np.array(spec.prior_std, dtype=float),
                input_knowledge=spec.input_knowledge,
                unknown_input_std=spec.unknown_input_std,
                resampling=spec.resampling,
                ess_threshold=spec.ess_threshold,
                roughening=spec.roughening,
                kernel=spec.kernel,
            )

    def build_controller(
        self, name: str | None = None, alpha: float | None = None, **options: Any
    ) -> Controller:
        """The scenario's secrecy controller, optionally with another name or alpha."""
        spec = self.controller
        with _field_prefix("controller"):
            settings = ControllerSettings(
                alpha=spec.alpha if alpha is None else alpha,
                d_max=spec.d_max,
                certainty_equivalent=spec.certainty_equivalent,
            )
            return make_controller(name or spec.name, settings, **{**spec.options, **options})

    def build_random(self) -> RandomController:
        with _field_prefix("random"):
            return RandomController(self.random.mean, self.random.variance)

    def build_nominal(self) -> NominalController:
        return NominalController()

    def check(self) -> None:
        """Build every object once so that every field is checked; raise on the first bad one."""
        if self.monte_carlo.runs < 1:
            raise ValidationError("monte_carlo.runs", self.monte_carlo.runs, "must be >= 1")
        if self.monte_carlo.seed < 0:
            raise ValidationError("monte_carlo.seed", self.monte_carlo.seed, "must be >= 0")
        if self.monte_carlo.self_localization_std < 0:
            raise ValidationError(
                "monte_carlo.self_localization_std",
                self.monte_carlo.self_localization_std,
                "must be >= 0",
            )
        plant = self.build_plant()
        self.build_start()
        self.build_adversary(plant)
        self.build_controller()
        self.build_random()

    # -- files ---------------------------------------------------------------------------------
    def to_toml(self) -> str:
        """The scenario as TOML text (``parse_scenario(s.to_toml()) == s``)."""
        return tomli_w.dumps(_plain(self.model_dump(exclude_none=True)))

    def with_updates(self, updates: dict[str, Any]) -> Scenario:
        """A validated copy with dotted-path fields replaced, e.g. ``{"controller.alpha": 2}``."""
        data = self.model_dump(exclude_none=True)
        for path, value in updates.items():
            node = data
            *parents, leaf = path.split(".")
            for key in parents:
                node = node.setdefault(key, {})
                if not isinstance(node, dict):
                    raise ValidationError(path, value, "is not a scenario field")
            node[leaf] = value
        return parse_scenario_data(data)


class _field_prefix:
    """Context manager: prefix the field of a :class:`ValidationError` with a table name."""

    def __init__(self, prefix: str) -> None:
        self.prefix = prefix

    def __enter__(self) -> None:
        return None

    def __exit__(self, exc_type: Any, exc: BaseException | None, tb: Any) -> None:
        if isinstance(exc, ValidationError) and not exc.field.startswith(self.prefix + "."):
            raise ValidationError(f"{self.prefix}.{exc.field}", exc.value, exc.reason) from None


def _plain(value: Any) -> Any:
    """Tuples to lists, recursively, for the TOML writer."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


_TYPE_NAMES = {"float", "int", "str", "bool", "dict", "list", "tuple"}


def _loc_path(loc: tuple[Any, ...]) -> str:
    """``("network", "sigma", "list[float]", 1)`` -> ``"network.sigma[1]"``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif not str(part).isidentifier() or part in _TYPE_NAMES:
            continue  # pydantic names the union member here; the user does not need it
        else:
            out += ("." if out else "") + str(part)
    return out or "(file)"


def parse_scenario_data(data: Any) -> Scenario:
    """Validate a dict (e.g. parsed TOML) into a :class:`Scenario`, checking every field."""
    if not isinstance(data, dict):
        raise ValidationError("(file)", type(data).__name__, "must be a table of settings")
    try:
        scenario = Scenario.model_validate(data)
    except pydantic.ValidationError as exc:
        errors = exc.errors()
        # A union reports once per member; the most specific (deepest) location is the useful one.
        first = max(errors, key=lambda e: (len(e["loc"]), e["type"] != "missing"))
        more = len({_loc_path(e["loc"]) for e in errors}) - 1
        reason = first["msg"].removeprefix("Value error, ")
        reason = reason[0].lower() + reason[1:]
        if first["type"] == "missing":
            raise ValidationError(
                _loc_path(first["loc"]), MISSING, "is missing (a required field)"
            ) from None
        if first["type"] == "extra_forbidden":
            reason = "is not a known field"
        if more > 0:
            reason += f" (and {more} more problem{'s' if more > 1 else ''})"
        raise ValidationError(_loc_path(first["loc"]), first.get("input"), reason) from None
    scenario.check()
    return scenario


def parse_scenario(text: str) -> Scenario:
    """Parse and validate TOML text into a :class:`Scenario`."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValidationError("(file)", "(TOML)", f"is not valid TOML: {exc}") from None
    return parse_scenario_data(data)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; ``"letter"`` names the built-in scenario."""
    if str(path) == "letter":
        return letter_scenario()
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise LocsecError(f"{path}: no such scenario file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise LocsecError(f"{path}: cannot read the scenario file ({exc})") from None
    try:
        return parse_scenario(text)
    except ValidationError as exc:
        raise ValidationError(f"{path}: {exc.field}", exc.value, exc.reason) from None


def letter_scenario() -> Scenario:
    """The case study of Section IV (the built-in scenario ``letter``)."""
    text = resources.files("locsec").joinpath("scenarios/letter.toml").read_text(encoding="utf-8")
    return parse_scenario(text)
