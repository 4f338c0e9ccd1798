"""The files ``map`` and ``animate`` write: checked before anything is computed, and marked as
locsec's, so that a file locsec did not write is never replaced unasked (as an output folder
holds a manifest: :mod:`locsec.store`).

The mark is the word ``locsec`` in the format's own field for the writing program (PNG's
``Software``, PDF's and SVG's ``Creator``, a GIF comment, MP4's ``comment``): no version or date,
so that the same figure gives the same bytes.
"""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Sequence
from pathlib import Path

from locsec.checks import require_bool
from locsec.errors import LocsecError, ValidationError
from locsec.store import expand_user_path, path_text, stat_output

__all__ = ["MARK", "METADATA", "check_output_file", "written_by_locsec"]

#: The writing program's name in every picture and film locsec writes.
MARK = "locsec"
#: savefig's metadata per format: the mark, and no software version or date.
METADATA: dict[str, dict[str, str | None]] = {
    ".png": {"Software": MARK},
    ".pdf": {"CreationDate": None, "Creator": MARK, "Producer": None},
    ".svg": {"Date": None, "Creator": MARK},
}
#: How the mark reads in each format's bytes (what :func:`written_by_locsec` looks for): the
#: whole field, so that a title or a longer program name that merely contains the word is not it.
_WORD = MARK.encode()
_MARK_BYTES = {
    # a tEXt chunk of exactly "Software\0locsec" (its length first)
    ".png": len(b"Software\x00" + _WORD).to_bytes(4, "big") + b"tEXtSoftware\x00" + _WORD,
    ".pdf": b"/Creator (" + _WORD + b")",
    # matplotlib's Creator: the dc:creator agent's title (a document's dc:title is elsewhere)
    ".svg": b"<dc:creator>\n     <cc:Agent>\n      <dc:title>" + _WORD + b"</dc:title>",
    ".gif": b"!\xfe" + bytes([len(_WORD)]) + _WORD + b"\x00",
    # the "\xa9cmt" atom holding exactly one data atom of the word (UTF-8, type 1)
    ".mp4": (8 + 16 + len(_WORD)).to_bytes(4, "big")
    + b"\xa9cmt"
    + (16 + len(_WORD)).to_bytes(4, "big")
    + b"data\x00\x00\x00\x01\x00\x00\x00\x00"
    + _WORD,
}
#: Bytes read at each end of a file to find the mark (it is in a header or a trailer).
_ENDS = 1 << 20


def written_by_locsec(path: str | os.PathLike[str]) -> bool:
    """Whether the file at ``path`` carries locsec's mark (:data:`MARK`) in its format's field."""
    path = Path(path)
    mark = _MARK_BYTES.get(path.suffix.lower())
    if mark is None:
        return False
    try:
        with open(path, "rb") as fh:
            head = fh.read(_ENDS)
            size = fh.seek(0, os.SEEK_END)
            fh.seek(max(size - _ENDS, len(head)))
            tail = fh.read(_ENDS)
    except OSError:
        return False
    return mark in head or mark in tail


def check_output_file(
    target: str | os.PathLike[str],
    suffixes: Sequence[str],
    option: str = "--out",
    force: bool = False,
) -> Path:
    """Check, before anything is computed, that a figure can be written to the file ``target``.

    Parameters
    ----------
    target : path
        The output file (it need not exist; an existing file is replaced if locsec wrote it,
        :func:`written_by_locsec`, or with ``force``).
    suffixes : sequence of str
        The accepted extensions, lower case with the dot (``".png"``); the case of the file's
        own extension does not matter.
    option : str
        How the messages name the argument.
    force : bool
        Replace an existing file that locsec did not write (``--force``).

    Returns
    -------
    Path
        The absolute path of the file (``~`` expanded).

    Raises
    ------
    LocsecError
        One line naming the file and what is wrong: no name, a wrong extension, a folder or a
        device in its place, a file locsec did not write (without ``force``), a path under a
        file, a folder that cannot be written.
    """

    text = path_text(target, option)
    require_bool("force", force)
    if not text.strip():
        raise LocsecError(f"{option}: give a file name")
    if text.endswith(("/", os.sep)):  # a folder's name, whatever follows the last dot
        raise LocsecError(f"{option} {text[:200]}: names a folder; give a file name")
    path = expand_user_path(text, option)
    if path.suffix.lower() not in suffixes:
        raise ValidationError(option, text[:200], f"must be a file ending in {', '.join(suffixes)}")
    where = f"output file {text[:200]}"
    info = stat_output(path, where)
    if info is not None and not stat.S_ISREG(info.st_mode):
        kind = "a folder" if stat.S_ISDIR(info.st_mode) else "not a regular file (a device?)"
        raise LocsecError(f"{where} is {kind}; give a file name")
    if info is not None and not force and not written_by_locsec(path):
        raise LocsecError(
            f"{where} exists and locsec did not write it: "
            + (
                f"give another {option}, or --force to replace it"
                if option.startswith("--")
                else f"give another {option!r} path, or force=True to replace it"
            )
        )
    path = Path(os.path.abspath(path))
    base = path.parent
    while not os.path.lexists(base) and base != base.parent:
        base = base.parent
    if not base.is_dir():
        raise LocsecError(f"{where}: {base} is a file, not a folder")
    try:  # can we create entries there? (root ignores permission bits, not read-only mounts)
        os.rmdir(tempfile.mkdtemp(prefix=".locsec-probe-", dir=base))
    except OSError as exc:
        raise LocsecError(f"{where}: cannot write in {base}: {exc.strerror or exc}") from None
    # locsec.store.atomic_path writes ".<name>.<32 hex>.tmp<suffix>" beside the file first:
    # a name too long for it fails now, naming the file, not after computing.
    try:
        name_max = int(os.pathconf(base, "PC_NAME_MAX"))
    except (OSError, ValueError):
        name_max = 255
    extra = len(os.fsencode(f"..{'0' * 32}.tmp{path.suffix}"))
    if len(os.fsencode(path.name)) + extra > name_max:
        raise LocsecError(
            f"{where}: the file name is too long ({len(os.fsencode(path.name))} bytes; at most "
            f"{name_max - extra} in {base}, which also holds the temporary file written first)"
        )
    return path
