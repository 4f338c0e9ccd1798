"""The types of the command's options: bounded integers, number lists, names, memory and the
Dask scheduler, each checked as argparse reads it (a bad value: one line naming the option)."""

from __future__ import annotations

import argparse
import math
import os
import re
from collections.abc import Callable, Sequence
from typing import Any

from locsec.cli.overrides import setting

__all__ = [
    "alphas",
    "arrive_within",
    "bounded_int",
    "choices",
    "controller_names",
    "d_maxes",
    "declared_adversaries",
    "declared_objectives",
    "declared_targets",
    "deviations",
    "horizon_alphas",
    "horizons",
    "int_in",
    "kernels_missing",
    "memory_gib",
    "number_list",
    "offered",
    "one_alpha",
    "one_number",
    "positive_int",
    "posterior_alphas",
    "scheduler",
    "seed",
    "setting",
    "setting_choice",
]


def bounded_int(name: str, kind: str) -> Any:
    """An option type: an integer within ``checks.BOUNDS[kind]`` (no floats, no 10**400)."""

    def parse(text: str) -> int:
        from locsec.checks import BOUNDS

        bound = BOUNDS[kind]
        cleaned = text.strip().replace("_", "")
        if not re.fullmatch(r"[+-]?\d{1,30}", cleaned):
            raise argparse.ArgumentTypeError(
                f"--{name} = {text[:40]!r}: must be an integer {bound.describe()}"
            )
        value = int(cleaned)
        if not bound.contains(value):
            raise argparse.ArgumentTypeError(f"--{name} = {value}: must be {bound.describe()}")
        return value

    return parse


def positive_int(name: str) -> Any:
    kinds = {"runs": "runs", "particles": "particles", "workers": "workers"}
    return bounded_int(name, kinds.get(name, "iterations"))


seed = bounded_int("seed", "seed")


def number_list(name: str, kind: str, integer: bool = False) -> Any:
    """An option type: comma-separated numbers, each within ``checks.BOUNDS[kind]``."""

    def parse(text: str) -> list[Any]:
        from locsec.checks import BOUNDS

        bound = BOUNDS[kind]
        parts = text.split(",")
        if len(parts) > 1000:
            raise argparse.ArgumentTypeError(f"--{name}: at most 1000 values, not {len(parts)}")
        values: list[Any] = []
        for k, part in enumerate(parts):
            word = part.strip()
            try:
                value: float = int(word) if integer else float(word)
            except ValueError:
                what = "an integer" if integer else "a number"
                raise argparse.ArgumentTypeError(
                    f"--{name}[{k}] = {part[:40]!r}: not {what}"
                ) from None
            if math.isnan(value) or not bound.contains(value):
                raise argparse.ArgumentTypeError(
                    f"--{name}[{k}] = {part[:40]!r}: must be {bound.describe()}"
                )
            if value in values:  # a second row or point identical to the first
                raise argparse.ArgumentTypeError(
                    f"--{name}[{k}] = {part[:40]!r}: is given twice (also --{name}"
                    f"[{values.index(value)}]); give each value once"
                )
            values.append(value)
        return values

    return parse


alphas = number_list("alphas", "alpha")
horizon_alphas = number_list("horizon-alphas", "alpha")
horizons = number_list("horizons", "iterations", integer=True)
posterior_alphas = number_list("posterior-alphas", "alpha")
deviations = number_list("deviations", "deviation")


def one_number(name: str, kind: str) -> Any:
    """An option type: one number within ``checks.BOUNDS[kind]``."""

    def parse(text: str) -> float:
        from locsec.checks import BOUNDS

        bound = BOUNDS[kind]
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"--{name} = {text[:40]!r}: not a number") from None
        if math.isnan(value) or not bound.contains(value):
            raise argparse.ArgumentTypeError(
                f"--{name} = {text[:40]!r}: must be {bound.describe()}"
            )
        return value

    return parse


arrive_within = one_number("arrive-within", "deviation")


def choices(option: str, known: Sequence[str] | Callable[[], Sequence[str]]) -> Any:
    """An option type: comma-separated names, each one of ``known`` (or of ``known()``: the
    declaration, read when the option is given, so that a list declared in a module that is slow
    to import is not written a second time here)."""

    def parse(text: str) -> list[str]:
        nonlocal known
        if callable(known):
            known = tuple(known())
        names = [part.strip() for part in text.split(",")]
        for k, name in enumerate(names):
            if name not in known:
                raise argparse.ArgumentTypeError(
                    f"--{option}[{k}] = {name[:40]!r}: must be one of {', '.join(known)}"
                )
        return _once(option, names)

    return parse


def d_maxes(text: str) -> list[float]:
    values = number_list("horizon-d-max", "d_max")(text)
    for k, value in enumerate(values):
        if value <= 0:
            raise argparse.ArgumentTypeError(f"--horizon-d-max[{k}] = {value!r}: must be > 0")
    return values


def one_alpha(text: str) -> float:
    """``--alpha A``: one number within ``checks.BOUNDS["alpha"]``."""
    from locsec.checks import BOUNDS

    bound = BOUNDS["alpha"]
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--alpha = {text[:40]!r}: not a number") from None
    if math.isnan(value) or not bound.contains(value):
        raise argparse.ArgumentTypeError(f"--alpha = {text[:40]!r}: must be {bound.describe()}")
    return value


