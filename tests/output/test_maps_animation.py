"""``locsec map`` and ``locsec animate``: the det J map, the film of one run, and their CLI.

Independent checks: the map's grid against eq. (3) in its angle form (range nodes) and against
point-by-point ``det_fim`` calls (sensor models); the nominal path against the closed form of the
double integrator under the letter's schedule; the film's estimates against the rollout's own
(bit for bit) and against the weighted mean of the particles it draws.
"""

from __future__ import annotations

import itertools
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from conftest import cli_subprocess
from locsec.cli import main
from locsec.config.scenario import letter_scenario, load_scenario
from locsec.errors import LocsecError, ValidationError
from locsec.models.mission import nominal_path
from locsec.output import animation, maps

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "scenarios"
FAST = {"particles": 100, "resolution": 16}


@pytest.fixture(scope="module")
def letter_map():
    return maps.map_data("letter", runs=10, **FAST)


@pytest.fixture(scope="module")
def film():
    # run 12: the second block of 10 runs (the study's own random streams for that block)
    scenario = letter_scenario().with_updates({"monte_carlo.runs": 20})
    return animation.animation_data(scenario, run=12, **FAST)


def _eq3(p: np.ndarray, nodes: np.ndarray) -> float:
    """Eq. (3) with unit intensities: sum over node pairs of sin^2 of the angle between them."""
    phi = np.arctan2(nodes[:, 1] - p[1], nodes[:, 0] - p[0])
    return sum(np.sin(phi[j] - phi[i]) ** 2 for i, j in itertools.combinations(range(len(phi)), 2))


# -- the map -----------------------------------------------------------------------------------
def test_grid_is_eq3_at_every_point(letter_map):
    grid = letter_map.grid
    nodes = letter_map.nodes
    for j, i in [(0, 0), (3, 11), (grid.y.size - 1, 2), (7, grid.x.size - 1)]:
        p = np.array([grid.x[i], grid.y[j]])  # rows are y, columns x
        assert grid.det_j[j, i] == pytest.approx(_eq3(p, nodes), rel=1e-12, abs=1e-14)


@pytest.mark.parametrize("name", ["mixed", "bearing", "rss"])
def test_grid_equals_det_fim_for_sensor_models(name):
    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    network = scenario.build_network()
    grid = maps.det_j_grid(network, (-3.0, 14.0, -2.0, 12.0), 25)
    assert grid.det_j.shape == (grid.y.size, grid.x.size)
    assert grid.x.size == 25 and grid.y.size == round(25 * 14 / 17)
    for j, i in [(0, 0), (5, 17), (grid.y.size - 1, grid.x.size - 1)]:
        single = network.det_fim(np.array([grid.x[i], grid.y[j]]))
        assert grid.det_j[j, i] == pytest.approx(float(single), rel=1e-12)


def test_nominal_path_is_the_double_integrator_closed_form():
    scenario = letter_scenario()
    states = nominal_path(scenario.build_plant(), scenario.build_start())
    # v_t = sum_{s<t} u_s, p_t = sum_{s<t} v_s (dt = 1, no noise)
    u = np.array([[0.5, 0.5]] * 6 + [[0.9, -1.8]] * 4)
    v = np.vstack([np.zeros(2), np.cumsum(u, axis=0)])
    p = np.vstack([np.zeros(2), np.cumsum(v[:-1], axis=0)])
    np.testing.assert_allclose(states[:, :2], p, atol=1e-12)
    np.testing.assert_allclose(states[:, 2:], v, atol=1e-12)
    assert tuple(states[5, :2]) == (5.0, 5.0)  # the keep-out scenario's disc centre


def test_paths_are_the_rollouts(letter_map):
    from locsec.studies import scenario_roller, with_overrides

    result = maps.controller_rollout(letter_scenario(), runs=10, particles=100).result
    # the same runs as `locsec run` rolls out for the same settings
    study = with_overrides(letter_scenario(), 10, None, 100)
    same = scenario_roller(study)(study.build_controller())
    np.testing.assert_array_equal(result.states, same.states)
    np.testing.assert_array_equal(result.estimates, same.estimates)
    np.testing.assert_array_equal(letter_map.paths, result.states[..., :2])
    np.testing.assert_array_equal(letter_map.mean_bound, result.pcrb.mean(axis=0))
    assert letter_map.controller == "taylor" and letter_map.alpha == 4.5
    assert letter_map.runs == 10
    # the grid covers the nodes, the nominal and the mean path
    left, right, bottom, top = letter_map.grid.extent
    for xy in (letter_map.nodes, letter_map.nominal, letter_map.mean_path):
        assert (xy[:, 0] > left).all() and (xy[:, 0] < right).all()
        assert (xy[:, 1] > bottom).all() and (xy[:, 1] < top).all()


