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

Loading raises :class:`locsec.errors.ValidationError` listing every problem on one line, each
with its path in the file (e.g. ``network.sigma[1]``, ``network."d max"``) and its value. Numbers
are strict (a boolean or a string is not a number; an integer is a float) and bounded
(:data:`locsec.checks.BOUNDS`); a file must be a regular file of at most 1 MiB
(:func:`locsec.config.files.read_input_file`), nested at most 32 levels
(:func:`locsec.config.files.parse_toml`).

The tables' models are in :mod:`locsec.config.schema`, the objects they describe are built by
:mod:`locsec.config.build`, the cross-field rules are :mod:`locsec.config.rules` and pydantic's
errors are worded by :mod:`locsec.config.messages`; this module is the whole scenario and its
entry points.
"""

from __future__ import annotations

import contextlib
import contextvars
import copy
import math
import os
from collections.abc import Collection, Iterator, Mapping
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pydantic
import tomli_w
from pydantic import BaseModel, Field

from locsec.adversary import ParticleFilter, RaoBlackwellisedFilter
from locsec.checks import require_positive_integer
from locsec.config import build, rules
from locsec.config.fields import bounded_number
from locsec.config.files import check_input_path, parse_toml, read_input_file
from locsec.config.letter import letter_text
from locsec.config.messages import (
    by_source,
    check_options,
    check_value,
    field_prefix,
    format_errors,
    option_error,
)
from locsec.config.schema import (
    AdversarySpec,
    ControllerSpec,
    DynamicsSpec,
    MissionSpec,
    MonteCarloSpec,
    NetworkSpec,
    NominalSpec,
    RandomSpec,
    SafetySpec,
    SpecModel,
    letter_nominal,
)
from locsec.config.settings import Facts, declared
from locsec.config.stages import as_written, readable_part, run_stages, zone_numbers
from locsec.control.base import Controller, ControllerSettings
from locsec.control.baselines import NominalController, RandomController
from locsec.control.registry import PLANNING_CONTROLLERS, make_controller
from locsec.errors import MISSING, ValidationError
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.mission import Mission
from locsec.models.network import Network
from locsec.models.plant import Plant
from locsec.models.policies import NominalPolicy
from locsec.models.safety import Safety
from locsec.models.uncertain import NodeUncertainty
from locsec.models.vehicles import KinematicBicycle, Unicycle

__all__ = [
    "Scenario",
    "collect_idle_settings",
    "dotted_fields",
    "file_kind",
    "is_idle",
    "letter_scenario",
    "load_scenario",
    "load_scenario_with",
    "parse_scenario",
    "parse_scenario_data",
    "read_scenario_data",
]

#: None: settings that have no effect are refused (the default); a list: they are collected in
#: it instead (:func:`collect_idle_settings`, for a sweep's points).
_IDLE: contextvars.ContextVar[list[ValidationError] | None] = contextvars.ContextVar(
    "locsec_idle_settings", default=None
)


def is_idle(problem: ValidationError) -> bool:
    """Whether ``problem`` is a setting that has no effect (rather than a wrong value)."""
    return problem.kind == "no_effect"


@contextlib.contextmanager
def collect_idle_settings() -> Iterator[list[ValidationError]]:
    """Within: a setting that has no effect is not refused but appended to the yielded list.

    A sweep's points share their ``[set]`` fields and cross grid values, so a setting may be
    idle at some points and read at others; the sweep refuses only one idle at every point.
    """
    found: list[ValidationError] = []
    token = _IDLE.set(found)
    try:
        yield found
    finally:
        _IDLE.reset(token)


class Scenario(SpecModel):
    """A whole scenario: the network, the agent, the adversary, the controller, the runs.

    Its top-level settings (``name``, ``description``, ``steps``, ``start``) are declared in
    :data:`locsec.config.settings.SETTINGS`, its tables in :mod:`locsec.config.schema`.
    """

    if TYPE_CHECKING:  # the declared value types: a type checker cannot evaluate declared()
        name: str = declared("name")
        description: str = declared("description")
        steps: int = declared("steps")
        start: list[float] = declared("start")
    else:
        name: declared("name")
        description: declared("description")
        steps: declared("steps")
        start: declared("start")
    network: NetworkSpec
    dynamics: DynamicsSpec = Field(default_factory=DynamicsSpec)
    nominal: NominalSpec = Field(default_factory=letter_nominal)
    adversary: AdversarySpec = Field(default_factory=AdversarySpec)
    controller: ControllerSpec = Field(default_factory=ControllerSpec)
    random: RandomSpec = Field(default_factory=RandomSpec)
    monte_carlo: MonteCarloSpec = Field(default_factory=MonteCarloSpec)
    safety: SafetySpec = Field(default_factory=SafetySpec)
    mission: MissionSpec = Field(default_factory=MissionSpec)

    # -- building the library objects ---------------------------------------------------------
    def build_network(self) -> Network:
        """The network of ``[network]`` (:func:`locsec.config.build.network`)."""
        return build.network(self.network)

    def build_dynamics(self) -> DoubleIntegrator | Unicycle | KinematicBicycle:
        """The agent's motion model of ``[dynamics]``."""
        return build.dynamics(self.dynamics)

    def build_policy(self) -> NominalPolicy:
        """The nominal policy of ``[nominal]`` over ``steps``."""
        return build.policy(self.nominal, self.steps)

    def build_plant(self) -> Plant:
        """Network, dynamics and nominal policy for :func:`locsec.sim.rollout.rollout`."""
        require_positive_integer("steps", self.steps)  # (a copy made without validation)
        safety = self.build_safety()
        network = self.build_network()
        uncertainty = self.build_node_uncertainty()
        plant = Plant(
            network,
            self.build_dynamics(),
            self.build_policy(),
            self.steps,
            None if safety.is_empty else safety,
            None if uncertainty is None or uncertainty.is_exact else uncertainty,
        )
        mission = self.build_mission(plant)
        return plant if mission is None else replace(plant, mission=mission)

    def build_mission(self, plant: Plant | None = None) -> Mission | None:
        """The ``[mission]`` requirement (:class:`locsec.models.mission.Mission`), its defaults
        resolved on ``plant`` (the nominal's noise-free path from ``start``); None without one."""
        if math.isinf(self.mission.arrive_within):
            return None
        return build.mission(self.mission, plant or self.build_plant(), self.build_start())

    def build_node_uncertainty(self) -> NodeUncertainty | None:
        """How roughly the agent knows the nodes (``position_std`` / ``candidates``), or None."""
        return build.node_uncertainty(self.network)

    def build_start(self) -> np.ndarray:
        """The true initial state ``start``."""
        return build.start(self.start)

    def build_adversary(
        self, plant: Plant | None = None, particles: int | None = None
    ) -> ParticleFilter | RaoBlackwellisedFilter:
        """The adversary's particle filter (prior mean: the true start unless given)."""
        plant = plant or self.build_plant()
        return build.adversary(self.adversary, plant, self.build_start(), particles)

    def build_controller(
        self, name: str | None = None, alpha: float | None = None, **options: Any
    ) -> Controller:
        """The scenario's secrecy controller, optionally with another name or alpha.

        ``controller.options`` apply to the scenario's own ``controller.name`` only; another
        ``name`` gets its defaults and ``options``.
        """
        spec = self.controller
        name = name or spec.name
        # The file's options are its own controller's (as in compare): not another's.
        merged = {**(spec.options if name == spec.name else {}), **options}
        with field_prefix("controller"):
            if alpha is not None:
                check_value(bounded_number("alpha"), alpha, ("alpha",))
            problems: list[ValidationError] = []
            try:
                check_options(name, merged)
            except ValidationError as exc:
                problems.append(exc)
            robot = rules.robot_controller_problems(self, name, merged)
            # The options passed here (the file's own were checked when it loaded).
            robot += [
                p
                for p in rules.option_dependency_problems(name, merged)
                if p.field.rsplit(".", 1)[-1] in options
            ]
            # (inside the "controller" prefix: the fields without it)
            problems += [p.renamed(p.field.removeprefix("controller.")) for p in robot]
            settings = ControllerSettings(
                alpha=self.controller_alpha(spec.alpha if alpha is None else alpha, name, merged),
                d_max=spec.d_max,
                certainty_equivalent=spec.certainty_equivalent,
                nodes=spec.nodes,
                node_draws=spec.node_draws,
                worst_power=spec.worst_power,
            )
            if name in PLANNING_CONTROLLERS and not math.isinf(self.mission.arrive_within):
                # The optimising controllers plan the arrival themselves: the mission's radius
                # and end point as their terminal constraint (from the agent's own state).
                mission = self.build_mission()
                if mission is not None and "terminal_radius" not in merged:
                    merged["terminal_radius"] = mission.arrive_within
                    merged["terminal_goal"] = mission.goal
            # The options whose values were refused are left out: the controller names the
            # unknown ones among the others, each (one TypeError at a time).
            refused = {
                p.field.removeprefix("options.").split(".")[0].split("[")[0]
                for problem in problems
                for p in problem.problems
            }
            rest = {k: v for k, v in merged.items() if k not in refused}
            for _ in range(len(rest) + 1):
                try:
                    controller = make_controller(name, settings, **rest)
                    break
                except ValidationError as exc:
                    problem = option_error(exc, name, rest)
                    problems.append(problem)
                    key = problem.field.removeprefix("options.")
                    if not problem.field.startswith("options.") or key not in rest:
                        break
                    del rest[key]
            if problems:
                raise ValidationError.collect(problems)
            return controller

    def controller_alpha(
        self, alpha: float, name: str | None = None, options: dict[str, Any] | None = None
    ) -> float:
        """The alpha a controller gets (m^4): ``alpha`` itself, or with ``controller.alpha_scale
        = "nominal"`` ``alpha / mean_t det J(p^n_t)`` over the nominal policy's noise-free path
        (t = 1..T, :func:`locsec.models.mission.nominal_path`), which makes ``alpha`` free of
        the network's scale (``det J`` goes with sigma^-4). Not for the nominal and random
        policies, nor the posterior objective, whose term is not ``det J``."""
        name = name or self.controller.name
        options = self.controller.options if options is None else options
        if (
            self.controller.alpha_scale != "nominal"
            or name in ("nominal", "random")
            or options.get("objective", "det_j") != "det_j"
        ):
            return alpha
        from locsec.models.mission import nominal_path

        plant = self.build_plant()
        path = nominal_path(plant, self.build_start())
        mean = float(np.mean(plant.network.det_fim(path[1:, :2])))
        if not mean > 0.0:
            raise ValidationError(
                "controller.alpha_scale",
                "nominal",
                f"needs det J > 0 on the nominal path (its mean is {mean:g})",
            )
        return alpha / mean

    def build_random(self) -> RandomController:
        """The letter's random baseline of ``[random]``."""
        return build.random_baseline(self.random)

    def build_nominal(self) -> NominalController:
        """The nominal reference (no secrecy change)."""
        return NominalController()

    def build_safety(self) -> Safety:
        """The ``[safety]`` constraints (:class:`locsec.models.safety.Safety`; empty without the
        table: :attr:`~locsec.models.safety.Safety.is_empty`)."""
        return build.safety(self.safety)

    def build_safety_or_none(self) -> Safety | None:
        """The ``[safety]`` constraints, or None without any (or when they are invalid)."""
        try:
            safety = self.build_safety()
        except ValidationError:
            return None
        return None if safety.is_empty else safety

    def check(self) -> None:
        """Build every object once so that every field is checked; raise listing every problem."""
        problems = self.problems()
        if problems:
            raise ValidationError.collect(problems)

    def problems(self, unreadable: Collection[str] = ()) -> list[ValidationError]:
        """Every problem found by building the library objects and applying the rules across
        fields (empty: the scenario is valid), stage after stage (:data:`rules.STAGES`); a
        stage skips what an earlier one could not read, and ``unreadable`` (the fields the
        schema refused, :func:`locsec.config.stages.readable_part`)."""
        facts = Facts(self, build.declares_uncertainty(self.network))
        found = run_stages(self, rules.STAGES, facts, unreadable)
        seen: set[tuple[str, str]] = set()
        unique = []
        for problem in found:
            if (problem.field, problem.reason) not in seen:
                seen.add((problem.field, problem.reason))
                unique.append(problem)
        idle = _IDLE.get()
        if idle is not None:
            idle += [p for p in unique if is_idle(p)]
            unique = [p for p in unique if not is_idle(p)]
        return unique

    def extreme_field(self) -> tuple[str, float] | tuple[None, None]:
        """The float setting of the most extreme magnitude (largest ``|log10 |v||``), for a
        message about a result that left the floating-point range."""
        best: tuple[float, str, float] | None = None
        stack: list[tuple[str, Any]] = [("", self.model_dump())]
        while stack:
            path, node = stack.pop()
            if isinstance(node, dict):
                stack += [(f"{path}.{k}" if path else k, v) for k, v in node.items()]
            elif isinstance(node, list | tuple):
                stack += [(f"{path}[{i}]", v) for i, v in enumerate(node)]
            elif isinstance(node, float) and math.isfinite(node) and node != 0:
                score = abs(math.log10(abs(node)))
                if best is None or score > best[0]:
                    best = (score, path, node)
        return (best[1], best[2]) if best else (None, None)

    # -- files ---------------------------------------------------------------------------------
    def data(self, exclude_none: bool = True) -> dict[str, Any]:
        """The scenario's fields as data that parse back to it (``parse_scenario_data``).

        With a node table the nodes carry their own sigma and position: the range form's
        ``sigma`` and ``nodes`` (derived from the table) are left out, so that a copy with other
        node tables does not meet the old positions. Every copy of a scenario (the TOML text,
        :meth:`with_updates`, a sweep's points) is made from this.
        """
        exclude = {"network": {"sigma", "nodes"}} if self.network.node is not None else None
        return self.model_dump(exclude_none=exclude_none, exclude=exclude)

    def to_toml(self) -> str:
        """The scenario as TOML text (``parse_scenario(s.to_toml()) == s``)."""
        return tomli_w.dumps(_plain(self.data()))

    def with_updates(self, updates: dict[str, Any]) -> Scenario:
        """A validated copy with dotted-path fields replaced, e.g. ``{"controller.alpha": 2}``."""
        data = self.data()
        if not isinstance(updates, Mapping):
            raise ValidationError("updates", updates, "must be a mapping of dotted field paths")
        unassigned: list[
            ValidationError
        ] = []  # (no such element, not a table): named with the rest
        for path, value in updates.items():
            if not isinstance(path, str) or not all(path.split(".")):
                raise ValidationError("updates", path, "keys must be dotted field paths (str)")
            try:
                _set_path(data, path, value)
            except ValidationError as exc:
                unassigned += exc.problems
        if not unassigned:
            return parse_scenario_data(data)
        try:
            parse_scenario_data(data)
        except ValidationError as exc:
            unassigned += exc.problems
        raise ValidationError.collect(unassigned)

    def check_field(self, path: str, value: Any) -> None:
        """Check one dotted field's value on its own, cheaply (its table's types and bounds).

        Only the innermost table holding the field is validated (no objects are built), so a
        sweep can check every value of a grid list before the Cartesian product is built;
        settings that depend on other fields are checked later, by :meth:`with_updates`.

        Raises
        ------
        ValidationError
            The field's path, the value and what is wrong (as :meth:`with_updates` says it).
        """
        *parents, leaf = path.split(".")
        model: Any = type(self)
        data: Any = self.data()
        depth = 0
        for key in parents:
            field = model.model_fields.get(key)
            kind = None if field is None else field.annotation
            if not (isinstance(kind, type) and issubclass(kind, BaseModel)):
                break
            model, data, depth = kind, data.get(key, {}), depth + 1
            if not isinstance(data, dict):
                return
        data = copy.deepcopy(data)
        _set_path(data, ".".join([*parents[depth:], leaf]), value, path)
        try:
            spec = model.model_validate(data)
            if isinstance(spec, NetworkSpec):  # a node's bounds depend on its kind: built
                build.network(spec)
        except pydantic.ValidationError as exc:
            problems = format_errors(exc.errors(), data, tuple(parents[:depth]))
            raise ValidationError.collect(problems) from None
        except RecursionError:
            raise ValidationError(path, MISSING, "is nested too deeply") from None


