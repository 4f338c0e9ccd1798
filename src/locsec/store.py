"""Results files: atomic writes, CSV and JSON, and output paths kept inside their folder.

Writing side: :func:`atomic_path` (one file: a temporary sibling, fsync'd, renamed over the
target) and :func:`output_folder` (one folder: every file of a run is written into a hidden
staging sibling, listed in ``manifest.json`` with sizes and SHA-256 hashes, and swapped in whole,
so that a folder holds one complete run or is left as it was). :func:`check_output_folder` checks
an output folder before anything is computed.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import fcntl
import hashlib
import io
import json
import math
import os
import re
import shutil
import signal
import stat
import tempfile
import threading
import uuid
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from locsec.errors import LocsecError, ValidationError, os_reason

__all__ = [
    "INFINITE_OK",
    "MANIFEST",
    "NAN_OK",
    "VOLATILE",
    "NonFiniteResult",
    "atomic_path",
    "check_output_folder",
    "inside",
    "jsonable",
    "output_folder",
    "remove_stale_temporaries",
    "sha256_file",
    "write_csv",
    "write_json",
    "write_text",
]

#: The file of an output folder that lists the run's files with their sizes and SHA-256 hashes.
MANIFEST = "manifest.json"
#: Files of an output folder that differ from run to run (wall-clock times): listed in the
#: manifest by name only, and the one exception to "same seed, same files, bit for bit".
VOLATILE = ("timing.json",)
#: Hidden temporary files of :func:`atomic_path` (``.NAME.<32 hex>.tmp``).
_TMP_FILE = re.compile(r"^\..+\.[0-9a-f]{32}\.tmp$")


@contextlib.contextmanager
def atomic_path(target: str | Path, keep_suffix: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; rename it over ``target`` on success.

    A reader never sees a half-written file: either the old file or the complete new one. On an
    exception the temporary file is removed and ``target`` is left as it was. ``keep_suffix``:
    the temporary name ends in ``target``'s extension (for writers that pick the format from
    it, such as Pillow and matplotlib).
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    # A fresh unique name, created by the writer itself so that the file gets the usual
    # permissions (umask), not the private ones of mkstemp.
    tail = f".tmp{target.suffix}" if keep_suffix else ".tmp"
    tmp = target.with_name(f".{target.name}.{uuid.uuid4().hex}{tail}")
    try:
        yield tmp
        _fsync_file(tmp)  # on disk before the rename: no empty file after a power cut
        os.replace(tmp, target)
        _fsync_dir(target.parent)
    except OSError as exc:
        # Name the file the user asked for, not the hidden temporary one; and a write into the
        # open file (no name: a full disk, a size limit) is a write of that file too. An error
        # without an errno (a library's own message) is kept as it is: it has nothing to rename.
        unnamed = exc.filename is None and exc.errno is not None
        if unnamed or str(tmp) in (exc.filename, exc.filename2):
            raise type(exc)(exc.errno, exc.strerror, str(target)) from None
        raise
    finally:
        if tmp.exists():
            tmp.unlink()


def write_text(target: str | Path, text: str) -> Path:
    """Write ``text`` to ``target`` atomically (fsync'd before the rename)."""
    with atomic_path(target) as tmp:
        with open(tmp, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
    return Path(target)


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float | np.floating):
        return "" if math.isnan(value) else repr(float(value))
    return str(value)


def write_csv(target: str | Path, columns: Sequence[str], rows: Sequence[Sequence[Any]]) -> Path:
    """Write a CSV table atomically; floats keep full precision, None becomes empty.

    Raises :class:`NonFiniteResult` (nothing written) on a NaN or an infinite number outside
    the "no bound" columns of :data:`INFINITE_OK`.
    """
    check_finite_rows(target, columns, rows)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_cell(v) for v in row])
    return write_text(target, buf.getvalue())


def jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        value = float(value)
        return value if math.isfinite(value) else str(value)  # "inf", "nan": valid JSON
    return value


