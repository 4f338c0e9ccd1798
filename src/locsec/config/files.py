"""Reading the files a user gives: scenario and sweep files, bounded and regular files only.

A file must be a regular UTF-8 file of at most :data:`locsec.checks.MAX_FILE_BYTES`, its TOML
nested at most :data:`locsec.checks.MAX_TOML_DEPTH` levels; every refusal is one line naming the
file (:class:`~locsec.errors.LocsecError`).
"""

from __future__ import annotations

import errno
import os
import re
import stat
import tomllib
from pathlib import Path
from typing import Any

from locsec.errors import LocsecError, ValidationError, os_reason
from locsec.store import path_text

__all__ = ["check_input_path", "parse_toml", "read_input_file"]


def check_input_path(path: str | os.PathLike[str], what: str) -> None:
    """Refuse what is not a file name (a number, bytes, a NUL character) and an empty one
    (``''`` would read as the working folder ``.``)."""
    path_text(path, f"the {what} file")
    if not os.fspath(path).strip():
        raise LocsecError(f"{os.fspath(path)!r}: the {what} file name is empty; give a {what} file")


def read_input_file(path: str | Path, what: str, max_bytes: int | None = None) -> str:
    """The text of a scenario or sweep file, refusing what is not a small regular UTF-8 file.

    The file is checked with ``stat`` before it is opened, so that a FIFO (which would block), a
    device such as ``/dev/zero`` (endless) or a folder is refused without reading it, and at most
    ``max_bytes + 1`` bytes are ever read.

    Parameters
    ----------
    path : path
        The file.
    what : str
        ``"scenario"`` or ``"sweep"``, for messages.
    max_bytes : int, optional
        Largest size accepted (default :data:`locsec.checks.MAX_FILE_BYTES`, 1 MiB).

    Raises
    ------
    LocsecError
        One line naming the file and what is wrong with it.
    """
    from locsec.checks import MAX_FILE_BYTES

    limit = MAX_FILE_BYTES if max_bytes is None else int(max_bytes)
    path = Path(path)
    # Opened without blocking (a FIFO without a writer would block a plain open), then checked
    # with fstat on the open descriptor, so that what is checked is what is read.
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise LocsecError(f"{path}: no such {what} file") from None
    except OSError as exc:
        if exc.errno == errno.EISDIR:
            raise LocsecError(f"{path}: is a folder, not a {what} file") from None
        raise LocsecError(f"{path}: cannot read the {what} file ({os_reason(exc)})") from None
    info = os.fstat(fd)
    if stat.S_ISDIR(info.st_mode):
        os.close(fd)
        raise LocsecError(f"{path}: is a folder, not a {what} file")
    with os.fdopen(fd, "rb") as fh:
        if not stat.S_ISREG(info.st_mode):
            raise LocsecError(
                f"{path}: is not a regular file (a FIFO, socket or device); give a {what} file"
            )
        if info.st_size > limit:
            raise LocsecError(
                f"{path}: the {what} file has {info.st_size} bytes, more than the limit of "
                f"{limit} bytes"
            )
        try:
            data = fh.read(limit + 1)
        except OSError as exc:
            raise LocsecError(f"{path}: cannot read the {what} file ({os_reason(exc)})") from None
    if len(data) > limit:
        raise LocsecError(f"{path}: the {what} file is larger than the limit of {limit} bytes")
    try:  # a UTF-8 byte-order mark (Windows editors) is accepted and dropped
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise LocsecError(f"{path}: the {what} file is not UTF-8 text (byte {exc.start})") from None


def parse_toml(text: str) -> dict[str, Any]:
    """Parse TOML text, refusing nesting deeper than :data:`locsec.checks.MAX_TOML_DEPTH`.

    Raises
    ------
    ValidationError
        Field ``(file)``: not TOML, or nested too deeply (one line, no traceback).
    """

    from locsec.checks import MAX_TOML_DEPTH
    from locsec.errors import MISSING

    # Each "[" or "{" opens one level; counting them bounds the parser's recursion before it
    # starts (strings may contain brackets too: then the count is only an overestimate).
    depth = _bracket_depth(text)
    too_deep = f"nests tables or arrays more than {MAX_TOML_DEPTH} levels deep"
    if depth > MAX_TOML_DEPTH:
        raise ValidationError("(file)", MISSING, too_deep)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        reason = " ".join(str(exc).split())
        twice = _given_twice(text, reason)
        if twice is not None:
            raise ValidationError(twice, MISSING, f"is given twice ({reason})") from None
        raise ValidationError("(file)", MISSING, f"is not valid TOML: {reason}") from None
    except RecursionError:
        raise ValidationError("(file)", MISSING, too_deep) from None
    if _data_depth(data) > MAX_TOML_DEPTH:
        raise ValidationError("(file)", MISSING, too_deep)
    return data


_TOML_AT = re.compile(r"\(at line (\d+), column \d+\)")
_TOML_HEADER = re.compile(r"^\s*\[\s*([^\[\]]+?)\s*\]\s*(?:#.*)?$")


def _given_twice(text: str, reason: str) -> str | None:
    """The dotted key a TOML "Cannot overwrite a value" / "Cannot declare ... twice" error is
    about (from the line it names and the table header above it), or None."""
    at = _TOML_AT.search(reason)
    if at is None or not ("Cannot overwrite" in reason or "twice" in reason):
        return None
    lines = text.splitlines()
    number = int(at.group(1))
    if not 1 <= number <= len(lines):
        return None
    line = lines[number - 1]
    header = _TOML_HEADER.match(line)
    if header is not None:
        return header.group(1).replace(" ", "")
    if "=" not in line:
        return None
    key = line.split("=", 1)[0].strip().replace(" ", "")
    for above in reversed(lines[: number - 1]):
        header = _TOML_HEADER.match(above)
        if header is not None:
            return f"{header.group(1).replace(' ', '')}.{key}"
    return key


def _bracket_depth(text: str) -> int:
    """Largest nesting of ``[``/``{`` outside strings and comments (an upper bound)."""
    depth = best = 0
    quote = ""
    k, n = 0, len(text)
    while k < n:
        c = text[k]
        if quote:
            if c == "\\" and quote == '"':
                k += 2
                continue
            if c == quote:
                quote = ""
        elif c in "\"'":
            quote = c
        elif c == "#":
            end = text.find("\n", k)
            k = n if end < 0 else end
            continue
        elif c == "\n":
            quote = ""
        elif c in "[{":
            depth += 1
            best = max(best, depth)
        elif c in "]}":
            depth = max(0, depth - 1)
        k += 1
    return best


def _data_depth(value: Any) -> int:
    """Nesting depth of parsed TOML data (iterative: never recurses)."""
    best = 0
    stack = [(value, 0)]
    while stack:
        node, depth = stack.pop()
        best = max(best, depth)
        if isinstance(node, dict):
            stack.extend((v, depth + 1) for v in node.values())
        elif isinstance(node, list):
            stack.extend((v, depth + 1) for v in node)
    return best


# -- the last line of defence: no NaN or infinity in a results file ---------------------------
