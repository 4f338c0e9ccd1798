"""The scenario file's schema: one pydantic model per table (``[network]``, ``[dynamics]``, ...).

The models check each table's own types and bounds (strict numbers, :mod:`locsec.config.fields`);
a table's settings declared in :mod:`locsec.config.settings` (type, bounds or choices, default,
doc line, when it is read) are its fields by :func:`~locsec.config.settings.declared`. The
settings that depend on other tables are checked by the rules of :mod:`locsec.config.rules` once
the whole scenario is read, and the objects are built by :mod:`locsec.config.build`. The whole
scenario is :class:`locsec.config.scenario.Scenario`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import pydantic
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator
from pydantic_core import PydanticCustomError

from locsec.config.fields import (
    Coord,
    FiniteNumber,
    Input,
    Std,
    Step,
    Vec2,
    bounded_integer,
    bounded_number,
)
from locsec.config.letter import LETTER_SCHEDULE
from locsec.config.settings import declared
from locsec.control.registry import CONTROLLERS, controller_factory
from locsec.errors import ValidationError
from locsec.models.safety import Polygon

if TYPE_CHECKING:  # what the fields hold: a type checker cannot evaluate the calls below
    _PositionStd = float
    _Sigma = float
    _Rii = float
else:
    _PositionStd = bounded_number("position_std")
    _Sigma = bounded_number("sigma")
    _Rii = bounded_number("rii")

__all__ = [
    "NODE_PARAMETERS",
    "AdversarySpec",
    "ControllerSpec",
    "DynamicsSpec",
    "MissionSpec",
    "MonteCarloSpec",
    "NetworkSpec",
    "NodeSpec",
    "NominalSpec",
    "RandomSpec",
    "SafetySpec",
    "SegmentSpec",
    "SpecModel",
    "ZoneSpec",
    "controller_option_types",
    "letter_nominal",
]


class SpecModel(BaseModel):
    """A table of a scenario file: unknown fields refused, frozen, no NaN or inf unless said."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class NodeSpec(SpecModel):
    """``[[network.node]]``: one node, where it is and what it measures
    (:mod:`locsec.core.sensing`).

    Parameters
    ----------
    position : [x, y]
        Node position ``q_j`` in metres.
    kind : {"range", "bearing", "rss", "tdoa"}
        What the node measures: range (eq. (1) with ``exponent = 0``), angle of arrival,
        received power, or time difference against the node ``reference``.
    sigma : float
        Noise std: range (m, at ``d0``), bearing (rad, at most 1), TDOA time of arrival (m).
        Required for those kinds.
    exponent : float
        Range: the noise variance grows as ``(d / d0)^exponent`` (default 0, in [0, 8]);
        RSS: the path-loss exponent (required, in (0, 10]).
    d0 : float
        Reference distance in metres of range and RSS nodes (default 1).
    sigma_db : float
        RSS shadowing std in dB (required for RSS).
    p0_dbm : float
        RSS power at ``d0`` in dBm (default -40).
    reference : int
        TDOA: index (from 0, in file order) of the group's reference node, itself a TDOA node
        whose ``reference`` is its own index (required for TDOA).
    position_std : float
        How roughly the agent knows where the node is (the letter's footnote 1): in every
        Monte Carlo run the true position is ``position + position_std * N(0, I)`` (m; default
        0, known exactly). :mod:`locsec.models.uncertain`.
    candidates : list of [x, y]
        Or: the node's possible true positions, one drawn uniformly per run (``position`` is
        then the agent's nominal guess). Not with ``position_std``.
    """

    position: Vec2
    kind: Literal["range", "bearing", "rss", "tdoa"] = "range"
    # (bounded by the node's kind: locsec.checks.NODE_BOUNDS, checked when the node is built)
    sigma: FiniteNumber | None = None
    exponent: FiniteNumber | None = None
    d0: FiniteNumber | None = None
    sigma_db: FiniteNumber | None = None
    p0_dbm: FiniteNumber | None = None
    reference: Step | None = None
    position_std: _PositionStd | None = None
    candidates: list[Vec2] | None = Field(default=None, min_length=1)


