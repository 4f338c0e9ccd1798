"""Same seed, same files: this checkout's results against another revision's, byte for byte.

A behaviour-preserving change (a refactor, typing, a faster figure) must leave every results file
unchanged. This script writes a fixed set of results (the letter's study, a compare of three
controllers, a two-point sweep, the keep-out example) with this checkout's ``locsec`` and with a
clean copy of another revision (``git worktree``), and prints every file whose bytes differ.
Wall-clock fields (``timing.json``, compare's ``decision_us``, the manifests that hash them) are
left out; PNG and PDF figures are compared only with ``--figures`` (PDFs carry a date).

Usage::

    python tools/same_results.py --against main      # exit 0: identical; 1: files differ
    python tools/same_results.py --hashes OUT        # only print this checkout's hashes
    python tools/same_results.py --against fa013d3 --numbers tools/same_as_040.json
                                   # and the numbers: fields added, largest relative difference
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import io
import json
import os
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

SWEEP = textwrap.dedent(
    """\
    scenario = "letter"
    [set]
    "monte_carlo.runs" = 10
    "adversary.particles" = 200
    [grid]
    "controller.alpha" = [1.0, 3.0]
    """
)


def jobs(out: Path, checkout: Path) -> list[list[str]]:
    """The command lines of the fixed set, writing under ``out``."""
    keep_out = str(checkout / "scenarios" / "keep_out.toml")
    quiet = ["--no-progress"]
    return [
        ["reproduce", "--runs", "20", "--particles", "400", *quiet,
         "--out", str(out / "reproduce")],
        ["compare", "letter", "--controllers", "taylor,horizon,exact", "--alphas", "1,4",
         "--horizons", "3", "--horizon-d-max", "inf", "--horizon-alphas", "0.01", "--runs", "10",
         "--particles", "200", *quiet, "--no-figures", "--out", str(out / "compare")],
        ["sweep", str(out / "sweep.toml"), "--workers", "1", *quiet, "--out", str(out / "sweep")],
        ["run", keep_out, "--runs", "10", "--particles", "200", *quiet, "--no-figures",
         "--out", str(out / "keep_out")],
    ]  # fmt: skip


def write_results(checkout: Path, out: Path) -> None:
    """Run the fixed set with the ``locsec`` of ``checkout`` (its ``src`` first on the path)."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "sweep.toml").write_text(SWEEP, encoding="utf-8")
    env = {**os.environ, "PYTHONPATH": str(checkout / "src")}
    for job in jobs(out, checkout):
        done = subprocess.run(
            [sys.executable, "-m", "locsec", *job], capture_output=True, text=True, env=env
        )
        if done.returncode != 0:
            raise SystemExit(f"failed in {checkout}: locsec {' '.join(job)}\n{done.stderr[-2000:]}")


def _without_timing(value: object) -> object:
    if isinstance(value, dict):
        return {k: _without_timing(v) for k, v in value.items() if k != "decision_us"}
    if isinstance(value, list):
        return [_without_timing(v) for v in value]
    return value


def normalised(path: Path) -> bytes:
    """The file's bytes, with compare's wall-clock column ``decision_us`` blanked."""
    data = path.read_bytes()
    if path.parent.name == "compare" and path.suffix == ".csv":
        rows = list(csv.reader(io.StringIO(data.decode())))
        if rows and "decision_us" in rows[0]:
            k = rows[0].index("decision_us")
            for row in rows[1:]:
                row[k] = ""
        return "\n".join(",".join(row) for row in rows).encode()
    if path.parent.name == "compare" and path.suffix == ".json":
        return json.dumps(_without_timing(json.loads(data)), sort_keys=True).encode()
    return data


def hashes(out: Path, figures: bool) -> dict[str, str]:
    """SHA-256 of every results file under ``out``, but timings, manifests and (unless asked)
    figures."""
    skipped = {"timing.json", "sweep.toml", "sweep.lock", "manifest.json"}
    kept = {}
    for path in sorted(out.rglob("*")):
        if not path.is_file() or path.name in skipped:
            continue
        if path.suffix in (".png", ".pdf", ".gif", ".mp4") and not figures:
            continue
        kept[str(path.relative_to(out))] = hashlib.sha256(normalised(path)).hexdigest()
    return kept


