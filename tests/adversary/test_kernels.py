"""The compiled filter step (locsec.adversary.kernels, numba) against the NumPy reference.

Independent checks: NumPy's own generators (the compiled draws must be their numbers bit for
bit), the NumPy filters (the reference: same numbers to rounding, every sensor model, both
filters, uncertain nodes), locsec.core.resampling's systematic scheme (same ancestors), a direct
effective-sample-size computation, and np.exp (the vectorised exp).
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from locsec import memory
from locsec.adversary import FilterState, ParticleFilter, RaoBlackwellisedFilter, kernels
from locsec.config.scenario import letter_scenario, load_scenario
from locsec.core.resampling import _systematic_from
from locsec.core.streams import RunStreams
from locsec.errors import LocsecError, ValidationError
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.network import Network
from locsec.sim.rollout import observe, rollout

numba = pytest.importorskip("numba")  # the `fast` extra; the test extra installs it
compiled = pytest.importorskip("locsec.adversary.numba_filter")

ROOT = Path(__file__).resolve().parents[2]
#: Every sensor model: range (the letter), bearing, RSS, the mixed network (range with
#: distance-dependent noise, bearing, RSS and a TDOA pair), uncertain nodes (one set per run).
SCENARIOS = ("letter", "bearing", "rss", "mixed", "uncertain_nodes")


def scenario(name: str):
    return (
        letter_scenario()
        if name == "letter"
        else load_scenario(ROOT / "scenarios" / f"{name}.toml")
    )


def streams(seed: int, sizes=(10, 10)) -> RunStreams:
    """Two blocks of runs, each its own PCG64 stream (as the rollout makes them)."""
    return RunStreams([np.random.default_rng([seed, b]) for b in range(len(sizes))], list(sizes))


def same_generators(a: RunStreams, b: RunStreams) -> bool:
    return all(
        x.bit_generator.state == y.bit_generator.state
        for x, y in zip(a.generators, b.generators, strict=True)
    )


# -- the random numbers ------------------------------------------------------------------------
@pytest.mark.parametrize("bit", [np.random.PCG64, np.random.MT19937, np.random.Philox])
def test_compiled_draws_are_numpys_numbers(bit):
    # PCG64 is drawn inline (its own LCG and ziggurat), the others through numba's Generator.
    a, b = np.random.Generator(bit(7)), np.random.Generator(bit(7))
    for method, size in (("standard_normal", 300_001), ("random", 1001), ("standard_normal", 5)):
        mine = kernels.draw(a, method, size)
        np.testing.assert_array_equal(mine, getattr(b, method)(size))
    # the generator moved exactly as NumPy's: its state and the next numbers agree too
    assert repr(a.bit_generator.state) == repr(b.bit_generator.state)
    np.testing.assert_array_equal(a.standard_normal(7), b.standard_normal(7))


def test_compiled_draws_keep_the_buffered_32_bit_word():
    a, b = np.random.default_rng(3), np.random.default_rng(3)
    a.integers(0, 2**16, dtype=np.uint32)  # leaves a buffered half word in the PCG64 state
    b.integers(0, 2**16, dtype=np.uint32)
    np.testing.assert_array_equal(kernels.draw(a, "standard_normal", 99), b.standard_normal(99))
    assert a.integers(0, 2**16, dtype=np.uint32) == b.integers(0, 2**16, dtype=np.uint32)


def test_vectorised_exp_is_within_one_unit_in_the_last_place():
    rng = np.random.default_rng(0)
    x = np.concatenate(
        [
            rng.uniform(-746.0, 0.0, 200_000),
            rng.uniform(-1.0, 1.0, 200_000),
            [0.0, -0.0, -np.inf, -745.2, -745.1, -708.4, -708.3, -1e-300, 1e-300, 700.0],
        ]
    )
    mine = np.empty_like(x)
    compiled.fill_exp(x, mine)
    ref = np.exp(x)
    ulps = np.abs(mine.view(np.int64) - ref.view(np.int64))
    assert ulps.max() <= 1
    special = dict(zip(x[-10:], mine[-10:], strict=True))
    assert special[-np.inf] == 0.0 and special[0.0] == 1.0 and special[-745.2] == 0.0


# -- the step against the NumPy reference ------------------------------------------------------
def pair(name: str, filter_name: str, particles: int = 300, **settings):
    """The scenario's adversary with each kernel, and its plant."""
    s = scenario(name).with_updates({"adversary.filter": filter_name})
    plant = s.build_plant()
    base = dataclasses.replace(s.build_adversary(plant, particles=particles), **settings)
    return (
        dataclasses.replace(base, kernel="numpy"),
        dataclasses.replace(base, kernel="numba"),
        plant,
    )


