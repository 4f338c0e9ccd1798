"""Sensor networks in scenario files, the Taylor step, the window objective, the kernels."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from locsec.config.scenario import load_scenario, parse_scenario
from locsec.control.base import ControllerSettings
from locsec.control.objective import WindowObjective
from locsec.control.taylor import TaylorController
from locsec.core.sensing import RSS, TDOA, Bearing, Range
from locsec.errors import ValidationError
from locsec.models.network import Network
from locsec.models.plant import Plant

ROOT = Path(__file__).resolve().parents[2]

TABLE = """
[[network.node]]
position = [5.0, 3.0]
kind = "range"
sigma = 0.5
exponent = 2.0

[[network.node]]
position = [5.0, 10.0]
kind = "bearing"
sigma = 0.1

[[network.node]]
position = [10.0, 10.0]
kind = "rss"
sigma_db = 4.0
exponent = 3.0

[[network.node]]
position = [0.0, 8.0]
kind = "tdoa"
sigma = 0.5
reference = 3

[[network.node]]
position = [12.0, 2.0]
kind = "tdoa"
sigma = 0.4
reference = 3
"""


def test_node_table_builds_the_models_and_round_trips():
    scenario = parse_scenario(TABLE)
    net = scenario.build_network()
    assert net.kinds == ("range", "bearing", "rss", "tdoa", "tdoa")
    assert net.sensors == (
        Range(0.5, 2.0),
        Bearing(0.1),
        RSS(4.0, 3.0),
        TDOA(0.5, 3),
        TDOA(0.4, 3),
    )
    assert [tuple(q) for q in scenario.network.nodes] == [
        tuple(n.position) for n in scenario.network.node
    ]
    again = parse_scenario(scenario.to_toml())
    assert again == scenario
    assert again.build_network().sensors == net.sensors


def test_old_form_still_means_range():
    net = parse_scenario(
        "[network]\nnodes = [[5.0, 3.0], [5.0, 10.0]]\nsigma = 2.0\n"
    ).build_network()
    assert net.plain and net.sensors is None
    np.testing.assert_array_equal(net.sigma, [2.0, 2.0])
    table = parse_scenario(
        "[[network.node]]\nposition = [5.0, 3.0]\nsigma = 2.0\n"
        "[[network.node]]\nposition = [5.0, 10.0]\nsigma = 2.0\n"
    ).build_network()
    assert table.plain  # range nodes with exponent 0: the fast path
    p = np.array([[1.0, 2.0], [3.0, -1.0]])
    np.testing.assert_array_equal(table.grad_det_fim(p), net.grad_det_fim(p))


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ('[[network.node]]\nposition = [0.0, 0.0]\nkind = "bearing"\n', "network.node[0].sigma"),
        (
            '[[network.node]]\nposition = [0.0, 0.0]\nkind = "bearing"\nsigma = 2.0\n',
            "network.node[0].sigma",
        ),
        (
            "[[network.node]]\nposition = [0.0, 0.0]\nsigma = 1.0\nsigma_db = 3.0\n",
            "network.node[0].sigma_db",
        ),
        (
            '[[network.node]]\nposition = [0.0, 0.0]\nkind = "rss"\nsigma_db = 3.0\n',
            "network.node[0].exponent",
        ),
        (
            "[[network.node]]\nposition = [0.0, 0.0]\nsigma = true\n",
            "network.node[0].sigma",
        ),
        (
            '[[network.node]]\nposition = [0.0, 0.0]\nkind = "tdoa"\nsigma = 1.0\nreference = 4\n',
            "network.node[0].reference",
        ),
        (
            '[[network.node]]\nposition = [0.0, 0.0]\nkind = "sonar"\nsigma = 1.0\n',
            "network.node[0].kind",
        ),
        (
            "[[network.node]]\nposition = [0.0, 0.0]\nsigma = 1.0\n"
            "[[network.node]]\nposition = [0.0, 0.0]\nsigma = 1.0\n",
            "network.node[1].position",
        ),
        (
            '[network]\nsigma = 2.0\n[[network.node]]\nposition = [0.0, 0.0]\nkind = "bearing"\n'
            "sigma = 0.1\n",
            "network.sigma",
        ),
        (
            '[network]\nrii = "max"\n[[network.node]]\nposition = [0.0, 0.0]\nkind = "bearing"\n'
            "sigma = 0.1\n",
            "network.rii",
        ),
    ],
)
def test_bad_node_tables_name_the_field(text, field):
    with pytest.raises(ValidationError) as err:
        parse_scenario(text)
    assert err.value.field == field, str(err.value)


@pytest.mark.parametrize("name", ["bearing", "rss", "mixed"])
def test_example_scenarios_load(name):
    scenario = load_scenario(ROOT / "scenarios" / f"{name}.toml")
    net = scenario.build_network()
    assert not net.plain
    assert np.isfinite(net.det_fim(np.array([[1.0, 1.0]]))).all()


def mixed_plant() -> Plant:
    return parse_scenario(TABLE).build_plant()


def test_taylor_controller_uses_the_network_gradient(rng):
    plant = mixed_plant()
    x = rng.normal(2.0, 1.0, (6, 4))
    nominal = rng.normal(0.0, 0.5, (6, 2))
    for alpha, d_max in ((4.5, np.inf), (300.0, 0.3)):
        ctrl = TaylorController(ControllerSettings(alpha=alpha, d_max=d_max))
        for rows in (slice(0, 1), slice(None)):
            delta = ctrl.decide(plant, 0, x[rows], nominal[rows], rng).delta
            p_pred = x[rows, :2] + 2 * x[rows, 2:] + nominal[rows]
            z = plant.network.grad_det_fim(p_pred)
            np.testing.assert_allclose(delta, np.clip(-alpha * z / 2, -d_max, d_max), rtol=1e-14)


def test_window_objective_with_a_sensor_network(rng):
    net = mixed_plant().network
    runs, m, k, w = 3, 2, 3, 2
    free = rng.uniform(0, 10, (runs, m, k, 2))
    gain = rng.normal(0, 1, (runs, k, w, 2, 2))
    weights = np.full((runs, m), 0.5)
    with pytest.raises(ValidationError, match="network"):
        WindowObjective(free, weights, gain, net.nodes, net.rii, 2.0)
    obj = WindowObjective(free, weights, gain, net.nodes, net.rii, 2.0, network=net)
    rows = np.arange(runs)
    delta = rng.normal(0, 0.3, (runs, w, 2))
    value, grad = obj.secrecy(delta, rows)
    pos = obj.positions(delta, rows)
    np.testing.assert_allclose(value, 2.0 * (weights * net.det_fim(pos).sum(-1)).sum(-1))
    h = 1e-6
    for i in range(w):
        for c in range(2):
            step = np.zeros_like(delta)
            step[:, i, c] = h
            fd = (obj.secrecy(delta + step, rows)[0] - obj.secrecy(delta - step, rows)[0]) / (2 * h)
            np.testing.assert_allclose(grad[:, i, c], fd, rtol=1e-5, atol=1e-8)
    hess = obj.secrecy_hessian(delta, rows)
    step = np.zeros_like(delta)
    step[:, 0, 1] = h
    fd = (obj.secrecy(delta + step, rows)[1] - obj.secrecy(delta - step, rows)[1]) / (2 * h)
    np.testing.assert_allclose(hess[:, 0, 1], fd, rtol=1e-5, atol=1e-8)
    # A range network keeps the range kernels.
    plain = Network(net.nodes)
    assert (
        WindowObjective(free, weights, gain, plain.nodes, plain.rii, 2.0, network=plain).network
        is None
    )


def test_ipopt_fim_of_a_sensor_network():
    casadi = pytest.importorskip("casadi")
    from locsec.control.nlp import symbolic_network_fim

    net = mixed_plant().network
    x = casadi.SX.sym("x", 2)
    j = symbolic_network_fim(casadi, x[0], x[1], net)
    f = casadi.Function("fim", [x], [j, casadi.det(j)])
    for p in ([1.0, 2.0], [7.0, -3.0], [20.0, 15.0]):
        fim, det = f(p)
        np.testing.assert_allclose(np.asarray(fim), net.fim(np.array(p)), rtol=1e-12)
        assert float(det) == pytest.approx(float(net.det_fim(np.array(p))), rel=1e-12)


#: The filter's RMSE over the root mean square PCRB at every step, for each example network,
#: as the README documents it (the posterior bound is a bound for the MMSE estimator, and the
#: particle filter's approximation costs at most this much on these networks).
RMSE_OVER_PCRB = (0.8, 1.5)


@pytest.mark.parametrize("name", ["letter", "bearing", "rss", "mixed"])
def test_filter_rmse_stays_within_its_documented_ratio_of_the_bound(name):
    from locsec.config.scenario import letter_scenario
    from locsec.sim import metrics
    from locsec.sim.rollout import rollout

    scenario = (
        letter_scenario() if name == "letter" else load_scenario(ROOT / f"scenarios/{name}.toml")
    )
    assert scenario.adversary.prior_center == "drawn"  # the truth is drawn from the prior
    plant = scenario.build_plant()
    adversary = scenario.build_adversary(plant)
    result = rollout(plant, scenario.build_nominal(), adversary, scenario.build_start(), runs=200)
    bound = np.sqrt(np.mean(result.pcrb[:, 1:] ** 2, axis=0))
    ratio = metrics.adversary_rmse(result)[1:] / bound
    low, high = RMSE_OVER_PCRB
    assert np.all(ratio >= low) and np.all(ratio <= high), ratio
