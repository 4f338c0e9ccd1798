"""Labelled data export: a :class:`~locsec.sim.rollout.Rollout` as an :class:`xarray.Dataset`.

Results are data with named axes: :func:`rollout_to_xarray` is the one export, and the CSV
tables of this module (``trajectories.csv``) are views of it. xarray is needed only for the
Dataset itself (the ``xarray`` extra); the tables are built from the same arrays without it.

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
``coord`` (2), ``state`` and ``state2`` (4)
    Components, indexed 0, 1 (, 2, 3): positions ``(x, y)``; inputs ``(a_x, a_y)`` (a wheeled
    robot's ``(a, omega)``); states ``(p_x, p_y, v_x, v_y)`` (a wheeled robot's ``(p_x, p_y,
    theta, v)``). ``state2`` is the second axis of the 4x4 covariances. Each variable's
    ``description`` attribute says what it holds.
``node`` (S), ``zone`` (Z), ``chunk``
    Nodes, keep-out zones and the rollout's chunks of runs (for ``decision_seconds``).

Variables: every array field of the rollout under its own name (:data:`VARIABLES`), the
optional ones only when recorded (a None field has no variable), plus the derived
``controls = nominal + deltas`` and ``adversary_error = ||estimate_pos - true_pos||``
(:data:`DERIVED`). Attributes: ``format``, ``locsec_version``, ``controller``, ``alpha``,
``emulation``, ``adversary``, and the caller's metadata (scenario name, its TOML text, seed,
...): each as a plain attribute where NetCDF can hold it, and all of them exactly in the JSON
attribute ``locsec_metadata``.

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
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from locsec.errors import LocsecError, ValidationError
from locsec.sim.rollout import Rollout
from locsec.store import atomic_path

if TYPE_CHECKING:  # xarray is an optional extra: imported only where a Dataset is built
    import xarray as xr

__all__ = [
    "CASES_FORMAT",
    "DERIVED",
    "EMPTY_VARIABLES",
    "ROLLOUT_FORMAT",
    "TRAJECTORY_COLUMNS",
    "VARIABLES",
    "case_rollouts",
    "cases_to_xarray",
    "dataset_metadata",
    "require_netcdf",
    "restore_empty_variables",
    "rollout_from_xarray",
    "rollout_to_xarray",
    "scenario_metadata",
    "trajectory_rows",
    "without_empty_variables",
    "write_netcdf",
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
    "zone_clearance": ("run", "zone"),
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
    "zone_clearance": "smallest signed distance of the true positions from each keep-out zone",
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
_BOOL = frozenset({"converged", "stuck", "infeasible", "off_mission"})
#: Fields that are never None on a Rollout.
_REQUIRED = ("states", "nominal", "deltas", "estimates", "det_j", "converged")
#: Scalar fields, stored as attributes (as ``case`` coordinates in a cases Dataset).
SCALARS = (
    "controller",
    "alpha",
    "emulation",
    "adversary",
    "arrive_within",
    "controller_options",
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
TRAJECTORY_COLUMNS = ("policy", "alpha", "run", "t", "x", "y")

_RESERVED = frozenset({"format", "locsec_version", "locsec_metadata", *SCALARS})
_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_INT32 = (-(2**31), 2**31 - 1)

Labelled = tuple[str, float | None, Rollout]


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


def _xarray() -> Any:
    return require_netcdf()


# -- metadata ---------------------------------------------------------------------------------


def _check_metadata(metadata: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in metadata.items():
        if not isinstance(key, str) or not _KEY.match(key):
            raise ValidationError("metadata", key, "keys must be identifiers ([A-Za-z_][\\w]*)")
        if key in _RESERVED:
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


def _attrs(kind: str, metadata: Mapping[str, Any]) -> dict[str, Any]:
    from locsec.version import __version__

    attrs: dict[str, Any] = {"format": kind, "locsec_version": __version__}
    attrs |= {k: v for k, v in metadata.items() if _plain_attr(v)}
    attrs["locsec_metadata"] = json.dumps(dict(metadata), sort_keys=True)
    return attrs


def dataset_metadata(ds: xr.Dataset) -> dict[str, Any]:
    """The metadata passed to :func:`rollout_to_xarray` or :func:`cases_to_xarray`, exactly."""
    _check_format(ds, (ROLLOUT_FORMAT, CASES_FORMAT))
    return json.loads(str(ds.attrs.get("locsec_metadata", "{}")))


def scenario_metadata(scenario: Any) -> dict[str, Any]:
    """Metadata of a rollout of ``scenario`` (a :class:`~locsec.config.scenario.Scenario`): its
    name, its TOML text (``parse_scenario`` of it gives the scenario back), seed, runs,
    particles."""
    return {
        "scenario": scenario.name,
        "scenario_toml": scenario.to_toml(),
        "seed": int(scenario.monte_carlo.seed),
        "runs": int(scenario.monte_carlo.runs),
        "particles": int(scenario.adversary.particles),
    }


# -- one rollout ------------------------------------------------------------------------------


def _adversary_error(result: Rollout) -> NDArray[np.float64]:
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
        ``scenario_toml``, ``seed``: see :func:`scenario_metadata`).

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
    return _rollout_dataset(result, timing, keep_empty=False, **metadata)


def _rollout_dataset(
    result: Rollout, timing: bool, keep_empty: bool, **metadata: Any
) -> xr.Dataset:
    """:func:`rollout_to_xarray`, keeping the empty variables with ``keep_empty``."""
    if not isinstance(result, Rollout):
        raise ValidationError("result", result, "must be a locsec.sim.rollout.Rollout")
    if not isinstance(timing, bool | np.bool_):
        raise ValidationError("timing", timing, "must be True or False")
    meta = _check_metadata(metadata)
    xr = _xarray()
    data: dict[str, tuple[tuple[str, ...], Any]] = {}
    for name, dims in VARIABLES.items():
        value = getattr(result, name)
        if value is None or (name == "decision_seconds" and not timing):
            continue
        array = np.asarray(value, dtype=bool if name in _BOOL else np.float64)
        if array.ndim != len(dims):
            raise ValidationError(
                f"result.{name}", array.shape, f"must have {len(dims)} axes {dims}"
            )
        data[name] = (dims, array)
    data["controls"] = (DERIVED["controls"], result.nominal + result.deltas)
    data["adversary_error"] = (DERIVED["adversary_error"], _adversary_error(result))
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
    for dim, size in (("coord", 2), ("state", 4), ("state2", 4)):
        if sizes.get(dim, size) != size:
            raise ValidationError("result", sizes[dim], f"axis {dim!r} must have {size} entries")
    if sizes.get("t", 1) != sizes.get("step", 0) + 1:
        raise ValidationError("result.states", result.states.shape, "must have T+1 times")
    coords = {dim: np.arange(size, dtype=np.int32) for dim, size in sizes.items()}
    ds = xr.Dataset(data, coords=coords)
    for name in ds.data_vars:
        ds[name].attrs["description"] = DESCRIPTIONS[str(name)]
    ds.attrs = _attrs(ROLLOUT_FORMAT, meta) | {
        "controller": str(result.controller),
        "alpha": float(result.alpha),
        "emulation": str(result.emulation),
        "adversary": str(result.adversary),
        "arrive_within": float(result.arrive_within),
        "controller_options": json.dumps(result.controller_options, sort_keys=True),
    }
    _exact_encoding(ds)
    return ds if keep_empty else without_empty_variables(ds)


def _exact_encoding(ds: xr.Dataset) -> None:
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


def _check_format(ds: Any, kinds: Sequence[str]) -> None:
    attrs = getattr(ds, "attrs", None)
    kind = attrs.get("format") if isinstance(attrs, Mapping) else None
    if kind not in kinds:
        raise ValidationError(
            "ds", kind, f"is not a locsec Dataset (its 'format' attribute must be one of {kinds})"
        )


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
    _check_format(ds, (ROLLOUT_FORMAT,))
    ds = restore_empty_variables(ds)
    for name in _REQUIRED:
        if name not in ds.data_vars:
            raise ValidationError(f"ds.{name}", None, "is missing (a required variable)")
    fields: dict[str, Any] = {}
    for name, dims in VARIABLES.items():
        if name not in ds.data_vars:
            continue
        var = ds[name]
        if tuple(var.dims) != dims:
            raise ValidationError(f"ds.{name}", tuple(var.dims), f"must have dimensions {dims}")
        # A copy in native byte order (NetCDF stores big-endian).
        fields[name] = np.array(var.values, dtype=bool if name in _BOOL else np.float64)
    _check_read(ds, fields)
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
    )


def _check_read(ds: Any, fields: Mapping[str, NDArray[Any]]) -> None:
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


# -- several labelled rollouts ----------------------------------------------------------------


def _check_labelled(labelled: Sequence[Labelled]) -> list[Labelled]:
    if isinstance(labelled, str | bytes) or not hasattr(labelled, "__iter__"):
        raise ValidationError(
            "labelled", labelled, "must be a sequence of (policy, alpha, Rollout)"
        )
    items = list(labelled)
    if not items:
        raise ValidationError("labelled", items, "needs at least one (policy, alpha, Rollout)")
    for k, item in enumerate(items):
        if not (isinstance(item, tuple) and len(item) == 3):
            raise ValidationError(f"labelled[{k}]", item, "must be (policy, alpha, Rollout)")
        policy, alpha, result = item
        if not isinstance(policy, str):
            raise ValidationError(f"labelled[{k}].policy", policy, "must be a str")
        if alpha is not None and (
            isinstance(alpha, bool)
            or not isinstance(alpha, int | float)
            or not math.isfinite(alpha)
        ):
            raise ValidationError(f"labelled[{k}].alpha", alpha, "must be a finite number or None")
        if not isinstance(result, Rollout):
            raise ValidationError(f"labelled[{k}].rollout", result, "must be a Rollout")
    return items


def cases_to_xarray(
    labelled: Sequence[Labelled], timing: bool = False, **metadata: Any
) -> xr.Dataset:
    """Labelled rollouts ``(policy, alpha, Rollout)`` stacked along a ``case`` dimension.

    Each case is :func:`rollout_to_xarray` of its rollout; its scalars become ``case``
    coordinates (:data:`CASE_COORDS`; ``alpha`` is the label's, NaN for None, and
    ``controller_alpha`` the rollout's own). The rollouts must share their shapes and record
    the same optional fields (they do within one experiment).

    Parameters
    ----------
    labelled : sequence of (str, float or None, Rollout)
    timing : bool
        Include ``decision_seconds`` (default False: the file stays the same for a seed).
    **metadata
        As for :func:`rollout_to_xarray`.
    """
    items = _check_labelled(labelled)
    meta = _check_metadata(metadata)
    xr = _xarray()
    parts = []
    for k, (policy, alpha, result) in enumerate(items):
        ds = _rollout_dataset(result, timing, keep_empty=True)
        ds.attrs = {}
        ds = ds.expand_dims(case=np.array([k], dtype=np.int32))
        ds = ds.assign_coords(
            policy=("case", [policy]),
            alpha=("case", [np.nan if alpha is None else float(alpha)]),
            controller=("case", [str(result.controller)]),
            controller_alpha=("case", [float(result.alpha)]),
            emulation=("case", [str(result.emulation)]),
            adversary=("case", [str(result.adversary)]),
            arrive_within=("case", [float(result.arrive_within)]),
            controller_options=("case", [json.dumps(result.controller_options, sort_keys=True)]),
        )
        parts.append(ds)
    try:
        out = xr.concat(parts, dim="case", join="exact", combine_attrs="drop")
    except ValueError as exc:
        raise ValidationError(
            "labelled", len(items), f"rollouts whose axes or fields differ cannot be stacked: {exc}"
        ) from None
    out.attrs = _attrs(CASES_FORMAT, meta)
    # The two markers of "does not apply" in the file, said where a reader looks for them.
    out["alpha"].attrs["description"] = (
        "the policy's secrecy parameter; NaN for the policies without one (nominal, random)"
    )
    if "plan_clearance" in out:
        out["plan_clearance"].attrs["description"] = (
            "smallest distance from any node of the controller's planned positions; inf where "
            "the policy made no plan"
        )
    _exact_encoding(out)
    return without_empty_variables(out)


def case_rollouts(ds: xr.Dataset) -> list[Labelled]:
    """The labelled rollouts of a cases Dataset (:func:`cases_to_xarray`), in its order."""
    _check_format(ds, (CASES_FORMAT,))
    ds = restore_empty_variables(ds)
    out: list[Labelled] = []
    for k in range(ds.sizes["case"]):
        one = ds.isel(case=k)
        alpha = float(one["alpha"].values)
        attrs = {
            "format": ROLLOUT_FORMAT,
            "controller": str(one["controller"].values),
            "alpha": float(one["controller_alpha"].values),
            "emulation": str(one["emulation"].values),
            "adversary": str(one["adversary"].values),
            "arrive_within": float(one["arrive_within"].values)
            if "arrive_within" in one.coords
            else math.inf,
            "controller_options": str(one["controller_options"].values)
            if "controller_options" in one.coords
            else "{}",
        }
        policy = str(one["policy"].values)
        one = one.drop_vars([c for c in (*CASE_COORDS, "case") if c in one.coords])
        one.attrs = attrs
        out.append((policy, None if math.isnan(alpha) else alpha, rollout_from_xarray(one)))
    return out


# -- tables: views of the Dataset -------------------------------------------------------------


def _trajectory_sources(source: Any) -> list[tuple[str, float | None, NDArray[np.float64]]]:
    """``(policy, alpha, states)`` of each case of ``source``."""
    if isinstance(source, Sequence) and not isinstance(source, str):
        return [(p, a, r.states) for p, a, r in _check_labelled(source)]
    kind = getattr(source, "attrs", {}).get("format") if hasattr(source, "attrs") else None
    if kind == CASES_FORMAT:
        alphas = np.asarray(source["alpha"].values, dtype=float)
        return [
            (
                str(source["policy"].values[k]),
                None if math.isnan(alphas[k]) else float(alphas[k]),
                np.asarray(source["states"].values[k], dtype=np.float64),
            )
            for k in range(source.sizes["case"])
        ]
    if kind == ROLLOUT_FORMAT:
        alpha = float(source.attrs["alpha"])
        states = np.asarray(source["states"].values, dtype=np.float64)
        return [(str(source.attrs["controller"]), alpha, states)]
    raise ValidationError(
        "source", type(source).__name__, "must be labelled rollouts or a locsec Dataset"
    )


def trajectory_rows(source: Any) -> list[tuple[str, float | None, int, int, float, float]]:
    """Rows of ``trajectories.csv`` (:data:`TRAJECTORY_COLUMNS`): every run's true positions.

    Parameters
    ----------
    source : sequence of (policy, alpha, Rollout), or xarray.Dataset
        Labelled rollouts (no xarray needed), a cases Dataset (:func:`cases_to_xarray`) or one
        rollout's Dataset (labelled with its controller and alpha). The same cases give the
        same rows either way.

    Returns
    -------
    list of tuple
        ``(policy, alpha, run, t, x, y)`` for each case, run and ``t = 0 .. T``, in that order.
    """
    rows: list[tuple[str, float | None, int, int, float, float]] = []
    for policy, alpha, states in _trajectory_sources(source):
        runs, times = states.shape[:2]
        run = np.repeat(np.arange(runs), times).tolist()
        t = np.tile(np.arange(times), runs).tolist()
        x = states[:, :, 0].ravel().tolist()
        y = states[:, :, 1].ravel().tolist()
        rows += [(policy, alpha, r, k, a, b) for r, k, a, b in zip(run, t, x, y, strict=True)]
    return rows


# -- files ----------------------------------------------------------------------------------


def write_netcdf(target: str | Path, dataset: Any) -> Path:
    """Write an ``xarray.Dataset`` as NetCDF atomically, with scipy's netCDF3 backend.

    The backend needs no package beyond xarray (the ``xarray`` extra) and stores float64
    exactly; NaN and infinity are written as they are (``inf`` is "no bound" in
    ``plan_clearance``), so no finiteness check applies here. Returns ``target``.

    NetCDF-3 has no fixed dimension of length 0 (length 0 means "unlimited"), so a variable
    with an empty axis (``zone_clearance`` of a ``[safety]`` table without zones) is not stored
    as an array: its name and dimensions go in the attribute ``empty_variables``, from which
    :func:`locsec.sim.labelled.rollout_from_xarray` and :func:`~locsec.sim.labelled.case_rollouts`
    restore it.
    """
    require_netcdf()
    with atomic_path(target) as tmp:
        without_empty_variables(dataset).to_netcdf(tmp, engine="scipy", format="NETCDF3_64BIT")
    return Path(target)