def dotted_fields(settings: Mapping[str, Any], where: str = "") -> dict[str, Any]:
    """Settings as dotted fields: a table sets the fields it names, not the whole table.

    ``{"network": {"sigma": 2}}`` becomes ``{"network.sigma": 2}`` (at any depth), so that a
    sweep's ``[set]`` and the command line's ``--set 'network={sigma=2}'`` keep the base
    scenario's other network fields alike; an empty table sets nothing. A field given twice
    (``"network.sigma"`` and a ``network`` table's ``sigma``) raises, named ``where + field``.
    """
    out: dict[str, Any] = {}

    def add(field: str, value: Any) -> None:
        if isinstance(value, Mapping):
            for key, item in value.items():
                add(f"{field}.{key}", item)
        elif field in out:
            raise ValidationError(f"{where}{field}", value, f"is given twice (also {out[field]!r})")
        else:
            out[field] = value

    for field, value in settings.items():
        add(field, value)
    return out


def _set_path(data: dict[str, Any], path: str, value: Any, full: str | None = None) -> None:
    """Set the dotted ``path`` of ``data`` (``name[i]`` an entry of an existing list, e.g.
    ``network.node[0].sigma``) to ``value``; ``full``: the path to name in an error."""
    full = full or path
    node: Any = data
    *parents, leaf = path.split(".")
    for key in parents:
        name, _, index = key.partition("[")
        if index:
            entries = node.get(name) if isinstance(node, dict) else None
            k = index.rstrip("]")
            if not isinstance(entries, list) or not k.isdigit() or int(k) >= len(entries):
                count = len(entries) if isinstance(entries, list) else 0
                raise ValidationError(
                    full, value, f"is not a scenario field ({name} has {count} entries)"
                )
            node = entries[int(k)]
        else:
            node = node.setdefault(key, {})
        if not isinstance(node, dict):
            raise ValidationError(full, value, "is not a scenario field")
    name, _, index = leaf.partition("[")
    if index:  # an entry of an existing list: "nodes[0]"
        entries = node.get(name)
        k = index.rstrip("]")
        if not isinstance(entries, list) or not k.isdigit() or int(k) >= len(entries):
            count = len(entries) if isinstance(entries, list) else 0
            raise ValidationError(
                full, value, f"is not a scenario field ({name} has {count} entries)"
            )
        entries[int(k)] = value
    else:
        node[leaf] = value


