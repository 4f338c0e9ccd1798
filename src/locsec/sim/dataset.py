"""The labelled form of results: the Dataset layout of a rollout and of several, and its rules.

Results are data with named axes: :meth:`locsec.sim.results.Rollout.to_xarray` is the one
export of a rollout (:func:`locsec.sim.results.rollout_to_xarray`), several labelled rollouts are
stacked by :func:`locsec.sim.labelled.cases_to_xarray`, and the CSV tables
(``trajectories.csv``) are views of them. xarray is needed only for the Dataset itself (the
``xarray`` extra); the tables are built from the same arrays without it.

Layout of a rollout's Dataset (format ``locsec-rollout/1``)
------------------------------------------------------------
Dimensions:

``run`` (R)
    Monte Carlo runs.
``t`` (T+1)
    Time of states and of everything recorded at a state: ``t = 0 .. T``.
``step`` (T)
    Time of inputs and decisions: ``step = 0 .. T-1``; the input of step ``k`` moves the state
    from ``t = k`` to ``t = k+1`` (eq. (2)), and ``ranges`` of step ``k`` are measured at
    ``t = k+1`` (eq. (1)). Two time dimensions, not one NaN-padded axis: no value is invented,
    and a round trip gives back the same arrays.
``coord`` (2)
    Position components, labelled ``x``, ``y`` (``goal``, ``true_nodes``), and the double
    integrator's inputs ``(a_x, a_y)`` (``nominal``, ``deltas``, ``controls``).
``state`` (4)
    Components of the true state, named by the robot's motion model
    (:func:`locsec.sim.results.component_names`): ``x, y, vx, vy`` for the double integrator
    of eq. (2), ``x, y, theta, v`` for a wheeled robot.
``state2`` (4)
    The second axis of the 4x4 ``covariances``, with the same labels as ``state``.
``input`` (2), ``filter_state`` and ``filter_state2`` (4): only where they differ
    A wheeled robot's inputs ``a, omega`` (bicycle ``a, delta_f``) take the place of ``coord``
    on the input variables; an adversary filter whose coordinates are not the robot's (a
    double-integrator filter on a wheeled robot) has ``estimates``, ``emulated``,
    ``smoothed`` and ``covariances`` on ``filter_state`` (and ``filter_state2``). Each
    variable's ``description`` attribute says what it holds, each axis's what it is.
``node`` (S), ``zone`` (Z)
    Nodes (``ranges``, ``node_clearance``, ``true_nodes``) and keep-out zones.
``chunk``
    The rollout's chunks of runs: the runs simulated together (whole blocks of 10 runs,
    :func:`locsec.sim.rollout.default_chunk_runs`), one row of ``decision_seconds`` each.

Variables: every array field of the rollout under its own name (:data:`VARIABLES`), the
optional ones only when recorded (a None field has no variable), plus the derived
``controls = nominal + deltas`` and ``adversary_error = ||estimate_pos - true_pos||``
(:data:`DERIVED`). Attributes: ``format``, ``locsec_version``, ``controller``, ``alpha``,
``emulation``, ``adversary``, and the metadata: the rollout's
:attr:`~locsec.sim.results.Rollout.provenance` (seed, runs, robot, sensing, ..., and a
scenario's name and TOML text) updated with the caller's; each as a plain attribute where NetCDF
can hold it, and all of them exactly in the JSON attribute ``locsec_metadata``
(:func:`dataset_metadata`). The provenance alone is kept in ``locsec_provenance``.

Several labelled rollouts (``results.nc``, format ``locsec-cases/1``, :func:`cases_to_xarray`)
are stacked along a ``case`` dimension whose coordinates say what each case is: ``policy`` (the
label of the CSV tables: ``nominal``, ``random``, a controller, ``horizon H=5 D=0.5``, ...),
``alpha`` (NaN for nominal and random), ``controller``, ``controller_alpha``, ``emulation``
and ``adversary``. One ``case`` dimension rather than ``policy`` x ``alpha``: a comparison's
settings are not a full grid, and a grid would be mostly NaN.

NetCDF: :func:`locsec.sim.labelled.write_netcdf` writes with scipy's netCDF3 backend (no package
beyond xarray); float64 values are stored exactly and bools come back as bools.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from locsec.errors import LocsecError, ValidationError

if TYPE_CHECKING:  # xarray is an optional extra: imported only where a Dataset is built
    import xarray as xr

__all__ = [
    "AXIS_DESCRIPTIONS",
    "BOOL_FIELDS",
    "CASES_FORMAT",
    "CASE_COORDS",
    "DERIVED",
    "DESCRIPTIONS",
    "EMPTY_VARIABLES",
    "FILTER_FIELDS",
    "INPUT_FIELDS",
    "PROVENANCE",
    "REQUIRED_FIELDS",
    "RESERVED",
    "ROLLOUT_FORMAT",
    "SCALARS",
    "VARIABLES",
    "check_format",
    "check_metadata",
    "check_read",
    "component_axes",
    "dataset_attrs",
    "dataset_metadata",
    "exact_encoding",
    "field_dims",
    "read_component_names",
    "require_netcdf",
    "restore_empty_variables",
    "without_empty_variables",
]

ROLLOUT_FORMAT = "locsec-rollout/1"
CASES_FORMAT = "locsec-cases/1"
#: The extra that brings xarray (its scipy backend writes the NetCDF files).
EXTRA = "xarray"

#: Array fields of :class:`~locsec.sim.rollout.Rollout` and their dimensions.
VARIABLES: dict[str, tuple[str, ...]] = {
    "states": ("run", "t", "state"),
    "nominal": ("run", "step", "coord"),
    "deltas": ("run", "step", "coord"),
    "estimates": ("run", "t", "state"),
    "det_j": ("run", "t"),
    "converged": ("run", "step"),
    "stuck": ("run", "step"),
    "plan_clearance": ("run", "step"),
    "emulated": ("run", "t", "state"),
    "pcrb": ("run", "t"),
    "ranges": ("run", "step", "node"),
    "covariances": ("run", "t", "state", "state2"),
    "smoothed": ("run", "t", "state"),
    "infeasible": ("run", "step"),
    "slack": ("run", "step"),
    "unsafe_state": ("run", "step"),
    "looked_ahead": ("run", "step"),
    "zone_clearance": ("run", "zone"),
    "segment_clearance": ("run", "zone"),
    "node_clearance": ("run", "node"),
    "true_nodes": ("run", "node", "coord"),
    "twin": ("run", "t", "state"),
    "goal": ("coord",),
    "off_mission": ("run", "step"),
    "decision_seconds": ("chunk", "step"),
}
#: What each variable is (its ``description`` attribute).
DESCRIPTIONS: dict[str, str] = {
    "states": "true state: (p_x, p_y, v_x, v_y), eq. (2); (p_x, p_y, theta, v) for a wheeled robot",
    "nominal": "nominal input pi_t",
    "deltas": "secrecy change delta_t, eq. (4)",
    "estimates": "adversary MMSE estimate after each measurement (t = 0: prior mean), in the "
    "adversary filter's coordinates (position first)",
    "det_j": "det J at the true position",
    "converged": "the controller's solver met its optimality measure",
    "stuck": "the controller's line search found no descent",
    "plan_clearance": "smallest distance from any node of the controller's planned positions",
    "emulated": "the agent's emulation of the adversary estimate",
    "pcrb": "position PCRB sqrt(trace([J_t^-1]_pp)) along the true path",
    "ranges": "adversary measurements r_1 .. r_T, eq. (1) (step k: measured at t = k+1)",
    "covariances": "adversary filter posterior covariance",
    "smoothed": "adversary track smoothed by Rauch-Tung-Striebel after the mission",
    "infeasible": "the safety constraints could not all hold at the decision",
    "slack": "smallest achievable largest violation of the safety constraints (m/s^2)",
    "unsafe_state": "the decision was taken in a true state outside the safety filter's "
    "invariant set (the fixed segment p_t -> p_t+1 within a zone's margin; samples only: "
    "h(p_t) < 0 or psi_1(t) < 0)",
    "looked_ahead": "the safety filter's look-ahead replaced the one-step answer, whose next "
    "state could no longer have been kept out of the zones under the input limits",
    "zone_clearance": "smallest signed distance of the true positions from each keep-out zone",
    "segment_clearance": "smallest signed distance of the true path's segments between samples "
    "from each keep-out zone",
    "node_clearance": "closest approach: smallest distance of the true positions from each node",
    "true_nodes": "each run's true node positions",
    "twin": "each run's nominal twin: the nominal policy's true state on the same random numbers",
    "goal": "the mission's end point (without a mission: the nominal's noise-free end point)",
    "off_mission": "the mission's end was out of reach at the decision",
    "deviation": "each run's largest distance from its nominal twin, max_t ||p_t - twin_t||",
    "decision_seconds": "wall time of each batched control decision (s)",
    "controls": "applied input u_t = pi_t + delta_t",
    "adversary_error": "adversary position error ||estimate_pos - true_pos||",
}
#: Boolean fields (the others are float64).
BOOL_FIELDS = frozenset(
    {"converged", "stuck", "infeasible", "unsafe_state", "looked_ahead", "off_mission"}
)
#: Fields that are never None on a Rollout.
REQUIRED_FIELDS = ("states", "nominal", "deltas", "estimates", "det_j", "converged")
#: Fields that are not arrays: stored as attributes (as ``case`` coordinates in a cases
#: Dataset; ``provenance`` as the JSON attribute :data:`PROVENANCE`), and the component names,
#: stored as the labels of the component axes (:func:`component_axes`).
SCALARS = (
    "controller",
    "alpha",
    "emulation",
    "adversary",
    "arrive_within",
    "controller_options",
    "provenance",
    "state_names",
    "input_names",
    "filter_names",
)
#: Variables computed from the fields: written for the reader, ignored when read back.
DERIVED: dict[str, tuple[str, ...]] = {
    "controls": ("run", "step", "coord"),
    "adversary_error": ("run", "t"),
    "deviation": ("run",),
}
#: Coordinates of a cases Dataset along ``case``.
CASE_COORDS = (
    "policy",
    "alpha",
    "controller",
    "controller_alpha",
    "emulation",
    "adversary",
    "arrive_within",
    "controller_options",
)

#: Attribute holding the rollout's own :attr:`~locsec.sim.results.Rollout.provenance` (JSON).
PROVENANCE = "locsec_provenance"
RESERVED = frozenset({"format", "locsec_version", "locsec_metadata", PROVENANCE, *SCALARS})

#: Fields in the inputs' components, and in the adversary filter's coordinates.
INPUT_FIELDS = frozenset({"nominal", "deltas", "controls"})
FILTER_FIELDS = frozenset({"estimates", "emulated", "covariances", "smoothed"})
#: What each component axis is (its coordinate's ``description``).
AXIS_DESCRIPTIONS: dict[str, str] = {
    "coord": "position components (inputs too, for the double integrator: a_x, a_y)",
    "state": "components of the true state, named by the robot's motion model",
    "state2": "second axis of the 4x4 covariances (the same components as its first)",
    "input": "components of a wheeled robot's inputs (a, omega) or (a, delta_f)",
    "filter_state": "components of the adversary filter's coordinates, when they are not the "
    "robot's (a double-integrator filter on a wheeled robot)",
    "filter_state2": "second axis of the covariances in the filter's coordinates",
}
_POSITION = ("x", "y")


def component_axes(
    state_names: Sequence[str], input_names: Sequence[str], filter_names: Sequence[str]
) -> dict[str, tuple[str, ...]]:
    """The component axes of a rollout's Dataset and their labels.

    ``coord`` (``x, y``), ``state`` and ``state2`` always; ``input`` only where the inputs
    are not ``(x, y)`` components (a wheeled robot), and ``filter_state``/``filter_state2``
    only where the adversary filter's coordinates are not the robot's: the double
    integrator's layout is that of the files locsec wrote before the axes had names.
    """
    states, inputs, filters = tuple(state_names), tuple(input_names), tuple(filter_names)
    axes = {"coord": _POSITION, "state": states, "state2": states}
    if inputs != _POSITION:
        axes["input"] = inputs
    if filters != states:
        axes["filter_state"] = axes["filter_state2"] = filters
    return axes


def field_dims(
    name: str, dims: tuple[str, ...], axes: Mapping[str, Sequence[str]]
) -> tuple[str, ...]:
    """The dimensions of variable ``name`` (layout ``dims`` of :data:`VARIABLES`) with the
    model's own axes of :func:`component_axes`."""
    rename: dict[str, str] = {}
    if name in INPUT_FIELDS and "input" in axes:
        rename["coord"] = "input"
    if name in FILTER_FIELDS and "filter_state" in axes:
        rename |= {"state": "filter_state", "state2": "filter_state2"}
    return tuple(rename.get(d, d) for d in dims)


