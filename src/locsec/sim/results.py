"""The results of a Monte Carlo rollout: :class:`Rollout`, and its labelled form.

A :class:`Rollout` holds every array a rollout records, with the runs ``R`` first; its
:meth:`Rollout.to_xarray` is the same data with named axes (the layout of
:mod:`locsec.sim.dataset`), and :func:`rollout_from_xarray` reads it back, bit for bit.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from locsec.errors import ValidationError
from locsec.sim.dataset import (
    AXIS_DESCRIPTIONS,
    BOOL_FIELDS,
    DERIVED,
    DESCRIPTIONS,
    PROVENANCE,
    REQUIRED_FIELDS,
    ROLLOUT_FORMAT,
    VARIABLES,
    check_format,
    check_metadata,
    check_read,
    component_axes,
    dataset_attrs,
    exact_encoding,
    field_dims,
    read_component_names,
    require_netcdf,
    restore_empty_variables,
    without_empty_variables,
)

if TYPE_CHECKING:  # xarray is an optional extra: imported only where a Dataset is built
    import xarray as xr

__all__ = [
    "Rollout",
    "adversary_error",
    "component_names",
    "made_with",
    "rollout_dataset",
    "rollout_from_xarray",
    "rollout_to_xarray",
]

FloatArray = NDArray[np.float64]

#: Names of the state and input components of each motion model (its ``kind``; the double
#: integrator of eq. (2) has none): the coordinate labels of the Dataset's component axes.
MODEL_COMPONENTS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "double_integrator": (("x", "y", "vx", "vy"), ("x", "y")),
    "unicycle": (("x", "y", "theta", "v"), ("a", "omega")),
    "bicycle": (("x", "y", "theta", "v"), ("a", "delta_f")),
}
DOUBLE_INTEGRATOR = MODEL_COMPONENTS["double_integrator"]


def component_names(model: Any) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """``(state names, input names)`` of a motion model (:data:`MODEL_COMPONENTS`).

    The double integrator's are ``("x", "y", "vx", "vy")`` and ``("x", "y")`` (its input
    ``(a_x, a_y)`` has the position's axes); a unicycle's ``("x", "y", "theta", "v")`` and
    ``("a", "omega")``; a bicycle's inputs ``("a", "delta_f")``. An unknown model: the
    double integrator's.
    """
    return MODEL_COMPONENTS.get(str(getattr(model, "kind", "")), DOUBLE_INTEGRATOR)


@dataclass(frozen=True)
class Rollout:
    """Everything a Monte Carlo rollout records, with axes runs ``R`` and time.

    Attributes
    ----------
    states : ndarray, shape (R, T+1, 4)
        True states ``(p_x, p_y, v_x, v_y)``.
    nominal : ndarray, shape (R, T, 2)
        Nominal inputs ``pi_t``.
    deltas : ndarray, shape (R, T, 2)
        Secrecy changes ``delta_t`` (eq. (4)).
    estimates : ndarray, shape (R, T+1, 4)
        Adversary MMSE estimates after the measurement of each step (``t = 0``: prior mean),
        as the filter's :meth:`~locsec.adversary.ParticleFilter.moments` computes them (with
        its kernel: the compiled one agrees with ``estimate`` to rounding).
    emulated : ndarray, shape (R, T+1, 4), optional
        The agent's emulation of those estimates (equal to ``estimates`` for the oracle
        emulation, and for the baselines that never look at it: nominal and random).
    det_j : ndarray, shape (R, T+1)
        ``det J`` at the true position.
    converged : ndarray of bool, shape (R, T)
        False where the controller's solver did not meet its optimality measure (iteration
        limit, or a stuck line search); True for closed-form controllers.
    stuck : ndarray of bool, shape (R, T)
        Where the controller's line search found no descent before meeting its tolerance.
    plan_clearance : ndarray, shape (R, T)
        Smallest distance from any node of the positions the controller planned at each step
        (``inf`` for controllers without a plan, or when the plan moves no position).
    decision_seconds : ndarray, shape (n_chunks, T)
        Wall time of each batched control decision.
    controller : str
    alpha : float
    ranges : ndarray, shape (R, T, S), optional
        The adversary's measurements ``r_1 .. r_T`` (eq. (1)), so that other adversaries can
        filter the same runs (:func:`observe`).
    covariances : ndarray, shape (R, T+1, 4, 4), optional
        The adversary filter's posterior covariance after each measurement.
    smoothed : ndarray, shape (R, T+1, 4), optional
        The adversary's track after the mission smoothed by Rauch-Tung-Striebel on the Gaussian
        approximation of its filter (:func:`locsec.adversary.rts_smooth`).
    infeasible : ndarray of bool, shape (R, T), optional
        Where the safety constraints (``Plant.safety``) could not all hold at a decision: the
        safety filter then applied its least-violation change (:mod:`locsec.core.qp`).
    unsafe_state : ndarray of bool, shape (R, T), optional
        Where a decision was taken in a true state outside the set the safety filter keeps
        invariant (:meth:`locsec.models.safety.Safety.unsafe_state`: the fixed segment
        ``p_t -> p_{t+1}`` within the margin of a zone; samples only, ``h(p_t) < 0`` or
        ``psi_1(t) < 0``): a disturbance or an infeasible step put it there, and the filter's
        guarantee no longer holds from it. Never set in a noise-free run from an accepted start
        with unbounded inputs.
    looked_ahead : ndarray of bool, shape (R, T), optional
        Where the safety filter's look-ahead replaced the one-step answer at a decision: its
        next state could no longer have been kept out of the zones under the input limits, so
        the nearest admissible input that keeps it savable was applied instead
        (:func:`locsec.models.savable.look_ahead`). Not a failure: the filter acting on a
        state the one-step rows alone would have lost.
    slack : ndarray, shape (R, T), optional
        The smallest achievable largest violation at those decisions (0 where feasible), in the
        units of the change ``delta`` (m/s^2).
    zone_clearance : ndarray, shape (R, Z), optional
        Each run's smallest signed distance of the true positions from each keep-out zone
        (negative: inside), with ``Plant.safety``.
    segment_clearance : ndarray, shape (R, Z), optional
        The same over the straight segments the positions move on between samples
        (:meth:`locsec.models.safety.Safety.segment_distance`): never above ``zone_clearance``,
        and below it where a run crosses a corner of a zone between two samples outside.
    adversary : str
        Which adversary filtered ``estimates``: its input knowledge (``"applied"``,
        ``"nominal"``, ``"none"``), with ``"+rbpf"`` for the Rao-Blackwellised filter.
    true_nodes : ndarray, shape (R, S, 2), optional
        Each run's true node positions, drawn from ``Plant.node_uncertainty`` (the adversary
        measures and filters with them; ``det_j`` and ``pcrb`` are evaluated at them). None:
        the nodes are the plant network's, known exactly.
    node_clearance : ndarray, shape (R, S), optional
        Each run's closest approach to each node: the smallest distance of the true positions
        ``p_0 .. p_T`` from node ``j`` (its true position, ``true_nodes`` when drawn). None for
        hand-built rollouts.
    twin : ndarray, shape (R, T+1, 4), optional
        Each run's nominal twin: the true states of the nominal policy (no secrecy change, the
        same safety filter) on the same disturbances and self-localisation errors, so that a
        run's effort is measured against its own nominal path
        (:func:`locsec.sim.metrics.deviation`). For the nominal controller it equals ``states``.
        None for hand-built rollouts.
    goal : ndarray, shape (2,), optional
        The mission's end point (:class:`locsec.models.mission.Mission`; without a mission, the
        nominal policy's noise-free end point from the start).
    arrive_within : float
        The mission's radius around ``goal`` (``inf``: no mission).
    off_mission : ndarray of bool, shape (R, T), optional
        With a mission: where the end could not be brought within the terminal-feasible radius
        at a decision (:func:`locsec.models.mission.mission_filter`).
    controller_options : dict
        What the controller ran with beyond ``controller`` and ``alpha``
        (:func:`locsec.control.registry.controller_options`: its non-default options, ``d_max``,
        and ``objective``/``target`` where it has them).
    state_names, input_names, filter_names : tuple of str
        Names of the components of ``states`` (the robot's model: :func:`component_names`),
        of the inputs ``nominal``/``deltas``, and of the adversary filter's coordinates
        (``estimates``, ``emulated``, ``covariances``, ``smoothed``). Default: the double
        integrator's ``(x, y, vx, vy)`` and ``(x, y)``. They label the Dataset's axes.
    provenance : dict
        What :func:`locsec.sim.rollout.rollout` was called with (seed, runs, steps, robot,
        sensing, nodes, particles, ...; plain values) and, for a scenario's rollout, the
        scenario's name and text (:func:`locsec.sim.labelled.scenario_metadata`): the default
        metadata of :meth:`to_xarray`. Empty for hand-built rollouts.
    pcrb : ndarray, shape (R, T+1), optional
        Per-run position PCRB ``sqrt(trace([J_t^{-1}]_pp))`` along the true path
        (:mod:`locsec.core.information`): the plant's network and dynamics, the adversary's
        ``prior_std`` (a std of 0 is exact there, no floor: the recursion runs in covariance
        form) and an adversary that knows the applied inputs. None for hand-built rollouts.
        For a wheeled robot: the recursion linearised along the true path
        (:func:`locsec.models.vehicles.linearised_pcrb`, ``prior_std`` read on ``(p, theta, v)``).

    With a wheeled robot (:mod:`locsec.models.vehicles`) ``states`` are ``(p_x, p_y, theta, v)`` and
    ``nominal``/``deltas`` are ``(a, omega)`` (bicycle: ``(a, delta_f)``); ``estimates``,
    ``emulated`` and ``covariances`` are in the adversary filter's own coordinates (its motion
    model's: ``(p, v)`` for a double-integrator adversary), whose position block ``[..., :2]``
    is the same; the agent reads such an emulated estimate as ``(p, atan2(v), |v|)``.
    """

    states: FloatArray
    nominal: FloatArray
    deltas: FloatArray
    estimates: FloatArray
    det_j: FloatArray
    converged: NDArray[np.bool_]
    decision_seconds: FloatArray
    controller: str
    alpha: float
    stuck: NDArray[np.bool_] | None = None
    plan_clearance: FloatArray | None = None
    emulated: FloatArray | None = None
    emulation: str = "oracle"
    pcrb: FloatArray | None = None
    ranges: FloatArray | None = None
    covariances: FloatArray | None = None
    smoothed: FloatArray | None = None
    adversary: str = "applied"
    infeasible: NDArray[np.bool_] | None = None
    slack: FloatArray | None = None
    unsafe_state: NDArray[np.bool_] | None = None
    looked_ahead: NDArray[np.bool_] | None = None
    zone_clearance: FloatArray | None = None
    segment_clearance: FloatArray | None = None
    true_nodes: FloatArray | None = None
    node_clearance: FloatArray | None = None
    twin: FloatArray | None = None
    goal: FloatArray | None = None
    arrive_within: float = np.inf
    off_mission: NDArray[np.bool_] | None = None
    controller_options: dict[str, Any] = field(default_factory=dict)
    state_names: tuple[str, ...] = DOUBLE_INTEGRATOR[0]
    input_names: tuple[str, ...] = DOUBLE_INTEGRATOR[1]
    filter_names: tuple[str, ...] = DOUBLE_INTEGRATOR[0]
    provenance: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.stuck is None:
            object.__setattr__(self, "stuck", np.zeros(self.converged.shape, dtype=bool))
        if self.plan_clearance is None:
            object.__setattr__(self, "plan_clearance", np.full(self.converged.shape, np.inf))

    @property
    def controls(self) -> FloatArray:
        """Applied inputs ``u_t = pi_t + delta_t``, shape ``(R, T, 2)``."""
        return self.nominal + self.deltas

    @property
    def runs(self) -> int:
        return int(self.states.shape[0])

    @property
    def steps(self) -> int:
        return int(self.deltas.shape[1])

    def to_xarray(self, **metadata: Any) -> Any:
        """This rollout as an ``xarray.Dataset`` with named axes (the ``xarray`` extra): see
        :func:`rollout_to_xarray`. Its metadata is :attr:`provenance` (the scenario, seed,
        runs, ... it was made with) updated with ``metadata``; the attribute
        ``locsec_version`` is always written."""
        return rollout_to_xarray(self, **metadata)


def made_with(
    plant: Any, adversary: Any, runs: int, seed: int, self_localization_std: float
) -> dict[str, Any]:
    """The fields a :func:`locsec.sim.rollout.rollout` records about its call: the component
    names of the robot's and of the adversary filter's models (:func:`component_names`) and
    its :attr:`Rollout.provenance`: seed, runs, steps, robot, sensing (the node kinds, joined
    by ``+`` when mixed), nodes, particles, filter and the agent's self-localisation std."""
    states, inputs = component_names(plant.dynamics)
    kinds = sorted(set(plant.network.kinds))
    return {
        "state_names": states,
        "input_names": inputs,
        "filter_names": component_names(getattr(adversary, "dynamics", None))[0],
        "provenance": {
            "seed": int(seed),
            "runs": int(runs),
            "steps": int(plant.steps),
            "robot": str(getattr(plant.dynamics, "kind", "double_integrator")),
            "sensing": "+".join(kinds),
            "nodes": int(plant.network.n_nodes),
            "particles": int(getattr(adversary, "n_particles", 0)),
            "filter": type(adversary).__name__,
            "self_localization_std": float(self_localization_std),
        },
    }


def adversary_error(result: Rollout) -> NDArray[np.float64]:
    """``||estimate_pos - true_pos||`` per run and state time, shape ``(R, T+1)``."""
    diff = result.estimates[..., :2] - result.states[..., :2]
    return np.sqrt(np.sum(diff * diff, axis=-1))


def rollout_to_xarray(result: Rollout, timing: bool = True, **metadata: Any) -> xr.Dataset:
    """The rollout as a Dataset with named axes (layout in the module docstring).

    A variable with an empty axis (``zone_clearance`` of a ``[safety]`` table without zones) is
    named in the attribute :data:`EMPTY_VARIABLES` instead of stored, so that any NetCDF
    writer can store the Dataset (:func:`without_empty_variables`); the readers restore it.

    Parameters
    ----------
    result : Rollout
    timing : bool
        Include ``decision_seconds`` (wall-clock times: they differ from run to run, so the
        experiments' ``results.nc`` leaves them out to stay the same bit for bit).
    **metadata
        Attributes to record (str, int, float, bool or None; e.g. ``scenario``,
        ``scenario_toml``, ``seed``: see :func:`scenario_metadata`), added to (and replacing
        keys of) the rollout's :attr:`~Rollout.provenance`.

    Returns
    -------
    xarray.Dataset
        Float64 variables carry the encoding ``_FillValue = None`` (no value masked on reading).

    Raises
    ------
    ValidationError
        Not a Rollout, a bad metadata key or value, or arrays whose shapes disagree.
    LocsecError
        xarray is not installed (the ``xarray`` extra).
    """
    return rollout_dataset(result, timing, keep_empty=False, **metadata)


def rollout_dataset(result: Rollout, timing: bool, keep_empty: bool, **metadata: Any) -> xr.Dataset:
    """:func:`rollout_to_xarray`, keeping the empty variables with ``keep_empty``."""
    if not isinstance(result, Rollout):
        raise ValidationError("result", result, "must be a locsec.sim.rollout.Rollout")
    if not isinstance(timing, bool | np.bool_):
        raise ValidationError("timing", timing, "must be True or False")
    meta = check_metadata(result.provenance | metadata)
    provenance = check_metadata(result.provenance)
    xr = require_netcdf()
    axes = component_axes(result.state_names, result.input_names, result.filter_names)
    data: dict[str, tuple[tuple[str, ...], Any]] = {}
    for name, dims in VARIABLES.items():
        value = getattr(result, name)
        if value is None or (name == "decision_seconds" and not timing):
            continue
        array = np.asarray(value, dtype=bool if name in BOOL_FIELDS else np.float64)
        if array.ndim != len(dims):
            raise ValidationError(
                f"result.{name}", array.shape, f"must have {len(dims)} axes {dims}"
            )
        data[name] = (field_dims(name, dims, axes), array)
    data["controls"] = (
        field_dims("controls", DERIVED["controls"], axes),
        result.nominal + result.deltas,
    )
    data["adversary_error"] = (DERIVED["adversary_error"], adversary_error(result))
    if result.twin is not None:
        gap = result.states[..., :2] - result.twin[..., :2]
        data["deviation"] = (DERIVED["deviation"], np.linalg.norm(gap, axis=-1).max(axis=1))
    sizes: dict[str, int] = {}
    for name, (dims, array) in data.items():
        for dim, size in zip(dims, array.shape, strict=True):
            if sizes.setdefault(dim, size) != size:
                raise ValidationError(
                    f"result.{name}",
                    array.shape,
                    f"axis {dim!r} has {size} entries, not {sizes[dim]} as in the other fields",
                )
    # Components fixed by the model: a mismatch would mislabel them.
    for dim, labels in axes.items():
        if sizes.get(dim, len(labels)) != len(labels):
            raise ValidationError(
                "result", sizes[dim], f"axis {dim!r} must have {len(labels)} entries {labels}"
            )
    if sizes.get("t", 1) != sizes.get("step", 0) + 1:
        raise ValidationError("result.states", result.states.shape, "must have T+1 times")
    coords: dict[str, Any] = {
        dim: np.array(axes[dim]) if dim in axes else np.arange(size, dtype=np.int32)
        for dim, size in sizes.items()
    }
    ds = xr.Dataset(data, coords=coords)
    for name in ds.data_vars:
        ds[name].attrs["description"] = DESCRIPTIONS[str(name)]
    for dim in axes:
        if dim in ds.coords:
            ds[dim].attrs["description"] = AXIS_DESCRIPTIONS[dim]
    ds.attrs = dataset_attrs(ROLLOUT_FORMAT, meta) | {
        "controller": str(result.controller),
        "alpha": float(result.alpha),
        "emulation": str(result.emulation),
        "adversary": str(result.adversary),
        "arrive_within": float(result.arrive_within),
        "controller_options": json.dumps(result.controller_options, sort_keys=True),
        PROVENANCE: json.dumps(provenance, sort_keys=True),
    }
    exact_encoding(ds)
    return ds if keep_empty else without_empty_variables(ds)


def rollout_from_xarray(ds: xr.Dataset) -> Rollout:
    """The :class:`~locsec.sim.rollout.Rollout` a Dataset of :func:`rollout_to_xarray` holds.

    Variables absent from ``ds`` are None on the rollout (``decision_seconds``, when written
    without timing, is NaN of shape ``(1, T)``); the derived variables are ignored. The
    metadata is :func:`dataset_metadata`. After a NetCDF round trip every float64 is the same
    bit for bit, and bool arrays are bools again.

    Raises
    ------
    ValidationError
        ``ds`` is not a rollout Dataset (a cases Dataset: see :func:`case_rollouts`), or lacks
        a required variable.
    """
    check_format(ds, (ROLLOUT_FORMAT,))
    ds = restore_empty_variables(ds)
    for name in REQUIRED_FIELDS:
        if name not in ds.data_vars:
            raise ValidationError(f"ds.{name}", None, "is missing (a required variable)")
    names: dict[str, Any] = read_component_names(ds)  # (keyword arguments of Rollout)
    axes = component_axes(**names)
    fields: dict[str, Any] = {}
    for name, layout in VARIABLES.items():
        if name not in ds.data_vars:
            continue
        dims = field_dims(name, layout, axes)
        var = ds[name]
        if tuple(var.dims) != dims:
            raise ValidationError(f"ds.{name}", tuple(var.dims), f"must have dimensions {dims}")
        # A copy in native byte order (NetCDF stores big-endian).
        fields[name] = np.array(var.values, dtype=bool if name in BOOL_FIELDS else np.float64)
    check_read(ds, fields)
    if "decision_seconds" not in fields:
        fields["decision_seconds"] = np.full((1, fields["deltas"].shape[1]), np.nan)
    attrs = ds.attrs
    return Rollout(
        **fields,
        controller=str(attrs["controller"]),
        alpha=float(attrs["alpha"]),
        emulation=str(attrs.get("emulation", "oracle")),
        adversary=str(attrs.get("adversary", "applied")),
        arrive_within=float(attrs.get("arrive_within", math.inf)),
        controller_options=json.loads(str(attrs.get("controller_options", "{}"))),
        provenance=json.loads(str(attrs.get(PROVENANCE, "{}"))),
        **names,
    )
