"""The scenario's settings, each declared once: its type, bounds or choices, default, doc line and
when it is read.

A :class:`Setting` gives the pydantic field of its table (:meth:`Setting.annotation`: the strict,
bounded type of :mod:`locsec.config.fields` with the default and the doc line, which the README's
option tables show, ``docs/docs_tables.py``) and, when another setting can leave it unread, the
refusal of a value that would have no effect (:class:`Unread`, applied by
:func:`unread_settings`). A table of :mod:`locsec.config.schema` names its declared fields with
:func:`declared`, e.g. ``margin: declared("safety.margin")``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import Field, StrictBool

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
from locsec.config.letter import RANDOM_MEAN, RANDOM_VARIANCE
from locsec.control.registry import NO_ALPHA
from locsec.errors import ValidationError
from locsec.models.safety import DEFAULT_GAINS, DEFAULT_MARGIN, DEFAULT_SIDES

if TYPE_CHECKING:
    from locsec.config.scenario import Scenario

__all__ = [
    "SETTINGS",
    "Facts",
    "Setting",
    "Unread",
    "declared",
    "no_effect",
    "study_conditions",
    "unread_settings",
]


@dataclass(frozen=True)
class Facts:
    """What a "read only when" condition may look at: the scenario, and whether its nodes are
    uncertain (``position_std`` or ``candidates``, known once the nodes are built)."""

    scenario: Scenario
    uncertain_nodes: bool = False


@dataclass(frozen=True)
class Unread:
    """When a setting is read, and what the refusal of a setting left unread says.

    Parameters
    ----------
    read : callable
        ``read(facts)``: whether the scenario reads the setting (:class:`Facts`).
    reason : str or callable
        The refusal's reason (e.g. from :func:`no_effect`), or ``reason(facts)`` for one that
        names the other setting's value.
    """

    read: Callable[[Facts], bool]
    reason: str | Callable[[Facts], str]

    def reason_for(self, facts: Facts) -> str:
        """The reason of the refusal in ``facts``."""
        return self.reason if isinstance(self.reason, str) else self.reason(facts)


def no_effect(why: str) -> str:
    """The reason of a setting another setting leaves unread: ``"has no effect " + why``
    (``why`` starts with a space, ``with ...``/``without ...``, or with ``": ..."``)."""
    return "has no effect" + ("" if why.startswith(":") else " ") + why


#: A sweep's point rolls out the nominal policy and its controller (not ``run``'s random
#: baseline): the random policy's settings are read there only by the random controller.
_RANDOM_IN_STUDIES = Unread(
    lambda f: f.scenario.controller.name == "random",
    no_effect("unless controller.name is 'random' (a sweep point draws no random baseline)"),
)


@dataclass(frozen=True)
class Setting:
    """One setting of a scenario file, declared once.

    Parameters
    ----------
    path : str
        Its dotted path in the file, e.g. ``"safety.margin"``.
    doc : str
        Its doc line (the README's option tables show it).
    default : object
        Its default (``factory``: a callable making it, for a list).
    number, integer : str, optional
        A strict float or integer bounded by ``locsec.checks.BOUNDS[number]`` (or ``[integer]``).
    choices : tuple of str, optional
        The values allowed.
    type : object, optional
        Any other type (a list, a pair, a union), strict and bounded itself.
    optional : bool
        ``None`` is allowed too (for a default computed from other settings).
    unread : Unread, optional
        When the setting is read; a value other than the default is refused when it is not.
    study_unread : Unread, optional
        When a study's rows (``compare --controllers``, a sweep's ``[grid]`` and ``[set]``)
        read it, where that is narrower than ``unread`` (a scenario file may still set it:
        e.g. the nominal's alpha weighs the Gymnasium reward, which no study computes).
    """

    path: str
    doc: str
    default: Any = None
    factory: Callable[[], Any] | None = None
    number: str | None = None
    integer: str | None = None
    choices: tuple[str, ...] = ()
    type: Any = None
    optional: bool = False
    unread: Unread | None = None
    study_unread: Unread | None = None

    @property
    def table(self) -> str:
        """The table of the setting (``"safety"``; ``""`` at the top level)."""
        return self.path.rpartition(".")[0]

    @property
    def name(self) -> str:
        """The field's name in its table (``"margin"``)."""
        return self.path.rsplit(".", 1)[-1]

    def value_type(self) -> Any:
        """The pydantic type of a value (without the default)."""
        if self.number is not None:
            kind: Any = bounded_number(self.number)
        elif self.integer is not None:
            kind = bounded_integer(self.integer)
        elif self.choices:
            kind = Literal[self.choices]
        else:
            kind = self.type
        return kind | None if self.optional else kind

    def annotation(self) -> Any:
        """The field of the setting's table: its type, its default and its doc line."""
        if self.factory is not None:
            field = Field(default_factory=self.factory, description=self.doc)
        else:
            field = Field(default=self.default, description=self.doc)
        return Annotated[self.value_type(), field]

    def default_value(self) -> Any:
        """The default (a fresh one from ``factory``)."""
        return self.factory() if self.factory is not None else self.default

    def value_in(self, scenario: Scenario) -> Any:
        """The setting's value in ``scenario``."""
        table = getattr(scenario, self.table) if self.table else scenario
        return getattr(table, self.name)


# -- "read only when" conditions ------------------------------------------------------------------
def _keep_out(f: Facts) -> bool:
    return bool(f.scenario.safety.keep_out)


def _polygon(f: Facts) -> bool:
    s = f.scenario.safety
    return math.isfinite(s.speed_max) or (math.isfinite(s.u_max) and s.u_norm == "2")


def _optimising(f: Facts) -> bool:
    """A controller that predicts and bounds its own change (not the nominal or random)."""
    return f.scenario.controller.name not in ("nominal", "random")


def _keep_out_or_limits(f: Facts) -> bool:
    """A [safety] table whose filter runs (zones, a speed or an input limit)."""
    spec = f.scenario.safety
    return bool(spec.keep_out) or math.isfinite(spec.speed_max) or math.isfinite(spec.u_max)


def _mission(f: Facts) -> bool:
    return not math.isinf(f.scenario.mission.arrive_within)


def _nominal_kinds(*kinds: str) -> Callable[[Facts], bool]:
    return lambda f: f.scenario.nominal.kind in kinds


def _nominal_unread(f: Facts) -> str:
    """A ``[nominal]`` setting that the chosen ``kind`` does not read."""
    kind = f.scenario.nominal.kind
    if kind == "schedule":
        return (
            'is a waypoint setting: it has no effect with kind = "schedule" '
            '(remove it, or set kind = "waypoints")'
        )
    other = "heading" if kind == "waypoints" else "waypoints"
    return no_effect(f"with kind = {kind!r} (a setting of kind = {other!r}; remove it)")


def _node_planning(f: Facts) -> str:
    return no_effect(f"with controller.nodes = {f.scenario.controller.nodes!r}")


_TRACKERS = _nominal_kinds("waypoints", "heading")
_HEADING_DOC = (
    '``kind = "heading"`` (a unicycle or bicycle, :class:`locsec.models.vehicles.HeadingTracker`): '
    "``a = clip(speed_gain (speed - v), +-u_max)`` and ``u_1 = clip(heading_gain wrap(bearing to "
    "w - theta), +-turn_max)`` (turn rate or steering angle). Defaults 1, 1, 0.5, 1."
)
_KEEP_OUT = Unread(_keep_out, no_effect("without a keep-out zone ([[safety.keep_out]])"))
_WAYPOINTS = Unread(_TRACKERS, _nominal_unread)
_PD = Unread(_nominal_kinds("waypoints"), _nominal_unread)
_HEADING = Unread(_nominal_kinds("heading"), _nominal_unread)
_RESAMPLES = Unread(
    lambda f: f.scenario.adversary.ess_threshold != 0,  # the ESS is never below 0: no resampling
    no_effect("with ess_threshold = 0 (the filter never resamples)"),
)
_MISSION = Unread(_mission, no_effect("without a finite mission.arrive_within"))

# (values, not type aliases: the pydantic types of a covariance entry and of a variance)
_Q: Any = bounded_number("q")
_VARIANCE: Any = bounded_number("variance")

_DECLARATIONS = (
    # the top level (the tables are declared in locsec.config.scenario)
    Setting(
        "name", "Name of the scenario (in the results' ``summary.json``).", "scenario", type=str
    ),
    Setting("description", "Free text.", "", type=str),
    Setting(
        "steps",
        "Control steps ``T`` of the mission (inputs ``u_0 .. u_{T-1}``; positions ``p_0 .. p_T``).",
        10,
        integer="steps",
    ),
    Setting(
        "start",
        "True initial state ``(p_x, p_y, v_x, v_y)``; for a unicycle or bicycle ``(p_x, p_y, "
        "theta, v)``.",
        factory=lambda: [0.0, 0.0, 0.0, 0.0],
        type=list[Coord],
    ),
    # [dynamics]
    Setting(
        "dynamics.kind",
        '``"double_integrator"``: eq. (2), state ``(p_x, p_y, v_x, v_y)``, input an acceleration '
        '``(u_x, u_y)``; ``"unicycle"``: state ``(p_x, p_y, theta, v)``, inputs ``(a, omega)``; '
        '``"bicycle"``: the kinematic bicycle, inputs ``(a, delta_f)`` '
        "(:mod:`locsec.models.vehicles`).",
        "double_integrator",
        choices=("double_integrator", "unicycle", "bicycle"),
    ),
    Setting("dynamics.dt", "Sampling period (s).", 1.0, number="dt"),
    Setting(
        "dynamics.q",
        "Disturbance covariance ``Q`` on the state (in the state's own coordinates).",
        1e-4,
        type=_Q | list[_Q] | list[list[_Q]],
    ),
    Setting(
        "dynamics.wheelbase",
        "Bicycle only: ``L`` in metres (default 1).",
        number="u_max",
        optional=True,
    ),
    Setting(
        "dynamics.max_steer",
        "Bicycle only: steering saturation in radians, in ``(0, pi/2)`` (default ``pi/3``).",
        number="u_max",
        optional=True,
    ),
    # [nominal] (its schedule is declared in locsec.config.schema)
    Setting(
        "nominal.kind",
        '``"schedule"``: the open-loop piecewise-constant ``schedule``; ``"waypoints"``: PD '
        "tracking of ``waypoints`` (the fields below it), a function of the agent's own estimate.",
        "schedule",
        choices=("schedule", "waypoints", "heading"),
    ),
    Setting(
        "nominal.waypoints",
        'Waypoints in metres, targeted in order (``kind = "waypoints"``).',
        factory=list,
        type=list[Vec2],
        unread=_WAYPOINTS,
    ),
    Setting(
        "nominal.arrive_by",
        "Step by which each waypoint should be reached, strictly increasing.",
        factory=list,
        type=list[Step],
        unread=_WAYPOINTS,
    ),
    Setting(
        "nominal.gain",
        "Position gain of the PD law ``u = clip(gain (w - p_hat) - damping v_hat, -u_max, "
        "u_max)`` towards the current waypoint ``w``, from the agent's estimate ``(p_hat, "
        "v_hat)``.",
        0.3,
        number="gain",
        unread=_PD,
    ),
    Setting("nominal.damping", "Velocity gain of the same law.", 0.8, number="gain", unread=_PD),
    Setting(
        "nominal.u_max", "Bound on each input component.", 2.0, number="u_max", unread=_WAYPOINTS
    ),
    Setting("nominal.speed", _HEADING_DOC, 1.0, type=Std, unread=_HEADING),
    Setting("nominal.heading_gain", _HEADING_DOC, 1.0, number="gain", unread=_HEADING),
    Setting("nominal.speed_gain", _HEADING_DOC, 0.5, number="gain", unread=_HEADING),
    Setting("nominal.turn_max", _HEADING_DOC, 1.0, number="u_max", unread=_HEADING),
    # [adversary]
    Setting("adversary.particles", "Particles per run ``N``.", 2000, integer="particles"),
    Setting(
        "adversary.prior_mean",
        "Mean of the Gaussian prior over ``(p_x, p_y, v_x, v_y)``; default: the true ``start``.",
        type=list[Coord],
        optional=True,
    ),
    Setting(
        "adversary.prior_std",
        "Standard deviations of the prior (independent components; zero is allowed).",
        factory=lambda: [1.0, 1.0, 0.1, 0.1],
        type=list[Std],
    ),
    Setting(
        "adversary.input_knowledge",
        "What the adversary's motion model knows of the agent's input: ``\"applied\"`` (the input "
        "actually applied, nominal plus secrecy change; the letter's stance, favourable to the "
        'adversary), ``"nominal"`` (the nominal policy\'s input only; the secrecy change is an '
        'unknown input, its velocity noise inflated by ``unknown_input_std``) or ``"none"`` '
        "(constant velocity, its noise inflated by ``unknown_input_std``).",
        "applied",
        choices=("applied", "nominal", "none"),
    ),
    Setting(
        "adversary.unknown_input_std",
        'Extra velocity noise standard deviation for ``input_knowledge="none"`` and '
        '``"nominal"`` (the input the adversary does not know).',
        0.5,
        type=Std,
        # kept in a file (compare's none and nominal watchers read it); a sweep point's only
        # adversary is the scenario's own
        study_unread=Unread(
            lambda f: f.scenario.adversary.input_knowledge != "applied",
            no_effect("with adversary.input_knowledge = 'applied' (the adversary knows the input)"),
        ),
    ),
    Setting(
        "adversary.resampling",
        "Resampling scheme (:mod:`locsec.core.resampling`).",
        "systematic",
        choices=("systematic", "multinomial", "residual"),
        unread=_RESAMPLES,
    ),
    Setting(
        "adversary.ess_threshold",
        "Resample a run when its effective sample size is below ``ess_threshold * N`` "
        "(``1.0``: every step; ``0.0``: never).",
        0.5,
        number="fraction",
    ),
    Setting(
        "adversary.roughening",
        "Roughening constant ``K`` (0 turns it off).",
        0.0,
        type=Std,
        unread=_RESAMPLES,
    ),
    Setting(
        "adversary.kernel",
        'How the filter steps: ``"numpy"`` (the reference), ``"numba"`` (one compiled pass per '
        "run, :mod:`locsec.adversary.kernels`, the ``fast`` extra: both filters, every sensor "
        "model, uncertain nodes; the same random numbers, results equal to rounding) or "
        '``"auto"`` (default): numba where it is installed and the filter\'s motion model is the '
        "double integrator, else numpy.",
        "auto",
        choices=("auto", "numpy", "numba"),
    ),
    Setting(
        "adversary.emulation",
        'How the agent emulates this filter (footnote 3): ``"independent"`` (its own copy of '
        "the filter, its own particles, on ranges it simulates from its own state estimate with "
        'its own noise; the default) or ``"oracle"`` (the adversary\'s own filter state, as if '
        "the agent saw the adversary's noise; locsec 0.1's only mode).",
        "independent",
        choices=("independent", "oracle"),
    ),
    Setting(
        "adversary.prior_center",
        'Where each run\'s prior is centred: ``"drawn"`` (default) on a draw from '
        "``N(prior_mean, prior_std^2)``, so the true start is a draw from the adversary's prior "
        '(the Bayesian setting of the posterior bound); ``"truth"`` on ``prior_mean`` itself '
        "(locsec 0.1's only mode: an adversary that starts out knowing the truth).",
        "drawn",
        choices=("drawn", "truth"),
    ),
    Setting(
        "adversary.filter",
        "The particle filter: the bootstrap filter over ``(p, v)`` (locsec 0.1's), or the "
        "Rao-Blackwellised (marginalised) filter, particles for the position and a Kalman "
        "filter for the velocity given each particle's path (Schön, Gustafsson and Nordlund "
        "2005; :class:`~locsec.adversary.RaoBlackwellisedFilter`), which needs fewer particles "
        "for the same accuracy and has no roughening.",
        "rbpf",
        choices=("bootstrap", "rbpf"),
    ),
    Setting(
        "adversary.motion",
        "The filter's motion model: the agent's own dynamics (``\"true\"``; for a unicycle or "
        "bicycle the bootstrap filter moves its particles by the robot's step plus ``N(0, Q)``; "
        "the Rao-Blackwellised filter needs the double integrator) or, for a wheeled robot, a "
        "mismatched adversary that filters ``(p, v)`` with the double integrator (a nearly "
        'constant-velocity model: needs ``input_knowledge = "none"``; its prior mean, by '
        "default, is ``start`` read as ``(p, v cos theta, v sin theta)``). No effect for the "
        "double integrator.",
        "true",
        choices=("true", "double_integrator"),
        unread=Unread(
            lambda f: f.scenario.dynamics.kind != "double_integrator",
            no_effect(
                ": the agent is the double integrator (motion is for a wheeled robot's "
                "mismatched adversary)"
            ),
        ),
    ),
    # [controller] (its name and options are declared in locsec.config.schema)
    Setting(
        "controller.alpha",
        "Secrecy parameter ``alpha >= 0`` of P1 (5) / P2 (13).",
        1.0,
        number="alpha",
        study_unread=Unread(
            lambda f: f.scenario.controller.name not in NO_ALPHA,
            no_effect(
                "for the nominal and random policies (no secrecy term to weigh; every "
                "comparison has their rows already)"
            ),
        ),
    ),
    Setting(
        "controller.alpha_scale",
        '``"absolute"``: ``alpha`` in m^4, as in the letter (``det J`` scales with sigma^-4, so '
        'one alpha means different things on different networks); ``"nominal"``: ``alpha`` is '
        "scale-free, the controller's is ``alpha / mean_t det J(p^n_t)`` over the nominal "
        "policy's noise-free path (t = 1..T), so that one alpha means the same on every network.",
        "absolute",
        choices=("absolute", "nominal"),
        unread=Unread(
            lambda f: (
                f.scenario.controller.name not in ("nominal", "random")
                and f.scenario.controller.options.get("objective", "det_j") == "det_j"
            ),
            no_effect(
                "for the nominal and random policies or the posterior objective (its term is a "
                "bound in m^2: set a target with final_bound or bound_ratio instead)"
            ),
        ),
    ),
    Setting(
        "controller.d_max",
        "Box bound ``D`` on each component of ``delta`` (``inf``: none, the letter's choice).",
        math.inf,
        number="d_max",
        # A baseline's change is bounded only by the safety and mission filters' box.
        unread=Unread(
            lambda f: _optimising(f) or _keep_out_or_limits(f) or _mission(f),
            no_effect(
                "for the nominal and random policies without [safety] or a mission (their "
                "change is bounded by D only in those filters)"
            ),
        ),
    ),
    Setting(
        "controller.certainty_equivalent",
        "The state the prediction starts from: the agent's emulation of the adversary's particle "
        "filter estimate (the letter) or the agent's own state estimate.",
        "adversary",
        choices=("adversary", "own"),
        unread=Unread(
            _optimising,
            no_effect("for the nominal and random policies (they predict nothing)"),
        ),
    ),
    Setting(
        "controller.nodes",
        "With uncertain nodes (``position_std`` or ``candidates``): plan with the nominal "
        "positions, the mean ``det J`` of ``node_draws`` drawn node sets, or their smooth "
        "maximum (power mean of order ``worst_power``). :mod:`locsec.models.uncertain`.",
        "nominal",
        choices=("nominal", "expected", "worst"),
        unread=Unread(
            lambda f: f.uncertain_nodes,
            no_effect(": no node has position_std or candidates (the nodes are known)"),
        ),
    ),
    Setting(
        "controller.node_draws",
        'Node sets drawn for ``"expected"`` and ``"worst"`` (default 16).',
        16,
        integer="node_draws",
        unread=Unread(
            lambda f: f.scenario.controller.nodes in ("expected", "worst"), _node_planning
        ),
    ),
    Setting(
        "controller.worst_power",
        'Order of the power mean of ``"worst"`` (default 16; larger: closer to the maximum).',
        16.0,
        number="worst_power",
        unread=Unread(lambda f: f.scenario.controller.nodes == "worst", _node_planning),
    ),
    # [random]
    Setting(
        "random.mean",
        "Mean of the change in x and y (the letter: ``(-0.5, 0)``).",
        RANDOM_MEAN,
        type=tuple[Input, Input],
        study_unread=_RANDOM_IN_STUDIES,
    ),
    Setting(
        "random.variance",
        "Variances of the change in x and y (the letter: ``(0.25, 0.01)``).",
        RANDOM_VARIANCE,
        type=tuple[_VARIANCE, _VARIANCE],
        study_unread=_RANDOM_IN_STUDIES,
    ),
    # [monte_carlo]
    Setting(
        "monte_carlo.runs",
        "Monte Carlo runs ``R`` (at least 1), all simulated at once.",
        100,
        integer="runs",
    ),
    Setting(
        "monte_carlo.seed",
        "Root seed (>= 0); every policy of a study gets the same disturbance and noise draws.",
        0,
        integer="seed",
    ),
    Setting(
        "monte_carlo.self_localization_std",
        "Standard deviation of the agent's own state-estimate error (0: it knows its state); the "
        "agent's estimate is what a state-feedback nominal policy and ``certainty_equivalent = "
        '"own"`` use.',
        0.0,
        type=Std,
    ),
    # [safety] (its keep_out zones are declared in locsec.config.schema)
    Setting(
        "safety.speed_max",
        "Bound on the agent's speed (m/s; ``inf``: none).",
        math.inf,
        number="option_bound",
    ),
    Setting(
        "safety.u_max",
        "Bound on the total input ``pi + delta`` (``inf``: none).",
        math.inf,
        number="option_bound",
    ),
    Setting(
        "safety.u_norm",
        "The norm of ``u_max``: per coordinate, or Euclidean (an inscribed polygon).",
        "inf",
        choices=("inf", "2"),
        unread=Unread(
            lambda f: math.isfinite(f.scenario.safety.u_max),
            no_effect("without an input limit (safety.u_max)"),
        ),
    ),
    Setting(
        "safety.margin",
        "Distance in metres kept from every zone.",
        DEFAULT_MARGIN,
        type=Std,
        unread=_KEEP_OUT,
    ),
    Setting(
        "safety.gains",
        "HO-CBF gains ``(g1, g2)`` in ``(0, 1]``: ``h(p_{t+2}) >= (2 - g1 - g2) h(p_{t+1}) - "
        "(1 - g1)(1 - g2) h(p_t)``.",
        DEFAULT_GAINS,
        type=tuple[Gain, Gain],
        unread=_KEEP_OUT,
    ),
    Setting(
        "safety.segments",
        "Keep the whole segment between two samples out of every zone (eq. (2): the agent "
        "moves on a straight line between them), not only the samples: each step holds the "
        "next position in the zone's supporting half-plane at the point nearest the current "
        "one. false: the samples only.",
        True,
        type=StrictBool,
        unread=_KEEP_OUT,
    ),
    Setting(
        "safety.sides",
        "Sides of the inscribed polygon of a 2-norm limit (speed, 2-norm input limit).",
        DEFAULT_SIDES,
        integer="sides",
        unread=Unread(
            _polygon,
            no_effect(
                "without a 2-norm limit (safety.speed_max, or safety.u_max with u_norm = '2')"
            ),
        ),
    ),
    # [mission]
    Setting(
        "mission.arrive_within",
        "The final position must lie within this distance (metres) of ``goal``; every "
        "controller is kept to it (``inf``: no requirement, the letter's scenario).",
        math.inf,
        number="arrive_within",
    ),
    Setting(
        "mission.goal",
        "The end point; default: the nominal policy's noise-free end point from ``start``.",
        type=Vec2,
        optional=True,
        unread=_MISSION,
    ),
    Setting(
        "mission.correction_max",
        "The largest change norm each later decision may spend on correcting the end, which the "
        "terminal-feasible set of the non-planning controllers (taylor, random, your own) counts "
        "on; default: the nominal policy's largest input norm along its noise-free path.",
        number="correction",
        optional=True,
        unread=_MISSION,
    ),
)

#: Every declared setting by its path, in file order.
SETTINGS: dict[str, Setting] = {s.path: s for s in _DECLARATIONS}


def declared(path: str) -> Any:
    """The pydantic field of the declared setting ``path`` (:meth:`Setting.annotation`)."""
    return SETTINGS[path].annotation()


def study_conditions(path: str) -> tuple[Unread, ...]:
    """The "read only when" conditions of setting ``path`` in a study (its ``unread`` and its
    ``study_unread``); none for a path that is not a declared setting."""
    setting = SETTINGS.get(path)
    if setting is None:
        return ()
    return tuple(u for u in (setting.unread, setting.study_unread) if u is not None)


def unread_settings(facts: Facts, where: str | Iterable[str]) -> list[ValidationError]:
    """The declared settings of ``where`` (a table, or paths) set, other than their defaults,
    where the scenario of ``facts`` does not read them: refused, ``kind = "no_effect"``.

    A value equal to the default is never refused: a copy made by ``with_updates`` sets every
    field, so whether a field was written cannot tell.
    """
    if isinstance(where, str):
        paths = [p for p, s in SETTINGS.items() if s.table == where]
    else:
        paths = list(where)
    found = []
    for path in paths:
        setting = SETTINGS[path]
        if setting.unread is None:
            continue
        value = setting.value_in(facts.scenario)
        if value != setting.default_value() and not setting.unread.read(facts):
            reason = setting.unread.reason_for(facts)
            found.append(ValidationError(path, value, reason, kind="no_effect"))
    return found
