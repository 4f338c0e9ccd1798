"""``--set FIELD=VALUE``: one scenario field from the command line, checked like the file.

``FIELD`` is a dotted scenario field (``network.sigma``, ``controller.options.horizon``), with
list elements by index (``safety.keep_out[0].radius``); ``VALUE`` is a TOML value (``2``,
``2.5``, ``"posterior"``, ``[1, 2]``, ``{objective = "posterior"}``), a bare word being read as a
string (``posterior``, ``mypackage.module:MyController``). An inline table sets the keys it names
and keeps the others of its table. The ``--set`` fields are applied to the file's settings as
written and validated once, as if the file said so (:func:`scenario_with_settings`): a
``--set`` can repair a bad file, and every problem is named by its source.
"""

from __future__ import annotations

import argparse
import copy
import json
import re
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from locsec.errors import ValidationError

if TYPE_CHECKING:
    from locsec.config.scenario import Scenario

__all__ = [
    "WATCHER_FIELDS",
    "apply_settings",
    "refuse_unwatched",
    "scenario_with_settings",
    "setting",
    "setting_leaves",
    "sweep_settings",
    "toml_inline",
]

#: A dotted field, each part a name with optional list indices: ``safety.keep_out[0].radius``.
_PART = r"[A-Za-z_][A-Za-z0-9_]*(\[\d{1,6}\])*"
_FIELD = re.compile(rf"{_PART}(\.{_PART})*")
#: A bare word read as a string when it is not TOML (no spaces, quotes, brackets or '=').
_WORD = re.compile(r"[^\s\"'\[\]{}=#,]+")


def setting(text: str) -> tuple[str, Any]:
    """The ``--set`` option type: ``FIELD=VALUE`` as ``(field, value)``."""
    field, sep, raw = text.partition("=")
    field = field.strip()
    if not sep or not field:
        raise argparse.ArgumentTypeError(
            f"--set {text[:60]!r}: give FIELD=VALUE, e.g. --set network.sigma=2"
        )
    if not _FIELD.fullmatch(field):
        raise argparse.ArgumentTypeError(
            f"--set {field[:60]!r}: not a dotted scenario field (e.g. network.sigma, "
            "safety.keep_out[0].radius)"
        )
    return field, toml_value(field, raw)


def toml_value(field: str, raw: str) -> Any:
    """``raw`` read as a TOML value; a bare word that is not TOML is the string itself."""
    import tomllib

    text = raw.strip()
    try:
        parsed = tomllib.loads(f"value = {text}")
    except ValueError as exc:  # TOMLDecodeError, or Python's limit on an integer's digits
        if isinstance(exc, tomllib.TOMLDecodeError) and _WORD.fullmatch(text):
            return text
        reason = str(exc).split(" (at ")[0].split(";")[0][:120]
        raise argparse.ArgumentTypeError(
            f"--set {field} = {raw[:60]!r}: not a TOML value ({reason}); quote a string: "
            f"--set '{field}=\"...\"'"
        ) from None
    if set(parsed) != {"value"}:  # e.g. a line break and another key in the value
        raise argparse.ArgumentTypeError(f"--set {field} = {raw[:60]!r}: give one TOML value")
    return parsed["value"]


def _parts(field: str) -> list[str | int]:
    """``"safety.keep_out[0].radius"`` as ``["safety", "keep_out", 0, "radius"]``."""
    out: list[str | int] = []
    for name in field.split("."):
        key, *indices = name.replace("]", "").split("[")
        out += [key, *(int(i) for i in indices)]
    return out


def _shown(parts: Sequence[str | int]) -> str:
    return "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in parts).lstrip(".")


def _merge(target: dict[str, Any], value: dict[str, Any]) -> None:
    """An inline table sets the keys it names (recursively), keeping the others."""
    for key, item in value.items():
        if isinstance(item, dict) and isinstance(target.get(key), dict):
            _merge(target[key], item)
        else:
            target[key] = copy.deepcopy(item)


