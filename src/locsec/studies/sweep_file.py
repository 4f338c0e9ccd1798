"""A sweep file: its base scenario, its grid and its ``[set]``, resolved into every point's
scenario before anything runs (:mod:`locsec.studies.sweep` runs them).

A point is the base scenario with ``[set]`` and one combination of the grid's values applied as
dotted fields (a table in ``[set]`` sets the fields it names, as ``--set`` does). Every problem
of ``[set]`` and of the grid's values is named at once, by its source (``set:`` for the file's
``[set]``, ``--set`` for the command line's), before the Cartesian product is built.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pydantic
from pydantic import BaseModel, ConfigDict, Field

from locsec import checks, memory
from locsec.config.files import check_input_path, parse_toml, read_input_file
from locsec.config.messages import by_source
from locsec.config.scenario import (
    Scenario,
    collect_idle_settings,
    dotted_fields,
    file_kind,
    letter_scenario,
    load_scenario,
    load_scenario_with,
)
from locsec.config.stages import unread_study_fields
from locsec.errors import LocsecError, ValidationError
from locsec.studies import estimate
from locsec.version import __version__

__all__ = ["Sweep", "SweepSpec", "build_sweep", "load_sweep"]


class SweepSpec(BaseModel):
    """The sweep file: a base scenario, a grid of dotted fields, fields fixed for all points.

    Parameters
    ----------
    scenario : str
        The base scenario: ``"letter"`` (built in) or a scenario file, relative to the sweep file.
    grid : table of dotted field = list of values
        The points are the Cartesian product of the lists, e.g. ``"controller.alpha" = [1.0, 2.0]``.
    set : table of dotted field = value
        Fields fixed for every point, applied to the base scenario before the grid, e.g.
        ``"monte_carlo.runs" = 50``; a table sets only the fields it names (as ``--set``).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    scenario: str = "letter"
    grid: dict[str, list[Any]] = Field(default_factory=dict)
    set: dict[str, Any] = Field(default_factory=dict)


@dataclass(frozen=True)
class Sweep:
    """A validated sweep: the base scenario and every point's resolved scenario."""

    spec: SweepSpec
    base: Scenario
    points: tuple[Scenario, ...]
    values: tuple[dict[str, Any], ...]

    @property
    def fingerprint(self) -> str:
        """Hash of everything that determines the results (the points and the locsec version)."""
        text = json.dumps([p.model_dump(mode="json") for p in self.points], sort_keys=True)
        return hashlib.sha256(f"{__version__}\n{text}".encode()).hexdigest()[:16]


def _grid_points(grid: dict[str, list[Any]]) -> Iterator[dict[str, Any]]:
    keys = list(grid)
    for combo in itertools.product(*(grid[k] for k in keys)):
        yield dict(zip(keys, combo, strict=True))


