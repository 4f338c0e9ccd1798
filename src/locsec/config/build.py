"""The library objects a scenario's tables describe: the network, the dynamics, the nominal
policy, the adversary's filter, the safety constraints, the mission, the random baseline.

Each builder reads one table's model (:mod:`locsec.config.schema`) and names a problem by its
path in the file (the table's name before the field, :class:`~locsec.config.messages.field_prefix`).
:class:`locsec.config.scenario.Scenario` combines them (``build_plant``, ``build_controller``).
"""

from __future__ import annotations

import contextvars
import math
import re

import numpy as np

from locsec.adversary import ParticleFilter, RaoBlackwellisedFilter
from locsec.checks import NODE_BOUNDS
from locsec.config.messages import field_prefix
from locsec.config.schema import (
    NODE_PARAMETERS,
    AdversarySpec,
    DynamicsSpec,
    MissionSpec,
    NetworkSpec,
    NominalSpec,
    RandomSpec,
    SafetySpec,
    ZoneSpec,
)
from locsec.control.baselines import RandomController
from locsec.errors import MISSING, ValidationError
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.mission import Mission, nominal_inputs, nominal_path
from locsec.models.network import Network
from locsec.models.plant import Plant
from locsec.models.policies import NominalPolicy, Schedule, WaypointTracker
from locsec.models.safety import Disc, Polygon, Safety
from locsec.models.uncertain import NodeUncertainty
from locsec.models.vehicles import HeadingTracker, KinematicBicycle, Unicycle, to_cartesian

__all__ = [
    "ZONE_NUMBERS",
    "adversary",
    "declares_uncertainty",
    "dynamics",
    "mission",
    "network",
    "node_uncertainty",
    "policy",
    "random_baseline",
    "readable_safety",
    "readable_zones",
    "safety",
    "start",
    "table_network",
    "zone",
    "zone_number",
]


def network(spec: NetworkSpec) -> Network:
    """The ``[network]`` (range nodes, eq. (1), or a node table of sensor models)."""
    with field_prefix("network"):
        if spec.node is not None:
            return table_network(spec)
        nodes = np.array(spec.nodes, dtype=float).reshape(-1, 2)
        repeated = _repeated_nodes(nodes, "nodes[{}]")
        if repeated:
            raise ValidationError.collect(repeated)
        rii = spec.rii
        if rii == "max":  # Section II-A: every node as informative as the best one
            sigma = np.broadcast_to(np.asarray(spec.sigma, dtype=float), len(nodes))
            rii = float(np.max(1.0 / sigma**2))
        return Network(nodes, spec.sigma, rii)


def dynamics(spec: DynamicsSpec) -> DoubleIntegrator | Unicycle | KinematicBicycle:
    """The agent's motion model of ``[dynamics]`` (eq. (2) or a wheeled robot)."""
    with field_prefix("dynamics"):
        q = np.array(spec.q, dtype=float)
        if spec.kind == "double_integrator":
            return DoubleIntegrator(spec.dt, q)
        if spec.kind == "unicycle":
            return Unicycle(spec.dt, q)
        extra = {k: getattr(spec, k) for k in ("wheelbase", "max_steer")}
        return KinematicBicycle(spec.dt, q, **{k: v for k, v in extra.items() if v is not None})


