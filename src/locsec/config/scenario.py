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
"""

from __future__ import annotations

import contextlib
import contextvars
import json
import math
import os
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import replace
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import pydantic
import tomli_w
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from locsec.adversary import ParticleFilter, RaoBlackwellisedFilter
from locsec.checks import BOUNDS
from locsec.config.files import check_input_path, parse_toml, read_input_file
from locsec.control.base import Controller, ControllerSettings
from locsec.control.baselines import NominalController, RandomController
from locsec.control.registry import CONTROLLERS, PLANNING_CONTROLLERS, make_controller
from locsec.errors import MISSING, ValidationError
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.mission import Mission, nominal_inputs, nominal_path
from locsec.models.network import Network
from locsec.models.plant import Plant
from locsec.models.policies import NominalPolicy, Schedule, WaypointTracker
from locsec.models.safety import (
    DEFAULT_GAINS,
    DEFAULT_MARGIN,
    DEFAULT_SIDES,
    MAX_SIDES,
    Disc,
    Polygon,
    Safety,
)
from locsec.models.uncertain import NodeUncertainty
from locsec.models.vehicles import HeadingTracker, KinematicBicycle, Unicycle, to_cartesian

__all__ = ["Scenario", "letter_scenario", "load_scenario", "parse_scenario"]

#: None: settings that have no effect are refused (the default); a list: they are collected in
#: it instead (:func:`collect_idle_settings`, for a sweep's points).
_IDLE: contextvars.ContextVar[list[ValidationError] | None] = contextvars.ContextVar(
    "locsec_idle_settings", default=None
)


def is_idle(problem: ValidationError) -> bool:
    """Whether ``problem`` is a setting that has no effect (rather than a wrong value)."""
    return "has no effect" in problem.reason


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


def _type_name(value: Any) -> str:
    if isinstance(value, bool | np.bool_):
        return "a boolean"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list | tuple):
        return "a list"
    if isinstance(value, dict):
        return "a table"
    return type(value).__name__


def _number(kind: str) -> Any:
    """A float field bounded by ``BOUNDS[kind]``, strict: an integer is accepted (TOML writes
    ``1`` for ``1.0``), a boolean or a string is not; NaN never, ``inf`` only where it means
    "no bound"."""
    bound = BOUNDS[kind]

    def check(value: Any) -> float:
        if isinstance(value, bool | np.bool_) or not isinstance(
            value, int | float | np.integer | np.floating
        ):
            raise PydanticCustomError(
                "number_type", "must be a number, not {kind}", {"kind": _type_name(value)}
            )
        try:
            number = float(value)
        except OverflowError:
            number = math.copysign(math.inf, value)
        if math.isnan(number):
            raise PydanticCustomError("value_error", "must be a number, not nan")
        if not bound.contains(number):
            raise PydanticCustomError("value_error", f"must be {bound.describe()}")
        return number

    return Annotated[float, Field(allow_inf_nan=bound.inf_ok), BeforeValidator(check)]


def _integer(kind: str) -> Any:
    """An integer field bounded by ``BOUNDS[kind]`` (no booleans, no floats, no strings)."""
    bound = BOUNDS[kind]

    def check(value: Any) -> int:
        if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
            raise PydanticCustomError(
                "integer_type", "must be an integer, not {kind}", {"kind": _type_name(value)}
            )
        if not bound.contains(value):
            raise PydanticCustomError("value_error", f"must be an integer {bound.describe()}")
        return int(value)

    return Annotated[int, BeforeValidator(check)]


Coord = _number("coordinate")
Input = _number("input")
Std = _number("std")
Step = _integer("step")
Finite = Annotated[float, Field(allow_inf_nan=False)]
Vec2 = tuple[Coord, Coord]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class NodeSpec(_Model):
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
    sigma: _number("q") | None = None
    exponent: _number("q") | None = None
    d0: _number("q") | None = None
    sigma_db: _number("q") | None = None
    p0_dbm: _number("q") | None = None
    reference: _integer("step") | None = None
    position_std: _number("position_std") | None = None
    candidates: list[Vec2] | None = Field(default=None, min_length=1)


#: The parameters each kind of node takes: (required, optional).
_NODE_PARAMETERS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "range": (("sigma",), ("exponent", "d0")),
    "bearing": (("sigma",), ()),
    "rss": (("sigma_db", "exponent"), ("p0_dbm", "d0")),
    "tdoa": (("sigma", "reference"), ()),
}


class NetworkSpec(_Model):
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
    sigma: _number("sigma") | list[_number("sigma")] = 1.0
    rii: _number("rii") | list[_number("rii")] | Literal["max"] | None = None
    position_std: _number("position_std") | list[_number("position_std")] | None = None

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


class DynamicsSpec(_Model):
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
    dt: _number("dt") = 1.0
    q: _number("q") | list[_number("q")] | list[list[_number("q")]] = 1e-4
    wheelbase: _number("u_max") | None = None
    max_steer: _number("u_max") | None = None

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


class SegmentSpec(_Model):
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


class NominalSpec(_Model):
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
        default_factory=lambda: [
            SegmentSpec(start=0, u=(0.5, 0.5)),
            SegmentSpec(start=6, u=(0.9, -1.8)),
        ]
    )
    waypoints: list[Vec2] = Field(default_factory=list)
    arrive_by: list[Step] = Field(default_factory=list)
    gain: _number("gain") = 0.3
    damping: _number("gain") = 0.8
    u_max: _number("u_max") = 2.0
    speed: Std = 1.0
    heading_gain: _number("gain") = 1.0
    speed_gain: _number("gain") = 0.5
    turn_max: _number("u_max") = 1.0


class AdversarySpec(_Model):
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

    particles: _integer("particles") = 2000
    prior_mean: list[Coord] | None = None
    prior_std: list[Std] = Field(default_factory=lambda: [1.0, 1.0, 0.1, 0.1])
    input_knowledge: Literal["applied", "nominal", "none"] = "applied"
    unknown_input_std: Std = 0.5
    resampling: Literal["systematic", "multinomial", "residual"] = "systematic"
    ess_threshold: _number("fraction") = 0.5
    roughening: Std = 0.0
    kernel: Literal["auto", "numpy", "numba"] = "auto"
    emulation: Literal["independent", "oracle"] = "independent"
    prior_center: Literal["drawn", "truth"] = "drawn"
    filter: Literal["bootstrap", "rbpf"] = "rbpf"
    motion: Literal["true", "double_integrator"] = "true"


class ControllerSpec(_Model):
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
    alpha: _number("alpha") = 1.0
    d_max: _number("d_max") = math.inf
    certainty_equivalent: Literal["adversary", "own"] = "adversary"
    nodes: Literal["nominal", "expected", "worst"] = "nominal"
    node_draws: _integer("node_draws") = 16
    worst_power: _number("worst_power") = 16.0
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

    mean: tuple[Input, Input] = (-0.5, 0.0)
    variance: tuple[_number("variance"), _number("variance")] = (0.25, 0.01)


class MonteCarloSpec(_Model):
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

    runs: _integer("runs") = 100
    seed: _integer("seed") = 0
    self_localization_std: Std = 0.0


def _gain(value: Any) -> float:
    """A HO-CBF gain: a number in ``(0, 1]`` (strict: no booleans or strings)."""
    if isinstance(value, bool | np.bool_) or not isinstance(
        value, int | float | np.integer | np.floating
    ):
        raise PydanticCustomError(
            "number_type", "must be a number, not {kind}", {"kind": _type_name(value)}
        )
    number = float(value)
    if not 0.0 < number <= 1.0:  # NaN: False
        raise PydanticCustomError("value_error", "must be in (0, 1]")
    return number


Gain = Annotated[float, BeforeValidator(_gain)]


class ZoneSpec(_Model):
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


class SafetySpec(_Model):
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
    speed_max: _number("option_bound") = math.inf
    u_max: _number("option_bound") = math.inf
    u_norm: Literal["inf", "2"] = "inf"
    margin: Std = DEFAULT_MARGIN
    gains: tuple[Gain, Gain] = DEFAULT_GAINS
    sides: _integer("iterations") = DEFAULT_SIDES

    @field_validator("sides")
    @classmethod
    def _sides(cls, value: int) -> int:
        if not 3 <= value <= MAX_SIDES:
            raise PydanticCustomError("value_error", f"must be an integer in [3, {MAX_SIDES}]")
        return value


class MissionSpec(_Model):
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

    arrive_within: _number("arrive_within") = math.inf
    goal: Vec2 | None = None
    correction_max: _number("correction") | None = None


def option_dependency_problems(name: str, options: dict[str, Any]) -> list[ValidationError]:
    """Controller options that another option's value leaves unread (a silent no-op).

    ``samples`` is read only with ``belief = "particles"`` (the default of ``expected`` alone),
    ``target`` only with ``objective = "posterior"`` and ``terminal_goal`` only with a finite
    ``terminal_radius``. An option of the wrong type is left to the type check's message.
    """
    belief = options.get("belief", "particles" if name == "expected" else "point")
    objective = options.get("objective", "det_j")
    radius = options.get("terminal_radius", math.inf)
    needs = []
    if isinstance(belief, str):
        why = f"with belief = {belief!r} (it sizes belief = 'particles')"
        needs.append(("samples", belief != "particles", why))
    if isinstance(objective, str):
        needs.append(("target", objective != "posterior", "without objective = 'posterior'"))
    if isinstance(radius, int | float) and not isinstance(radius, bool) and radius == radius:
        needs.append(("terminal_goal", math.isinf(radius), "without a finite terminal_radius"))
    return [
        ValidationError(f"controller.options.{key}", options[key], f"has no effect {why}")
        for key, idle, why in needs
        if key in options and idle
    ]


class Scenario(_Model):
    """A whole scenario: the network, the agent, the adversary, the controller, the runs.

    Parameters
    ----------
    name : str
        Name of the scenario (in the results' ``summary.json``).
    description : str
        Free text.
    steps : int
        Control steps ``T`` of the mission (inputs ``u_0 .. u_{T-1}``; positions ``p_0 .. p_T``).
    start : list of 4 float
        True initial state ``(p_x, p_y, v_x, v_y)``; for a unicycle or bicycle
        ``(p_x, p_y, theta, v)``.
    """

    name: str = "scenario"
    description: str = ""
    steps: _integer("steps") = 10
    start: list[Coord] = Field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])
    network: NetworkSpec
    dynamics: DynamicsSpec = Field(default_factory=DynamicsSpec)
    nominal: NominalSpec = Field(default_factory=lambda: _letter_nominal())
    adversary: AdversarySpec = Field(default_factory=AdversarySpec)
    controller: ControllerSpec = Field(default_factory=ControllerSpec)
    random: RandomSpec = Field(default_factory=RandomSpec)
    monte_carlo: MonteCarloSpec = Field(default_factory=MonteCarloSpec)
    safety: SafetySpec = Field(default_factory=SafetySpec)
    mission: MissionSpec = Field(default_factory=MissionSpec)

    # -- building the library objects ---------------------------------------------------------
    def build_network(self) -> Network:
        with _field_prefix("network"):
            if self.network.node is not None:
                return _table_network(self.network)
            nodes = np.array(self.network.nodes, dtype=float).reshape(-1, 2)
            rii = self.network.rii
            if rii == "max":  # Section II-A: every node as informative as the best one
                sigma = np.broadcast_to(np.asarray(self.network.sigma, dtype=float), len(nodes))
                rii = float(np.max(1.0 / sigma**2))
            return Network(nodes, self.network.sigma, rii)

    def build_dynamics(self) -> DoubleIntegrator | Unicycle | KinematicBicycle:
        spec = self.dynamics
        with _field_prefix("dynamics"):
            q = np.array(spec.q, dtype=float)
            if spec.kind == "double_integrator":
                return DoubleIntegrator(spec.dt, q)
            if spec.kind == "unicycle":
                return Unicycle(spec.dt, q)
            extra = {k: getattr(spec, k) for k in ("wheelbase", "max_steer")}
            return KinematicBicycle(spec.dt, q, **{k: v for k, v in extra.items() if v is not None})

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
            if spec.kind == "heading":
                return HeadingTracker(
                    np.array(spec.waypoints),
                    tuple(spec.arrive_by),
                    spec.speed,
                    spec.heading_gain,
                    spec.speed_gain,
                    spec.u_max,
                    spec.turn_max,
                )
            return WaypointTracker(
                np.array(spec.waypoints), tuple(spec.arrive_by), spec.gain, spec.damping, spec.u_max
            )

    def build_plant(self) -> Plant:
        """Network, dynamics and nominal policy for :func:`locsec.sim.rollout.rollout`."""
        if self.steps < 1:
            raise ValidationError("steps", self.steps, "must be a positive integer")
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
        spec = self.mission
        if math.isinf(spec.arrive_within):
            return None
        plant = plant or self.build_plant()
        states = nominal_path(plant, self.build_start())
        inputs = nominal_inputs(plant, states)
        goal = states[-1, :2] if spec.goal is None else spec.goal
        correction = spec.correction_max
        if correction is None:
            correction = float(np.linalg.norm(inputs, axis=-1).max(initial=0.0))
        with _field_prefix("mission"):
            return Mission(spec.arrive_within, tuple(goal), correction)

    def build_node_uncertainty(self) -> NodeUncertainty | None:
        """How roughly the agent knows the nodes (``position_std`` / ``candidates``), or None."""
        spec = self.network
        with _field_prefix("network"):
            n = len(spec.nodes)
            if spec.node is not None:
                if spec.position_std is not None:
                    raise ValidationError(
                        "position_std",
                        spec.position_std,
                        "is per node with [[network.node]]: give each node its position_std",
                    )
                std = [node.position_std or 0.0 for node in spec.node]
                cands = [node.candidates for node in spec.node]
                for j, node in enumerate(spec.node):
                    if node.candidates is not None and node.position_std is not None:
                        raise ValidationError(
                            f"node[{j}].candidates",
                            node.candidates,
                            "give position_std or candidates, not both",
                        )
                if not any(std) and all(c is None for c in cands):
                    return None
                uncertainty = NodeUncertainty(np.array(std, dtype=float), tuple(cands))
                uncertainty.check_nodes(np.array(spec.nodes, dtype=float))
                return uncertainty
            if spec.position_std is None:
                return None
            values = np.asarray(spec.position_std, dtype=float).reshape(-1)
            if values.size not in (1, n):
                raise ValidationError(
                    "position_std", spec.position_std, f"must be one value or one per node ({n})"
                )
            return NodeUncertainty(np.broadcast_to(values, (n,)).copy())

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
        kind = RaoBlackwellisedFilter if spec.filter == "rbpf" else ParticleFilter
        motion = plant.dynamics
        if spec.motion == "double_integrator" and not isinstance(motion, DoubleIntegrator):
            # A mismatched adversary: a (nearly) constant-velocity model of a wheeled robot, its
            # Q the plant's read in (p, v) coordinates; the prior over (p, v) of the start.
            motion = DoubleIntegrator(motion.dt, motion.q)
            if spec.prior_mean is None:
                mean = to_cartesian(mean)
        with _field_prefix("adversary"):
            return kind(
                motion,
                plant.network,
                n_particles=spec.particles if particles is None else particles,
                prior_mean=np.array(mean, dtype=float),
                prior_std=np.array(spec.prior_std, dtype=float),
                prior_center=spec.prior_center,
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
        """The scenario's secrecy controller, optionally with another name or alpha.

        ``controller.options`` apply to the scenario's own ``controller.name`` only; another
        ``name`` gets its defaults and ``options``.
        """
        spec = self.controller
        name = name or spec.name
        # The file's options are its own controller's (as in compare): not another's.
        merged = {**(spec.options if name == spec.name else {}), **options}
        with _field_prefix("controller"):
            if alpha is not None:
                _check_value(_number("alpha"), alpha, ("alpha",))
            _check_options(name, merged)
            robot = self._robot_controller_problems(name, merged)
            # The options passed here (the file's own were checked when it loaded).
            robot += [
                p
                for p in option_dependency_problems(name, merged)
                if p.field.rsplit(".", 1)[-1] in options
            ]
            if robot:
                # (inside the "controller" prefix: the fields without it)
                raise ValidationError.collect(
                    [
                        ValidationError(p.field.removeprefix("controller."), p.value, p.reason)
                        for p in robot
                    ]
                )
            settings = ControllerSettings(
                alpha=spec.alpha if alpha is None else alpha,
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
            try:
                return make_controller(name, settings, **merged)
            except ValidationError as exc:
                raise _option_error(exc, name, merged) from None

    def build_random(self) -> RandomController:
        with _field_prefix("random"):
            return RandomController(self.random.mean, self.random.variance)

    def build_nominal(self) -> NominalController:
        return NominalController()

    def build_safety(self) -> Safety:
        """The ``[safety]`` constraints (:class:`locsec.models.safety.Safety`; empty without the
        table: :attr:`~locsec.models.safety.Safety.is_empty`)."""
        spec = self.safety
        with _field_prefix("safety"):
            zones: list[Disc | Polygon] = []
            for k, zone in enumerate(spec.keep_out):
                try:
                    if zone.vertices is not None:
                        zones.append(Polygon(np.array(zone.vertices, dtype=float)))
                    else:
                        zones.append(Disc(zone.center, zone.radius))  # type: ignore[arg-type]
                except ValidationError as exc:
                    raise exc.prefixed(f"keep_out[{k}].") from None
            return Safety(
                tuple(zones),
                speed_max=spec.speed_max,
                u_max=spec.u_max,
                u_norm=spec.u_norm,
                margin=spec.margin,
                gains=spec.gains,
                sides=spec.sides,
            )

    def check(self) -> None:
        """Build every object once so that every field is checked; raise listing every problem."""
        problems = self.problems()
        if problems:
            raise ValidationError.collect(problems)

    def problems(self) -> list[ValidationError]:
        """Every problem found by building the library objects (empty: the scenario is valid)."""
        problems: list[ValidationError] = []

        def attempt(build: Any) -> Any:
            try:
                return build()
            except ValidationError as exc:
                problems.append(exc)
                return None

        nominal = self._nominal_problems()
        problems += nominal
        network = attempt(self.build_network)
        dynamics = attempt(self.build_dynamics)
        policy = None if nominal else attempt(self.build_policy)
        attempt(self.build_start)
        if network is not None and dynamics is not None and policy is not None:
            plant = Plant(network, dynamics, policy, self.steps)
            attempt(lambda: self.build_adversary(plant))
        attempt(self.build_controller)
        attempt(self.build_random)
        attempt(self.build_safety)
        problems += self._dynamics_problems()
        uncertainty = attempt(self.build_node_uncertainty)
        if uncertainty is not None and not uncertainty.is_exact:
            problems += self._uncertainty_problems()
        problems += self._no_effect_problems(uncertainty is not None and not uncertainty.is_exact)
        if network is not None:
            problems += self._network_problems(network)
        seen: set[tuple[str, str]] = set()
        unique = []
        for problem in (p for group in problems for p in group.problems):
            if (problem.field, problem.reason) not in seen:
                seen.add((problem.field, problem.reason))
                unique.append(problem)
        idle = _IDLE.get()
        if idle is not None:
            idle += [p for p in unique if is_idle(p)]
            unique = [p for p in unique if not is_idle(p)]
        return unique

    def _no_effect_problems(self, uncertain: bool) -> list[ValidationError]:
        """Settings that would be silently ignored: node planning without uncertain nodes, its
        parameters where the planning does not read them, plan constraints without [safety] or
        with the IPOPT reference, [safety] settings no constraint reads, controller options
        another option leaves unread; and a start inside a keep-out zone or its margin. (A
        nominal or random controller's alpha is read: it weighs the Gymnasium reward.)"""
        found = []
        ctrl = self.controller
        # (a value other than the default: a copy made by with_updates sets every field)
        defaults = {k: f.default for k, f in ControllerSpec.model_fields.items()}
        given = {k for k in ("node_draws", "worst_power") if getattr(ctrl, k) != defaults[k]}
        if ctrl.nodes != "nominal" and not uncertain:
            found.append(
                ValidationError(
                    "controller.nodes",
                    ctrl.nodes,
                    "has no effect: no node has position_std or candidates (the nodes are known)",
                )
            )
        for key, modes in (("node_draws", ("expected", "worst")), ("worst_power", ("worst",))):
            if key in given and ctrl.nodes not in modes:
                found.append(
                    ValidationError(
                        f"controller.{key}",
                        getattr(ctrl, key),
                        f"has no effect with controller.nodes = {ctrl.nodes!r}",
                    )
                )
        plan_constraints = ctrl.options.get("plan_constraints")
        if isinstance(plan_constraints, bool) and self.build_safety_or_none() is None:
            # (false as well: the default without [safety] already)
            found.append(
                ValidationError(
                    "controller.options.plan_constraints",
                    plan_constraints,
                    "has no effect without a [safety] table",
                )
            )
        adv = self.adversary
        if adv.ess_threshold == 0:  # the effective sample size is never below 0: no resampling
            adv_defaults = {k: f.default for k, f in AdversarySpec.model_fields.items()}
            for key in ("resampling", "roughening"):
                if getattr(adv, key) != adv_defaults[key]:
                    found.append(
                        ValidationError(
                            f"adversary.{key}",
                            getattr(adv, key),
                            "has no effect with ess_threshold = 0 (the filter never resamples)",
                        )
                    )
        safety = self.build_safety_or_none()
        if (
            plan_constraints is True
            and safety is not None
            and ctrl.options.get("solver") == "ipopt"
        ):
            found.append(
                ValidationError(
                    "controller.options.plan_constraints",
                    True,
                    "is not carried by the IPOPT reference (solver = 'ipopt' plans without "
                    "the constraints; the first step is still filtered): remove one",
                )
            )
        if safety is not None and safety.keep_out and len(self.start) == 4:
            distance = safety.signed_distance(np.array(self.start[:2], dtype=float))
            k = int(np.argmin(distance))
            if distance[k] < 0:
                found.append(
                    ValidationError(
                        "start",
                        self.start,
                        f"is inside keep-out zone {k} (safety.keep_out[{k}]): no safe path "
                        "starts there",
                    )
                )
            elif distance[k] < safety.margin:  # h(p_0) < 0: the barrier's guarantee needs h >= 0
                found.append(
                    ValidationError(
                        "start",
                        self.start,
                        f"is {distance[k]:.6g} m from keep-out zone {k} (safety.keep_out[{k}]), "
                        f"within safety.margin = {safety.margin:g} m: the safe set starts at "
                        "the margin; move the start out or lower the margin",
                    )
                )
        found += self._safety_setting_problems()
        found += self._mission_problems()
        found += option_dependency_problems(ctrl.name, ctrl.options)
        return found

    def _mission_problems(self) -> list[ValidationError]:
        """``[mission]`` settings read only with a finite ``arrive_within``, and a controller's
        own ``terminal_radius`` beside a mission (the mission sets it: two would disagree)."""
        spec = self.mission
        found = []
        if math.isinf(spec.arrive_within):
            for key in ("goal", "correction_max"):
                if getattr(spec, key) is not None:
                    found.append(
                        ValidationError(
                            f"mission.{key}",
                            getattr(spec, key),
                            "has no effect without a finite mission.arrive_within",
                        )
                    )
        elif "terminal_radius" in self.controller.options:
            found.append(
                ValidationError(
                    "controller.options.terminal_radius",
                    self.controller.options["terminal_radius"],
                    f"conflicts with mission.arrive_within = {spec.arrive_within:g}: the "
                    "mission sets every controller's arrival; remove one",
                )
            )
        return found

    def _safety_setting_problems(self) -> list[ValidationError]:
        """``[safety]`` settings (other than their defaults) that no constraint would read."""
        spec = self.safety
        defaults = {k: f.default for k, f in SafetySpec.model_fields.items()}
        changed = {
            k for k in ("margin", "gains", "u_norm", "sides") if getattr(spec, k) != defaults[k]
        }
        polygon = math.isfinite(spec.speed_max) or (
            math.isfinite(spec.u_max) and spec.u_norm == "2"
        )
        unread = {
            "margin": (not spec.keep_out, "without a keep-out zone ([[safety.keep_out]])"),
            "gains": (not spec.keep_out, "without a keep-out zone ([[safety.keep_out]])"),
            "u_norm": (not math.isfinite(spec.u_max), "without an input limit (safety.u_max)"),
            "sides": (
                not polygon,
                "without a 2-norm limit (safety.speed_max, or safety.u_max with u_norm = '2')",
            ),
        }
        return [
            ValidationError(f"safety.{name}", getattr(spec, name), f"has no effect {why}")
            for name, (idle, why) in unread.items()
            if name in changed and idle
        ]

    def build_safety_or_none(self) -> Safety | None:
        """The ``[safety]`` constraints, or None without any (or when they are invalid)."""
        try:
            safety = self.build_safety()
        except ValidationError:
            return None
        return None if safety.is_empty else safety

    def _network_problems(self, network: Network) -> list[ValidationError]:
        """Settings that a network of sensor models (not range-only) does not support."""
        if network.plain:
            return []
        found = []
        options = self.controller.options
        if options.get("objective") == "posterior" and options.get("solver") == "ipopt":
            found.append(
                ValidationError(
                    "controller.options.solver",
                    "ipopt",
                    "the IPOPT reference of the posterior objective supports range-only "
                    "networks; use solver = 'newton' for sensor models",
                )
            )
        return found

    def _uncertainty_problems(self) -> list[ValidationError]:
        """Settings that uncertain node positions (footnote 1) do not support."""
        found = []
        if self.adversary.emulation == "oracle":
            found.append(
                ValidationError(
                    "adversary.emulation",
                    "oracle",
                    "is the adversary's own filter, which measures with the true nodes: the "
                    "agent would see them; use emulation = 'independent' with uncertain nodes",
                )
            )
        if self.controller.nodes != "nominal":
            options = self.controller.options
            if options.get("objective") == "posterior":
                found.append(
                    ValidationError(
                        "controller.nodes",
                        self.controller.nodes,
                        "planning against node draws supports the det_j objective only; use "
                        "nodes = 'nominal' with objective = 'posterior'",
                    )
                )
            if options.get("solver") == "ipopt":
                found.append(
                    ValidationError(
                        "controller.options.solver",
                        "ipopt",
                        "the IPOPT reference plans with one node set; use solver = 'newton' "
                        "with controller.nodes = 'expected' or 'worst'",
                    )
                )
        return found

    def _dynamics_problems(self) -> list[ValidationError]:
        """Settings that the chosen ``dynamics.kind`` does not support
        (:mod:`locsec.models.vehicles`)."""
        dyn, found = self.dynamics, []
        for key in ("wheelbase", "max_steer"):
            if dyn.kind != "bicycle" and getattr(dyn, key) is not None:
                found.append(
                    ValidationError(
                        f"dynamics.{key}", getattr(dyn, key), 'is for kind = "bicycle" only'
                    )
                )
        if dyn.kind == "double_integrator":
            if self.adversary.motion == "double_integrator":
                found.append(
                    ValidationError(
                        "adversary.motion",
                        "double_integrator",
                        "has no effect: the agent is the double integrator (motion is for a "
                        "wheeled robot's mismatched adversary)",
                    )
                )
            if self.nominal.kind == "heading":
                found.append(
                    ValidationError(
                        "nominal.kind",
                        "heading",
                        "steers a unicycle or bicycle (dynamics.kind); the double integrator "
                        'tracks waypoints with kind = "waypoints"',
                    )
                )
            return found
        robot = f"dynamics.kind = {dyn.kind!r}"
        if self.nominal.kind == "waypoints":
            found.append(
                ValidationError(
                    "nominal.kind",
                    "waypoints",
                    f'is the double integrator\'s PD law; with {robot} use kind = "heading"',
                )
            )
        found += self._robot_controller_problems(self.controller.name, self.controller.options)
        spec = self.safety
        if spec.keep_out or math.isfinite(spec.speed_max) or math.isfinite(spec.u_max):
            found.append(
                ValidationError(
                    "safety",
                    MISSING,
                    f"the safety constraints are for the double integrator; not with {robot}",
                )
            )
        adv = self.adversary
        if adv.motion == "double_integrator" and adv.input_knowledge != "none":
            found.append(
                ValidationError(
                    "adversary.input_knowledge",
                    adv.input_knowledge,
                    f"a double-integrator adversary cannot use the inputs of {robot}: set "
                    "input_knowledge = 'none' (a constant-velocity model) with motion = "
                    "'double_integrator'",
                )
            )
        return found

    def _robot_controller_problems(
        self, name: str, options: dict[str, Any]
    ) -> list[ValidationError]:
        """What the planner ``name`` with ``options`` cannot do on this wheeled robot."""
        if self.dynamics.kind == "double_integrator":
            return []
        robot = f"dynamics.kind = {self.dynamics.kind!r}"
        found: list[ValidationError] = []
        if name in ("exact", "horizon", "expected"):
            if options.get("objective") == "posterior":
                found.append(
                    ValidationError(
                        "controller.options.objective",
                        "posterior",
                        f"the posterior recursion is written for eq. (2); not with {robot}",
                    )
                )
            if options.get("speed_max") is not None:
                found.append(
                    ValidationError(
                        "controller.options.speed_max",
                        options["speed_max"],
                        f"bounds the double integrator's velocity; not with {robot}",
                    )
                )
            default = "particles" if name == "expected" else "point"
            samples_belief = options.get("belief", default) != "point"
            if samples_belief and self.adversary.motion == "double_integrator":
                found.append(
                    ValidationError(
                        "controller.name",
                        name,
                        "averages over the emulated filter's particles, which a "
                        "double-integrator adversary keeps in other coordinates than "
                        f"{robot}: use adversary.motion = 'true' or belief = 'point'",
                    )
                )
        return found

    def _nominal_problems(self) -> list[ValidationError]:
        """Settings of ``[nominal]`` that are missing for its kind, or that its kind ignores."""
        spec, given = self.nominal, self.nominal.model_fields_set
        out = []
        defaults = {k: f.get_default(call_default_factory=True) for k, f in _NOMINAL_FIELDS}
        if spec.kind == "schedule":
            if "schedule" not in given:
                out.append(
                    ValidationError(
                        "nominal.schedule",
                        MISSING,
                        'is missing: kind = "schedule" needs schedule = [{start = 0, u = [ux, '
                        "uy]}, ...] (only a file without a [nominal] table gets the letter's)",
                    )
                )
            for key in _WAYPOINT_FIELDS:
                if key in given and getattr(spec, key) != defaults[key]:
                    out.append(
                        ValidationError(
                            f"nominal.{key}",
                            getattr(spec, key),
                            'is a waypoint setting: it has no effect with kind = "schedule" '
                            '(remove it, or set kind = "waypoints")',
                        )
                    )
            return out
        if "schedule" in given and spec.schedule != defaults["schedule"]:
            out.append(
                ValidationError(
                    "nominal.schedule",
                    [seg.model_dump() for seg in spec.schedule],
                    'has no effect with kind = "waypoints" (remove it, or set kind = "schedule")',
                )
            )
        if "waypoints" not in given or not spec.waypoints:
            out.append(
                ValidationError(
                    "nominal.waypoints", MISSING, "is missing: needs at least one waypoint"
                )
            )
        own = _KIND_FIELDS[spec.kind]
        for key in _WAYPOINT_FIELDS:
            if key not in own and key in given and getattr(spec, key) != defaults[key]:
                other = "heading" if spec.kind == "waypoints" else "waypoints"
                out.append(
                    ValidationError(
                        f"nominal.{key}",
                        getattr(spec, key),
                        f"has no effect with kind = {spec.kind!r} (a setting of kind = "
                        f"{other!r}; remove it)",
                    )
                )
        for k, step in enumerate(spec.arrive_by):
            if step > self.steps:
                out.append(
                    ValidationError(
                        f"nominal.arrive_by[{k}]",
                        step,
                        f"is beyond the horizon (steps = {self.steps})",
                    )
                )
        return out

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
    def to_toml(self) -> str:
        """The scenario as TOML text (``parse_scenario(s.to_toml()) == s``)."""
        # With a node table the nodes carry their own sigma: the range form's is not written.
        exclude = {"network": {"sigma"}} if self.network.node is not None else None
        return tomli_w.dumps(_plain(self.model_dump(exclude_none=True, exclude=exclude)))

    def with_updates(self, updates: dict[str, Any]) -> Scenario:
        """A validated copy with dotted-path fields replaced, e.g. ``{"controller.alpha": 2}``."""
        # With a node table the nodes carry their own sigma (as in to_toml): not passed back.
        exclude = {"network": {"sigma"}} if self.network.node is not None else None
        data = self.model_dump(exclude_none=True, exclude=exclude)
        if not isinstance(updates, Mapping):
            raise ValidationError("updates", updates, "must be a mapping of dotted field paths")
        for path, value in updates.items():
            if not isinstance(path, str) or not all(path.split(".")):
                raise ValidationError("updates", path, "keys must be dotted field paths (str)")
            node = data
            *parents, leaf = path.split(".")
            for key in parents:
                node = node.setdefault(key, {})
                if not isinstance(node, dict):
                    raise ValidationError(path, value, "is not a scenario field")
            node[leaf] = value
        return parse_scenario_data(data)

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
        data: Any = self.model_dump(exclude_none=True)
        depth = 0
        for key in parents:
            field = model.model_fields.get(key)
            kind = None if field is None else field.annotation
            if not (isinstance(kind, type) and issubclass(kind, BaseModel)):
                break
            model, data, depth = kind, data.get(key, {}), depth + 1
            if not isinstance(data, dict):
                return
        node = data = dict(data)
        for key in parents[depth:]:
            inner = node.get(key)
            node[key] = inner = dict(inner) if isinstance(inner, dict) else {}
            node = inner
        node[leaf] = value
        try:
            model.model_validate(data)
        except pydantic.ValidationError as exc:
            problems = _format_errors(exc.errors(), data, tuple(parents[:depth]))
            raise ValidationError.collect(problems) from None
        except RecursionError:
            raise ValidationError(path, MISSING, "is nested too deeply") from None


def _table_network(spec: NetworkSpec) -> Network:
    """The network of a node table ``[[network.node]]`` (fields named ``node[j].NAME``)."""
    from locsec.core.sensing import KINDS

    assert spec.node is not None
    models = []
    problems: list[ValidationError] = []
    if "sigma" in spec.model_fields_set:
        problems.append(
            ValidationError(
                "sigma", spec.sigma, "is per node with [[network.node]]: give each node its sigma"
            )
        )
    for j, node in enumerate(spec.node):
        found = len(problems)  # this node's problems are the ones added from here
        required, optional = _NODE_PARAMETERS[node.kind]
        given = {
            name: getattr(node, name)
            for name in ("sigma", "exponent", "d0", "sigma_db", "p0_dbm", "reference")
            if getattr(node, name) is not None
        }
        for name in sorted(set(given) - set(required) - set(optional)):
            problems.append(
                ValidationError(
                    f"node[{j}].{name}", given[name], f"is not a parameter of a {node.kind} node"
                )
            )
        missing = [name for name in required if name not in given]
        for name in missing:
            problems.append(
                ValidationError(
                    f"node[{j}].{name}", MISSING, f"is missing (required for a {node.kind} node)"
                )
            )
        if len(problems) > found:  # this node's own problems; later nodes are still checked
            continue
        kwargs = {name: given[name] for name in (*required, *optional) if name in given}
        try:
            models.append(KINDS[node.kind](**kwargs))
        except ValidationError as exc:
            problems.append(ValidationError(f"node[{j}].{exc.field}", exc.value, exc.reason))
    if problems:
        raise ValidationError.collect(problems)
    nodes = np.array([n.position for n in spec.node], dtype=float).reshape(-1, 2)
    rii = spec.rii
    if rii == "max":
        if not all(m.kind == "range" and m.exponent == 0.0 for m in models):
            raise ValidationError("rii", rii, "applies to range nodes only (exponent 0)")
        rii = float(max(1.0 / m.sigma**2 for m in models))
    try:
        return Network(nodes, rii=rii, sensors=models)
    except ValidationError as exc:
        field = re.sub(r"^sensors\[(\d+)\]", r"node[\1]", exc.field)
        field = re.sub(r"^nodes\[(\d+)\]", r"node[\1].position", field)
        raise ValidationError(field, exc.value, exc.reason) from None


def _letter_nominal() -> NominalSpec:
    """The ``[nominal]`` of a file without that table: the letter's schedule."""
    return NominalSpec(
        kind="schedule",
        schedule=NominalSpec.model_fields["schedule"].get_default(call_default_factory=True),
    )


_NOMINAL_FIELDS = tuple(NominalSpec.model_fields.items())
#: The fields each tracker kind of ``[nominal]`` reads (the others have no effect on it).
_KIND_FIELDS = {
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
_WAYPOINT_FIELDS = (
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


def _controller_option_types() -> dict[str, Any]:
    """Types of the controller options that are checked at load (bounded, strict)."""
    return {
        "horizon": _integer("iterations"),
        "samples": _integer("iterations"),
        "max_iter": _integer("iterations"),
        "max_rounds": _integer("iterations"),
        "speed_max": _number("option_bound"),
        "terminal_radius": _number("option_bound"),
        "node_clearance": Std,
        "tol": _number("tol"),
        "terminal_goal": tuple[Coord, Coord] | None,
        "belief": str,
        "solver": str,
        "plan_constraints": bool,
    }


def _option_names() -> frozenset[str]:
    """Every option some controller accepts (for the hint on a misplaced option)."""
    import dataclasses

    from locsec.control.optimal import OptimalController
    from locsec.control.taylor import TaylorController

    names = set(_controller_option_types())
    for cls in (OptimalController, TaylorController):
        if dataclasses.is_dataclass(cls):
            names |= {f.name for f in dataclasses.fields(cls)}
    return frozenset(names - {"settings", "name"})


def _check_value(kind: Any, value: Any, loc: tuple[Any, ...]) -> Any:
    """Validate one value against a field type; raise the formatted :class:`ValidationError`."""
    try:
        return pydantic.TypeAdapter(kind).validate_python(value)
    except pydantic.ValidationError as exc:
        problems = _format_errors(exc.errors(), value, loc)
        raise ValidationError.collect(problems) from None


def _check_options(name: str, options: dict[str, Any]) -> None:
    """Check the known controller options strictly and within bounds (path ``options.KEY``)."""
    types = _controller_option_types()
    problems = []
    for key, value in options.items():
        if key in types:
            try:
                _check_value(types[key], value, ("options", key))
            except ValidationError as exc:
                problems.append(exc)
    if problems:
        raise ValidationError.collect(problems)


def _option_error(exc: ValidationError, name: str, options: dict[str, Any]) -> ValidationError:
    """A controller's complaint about its options, with the path ``options.KEY``."""
    import re

    if exc.field == "options":  # unknown keyword (a TypeError of the controller's constructor)
        match = re.search(r"unexpected keyword argument '([^']+)'", exc.reason)
        if match:
            key = match.group(1)
            return ValidationError(
                f"options.{_key_text(key)}",
                options.get(key),
                f"is not an option of the {name!r} controller",
            )
        return exc
    head = exc.field.split("[", 1)[0]
    if head in options:
        return ValidationError(f"options.{exc.field}", exc.value, exc.reason, exc.others)
    return exc


class _field_prefix:
    """Context manager: prefix the field of a :class:`ValidationError` with a table name."""

    def __init__(self, prefix: str) -> None:
        self.prefix = prefix

    def __enter__(self) -> None:
        return None

    def __exit__(self, exc_type: Any, exc: BaseException | None, tb: Any) -> None:
        if isinstance(exc, ValidationError):
            head = self.prefix + "."
            fixed = [
                p
                if p.field.startswith(head)
                else ValidationError(head + p.field, p.value, p.reason)
                for p in exc.problems
            ]
            if any(a is not b for a, b in zip(fixed, exc.problems, strict=True)):
                raise ValidationError.collect(fixed) from None


def _plain(value: Any) -> Any:
    """Tuples to lists, recursively, for the TOML writer."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")

#: What a value of a type mismatch should have been, by pydantic error type.
_EXPECTED = {
    "float_type": "a number",
    "number_type": "a number",
    "int_type": "an integer",
    "integer_type": "an integer",
    "list_type": "a list",
    "tuple_type": "a list",
    "string_type": "a string",
    "dict_type": "a table",
    "model_type": "a table",
    "model_attributes_type": "a table",
    "bool_type": "true or false",
}


def _key_text(key: str) -> str:
    """A key as TOML writes it: bare when it can be, else quoted (``"d max"``)."""
    return key if _BARE_KEY.fullmatch(key) else json.dumps(key, ensure_ascii=False)


def _path_text(parts: Sequence[str | int]) -> str:
    out = ""
    for part in parts:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + _key_text(part)
    return out or "(file)"


def _real_path(loc: tuple[Any, ...], data: Any, missing: bool = False) -> list[str | int]:
    """The keys and indices of ``loc`` that exist in the input ``data`` (union member tags,
    which pydantic inserts in ``loc``, are dropped; a missing key is kept as the last part)."""
    parts: list[str | int] = []
    node = data
    for k, part in enumerate(loc):
        if isinstance(part, int) and isinstance(node, list | tuple) and 0 <= part < len(node):
            parts.append(part)
            node = node[part]
        elif isinstance(part, str) and isinstance(node, dict) and part in node:
            parts.append(part)
            node = node[part]
        elif isinstance(part, str) and missing and k == len(loc) - 1:
            parts.append(part)  # a missing field
            node = None
        elif isinstance(part, int):
            parts.append(part)
            node = None
    return parts


def _is_type_error(error: Any) -> bool:
    return error["type"] in _EXPECTED or error["type"] in ("none_required", "literal_error")


def _reason(error: Any, parts: Sequence[str | int]) -> str:
    kind, msg = error["type"], str(error["msg"])
    if kind == "missing":
        return "is missing (a required field)"
    if kind == "extra_forbidden":
        table = _path_text(parts[:-1])
        where = "at the top level" if not parts[:-1] else f"of [{table}]"
        reason = f"is not a known field {where}"
        key = parts[-1] if parts else ""
        if parts[:-1] == ["controller"] and key in _option_names():
            reason += (
                f"; {key!r} is a controller option: write it in controller.options "
                f"(options = {{{key} = ...}})"
            )
        return reason
    if kind == "finite_number":
        return "must be a finite number"
    if kind in ("too_short", "too_long"):
        ctx = error.get("ctx") or {}
        size = ctx.get("max_length") if kind == "too_long" else ctx.get("min_length")
        return f"must have {size} entries" if size is not None else msg.lower()
    msg = msg.removeprefix("Value error, ")
    msg = msg.replace("Input should be", "must be")
    return msg[:1].lower() + msg[1:]


def _format_errors(
    errors: Sequence[Any], data: Any, prefix: tuple[Any, ...] = ()
) -> list[ValidationError]:
    """pydantic's errors as one :class:`ValidationError` per problem, in file order.

    A union (e.g. a number or a list of numbers) reports one error per member; where a member
    accepted the type and found a bad value, its error is the problem, and the type mismatches
    of the other members are dropped; where every member rejected the type, one problem says
    what the value should have been.
    """
    items = []
    for error in errors:
        parts = [*prefix, *_real_path(tuple(error["loc"]), data, error["type"] == "missing")]
        items.append((parts, error))
    kept = [
        (parts, error)
        for parts, error in items
        if not _is_type_error(error)
        or not any(
            not _is_type_error(other) and other_parts[: len(parts)] == parts
            for other_parts, other in items
        )
    ]
    problems: list[ValidationError] = []
    seen: dict[str, int] = {}
    for parts, error in kept:
        path = _path_text(parts)
        value = MISSING if error["type"] == "missing" else error.get("input")
        if _is_type_error(error) and path in seen:
            k = seen[path]
            first = problems[k]
            expected = _EXPECTED.get(error["type"])
            if expected and expected not in first.reason:
                head, _, tail = first.reason.partition(", not ")
                reason = f"{head} or {expected}" + (f", not {tail}" if tail else "")
                problems[k] = ValidationError(first.field, first.value, reason)
            continue
        if path in seen:
            continue
        reason = _reason(error, parts)
        if _is_type_error(error) and error["type"] in _EXPECTED and "must be" not in reason:
            reason = f"must be {_EXPECTED[error['type']]}"
        seen[path] = len(problems)
        problems.append(ValidationError(path, value, reason))
    return problems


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
        raise ValidationError.collect(_format_errors(exc.errors(), data)) from None
    except RecursionError:
        raise ValidationError("(file)", MISSING, "is nested too deeply") from None
    scenario.check()
    return scenario


def parse_scenario(text: str) -> Scenario:
    """Parse and validate TOML text into a :class:`Scenario`."""
    return parse_scenario_data(parse_toml(text))


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; ``"letter"`` names the built-in scenario.

    The file must be a regular UTF-8 file of at most :data:`locsec.checks.MAX_FILE_BYTES`.
    """
    if not isinstance(path, str | os.PathLike):
        raise ValidationError(
            "path", path, "must be a file path or 'letter' (a dict: use parse_scenario_data)"
        )
    if str(path) == "letter":
        return letter_scenario()
    check_input_path(path, "scenario")
    path = Path(path)
    text = read_input_file(path, "scenario")
    try:
        return parse_scenario(text)
    except ValidationError as exc:
        raise exc.prefixed(f"{path}: ") from None


def letter_scenario() -> Scenario:
    """The case study of Section IV (the built-in scenario ``letter``)."""
    text = resources.files("locsec").joinpath("scenarios/letter.toml").read_text(encoding="utf-8")
    return parse_scenario(text)
