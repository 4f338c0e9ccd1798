"""Strict, bounded field types of the scenario schema (:mod:`locsec.config.schema`).

A number is strict (a boolean or a string is not a number; an integer is a float) and bounded by
:data:`locsec.checks.BOUNDS`; the messages are pydantic custom errors that
:mod:`locsec.config.messages` turns into one :class:`~locsec.errors.ValidationError` per problem.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Annotated, Any

import numpy as np
from pydantic import BeforeValidator, Field
from pydantic_core import PydanticCustomError

from locsec.checks import BOUNDS

__all__ = [
    "Coord",
    "Finite",
    "FiniteNumber",
    "Gain",
    "Input",
    "Std",
    "Step",
    "Vec2",
    "bounded_integer",
    "bounded_number",
    "type_name",
]


def type_name(value: Any) -> str:
    """What ``value`` is, for a message (``"a boolean"``, ``"a string"``, ...)."""
    if isinstance(value, bool | np.bool_):
        return "a boolean"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list | tuple):
        return "a list"
    if isinstance(value, dict):
        return "a table"
    return type(value).__name__


def bounded_number(kind: str) -> Any:
    """A float field bounded by ``BOUNDS[kind]``, strict: an integer is accepted (TOML writes
    ``1`` for ``1.0``), a boolean or a string is not; NaN never, ``inf`` only where it means
    "no bound"."""
    bound = BOUNDS[kind]

    def check(value: Any) -> float:
        number = _strict_float(value)
        if not bound.contains(number):
            raise PydanticCustomError("value_error", f"must be {bound.describe()}")
        return number

    return Annotated[float, Field(allow_inf_nan=bound.inf_ok), BeforeValidator(check)]


def _strict_float(value: Any) -> float:
    if isinstance(value, bool | np.bool_) or not isinstance(
        value, int | float | np.integer | np.floating
    ):
        raise PydanticCustomError(
            "number_type", "must be a number, not {kind}", {"kind": type_name(value)}
        )
    try:
        number = float(value)
    except OverflowError:
        number = math.copysign(math.inf, value)
    if math.isnan(number):
        raise PydanticCustomError("value_error", "must be a number, not nan")
    return number


#: A finite number, strict, whose bound depends on another field (a node's parameters, bounded
#: by :data:`locsec.checks.NODE_BOUNDS` for the node's kind).
FiniteNumber = Annotated[float, Field(allow_inf_nan=False), BeforeValidator(_strict_float)]


def bounded_integer(kind: str) -> Any:
    """An integer field bounded by ``BOUNDS[kind]`` (no booleans, no floats, no strings)."""
    bound = BOUNDS[kind]

    def check(value: Any) -> int:
        if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
            raise PydanticCustomError(
                "integer_type", "must be an integer, not {kind}", {"kind": type_name(value)}
            )
        if not bound.contains(int(value)):  # (a numpy integer as an int: the same comparison)
            raise PydanticCustomError("value_error", f"must be an integer {bound.describe()}")
        return int(value)

    return Annotated[int, BeforeValidator(check)]


if TYPE_CHECKING:  # what a field holds (a type checker cannot evaluate the calls below)
    Coord = float
    Input = float
    Std = float
    Step = int
else:
    Coord = bounded_number("coordinate")
    Input = bounded_number("input")
    Std = bounded_number("std")
    Step = bounded_integer("step")
Finite = Annotated[float, Field(allow_inf_nan=False)]
Vec2 = tuple[Coord, Coord]


def strict_gain(value: Any) -> float:
    """A HO-CBF gain: a number in ``(0, 1]`` (strict: no booleans or strings)."""
    if isinstance(value, bool | np.bool_) or not isinstance(
        value, int | float | np.integer | np.floating
    ):
        raise PydanticCustomError(
            "number_type", "must be a number, not {kind}", {"kind": type_name(value)}
        )
    number = _strict_float(value)  # NaN: "must be a number, not nan", as every other number
    if not 0.0 < number <= 1.0:
        raise PydanticCustomError("value_error", "must be in (0, 1]")
    return number


Gain = Annotated[float, BeforeValidator(strict_gain)]