#: The parameters each kind of node takes: (required, optional).
NODE_PARAMETERS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "range": (("sigma",), ("exponent", "d0")),
    "bearing": (("sigma",), ()),
    "rss": (("sigma_db", "exponent"), ("p0_dbm", "d0")),
    "tdoa": (("sigma", "reference"), ()),
}


class NetworkSpec(SpecModel):
    """``[network]``: node positions and what they measure (eq. (1) for range nodes).

    Either ``nodes`` (and ``sigma``, ``rii``): range nodes, the letter's model; or a node table
    ``[[network.node]]``, one entry per node with its ``position``, ``kind`` and parameters
    (:class:`NodeSpec`); a file that has the table gets ``nodes`` filled from its positions.

    Parameters
    ----------
    node : list of tables, optional
        The node table ``[[network.node]]`` (see the node fields below).
    nodes : list of [x, y]
        Node positions ``q_j`` in metres (``[[x, y], ...]``); at least one, distinct, finite.
    sigma : float or list of float
        Range noise standard deviations ``sigma_j``: one value for every node, or one per node.
        Not with a node table (each node gives its own).
    rii : float, list of float or "max", optional
        Range information intensities ``lambda_j`` of the secrecy metric det J (Section II-A).
        Default ``1 / sigma_j^2``, the information of the filter's likelihood. ``"max"``: every
        node's RII set to the largest ``1 / sigma_j^2``, the letter's assumption favourable to
        the adversary. The adversary's filter always uses ``sigma``. Range nodes only.
    position_std : float or list of float, optional
        With ``nodes``: how roughly the agent knows the nodes (footnote 1), one std for every
        node or one per node (m): each Monte Carlo run draws its true nodes around ``nodes``
        (:mod:`locsec.models.uncertain`). With a node table, give it per node.
    """

    node: list[NodeSpec] | None = None
    nodes: list[Vec2]
    sigma: _Sigma | list[_Sigma] = 1.0
    rii: _Rii | list[_Rii] | Literal["max"] | None = None
    position_std: _PositionStd | list[_PositionStd] | None = None

    @model_validator(mode="wrap")
    @classmethod
    def _positions_from_table(cls, data: Any, handler: Any) -> Any:
        """With a node table and no ``nodes``: ``nodes`` are the table's positions. (Both
        given and different: a problem of ``nodes`` beside the table's own, named where the
        table is built, :func:`locsec.config.build.table_network`.)"""
        table = isinstance(data, dict) and isinstance(data.get("node"), list)
        filled = table and "nodes" not in data
        if filled:  # distinct placeholders, replaced by the validated positions below
            data = {**data, "nodes": [[float(k), 0.0] for k in range(len(data["node"]))]}
        spec = handler(data)
        if spec.node is not None and filled:
            spec.__dict__["nodes"] = [n.position for n in spec.node]
        return spec


class DynamicsSpec(SpecModel):
    """``[dynamics]``: the agent's motion model, eq. (2) or a wheeled robot.

    Its settings are declared in :data:`locsec.config.settings.SETTINGS`.
    """

    if TYPE_CHECKING:  # the declared value types: a type checker cannot evaluate declared()
        kind: Literal["double_integrator", "unicycle", "bicycle"] = declared("dynamics.kind")
        dt: float = declared("dynamics.dt")
        q: float | list[float] | list[list[float]] = declared("dynamics.q")
        wheelbase: float | None = declared("dynamics.wheelbase")
        max_steer: float | None = declared("dynamics.max_steer")
    else:
        kind: declared("dynamics.kind")
        dt: declared("dynamics.dt")
        q: declared("dynamics.q")
        wheelbase: declared("dynamics.wheelbase")
        max_steer: declared("dynamics.max_steer")

    @field_validator("q")
    @classmethod
    def _shape(cls, value: Any) -> Any:
        """Only a scalar, 4 entries or 4 rows of 4 (never a ragged matrix reaches numpy)."""
        ok = not isinstance(value, list) or (
            len(value) == 4
            and (
                all(not isinstance(row, list) for row in value)
                or all(isinstance(row, list) and len(row) == 4 for row in value)
            )
        )
        if not ok:
            raise PydanticCustomError(
                "value_error", "must be a scalar, 4 diagonal entries or a 4x4 matrix"
            )
        return value


