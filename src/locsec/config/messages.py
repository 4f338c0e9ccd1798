"""pydantic's errors as locsec's: one :class:`~locsec.errors.ValidationError` naming every
problem's field (its path in the file, e.g. ``network.sigma[1]`` or ``network."d max"``) and value.

Also the wording of a controller's complaint about its options (``controller.options.KEY``) and
the prefix of a table's name on the problems of the objects built from it.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from typing import Any

import pydantic

from locsec.config.schema import controller_option_types
from locsec.errors import MISSING, ValidationError

__all__ = [
    "by_source",
    "check_options",
    "check_value",
    "error_path",
    "field_prefix",
    "format_errors",
    "key_text",
    "option_error",
    "option_names",
    "path_text",
]


_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")

#: What a value of a type mismatch should have been, by pydantic error type.
_EXPECTED = {
    "float_type": "a number",
    "number_type": "a number",
    "int_type": "an integer",
    "integer_type": "an integer",
    "list_type": "a list",
    "tuple_type": "a list",
    "string_type": "a string",
    "dict_type": "a table",
    "model_type": "a table",
    "model_attributes_type": "a table",
    "bool_type": "true or false",
}


def key_text(key: str) -> str:
    """A key as TOML writes it: bare when it can be, else quoted (``"d max"``)."""
    return key if _BARE_KEY.fullmatch(key) else json.dumps(key, ensure_ascii=False)


def path_text(parts: Sequence[str | int]) -> str:
    out = ""
    for part in parts:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + key_text(part)
    return out or "(file)"


def _real_path(loc: tuple[Any, ...], data: Any, missing: bool = False) -> list[str | int]:
    """The keys and indices of ``loc`` that exist in the input ``data`` (union member tags,
    which pydantic inserts in ``loc``, are dropped; a missing key is kept as the last part)."""
    parts: list[str | int] = []
    node = data
    for k, part in enumerate(loc):
        if isinstance(part, int) and isinstance(node, list | tuple) and 0 <= part < len(node):
            parts.append(part)
            node = node[part]
        elif isinstance(part, str) and isinstance(node, dict) and part in node:
            parts.append(part)
            node = node[part]
        elif isinstance(part, str) and missing and k == len(loc) - 1:
            parts.append(part)  # a missing field
            node = None
        elif isinstance(part, int):
            parts.append(part)
            node = None
    return parts


def error_path(error: Any, data: Any) -> list[str | int]:
    """The keys and indices in ``data`` of one of pydantic's ``error`` (a missing key last)."""
    return _real_path(tuple(error["loc"]), data, error["type"] == "missing")


def _is_type_error(error: Any) -> bool:
    return error["type"] in _EXPECTED or error["type"] in ("none_required", "literal_error")


def _reason(error: Any, parts: Sequence[str | int]) -> str:
    kind, msg = error["type"], str(error["msg"])
    if kind == "missing":
        return "is missing (a required field)"
    if kind == "extra_forbidden":
        table = path_text(parts[:-1])
        where = "at the top level" if not parts[:-1] else f"of [{table}]"
        reason = f"is not a known field {where}"
        key = parts[-1] if parts else ""
        if parts[:-1] == ["controller"] and key in option_names():
            reason += (
                f"; {key!r} is a controller option: write it in controller.options "
                f"(options = {{{key} = ...}})"
            )
        return reason
    if kind == "finite_number":
        return "must be a finite number"
    if kind in ("too_short", "too_long"):
        ctx = error.get("ctx") or {}
        size = ctx.get("max_length") if kind == "too_long" else ctx.get("min_length")
        if size is None:
            return msg.lower()
        bound = "at most" if kind == "too_long" else "at least"
        return f"must have {bound} {size} {'entry' if size == 1 else 'entries'}"
    msg = msg.removeprefix("Value error, ")
    msg = msg.replace("Input should be", "must be")
    return msg[:1].lower() + msg[1:]