def test_nominal_bound_is_the_posterior_recursion(letter_map):
    from locsec.core.information import position_pcrb

    scenario = letter_scenario()
    plant = scenario.build_plant()
    expected = position_pcrb(
        letter_map.nominal, plant.network, plant.dynamics, scenario.adversary.prior_std
    )
    np.testing.assert_allclose(letter_map.nominal_bound, expected, rtol=1e-10)


def test_zones_are_drawn_from_the_safety_table(tmp_path):
    data = maps.map_data(SCENARIOS / "keep_out.toml", runs=10, **FAST)
    assert len(data.zones) == 1 and data.zones[0].radius == 1.0
    fig = maps.map_figure(data)
    patches = [p for p in fig.axes[0].patches if p.get_label() == "keep-out zone"]
    assert len(patches) == 1
    assert patches[0].center == (5.0, 5.0) and patches[0].radius == 1.0
    labels = fig.axes[0].get_legend_handles_labels()[1]
    assert "range nodes" in labels and "nominal (noise-free)" in labels
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_polygon_zone_and_node_kinds_are_drawn():
    from locsec.models.zones import Disc, Polygon

    scenario = load_scenario(SCENARIOS / "mixed.toml")
    network = scenario.build_network()
    grid = maps.det_j_grid(network, (-2.0, 14.0, -2.0, 12.0), 10)
    square = Polygon(np.array([[1.0, 1.0], [3.0, 1.0], [3.0, 3.0], [1.0, 3.0]]))
    path = np.zeros((3, 2))
    data = maps.MapData(
        "mixed", grid, network.nodes, network.kinds, (square, Disc((8.0, 4.0), 0.5)),
        path, path[None], "taylor", 1.0, np.ones(3), np.ones(3), 0.25,
    )  # fmt: skip
    fig = maps.map_figure(data, bound=False)
    ax = fig.axes[0]
    polygons = [p for p in ax.patches if hasattr(p, "get_xy")]
    np.testing.assert_allclose(polygons[0].get_xy()[:4], square.vertices)
    radii = sorted(p.radius for p in ax.patches if hasattr(p, "radius"))
    assert radii == [0.5, 0.5 + 0.25]  # the disc and its margin
    markers = {c.get_label(): c for c in ax.collections}
    assert {"range node", "bearing node", "rss node", "tdoa nodes"} <= set(markers)
    np.testing.assert_array_equal(markers["tdoa nodes"].get_offsets(), network.nodes[3:])
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_colour_scale_is_logarithmic_and_bounded():
    from matplotlib.colors import LogNorm

    det = np.geomspace(1e-9, 10.0, 1000)
    norm = maps.colour_norm(det)
    assert isinstance(norm, LogNorm)
    assert norm.vmax == pytest.approx(np.quantile(det, 0.995))
    assert norm.vmin == pytest.approx(norm.vmax * 10.0**-maps.DECADES)
    assert maps.colour_norm(np.zeros(5)).vmin == 0.0  # a rank-one network: no log scale


def test_plot_bounds():
    pts = np.array([[0.0, 0.0], [10.0, 4.0], [np.nan, 1.0]])
    assert maps.plot_bounds(pts, margin=0.2) == (-2.0, 12.0, -2.0, 6.0)
    assert maps.plot_bounds(pts, margin=0.0, min_margin=3.0) == (-3.0, 13.0, -3.0, 7.0)


# -- the film ----------------------------------------------------------------------------------
def test_film_estimates_are_the_rollouts_bit_for_bit(film):
    scenario = letter_scenario().with_updates({"monte_carlo.runs": 20})
    result = maps.controller_rollout(scenario, runs=20, particles=100).result
    np.testing.assert_array_equal(film.estimates, result.estimates[12])
    np.testing.assert_array_equal(film.positions, result.states[12, :, :2])
    np.testing.assert_array_equal(film.det_j, result.det_j[12])
    np.testing.assert_array_equal(film.pcrb, result.pcrb[12])
    assert film.particles.shape == (11, 100, 2) and film.weights.shape == (11, 100)


