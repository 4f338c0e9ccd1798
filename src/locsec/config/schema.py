"""The scenario file's schema: one pydantic model per table (``[network]``, ``[dynamics]``, ...).

The models check each table's own types and bounds (strict numbers,
:mod:`locsec.config.fields`); the settings that depend on other tables are checked by the rules
of :mod:`locsec.config.rules` once the whole scenario is read, and the objects are built by
:mod:`locsec.config.build`. The whole scenario is :class:`locsec.config.scenario.Scenario`.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
import pydantic
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator
from pydantic_core import PydanticCustomError

from locsec.config.fields import (
    Coord,
    Gain,
    Input,
    Std,
    Step,
    Vec2,
    bounded_integer,
    bounded_number,
)
from locsec.config.letter import LETTER_SCHEDULE, RANDOM_MEAN, RANDOM_VARIANCE
from locsec.control.registry import CONTROLLERS
from locsec.errors import ValidationError
from locsec.models.safety import DEFAULT_GAINS, DEFAULT_MARGIN, DEFAULT_SIDES, MAX_SIDES, Polygon

__all__ = [
    "KIND_FIELDS",
    "NODE_PARAMETERS",
    "NOMINAL_FIELDS",
    "WAYPOINT_FIELDS",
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
    sigma: bounded_number("q") | None = None
    exponent: bounded_number("q") | None = None
    d0: bounded_number("q") | None = None
    sigma_db: bounded_number("q") | None = None
    p0_dbm: bounded_number("q") | None = None
    reference: bounded_integer("step") | None = None
    position_std: bounded_number("position_std") | None = None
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
    sigma: bounded_number("sigma") | list[bounded_number("sigma")] = 1.0
    rii: bounded_number("rii") | list[bounded_number("rii")] | Literal["max"] | None = None
    position_std: bounded_number("position_std") | list[bounded_number("position_std")] | None = (
        None
    )

    @model_validator(mode="wrap")
    @classmethod
    def _positions_from_table(cls, data: Any, handler: Any) -> Any:
        """With a node table and no ``nodes``: ``nodes`` are the table's positions."""
        table = isinstance(data, dict) and isinstance(data.get("node"), list)
        filled = table and "nodes" not in data
        if filled:  # distinct placeholders, replaced by the validated positions below
            data = {**data, "nodes": [[float(k), 0.0] for k in range(len(data["node"]))]}
        spec = handler(data)
        if spec.node is not None:
            positions = [n.position for n in spec.node]
            if filled:
                spec.__dict__["nodes"] = positions
            elif [tuple(q) for q in spec.nodes] != [tuple(q) for q in positions]:
                raise PydanticCustomError(
                    "value_error",
                    "nodes differ from the positions of [[network.node]]: give one of the two",
                )
        return spec


