"""Settings a command never reads are refused on its path too (issue 24, item 5): the bound reads
no controller, filter or random policy; a map rolls out its own ``--runs`` and, like a film, no
random baseline; a sweep point draws no random baseline either."""

from __future__ import annotations

import pytest


@pytest.mark.parametrize(
    "setting",
    [
        "controller.alpha=3",
        "controller.d_max=0.2",
        "random.mean=[3,3]",
        "adversary.input_knowledge=none",
        "adversary.prior_mean=[1,1,0,0]",
    ],
)
def test_bound_refuses_what_it_does_not_read(cli, tmp_path, setting):
    code, out, err = cli("bound", "letter", "--set", setting, "--out", tmp_path / "b")
    assert code == 2 and out == ""
    assert f"--set {setting.split('=')[0]}" in err and "has no effect on bound" in err
    assert not (tmp_path / "b").exists()


def test_bound_still_reads_the_prior_and_the_network(cli, tmp_path):
    for setting in ("adversary.prior_std=[2,2,0.1,0.1]", "network.sigma=2"):
        code, _, err = cli(
            "bound", "letter", "--set", setting, "--deviations", "5", "--no-figures",
            "--no-progress", "--out", tmp_path / "b", "--force",
        )  # fmt: skip
        assert code == 0, err


@pytest.mark.parametrize(
    "command, setting, why",
    [
        ("map", "monte_carlo.runs=3", "map rolls out --runs"),
        ("map", "random.mean=[2,2]", "map draws no random policy"),
        ("animate", "random.variance=[1,1]", "animate draws no random policy"),
    ],
)
def test_pictures_refuse_what_they_do_not_read(cli, tmp_path, command, setting, why):
    out = tmp_path / ("m.png" if command == "map" else "a.gif")
    code, _, err = cli(command, "letter", "--set", setting, "--out", out)
    assert code == 2 and why in err and f"--set {setting.split('=')[0]}" in err
    assert not out.exists()


def test_a_random_picture_reads_the_random_policy(cli, tmp_path):
    code, _, err = cli(
        "map", "letter", "--controller", "random", "--set", "random.mean=[2,2]", "--runs", "2",
        "--particles", "20", "--resolution", "20", "--no-progress", "--out", tmp_path / "m.png",
    )  # fmt: skip
    assert code == 0, err


def test_a_sweep_over_the_random_policy_needs_the_random_controller(cli, tmp_path):
    body = (
        'scenario = "letter"\n[set]\n"monte_carlo.runs" = 2\n"adversary.particles" = 20\n'
        '[grid]\n"random.variance" = [[0.1, 0.1], [1.0, 1.0]]\n'
    )
    path = tmp_path / "s.toml"
    path.write_text(body)
    code, _, err = cli("sweep", path, "--out", tmp_path / "o")
    assert code == 2 and "grid.random.variance" in err and "controller.name is 'random'" in err
    path.write_text(body.replace("[grid]", '"controller.name" = "random"\n[grid]'))
    code, _, err = cli("sweep", path, "--out", tmp_path / "o2", "--no-progress")
    assert code == 0, err


@pytest.mark.parametrize(
    "command, args",
    [
        ("run", ("letter", "--runs", "2", "--no-figures")),
        ("reproduce", ("--runs", "2", "--no-figures")),
        ("compare", ("letter", "--runs", "2", "--controllers", "taylor", "--alphas", "1")),
        ("compare", ("letter", "--runs", "2", "--adversaries", "applied")),
        ("map", ("letter", "--runs", "2")),
        ("animate", ("letter",)),
    ],
)
def test_an_unknown_input_no_adversary_reads_is_refused(cli, tmp_path, command, args):
    """``unknown_input_std`` is read only by an adversary that does not know the input: with the
    applied knowledge and no such watcher, ``--set`` of it is refused before computing (a file
    keeps it: compare's watchers read it)."""
    out = tmp_path / {"map": "m.png", "animate": "a.gif"}.get(command, "o")
    setting = "adversary.unknown_input_std=1.0"
    code, stdout, err = cli(command, *args, "--set", setting, "--out", out)
    assert code == 2 and stdout == "", err
    assert "--set adversary.unknown_input_std = 1.0: has no effect" in err
    assert "'none' or 'nominal'" in err
    assert not out.exists()


def test_an_unknown_input_a_watcher_or_the_adversary_reads_is_kept(cli, tmp_path):
    setting = "adversary.unknown_input_std=1.0"
    code, _, err = cli(
        "compare", "letter", "--runs", "2", "--controllers", "taylor", "--alphas", "1",
        "--adversaries", "applied,none", "--no-figures", "--no-progress", "--set", setting,
        "--out", tmp_path / "c",
    )  # fmt: skip
    assert code == 0, err
    code, _, err = cli(
        "run", "letter", "--runs", "2", "--no-figures", "--no-progress", "--set", setting,
        "--set", "adversary.input_knowledge=nominal", "--out", tmp_path / "r",
    )  # fmt: skip
    assert code == 0, err
    code, out, err = cli("validate", "letter", "--set", setting)  # as a file would: kept
    assert code == 0 and "OK" in out, err


def test_an_inline_table_is_refused_with_its_own_value(cli, tmp_path):
    code, _, err = cli(
        "run", "letter", "--runs", "2", "--set", "adversary={unknown_input_std=1.5, particles=90}",
        "--out", tmp_path / "r",
    )  # fmt: skip
    assert code == 2 and "--set adversary.unknown_input_std = 1.5: has no effect" in err, err


def test_the_watcher_fields_name_the_adversary_s_own_knowledge():
    from locsec.adversary.base import UNKNOWN_INPUT
    from locsec.cli.overrides import WATCHER_FIELDS

    assert set(WATCHER_FIELDS["adversary.unknown_input_std"]) == set(UNKNOWN_INPUT)
