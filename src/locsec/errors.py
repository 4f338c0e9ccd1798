"""The one exception type locsec raises for bad input."""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

__all__ = ["MISSING", "LocsecError", "ValidationError", "require_finite"]

#: Stands for the value of a required field that is absent.
MISSING = object()


class LocsecError(Exception):
    """Base class of every error locsec reports to a user (the CLI prints it on one line)."""


class ValidationError(LocsecError, ValueError):
    """A setting or an input has a bad value; the message names the field and the value.

    Parameters
    ----------
    field : str
        Where the value came from, e.g. ``"network.sigma[2]"``.
    value : object
        The offending value (shown with ``repr``).
    reason : str
        What is wrong with it, e.g. ``"must be positive"``.
    """

    def __init__(self, field: str, value: object, reason: str) -> None:
        self.field = field
        self.value = value
        self.reason = reason
        if value is MISSING:
            super().__init__(f"{field}: {reason}")
        else:
            super().__init__(f"{field} = {_short_repr(value)}: {reason}")


def _short_repr(value: object, limit: int = 80) -> str:
    text = repr(value.tolist() if isinstance(value, np.ndarray) else value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def require_finite(field: str, values: Iterable[float] | float) -> None:
    """Raise :class:`ValidationError` naming the first NaN or infinite entry of ``values``."""
    arr = np.asarray(values, dtype=float)
    if arr.ndim == 0:
        if not math.isfinite(float(arr)):
            raise ValidationError(field, float(arr), "must be a finite number")
        return
    bad = np.argwhere(~np.isfinite(arr))
    if bad.size:
        index = "".join(f"[{i}]" for i in bad[0])
        raise ValidationError(
            f"{field}{index}", float(arr[tuple(bad[0])]), "must be a finite number"
        )