def _plain(value: Any) -> Any:
    """Tuples to lists, recursively, for the TOML writer."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def file_kind(data: Any) -> str | None:
    """``"scenario"`` or ``"sweep"`` by the tables a parsed file has (None: neither is clear)."""
    if not isinstance(data, dict):
        return None
    if "network" in data:
        return "scenario"
    if "grid" in data or "set" in data or isinstance(data.get("scenario"), str):
        return "sweep"
    return None


def parse_scenario_data(data: Any) -> Scenario:
    """Validate a dict (e.g. parsed TOML) into a :class:`Scenario`, checking every field.

    Raises
    ------
    ValidationError
        Listing every problem (``"; "``-separated on one line), each with its path in the file.
    """
    if not isinstance(data, dict):
        raise ValidationError("(file)", type(data).__name__, "must be a table of settings")
    if file_kind(data) == "sweep":
        raise ValidationError(
            "(file)",
            MISSING,
            "is a sweep file (it has [grid], [set] or scenario = ...), not a scenario file; "
            "run it with `locsec sweep`",
        )
    try:
        scenario = Scenario.model_validate(data)
    except pydantic.ValidationError as exc:
        # Every stage runs: the later ones on the fields the schema could read.
        problems = as_written(format_errors(exc.errors(), data), data)
        readable, unreadable = readable_part(data, exc.errors(), Scenario.model_validate)
        if readable is not None:
            # A field the schema refused was removed to read the rest: a later check that
            # finds it missing says nothing new. The zones kept keep their numbers.
            token = build.ZONE_NUMBERS.set(zone_numbers(data, unreadable))
            try:
                later = readable.problems(unreadable)
            finally:
                build.ZONE_NUMBERS.reset(token)
            problems += [
                p
                for p in as_written(later, data)
                if not any(p.field == u or p.field.startswith(u + ".") for u in unreadable)
            ]
        raise ValidationError.collect(problems) from None
    except RecursionError:
        raise ValidationError("(file)", MISSING, "is nested too deeply") from None
    try:
        scenario.check()
    except ValidationError as exc:
        raise ValidationError.collect(as_written([exc], data)) from None
    return scenario


def parse_scenario(text: str) -> Scenario:
    """Parse and validate TOML text into a :class:`Scenario` (``str``; bytes are decoded as
    UTF-8, as a file is)."""
    if isinstance(text, bytes | bytearray):
        try:
            text = bytes(text).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ValidationError("text", f"<{len(text)} bytes>", f"is not UTF-8: {exc}") from None
    if not isinstance(text, str):
        raise ValidationError("text", type(text).__name__, "must be TOML text (a str)")
    return parse_scenario_data(parse_toml(text))


def load_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Read and validate a scenario file; ``"letter"`` names the built-in scenario.

    The file must be a regular UTF-8 file of at most :data:`locsec.checks.MAX_FILE_BYTES`.
    """
    if not isinstance(path, str | os.PathLike):
        raise ValidationError(
            "path", path, "must be a file path or 'letter' (a dict: use parse_scenario_data)"
        )
    if str(path) == "letter":
        return letter_scenario()
    data = read_scenario_data(path)
    try:
        return parse_scenario_data(data)
    except ValidationError as exc:
        raise exc.prefixed(f"{path}: ") from None