def test_film_particles_are_the_estimates_cloud(film):
    # the estimate is the weighted mean of the particles drawn (the same run, the same step)
    mean = np.einsum("tn,tnk->tk", film.weights, film.particles)
    np.testing.assert_allclose(mean, film.estimates[:, :2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(film.weights.sum(axis=1), 1.0, atol=1e-12)
    gap = film.estimates[:, :2] - film.positions
    np.testing.assert_allclose(film.error, np.hypot(gap[:, 0], gap[:, 1]))


def test_filter_beliefs_gives_every_step():
    from locsec.sim.rollout import filter_beliefs

    scenario = letter_scenario().with_updates({"adversary.particles": 50})
    _, _, adversary, result, _ = maps.controller_rollout(scenario, runs=10)
    beliefs = list(filter_beliefs(result, adversary, scenario.monte_carlo.seed))
    assert len(beliefs) == result.steps + 1
    # the estimates as the rollout computes them: with the filter's kernel (moments)
    est = np.stack([adversary.moments(b, covariance=False)[0] for b in beliefs], axis=1)
    np.testing.assert_array_equal(est, result.estimates)


def test_show_moves_every_artist_to_step_t(film):
    import matplotlib.pyplot as plt

    fig_film = animation.animation_figure(film)
    cloud, path, agent, estimate = fig_film.moving[:4]
    for t in (0, 6, film.steps):
        fig_film.show(t)
        np.testing.assert_array_equal(cloud.get_offsets(), film.particles[t])
        alpha = cloud.get_facecolors()[:, 3]
        np.testing.assert_allclose(alpha, 0.15 + 0.85 * film.weights[t] / film.weights[t].max())
        np.testing.assert_array_equal(np.transpose(path.get_data()), film.positions[: t + 1])
        np.testing.assert_array_equal(np.ravel(agent.get_data()), film.positions[t])
        np.testing.assert_array_equal(np.ravel(estimate.get_data()), film.estimates[t, :2])
        assert f"t = {t} of {film.steps}" in fig_film.figure.axes[0].get_title()
    plt.close(fig_film.figure)


def test_frames_follow_the_steps(film, tmp_path):
    out = animation.animate(film, tmp_path / "run.gif", fps=5, dpi=40)
    with Image.open(out) as im:
        assert im.format == "GIF" and im.n_frames == film.steps + 1
        assert im.size == (440, 224)  # 11 x 5.6 inches at 40 dpi
        assert im.info["duration"] == 200
        im.seek(0)
        first = np.asarray(im.convert("RGB")).copy()
        im.seek(film.steps)
        last = np.asarray(im.convert("RGB"))
    assert (first != last).any()


def test_blitted_frame_matches_a_full_drawing(film, tmp_path):
    # the blitted frame t looks like a figure drawn from scratch at t (the still of docs/)
    fig_film = animation.animation_figure(film)
    frames = list(animation.frames(fig_film, film.steps, dpi=40))
    still = animation.write_frame(film, 4, tmp_path / "still.png", dpi=40)
    import matplotlib.pyplot as plt

    plt.close(fig_film.figure)
    with Image.open(still) as im:
        drawn = np.asarray(im.convert("RGB"), dtype=float)
    blitted = np.asarray(frames[4], dtype=float)
    assert blitted.shape == drawn.shape
    assert np.mean(np.abs(blitted - drawn) > 40) < 0.01  # the same picture, to a few pixels
    other = np.asarray(frames[8], dtype=float)
    assert np.mean(np.abs(other - drawn) > 40) > np.mean(np.abs(blitted - drawn) > 40)


@pytest.mark.skipif(animation._ffmpeg_path() is None, reason="no ffmpeg")
def test_mp4_through_ffmpeg(film, tmp_path):
    out = animation.animate(film, tmp_path / "run.mp4", dpi=40)
    assert out.read_bytes()[4:8] == b"ftyp"  # an MP4 container
    probe = subprocess.run(
        [animation._ffmpeg_path(), "-i", str(out), "-f", "null", "-"],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    assert "440x224" in probe.stderr
    assert re.findall(r"frame=\s*(\d+)", probe.stderr)[-1] == str(film.steps + 1)


def test_library_arguments_are_checked(tmp_path, film):
    with pytest.raises(ValidationError, match=r"run = 20: must be in 0\.\.19"):
        animation.animation_data(letter_scenario().with_updates({"monte_carlo.runs": 20}), run=20)
    with pytest.raises(ValidationError, match="run = -1"):
        animation.animation_data("letter", run=-1)
    with pytest.raises(ValidationError, match="alpha = -1"):
        maps.map_data("letter", alpha=-1.0, runs=10)
    with pytest.raises(ValidationError, match=r"out = .*must be a file ending in \.gif, \.mp4"):
        animation.animate(film, tmp_path / "x.png")
    with pytest.raises(ValidationError, match=r"must be a file ending in \.png"):
        maps.write_map("letter", tmp_path / "x.gif")
    with pytest.raises(ValidationError, match="fps = 0"):
        animation.animate(film, tmp_path / "x.gif", fps=0)
    with pytest.raises(ValidationError, match="resolution = 1"):
        maps.det_j_grid(letter_scenario().build_network(), (0, 1, 0, 1), 1)
    (tmp_path / "folder.png").mkdir()
    with pytest.raises(LocsecError, match="is a folder"):
        maps.check_output_file(tmp_path / "folder.png", maps.MAP_SUFFIXES)


# -- the command line --------------------------------------------------------------------------
def test_cli_map_writes_a_png(tmp_path, capsys):
    out = tmp_path / "sub" / "map.png"
    code = main(["map", "letter", "--out", str(out), "--runs", "10", "--particles", "100",
                 "--resolution", "20"])  # fmt: skip
    assert code == 0
    with Image.open(out) as im:
        assert im.format == "PNG" and im.size == (1650, 780)  # 11 x 5.2 inches at 150 dpi
    assert "wrote" in capsys.readouterr().out
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]  # no temporaries


@pytest.mark.parametrize("suffix", [".svg", ".pdf", ".png"])
def test_cli_map_same_seed_same_bytes(tmp_path, suffix, cli):
    """Root cause guarded: the SVG writer salts its clip-path ids at random unless
    ``svg.hashsalt`` is fixed, so two maps of the same seed differed."""
    files = [tmp_path / f"m{k}{suffix}" for k in range(2)]
    for out in files:
        code, _, err = cli("map", "letter", "--out", out, "--runs", "2", "--particles", "20",
                           "--resolution", "10")  # fmt: skip
        assert code == 0, err
    assert files[0].read_bytes() == files[1].read_bytes()


def test_cli_animate_writes_one_frame_per_step(tmp_path, capsys):
    out = tmp_path / "run.gif"
    scen = SCENARIOS / "keep_out.toml"
    code = main(["animate", str(scen), "--out", str(out), "--run", "3", "--particles", "100",
                 "--resolution", "20", "--fps", "4", "--controller", "nominal"])  # fmt: skip
    assert code == 0
    with Image.open(out) as im:
        assert im.n_frames == 11 and im.size == (1100, 560)
    assert "11 frames of run 3" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["map", "no_such_scenario", "--out", "{tmp}/m.png"], "no_such_scenario: no such"),
        (["map", "letter", "--out", "{tmp}/m.txt"], "--out = '{tmp}/m.txt': must be a file"),
        (["map", "letter", "--out", "{tmp}"], "must be a file ending in .png"),
        (["map", "letter", "--out", "{tmp}/m.png", "--controller", "nope"], "--controller = "),
        (["map", "letter", "--out", "{tmp}/m.png", "--runs", "0"], "--runs = 0"),
        (["animate", "letter", "--out", "{tmp}/a.gif", "--run", "100"], "--run = 100: must be"),
        (["animate", "letter", "--out", "{tmp}/a.gif", "--alpha", "-1"], "--alpha = '-1': must"),
        (["animate", "letter", "--out", "{tmp}/a.gif", "--alpha", "x"], "--alpha = 'x': not a"),
        (["animate", "letter", "--out", "{tmp}/a.avi"], "must be a file ending in .gif, .mp4"),
        (["animate", "letter", "--out", "{tmp}/a.gif", "--fps", "0"], "--fps = '0': must be"),
        (["animate", "letter"], "the following arguments are required: --out"),
    ],
)
def test_cli_bad_inputs_one_line_exit_2(argv, message, tmp_path, capsys):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("locsec: error: ")
    assert message.replace("{tmp}", str(tmp_path)) in err
    assert not list(tmp_path.iterdir())  # nothing written


