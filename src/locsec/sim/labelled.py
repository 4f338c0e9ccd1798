"""Several labelled rollouts as one Dataset, the CSV views of results, and NetCDF files.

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
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from locsec.errors import ValidationError
from locsec.sim.dataset import (
    CASE_COORDS,
    CASES_FORMAT,
    PROVENANCE,
    ROLLOUT_FORMAT,
    check_format,
    check_metadata,
    dataset_attrs,
    exact_encoding,
    require_netcdf,
    restore_empty_variables,
    without_empty_variables,
)
from locsec.sim.results import Rollout, rollout_dataset, rollout_from_xarray
from locsec.store import atomic_path

if TYPE_CHECKING:  # xarray is an optional extra: imported only where a Dataset is built
    import xarray as xr

__all__ = [
    "TRAJECTORY_COLUMNS",
    "case_rollouts",
    "cases_to_xarray",
    "scenario_metadata",
    "trajectory_rows",
    "write_netcdf",
]

TRAJECTORY_COLUMNS = ("policy", "alpha", "run", "t", "x", "y")

Labelled = tuple[str, float | None, Rollout]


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


# -- several labelled rollouts ----------------------------------------------------------------


def _shared_provenance(rollouts: Sequence[Rollout]) -> dict[str, Any]:
    """The provenance entries every rollout has with the same value: the default metadata of
    their cases Dataset (each case keeps its own in its ``provenance`` coordinate)."""
    first = rollouts[0].provenance
    return {
        k: v
        for k, v in first.items()
        if all(k in r.provenance and r.provenance[k] == v for r in rollouts)
    }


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
    meta = check_metadata(_shared_provenance([r for _, _, r in items]) | metadata)
    xr = require_netcdf()
    parts = []
    for k, (policy, alpha, result) in enumerate(items):
        ds = rollout_dataset(result, timing, keep_empty=True)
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
            provenance=("case", [json.dumps(result.provenance, sort_keys=True)]),
        )
        parts.append(ds)
    try:
        out = xr.concat(parts, dim="case", join="exact", combine_attrs="drop")
    except ValueError as exc:
        raise ValidationError(
            "labelled", len(items), f"rollouts whose axes or fields differ cannot be stacked: {exc}"
        ) from None
    out.attrs = dataset_attrs(CASES_FORMAT, meta)
    # The two markers of "does not apply" in the file, said where a reader looks for them.
    out["alpha"].attrs["description"] = (
        "the policy's secrecy parameter; NaN for the policies without one (nominal, random)"
    )
    if "plan_clearance" in out:
        out["plan_clearance"].attrs["description"] = (
            "smallest distance from any node of the controller's planned positions; inf where "
            "the policy made no plan"
        )
    exact_encoding(out)
    return without_empty_variables(out)


def case_rollouts(ds: xr.Dataset) -> list[Labelled]:
    """The labelled rollouts of a cases Dataset (:func:`cases_to_xarray`), in its order."""
    check_format(ds, (CASES_FORMAT,))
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
            PROVENANCE: str(one["provenance"].values) if "provenance" in one.coords else "{}",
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