class SegmentSpec(SpecModel):
    """One segment of ``[nominal] schedule``: the input ``u`` from step ``start`` on.

    Parameters
    ----------
    start : int
        First step of the segment; the first segment starts at 0, starts strictly increase and
        stay below ``steps``.
    u : [float, float]
        Nominal input (acceleration) ``(u_x, u_y)`` held until the next segment starts.
    """

    start: Step
    u: tuple[Input, Input]


class NominalSpec(SpecModel):
    """``[nominal]``: a time schedule (the letter) or waypoint-tracking state feedback.

    Its settings are declared in :data:`locsec.config.settings.SETTINGS`, but for:

    Parameters
    ----------
    schedule : list of {start, u}
        Segments of the open-loop input, required with ``kind = "schedule"`` (a file without a
        ``[nominal]`` table gets the letter's).
    """

    if TYPE_CHECKING:  # the declared value types: a type checker cannot evaluate declared()
        kind: Literal["schedule", "waypoints", "heading"] = declared("nominal.kind")
    else:
        kind: declared("nominal.kind")
    schedule: list[SegmentSpec] = Field(
        default_factory=lambda: [SegmentSpec(start=s, u=u) for s, u in LETTER_SCHEDULE]
    )
    if TYPE_CHECKING:  # the declared value types: a type checker cannot evaluate declared()
        waypoints: list[tuple[float, float]] = declared("nominal.waypoints")
        arrive_by: list[int] = declared("nominal.arrive_by")
        gain: float = declared("nominal.gain")
        damping: float = declared("nominal.damping")
        u_max: float = declared("nominal.u_max")
        speed: float = declared("nominal.speed")
        heading_gain: float = declared("nominal.heading_gain")
        speed_gain: float = declared("nominal.speed_gain")
        turn_max: float = declared("nominal.turn_max")
    else:
        waypoints: declared("nominal.waypoints")
        arrive_by: declared("nominal.arrive_by")
        gain: declared("nominal.gain")
        damping: declared("nominal.damping")
        u_max: declared("nominal.u_max")
        speed: declared("nominal.speed")
        heading_gain: declared("nominal.heading_gain")
        speed_gain: declared("nominal.speed_gain")
        turn_max: declared("nominal.turn_max")


class AdversarySpec(SpecModel):
    """``[adversary]``: the particle filter's settings (see :mod:`locsec.adversary`).

    Its settings are declared in :data:`locsec.config.settings.SETTINGS`.
    """

    if TYPE_CHECKING:  # the declared value types: a type checker cannot evaluate declared()
        particles: int = declared("adversary.particles")
        prior_mean: list[float] | None = declared("adversary.prior_mean")
        prior_std: list[float] = declared("adversary.prior_std")
        input_knowledge: Literal["applied", "nominal", "none"] = declared(
            "adversary.input_knowledge"
        )
        unknown_input_std: float = declared("adversary.unknown_input_std")
        resampling: Literal["systematic", "multinomial", "residual"] = declared(
            "adversary.resampling"
        )
        ess_threshold: float = declared("adversary.ess_threshold")
        roughening: float = declared("adversary.roughening")
        kernel: Literal["auto", "numpy", "numba"] = declared("adversary.kernel")
        emulation: Literal["independent", "oracle"] = declared("adversary.emulation")
        prior_center: Literal["drawn", "truth"] = declared("adversary.prior_center")
        filter: Literal["bootstrap", "rbpf"] = declared("adversary.filter")
        motion: Literal["true", "double_integrator"] = declared("adversary.motion")
    else:
        particles: declared("adversary.particles")
        prior_mean: declared("adversary.prior_mean")
        prior_std: declared("adversary.prior_std")
        input_knowledge: declared("adversary.input_knowledge")
        unknown_input_std: declared("adversary.unknown_input_std")
        resampling: declared("adversary.resampling")
        ess_threshold: declared("adversary.ess_threshold")
        roughening: declared("adversary.roughening")
        kernel: declared("adversary.kernel")
        emulation: declared("adversary.emulation")
        prior_center: declared("adversary.prior_center")
        filter: declared("adversary.filter")
        motion: declared("adversary.motion")