def int_in(name: str, low: int, high: int, bound: str | None = None) -> Any:
    """An option type: an integer in ``[low, high]`` (``bound``: how the message states the
    range, where the real upper end depends on the scenario and is checked with it)."""

    def parse(text: str) -> int:
        cleaned = text.strip().replace("_", "")
        if not re.fullmatch(r"[+-]?\d{1,30}", cleaned) or not low <= int(cleaned) <= high:
            raise argparse.ArgumentTypeError(
                f"--{name} = {text[:40]!r}: must be an integer in {bound or f'[{low}, {high}]'}"
            )
        return int(cleaned)

    return parse


def controller_names(text: str) -> list[str]:
    names = [part.strip() for part in text.split(",")]
    if not any(names):
        raise argparse.ArgumentTypeError("--controllers: give at least one name")
    for k, name in enumerate(names):
        if not name:
            raise argparse.ArgumentTypeError(f"--controllers[{k}]: an empty name")
    return _once("controllers", names)


def _once(option: str, names: list[str]) -> list[str]:
    """``names`` if each is given once (a second is a second identical row), else refused."""
    for k, name in enumerate(names):
        if name in names[:k]:
            raise argparse.ArgumentTypeError(
                f"--{option}[{k}] = {name[:40]!r}: is given twice (also --{option}"
                f"[{names.index(name)}]); give each once"
            )
    return names


def memory_gib(text: str) -> float:
    """``--max-memory GIB``: a positive number of GiB."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--max-memory = {text[:40]!r}: must be a number of GiB"
        ) from None
    if not 0 < value <= 2**20:
        raise argparse.ArgumentTypeError(f"--max-memory = {text[:40]!r}: must be in (0, 1048576]")
    return value


_HOST = re.compile(
    r"(?:[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?(?:\.[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}"
    r"[A-Za-z0-9])?)*|\[[0-9A-Fa-f:.]+\])"
)


def scheduler(text: str) -> str:
    """``--scheduler``: ``local``, ``[tcp|tls|ws|wss]://host:port``, ``host:port``, or an
    existing scheduler file (JSON) -- checked before anything connects."""
    if text == "local":
        return text
    if os.path.isfile(text):
        _scheduler_file(text)
        return text
    match = re.fullmatch(r"(?:(tcp|tls|ws|wss)://)?(.+):(\d{1,5})/?", text)
    if match and _HOST.fullmatch(match.group(2)) and 1 <= int(match.group(3)) <= 65535:
        return text
    raise argparse.ArgumentTypeError(
        f"--scheduler = {text[:80]!r}: must be 'local', host:port, tcp://host:port "
        "(port 1-65535) or an existing scheduler file"
    )


def _scheduler_file(path: str) -> None:
    """A Dask scheduler file: JSON (at most 1 MiB) whose ``address`` is a string."""
    import json

    bad = f"--scheduler = {path[:80]!r}: not a Dask scheduler file"
    try:
        with open(path, "rb") as fh:
            data = json.loads(fh.read(1 << 20).decode("utf-8"))
    except OSError as exc:
        raise argparse.ArgumentTypeError(f"{bad} (cannot read it: {exc.strerror or exc})") from None
    except (ValueError, UnicodeDecodeError, RecursionError):
        raise argparse.ArgumentTypeError(f"{bad} (not JSON)") from None
    address = data.get("address") if isinstance(data, dict) else None
    if not isinstance(address, str) or not address.strip():
        raise argparse.ArgumentTypeError(f'{bad} (no "address" string in it)')


def offered(path: str, missing: dict[str, str] | None = None) -> tuple[str, ...]:
    """The choices an option offers for the scenario setting ``path``: its declaration's
    (:data:`locsec.config.settings.SETTINGS`), but for those this installation cannot run
    (``missing``: choice -> why), so that the synopsis offers only what can work."""
    from locsec.config.settings import SETTINGS

    return tuple(c for c in SETTINGS[path].choices if c not in (missing or {}))


def setting_choice(option: str, path: str, missing: dict[str, str] | None = None) -> Any:
    """An option type for the scenario setting ``path``: a choice this installation cannot run
    is refused with its reason (argparse's ``choices`` then checks the others)."""

    def parse(text: str) -> str:
        if text in (missing or {}):
            raise argparse.ArgumentTypeError(f"--{option} = {text!r}: {(missing or {})[text]}")
        return text

    return parse


def kernels_missing() -> dict[str, str]:
    """The filter kernels this installation cannot run (numba not installed)."""
    from locsec.adversary import kernels

    return {} if kernels.available() else {"numba": "needs numba (the 'fast' extra)"}


def declared_objectives() -> tuple[str, ...]:
    """``compare --objectives``: :data:`locsec.studies.compare.OBJECTIVES`."""
    from locsec.studies.compare import OBJECTIVES

    return OBJECTIVES


def declared_adversaries() -> tuple[str, ...]:
    """``compare --adversaries``: :data:`locsec.studies.compare.ADVERSARIES`."""
    from locsec.studies.compare import ADVERSARIES

    return ADVERSARIES


def declared_targets() -> tuple[str, ...]:
    """``bound --targets``: :data:`locsec.studies.bound.TARGETS`."""
    from locsec.studies.bound import TARGETS

    return TARGETS