def _assign(data: dict[str, Any], field: str, value: Any) -> str:
    """Set ``field`` in the scenario's data; returns its top-level table."""
    parts = _parts(field)
    node: Any = data
    for k, part in enumerate(parts[:-1]):
        if isinstance(part, int):
            if not isinstance(node, list):
                raise ValidationError(f"--set {field}", value, f"{_shown(parts[:k])} is not a list")
            if part >= len(node):
                raise ValidationError(
                    f"--set {field}",
                    value,
                    f"no such element: {_shown(parts[:k])} has {len(node)}",
                )
            node = node[part]
        else:
            if not isinstance(node, dict):
                raise ValidationError(
                    f"--set {field}", value, f"{_shown(parts[:k])} is not a table"
                )
            node = node.setdefault(part, {})
    leaf = parts[-1]
    if isinstance(leaf, int):
        if not isinstance(node, list) or leaf >= len(node):
            size = len(node) if isinstance(node, list) else 0
            raise ValidationError(
                f"--set {field}", value, f"no such element: {_shown(parts[:-1])} has {size}"
            )
        if isinstance(value, dict) and isinstance(node[leaf], dict):
            _merge(node[leaf], value)  # as for a table: the keys it names, the others kept
        else:
            node[leaf] = copy.deepcopy(value)
    elif not isinstance(node, dict):
        raise ValidationError(f"--set {field}", value, f"{_shown(parts[:-1])} is not a table")
    elif isinstance(value, dict) and isinstance(node.get(leaf), dict):
        _merge(node[leaf], value)
    else:
        node[leaf] = copy.deepcopy(value)
    return str(parts[0])


def apply_settings(scenario: Scenario, settings: Sequence[tuple[str, Any]] | None) -> Scenario:
    """The scenario with every ``--set`` applied (in order: a later one wins), validated once as
    the file is.

    Raises
    ------
    ValidationError
        A bad value or an unknown field, named (``--set network.sigma = -1: must be ...``).
    """
    if not settings:
        return scenario
    return _settled(scenario.data(), settings, {}, None)


def scenario_with_settings(
    path: str,
    settings: Sequence[tuple[str, Any]] | None,
    controller: str | None = None,
) -> tuple[Scenario, list[str]]:
    """The scenario file ``path`` (or ``"letter"``) with ``--controller`` and every ``--set``
    applied to its settings *as written*, validated once: ``--set`` can repair a bad file, and a
    file's problems and the command line's are named together, each by its source.

    Returns
    -------
    scenario : Scenario
    notes : list of str
        What the command line changed unseen (the file's ``controller.options``, which belong
        to the file's controller, dropped by another ``--controller``), for a warning.

    Raises
    ------
    ValidationError
        Every problem: the command line's as ``--set FIELD`` (or ``--controller``), the file's
        with its path.
    """
    from locsec.config.scenario import file_kind, load_scenario, read_scenario_data
    from locsec.config.schema import ControllerSpec
    from locsec.control.registry import check_controller_name

    if not settings and controller is None:
        return load_scenario(path), []
    data = read_scenario_data(path)
    if file_kind(data) == "sweep":  # before a --set network.* makes it look like a scenario
        return load_scenario(path), []  # raises: "is a sweep file ..."
    original = copy.deepcopy(data)
    sources: dict[str, str] = {}  # field -> the option that set it
    notes: list[str] = []
    problems: list[ValidationError] = []
    if controller is not None:
        try:
            check_controller_name(controller, "--controller")
        except ValidationError as exc:
            problems.append(exc)
        table = data.get("controller", {})
        if not problems and isinstance(table, dict):
            current = table.get("name", ControllerSpec.model_fields["name"].default)
            if controller != current:
                dropped = table.pop("options", None)
                data["controller"] = {**table, "name": controller}
                sources["controller.name"] = "--controller"
                if dropped:
                    notes.append(
                        f"{path}: controller.options = {toml_inline(dropped)} are its "
                        f"{current!r} controller's: --controller {controller} runs without "
                        "them (give its own with --set controller.options.NAME=VALUE)"
                    )
    scenario = _settled(data, settings or (), sources, str(path), problems, original)
    return scenario, notes


def toml_inline(value: Any) -> str:
    """``value`` as written in a TOML file (an inline table for a dict: ``{horizon = 3}``)."""
    import tomli_w

    if isinstance(value, dict):
        items = []
        for key, item in value.items():
            name = key if re.fullmatch(r"[A-Za-z0-9_-]+", str(key)) else json.dumps(str(key))
            items.append(f"{name} = {toml_inline(item)}")
        return "{" + ", ".join(items) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(toml_inline(v) for v in value) + "]"
    return tomli_w.dumps({"v": value}).strip().removeprefix("v = ")


