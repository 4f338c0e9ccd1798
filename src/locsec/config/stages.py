"""Every stage of a scenario's checks runs, and a later stage skips only what an earlier one
could not read.

The checks come in stages: the tables' types and bounds (:mod:`locsec.config.schema`), then the
objects built from them (:mod:`locsec.config.build`), then the rules across fields
(:mod:`locsec.config.rules`, :mod:`locsec.config.settings`). A file with several mistakes gets
them all in one message: where the schema refuses a field, the field is taken out of the file
(:func:`readable_part`; a later stage sees its default) and called *unreadable*; a later check
then skips

- a problem of an unreadable field, or of a field inside one (its own stage said it already);
- every problem of a table whose ``kind`` or ``name`` is unreadable (what its other fields mean
  depends on it, e.g. ``nominal.kind``, ``controller.name``, ``network.node[j].kind``);
- a "read only when" refusal (:class:`~locsec.config.settings.Unread`) whose condition reads an
  unreadable field (the fields a condition reads are recorded while it runs);
- a check (:class:`Stage`) that reads an unreadable field, e.g. the start's first segment when
  the dynamics could not be read (a refused keep-out zone leaves the readable part alone, so the
  start is still checked against every other zone: :func:`readable_part`).

A field whose check fails in a stage is unreadable for the stages after it.
"""

from __future__ import annotations

import contextvars
import copy
import json
import re
from collections.abc import Callable, Collection, Iterable
from dataclasses import dataclass
from typing import Any

import pydantic
from pydantic import BaseModel

from locsec.config import build
from locsec.config.messages import error_path, path_text
from locsec.config.settings import SETTINGS, Facts, study_conditions
from locsec.errors import MISSING, ValidationError

__all__ = [
    "Stage",
    "as_written",
    "overlaps",
    "readable_part",
    "run_stages",
    "skipped",
    "unreadable",
    "zone_numbers",
]

#: Fields whose value gives the other fields of their table their meaning.
_SWITCHES = ("kind", "name")
_TOKEN = re.compile(r'"(?:[^"\\]|\\.)*"|\[[^\]]*\]|[^.\[]+')


def _tokens(path: str) -> list[str]:
    return _TOKEN.findall(path)


def overlaps(a: str, b: str) -> bool:
    """Whether field ``a`` is ``b``, inside it or holds it (``[*]`` matches any index)."""
    ta, tb = _tokens(a), _tokens(b)
    return all(x == y or "[*]" in (x, y) for x, y in zip(ta, tb, strict=False))


def skipped(field: str, unreadable: Iterable[str]) -> bool:
    """Whether a later stage's problem of ``field`` is left out: ``field`` overlaps an unreadable
    field, or lies in a table whose ``kind`` or ``name`` is unreadable."""
    for u in unreadable:
        if overlaps(field, u):
            return True
        tokens = _tokens(u)
        if (
            len(tokens) > 1
            and tokens[-1] in _SWITCHES
            and overlaps(field, "".join(_join(tokens[:-1])))
        ):
            return True
    return False


def _join(tokens: list[str]) -> list[str]:
    return [t if t.startswith("[") or k == 0 else "." + t for k, t in enumerate(tokens)]


# -- the schema stage: the readable part of a file ---------------------------------------------
def readable_part(
    data: dict[str, Any], errors: list[Any], validate: Callable[[Any], Any]
) -> tuple[Any, list[str]]:
    """The scenario of ``data`` without the fields the schema refused (``errors``, pydantic's),
    and those fields' paths; ``(None, paths)`` when a required table could not be read.

    A refused field is removed (its default applies); a refused field that is required, or an
    entry of a list, takes its table with it, up to the first key that can be removed; but a
    refused ``[[safety.keep_out]]`` zone goes alone (:func:`zone_numbers`: the file's numbers of
    the zones kept).
    """
    data = copy.deepcopy(data)
    removed: list[str] = []
    zones = _zone_entries(data)
    numbers = list(range(len(zones or ())))  # the file's numbers of the zones still in data
    for _ in range(8):  # each round removes at least one key; few files need more than two
        paths = [error_path(error, data) for error in errors]
        entries = {int(p[2]) for p in paths if _in_zone_entry(p, zones)}
        targets = [_removable(data, p) for p in paths if not _in_zone_entry(p, zones)]
        if any(target is None for target in targets):
            return None, removed
        for target in targets:  # (found before any is removed: two errors may share one)
            assert target is not None
            container = _walk(data, target[:-1])
            if isinstance(container, dict):
                container.pop(target[-1], None)
            if path_text(target) not in removed:
                removed.append(path_text(target))
        # A refused zone goes alone (the others are still checked under their own numbers,
        # build.ZONE_NUMBERS), last first so that the indices still to remove hold.
        for index in sorted(entries, reverse=True):
            assert zones is not None
            del zones[index]
            removed.append(f"safety.keep_out[{numbers.pop(index)}]")
        try:
            return validate(data), removed
        except pydantic.ValidationError as exc:
            errors = exc.errors()
        except ValidationError:
            return None, removed
    return None, removed