def _flat(value: object, prefix: str = "") -> dict[str, object]:
    """A JSON value as ``{path: leaf}``."""
    if isinstance(value, dict):
        return {
            k: v for key, item in value.items() for k, v in _flat(item, f"{prefix}.{key}").items()
        }
    if isinstance(value, list):
        return {
            k: v for i, item in enumerate(value) for k, v in _flat(item, f"{prefix}[{i}]").items()
        }
    return {prefix: value}


def _table(path: Path) -> dict[str, object]:
    """A CSV or JSON results file as ``{cell path: value}`` (CSV: ``row[i].column``)."""
    if path.suffix == ".json":
        return _flat(json.loads(path.read_text()))
    rows = list(csv.DictReader(io.StringIO(path.read_text())))
    return {f"row[{i}].{c}": v for i, row in enumerate(rows) for c, v in row.items()}


def _number(value: object) -> float | None:
    if isinstance(value, bool):
        return None
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None


def numeric_report(here: Path, there: Path) -> dict[str, dict[str, object]]:
    """Per CSV/JSON results file: the fields only this checkout writes (``added``), those it
    no longer writes (``removed``), the largest relative difference of the shared numbers per
    field (largest first) and shared text that differs. For a revision whose files
    gained fields on purpose (0.5's per-run effort and arrival), so that "the same numbers" is
    still shown where "the same bytes" cannot be."""
    report = {}
    skipped = {"timing.json", "manifest.json"}
    for path in sorted(here.rglob("*")):
        rel = path.relative_to(here)
        other = there / rel
        if path.suffix not in (".csv", ".json") or path.name in skipped or not other.exists():
            continue
        a, b = _table(path), _table(other)
        column = lambda key: key.rsplit(".", 1)[-1].split("[")[0]  # noqa: E731
        by_column: dict[str, float] = {}
        text = set()
        for key in a.keys() & b.keys():
            if column(key) == "decision_us":
                continue
            x, y = _number(a[key]), _number(b[key])
            if x is None or y is None:
                if a[key] != b[key]:
                    text.add(column(key))
                continue
            if x == y or (x != x and y != y):
                continue
            d = abs(x - y) / max(abs(x), abs(y))
            by_column[column(key)] = max(d, by_column.get(column(key), 0.0))
        report[str(rel)] = {
            "added": sorted({column(k) for k in a.keys() - b.keys()}),
            "removed": sorted({column(k) for k in b.keys() - a.keys()}),
            "max_relative_difference": dict(sorted(by_column.items(), key=lambda kv: -kv[1])),
            "text_differs": sorted(text),
        }
    return report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--against", metavar="REV", help="a git revision to compare with")
    parser.add_argument("--hashes", metavar="OUT", type=Path, help="write here and print hashes")
    parser.add_argument("--figures", action="store_true", help="compare PNG/PDF/GIF bytes too")
    parser.add_argument(
        "--numbers",
        metavar="JSON",
        type=Path,
        help="also compare the numbers of every CSV/JSON file (fields added or removed, the "
        "largest relative difference of the shared ones) and write them here",
    )
    args = parser.parse_args(argv)
    if (args.against is None) == (args.hashes is None):
        parser.error("give one of --against REV or --hashes OUT")
    if args.hashes is not None:
        write_results(ROOT, args.hashes)
        for name, digest in hashes(args.hashes, args.figures).items():
            print(digest[:16], name)
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        other = Path(tmp) / "other"
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(other), args.against],
            check=True,
        )
        try:
            write_results(ROOT, Path(tmp) / "here")
            write_results(other, Path(tmp) / "there")
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(other)])
        here = hashes(Path(tmp) / "here", args.figures)
        there = hashes(Path(tmp) / "there", args.figures)
        if args.numbers is not None:
            numbers = numeric_report(Path(tmp) / "here", Path(tmp) / "there")
            report = {"against": args.against, "files": numbers}
            args.numbers.write_text(json.dumps(report, indent=1) + "\n")
            for name, row in numbers.items():
                top = list(row["max_relative_difference"].items())[:4]
                worst = ", ".join(f"{c} {d:.1e}" for c, d in top) or "none"
                print(
                    f"{name}: largest relative differences: {worst}; {len(row['added'])} "
                    f"fields added; text differs: {', '.join(row['text_differs']) or '-'}"
                )
    differ = sorted(k for k in here.keys() | there.keys() if here.get(k) != there.get(k))
    for name in differ:
        print(f"differs: {name}")
    print(f"{len(here) - len(differ)} of {len(here | there)} files identical to {args.against}")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
