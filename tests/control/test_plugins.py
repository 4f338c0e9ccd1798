"""Controller plugins (issue 22): the example package of examples/locsec_plugin_example, installed
beside locsec, runs by its entry-point name through ``run``, ``compare``, ``sweep`` and the
Gymnasium environment, with the checks of the built-in controllers; bad plugins get one line
naming ``controller.name``."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import numpy as np
import pytest

from locsec.cli import main
from locsec.config.scenario import letter_scenario, parse_scenario_data
from locsec.control.registry import ENTRY_POINT_GROUP, PluginController, plugin_names
from locsec.errors import ValidationError

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "locsec_plugin_example"
SMALL = ["--runs", "3", "--particles", "100", "--no-figures", "--no-progress"]


def _install(target: Path) -> str:
    """Install the example into ``target``: with pip (offline, no build isolation) where that
    works, else as pip would lay it out, the package and a ``.dist-info`` whose
    ``entry_points.txt`` is the one pyproject.toml declares (importlib.metadata reads it)."""
    pip = [sys.executable, "-m", "pip", "install", "--no-deps", "--no-build-isolation"]
    pip += ["--no-index", "--quiet", "--target", str(target), str(EXAMPLE)]
    try:
        done = subprocess.run(pip, capture_output=True, text=True, timeout=300)
        if done.returncode == 0 and list(target.glob("*.dist-info/entry_points.txt")):
            return "pip"
    except (OSError, subprocess.TimeoutExpired):
        pass
    project = tomllib.loads((EXAMPLE / "pyproject.toml").read_text())["project"]
    points = project["entry-points"][ENTRY_POINT_GROUP]
    shutil.copytree(EXAMPLE / "src" / "locsec_keepaway", target / "locsec_keepaway")
    info = target / f"locsec_keepaway-{project['version']}.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(
        f"Metadata-Version: 2.1\nName: {project['name']}\nVersion: {project['version']}\n"
    )
    lines = [f"[{ENTRY_POINT_GROUP}]"] + [f"{name} = {value}" for name, value in points.items()]
    (info / "entry_points.txt").write_text("\n".join(lines) + "\n")
    return "dist-info"


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    target = tmp_path_factory.mktemp("site")
    _install(target)
    return target


@pytest.fixture
def plugged(site, monkeypatch):
    monkeypatch.syspath_prepend(str(site))
    return site


def test_the_example_declares_its_entry_point(plugged):
    assert "keep-away" in plugin_names()
    controller = letter_scenario().with_updates({"controller.name": "keep-away"})
    built = controller.build_controller(alpha=3.0)
    assert isinstance(built, PluginController) and built.name == "keep-away"
    assert built.settings.alpha == 3.0


def test_the_plugin_runs_through_run(plugged, tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["run", "letter", "--controller", "keep-away", "--alpha", "3", "--out", str(out)]
    assert main([*argv, *SMALL]) == 0, capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenario"]["controller"]["name"] == "keep-away"
    # The plugin acted: its mean path differs from the nominal one, by about alpha * gain per
    # step (0.3 m/s^2 over 10 steps: metres, not rounding).
    rows = (out / "fig2.csv").read_text().splitlines()
    header = rows[0].split(",")
    policy, x = header.index("policy"), header.index("mean_x")
    final = {r.split(",")[policy]: float(r.split(",")[x]) for r in rows[1:]}
    assert abs(final["keep-away"] - final["nominal"]) > 0.5
    assert "keep-away α=3" in capsys.readouterr().out


def test_the_plugin_runs_through_compare(plugged, tmp_path, capsys):
    out = tmp_path / "cmp"
    argv = ["compare", "letter", "--controllers", "taylor,keep-away", "--alphas", "1,3"]
    assert main([*argv, "--out", str(out), *SMALL]) == 0, capsys.readouterr().err
    rows = json.loads((out / "compare.json").read_text())["rows"]
    mine = [r for r in rows if r["controller"] == "keep-away"]
    assert sorted(r["alpha"] for r in mine) == [1.0, 3.0]
    assert mine[0]["sum_det_j"] != mine[1]["sum_det_j"]  # alpha reaches the plugin


def test_the_plugin_runs_through_sweep(plugged, tmp_path, capsys):
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(
        textwrap.dedent(
            """
            scenario = "letter"
            [set]
            "adversary.particles" = 100
            "controller.name" = "keep-away"
            [grid]
            "controller.alpha" = [1.0, 3.0]
            """
        )
    )
    out = tmp_path / "sw"
    code = main(["sweep", str(sweep), "--runs", "2", "--out", str(out), "--no-progress"])
    assert code == 0, capsys.readouterr().err
    table = (out / "results.csv").read_text().splitlines()
    assert len(table) == 3
    point = json.loads((out / "points" / "00000.json").read_text())
    assert point["scenario"]["controller"]["name"] == "keep-away"
    assert point["scenario"]["monte_carlo"]["runs"] == 2  # sweep --runs


def test_the_plugin_runs_in_the_gymnasium_environment(plugged, tmp_path):
    gymnasium = pytest.importorskip("gymnasium")
    import locsec.envs as envs

    scenario = tmp_path / "plugged.toml"
    scenario.write_text(letter_scenario().with_updates({"controller.name": "keep-away"}).to_toml())
    env = gymnasium.make(envs.ENV_ID, scenario=str(scenario), n_particles=100)
    policy = envs.ControllerPolicy(env, env.unwrapped.setup.scenario.controller.name)
    obs, _ = env.reset(seed=0)
    done, steps = False, 0
    while not done:
        action = policy(obs)
        assert action.shape == (2,) and np.all(np.isfinite(action))
        obs, _, terminated, truncated, _ = env.step(action)
        done, steps = terminated or truncated, steps + 1
    assert steps == letter_scenario().steps
    assert policy.name == "keep-away"


BAD = """
from dataclasses import dataclass, field