def _zone_entries(data: dict[str, Any]) -> list[Any] | None:
    """The ``[[safety.keep_out]]`` list of ``data`` (None where it is not a list)."""
    safety = data.get("safety")
    zones = safety.get("keep_out") if isinstance(safety, dict) else None
    return zones if isinstance(zones, list) else None


def _in_zone_entry(parts: list[str | int], zones: list[Any] | None) -> bool:
    """Whether an error's path lies in an entry of the zone list (a table of it, not the list
    itself)."""
    return (
        zones is not None
        and len(parts) > 2
        and parts[:2] == ["safety", "keep_out"]
        and isinstance(parts[2], int)
        and 0 <= parts[2] < len(zones)
    )


def zone_numbers(data: Any, removed: Collection[str]) -> tuple[int, ...] | None:
    """The file's numbers of the zones :func:`readable_part` kept (for
    :data:`locsec.config.build.ZONE_NUMBERS`); None where it removed none alone."""
    zones = _zone_entries(data) if isinstance(data, dict) else None
    if zones is None:
        return None
    numbers = tuple(k for k in range(len(zones)) if f"safety.keep_out[{k}]" not in removed)
    return None if len(numbers) == len(zones) else numbers


def _walk(data: Any, parts: list[str | int]) -> Any:
    for part in parts:
        data = data[part]
    return data


def _removable(data: Any, parts: list[str | int]) -> list[str | int] | None:
    """The deepest key of ``parts`` present in a table (not a top-level required table)."""
    for end in range(len(parts), 0, -1):
        key = parts[end - 1]
        try:
            container = _walk(data, parts[: end - 1])
        except (KeyError, IndexError, TypeError):
            continue
        if isinstance(key, str) and isinstance(container, dict) and key in container:
            if end == 1 and key == "network":  # the one required table: nothing to check
                return None
            return list(parts[:end])
    return None


# -- the later stages -----------------------------------------------------------------------
@dataclass(frozen=True)
class Stage:
    """One later check: ``run(scenario, facts, built)`` returns its problems, and it is skipped
    where a field of ``reads`` is unreadable (``built``: the objects of the stages before)."""

    reads: tuple[str, ...]
    run: Callable[[Any, Facts, dict[str, Any]], list[ValidationError]]
    needs: tuple[str, ...] = ()


#: The fields the stages before the running one could not read (:func:`unreadable`).
_GONE: contextvars.ContextVar[tuple[str, ...]] = contextvars.ContextVar("gone", default=())


def unreadable(field: str) -> bool:
    """Whether ``field`` could not be read by the stages before the running one (a check that
    does not need a field may still run without it, e.g. a start's first segment with the
    margin 0 where the margin was refused)."""
    return any(overlaps(field, u) for u in _GONE.get())


def run_stages(
    scenario: Any, stages: Iterable[Stage], facts: Facts, unreadable: Collection[str] = ()
) -> list[ValidationError]:
    """Every problem of ``stages`` in order, without the ones :func:`skipped` leaves out; the
    fields of a stage's problems are unreadable for the stages after it."""
    gone = list(unreadable)
    built: dict[str, Any] = {}
    found: list[ValidationError] = []
    for stage in stages:
        if any(overlaps(r, u) for r in stage.reads for u in gone):
            continue
        if any(built.get(name) is None for name in stage.needs):
            continue
        token = _GONE.set(tuple(gone))
        try:
            problems = stage.run(scenario, facts, built)
        finally:
            _GONE.reset(token)
        kept = [
            p
            for problem in problems
            for p in problem.problems
            if not skipped(p.field, gone) and not _condition_unreadable(p, facts, gone)
        ]
        found += kept
        gone += [p.field for p in kept]
    return found


