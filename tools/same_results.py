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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--against", metavar="REV", help="a git revision to compare with")
    parser.add_argument("--hashes", metavar="OUT", type=Path, help="write here and print hashes")
    parser.add_argument("--figures", action="store_true", help="compare PNG/PDF/GIF bytes too")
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
    differ = sorted(k for k in here.keys() | there.keys() if here.get(k) != there.get(k))
    for name in differ:
        print(f"differs: {name}")
    print(f"{len(here) - len(differ)} of {len(here | there)} files identical to {args.against}")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
