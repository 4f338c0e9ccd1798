"""The one exception type locsec raises for bad input."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Literal

import numpy as np

__all__ = [
    "MISSING",
    "LocsecError",
    "ProblemKind",
    "ValidationError",
    "os_reason",
    "require_finite",
]

#: Stands for the value of a required field that is absent.
MISSING = object()

#: What kind of problem a :class:`ValidationError` is: a bad ``"value"``, a setting that has
#: ``"no_effect"`` (another setting leaves it unread), or a ``"conflict"`` of two settings that
#: cannot both hold.
ProblemKind = Literal["value", "no_effect", "conflict"]
_KINDS = ("value", "no_effect", "conflict")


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
    others : sequence of ValidationError
        Further problems of the same input.
    kind : {"value", "no_effect", "conflict"}
        What kind of problem this is (:data:`ProblemKind`): a bad value (the default), a setting
        another setting leaves unread, or two settings that contradict each other. A sweep
        tells the idle settings of its points by it (never by the message's text).
    """

    def __init__(
        self,
        field: str,
        value: object,
        reason: str,
        others: Sequence[ValidationError] = (),
        kind: ProblemKind = "value",
    ) -> None:
        if kind not in _KINDS:
            raise ValueError(f"kind must be one of {_KINDS}, not {kind!r}")
        self.field = field
        self.value = value
        self.reason = reason
        self.kind: ProblemKind = kind
        #: Further problems of the same input (all of them are in the message, "; "-separated).
        self.others = tuple(others)
        super().__init__("; ".join(p.describe() for p in self.problems))

    @property
    def problems(self) -> tuple[ValidationError, ...]:
        """This problem and the :attr:`others`."""
        return (self, *self.others)

    def describe(self) -> str:
        """``"field = value: reason"`` of this problem alone."""
        if self.value is MISSING:
            return f"{self.field}: {self.reason}"
        return f"{self.field} = {_short_repr(self.value)}: {self.reason}"

    def prefixed(self, prefix: str) -> ValidationError:
        """The same problems with ``prefix`` (e.g. a file name and ``": "``) before the first."""
        return ValidationError(prefix + self.field, self.value, self.reason, self.others, self.kind)

    def renamed(self, field: str) -> ValidationError:
        """This problem alone (without :attr:`others`) under another ``field``, of the same kind."""
        return ValidationError(field, self.value, self.reason, kind=self.kind)

    @classmethod
    def collect(cls, problems: Sequence[ValidationError]) -> ValidationError:
        """One error that lists every problem of ``problems`` (at least one), each once.

        Two checks that meet the same bad value (e.g. a table's own check and a cross-check)
        would otherwise say it twice: a problem whose message is already listed is dropped.
        """
        flat: list[ValidationError] = []
        seen: set[str] = set()
        for p in (p for problem in problems for p in problem.problems):
            if p.describe() not in seen:
                seen.add(p.describe())
                flat.append(p)
        first = flat[0]
        return cls(first.field, first.value, first.reason, flat[1:], first.kind)


def _short_repr(value: object, limit: int = 80) -> str:
    try:
        text = _value_text(value.tolist() if isinstance(value, np.ndarray) else value)
    except ValueError:  # an integer too long to print (Python's 4300-digit limit)
        text = "(an integer of more than 4300 digits)"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _value_text(value: object) -> str:
    """``repr``, but booleans as the file writes them (``true``, ``false``)."""
    if isinstance(value, bool | np.bool_):
        return "true" if value else "false"
    if isinstance(value, list | tuple):
        inner = ", ".join(_value_text(v) for v in value[:20]) + (", ..." if len(value) > 20 else "")
        return f"[{inner}]" if isinstance(value, list) else f"({inner})"
    if isinstance(value, dict):
        items = list(value.items())[:20]
        return "{" + ", ".join(f"{k!r}: {_value_text(v)}" for k, v in items) + "}"
    return repr(value)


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


def os_reason(exc: OSError) -> str:
    """The operating system's reason for ``exc`` (``"No space left on device"``), for messages."""
    return exc.strerror or str(exc)