def load_scenario_with(
    path: str | os.PathLike[str], updates: Mapping[str, Any], label: str
) -> Scenario:
    """The scenario file with the dotted ``updates`` applied to its settings as written (a
    sweep's ``[set]``), validated once: the updates can repair the file, and its problems and
    theirs are named together (an update's as ``label`` and its field, e.g. ``set: ``).
    """
    data = read_scenario_data(path)
    for key, value in updates.items():
        _set_path(data, key, copy.deepcopy(value))
    try:
        return parse_scenario_data(data)
    except ValidationError as exc:
        raise by_source(exc, str(path), {k: label + k for k in updates}) from None


def read_scenario_data(path: str | os.PathLike[str]) -> dict[str, Any]:
    """A scenario file's settings as written, parsed but not validated (``"letter"``: the
    built-in scenario's), so that changes can be made to them before the one validation
    (the command line's ``--set``: :func:`locsec.cli.overrides.scenario_with_settings`).

    Raises
    ------
    ValidationError
        The file cannot be read or is not TOML, named with its path.
    """
    if str(path) == "letter":
        return parse_toml(letter_text())
    check_input_path(path, "scenario")
    text = read_input_file(Path(path), "scenario")  # its errors name the path
    try:
        return parse_toml(text)
    except ValidationError as exc:
        raise exc.prefixed(f"{path}: ") from None


def letter_scenario() -> Scenario:
    """The case study of Section IV (the built-in scenario ``letter``)."""
    return parse_scenario(letter_text())