def write_json(target: str | Path, data: Mapping[str, Any]) -> Path:
    """Write ``data`` as indented JSON atomically (``inf`` of a "no bound" setting as a string).

    Raises :class:`NonFiniteResult` (nothing written) on NaN or another infinite number.
    """
    check_finite_data(target, data)
    return write_text(target, json.dumps(jsonable(data), indent=2, sort_keys=False) + "\n")


def inside(folder: str | Path, name: str) -> Path:
    """``folder / name``, refusing a name that would leave ``folder`` (``..``, absolute paths)."""
    base = Path(folder).resolve()
    path = (base / name).resolve()
    if path != base and base not in path.parents:
        raise LocsecError(f"output name {name!r} would leave the output folder {folder}")
    return path


# -- output folders: checked before computing, written whole ----------------------------------


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):  # not every file system can sync a directory
        _fsync_file(path)


def sha256_file(path: str | Path) -> str:
    """The SHA-256 hex digest of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def stat_output(path: Path, where: str) -> os.stat_result | None:
    """``os.stat`` of an output path (None: it does not exist yet), with one line naming
    ``where`` for a path under a file, a name too long or any other OS error."""
    try:
        return os.stat(path)
    except FileNotFoundError:
        return None
    except NotADirectoryError:
        raise LocsecError(f"{where}: a part of the path is a file, not a folder") from None
    except OSError as exc:
        if exc.errno == errno.ENAMETOOLONG:
            raise LocsecError(f"{where}: the name is too long") from None
        raise LocsecError(f"{where}: {os_reason(exc)}") from None


def _existing_ancestor(path: Path) -> Path:
    for candidate in (path, *path.parents):
        if os.path.lexists(candidate):
            return candidate
    return Path(path.anchor or ".")


#: The ``format`` field :func:`_write_manifest` puts in every manifest it writes.
MANIFEST_FORMAT = "locsec-results/1"
#: What a sweep folder holds (:mod:`locsec.studies.sweep`); ``points`` is a folder of point files.
_SWEEP_ENTRIES = frozenset({"sweep.json", "sweep.lock", "results.csv", "points"})
_POINT_FILE = re.compile(r"^\d{5,}\.(json|npz)$")


def _folder_files(folder: Path) -> tuple[list[str], list[str]]:
    """The files under ``folder`` (relative, POSIX) and the entries that are neither a plain
    file nor a folder (symbolic links, devices, ...); never follows a link."""
    files, odd = [], []
    stack = [folder]
    while stack:
        here = stack.pop()
        for entry in here.iterdir():
            name = entry.relative_to(folder).as_posix()
            if entry.is_symlink():
                odd.append(name)
            elif entry.is_dir():
                stack.append(entry)
            elif entry.is_file():
                files.append(name)
            else:
                odd.append(name)
    return sorted(files), sorted(odd)


def _not_results(folder: Path) -> list[str]:
    """The entries of ``folder`` that stop it being replaced whole (empty: it may be replaced).

    A folder may be replaced only if it is empty, or if it holds a ``manifest.json`` written by
    locsec (its ``format`` and ``locsec_version``) and every file in it is listed there (the
    not-hashed :data:`VOLATILE` files included). Anything else might be someone's data.
    """
    files, odd = _folder_files(folder)
    if not files and not odd:
        return []
    manifest = folder / MANIFEST
    listed: set[str] = set()
    try:
        if manifest.is_symlink() or not manifest.is_file():
            raise ValueError
        data = json.loads(manifest.read_text(encoding="utf-8"))
        if (
            not isinstance(data, dict)
            or data.get("format") != MANIFEST_FORMAT
            or not isinstance(data.get("locsec_version"), str)
            or not isinstance(data.get("files"), list)
        ):
            raise ValueError
        for item in data["files"]:
            if not isinstance(item, dict) or not isinstance(item.get("name"), str):
                raise ValueError
            listed.add(item["name"])
        not_hashed = data.get("not_hashed", {})
        if isinstance(not_hashed, dict):
            listed |= {name for name in not_hashed if name in VOLATILE}
        listed.add(MANIFEST)
    except (OSError, ValueError, UnicodeDecodeError, RecursionError):
        listed = set()
    return odd + [name for name in files if name not in listed]


def _not_sweep(folder: Path, shown: str) -> list[str]:
    """The entries of ``folder`` that are not part of a sweep folder (empty: it may be resumed).

    A sweep folder holds ``sweep.json``, ``sweep.lock``, ``results.csv`` and ``points/`` (point
    files ``NNNNN.json``/``.npz``), and the hidden temporaries of a killed write. Symbolic links
    of those names are left to :func:`inside` (refused if they lead out).
    """
    where = f"sweep folder {shown}"
    foreign = []
    for entry in folder.iterdir():
        name = entry.name
        if _TMP_FILE.match(name) and not entry.is_dir():
            continue
        if name not in _SWEEP_ENTRIES:
            foreign.append(name)
            continue
        if entry.is_symlink():
            continue
        if name == "points":
            if not entry.is_dir():
                raise LocsecError(
                    f"{where}: {shown}/points is a file, not a folder; choose another --out"
                )
            for point in entry.iterdir():
                if not (_POINT_FILE.match(point.name) or _TMP_FILE.match(point.name)):
                    foreign.append(f"points/{point.name}")
        elif entry.is_dir():
            raise LocsecError(
                f"{where}: {shown}/{name} is a folder, not a file; choose another --out"
            )
    names = {e.name for e in folder.iterdir()}
    table = folder / "results.csv"  # a table alone might be anyone's (a link: left to inside())
    if table.is_file() and not table.is_symlink() and not names & {"sweep.json", "points"}:
        foreign.append("results.csv")
    return sorted(foreign)


def _refuse_foreign(where: str, foreign: Sequence[str], what: str) -> None:
    if foreign:
        shown = ", ".join(foreign[:3]) + (
            f" and {len(foreign) - 3} more" if len(foreign) > 3 else ""
        )
        raise LocsecError(f"{where} holds files that are not {what}: {shown}; choose another --out")


def path_text(target: object, option: str) -> str:
    """``os.fspath(target)`` of a file or folder name given as ``str`` or ``os.PathLike`` of
    ``str``; anything else (a number, bytes, None) and a name with a NUL character are refused as
    one line naming ``option``."""
    text = os.fspath(target) if isinstance(target, str | os.PathLike) else None
    if not isinstance(text, str):
        raise ValidationError(option, target, "must be a file or folder name (str or a path)")
    if "\0" in text:
        raise ValidationError(option, text[:200], "has a NUL character: not a file name")
    return text


def expand_user_path(text: str, option: str) -> Path:
    """``Path(text).expanduser()``, with an unknown user (``~nobody_zz/x``) or no home folder as
    one line naming ``option`` and the value."""
    try:
        return Path(text).expanduser()
    except (RuntimeError, KeyError) as exc:
        raise LocsecError(
            f"{option} = {text[:200]!r}: cannot expand '~' ({exc}); give the path without it"
        ) from None


def _recorded_origin(folder: Path) -> dict[str, str] | None:
    """The ``origin`` a folder's ``manifest.json`` records (None: none, or no manifest)."""
    try:
        data = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError, RecursionError):
        return None
    origin = data.get("origin") if isinstance(data, dict) else None
    return origin if isinstance(origin, dict) else None


