"""The cross-field rules of a scenario: settings another setting leaves unread (a silent
no-op, refused: ``kind = "no_effect"``), settings that contradict each other
(``kind = "conflict"``), and combinations a model does not support.

Each rule reads the whole :class:`locsec.config.scenario.Scenario` and returns its problems (an
empty list: none); :meth:`~locsec.config.scenario.Scenario.problems` runs them all.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from locsec.config import build
from locsec.config.schema import SafetySpec, letter_nominal
from locsec.config.settings import Facts, no_effect, unread_settings
from locsec.config.stages import UNCERTAINTY_FIELDS, Stage, unreadable
from locsec.errors import MISSING, ValidationError

if TYPE_CHECKING:
    from locsec.config.scenario import Scenario
    from locsec.models.network import Network

__all__ = [
    "STAGES",
    "arrive_by_problems",
    "dynamics_problems",
    "mission_problems",
    "network_problems",
    "no_effect_problems",
    "nominal_problems",
    "option_dependency_problems",
    "robot_controller_problems",
    "robot_start_problems",
    "safety_setting_problems",
    "start_inside_problems",
    "start_on_node_problems",
    "start_problems",
    "start_step_problems",
    "start_zone_problems",
    "terminal_radius_problems",
    "uncertainty_problems",
]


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
        ValidationError(f"controller.options.{key}", options[key], no_effect(why), kind="no_effect")
        for key, idle, why in needs
        if key in options and idle
    ]


def no_effect_problems(scenario: Scenario, uncertain: bool) -> list[ValidationError]:
    """Settings that would be silently ignored: node planning without uncertain nodes, its
    parameters where the planning does not read them, plan constraints without [safety] or
    with the IPOPT reference, [safety] settings no constraint reads, controller options
    another option leaves unread; and a start inside a keep-out zone or its margin. (A
    nominal or random controller's alpha is read: it weighs the Gymnasium reward.)"""
    facts = Facts(scenario, uncertain)
    return [p for stage in _NO_EFFECT for p in stage.run(scenario, facts, {})]


def _plan_constraints_problems(scenario: Scenario) -> list[ValidationError]:
    """``controller.options.plan_constraints`` without [safety], or with the IPOPT reference."""
    found = []
    ctrl = scenario.controller
    plan_constraints = ctrl.options.get("plan_constraints")
    safety = scenario.build_safety_or_none()
    if isinstance(plan_constraints, bool) and safety is None:
        # (false as well: the default without [safety] already)
        found.append(
            ValidationError(
                "controller.options.plan_constraints",
                plan_constraints,
                no_effect("without a [safety] table"),
                kind="no_effect",
            )
        )
    if plan_constraints is True and safety is not None and ctrl.options.get("solver") == "ipopt":
        found.append(
            ValidationError(
                "controller.options.plan_constraints",
                True,
                "is not carried by the IPOPT reference (solver = 'ipopt' plans without "
                "the constraints; the first step is still filtered): remove one",
                kind="conflict",
            )
        )
    return found


def start_problems(scenario: Scenario) -> list[ValidationError]:
    """A start inside a keep-out zone or its margin (:func:`start_zone_problems`), or one the
    first step cannot leave safely (:func:`start_step_problems`)."""
    return start_zone_problems(scenario) or start_step_problems(scenario)


def _zone_name(number: int) -> str:
    return f"keep-out zone {number} (safety.keep_out[{number}])"


def start_inside_problems(scenario: Scenario) -> list[ValidationError]:
    """A start inside a keep-out zone (needs only the zones and ``start``: every zone that can
    be read, :func:`locsec.config.build.readable_zones`; a bad margin does not hide it)."""
    zones = build.readable_zones(scenario.safety)
    if not zones or len(scenario.start) != 4:
        return []
    p0 = np.array(scenario.start[:2], dtype=float)
    for number, zone in zones:
        if float(zone.signed_distance(p0)) < 0:
            why = f"is inside {_zone_name(number)}: no safe path starts there"
            return [ValidationError("start", scenario.start, why)]
    return []


def start_zone_problems(scenario: Scenario) -> list[ValidationError]:
    """A start inside a keep-out zone (:func:`start_inside_problems`) or its margin (needs
    only the zones, the margin and ``start``; every zone that can be read,
    :func:`locsec.config.build.readable_safety`)."""
    inside = start_inside_problems(scenario)
    readable = build.readable_safety(scenario.safety)
    if inside or readable is None or not readable[0].keep_out or len(scenario.start) != 4:
        return inside
    (safety, numbers) = readable
    distance = safety.signed_distance(np.array(scenario.start[:2], dtype=float))
    nearest = int(np.argmin(distance))
    k = numbers[nearest]
    if distance[nearest] < safety.margin:  # h(p_0) < 0: the barrier's guarantee needs h >= 0
        why = (
            f"is {distance[nearest]:.6g} m from {_zone_name(k)}, "
            f"within safety.margin = {safety.margin:g} m: the safe set starts at "
            "the margin; move the start out or lower the margin"
        )
        return [ValidationError("start", scenario.start, why)]
    return []


def start_step_problems(scenario: Scenario) -> list[ValidationError]:
    """A start outside every zone whose first step cannot be kept safe (it also reads the
    dynamics: ``p_1`` is fixed by the start, ``p_0 + dt v_0`` by eq. (2), a robot's
    ``p_0 + dt v e(theta)``)."""
    # A refused margin: the fixed segment checked with the margin 0 (what every margin needs).
    readable = build.readable_safety(scenario.safety, unreadable("safety.margin"))
    if readable is None or not readable[0].keep_out or len(scenario.start) != 4:
        return []
    safety, numbers = readable
    start, dt = np.array(scenario.start, float), scenario.dynamics.dt
    p1 = None
    if scenario.dynamics.kind != "double_integrator":
        p1 = start[:2] + dt * start[3] * np.array([np.cos(start[2]), np.sin(start[2])])
    problem = safety.start_problem(start, dt, p1)
    if problem is None:
        return []
    k, reason = problem
    why = f"with {_zone_name(numbers[k])} " + reason
    return [ValidationError("start", scenario.start, why)]


def robot_start_problems(scenario: Scenario, built: dict[str, Any]) -> list[ValidationError]:
    """A robot's start whose first segment is clear but from which the look-ahead cannot keep
    it out (:func:`locsec.models.robot_savable.certified_starts`): under the box ``D`` around
    the nominal input a fast robot heading at a zone may neither stop nor turn in time. It
    reads the dynamics, the nominal policy, the mission's steps and ``controller.d_max``; with
    ``segments = false`` too (the look-ahead keeps every segment out either way)."""
    from locsec.models.robot_savable import certified_starts
    from locsec.models.vehicles import Unicycle

    safety, model = built["safety"], built["dynamics"]
    if not isinstance(model, Unicycle) or not safety.keep_out or len(scenario.start) != 4:
        return []
    start, d_max = np.array(scenario.start, float), scenario.controller.d_max
    if certified_starts(safety, model, start, built["policy"], scenario.steps, d_max)[0]:
        return []
    unlimited = dataclasses.replace(safety, speed_max=math.inf)
    if (
        math.isfinite(safety.speed_max)
        and certified_starts(unlimited, model, start, built["policy"], scenario.steps, d_max)[0]
    ):
        # The zones alone are avoidable: the speed limit is what no escape keeps.
        why = (
            f"(speed {abs(start[3]):g} m/s): the robots' look-ahead finds no first input "
            "after which braking as hard as controller.d_max allows, turning to either end of "
            f"the turn range or going straight keeps the speed within safety.speed_max = "
            f"{safety.speed_max:g} m/s (and every segment clear of the zones) until step "
            f"{scenario.steps}, noise-free: slow the start, widen controller.d_max or raise "
            "safety.speed_max"
        )
        return [ValidationError("start", scenario.start, why)]
    why = (
        "cannot be kept out of the keep-out zones: after the first decision no input the "
        "robots' look-ahead tries (a grid of turns, each with the box's braking and its ends) "
        "leads to a state from which braking as hard as controller.d_max allows, turning to "
        "either end of the turn range or going straight keeps every segment clear of the zones "
        f"by safety.margin = {safety.margin:g} m until step {scenario.steps}, noise-free: slow "
        "the start, turn it away, move it out, or widen controller.d_max"
    )
    return [ValidationError("start", scenario.start, why)]


def start_on_node_problems(start: Any, network: Any) -> list[ValidationError]:
    """A start exactly on a node (within :data:`locsec.core.fisher_scale.COINCIDENT` of the
    layout's scale): the range of eq. (1) is 0 there and its unit vector undefined, so the
    node's measurement carries no bearing at the first step. The agent may pass a node later
    (the information stays finite); it may not be placed on one."""
    from locsec.core.fisher_scale import COINCIDENT, inverse_scale

    nodes = np.asarray(network.nodes, dtype=float)
    p0 = np.asarray(start, dtype=float)[:2]
    if not len(nodes):
        return []
    scale = 1.0 / float(inverse_scale(p0[None], nodes)[0])
    distance = np.hypot(*(nodes - p0).T)
    return [
        ValidationError(
            "start",
            [float(v) for v in start],
            f"is on network node {j} at ({nodes[j, 0]:g}, {nodes[j, 1]:g}): a range of 0 "
            "carries no bearing (eq. (1)); move the start or the node",
        )
        for j in np.flatnonzero(distance <= COINCIDENT * scale)[:1]
    ]


def mission_problems(scenario: Scenario) -> list[ValidationError]:
    """``[mission]`` settings read only with a finite ``arrive_within``, and a controller's
    own ``terminal_radius`` beside a mission (the mission sets it: two would disagree)."""
    return unread_settings(Facts(scenario), "mission") + terminal_radius_problems(scenario)


def terminal_radius_problems(scenario: Scenario) -> list[ValidationError]:
    """A controller's own ``terminal_radius`` beside a mission's (two would disagree)."""
    spec, found = scenario.mission, []
    if math.isfinite(spec.arrive_within) and "terminal_radius" in scenario.controller.options:
        found.append(
            ValidationError(
                "controller.options.terminal_radius",
                scenario.controller.options["terminal_radius"],
                f"conflicts with mission.arrive_within = {spec.arrive_within:g}: the "
                "mission sets every controller's arrival; remove one",
                kind="conflict",
            )
        )
    return found


def safety_setting_problems(scenario: Scenario) -> list[ValidationError]:
    """``[safety]`` settings (other than their defaults) that no constraint would read: every
    ``[safety]`` setting declared with a "read only when" condition, in declaration order."""
    return unread_settings(Facts(scenario), "safety")


def network_problems(scenario: Scenario, network: Network) -> list[ValidationError]:
    """Settings that a network of sensor models (not range-only) does not support."""
    if network.plain:
        return []
    found = []
    options = scenario.controller.options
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


def uncertainty_problems(scenario: Scenario) -> list[ValidationError]:
    """Settings that uncertain node positions (footnote 1) do not support."""
    found = []
    if scenario.adversary.emulation == "oracle":
        found.append(
            ValidationError(
                "adversary.emulation",
                "oracle",
                "is the adversary's own filter, which measures with the true nodes: the "
                "agent would see them; use emulation = 'independent' with uncertain nodes",
            )
        )
    if scenario.controller.nodes != "nominal":
        options = scenario.controller.options
        if options.get("objective") == "posterior":
            found.append(
                ValidationError(
                    "controller.nodes",
                    scenario.controller.nodes,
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


def dynamics_problems(scenario: Scenario) -> list[ValidationError]:
    """Settings that the chosen ``dynamics.kind`` does not support
    (:mod:`locsec.models.vehicles`)."""
    dyn, found = scenario.dynamics, []
    for key in ("wheelbase", "max_steer"):
        if dyn.kind != "bicycle" and getattr(dyn, key) is not None:
            found.append(
                ValidationError(
                    f"dynamics.{key}", getattr(dyn, key), 'is for kind = "bicycle" only'
                )
            )
    if dyn.kind == "double_integrator":
        found += unread_settings(Facts(scenario), ("adversary.motion",))
        if scenario.nominal.kind == "heading":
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
    if scenario.nominal.kind == "waypoints":
        found.append(
            ValidationError(
                "nominal.kind",
                "waypoints",
                f'is the double integrator\'s PD law; with {robot} use kind = "heading"',
            )
        )
    found += robot_controller_problems(
        scenario, scenario.controller.name, scenario.controller.options
    )
    spec = scenario.safety
    if math.isfinite(spec.u_max):  # keep-out zones and the speed limit hold for robots
        found.append(
            ValidationError(
                "safety.u_max",
                spec.u_max,
                "bounds the double integrator's acceleration vector; with "
                f"{robot} the inputs (acceleration, turn) are bounded by controller.d_max "
                "and the nominal's u_max/turn_max",
            )
        )
    adv = scenario.adversary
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


def robot_controller_problems(
    scenario: Scenario, name: str, options: dict[str, Any]
) -> list[ValidationError]:
    """What the planner ``name`` with ``options`` cannot do on this wheeled robot."""
    if scenario.dynamics.kind == "double_integrator":
        return []
    robot = f"dynamics.kind = {scenario.dynamics.kind!r}"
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
        if samples_belief and scenario.adversary.motion == "double_integrator":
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


def nominal_problems(scenario: Scenario) -> list[ValidationError]:
    """Settings of ``[nominal]`` that are missing for its kind, or that its kind ignores."""
    spec, given = scenario.nominal, scenario.nominal.model_fields_set
    out = []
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
        return out + unread_settings(Facts(scenario), "nominal")
    if "schedule" in given and spec.schedule != letter_nominal().schedule:
        out.append(
            ValidationError(
                "nominal.schedule",
                [seg.model_dump() for seg in spec.schedule],
                no_effect('with kind = "waypoints" (remove it, or set kind = "schedule")'),
                kind="no_effect",
            )
        )
    if "waypoints" not in given or not spec.waypoints:
        out.append(
            ValidationError("nominal.waypoints", MISSING, "is missing: needs at least one waypoint")
        )
    return out + unread_settings(Facts(scenario), "nominal")


def arrive_by_problems(scenario: Scenario) -> list[ValidationError]:
    """Waypoint arrival steps beyond the mission's ``steps``."""
    out: list[ValidationError] = []
    if scenario.nominal.kind == "schedule":
        return out
    for k, step in enumerate(scenario.nominal.arrive_by):
        if step > scenario.steps:
            out.append(
                ValidationError(
                    f"nominal.arrive_by[{k}]",
                    step,
                    f"is beyond the horizon (steps = {scenario.steps})",
                )
            )
    return out


# -- the stages of Scenario.problems, in order ----------------------------------------------------
def _attempt(
    name: str, build: Callable[[Scenario, dict[str, Any]], Any]
) -> Callable[[Scenario, Facts, dict[str, Any]], list[ValidationError]]:
    """A stage that builds an object (kept in ``built[name]`` for later stages) or says why not."""

    def run(scenario: Scenario, facts: Facts, built: dict[str, Any]) -> list[ValidationError]:
        try:
            built[name] = build(scenario, built)
        except ValidationError as exc:
            built[name] = None
            return [exc]
        return []

    return run


def _plant(scenario: Scenario, built: dict[str, Any]) -> Any:
    from locsec.models.plant import Plant

    return Plant(built["network"], built["dynamics"], built["policy"], scenario.steps)


def _rule(
    rule: Callable[[Scenario], list[ValidationError]],
) -> Callable[[Scenario, Facts, dict[str, Any]], list[ValidationError]]:
    return lambda scenario, facts, built: rule(scenario)


def _unread(where: str | tuple[str, ...]) -> Stage:
    """The declared "read only when" refusals of ``where`` (their conditions' reads are
    recorded: :func:`locsec.config.stages.run_stages`)."""
    return Stage((), lambda scenario, facts, built: unread_settings(facts, where))


_OPTIONS = "controller.options."
#: The ``[safety]`` fields the start's first step reads: all but the zones (each zone that
#: can be read is checked), the speed limit (which never makes a zone unavoidable) and the
#: margin (where it is refused, the check takes 0).
_FIRST_STEP_SAFETY = tuple(
    f"safety.{name}"
    for name in SafetySpec.model_fields
    if name not in ("keep_out", "speed_max", "margin")
)
_NO_EFFECT = (
    _unread("controller"),  # nodes, node_draws, worst_power
    Stage(
        ("safety", _OPTIONS + "plan_constraints", _OPTIONS + "solver"),
        _rule(_plan_constraints_problems),
    ),
    _unread(("adversary.resampling", "adversary.roughening")),
    # Every zone that can be read is checked (a bad zone does not hide the others). Inside a
    # zone needs only the start; within its margin the margin too; the first step also the
    # input limit and the dynamics (a bad speed limit hides none of them).
    Stage(("start",), _rule(start_inside_problems)),
    Stage(("safety.margin", "start"), _rule(start_zone_problems)),
    Stage(
        (*_FIRST_STEP_SAFETY, "start", "dynamics.kind", "dynamics.dt"), _rule(start_step_problems)
    ),
    Stage(
        ("safety", "start", "dynamics", "nominal", "steps", "controller.d_max"),
        lambda scenario, facts, built: robot_start_problems(scenario, built),
        needs=("safety", "dynamics", "policy"),
    ),
    _unread("safety"),
    _unread("mission"),
    Stage(("mission.arrive_within", _OPTIONS + "terminal_radius"), _rule(terminal_radius_problems)),
    Stage(
        ("controller.name", *(_OPTIONS + k for k in ("belief", "objective", "terminal_radius"))),
        lambda scenario, facts, built: option_dependency_problems(
            scenario.controller.name, scenario.controller.options
        ),
    ),
)

#: The checks of a scenario after its schema, in order (:meth:`Scenario.problems`).
STAGES: tuple[Stage, ...] = (
    Stage((), _rule(nominal_problems)),
    Stage(("steps",), _rule(arrive_by_problems)),
    Stage((), _attempt("network", lambda s, built: s.build_network())),
    Stage((), _attempt("dynamics", lambda s, built: s.build_dynamics())),
    Stage(
        ("steps", "nominal.kind", "nominal.schedule", "nominal.waypoints", "nominal.arrive_by"),
        _attempt("policy", lambda s, built: s.build_policy()),
    ),
    Stage((), _attempt("start", lambda s, built: s.build_start())),
    Stage(
        (),
        lambda s, facts, built: start_on_node_problems(built["start"], built["network"]),
        needs=("network", "start"),
    ),
    Stage(
        ("start", "dynamics.kind"),
        _attempt("adversary", lambda s, built: s.build_adversary(_plant(s, built))),
        needs=("network", "dynamics", "policy"),
    ),
    Stage((), _attempt("controller", lambda s, built: s.build_controller())),
    Stage((), _attempt("random", lambda s, built: s.build_random())),
    Stage((), _attempt("safety", lambda s, built: s.build_safety())),
    Stage(("dynamics.kind",), _rule(dynamics_problems)),
    Stage((), _attempt("uncertainty", lambda s, built: s.build_node_uncertainty())),
    Stage(
        UNCERTAINTY_FIELDS,
        lambda s, facts, built: uncertainty_problems(s) if facts.uncertain_nodes else [],
    ),
    *_NO_EFFECT,
    Stage(
        (_OPTIONS + "objective", _OPTIONS + "solver"),
        lambda s, facts, built: network_problems(s, built["network"]),
        needs=("network",),
    ),
)