class ControllerSpec(SpecModel):
    """``[controller]``: which secrecy controller, and its settings.

    Its settings are declared in :data:`locsec.config.settings.SETTINGS`, but for:

    Parameters
    ----------
    name : str
        ``"taylor"`` (the letter's P2), ``"exact"``, ``"horizon"``, ``"expected"``, or the
        references ``"nominal"`` and ``"random"``.
    options : dict
        The controller's own options (see the controller options below), e.g.
        ``{horizon = 10, speed_max = 2.0}``.
    """

    name: str = "taylor"
    if TYPE_CHECKING:  # the declared value types: a type checker cannot evaluate declared()
        alpha: float = declared("controller.alpha")
        alpha_scale: Literal["absolute", "nominal"] = declared("controller.alpha_scale")
        d_max: float = declared("controller.d_max")
        certainty_equivalent: Literal["adversary", "own"] = declared(
            "controller.certainty_equivalent"
        )
        nodes: Literal["nominal", "expected", "worst"] = declared("controller.nodes")
        node_draws: int = declared("controller.node_draws")
        worst_power: float = declared("controller.worst_power")
    else:
        alpha: declared("controller.alpha")
        alpha_scale: declared("controller.alpha_scale")
        d_max: declared("controller.d_max")
        certainty_equivalent: declared("controller.certainty_equivalent")
        nodes: declared("controller.nodes")
        node_draws: declared("controller.node_draws")
        worst_power: declared("controller.worst_power")
    options: dict[str, Any] = Field(default_factory=dict)

    @field_validator("name")
    @classmethod
    def _known(cls, name: str) -> str:
        if name not in CONTROLLERS:  # a plugin (locsec.control.registry): resolved now
            try:
                controller_factory(name)
            except ValidationError as exc:
                raise ValueError(exc.reason) from None
        return name

    @field_validator("d_max")
    @classmethod
    def _not_nan(cls, value: float) -> float:
        if math.isnan(value):
            raise ValueError("must be a number >= 0 (inf for no bound), not nan")
        return value


class RandomSpec(SpecModel):
    """``[random]``: the letter's random baseline (mean and variance of the change)."""

    if TYPE_CHECKING:  # the declared value types: a type checker cannot evaluate declared()
        mean: tuple[float, float] = declared("random.mean")
        variance: tuple[float, float] = declared("random.variance")
    else:
        mean: declared("random.mean")
        variance: declared("random.variance")


class MonteCarloSpec(SpecModel):
    """``[monte_carlo]``: runs, seed and the agent's own localisation error.

    Its settings are declared in :data:`locsec.config.settings.SETTINGS`.
    """

    if TYPE_CHECKING:  # the declared value types: a type checker cannot evaluate declared()
        runs: int = declared("monte_carlo.runs")
        seed: int = declared("monte_carlo.seed")
        self_localization_std: float = declared("monte_carlo.self_localization_std")
    else:
        runs: declared("monte_carlo.runs")
        seed: declared("monte_carlo.seed")
        self_localization_std: declared("monte_carlo.self_localization_std")


