"""``locsec bound`` refuses what it would not read (issue 24, item 5): ``--seed`` without
``--starts`` (it seeds the random starts only) and ``--set`` of the Monte Carlo and particle
filter settings (the bound is an open-loop optimum: no runs, no filter). Root cause guarded:
they were accepted and silently ignored."""

from __future__ import annotations

import pytest


@pytest.mark.parametrize(
    ("extra", "named"),
    [
        (["--seed", "3"], "--seed = 3: has no effect without --starts"),
        (["--set", "monte_carlo.runs=7"], "--set monte_carlo.runs = 7: has no effect on bound"),
        (["--set", "adversary.particles=7"], "--set adversary.particles = 7: has no effect"),
    ],
)
def test_bound_refuses_what_it_would_not_read(cli, tmp_path, extra, named):
    code, out, err = cli("bound", "letter", "--deviations", "0,1", *extra, "--out", tmp_path / "b")
    assert (code, out) == (2, "")
    assert err.startswith("locsec: error: ") and named in err, err
    assert not (tmp_path / "b").exists()