def _describe(origin: dict[str, str] | None) -> str:
    if not origin:
        return "a run that recorded no command (an older locsec, or the Python API)"
    return f"`locsec {origin.get('command')}` on {origin.get('source')}"


def _require_flag(name: str, value: object) -> None:
    """``force`` and the like are True or False: ``"no"`` is truthy and would mean yes
    (:func:`locsec.checks.require_bool`, which this layer of the house cannot import)."""
    if not isinstance(value, bool | np.bool_):
        raise ValidationError(name, value, "must be True or False")


def check_output_folder(
    target: str | Path,
    replace: bool = True,
    origin: dict[str, str] | None = None,
    force: bool = False,
) -> Path:
    """Check, before anything is computed, that results can be written to the folder ``target``.

    Parameters
    ----------
    target : path
        The output folder (it need not exist).
    replace : bool
        True (``reproduce``, ``run``, ``compare``): the folder will be replaced whole, so an
        existing folder must hold locsec results (a ``manifest.json``, or only results files),
        and must not be the working folder or one of its parents. False (``sweep``): the folder
        is resumed in place.
    origin : dict, optional
        What writes the folder, ``{"command": ..., "source": ...}`` (the command and its
        scenario's source, recorded in ``manifest.json``): an existing non-empty folder is then
        replaced only if its manifest records the same origin, unless ``force``. None (the
        Python API): any locsec result may be replaced.
    force : bool
        Replace a locsec result of another origin.

    Returns
    -------
    Path
        The resolved folder (symbolic links followed).

    Raises
    ------
    LocsecError
        One line naming the folder and what is wrong: a file or a device, a path under a file, a
        name too long, a folder that cannot be written (read-only, permissions), a full disk.
    """
    _require_flag("replace", replace)
    _require_flag("force", force)
    text = path_text(target, "--out")
    if not text.strip():
        raise LocsecError("--out: give a folder name")
    where = f"output folder {text}"
    path = expand_user_path(text, "--out")
    info = stat_output(path, where)
    if info is not None and not stat.S_ISDIR(info.st_mode):
        kind = "a file" if stat.S_ISREG(info.st_mode) else "not a regular folder (a device?)"
        raise LocsecError(f"{where} is {kind}; give a folder")
    real = path.resolve()
    if info is not None and replace:
        cwd = Path.cwd().resolve()
        if real == cwd or real in cwd.parents:
            raise LocsecError(
                f"{where} is the working folder or one of its parents; give a subfolder"
            )
        try:
            foreign = _not_results(real)
        except OSError as exc:
            raise LocsecError(f"{where}: cannot list its files: {os_reason(exc)}") from None
        _refuse_foreign(where, foreign, f"a locsec result (listed in its {MANIFEST})")
        if origin is not None and not force and any(real.iterdir()):
            recorded = _recorded_origin(real)
            if recorded != origin:
                raise LocsecError(
                    f"{where} holds the results of {_describe(recorded)}, not of "
                    f"{_describe(origin)}: give another --out, or --force to replace them"
                )
    elif info is not None:
        try:
            foreign = _not_sweep(real, text.rstrip("/") or text)
        except OSError as exc:
            raise LocsecError(f"{where}: cannot list its files: {os_reason(exc)}") from None
        _refuse_foreign(where, foreign, "a locsec sweep")
    base = _existing_ancestor(real.parent if info is not None else real)
    if not base.is_dir():
        raise LocsecError(f"{where}: {base} is a file, not a folder")
    try:  # can we create entries there? (root ignores permission bits, not read-only mounts)
        os.rmdir(tempfile.mkdtemp(prefix=".locsec-probe-", dir=base))
        free = os.statvfs(base)
    except OSError as exc:
        raise LocsecError(f"{where}: cannot write in {base}: {os_reason(exc)}") from None
    if free.f_bavail * free.f_frsize < (1 << 20):
        raise LocsecError(f"{where}: no space left on the device of {base}")
    return real