def format_errors(
    errors: Sequence[Any], data: Any, prefix: tuple[Any, ...] = ()
) -> list[ValidationError]:
    """pydantic's errors as one :class:`ValidationError` per problem, in file order.

    A union (e.g. a number or a list of numbers) reports one error per member; where a member
    accepted the type and found a bad value, its error is the problem, and the type mismatches
    of the other members are dropped; where every member rejected the type, one problem says
    what the value should have been.
    """
    items = []
    for error in errors:
        parts = [*prefix, *_real_path(tuple(error["loc"]), data, error["type"] == "missing")]
        items.append((parts, error))
    kept = [
        (parts, error)
        for parts, error in items
        if not _is_type_error(error)
        or not any(
            not _is_type_error(other) and other_parts[: len(parts)] == parts
            for other_parts, other in items
        )
    ]
    problems: list[ValidationError] = []
    seen: dict[str, int] = {}
    for parts, error in kept:
        path = path_text(parts)
        value = MISSING if error["type"] == "missing" else error.get("input")
        if _is_type_error(error) and path in seen:
            k = seen[path]
            first = problems[k]
            expected = _EXPECTED.get(error["type"])
            if expected and expected not in first.reason:
                head, _, tail = first.reason.partition(", not ")
                reason = f"{head} or {expected}" + (f", not {tail}" if tail else "")
                problems[k] = ValidationError(first.field, first.value, reason)
            continue
        if path in seen:
            continue
        reason = _reason(error, parts)
        if _is_type_error(error) and error["type"] in _EXPECTED and "must be" not in reason:
            reason = f"must be {_EXPECTED[error['type']]}"
        seen[path] = len(problems)
        problems.append(ValidationError(path, value, reason))
    return problems


def option_names() -> frozenset[str]:
    """Every option some controller accepts (for the hint on a misplaced option)."""
    import dataclasses

    from locsec.control.optimal import OptimalController
    from locsec.control.taylor import TaylorController

    names = set(controller_option_types())
    for cls in (OptimalController, TaylorController):
        if dataclasses.is_dataclass(cls):
            names |= {f.name for f in dataclasses.fields(cls)}
    return frozenset(names - {"settings", "name"})


def check_value(kind: Any, value: Any, loc: tuple[Any, ...]) -> Any:
    """Validate one value against a field type; raise the formatted :class:`ValidationError`."""
    try:
        return pydantic.TypeAdapter(kind).validate_python(value)
    except pydantic.ValidationError as exc:
        problems = format_errors(exc.errors(), value, loc)
        raise ValidationError.collect(problems) from None


def check_options(name: str, options: dict[str, Any]) -> None:
    """Check the known controller options strictly and within bounds (path ``options.KEY``)."""
    types = controller_option_types()
    problems = []
    for key, value in options.items():
        if key in types:
            try:
                check_value(types[key], value, ("options", key))
            except ValidationError as exc:
                problems.append(exc)
    if problems:
        raise ValidationError.collect(problems)


def option_error(exc: ValidationError, name: str, options: dict[str, Any]) -> ValidationError:
    """A controller's complaint about its options, with the path ``options.KEY``."""
    if exc.field == "options":  # unknown keyword (a TypeError of the controller's constructor)
        match = re.search(r"unexpected keyword argument '([^']+)'", exc.reason)
        if match:
            key = match.group(1)
            return ValidationError(
                f"options.{key_text(key)}",
                options.get(key),
                f"is not an option of the {name!r} controller",
            )
        return exc
    head = exc.field.split("[", 1)[0]
    if head in options:
        return ValidationError(f"options.{exc.field}", exc.value, exc.reason, exc.others, exc.kind)
    return exc


class field_prefix:
    """Context manager: prefix the field of a :class:`ValidationError` with a table name."""

    def __init__(self, prefix: str) -> None:
        self.prefix = prefix

    def __enter__(self) -> None:
        return None

    def __exit__(self, exc_type: Any, exc: BaseException | None, tb: Any) -> None:
        if isinstance(exc, ValidationError):
            head = self.prefix + "."
            fixed = [
                p if p.field.startswith(head) else p.renamed(head + p.field) for p in exc.problems
            ]
            if any(a is not b for a, b in zip(fixed, exc.problems, strict=True)):
                raise ValidationError.collect(fixed) from None


def by_source(
    exc: ValidationError,
    path: str | None,
    sources: dict[str, str],
    caused_by: Sequence[str] | None = None,
) -> ValidationError:
    """``exc``'s problems named by where they come from: a field a change set (the command
    line's ``--set``, a sweep's ``[set]``; ``sources``: field -> label) or a part of it by the
    change's label, the others as the file's, its ``path`` named once. ``caused_by``: the
    changes, when the file alone is valid (its problems are then theirs: a conflict or an unread
    setting they made), named beside the path."""

    def source(field: str) -> str | None:
        for set_field, label in sources.items():
            if field == set_field or field.startswith((set_field + ".", set_field + "[")):
                return label + field[len(set_field) :]
        return None

    mine, theirs = [], []
    for p in exc.problems:
        label = source(p.field)
        if label is None:
            theirs.append(p)
        else:
            mine.append(p.renamed(label))
    if theirs and path is not None:
        after = f" with --set {', --set '.join(caused_by)}" if caused_by else ""
        theirs[0] = theirs[0].renamed(f"{path}{after}: {theirs[0].field}")
    return ValidationError.collect(mine + theirs)