def networks(adversary, plant, runs: int, seed: int = 5):
    """The adversary measuring with each run's own true nodes when they are uncertain."""
    if plant.node_uncertainty is None:
        return adversary, plant.network
    from locsec.models.uncertain import RunNetwork
    from locsec.sim.step import with_true_nodes

    true = plant.node_uncertainty.draw_runs(plant.network.nodes, streams(seed), runs)
    return with_true_nodes(adversary, true), RunNetwork(plant.network, true)


def run_both(name, filter_name, steps=6, runs=20, **settings):
    """Both kernels filtered on the same measurements with the same streams, step by step."""
    ref, fast, plant = pair(name, filter_name, **settings)
    ref, truth_net = networks(ref, plant, runs)
    fast, _ = networks(fast, plant, runs)
    centre = ref.prior_mean + 0.3 * np.random.default_rng(1).standard_normal((runs, 4))
    a, b = ref.init(streams(0), runs, centre), fast.init(streams(0), runs, centre)
    np.testing.assert_array_equal(b.particles, a.particles)  # the prior: the same numbers
    rng = np.random.default_rng(2)
    x = np.tile([1.0, 1.5, 0.5, 0.5], (runs, 1))
    out = []
    for t in range(steps):
        u = rng.normal(0.0, 0.3, (runs, 2))
        x = plant.dynamics.step(x, u, rng.standard_normal((runs, 4)))
        r = truth_net.sample(x[:, :2], noise=rng.standard_normal((runs, plant.network.n_nodes)))
        sa, sb = streams(100 + t), streams(100 + t)
        a, b = ref.step(a, u, r, sa), fast.step(b, u, r, sb)
        assert same_generators(sa, sb), "the kernels drew different amounts of numbers"
        out.append((a, b))
    return ref, fast, out