def build_sweep(spec: SweepSpec, base_dir: Path | None = None) -> Sweep:
    """Resolve and validate every point of a sweep (before anything runs)."""
    spec = spec.model_copy(update={"set": dotted_fields(spec.set, "set.")})  # as --set's fields
    for key, values in spec.grid.items():
        if not isinstance(values, list) or not values:
            raise ValidationError(f"grid.{key}", values, "must be a non-empty list of values")
    for key in spec.grid:  # a field both fixed and swept: the grid would override it unseen
        for fixed in spec.set:
            if key == fixed or key.startswith(fixed + ".") or fixed.startswith(key + "."):
                raise ValidationError(
                    f"set.{fixed}",
                    spec.set[fixed],
                    f"is also swept (grid.{key}): give a field in [set] or in [grid], not both",
                )
    # Count the points from the grid sizes before building any (checks.MAX_SWEEP_POINTS).
    n_points = checks.count_points([len(v) for v in spec.grid.values()])
    if n_points > checks.MAX_SWEEP_POINTS:
        raise ValidationError(
            "grid",
            " x ".join(str(len(v)) for v in spec.grid.values()),
            f"makes {n_points} points, more than the limit of {checks.MAX_SWEEP_POINTS}",
        )
    memory.check_memory(estimate.estimate_sweep_points(n_points))
    if spec.scenario == "letter":
        base = letter_scenario()
    else:
        path = Path(spec.scenario)
        path = path if path.is_absolute() or base_dir is None else base_dir / path
        try:
            base = load_scenario(path)
        except ValidationError as exc:
            base = _repaired_base(path, spec, exc)
    # Every problem of [set] and of the grid's values at once (as a scenario file's): the grid
    # values are checked on the base scenario when [set] cannot be applied.
    problems: list[ValidationError] = []
    per_point: dict[str, Any] = {}  # [set] where it holds only with the grid's values
    try:
        with collect_idle_settings():  # [set] alone: its fields may be read only with the grid
            base = base.with_updates(dict(spec.set))
    except ValidationError as exc:
        try:  # e.g. a start that only the swept controller.d_max can keep out of a zone
            with collect_idle_settings():
                base.with_updates({**spec.set, **next(_grid_points(spec.grid))})
            per_point = dict(spec.set)
        except ValidationError:
            problems += [p.renamed(f"set: {p.field}") for p in exc.problems]
    # Each grid value alone, cheaply (its field's type and bounds), before the product is built:
    # a bad last value of a long list is found at once, not after every point is built.
    for key, grid_values in spec.grid.items():
        for i, value in enumerate(grid_values):
            try:
                base.check_field(key, value)
            except ValidationError as exc:
                problems += [p.renamed(f"grid.{key}[{i}]: {p.field}") for p in exc.problems]
    if problems:
        raise ValidationError.collect(problems)
    points, values, idle = [], [], []
    for k, update in enumerate(_grid_points(spec.grid)):
        try:
            with collect_idle_settings() as found:
                points.append(base.with_updates({**per_point, **update}))
        except ValidationError as exc:
            raise ValidationError(f"grid point {k}: {exc.field}", exc.value, exc.reason) from None
        values.append(update)
        idle.append({p.field: p for p in found})
    # A setting idle at some points is read at others (a crossed grid); idle at every one, it
    # is a setting the sweep ignores: refused, as a scenario file refuses it.
    never_read = set.intersection(*(set(d) for d in idle)) if idle else set()
    if never_read:
        first = idle[0][sorted(never_read)[0]]
        value = spec.set.get(first.field, first.value)  # as written (2, not the model's 2.0)
        raise ValidationError(f"every grid point: {first.field}", value, first.reason)
    unread_study_fields({"grid": spec.grid, "set": spec.set}, points)
    # The largest point (nominal and the point's controller), before anything runs.
    if points:
        biggest = max(
            (
                estimate.estimate_rollouts(
                    2,
                    p.monte_carlo.runs,
                    p.steps,
                    p.adversary.particles,
                    len(p.network.nodes),
                    workers=1,
                    what=f"grid point {k}",
                )
                for k, p in enumerate(points)
            ),
            key=lambda e: e.memory,
        )
        memory.check_memory(biggest)
    return Sweep(spec, base, tuple(points), tuple(values))


def _repaired_base(path: Path, spec: SweepSpec, error: ValidationError) -> Any:
    """The scenario file that did not validate (``error``), repaired by ``[set]`` and, where
    that is not enough, by one of the grid's first points too: a field every point sets is not
    the file's problem (applied as if written; each point then sets its own values). Otherwise
    ``[set]``'s problems with the file's (or the file's alone, without ``[set]``)."""
    tries = [dict(spec.set)] if spec.set else []
    # a few points, in order: a bad value of the grid's own is named by the grid's checks
    tries += [{**spec.set, **point} for point in itertools.islice(_grid_points(spec.grid), 8)]
    if not tries:
        raise error
    failed = error
    for k, updates in enumerate(tries):
        try:
            with collect_idle_settings():
                return load_scenario_with(path, updates, "set: ")
        except ValidationError as exc:
            if k == 0:
                failed = exc if spec.set else error
    raise failed


def load_sweep(path: str | Path, settings: dict[str, Any] | None = None) -> Sweep:
    """Read and validate a sweep file; ``settings``: dotted fields added to its ``[set]`` (the
    command's ``--set`` and ``--runs``), replacing the file's own."""
    check_input_path(path, "sweep")
    if settings is not None and not isinstance(settings, dict):
        raise ValidationError("settings", settings, "must be a dict of dotted fields (or None)")
    path = Path(path)
    try:  # a regular file of at most 1 MiB, TOML nested at most 32 levels (locsec.studies.estimate)
        data = parse_toml(read_input_file(path, "sweep"))
    except ValidationError as exc:
        raise exc.prefixed(f"{path}: ") from None
    if file_kind(data) == "scenario":
        raise LocsecError(
            f"{path}: is a scenario file (it has [network]), not a sweep file; run it with "
            "`locsec run`"
        )
    try:
        spec = SweepSpec.model_validate(data)
    except pydantic.ValidationError as exc:
        err = exc.errors()[0]
        field = ".".join(str(p) for p in err["loc"]) or "(file)"
        raise ValidationError(f"{path}: {field}", err.get("input"), err["msg"].lower()) from None
    try:
        fields = {**dotted_fields(spec.set, "set."), **(settings or {})}
        return build_sweep(spec.model_copy(update={"set": fields}), path.parent)
    except ValidationError as exc:  # every problem, the file named once, the command line's apart
        given = {f"{s}{f}": f"--set {f}" for f in settings or {} for s in ("set: ", "set.")}
        raise by_source(exc, str(path), given) from None
    except LocsecError as exc:  # the scenario file it names (too big, missing, unreadable)
        text = str(exc)
        raise LocsecError(text if text.startswith(f"{path}: ") else f"{path}: {text}") from None
