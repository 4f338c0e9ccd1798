"""Uncertain node positions (footnote 1): draws, per-run true networks, planning ensembles."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from locsec.config.scenario import letter_scenario, parse_scenario
from locsec.core.sensing import RSS, TDOA, Bearing, Range
from locsec.errors import LocsecError, ValidationError
from locsec.models.network import Network
from locsec.models.uncertain import (
    NetworkEnsemble,
    NodeUncertainty,
    RunNetwork,
    planning_network,
)
from locsec.sim.rollout import observe, rollout

NODES = np.array([[5.0, 3.0], [5.0, 10.0], [10.0, 10.0]])


def _mixed(nodes: np.ndarray) -> Network:
    return Network(
        nodes,
        sensors=[
            Bearing(0.05),
            Range(0.5, exponent=2.0),
            RSS(4.0, 3.0),
            TDOA(0.3, 3),
            TDOA(0.4, 3),
        ][: len(nodes)],
    )


# -- the description ----------------------------------------------------------------------------
def test_gaussian_draws_have_the_stated_mean_and_std() -> None:
    u = NodeUncertainty(np.array([0.5, 0.0, 2.0]))
    sets = u.sample(NODES, np.random.default_rng(0), 200_000)
    assert np.allclose(sets.mean(axis=0), NODES, atol=0.02)
    # relative SE of a std from n draws: 1/sqrt(2n) = 0.0016; a 1 % error is 6 SE
    np.testing.assert_allclose(sets.std(axis=0), [[0.5, 0.5], [0, 0], [2, 2]], rtol=0.005)


def test_candidates_are_drawn_uniformly() -> None:
    cands = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 3.0]])
    u = NodeUncertainty(np.zeros(2), (cands, None))
    sets = u.sample(NODES[:2], np.random.default_rng(1), 30_000)
    picks = np.array([np.flatnonzero((c == cands).all(axis=1))[0] for c in sets[:, 0]])
    assert np.allclose(np.bincount(picks, minlength=3) / picks.size, 1 / 3, atol=0.015)
    assert np.all(sets[:, 1] == NODES[1])


@pytest.mark.parametrize(
    ("std", "candidates", "field"),
    [
        ([-1.0, 0.0], (), "node[0].position_std"),
        ([0.0, np.nan], (), "position_std[1]"),
        ([1.0, 0.0], ([[0.0, 0.0]], None), "node[0].candidates"),
        ([0.0, 0.0], (np.zeros((0, 2)), None), "node[0].candidates"),
        ([0.0, 0.0], (None,), "candidates"),
    ],
)
def test_bad_descriptions_name_the_field(std, candidates, field) -> None:
    with pytest.raises(ValidationError) as err:
        NodeUncertainty(np.array(std), candidates)
    assert err.value.field == field


# -- each run's true network --------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["range", "mixed"])
def test_run_network_equals_each_run_own_network(kind: str) -> None:
    rng = np.random.default_rng(2)
    base = rng.uniform(-10, 10, (5, 2))
    net = Network(base, sigma=[0.5, 1.0, 2.0, 1.0, 0.7]) if kind == "range" else _mixed(base)
    true = NodeUncertainty(np.full(5, 1.5)).sample(base, rng, 6)
    runs = RunNetwork(net, true)
    particles = rng.uniform(-15, 15, (6, 50, 4))
    noise = rng.standard_normal((6, 5))
    r = runs.sample(particles[:, 0, :2], noise)
    ll = runs.particle_log_likelihood(r, particles)
    paths = particles[:, :7, :2]
    det = runs.det_fim(paths)
    info = runs.measurement_fim(paths)
    for k in range(6):
        own = replace(net, nodes=true[k])
        np.testing.assert_array_equal(r[k], own.sample(particles[k, 0, :2], noise=noise[k]))
        np.testing.assert_allclose(
            ll[k], own.log_likelihood(r[k][None, :], particles[k, :, :2]), rtol=1e-12
        )
        np.testing.assert_allclose(det[k], own.det_fim(paths[k]), rtol=1e-12)
        np.testing.assert_allclose(info[k], own.measurement_fim(paths[k]), rtol=1e-12)
        np.testing.assert_allclose(runs.ranges(paths)[k], own.ranges(paths[k]), rtol=1e-14)


@pytest.mark.parametrize("kind", ["range", "mixed"])
def test_run_network_information_is_each_runs_own_at_its_nodes(kind: str) -> None:
    # One pass over all runs: each position takes its own run's nodes and its own length
    # scale (the coincidence radius), here with one run's nodes 1e4 m out.
    rng = np.random.default_rng(5)
    base = rng.uniform(-10, 10, (5, 2))
    net = Network(base, sigma=[0.5, 1.0, 2.0, 1.0, 0.7]) if kind == "range" else _mixed(base)
    true = NodeUncertainty(np.full(5, 1.0)).sample(base, rng, 4)
    true[3] *= 1e3
    runs = RunNetwork(net, true)
    paths = rng.uniform(-12, 12, (4, 2, 3, 2))
    paths[0, 0, 0] = true[0, 1]  # on a node
    paths[1, 1, 2] = true[1, 3]
    paths[2, 0, 1] = true[2, 0] + [1e-10, 0.0]  # inside the far run's radius, not its own
    det = runs.det_fim(paths)
    info = runs.measurement_fim(paths)
    assert det.shape == (4, 2, 3) and info.shape == (4, 2, 3, 2, 2)
    for k in range(4):
        own = replace(net, nodes=true[k])
        if kind == "range":  # the range fast path: another (einsum) formula, equal to rounding
            np.testing.assert_allclose(det[k], own.det_fim(paths[k]), rtol=1e-13, atol=0)
            np.testing.assert_allclose(info[k], own.measurement_fim(paths[k]), rtol=1e-13, atol=0)
        else:  # one pass with each position's own nodes: the same bits as each run alone
            np.testing.assert_array_equal(det[k], own.det_fim(paths[k]))
            np.testing.assert_array_equal(info[k], own.measurement_fim(paths[k]))
    with pytest.raises(ValidationError, match="runs"):
        runs.det_fim(paths[:3])


def test_sensor_model_information_does_not_depend_on_the_batch() -> None:
    # The same bits for a position whatever it is evaluated with: alone, in a batch of
    # thousands, or in one pass over many runs' node sets (more nodes than one block).
    rng = np.random.default_rng(8)
    base = rng.uniform(-20, 20, (70, 2))
    kinds = [Bearing(0.05), Range(0.5, exponent=2.0), RSS(4.0, 3.0)]
    net = Network(base, sensors=[kinds[j % 3] for j in range(70)])
    p = rng.uniform(-25, 25, (3000, 2))
    for fn in ("det_fim", "fim", "grad_det_fim", "hess_det_fim", "measurement_fim"):
        whole = getattr(net, fn)(p)
        np.testing.assert_array_equal(whole[:7], getattr(net, fn)(p[:7]), err_msg=fn)
        np.testing.assert_array_equal(whole[2999], getattr(net, fn)(p[2999]), err_msg=fn)
    true = NodeUncertainty(np.full(70, 1.0)).sample(base, rng, 30)
    runs = RunNetwork(net, true)
    paths = rng.uniform(-25, 25, (30, 101, 2))
    det, info = runs.det_fim(paths), runs.measurement_fim(paths)
    for k in range(30):
        own = replace(net, nodes=true[k])
        np.testing.assert_array_equal(det[k], own.det_fim(paths[k]))
        np.testing.assert_array_equal(info[k], own.measurement_fim(paths[k]))


def test_run_network_checks_its_node_sets() -> None:
    net = Network(NODES)
    with pytest.raises(ValidationError, match="true_nodes"):
        RunNetwork(net, np.zeros((4, 2, 2)))
    with pytest.raises(ValidationError, match="true_nodes"):
        RunNetwork(net, np.full((4, 3, 2), np.nan))


# -- planning against node draws ----------------------------------------------------------------
def _ensemble(mode: str, kind: str = "range", draws: int = 8) -> NetworkEnsemble:
    net = Network(NODES) if kind == "range" else _mixed(np.vstack([NODES, [[0.0, 8.0], [9, 1]]]))
    u = NodeUncertainty(np.full(net.n_nodes, 1.0))
    ens = planning_network(net, u, mode, draws, 16.0, seed=3)
    assert isinstance(ens, NetworkEnsemble)
    return ens


@pytest.mark.parametrize("kind", ["range", "mixed"])
def test_expected_is_the_mean_of_the_members(kind: str) -> None:
    ens = _ensemble("expected", kind)
    p = np.random.default_rng(4).uniform(-2, 12, (9, 2))
    for fn in ("det_fim", "grad_det_fim", "hess_det_fim", "fim"):
        direct = np.mean([getattr(m, fn)(p) for m in ens.members], axis=0)
        np.testing.assert_allclose(getattr(ens, fn)(p), direct, rtol=1e-12, atol=1e-300)


def test_worst_is_the_power_mean_and_lies_between_its_bounds() -> None:
    ens = _ensemble("worst", draws=8)
    p = np.random.default_rng(5).uniform(-2, 12, (50, 2))
    f = np.stack([m.det_fim(p) for m in ens.members])
    direct = np.mean(f**16.0, axis=0) ** (1 / 16.0)
    np.testing.assert_allclose(ens.det_fim(p), direct, rtol=1e-12)
    top = f.max(axis=0)
    assert np.all(ens.det_fim(p) <= top * (1 + 1e-12))
    assert np.all(ens.det_fim(p) >= top * 8 ** (-1 / 16) * (1 - 1e-12))
    sharp = replace(ens, power=1000.0)
    np.testing.assert_allclose(sharp.det_fim(p), top, rtol=3e-3)


@pytest.mark.parametrize("mode", ["expected", "worst"])
@pytest.mark.parametrize("kind", ["range", "mixed"])
def test_ensemble_derivatives_match_finite_differences(mode: str, kind: str) -> None:
    ens = _ensemble(mode, kind)
    p = np.random.default_rng(6).uniform(0, 11, (12, 2))
    eps = 1e-5
    eye = np.eye(2)
    g_fd = np.stack(
        [(ens.det_fim(p + eps * e) - ens.det_fim(p - eps * e)) / (2 * eps) for e in eye], -1
    )
    h_fd = np.stack(
        [(ens.grad_det_fim(p + eps * e) - ens.grad_det_fim(p - eps * e)) / (2 * eps) for e in eye],
        -1,
    )
    g, h = ens.grad_det_fim(p), ens.hess_det_fim(p)
    np.testing.assert_allclose(g, g_fd, rtol=1e-5, atol=1e-7 * np.abs(g).max())
    np.testing.assert_allclose(h, h_fd, rtol=1e-4, atol=1e-6 * np.abs(h).max())


@settings(max_examples=25)
@given(
    st.lists(st.floats(0.0, 50.0), min_size=4, max_size=4),
    st.floats(1.0, 64.0),
)
def test_power_mean_weights_are_bounded_and_sum_over_one(values, power) -> None:
    f = np.array(values)[:, None]
    ens = replace(_ensemble("worst", draws=4), power=power)
    mean, c = ens._weights(f)
    assert np.all(np.isfinite(mean)) and np.all(np.isfinite(c))
    assert np.all(c >= 0)
    # dM/df sums to 1 for a homogeneous mean of degree 1 (Euler): sum c_k f_k = M
    np.testing.assert_allclose((c * f).sum(axis=0), mean, rtol=1e-9, atol=1e-12)


def test_nominal_planning_is_the_network_itself() -> None:
    net = Network(NODES)
    u = NodeUncertainty(np.full(3, 1.0))
    assert planning_network(net, u, "nominal") is net
    assert planning_network(net, None, "worst") is net
    assert planning_network(net, NodeUncertainty(np.zeros(3)), "expected") is net
    with pytest.raises(ValidationError, match="nodes"):
        planning_network(net, u, "best")


def test_posterior_information_is_refused_by_an_ensemble() -> None:
    with pytest.raises(LocsecError, match="det_j objective"):
        _ensemble("expected").measurement_fim(np.zeros((1, 2)))


# -- the rollout --------------------------------------------------------------------------------
def _uncertain_letter(std: float = 1.0, **updates):
    scenario = letter_scenario().with_updates({"network.position_std": std, **updates})
    plant = scenario.build_plant()
    return scenario, plant, scenario.build_adversary(plant), scenario.build_start()


def test_the_adversary_measures_and_is_scored_at_each_run_true_nodes() -> None:
    scenario, plant, adversary, start = _uncertain_letter(1.0, **{"network.sigma": 1e-3})
    result = rollout(plant, scenario.build_controller(), adversary, start, runs=20, seed=4)
    assert result.true_nodes is not None and result.true_nodes.shape == (20, 3, 2)
    truth = RunNetwork(plant.network, result.true_nodes)
    # sigma 1e-3: the measurements are the true nodes' ranges (not the nominal ones')
    np.testing.assert_allclose(result.ranges, truth.ranges(result.states[:, 1:, :2]), atol=0.01)
    assert np.abs(result.ranges - plant.network.ranges(result.states[:, 1:, :2])).max() > 0.5
    for k in (0, 7, 19):
        own = replace(plant.network, nodes=result.true_nodes[k])
        want = own.det_fim(result.states[k, :, :2])  # (rounding at 1e-16 of J's scale)
        np.testing.assert_allclose(result.det_j[k], want, rtol=1e-9, atol=1e-12 * want.max())
    # the draws have the stated spread and are the same for every controller (CRN)
    other = rollout(plant, scenario.build_nominal(), adversary, start, runs=20, seed=4)
    np.testing.assert_array_equal(other.true_nodes, result.true_nodes)
    assert 0.6 < np.std(result.true_nodes - plant.network.nodes) < 1.4


def test_observe_refilters_with_the_true_nodes_bit_for_bit() -> None:
    scenario, plant, adversary, start = _uncertain_letter(2.0)
    result = rollout(plant, scenario.build_controller(), adversary, start, runs=10, seed=1)
    again = observe(result, plant, adversary, seed=1)
    np.testing.assert_array_equal(again.estimates, result.estimates)


def test_without_uncertainty_the_rollout_is_unchanged() -> None:
    scenario = letter_scenario()
    plant = scenario.build_plant()
    assert plant.node_uncertainty is None
    adversary, start = scenario.build_adversary(plant), scenario.build_start()
    exact = rollout(plant, scenario.build_controller(), adversary, start, runs=10, seed=2)
    zero = _uncertain_letter(0.0)
    assert zero[1].node_uncertainty is None
    again = rollout(zero[1], zero[0].build_controller(), zero[2], start, runs=10, seed=2)
    assert exact.true_nodes is None
    np.testing.assert_array_equal(again.estimates, exact.estimates)


def test_taylor_steps_down_the_expected_gradient() -> None:
    scenario, plant, _, _ = _uncertain_letter(1.0)
    controller = scenario.build_controller("taylor", 4.5)
    controller = replace(controller, settings=replace(controller.settings, nodes="expected"))
    from locsec.sim.rollout import planning_plant

    plan = planning_plant(plant, controller, seed=0)
    assert isinstance(plan.network, NetworkEnsemble) and len(plan.network.members) == 16
    x = np.array([[1.0, 1.0, 0.5, 0.5], [3.0, 2.0, 0.5, 0.5]])
    pi = np.array([[0.5, 0.5], [0.5, 0.5]])
    delta = controller.decide(plan, 0, x, pi, np.random.default_rng(0)).delta
    p_pred = x[:, :2] + 2 * x[:, 2:] + pi
    grad = np.mean([m.grad_det_fim(p_pred) for m in plan.network.members], axis=0)
    np.testing.assert_allclose(delta, -4.5 * grad / 2, rtol=1e-10)


@pytest.mark.parametrize("mode", ["expected", "worst"])
def test_horizon_plans_against_the_draws(mode: str) -> None:
    scenario, plant, adversary, start = _uncertain_letter(1.0)
    controller = scenario.build_controller("horizon", 4.5, horizon=4)
    planned = replace(controller, settings=replace(controller.settings, nodes=mode))
    a = rollout(plant, controller, adversary, start, runs=10, seed=0)
    b = rollout(plant, planned, adversary, start, runs=10, seed=0)
    assert np.all(np.isfinite(b.deltas)) and b.converged.mean() > 0.9
    assert not np.array_equal(a.deltas, b.deltas)
    np.testing.assert_array_equal(a.true_nodes, b.true_nodes)


# -- scenario files -----------------------------------------------------------------------------
_TABLE = """
[network]
[[network.node]]
position = [5.0, 3.0]
sigma = 1.0
position_std = 0.5
[[network.node]]
position = [5.0, 10.0]
sigma = 1.0
candidates = [[5.0, 10.0], [6.0, 11.0]]
[[network.node]]
position = [10.0, 10.0]
kind = "bearing"
sigma = 0.1
"""


def test_scenario_files_describe_uncertain_nodes() -> None:
    scenario = parse_scenario(_TABLE + '[controller]\nnodes = "worst"\nnode_draws = 4\n')
    u = scenario.build_plant().node_uncertainty
    np.testing.assert_array_equal(u.std, [0.5, 0.0, 0.0])
    np.testing.assert_array_equal(u.candidates[1], [[5.0, 10.0], [6.0, 11.0]])
    assert u.candidates[0] is None and u.candidates[2] is None
    settings = scenario.build_controller().settings
    assert (settings.nodes, settings.node_draws) == ("worst", 4)
    plain = parse_scenario("[network]\nnodes = [[0, 1], [4, 0]]\nposition_std = [1.0, 0.0]\n")
    np.testing.assert_array_equal(plain.build_plant().node_uncertainty.std, [1.0, 0.0])


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("[network]\nnodes = [[0, 1], [4, 0]]\nposition_std = -1.0\n", "network.position_std"),
        ("[network]\nnodes = [[0, 1], [4, 0]]\nposition_std = [1, 2, 3]\n", "network.position_std"),
        (
            _TABLE.replace("position_std = 0.5", "position_std = 0.5\ncandidates = [[1, 1]]"),
            "network.node[0].candidates",
        ),
        (_TABLE + "", None),
        (_TABLE.replace("[network]\n", "[network]\nposition_std = 1.0\n"), "network.position_std"),
        (
            _TABLE + '[controller]\nname = "horizon"\nnodes = "expected"\n'
            'options = { objective = "posterior" }\n',
            "controller.nodes",
        ),
        (_TABLE + '[controller]\nnodes = "mean"\n', "controller.nodes"),
        (_TABLE + "[controller]\nnode_draws = 0\n", "controller.node_draws"),
        (_TABLE + "[controller]\nworst_power = 0.5\n", "controller.worst_power"),
    ],
)
def test_bad_uncertainty_settings_name_the_field(text: str, field: str | None) -> None:
    if field is None:
        parse_scenario(text)  # the table itself is valid
        return
    with pytest.raises(ValidationError) as err:
        parse_scenario(text)
    assert field in str(err.value)


# -- review fixes: the worst node set over the window, coincident candidates, leaks -------------
def _worst_objective(power: float = 16.0):
    scenario, plant, _, _ = _uncertain_letter(1.0)
    from locsec.sim.rollout import planning_plant

    controller = scenario.build_controller("horizon", 4.5, horizon=4)
    controller = replace(
        controller, settings=replace(controller.settings, nodes="worst", worst_power=power)
    )
    plan = planning_plant(plant, controller)
    x = np.array([[0.5, 0.5, 0.5, 0.5], [2.0, 2.0, 0.4, 0.6]])
    pi = plant.policy(1, x)
    return plan, controller.build_objective(plan, 1, x, pi, np.random.default_rng(0), None)


def test_worst_takes_the_worst_node_set_over_the_whole_window() -> None:
    plan, objective = _worst_objective()
    rows = np.arange(2)
    delta = np.random.default_rng(1).normal(0, 0.3, (2, objective.n_deltas, 2))
    pos = objective.plan_positions(delta, rows)
    totals = np.stack([m.det_fim(pos).sum(axis=-1) for m in plan.network.members])
    want = 4.5 * np.mean(totals**16, axis=0) ** (1 / 16)
    np.testing.assert_allclose(objective.secrecy(delta, rows)[0], want, rtol=1e-12)
    # not the sum over the window of each position's worst (an upper bound of it)
    pointwise = 4.5 * plan.network.det_fim(pos).sum(axis=-1)
    assert np.all(pointwise > want)


@pytest.mark.parametrize("power", [1.0, 16.0])
def test_worst_window_objective_derivatives_match_finite_differences(power) -> None:
    _, objective = _worst_objective(power)
    rows = np.arange(2)
    d = np.random.default_rng(2).normal(0, 0.3, (2, objective.n_deltas * 2))
    _, grad = objective(d, rows)
    hess = objective.hessian(d, rows)
    eps = 1e-6
    eye = np.eye(d.shape[1])
    g_fd = np.stack(
        [
            (objective(d + eps * e, rows)[0] - objective(d - eps * e, rows)[0]) / (2 * eps)
            for e in eye
        ],
        -1,
    )
    h_fd = np.stack(
        [
            (objective(d + eps * e, rows)[1] - objective(d - eps * e, rows)[1]) / (2 * eps)
            for e in eye
        ],
        -1,
    )
    np.testing.assert_allclose(grad, g_fd, rtol=1e-6, atol=1e-8 * np.abs(grad).max())
    np.testing.assert_allclose(hess, h_fd, rtol=1e-5, atol=1e-7 * np.abs(hess).max())


@pytest.mark.parametrize("power", [1.0, 1.5, 2.0, 16.0])
def test_worst_hessian_is_finite_where_a_member_det_j_is_zero(power) -> None:
    # two nodes on the x axis: det J = 0 on the axis for the member that keeps them there
    net = Network(np.array([[0.0, 0.0], [10.0, 0.0]]))
    keep = replace(net, nodes=net.nodes)
    moved = replace(net, nodes=net.nodes + np.array([[0.0, 1.0], [0.0, 1.0]]))
    ens = NetworkEnsemble(
        net.nodes, net.sigma, net.rii, members=(keep, moved), mode="worst", power=power
    )
    p = np.array([[5.0, 0.0]])
    assert keep.det_fim(p)[0] == pytest.approx(0.0, abs=1e-12) and moved.det_fim(p)[0] > 0.01
    h = ens.hess_det_fim(p)
    assert np.all(np.isfinite(h))
    eps = 1e-6
    h_fd = np.stack(
        [
            (ens.grad_det_fim(p + eps * e) - ens.grad_det_fim(p - eps * e)) / (2 * eps)
            for e in np.eye(2)
        ],
        -1,
    )
    np.testing.assert_allclose(h, h_fd, rtol=1e-4, atol=1e-6 * np.abs(h_fd).max())


def test_candidates_may_not_coincide_with_another_node() -> None:
    text = _TABLE.replace(
        "candidates = [[5.0, 10.0], [6.0, 11.0]]", "candidates = [[10.0, 10.0], [6.0, 11.0]]"
    )
    with pytest.raises(ValidationError, match=r"node\[1\]\.candidates\[0\]"):
        parse_scenario(text)


def test_the_ensemble_measures_with_the_nominal_nodes() -> None:
    ens = _ensemble("worst")
    net = Network(NODES)
    p = np.array([[1.0, 2.0], [3.0, -1.0]])
    noise = np.random.default_rng(0).standard_normal((2, 3))
    np.testing.assert_array_equal(ens.sample(p, noise=noise), net.sample(p, noise=noise))
    r = net.sample(p, noise=noise)
    np.testing.assert_allclose(ens.log_likelihood(r, p), net.log_likelihood(r, p))


def test_oracle_emulation_is_refused_with_uncertain_nodes() -> None:
    with pytest.raises(ValidationError, match=r"adversary\.emulation"):
        _uncertain_letter(1.0, **{"adversary.emulation": "oracle"})
    scenario, plant, adversary, start = _uncertain_letter(1.0)
    with pytest.raises(ValidationError, match="oracle"):
        rollout(plant, scenario.build_controller(), adversary, start, runs=10, emulation="oracle")


def test_compare_refuses_the_posterior_objective_with_node_draws() -> None:
    from locsec import studies as experiments

    scenario = letter_scenario().with_updates(
        {"network.position_std": 1.0, "controller.nodes": "expected"}
    )
    with pytest.raises(ValidationError, match="objectives"):
        experiments.compare(
            scenario, controllers=("horizon",), objectives=("det_j", "posterior"), runs=10
        )


def test_a_foreign_filter_cannot_watch_uncertain_nodes() -> None:
    pytest.importorskip("stonesoup")
    from locsec.interop.stonesoup import StoneSoupAdversary

    scenario, plant, adversary, start = _uncertain_letter(1.0, **{"adversary.filter": "bootstrap"})
    result = rollout(plant, scenario.build_nominal(), adversary, start, runs=10, seed=0)
    with pytest.raises(ValidationError, match="uncertain nodes"):
        observe(result, plant, StoneSoupAdversary.from_filter(adversary), seed=0)


def test_node_draws_and_filters_check_their_arguments():
    """Node draws and filters once gave raw ValueError/TypeError, NaN nodes, the last candidate
    for a
    negative uniform, a raw MemoryError, and left the weights as they were on a NaN measurement."""
    import numpy as np

    from locsec.config.scenario import letter_scenario
    from locsec.errors import LocsecError
    from locsec.models.uncertain import NodeUncertainty

    scenario = letter_scenario()
    plant = scenario.build_plant()
    nodes = plant.network.nodes
    cands = (None, np.array([[5.0, 10.0], [6.0, 10.0]]), None)
    draws = NodeUncertainty(np.array([0.5, 0.0, 0.5]), cands)
    for count in (-1, 2.5, True):
        with pytest.raises(ValidationError) as err:
            draws.sample(nodes, np.random.default_rng(0), count)
        assert err.value.field == "count"
    with pytest.raises(ValidationError, match="normal"):
        draws.draw(nodes, np.full((3, 2), np.nan), np.zeros(3))
    with pytest.raises(ValidationError, match="uniform"):
        draws.draw(nodes, np.zeros((3, 2)), np.array([0.0, -0.5, 0.0]))
    for name in ("rbpf", "bootstrap"):
        variant = scenario.with_updates({"adversary.filter": name})
        with pytest.raises(LocsecError, match="memory limit"):
            variant.build_adversary(plant, particles=10**12).init(np.random.default_rng(0), 1)
        adv = variant.build_adversary(plant, particles=50)
        state = adv.init(np.random.default_rng(0), 2)
        with pytest.raises(ValidationError) as err:
            adv.step(state, np.zeros((2, 2)), np.full((2, 3), np.nan), np.random.default_rng(1))
        assert err.value.field.startswith("ranges")
