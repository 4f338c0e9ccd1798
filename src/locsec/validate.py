"""Argument checks of the public numerical functions (positions, node layouts, RIIs, scalars).

Every check raises :class:`~locsec.errors.ValidationError` (a ``ValueError``) whose message names
the argument, and the entry when one entry is at fault (``"nodes[2][1] = nan: ..."``). The checks
are strict, as at the scenario boundary: no booleans, strings, ``None`` or other objects stand in
for numbers. They are cheap: one conversion and one or two reductions per array, no Python loop
over the entries (the loops below run only to word the error once a check has failed).

Documented ranges
-----------------
coordinates
    finite, ``|x| <= COORD_MAX`` (1e300 m), so that differences of coordinates are finite.
range information intensities
    finite, ``>= 0``, summing to at most ``RII_SUM_MAX`` (1e120): then ``det J <= (sum)^2 / 4``
    and every intermediate sum of :mod:`locsec.fisher` (at most ``~1e24 (sum)^2`` in the scaled
    units it computes in) is finite.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from locsec.errors import ValidationError

__all__ = [
    "COORD_MAX",
    "RII_SUM_MAX",
    "as_array",
    "as_nodes",
    "as_nonneg_scalar",
    "as_points",
    "as_rii",
    "check_coordinate",
    "check_rii_value",
]

FloatArray = NDArray[np.float64]

#: Largest accepted coordinate magnitude (m): differences of two coordinates stay finite.
COORD_MAX = 1e300
#: Largest accepted sum of the RIIs: ``det J <= RII_SUM_MAX**2 / 4`` and the scaled gradient and
#: Hessian sums of :mod:`locsec.fisher` stay below ~1e265.
RII_SUM_MAX = 1e120

_NUMERIC_KINDS = "fiu"  # float, signed and unsigned integer dtypes
_REAL_TYPES = (int, float, np.integer, np.floating)
_F64 = np.dtype(np.float64)


def _first_bad(arr: NDArray[Any], bad: NDArray[np.bool_]) -> tuple[str, object]:
    """Index suffix ``"[i][j]"`` and value of the first True entry of ``bad``."""
    where = tuple(int(i) for i in np.argwhere(bad)[0])
    return "".join(f"[{i}]" for i in where), arr[where].item()


def as_array(name: str, value: object) -> FloatArray:
    """``value`` as a float array, refusing anything that is not a (nested) sequence of numbers.

    Booleans, strings, ``None``, complex numbers and ragged nesting raise
    :class:`~locsec.errors.ValidationError` naming ``name`` (NumPy would turn ``"1.5"`` into 1.5
    and ``None`` into NaN).
    """
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged nesting
        raise ValidationError(name, value, "must be a rectangular array of numbers") from exc
    if not isinstance(value, np.ndarray) and arr.dtype.kind in _NUMERIC_KINDS and arr.ndim:
        # Nested lists: NumPy turns True into 1.0; look at the element types (a C-level scan).
        kinds = set(map(type, np.asarray(value, dtype=object).flat))
        if bool in kinds or np.bool_ in kinds:
            raise ValidationError(name, value, "must be numbers, not booleans")
    if arr.dtype is _F64:
        return arr
    kind = arr.dtype.kind
    if kind in _NUMERIC_KINDS:
        return arr.astype(np.float64)
    if kind == "O":
        flat = arr.ravel()
        for i, item in enumerate(flat):
            if isinstance(item, bool) or not isinstance(
                item, (int, float, np.integer, np.floating)
            ):
                index = (
                    "".join(f"[{k}]" for k in np.unravel_index(i, arr.shape)) if arr.ndim else ""
                )
                raise ValidationError(f"{name}{index}", item, "must be a number")
        return arr.astype(np.float64)
    what = {"b": "booleans", "U": "strings", "S": "strings", "c": "complex numbers"}.get(
        kind, f"{arr.dtype} values"
    )
    raise ValidationError(name, value, f"must be numbers, not {what}")


def _check_range(name: str, arr: FloatArray, low: float, high: float, reason: str) -> None:
    """Raise naming the first entry outside ``[low, high]`` or not finite (one reduction each)."""
    if arr.size and not (arr.min() >= low and arr.max() <= high):  # False for NaN too
        bad = ~((arr >= low) & (arr <= high))
        index, item = _first_bad(arr, bad)
        why = "must be a finite number" if not math.isfinite(item) else reason
        raise ValidationError(f"{name}{index}", item, why)


def as_points(
    name: str, value: object, last_dim: int = 2, *, ndim: int | None = None
) -> FloatArray:
    """Finite coordinates of shape ``(..., last_dim)`` (or exactly ``ndim`` axes) as floats.

    Parameters
    ----------
    name : str
        The argument's name, used in the error message.
    value : array_like
    last_dim : int
        Required length of the last axis.
    ndim : int, optional
        Required number of axes (e.g. 2 for a node layout ``(S, 2)``).

    Returns
    -------
    ndarray of float64
        ``value`` itself when it is already a float64 array.

    Raises
    ------
    ValidationError
        Not numbers, wrong shape, or an entry NaN, infinite or beyond ``COORD_MAX``.
    """
    arr = as_array(name, value)
    if arr.shape[-1:] != (last_dim,) or (ndim is not None and arr.ndim != ndim):
        want = f"({', '.join(['S'] * (ndim - 1))}, {last_dim})" if ndim else f"(..., {last_dim})"
        raise ValidationError(name, value, f"must have shape {want}, got {arr.shape}")
    _check_range(name, arr, -COORD_MAX, COORD_MAX, f"must be within +-{COORD_MAX:g}")
    return arr


def as_nodes(name: str, value: object) -> FloatArray:
    """A node layout: finite coordinates of shape ``(S, 2)`` (see :func:`as_points`)."""
    return as_points(name, value, 2, ndim=2)


def as_rii(name: str, value: object, n_nodes: int) -> float | FloatArray:
    """Range information intensities: one number, or one per node (shape ``(S,)``).

    Each must be finite and ``>= 0`` and their sum at most ``RII_SUM_MAX`` (1e120), so that
    ``det J <= (sum)^2 / 4`` and the derivatives' intermediate sums are finite. Returns a float
    for a scalar, else a float array.
    """
    if isinstance(value, (float, int)) and not isinstance(value, bool):
        try:
            lam = float(value)
        except OverflowError as exc:  # an int beyond the float range
            raise ValidationError(name, value, "must be finite") from exc
        check_rii_value(name, lam, n_nodes)
        return lam
    arr = as_array(name, value)
    if arr.ndim == 0:
        check_rii_value(name, float(arr), n_nodes)
        return float(arr)
    if arr.shape != (n_nodes,):
        raise ValidationError(
            name, value, f"must be one number or one per node, shape ({n_nodes},); got {arr.shape}"
        )
    _check_range(name, arr, 0.0, RII_SUM_MAX, "must be >= 0")
    total = float(arr.sum())
    if total > RII_SUM_MAX:
        raise ValidationError(name, value, f"sums to {total:.3g}, more than {RII_SUM_MAX:g}")
    return arr


def check_rii_value(name: str, lam: float, n_nodes: int) -> None:
    """Check one RII shared by ``n_nodes`` nodes (see :func:`as_rii`)."""
    if not math.isfinite(lam):
        raise ValidationError(name, lam, "must be a finite number")
    if lam < 0:
        raise ValidationError(name, lam, "must be >= 0")
    if lam * n_nodes > RII_SUM_MAX:
        raise ValidationError(
            name,
            lam,
            f"times {n_nodes} nodes sums to {lam * n_nodes:.3g}, more than {RII_SUM_MAX:g}",
        )


def check_coordinate(name: str, x: float) -> None:
    """Raise unless the float ``x`` is a finite coordinate within ``COORD_MAX``."""
    if not -COORD_MAX <= x <= COORD_MAX:
        why = (
            "must be a finite number" if not math.isfinite(x) else f"must be within +-{COORD_MAX:g}"
        )
        raise ValidationError(name, x, why)


def as_nonneg_scalar(name: str, value: object, *, allow_inf: bool = False) -> float:
    """A real number ``>= 0`` (``inf`` only if ``allow_inf``), as a float; no booleans.

    Raises
    ------
    ValidationError
        Naming ``name`` for a boolean, a non-number, NaN, a negative value or a refused ``inf``.
    """
    if isinstance(value, bool) or not isinstance(value, _REAL_TYPES):
        if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "fiu":
            value = value.item()
        else:
            raise ValidationError(name, value, "must be a real number")
    try:
        x = float(value)
    except OverflowError as exc:  # an int beyond the float range
        raise ValidationError(name, value, "must be finite") from exc
    if x >= 0.0 and (x < math.inf or allow_inf):
        return x
    if math.isnan(x):
        raise ValidationError(name, x, "must be a number, not NaN")
    if x < 0.0:
        raise ValidationError(name, x, "must be >= 0")
    raise ValidationError(name, x, "must be finite")
