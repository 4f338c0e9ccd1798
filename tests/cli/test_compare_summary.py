"""compare's console summary (issue 22, item 1): at most about 40 lines, one per setting and
adversary, at the row of largest final RMSE of compare.csv, with its per-run deviation."""

from __future__ import annotations

import csv

import pytest


def test_compare_prints_one_short_line_per_setting(tmp_path, cli):
    out = tmp_path / "cmp"
    argv = ["compare", "letter", "--controllers", "taylor,horizon", "--alphas", "1,3",
            "--horizons", "3", "--horizon-alphas", "1,3", "--runs", "2", "--particles", "20",
            "--no-figures", "--no-progress", "--out", str(out)]  # fmt: skip
    code, stdout, _ = cli(*argv)
    assert code in (0, None)
    lines = stdout.strip().splitlines()
    assert len(lines) <= 40
    with open(out / "compare.csv") as fh:
        rows = list(csv.DictReader(fh))
    table = {line.split()[0] + " " + line.split()[1]: line for line in lines[2:-1]}
    shown = [line for line in lines if line.startswith("  taylor ")]
    assert len(shown) == 1, lines
    taylor = [r for r in rows if r["controller"] == "taylor"]
    top = max(taylor, key=lambda r: float(r["final_rmse"]))
    fields = shown[0].split()
    assert float(fields[3]) == pytest.approx(float(top["alpha"]))
    assert float(fields[4]) == pytest.approx(float(top["final_rmse"]), abs=5e-4)
    assert float(fields[6]) == pytest.approx(float(top["deviation"]), abs=5e-3)
    assert any(k.startswith("horizon H=3") for k in table), lines
    assert "nominal applied" in table and "random applied" in table