def _short(name: str) -> str:
    if len(name) <= 64:
        return name
    return name[:40] + "-" + hashlib.sha256(name.encode()).hexdigest()[:12]


def remove_stale_temporaries(folder: str | Path) -> int:
    """Remove the hidden ``.NAME.<hex>.tmp`` files :func:`atomic_path` leaves behind a kill.

    Call only while no other writer uses ``folder`` (for a sweep: under its lock).
    Returns the number removed.
    """
    removed = 0
    with contextlib.suppress(FileNotFoundError):
        for entry in Path(folder).iterdir():
            if _TMP_FILE.match(entry.name) and not entry.is_dir():
                with contextlib.suppress(FileNotFoundError):
                    entry.unlink()
                    removed += 1
    return removed


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back (delivered on exit) around a few renames."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held = {signal.SIGINT, signal.SIGTERM}
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def _write_manifest(
    stage: Path, volatile: Sequence[str], origin: dict[str, str] | None = None
) -> None:
    files = []
    for path in sorted(p for p in stage.rglob("*") if p.is_file()):
        name = path.relative_to(stage).as_posix()
        if name == MANIFEST or name in volatile:
            continue
        files.append({"name": name, "bytes": path.stat().st_size, "sha256": sha256_file(path)})
    from locsec.version import __version__

    manifest = {
        "format": "locsec-results/1",
        "locsec_version": __version__,
        **({"origin": dict(origin)} if origin is not None else {}),
        "files": files,
        "not_hashed": {
            name: "wall-clock times: differ from run to run"
            for name in volatile
            if (stage / name).exists()
        },
    }
    write_json(stage / MANIFEST, manifest)