def policy(spec: NominalSpec, steps: int) -> NominalPolicy:
    """The nominal policy of ``[nominal]`` over a mission of ``steps`` control steps."""
    with field_prefix("nominal"):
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
                if s >= steps:
                    raise ValidationError(
                        f"schedule[{k}].start",
                        s,
                        f"is beyond the horizon (steps = {steps})",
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


def mission(spec: MissionSpec, plant: Plant, initial: np.ndarray) -> Mission | None:
    """The ``[mission]`` requirement, its defaults resolved on ``plant`` (the nominal's
    noise-free path from ``initial``); None without one (an infinite ``arrive_within``)."""
    if math.isinf(spec.arrive_within):
        return None
    states = nominal_path(plant, initial)
    inputs = nominal_inputs(plant, states)
    goal = states[-1, :2] if spec.goal is None else spec.goal
    correction = spec.correction_max
    if correction is None:
        correction = float(np.linalg.norm(inputs, axis=-1).max(initial=0.0))
    with field_prefix("mission"):
        goal_x, goal_y = goal  # the nominal's end point or a validated [x, y]
        return Mission(spec.arrive_within, (goal_x, goal_y), correction)


def node_uncertainty(spec: NetworkSpec) -> NodeUncertainty | None:
    """How roughly the agent knows the nodes (``position_std`` / ``candidates``), or None."""
    with field_prefix("network"):
        n = len(spec.nodes)
        if spec.node is not None:
            if spec.position_std is not None:
                raise ValidationError(
                    "position_std",
                    spec.position_std,
                    "is per node with [[network.node]]: give each node its position_std",
                    kind="conflict",
                )
            std = [node.position_std or 0.0 for node in spec.node]
            cands = [node.candidates for node in spec.node]
            for j, node in enumerate(spec.node):
                if node.candidates is not None and node.position_std is not None:
                    raise ValidationError(
                        f"node[{j}].candidates",
                        node.candidates,
                        "give position_std or candidates, not both",
                        kind="conflict",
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


def declares_uncertainty(spec: NetworkSpec) -> bool:
    """Whether a node has a ``position_std`` above 0 or ``candidates`` (footnote 1), as the
    file says (whether or not the uncertainty then builds)."""
    if spec.node is not None:
        return any(n.candidates is not None or (n.position_std or 0.0) > 0 for n in spec.node)
    return spec.position_std is not None and bool(np.any(np.asarray(spec.position_std) > 0))


def start(values: list[float]) -> np.ndarray:
    """The true initial state ``start`` (4 entries)."""
    if len(values) != 4:
        raise ValidationError("start", values, "must have 4 entries (px, py, vx, vy)")
    return np.array(values, dtype=float)


def adversary(
    spec: AdversarySpec, plant: Plant, initial: np.ndarray, particles: int | None = None
) -> ParticleFilter | RaoBlackwellisedFilter:
    """The adversary's particle filter of ``[adversary]`` (prior mean: ``initial``, the true
    start, unless given)."""
    mean = initial if spec.prior_mean is None else spec.prior_mean
    kind = RaoBlackwellisedFilter if spec.filter == "rbpf" else ParticleFilter
    motion = plant.dynamics
    if spec.motion == "double_integrator" and not isinstance(motion, DoubleIntegrator):
        # A mismatched adversary: a (nearly) constant-velocity model of a wheeled robot, its
        # Q the plant's read in (p, v) coordinates; the prior over (p, v) of the start.
        motion = DoubleIntegrator(motion.dt, motion.q)
        if spec.prior_mean is None:
            mean = to_cartesian(mean)
    with field_prefix("adversary"):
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


def random_baseline(spec: RandomSpec) -> RandomController:
    """The letter's random baseline of ``[random]``."""
    with field_prefix("random"):
        return RandomController(spec.mean, spec.variance)


#: The numbers in the file of a scenario's ``[[safety.keep_out]]`` entries, where the file's
#: readable part lost some (:func:`locsec.config.stages.readable_part` removes a refused entry
#: alone, so that the other zones are still checked); None: the entries as numbered.
ZONE_NUMBERS: contextvars.ContextVar[tuple[int, ...] | None] = contextvars.ContextVar(
    "zone_numbers", default=None
)


def zone_number(k: int) -> int:
    """The number in the file of the scenario's ``k``-th keep-out zone (:data:`ZONE_NUMBERS`)."""
    numbers = ZONE_NUMBERS.get()
    return k if numbers is None or k >= len(numbers) else numbers[k]


def zone(spec: ZoneSpec) -> Disc | Polygon:
    """One ``[[safety.keep_out]]`` entry: a convex polygon of ``vertices`` or a disc."""
    if spec.vertices is not None:
        return Polygon(np.array(spec.vertices, dtype=float))
    # (a ZoneSpec without vertices has both; Disc refuses a None itself)
    return Disc(spec.center, spec.radius)  # type: ignore[arg-type]


def readable_zones(spec: SafetySpec) -> list[tuple[int, Disc | Polygon]]:
    """The ``[[safety.keep_out]]`` zones that build alone, with their numbers in the file."""
    found = []
    for k, entry in enumerate(spec.keep_out):
        try:
            found.append((zone_number(k), zone(entry)))
        except ValidationError:
            continue
    return found


def readable_safety(
    spec: SafetySpec, no_margin: bool = False
) -> tuple[Safety, tuple[int, ...]] | None:
    """The ``[safety]`` constraints of the zones that build alone, without the speed limit,
    and those zones' numbers in the file: what the start's checks read (every zone they can:
    a bad zone, named by the safety stage, does not hide the others; a speed limit never
    makes a zone unavoidable; ``no_margin``: the margin 0, which every margin's checks imply).
    None where the rest of the table is refused."""
    found = readable_zones(spec)
    numbers = tuple(number for number, _ in found)
    zones = tuple(z for _, z in found)
    try:
        rest = spec.model_copy(
            update={"keep_out": [], "speed_max": math.inf} | ({"margin": 0.0} if no_margin else {})
        )
        return safety(rest, tuple(zones)), tuple(numbers)
    except ValidationError:
        return None


def safety(spec: SafetySpec, zones: tuple[Disc | Polygon, ...] | None = None) -> Safety:
    """The ``[safety]`` constraints (:class:`locsec.models.safety.Safety`; empty without the
    table: :attr:`~locsec.models.safety.Safety.is_empty`); ``zones``: instead of the table's."""
    with field_prefix("safety"):
        built: list[Disc | Polygon] = list(zones or ())
        for k, entry in enumerate(spec.keep_out):
            try:
                built.append(zone(entry))
            except ValidationError as exc:
                raise exc.prefixed(f"keep_out[{zone_number(k)}].") from None
        return Safety(
            tuple(built),
            speed_max=spec.speed_max,
            u_max=spec.u_max,
            u_norm=spec.u_norm,
            margin=spec.margin,
            gains=spec.gains,
            sides=spec.sides,
            segments=spec.segments,
        )


def table_network(spec: NetworkSpec) -> Network:
    """The network of a node table ``[[network.node]]`` (fields named ``node[j].NAME``)."""
    from locsec.core.sensing import KINDS, Range

    assert spec.node is not None
    if not spec.node:  # (not the range form's nodes: the user wrote the table)
        raise ValidationError("node", [], "needs at least one node ([[network.node]])")
    models = []
    problems: list[ValidationError] = []
    if "sigma" in spec.model_fields_set:
        problems.append(
            ValidationError(
                "sigma",
                spec.sigma,
                "is per node with [[network.node]]: give each node its sigma",
                kind="conflict",
            )
        )
    if [tuple(q) for q in spec.nodes] != [tuple(n.position) for n in spec.node]:
        problems.append(
            ValidationError(
                "nodes",
                spec.nodes,
                "differ from the positions of [[network.node]]: give one of the two",
                kind="conflict",
            )
        )
    for j, node in enumerate(spec.node):
        found = len(problems)  # this node's problems are the ones added from here
        required, optional = NODE_PARAMETERS[node.kind]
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
        for name, value in given.items():  # the kind's bound, declared once (NODE_BOUNDS)
            bound = NODE_BOUNDS[node.kind].get(name)
            if bound is not None and not bound.contains(value):
                problems.append(
                    ValidationError(
                        f"node[{j}].{name}",
                        value,
                        f"must be {bound.describe()} (a {node.kind} node's {name})",
                    )
                )
        if len(problems) > found:  # this node's own problems; later nodes are still checked
            continue
        kwargs = {name: given[name] for name in (*required, *optional) if name in given}
        try:
            models.append(KINDS[node.kind](**kwargs))
        except ValidationError as exc:
            problems.append(exc.renamed(f"node[{j}].{exc.field}"))
    nodes = np.array([n.position for n in spec.node], dtype=float).reshape(-1, 2)
    # Checks across the nodes, whatever each node's own problems (every one is named).
    problems += _repeated_nodes(nodes, "node[{}].position") + _tdoa_problems(spec)
    if problems:
        raise ValidationError.collect(problems)
    rii = spec.rii
    if rii == "max":
        ranges = [m for m in models if isinstance(m, Range) and m.exponent == 0.0]
        if len(ranges) != len(models):
            raise ValidationError("rii", rii, "applies to range nodes only (exponent 0)")
        rii = float(max(1.0 / m.sigma**2 for m in ranges))
    try:
        return Network(nodes, rii=rii, sensors=models)
    except ValidationError as exc:
        field = re.sub(r"^sensors\[(\d+)\]", r"node[\1]", exc.field)
        field = re.sub(r"^nodes\[(\d+)\]", r"node[\1].position", field)
        raise exc.renamed(field) from None


def _repeated_nodes(nodes: np.ndarray, name: str) -> list[ValidationError]:
    """Every node at the position of an earlier one (``name``: the field, ``{}`` the index)."""
    first: dict[tuple[float, float], int] = {}
    found = []
    for k, q in enumerate(map(tuple, nodes.tolist())):
        if q in first:
            found.append(
                ValidationError(name.format(k), list(q), f"duplicates {name.format(first[q])}")
            )
        else:
            first[q] = k
    return found


def _tdoa_problems(spec: NetworkSpec) -> list[ValidationError]:
    """Every TDOA node whose ``reference`` is not a group's reference (a TDOA node that is its
    own reference), and every reference without another node of its group."""
    assert spec.node is not None
    n, found = len(spec.node), []
    groups: dict[int, list[int]] = {}
    for j, node in enumerate(spec.node):
        r = node.reference
        if node.kind != "tdoa" or r is None:
            continue
        if r >= n:
            found.append(
                ValidationError(f"node[{j}].reference", r, f"must be a node index below {n}")
            )
        elif spec.node[r].kind != "tdoa" or spec.node[r].reference != r:
            found.append(
                ValidationError(
                    f"node[{j}].reference",
                    r,
                    f"node {r} must be a TDOA node with reference = {r} (the group's reference)",
                )
            )
        else:
            groups.setdefault(r, []).append(j)
    for r, group in groups.items():
        if len(group) < 2:  # a reference alone: a difference with nothing, no information
            found.append(
                ValidationError(
                    f"node[{r}].reference",
                    r,
                    "a TDOA reference needs at least one other TDOA node with reference = "
                    f"{r} (alone it measures nothing)",
                )
            )
    return found