class ZoneSpec(SpecModel):
    """One ``[[safety.keep_out]]`` zone: a disc (``center`` and ``radius``) or a convex polygon
    (``vertices``), never both.

    Parameters
    ----------
    vertices : list of [x, y]
        Vertices of a convex polygon in metres, at least 3, in order (either orientation).
    center : [x, y]
        Centre of a disc in metres.
    radius : float
        Radius of a disc in metres (``>= 0``).
    """

    vertices: list[Vec2] | None = None
    center: Vec2 | None = Field(default=None, validate_default=True)
    radius: Std | None = Field(default=None, validate_default=True)

    @field_validator("vertices")
    @classmethod
    def _convex(cls, value: Any) -> Any:
        if value is not None:
            try:
                Polygon(np.array(value, dtype=float).reshape(-1, 2))
            except ValidationError as exc:
                where = "" if exc.field == "vertices" else f"{exc.field}: "
                reason = {"reason": where + exc.reason}
                raise PydanticCustomError("value_error", "{reason}", reason) from None
        return value

    @field_validator("center", "radius")
    @classmethod
    def _disc_or_polygon(cls, value: Any, info: pydantic.ValidationInfo) -> Any:
        if "vertices" not in info.data:  # the vertices failed: that error says enough
            return value
        polygon = info.data["vertices"] is not None
        if polygon and value is not None:
            raise PydanticCustomError(
                "value_error",
                "a zone is a disc (center, radius) or a polygon (vertices), not both",
            )
        if not polygon and value is None:
            raise PydanticCustomError(
                "missing", "is missing: a zone needs center and radius, or vertices"
            )
        return value


class SafetySpec(SpecModel):
    """``[safety]``: keep-out zones, a speed limit and an input limit, enforced on the secrecy
    change as discrete-time high-order control barrier functions (:mod:`locsec.models.safety`).

    Its settings are declared in :data:`locsec.config.settings.SETTINGS`, but for:

    Parameters
    ----------
    keep_out : list of zones
        ``[[safety.keep_out]]`` tables, each a disc (``center``, ``radius``) or a convex polygon
        (``vertices``).
    """

    keep_out: list[ZoneSpec] = Field(default_factory=list)
    if TYPE_CHECKING:  # the declared value types: a type checker cannot evaluate declared()
        speed_max: float = declared("safety.speed_max")
        u_max: float = declared("safety.u_max")
        u_norm: Literal["inf", "2"] = declared("safety.u_norm")
        margin: float = declared("safety.margin")
        gains: tuple[float, float] = declared("safety.gains")
        sides: int = declared("safety.sides")
        segments: bool = declared("safety.segments")
    else:
        speed_max: declared("safety.speed_max")
        u_max: declared("safety.u_max")
        u_norm: declared("safety.u_norm")
        margin: declared("safety.margin")
        gains: declared("safety.gains")
        sides: declared("safety.sides")
        segments: declared("safety.segments")


class MissionSpec(SpecModel):
    """``[mission]``: where the mission must end (:mod:`locsec.models.mission`).

    Its settings are declared in :data:`locsec.config.settings.SETTINGS`.
    """

    if TYPE_CHECKING:  # the declared value types: a type checker cannot evaluate declared()
        arrive_within: float = declared("mission.arrive_within")
        goal: tuple[float, float] | None = declared("mission.goal")
        correction_max: float | None = declared("mission.correction_max")
    else:
        arrive_within: declared("mission.arrive_within")
        goal: declared("mission.goal")
        correction_max: declared("mission.correction_max")


def letter_nominal() -> NominalSpec:
    """The ``[nominal]`` of a file without that table: the letter's schedule."""
    return NominalSpec(
        kind="schedule",
        schedule=NominalSpec.model_fields["schedule"].get_default(call_default_factory=True),
    )


def controller_option_types() -> dict[str, Any]:
    """Types of the controller options that are checked at load (bounded, strict)."""
    return {
        "horizon": bounded_integer("iterations"),
        "samples": bounded_integer("iterations"),
        "max_iter": bounded_integer("iterations"),
        "max_rounds": bounded_integer("iterations"),
        "speed_max": bounded_number("option_bound"),
        "terminal_radius": bounded_number("option_bound"),
        "node_clearance": Std,
        "tol": bounded_number("tol"),
        "terminal_goal": tuple[Coord, Coord] | None,
        "belief": str,
        "solver": str,
        "plan_constraints": bool,
    }