def _settled(
    data: dict[str, Any],
    settings: Sequence[tuple[str, Any]],
    sources: dict[str, str],
    path: str | None,
    problems: Sequence[ValidationError] = (),
    original: dict[str, Any] | None = None,
) -> Scenario:
    """``data`` with ``settings`` assigned, validated once; every problem named by its source
    (a ``--set`` that cannot be assigned is one of them: the others are still checked).
    ``original``: the file's data, to tell a problem a ``--set`` caused in a field the file
    wrote (the file alone is valid) from the file's own."""
    from locsec.config.messages import by_source
    from locsec.config.scenario import Scenario, parse_scenario_data

    known = list(Scenario.model_fields)
    unassigned = list(problems)
    for field, value in settings:
        top = _parts(field)[0]
        if top not in known:
            unassigned.append(
                ValidationError(
                    f"--set {field}",
                    value,
                    f"{top!r} is not a scenario field; the tables and fields are: "
                    + ", ".join(known),
                )
            )
            continue
        try:
            _assign(data, field, value)
        except ValidationError as exc:
            unassigned.append(exc)
            continue
        for leaf in setting_leaves(field, value):  # an inline table sets the keys it names
            sources[leaf] = f"--set {leaf}"
    try:
        scenario = parse_scenario_data(data)
    except ValidationError as exc:
        caused = original is not None and _valid(original)
        named = by_source(
            exc, path, sources, caused_by=[f for f, _ in settings] if caused else None
        )
        raise ValidationError.collect([*unassigned, *named.problems]) from None
    if unassigned:
        raise ValidationError.collect(unassigned)
    return scenario


def setting_leaves(field: str, value: Any) -> list[str]:
    """The dotted fields an assignment sets: an inline table's keys, recursively."""
    if isinstance(value, dict) and value:
        return [
            leaf for key, item in value.items() for leaf in setting_leaves(f"{field}.{key}", item)
        ]
    return [field]


#: ``--set`` fields that only an adversary not knowing the input reads (a scenario file may
#: set them for ``compare``'s watchers), and the input knowledge of the adversaries that do.
#: (the knowledge is locsec.adversary.base.UNKNOWN_INPUT, not imported: the command line starts
#: light; tests/cli/test_unread_on_every_path.py checks the two agree)
WATCHER_FIELDS = {"adversary.unknown_input_std": ("none", "nominal")}


def refuse_unwatched(
    scenario: Scenario, settings: Sequence[tuple[str, Any]] | None, watchers: Sequence[str] = ()
) -> None:
    """Refuse a ``--set`` field of :data:`WATCHER_FIELDS` that none of the command's adversaries
    reads: the scenario's own and ``watchers`` (``compare --adversaries``; every other command
    has the scenario's one adversary). A file keeps such a field; the command line sets it for
    this command only (issue 24, item 5)."""
    knowledge = {scenario.adversary.input_knowledge, *watchers}
    for given, value in settings or ():
        for field in setting_leaves(given, value):
            readers = WATCHER_FIELDS.get(field)
            if readers is not None and not knowledge & set(readers):
                leaf = value
                for key in field[len(given) :].split(".")[1:]:  # an inline table's own value
                    leaf = leaf[key]
                raise ValidationError(
                    f"--set {field}",
                    leaf,
                    "has no effect: every adversary of this command knows the input "
                    f"(input_knowledge {', '.join(repr(k) for k in sorted(knowledge))}); it is "
                    f"read with {' or '.join(repr(r) for r in readers)} (adversary."
                    "input_knowledge, or compare --adversaries)",
                )


def _valid(data: dict[str, Any]) -> bool:
    """Whether ``data`` (a file's settings as written) validates on its own."""
    from locsec.config.scenario import parse_scenario_data

    try:
        parse_scenario_data(copy.deepcopy(data))
    except ValidationError:
        return False
    return True


def sweep_settings(settings: Sequence[tuple[str, Any]] | None) -> dict[str, Any]:
    """The ``--set`` of ``sweep`` as entries of its ``[set]`` table (dotted fields; an inline
    table as the dotted fields it names). List elements by index are not fields there."""
    for field, value in settings or ():
        if "[" in field:
            raise ValidationError(
                f"--set {field}",
                value,
                "sweep sets whole fields (its [set] table): give the whole list, e.g. "
                f"--set '{field.split('[')[0]}=[...]'",
            )
    from locsec.config.scenario import dotted_fields

    out: dict[str, Any] = {}
    for field, value in settings or ():  # in order: a later --set of a field replaces it
        out.update(dotted_fields({field: value}))
    return out