@contextlib.contextmanager
def output_folder(
    target: str | Path,
    volatile: Sequence[str] = VOLATILE,
    origin: dict[str, str] | None = None,
    force: bool = False,
) -> Iterator[Path]:
    """Write one complete run into the folder ``target``, or leave it as it was.

    Yields a hidden staging folder beside ``target`` to write every file into. On success the
    files are listed in ``manifest.json`` (name, size, SHA-256; the ``volatile`` files by name
    only), everything is fsync'd, and the staging folder is swapped in (the old folder renamed
    away, the new one renamed in, the old one removed). On any exception, Ctrl-C included, the
    staging folder is removed and ``target`` is untouched. Staging folders left by a killed run
    are removed by the next run into the same folder. Writers into the same parent folder take
    turns (``flock`` on the parent).

    Raises
    ------
    LocsecError
        If the folder fails :func:`check_output_folder`, or a write fails (full disk, file-size
        limit, ...): one line, and ``target`` left as it was.
    """
    _require_flag("force", force)
    real = check_output_folder(target, origin=origin, force=force)
    where = os.fspath(target)
    parent = real.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        lock = os.open(parent, os.O_RDONLY)
    except OSError as exc:
        raise LocsecError(f"output folder {where}: {os_reason(exc)}") from None
    prefix = f".{_short(real.name)}.locsec-"
    stage = parent / f"{prefix}{uuid.uuid4().hex[:12]}.tmp"
    try:
        fcntl.flock(lock, fcntl.LOCK_EX)
        stale = [
            p
            for p in parent.glob(f"{_glob_escape(prefix)}*")
            if p.suffix in (".tmp", ".old") and p.is_dir() and not p.is_symlink()
        ]
        old_runs = [p for p in stale if p.suffix == ".old"]
        if old_runs and not os.path.lexists(real):  # killed between the two renames of a swap
            os.rename(max(old_runs, key=lambda p: p.stat().st_mtime_ns), real)
        for path in stale:
            shutil.rmtree(path, ignore_errors=True)
        stage.mkdir()
        yield stage
        _write_manifest(stage, volatile, origin)
        _fsync_dir(stage)
        old = parent / f"{prefix}{uuid.uuid4().hex[:12]}.old"
        with _signals_deferred():
            if os.path.lexists(real):
                os.rename(real, old)
            try:
                os.rename(stage, real)
            except OSError:
                if os.path.lexists(old):
                    os.rename(old, real)
                raise
            _fsync_dir(parent)
        shutil.rmtree(old, ignore_errors=True)
    except OSError as exc:
        raise LocsecError(
            f"cannot write the results to {where}: {os_reason(exc)}; the folder was left as it was"
        ) from None
    finally:
        shutil.rmtree(stage, ignore_errors=True)
        os.close(lock)  # releases the lock


