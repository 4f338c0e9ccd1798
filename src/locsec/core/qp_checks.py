"""The argument checks of :func:`locsec.core.qp.solve_qp`: shapes, NaN, magnitudes, the box.

Each raises :class:`~locsec.errors.ValidationError` naming the argument and its first bad entry.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from locsec.checks import as_array
from locsec.errors import ValidationError

FloatArray = NDArray[np.float64]

#: Largest accepted magnitude of a target, a finite bound and a row offset ``|b_i| / ||a_i||``:
#: every candidate point and product stays far inside the float range.
MAGNITUDE_MAX = 1e100


def check_magnitude(name: str, arr: FloatArray, allow_inf: bool = False) -> None:
    """Raise naming the first entry that is NaN, infinite (unless allowed) or too large."""
    if arr.size == 0 or np.max(np.abs(arr)) <= MAGNITUDE_MAX:  # one pass; False for NaN
        return
    finite = np.isfinite(arr)
    bad = np.isnan(arr) | (finite & (np.abs(arr) > MAGNITUDE_MAX))
    if not allow_inf:
        bad |= ~finite
    if bad.any():
        where = tuple(int(i) for i in np.argwhere(bad)[0])
        value = float(arr[where])
        index = "".join(f"[{i}]" for i in where)
        reason = (
            "must be a number, not NaN"
            if np.isnan(value)
            else "must be finite"
            if not np.isfinite(value)
            else f"must be within +-{MAGNITUDE_MAX:g}"
        )
        raise ValidationError(f"{name}{index}", value, reason)


def as_rows(a: ArrayLike | None, b: ArrayLike | None, runs: int) -> tuple[FloatArray, FloatArray]:
    """``A`` as ``(R, M, 2)`` and ``b`` as ``(R, M)`` (broadcast from ``(M, 2)`` / ``(M,)``)."""
    if a is None and b is None:
        return np.zeros((runs, 0, 2)), np.zeros((runs, 0))
    if a is None or b is None:
        raise ValidationError("A" if a is None else "b", None, "A and b must be given together")
    arr_a = as_array("A", a)
    arr_b = as_array("b", b)
    if arr_a.ndim == 2:
        arr_a = arr_a[None]
    if arr_b.ndim == 1:
        arr_b = arr_b[None]
    if arr_a.ndim != 3 or arr_a.shape[-1] != 2 or arr_a.shape[0] not in (1, runs):
        raise ValidationError("A", a, f"must have shape (M, 2) or ({runs}, M, 2)")
    m = arr_a.shape[1]
    if arr_b.ndim != 2 or arr_b.shape[1] != m or arr_b.shape[0] not in (1, runs):
        raise ValidationError("b", b, f"must have shape ({m},) or ({runs}, {m}), like A's rows")
    check_magnitude("A", arr_a)
    if np.any(arr_b == -np.inf):
        raise ValidationError("b", b, "must not be -inf (a row nothing satisfies)")
    check_magnitude("b", arr_b, allow_inf=True)
    return np.broadcast_to(arr_a, (runs, m, 2)), np.broadcast_to(arr_b, (runs, m))


def as_bound(name: str, value: ArrayLike, runs: int, fill: float) -> FloatArray:
    arr = as_array(name, value)
    try:
        out = np.broadcast_to(arr, (runs, 2))
    except ValueError:
        raise ValidationError(
            name, value, f"must be a number, 2 numbers or shape ({runs}, 2)"
        ) from None
    check_magnitude(name, out, allow_inf=True)
    if np.any(out == -fill):
        raise ValidationError(name, value, f"must not be {-fill} (an empty box)")
    return out