def read_component_names(ds: Any) -> dict[str, tuple[str, ...]]:
    """``state_names``, ``input_names`` and ``filter_names`` from a Dataset's coordinate
    labels; a file written before the axes had names (labels 0, 1, ...) reads as the double
    integrator's."""

    def labels(dim: str) -> tuple[str, ...] | None:
        if dim not in ds.coords or ds[dim].dtype.kind not in ("U", "S", "O"):
            return None
        return tuple(str(v) for v in ds[dim].values)

    states = labels("state") or ("x", "y", "vx", "vy")
    return {
        "state_names": states,
        "input_names": labels("input") or _POSITION,
        "filter_names": labels("filter_state") or states,
    }


_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_INT32 = (-(2**31), 2**31 - 1)


# -- xarray, on demand ------------------------------------------------------------------------


def require_netcdf() -> Any:
    """The ``xarray`` module, checked to have its scipy NetCDF backend.

    Raises
    ------
    LocsecError
        One line naming the ``xarray`` extra when xarray or the backend is missing.
    """
    hint = (
        f"NetCDF output needs the '{EXTRA}' extra (xarray; the files are written by scipy's "
        f"netCDF3 backend): pip install 'locsec[{EXTRA}]'"
    )
    try:
        import xarray
    except ImportError:
        raise LocsecError(f"{hint} (xarray is not installed)") from None
    try:
        engines = xarray.backends.list_engines()
    except Exception as exc:  # a broken backend plug-in: say so in one line
        raise LocsecError(f"{hint} ({type(exc).__name__}: {exc})") from None
    if "scipy" not in engines:
        raise LocsecError(f"{hint} (xarray has no 'scipy' NetCDF backend)")
    return xarray