def test_cli_mp4_without_ffmpeg_names_it(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(animation, "_ffmpeg_path", lambda: None)

    def not_yet(*args, **kwargs):  # the check comes before the scenario is even read
        raise AssertionError("the scenario was loaded before the writer was checked")

    monkeypatch.setattr("locsec.config.scenario.load_scenario", not_yet)
    assert main(["animate", "letter", "--out", str(tmp_path / "a.mp4")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "needs ffmpeg" in err and "imageio-ffmpeg" in err


def test_cli_errors_have_no_traceback(tmp_path):
    done = cli_subprocess("animate", "letter", "--out", tmp_path / "a.gif", "--run", "-3")
    assert done.returncode == 2
    assert "Traceback" not in done.stderr and done.stderr.count("\n") == 1


def test_animation_draws_the_run_true_nodes_when_nodes_are_uncertain():
    from locsec.config.scenario import load_scenario
    from locsec.sim.rollout import rollout

    path = Path(__file__).resolve().parents[2] / "scenarios" / "uncertain_nodes.toml"
    scenario = load_scenario(path)
    data = animation.animation_data(scenario, run=3, particles=100, resolution=8)
    s = scenario.with_updates({"adversary.particles": 100})
    plant = s.build_plant()
    result = rollout(
        plant, s.build_controller(), s.build_adversary(plant), s.build_start(), runs=10
    )
    np.testing.assert_array_equal(data.nodes, result.true_nodes[3])
    assert not np.allclose(data.nodes, plant.network.nodes)