def _condition_unreadable(problem: ValidationError, facts: Facts, gone: list[str]) -> bool:
    """Whether ``problem`` is a "read only when" refusal whose condition reads a field of
    ``gone`` (the fields are recorded while the condition runs)."""
    setting = SETTINGS.get(problem.field)
    if setting is None or setting.unread is None or problem.kind != "no_effect":
        return False
    log: set[str] = set()
    recorded = _RecordingFacts(_Recorder(facts.scenario, "", log), facts.uncertain_nodes, log)
    setting.unread.read(recorded)  # type: ignore[arg-type]  # a Facts look-alike that records
    return any(overlaps(r, u) for r in log for u in gone)


class _Recorder:
    """A scenario (or one of its tables) that records the dotted path of every field read."""

    def __init__(self, obj: Any, path: str, log: set[str]) -> None:
        self._obj, self._path, self._log = obj, path, log

    def __getattr__(self, name: str) -> Any:
        value = getattr(self._obj, name)
        path = f"{self._path}.{name}" if self._path else name
        if isinstance(value, BaseModel):
            return _Recorder(value, path, self._log)
        self._log.add(path if not callable(value) else self._path or "network")
        return value


class _RecordingFacts:
    def __init__(self, scenario: _Recorder, uncertain: bool, log: set[str]) -> None:
        self.scenario, self._uncertain, self._log = scenario, uncertain, log

    @property
    def uncertain_nodes(self) -> bool:
        self._log.update(UNCERTAINTY_FIELDS)
        return self._uncertain


#: The fields that make the nodes uncertain (the letter's footnote 1).
UNCERTAINTY_FIELDS = (
    "network.position_std",
    "network.node[*].position_std",
    "network.node[*].candidates",
)


def as_written(problems: Iterable[ValidationError], data: Any) -> list[ValidationError]:
    """``problems`` with each value as the file wrote it (``start = [4, 0, 0]``, not the
    validated ``[4.0, 0.0, 0.0]``; ``q = -4``, not the matrix it stands for), where the
    problem's field is a path of ``data``."""
    out = []
    for problem in (p for group in problems for p in group.problems):
        found, value = _lookup(data, problem.field)
        if found and problem.value is not MISSING and value is not problem.value:
            problem = ValidationError(problem.field, value, problem.reason, kind=problem.kind)
        # Each problem alone: its group's others are listed in turn (kept, they were said twice).
        out.append(problem.renamed(problem.field))
    return out


def _lookup(data: Any, path: str) -> tuple[bool, Any]:
    node = data
    for token in _tokens(path):
        if token.startswith("["):
            index = token[1:-1]
            if not (index.isdigit() and isinstance(node, list) and int(index) < len(node)):
                return False, None
            node = node[int(index)]
            continue
        key = json.loads(token) if token.startswith('"') else token
        if not isinstance(node, dict) or key not in node:
            return False, None
        node = node[key]
    return True, node


def unread_study_fields(tables: dict[str, dict[str, Any]], points: list[Any]) -> None:
    """Refuse a study's field (a sweep's ``[grid]`` or ``[set]``) that no point reads, whatever
    its values, by its declared "read only when" conditions
    (:func:`locsec.config.settings.study_conditions`): a grid over ``safety.margin`` without a
    zone would run the same point again and again. ``tables``: each table's name and fields;
    ``points``: the study's scenarios."""
    facts = [Facts(p, build.declares_uncertainty(p.network)) for p in points]
    for table, fields in tables.items():
        for key, value in fields.items():
            for condition in study_conditions(key):
                if facts and not any(condition.read(f) for f in facts):
                    raise ValidationError(
                        f"{table}.{key}",
                        value,
                        condition.reason_for(facts[0]) + " at every point",
                        kind="no_effect",
                    )