@pytest.mark.parametrize("filter_name", ["rbpf", "bootstrap"])
@pytest.mark.parametrize("name", SCENARIOS)
def test_compiled_step_equals_the_numpy_step(name, filter_name):
    ref, fast, out = run_both(name, filter_name)
    for a, b in out:
        np.testing.assert_allclose(b.particles, a.particles, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(np.exp(b.log_weights), np.exp(a.log_weights), atol=1e-12)
        np.testing.assert_allclose(b.log_weights, a.log_weights, rtol=1e-9, atol=1e-9)
        if filter_name == "rbpf":
            np.testing.assert_array_equal(b.velocity_covariance, a.velocity_covariance)
        mean, cov = fast.moments(b)
        np.testing.assert_allclose(mean, ref.estimate(a), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(cov, ref.covariance(a), rtol=1e-10, atol=1e-13)


@pytest.mark.parametrize("filter_name", ["rbpf", "bootstrap"])
@pytest.mark.parametrize("settings", [{}, {"roughening": 0.2}, {"resampling": "residual"}])
def test_step_and_moments_equals_step_then_moments(filter_name, settings):
    # The compiled step computes the moments in its own pass: the same numbers as moments()
    # of the state it returns (bit for bit), which equal the NumPy estimate and covariance.
    if filter_name == "rbpf" and "roughening" in settings:
        return
    ref, fast, plant = pair("mixed", filter_name, **settings)
    runs = 20
    a = fast.init(streams(0), runs)
    r = plant.network.sample(np.tile([2.0, 3.0], (runs, 1)), np.random.default_rng(0))
    u = np.full((runs, 2), 0.3)
    for t in range(3):
        b = fast.step(a, u, r, streams(5 + t))
        c, mean, cov = fast.step_and_moments(a, u, r, streams(5 + t))
        np.testing.assert_array_equal(c.particles, b.particles)
        np.testing.assert_array_equal(mean, fast.moments(b)[0])
        np.testing.assert_array_equal(cov, fast.moments(b)[1])
        np.testing.assert_allclose(cov, ref.covariance(b), rtol=1e-10, atol=1e-13)
        _, mean_only, none = fast.step_and_moments(a, u, r, streams(5 + t), covariance=False)
        assert none is None
        np.testing.assert_array_equal(mean_only, mean)
        a = b


@pytest.mark.parametrize(
    "settings",
    [
        {"resampling": "multinomial"},
        {"resampling": "residual"},
        {"roughening": 0.2},
        {"ess_threshold": 1.0},
        {"ess_threshold": 0.0},
        {"input_knowledge": "none"},
    ],
)
def test_compiled_step_equals_numpy_with_other_settings(settings):
    _, _, out = run_both("letter", "bootstrap", **settings)
    for a, b in out:
        np.testing.assert_allclose(b.particles, a.particles, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(b.log_weights, a.log_weights, rtol=1e-9, atol=1e-9)


def test_a_full_motion_noise_factor_equals_numpy():
    # A correlated Q: the noise map is L^T, not a diagonal.
    q = np.array(
        [[2.0, 0.5, 0.3, 0.0], [0.5, 1.0, 0.0, 0.2], [0.3, 0.0, 1.0, 0.1], [0, 0.2, 0.1, 1]]
    )
    net = Network([[5.0, 3.0], [5.0, 10.0], [10.0, 10.0]])
    for kind in (ParticleFilter, RaoBlackwellisedFilter):
        ref = kind(DoubleIntegrator(0.5, 1e-3 * q), net, n_particles=400)
        fast = dataclasses.replace(ref, kernel="numba")
        a, b = ref.init(streams(0), 20), fast.init(streams(0), 20)
        for t in range(4):
            r = net.sample(np.tile([1.0 + t, 2.0], (20, 1)), np.random.default_rng(t))
            u = np.full((20, 2), 0.4)
            a, b = ref.step(a, u, r, streams(9 + t)), fast.step(b, u, r, streams(9 + t))
            np.testing.assert_allclose(b.particles, a.particles, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("kind", [ParticleFilter, RaoBlackwellisedFilter])
def test_range_noise_growing_with_distance_equals_numpy(kind):
    # Exponents 1, 2 and 3: NumPy's power takes its sqrt, identity and general branches.
    from locsec.core.sensing import Range

    sensors = [Range(0.5, exponent=1.0, d0=5.0), Range(0.3, exponent=2.0), Range(0.4, 3.0, 2.0)]
    net = Network([[5.0, 3.0], [5.0, 10.0], [10.0, 10.0]], sensors=sensors)
    ref = kind(DoubleIntegrator(), net, n_particles=400, prior_mean=np.array([1.0, 1.0, 0, 0]))
    fast = dataclasses.replace(ref, kernel="numba")
    a, b = ref.init(streams(0), 20), fast.init(streams(0), 20)
    for t in range(5):
        r = net.sample(np.tile([1.0 + 0.5 * t, 1.5], (20, 1)), np.random.default_rng(t))
        u = np.full((20, 2), 0.5)
        a, b = ref.step(a, u, r, streams(9 + t)), fast.step(b, u, r, streams(9 + t))
        np.testing.assert_allclose(b.particles, a.particles, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(b.log_weights, a.log_weights, rtol=1e-9, atol=1e-9)


def test_same_seed_same_bits_and_chunking_does_not_matter():
    _, fast, _ = pair("mixed", "rbpf")
    runs, u = 20, np.full((20, 2), 0.3)
    r = fast.network.sample(np.tile([2.0, 3.0], (runs, 1)), np.random.default_rng(0))

    def steps(rows, seed_streams):
        state = fast.init(seed_streams(0), len(rows))
        for t in range(4):
            state = fast.step(state, u[rows], r[rows], seed_streams(1 + t))
        return state

    together = steps(np.arange(20), lambda s: streams(s))
    again = steps(np.arange(20), lambda s: streams(s))
    np.testing.assert_array_equal(again.particles, together.particles)
    np.testing.assert_array_equal(again.log_weights, together.log_weights)
    # each block alone, with its own stream: the same bits as the blocks stepped together
    for b in range(2):
        rows = np.arange(10 * b, 10 * b + 10)

        def block(s, b=b):
            return RunStreams([np.random.default_rng([s, b])], [10])

        alone = steps(rows, block)
        np.testing.assert_array_equal(alone.particles, together.particles[rows])
        np.testing.assert_array_equal(alone.log_weights, together.log_weights[rows])


# -- resampling, effective sample size, weights -----------------------------------------------
@pytest.mark.parametrize("concentration", [100.0, 1.0, 0.01])
def test_compiled_systematic_resampling_gives_numpys_ancestors(concentration):
    rng = np.random.default_rng(4)
    runs, n = 30, 2000
    w = rng.dirichlet(np.full(n, concentration), runs)
    u = rng.random(runs)
    ref = _systematic_from(w, u[:, None])
    scratch, owner = np.empty((n, 4)), np.empty(n + 1, dtype=np.int64)
    for i in range(runs):
        x = np.repeat(np.arange(n, dtype=float)[:, None], 4, axis=1)  # particle k holds k
        total = float(np.cumsum(w[i])[-1])
        compiled._systematic(x, w[i], total, u[i], scratch, owner)
        np.testing.assert_array_equal(x[:, 0].astype(np.intp), ref[i])
        # systematic resampling: floor(N w) or ceil(N w) copies of each particle
        copies = np.bincount(x[:, 0].astype(np.intp), minlength=n)
        assert np.all(np.abs(copies - n * w[i]) < 1.0 + 1e-9)


def test_compiled_step_resamples_exactly_the_runs_below_the_threshold():
    # Q = 0 and every particle of a run at one position: the likelihood is the same for all of
    # them, so the normalised weights stay the given ones and their ESS decides.
    net = Network([[5.0, 3.0], [5.0, 10.0]])
    pf = ParticleFilter(
        DoubleIntegrator(1.0, 0.0), net, n_particles=500, ess_threshold=0.5, kernel="numba"
    )
    rng = np.random.default_rng(0)
    runs, n = 12, 500
    w = np.stack([rng.dirichlet(np.full(n, a)) for a in np.geomspace(0.05, 20.0, runs)])
    ess = 1.0 / np.sum(w * w, axis=1)  # direct: 1 / sum w^2
    assert np.any(ess < 0.5 * n) and np.any(ess > 0.5 * n)
    state = FilterState(np.tile([1.0, 2.0, 0.0, 0.0], (runs, n, 1)), np.log(w))
    r = net.sample(np.tile([1.0, 2.0], (runs, 1)), rng)
    out = pf.step(state, np.zeros((runs, 2)), r, np.random.default_rng(1))
    resampled = np.all(out.log_weights == -np.log(n), axis=1)
    np.testing.assert_array_equal(resampled, ess < 0.5 * n)
    np.testing.assert_allclose(np.exp(out.log_weights[~resampled]), w[~resampled], rtol=1e-12)


def test_compiled_step_handles_vanishing_likelihoods_as_numpy_does():
    # Ranges of 1e6 m: every log-likelihood is about -1.5e12, far below the exponent range of a
    # weight but finite (only differences matter). Ranges of 1e200 m: every log-likelihood is
    # -inf, and the run keeps its previous weights (ParticleFilter.reweight). A NaN is refused.
    ref, fast, _ = pair("letter", "bootstrap")
    runs = 4
    a = ref.init(np.random.default_rng(0), runs)
    a = FilterState(a.particles, a.log_weights + np.linspace(-3.0, 0.0, a.log_weights.shape[1]))
    a = FilterState(a.particles, a.log_weights - np.log(np.exp(a.log_weights).sum(1))[:, None])
    for far in (1e6, 1e200):
        r = np.full((runs, 3), far)
        with np.errstate(over="ignore"):  # NumPy's squares of 1e200
            got = [
                pf.step(a, np.zeros((runs, 2)), r, np.random.default_rng(1)) for pf in (ref, fast)
            ]
        np.testing.assert_array_equal(got[1].particles, got[0].particles)
        np.testing.assert_allclose(got[1].log_weights, got[0].log_weights, rtol=1e-12, atol=1e-6)
        assert np.all(np.isfinite(got[1].log_weights))
    np.testing.assert_allclose(got[1].log_weights, a.log_weights, atol=1e-12)  # kept
    with pytest.raises(ValidationError) as err:
        fast.step(a, np.zeros((runs, 2)), np.full((runs, 3), np.nan), np.random.default_rng(1))
    assert err.value.field.startswith("ranges")


# -- rollouts, validation, memory, import ------------------------------------------------------
def test_rollout_with_the_compiled_kernel_equals_numpy_and_does_not_depend_on_chunks():
    s = letter_scenario()
    plant = s.build_plant()
    ctrl = s.build_controller()
    ref = s.build_adversary(plant, particles=300)
    ref = dataclasses.replace(ref, kernel="numpy")
    fast = dataclasses.replace(ref, kernel="numba")
    a = rollout(plant, ctrl, ref, s.build_start(), runs=20, seed=3, workers=1)
    b = rollout(plant, ctrl, fast, s.build_start(), runs=20, seed=3, workers=1)
    c = rollout(plant, ctrl, fast, s.build_start(), runs=20, seed=3, workers=2, chunk_runs=10)
    for field in ("estimates", "emulated", "states", "det_j", "covariances"):
        np.testing.assert_allclose(getattr(b, field), getattr(a, field), rtol=1e-8, atol=1e-10)
        np.testing.assert_array_equal(getattr(c, field), getattr(b, field))
    # observe() gives the rollout's own estimates back bit for bit with the compiled kernel
    np.testing.assert_array_equal(observe(b, plant, fast, 3).estimates, b.estimates)


def test_kernel_settings_resolve_and_are_checked():
    net = Network([[0.0, 1.0]])
    assert ParticleFilter(DoubleIntegrator(), net, kernel="auto").kernel == "numba"
    assert ParticleFilter(DoubleIntegrator(), net).kernel == "numpy"  # the class default
    assert letter_scenario().build_adversary().kernel == "numba"  # the scenarios' default: auto
    with pytest.raises(ValidationError) as err:
        ParticleFilter(DoubleIntegrator(), net, kernel="fortran")
    assert err.value.field == "kernel"
    pf = ParticleFilter(DoubleIntegrator(), net, n_particles=10, kernel="numba")
    state = pf.init(np.random.default_rng(0), 2)
    with pytest.raises(ValidationError) as err:
        pf.step(state, np.zeros((2, 2)), np.ones((2, 1)), np.random.RandomState(0))
    assert err.value.field == "rng"
    with pytest.raises(ValidationError) as err:
        pf.step(state, np.zeros((2, 2)), np.ones((2, 1)), streams(0, sizes=(3,)))
    assert err.value.field == "rng"


def test_a_unicycle_scenario_keeps_numpy_under_auto():
    s = load_scenario(ROOT / "scenarios" / "unicycle.toml")
    assert s.adversary.kernel == "auto"
    assert s.build_adversary().kernel == "numpy"


@pytest.mark.parametrize("filter_name", ["rbpf", "bootstrap"])
def test_the_compiled_filters_refuse_particles_beyond_the_memory_limit(filter_name):
    _, fast, _ = pair("letter", filter_name)
    big = dataclasses.replace(fast, n_particles=10**12)
    with pytest.raises(LocsecError, match="memory limit"):
        big.init(np.random.default_rng(0), 1)
    memory.set_memory_limit(1e-3)
    try:
        with pytest.raises(LocsecError, match="memory limit"):
            dataclasses.replace(fast, n_particles=10**5).init(np.random.default_rng(0), 100)
    finally:
        memory.set_memory_limit(None)


def test_numba_is_imported_only_when_a_compiled_kernel_runs():
    code = (
        "import sys, numpy as np\n"
        "import locsec.cli, locsec.studies, locsec.sim.rollout\n"
        "from locsec.config.scenario import letter_scenario\n"
        "pf = letter_scenario().build_adversary()\n"
        "assert pf.kernel == 'numba' and 'numba' not in sys.modules, 'imported early'\n"
        "pf.step(pf.init(np.random.default_rng(0), 2), np.zeros((2, 2)), np.ones((2, 3)),\n"
        "        np.random.default_rng(1))\n"
        "assert 'numba' in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# -- the study: the same RMSE on the same runs -------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("name", SCENARIOS)
def test_compiled_kernel_rmse_equals_numpy_within_three_paired_se(name):
    """Both kernels re-filter the same 100 nominal runs (observe): the position RMSE, final and
    mean over t, agree within 3 paired standard errors (and, in fact, to rounding)."""
    s = scenario(name)
    plant = s.build_plant()
    ref = dataclasses.replace(s.build_adversary(plant), kernel="numpy")
    fast = dataclasses.replace(ref, kernel="numba")
    result = rollout(plant, s.build_nominal(), ref, s.build_start(), runs=100, seed=0)
    a = observe(result, plant, ref, 0, smooth=False)
    b = observe(result, plant, fast, 0, smooth=False)
    ea = np.sum((a.estimates[..., :2] - a.states[..., :2]) ** 2, axis=-1)
    eb = np.sum((b.estimates[..., :2] - b.states[..., :2]) ** 2, axis=-1)
    ra, rb = np.sqrt(ea.mean(axis=0)), np.sqrt(eb.mean(axis=0))
    per_run = (eb - ea) / (ra + rb)  # delta method: (e_b^2 - e_a^2) / (2 RMSE)
    n = ea.shape[0]
    final_se = per_run[:, -1].std(ddof=1) / np.sqrt(n)
    mean_se = per_run[:, 1:].mean(axis=1).std(ddof=1) / np.sqrt(n)
    final, mean = rb[-1] - ra[-1], rb[1:].mean() - ra[1:].mean()
    assert abs(final) <= 3 * final_se + 1e-12, (final, final_se)
    assert abs(mean) <= 3 * mean_se + 1e-12, (mean, mean_se)
    assert abs(final) < 1e-6 * ra[-1]  # to rounding