import numpy as np

from locsec.control import ControllerSettings, Decision


class NotAController:
    pass


@dataclass(frozen=True)
class WrongShape:
    settings: ControllerSettings = field(default_factory=ControllerSettings)
    name: str = "wrong"

    def decide(self, plant, t, x_ce, nominal, rng, memory=None, belief=None):
        return Decision(delta=np.zeros(2))  # one change for every run: not (R, 2)
"""


@pytest.mark.parametrize(
    ("name", "says"),
    [
        ("nosuchmodule_zz:X", "cannot import module 'nosuchmodule_zz'"),
        ("badplug_zz:NotAController", "not a controller class: NotAController has no decide"),
        ("badplug_zz:Missing", "module 'badplug_zz' has no 'Missing'"),
        ("badplug_zz:WrongShape", "returned a delta of shape (2,), not (3, 2)"),
        ("no-such-plugin", "unknown controller"),
    ],
)
def test_a_bad_plugin_is_one_line_naming_controller_name(name, says, tmp_path, monkeypatch, capsys):
    (tmp_path / "badplug_zz.py").write_text(BAD)
    monkeypatch.syspath_prepend(str(tmp_path))
    argv = ["run", "letter", "--set", f"controller.name={name}", "--out", str(tmp_path / "o")]
    assert main([*argv, *SMALL]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("locsec: error: ")
    assert f"controller.name = '{name}'" in err and says in err
    assert not (tmp_path / "o").exists()  # refused before anything was written


def test_a_wrong_decision_is_refused_in_the_rollout_too(tmp_path, monkeypatch):
    """Not only the CLI's probe: the wrapper checks every decision (the Python API)."""
    (tmp_path / "badplug_zz.py").write_text(BAD)
    monkeypatch.syspath_prepend(str(tmp_path))
    from locsec.sim.rollout import rollout

    scenario = parse_scenario_data(
        {**letter_scenario().model_dump(exclude_none=True), "controller": {}}
    ).with_updates({"controller.name": "badplug_zz:WrongShape"})
    plant = scenario.build_plant()
    adversary = scenario.build_adversary(plant, particles=50)
    with pytest.raises(ValidationError, match=r"controller\.name.*shape \(2,\), not \(4, 2\)"):
        rollout(plant, scenario.build_controller(), adversary, scenario.build_start(), 4, 0)