def _glob_escape(text: str) -> str:
    """``text`` with the glob wildcards ``*?[`` escaped (for :meth:`Path.glob`)."""
    return re.sub(r"([*?\[])", r"[\1]", text)


#: Settings for which ``inf`` means "no bound": the only names whose numbers may be infinite
#: in a results file (as ``inf``).
INFINITE_OK = frozenset(
    {"d_max", "horizon_d_max", "speed_max", "terminal_radius", "u_max", "arrive_within"}
)
#: Standard errors (a name with the word ``se`` or ``sem``: ``final_rmse_se``,
#: ``nominal_sem_det_j_per_step``) may be NaN: undefined with a single run. So may the columns
#: below: ``arrived`` is undefined without a mission radius.
NAN_OK = frozenset({"arrived"})
STANDARD_ERROR_WORDS = frozenset({"se", "sem"})


class NonFiniteResult(LocsecError):
    """A number bound for a results file is NaN or infinite (the file is not written).

    Parameters
    ----------
    file : str
        The results file.
    where : str
        The column and row (CSV) or the key path (JSON) of the number.
    value : float
    """

    def __init__(self, file: str, where: str, value: float) -> None:
        self.file, self.where, self.value = file, where, value
        super().__init__(
            f"{file}: {where} = {value!r}: a result left the range of floating-point numbers, "
            "so the file was not written (some input is too large or too small; see the "
            "README's limits of inputs)"
        )


def _infinite_ok(name: str) -> bool:
    return name.rsplit(".", 1)[-1] in INFINITE_OK


def _nan_ok(name: str) -> bool:
    """A standard error, undefined (NaN) with a single run, or ``arrived``, undefined without a
    mission radius (:func:`locsec.sim.metrics.arrived`)."""
    key = name.rsplit(".", 1)[-1].split("[", 1)[0]
    words = set(key.split("_"))  # nominal_sem_det_j_per_step, final_rmse_se, se_mean_det_j
    return bool(words & STANDARD_ERROR_WORDS) or key in NAN_OK


def _nonfinite(value: Any) -> bool:
    return isinstance(value, float | np.floating) and not math.isfinite(float(value))


def check_finite_rows(
    target: str | Path, columns: Sequence[str], rows: Sequence[Sequence[Any]]
) -> None:
    """Raise :class:`NonFiniteResult` at the first NaN or infinite cell of a CSV table.

    ``inf`` is accepted only in the columns named in :data:`INFINITE_OK`.
    """
    for r, row in enumerate(rows):
        for c, value in enumerate(row):
            if _nonfinite(value):
                name = str(columns[c]) if c < len(columns) else f"column {c}"
                nan = math.isnan(float(value))
                if (nan and not _nan_ok(name)) or (not nan and not _infinite_ok(name)):
                    raise NonFiniteResult(Path(target).name, f"{name}[row {r + 1}]", float(value))


def check_finite_data(target: str | Path, data: Any) -> None:
    """Raise :class:`NonFiniteResult` at the first NaN or infinite number of JSON data.

    ``inf`` is accepted only under the keys named in :data:`INFINITE_OK`.
    """
    stack: list[tuple[Any, str, str]] = [(data, "", "")]
    while stack:
        node, path, key = stack.pop()
        if isinstance(node, Mapping):
            for k, v in node.items():
                stack.append((v, f"{path}.{k}" if path else str(k), str(k)))
        elif isinstance(node, list | tuple | np.ndarray):
            items = node.tolist() if isinstance(node, np.ndarray) else node
            for i, v in enumerate(items):
                stack.append((v, f"{path}[{i}]", key))
        elif _nonfinite(node):
            nan = math.isnan(float(node))
            if (nan and not _nan_ok(key)) or (not nan and not _infinite_ok(key)):
                raise NonFiniteResult(Path(target).name, path or "(value)", float(node))