class DynamicsSpec(SpecModel):
    """``[dynamics]``: the agent's motion model, eq. (2) or a wheeled robot.

    Parameters
    ----------
    kind : {"double_integrator", "unicycle", "bicycle"}
        ``"double_integrator"``: eq. (2), state ``(p_x, p_y, v_x, v_y)``, input an acceleration
        ``(u_x, u_y)``; ``"unicycle"``: state ``(p_x, p_y, theta, v)``, inputs ``(a, omega)``;
        ``"bicycle"``: the kinematic bicycle, inputs ``(a, delta_f)``
        (:mod:`locsec.models.vehicles`).
    dt : float
        Sampling period (s).
    q : float, list of 4 or 4x4
        Disturbance covariance ``Q`` on the state (in the state's own coordinates).
    wheelbase : float
        Bicycle only: ``L`` in metres (default 1).
    max_steer : float
        Bicycle only: steering saturation in radians, in ``(0, pi/2)`` (default ``pi/3``).
    """

    kind: Literal["double_integrator", "unicycle", "bicycle"] = "double_integrator"
    dt: bounded_number("dt") = 1.0
    q: bounded_number("q") | list[bounded_number("q")] | list[list[bounded_number("q")]] = 1e-4
    wheelbase: bounded_number("u_max") | None = None
    max_steer: bounded_number("u_max") | None = None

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

    Parameters
    ----------
    kind : {"schedule", "waypoints"}
        ``"schedule"``: the open-loop piecewise-constant ``schedule``; ``"waypoints"``: PD tracking
        of ``waypoints`` (the fields below it), a function of the agent's own estimate.
    schedule : list of {start, u}
        Segments of the open-loop input, required with ``kind = "schedule"`` (a file without a
        ``[nominal]`` table gets the letter's).
    waypoints : list of [x, y]
        Waypoints in metres, targeted in order (``kind = "waypoints"``).
    gain : float
        Position gain of the PD law ``u = clip(gain (w - p_hat) - damping v_hat, -u_max, u_max)``
        towards the current waypoint ``w``, from the agent's estimate ``(p_hat, v_hat)``.
    damping : float
        Velocity gain of the same law.
    speed, heading_gain, speed_gain, turn_max : float
        ``kind = "heading"`` (a unicycle or bicycle,
        :class:`locsec.models.vehicles.HeadingTracker`): ``a = clip(speed_gain (speed - v),
        +-u_max)`` and ``u_1 = clip(heading_gain wrap(bearing to w - theta), +-turn_max)`` (turn
        rate or steering angle). Defaults 1, 1, 0.5, 1.
    """

    kind: Literal["schedule", "waypoints", "heading"] = "schedule"
    schedule: list[SegmentSpec] = Field(
        default_factory=lambda: [SegmentSpec(start=s, u=u) for s, u in LETTER_SCHEDULE]
    )
    waypoints: list[Vec2] = Field(default_factory=list)
    arrive_by: list[Step] = Field(default_factory=list)
    gain: bounded_number("gain") = 0.3
    damping: bounded_number("gain") = 0.8
    u_max: bounded_number("u_max") = 2.0
    speed: Std = 1.0
    heading_gain: bounded_number("gain") = 1.0
    speed_gain: bounded_number("gain") = 0.5
    turn_max: bounded_number("u_max") = 1.0


class AdversarySpec(SpecModel):
    """``[adversary]``: the particle filter's settings (see :mod:`locsec.adversary`).

    Parameters
    ----------
    prior_mean : list of 4 float, optional
        Mean of the Gaussian prior over ``(p_x, p_y, v_x, v_y)``; default: the true ``start``.
    input_knowledge : {"applied", "nominal", "none"}
        What the adversary's motion model knows of the agent's input: ``"applied"`` (the input
        actually applied, nominal plus secrecy change; the letter's stance, favourable to the
        adversary), ``"nominal"`` (the nominal policy's input only; the secrecy change is an
        unknown input, its velocity noise inflated by ``unknown_input_std``) or ``"none"``
        (constant velocity, its noise inflated by ``unknown_input_std``).
    resampling : {"systematic", "multinomial", "residual"}
        Resampling scheme (:mod:`locsec.core.resampling`).
    prior_center : {"drawn", "truth"}
        Where each run's prior is centred: ``"drawn"`` (default) on a draw from
        ``N(prior_mean, prior_std^2)``, so the true start is a draw from the adversary's prior
        (the Bayesian setting of the posterior bound); ``"truth"`` on ``prior_mean`` itself
        (locsec 0.1's only mode: an adversary that starts out knowing the truth).
    filter : {"bootstrap", "rbpf"}
        The particle filter: the bootstrap filter over ``(p, v)`` (locsec 0.1's), or the
        Rao-Blackwellised (marginalised) filter, particles for the position and a Kalman
        filter for the velocity given each particle's path (Schön, Gustafsson and Nordlund
        2005; :class:`~locsec.adversary.RaoBlackwellisedFilter`), which needs fewer particles
        for the same accuracy and has no roughening.
    kernel : {"auto", "numpy", "numba"}
        How the filter steps: ``"numpy"`` (the reference), ``"numba"`` (one compiled pass per
        run, :mod:`locsec.adversary.kernels`, the ``fast`` extra: both filters, every sensor model,
        uncertain nodes; the same random numbers, results equal to rounding) or ``"auto"``
        (default): numba where it is installed and the filter's motion model is the double
        integrator, else numpy.
    emulation : {"independent", "oracle"}
        How the agent emulates this filter (footnote 3): ``"independent"`` (its own copy of
        the filter, its own particles, on ranges it simulates from its own state estimate with
        its own noise; the default) or ``"oracle"`` (the adversary's own filter state, as if the
        agent saw the adversary's noise; locsec 0.1's only mode).
    motion : {"true", "double_integrator"}
        The filter's motion model: the agent's own dynamics (``"true"``; for a unicycle or
        bicycle the bootstrap filter moves its particles by the robot's step plus ``N(0, Q)``;
        the Rao-Blackwellised filter needs the double integrator) or, for a wheeled robot, a
        mismatched adversary that filters ``(p, v)`` with the double integrator (a nearly
        constant-velocity model: needs ``input_knowledge = "none"``; its prior mean, by default,
        is ``start`` read as ``(p, v cos theta, v sin theta)``). No effect for the double
        integrator.
    """

    particles: bounded_integer("particles") = 2000
    prior_mean: list[Coord] | None = None
    prior_std: list[Std] = Field(default_factory=lambda: [1.0, 1.0, 0.1, 0.1])
    input_knowledge: Literal["applied", "nominal", "none"] = "applied"
    unknown_input_std: Std = 0.5
    resampling: Literal["systematic", "multinomial", "residual"] = "systematic"
    ess_threshold: bounded_number("fraction") = 0.5
    roughening: Std = 0.0
    kernel: Literal["auto", "numpy", "numba"] = "auto"
    emulation: Literal["independent", "oracle"] = "independent"
    prior_center: Literal["drawn", "truth"] = "drawn"
    filter: Literal["bootstrap", "rbpf"] = "rbpf"
    motion: Literal["true", "double_integrator"] = "true"


class ControllerSpec(SpecModel):
    """``[controller]``: which secrecy controller, and its settings.

    Parameters
    ----------
    name : str
        ``"taylor"`` (the letter's P2), ``"exact"``, ``"horizon"``, ``"expected"``, or the
        references ``"nominal"`` and ``"random"``.
    options : dict
        The controller's own options (see the controller options below), e.g.
        ``{horizon = 10, speed_max = 2.0}``.
    nodes : {"nominal", "expected", "worst"}
        With uncertain nodes (``position_std`` or ``candidates``): plan with the nominal
        positions, the mean ``det J`` of ``node_draws`` drawn node sets, or their smooth maximum
        (power mean of order ``worst_power``). :mod:`locsec.models.uncertain`.
    node_draws : int
        Node sets drawn for ``"expected"`` and ``"worst"`` (default 16).
    worst_power : float
        Order of the power mean of ``"worst"`` (default 16; larger: closer to the maximum).
    """

    name: str = "taylor"
    alpha: bounded_number("alpha") = 1.0
    d_max: bounded_number("d_max") = math.inf
    certainty_equivalent: Literal["adversary", "own"] = "adversary"
    nodes: Literal["nominal", "expected", "worst"] = "nominal"
    node_draws: bounded_integer("node_draws") = 16
    worst_power: bounded_number("worst_power") = 16.0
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


class RandomSpec(SpecModel):
    """``[random]``: the letter's random baseline (mean and variance of the change)."""

    mean: tuple[Input, Input] = RANDOM_MEAN
    variance: tuple[bounded_number("variance"), bounded_number("variance")] = RANDOM_VARIANCE


class MonteCarloSpec(SpecModel):
    """``[monte_carlo]``: runs, seed and the agent's own localisation error.

    Parameters
    ----------
    runs : int
        Monte Carlo runs ``R`` (at least 1), all simulated at once.
    seed : int
        Root seed (>= 0); every policy of a study gets the same disturbance and noise draws.
    self_localization_std : float
        Standard deviation of the agent's own state-estimate error (0: it knows its state); the
        agent's estimate is what a state-feedback nominal policy and ``certainty_equivalent =
        "own"`` use.
    """

    runs: bounded_integer("runs") = 100
    seed: bounded_integer("seed") = 0
    self_localization_std: Std = 0.0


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

    Parameters
    ----------
    keep_out : list of zones
        ``[[safety.keep_out]]`` tables, each a disc (``center``, ``radius``) or a convex polygon
        (``vertices``).
    speed_max : float
        Bound on the agent's speed (m/s; ``inf``: none).
    u_max : float
        Bound on the total input ``pi + delta`` (``inf``: none).
    u_norm : {"inf", "2"}
        The norm of ``u_max``: per coordinate, or Euclidean (an inscribed polygon).
    margin : float
        Distance in metres kept from every zone.
    gains : [float, float]
        HO-CBF gains ``(g1, g2)`` in ``(0, 1]``: ``h(p_{t+2}) >= (2 - g1 - g2) h(p_{t+1}) -
        (1 - g1)(1 - g2) h(p_t)``.
    sides : int
        Sides of the inscribed polygon of a 2-norm limit (speed, 2-norm input limit).
    """

    keep_out: list[ZoneSpec] = Field(default_factory=list)
    speed_max: bounded_number("option_bound") = math.inf
    u_max: bounded_number("option_bound") = math.inf
    u_norm: Literal["inf", "2"] = "inf"
    margin: Std = DEFAULT_MARGIN
    gains: tuple[Gain, Gain] = DEFAULT_GAINS
    sides: bounded_integer("iterations") = DEFAULT_SIDES

    @field_validator("sides")
    @classmethod
    def _sides(cls, value: int) -> int:
        if not 3 <= value <= MAX_SIDES:
            raise PydanticCustomError("value_error", f"must be an integer in [3, {MAX_SIDES}]")
        return value


class MissionSpec(SpecModel):
    """``[mission]``: where the mission must end (:mod:`locsec.models.mission`).

    Parameters
    ----------
    arrive_within : float
        The final position must lie within this distance (metres) of ``goal``; every
        controller is kept to it (``inf``: no requirement, the letter's scenario).
    goal : [x, y], optional
        The end point; default: the nominal policy's noise-free end point from ``start``.
    correction_max : float, optional
        The largest change norm each later decision may spend on correcting the end, which the
        terminal-feasible set of the non-planning controllers (taylor, random, your own)
        counts on; default: the nominal policy's largest input norm along its noise-free path.
    """

    arrive_within: bounded_number("arrive_within") = math.inf
    goal: Vec2 | None = None
    correction_max: bounded_number("correction") | None = None


def letter_nominal() -> NominalSpec:
    """The ``[nominal]`` of a file without that table: the letter's schedule."""
    return NominalSpec(
        kind="schedule",
        schedule=NominalSpec.model_fields["schedule"].get_default(call_default_factory=True),
    )


NOMINAL_FIELDS = tuple(NominalSpec.model_fields.items())
#: The fields each tracker kind of ``[nominal]`` reads (the others have no effect on it).
KIND_FIELDS = {
    "waypoints": ("waypoints", "arrive_by", "gain", "damping", "u_max"),
    "heading": (
        "waypoints",
        "arrive_by",
        "speed",
        "heading_gain",
        "speed_gain",
        "u_max",
        "turn_max",
    ),
}
WAYPOINT_FIELDS = (
    "waypoints",
    "arrive_by",
    "gain",
    "damping",
    "u_max",
    "speed",
    "heading_gain",
    "speed_gain",
    "turn_max",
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