# -- metadata ---------------------------------------------------------------------------------


def check_metadata(metadata: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in metadata.items():
        if not isinstance(key, str) or not _KEY.match(key):
            raise ValidationError("metadata", key, "keys must be identifiers ([A-Za-z_][\\w]*)")
        if key in RESERVED:
            raise ValidationError(f"metadata.{key}", value, "is a reserved attribute name")
        if isinstance(value, np.generic):
            value = value.item()
        if value is not None and not isinstance(value, str | int | float | bool):
            raise ValidationError(
                f"metadata.{key}", value, "must be a str, int, float, bool or None"
            )
        if isinstance(value, float) and not math.isfinite(value):
            raise ValidationError(f"metadata.{key}", value, "must be finite (or None)")
        out[key] = value
    return out


def _plain_attr(value: Any) -> bool:
    """Whether NetCDF (classic) holds ``value`` as a plain attribute (bools, None and 64-bit
    integers live only in the JSON attribute)."""
    if isinstance(value, bool) or value is None:
        return False
    if isinstance(value, int):
        return _INT32[0] <= value <= _INT32[1]
    return isinstance(value, str | float)


def dataset_attrs(kind: str, metadata: Mapping[str, Any]) -> dict[str, Any]:
    from locsec.version import __version__

    attrs: dict[str, Any] = {"format": kind, "locsec_version": __version__}
    attrs |= {k: v for k, v in metadata.items() if _plain_attr(v)}
    attrs["locsec_metadata"] = json.dumps(dict(metadata), sort_keys=True)
    return attrs


def dataset_metadata(ds: xr.Dataset) -> dict[str, Any]:
    """The metadata passed to :func:`rollout_to_xarray` or :func:`cases_to_xarray`, exactly."""
    check_format(ds, (ROLLOUT_FORMAT, CASES_FORMAT))
    return json.loads(str(ds.attrs.get("locsec_metadata", "{}")))


def exact_encoding(ds: xr.Dataset) -> None:
    """No fill value on float variables: every number is read back as written."""
    for name in ds.variables:
        if ds[name].dtype.kind == "f":
            ds[name].encoding["_FillValue"] = None


#: Attribute listing the variables with an empty axis that a NetCDF-3 file cannot hold.
EMPTY_VARIABLES = "empty_variables"


def without_empty_variables(ds: xr.Dataset) -> xr.Dataset:
    """``ds`` without its variables that have an axis of length 0, listed in an attribute.

    NetCDF-3 reads a dimension of length 0 as its one unlimited dimension, which must come first:
    such a file cannot be read back. The attribute :data:`EMPTY_VARIABLES` holds
    ``"name(dim,dim);..."``; :func:`restore_empty_variables` undoes this.
    """
    empty = [dim for dim, size in ds.sizes.items() if size == 0]
    if not empty:
        return ds
    names = [str(n) for n, v in ds.data_vars.items() if any(d in empty for d in v.dims)]
    listed = ";".join(f"{n}({','.join(map(str, ds[n].dims))})" for n in names)
    out = ds.drop_vars(names + [d for d in empty if d in ds.coords])
    out.attrs = dict(ds.attrs) | {EMPTY_VARIABLES: listed}
    return out


def restore_empty_variables(ds: Any) -> Any:
    """The variables :func:`without_empty_variables` listed, back as empty float64 arrays."""
    listed = getattr(ds, "attrs", {}).get(EMPTY_VARIABLES)
    if not listed:
        return ds
    ds = ds.copy()
    for item in str(listed).split(";"):
        name, _, dims_text = item.partition("(")
        dims = tuple(d for d in dims_text.rstrip(")").split(",") if d)
        if not name or not dims or name in ds.data_vars:
            raise ValidationError(f"ds.attrs.{EMPTY_VARIABLES}", listed, "is not name(dim,...)")
        shape = tuple(int(ds.sizes.get(d, 0)) for d in dims)
        ds[name] = (dims, np.zeros(shape))
        if name in DESCRIPTIONS:
            ds[name].attrs["description"] = DESCRIPTIONS[name]
    ds.attrs = {k: v for k, v in ds.attrs.items() if k != EMPTY_VARIABLES}
    return ds


def check_format(ds: Any, kinds: Sequence[str]) -> None:
    attrs = getattr(ds, "attrs", None)
    kind = attrs.get("format") if isinstance(attrs, Mapping) else None
    if kind not in kinds:
        raise ValidationError(
            "ds", kind, f"is not a locsec Dataset (its 'format' attribute must be one of {kinds})"
        )


def check_read(ds: Any, fields: Mapping[str, NDArray[Any]]) -> None:
    """What a rollout read from a file must be: ``T + 1`` times for ``T`` steps, and finite
    numbers except the two markers ``plan_clearance = inf`` ("no plan") and
    ``decision_seconds = NaN`` ("not timed", as a rollout read without timing holds)."""
    times, steps = ds.sizes.get("t"), ds.sizes.get("step")
    if times is not None and steps is not None and times != steps + 1:
        raise ValidationError("ds.t", times, f"must have one entry more than ds.step ({steps})")
    for name, array in fields.items():
        if array.dtype == bool or (name == "decision_seconds" and np.isnan(array).all()):
            continue
        bad = np.isnan(array) | (np.isinf(array) & (name != "plan_clearance" or array < 0))
        if bad.any():
            where = tuple(int(i) for i in np.argwhere(bad)[0])
            raise ValidationError(
                f"ds.{name}{list(where)}",
                float(array[where]),
                "must be finite ("
                + ("inf: no plan; " if name == "plan_clearance" else "")
                + "the file is damaged or was not written by locsec)",
            )
