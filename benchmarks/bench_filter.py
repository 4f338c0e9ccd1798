"""The adversary's particle filter step, both filters and both kernels, against Stone Soup and
against the time of its random draws alone.

What is measured
----------------
One ``step`` (predict with the known input, update with the three range measurements,
systematic resampling of the runs whose effective sample size is below ``0.5 N``) of the
Rao-Blackwellised filter (:class:`locsec.adversary.RaoBlackwellisedFilter`, the default) and of
the bootstrap filter (:class:`locsec.adversary.ParticleFilter`), each with the NumPy kernel
(the reference) and the compiled one (``kernel="numba"``,
:func:`locsec.adversary.kernels.fused_step`), on the letter scenario, batched over ``R = 100``
Monte Carlo runs, ``N = 1e3, 1e4, 1e5`` particles per run, drawing from
:class:`locsec.core.streams.RunStreams` of 10 blocks of 10 runs (the rollout's streams):

- ``one_thread``: one call over all 100 runs;
- ``two_threads``: the runs in two halves of 50, each with its own streams, stepped at once in
  a ``ThreadPoolExecutor(2)`` (how :func:`locsec.sim.rollout.rollout` uses two cores);
- ``peak_step_mib``: the peak memory allocated during one step (``tracemalloc``, which sees
  NumPy's arrays, the compiled kernel's outputs and scratch rows included), beside the size of
  the state it starts from.

The ceiling (``draws``): the random numbers of the same step alone, the same count and shapes
from the same kind of streams: ``(R, N, m)`` standard normals (``m = 2`` for the
Rao-Blackwellised filter, 4 for the bootstrap one) and ``(R, 1)`` uniforms, into fresh arrays,

- ``numpy``: by NumPy's ``Generator`` (what the NumPy kernel draws, and what any
  implementation that draws these streams with NumPy needs at least, as
  ``benchmarks/bench_envs.py``'s ceiling);
- ``kernel``: by the compiled kernels' own inline PCG64 and ziggurat (the same numbers,
  :func:`locsec.adversary.kernels.draw`), the fastest way here to make these exact streams.

``over_draws`` is the step time over the draws-alone time (1: the step costs no more than its
random numbers).

How
---
A truth trajectory of the letter scenario (nominal inputs, disturbance ``Q``, noisy ranges) is
simulated with a fixed seed for all runs; each filter is run along it and its state before each
of the first ``steps`` measurements kept. Each kept state is stepped ``repeats`` times (after
one untimed warm-up call; the compiled kernels are compiled and cached beforehand) and the
median wall time taken (:func:`common.median_seconds`); the variants (4 filters, 4 draws) are
timed in turn state by state, so that they share the machine's load; the step time is the mean
of these medians over the kept states. Throughput is ``R * N`` particle-steps over it. Thread
CPU time is recorded beside the wall time (``cpu_seconds``): on a loaded machine the wall time
includes waiting for a core.

Stone Soup (``stonesoup``) runs the letter's bootstrap filter one track at a time:
``ParticlePredictor`` with a ``CombinedLinearGaussianTransitionModel`` of two
``LinearGaussianTimeInvariantTransitionModel`` blocks ``F = [[1, dt], [0, 1]]``, ``Q = 1e-4 I``
(Stone Soup's state order is ``(x, vx, y, vy)``), the same known input through a
``LinearControlModel``, a ``ParticleUpdater`` with a small ``NonLinearGaussianMeasurement``
subclass returning the three ranges, and an ``ESSResampler`` (threshold ``N / 2``) around
``SystematicResampler``. It is timed on one track from the same kind of kept states (the
predictor's LRU cache cleared before each call) and scaled to ``R = 100`` runs; also two tracks
in two threads. Ratios: each locsec variant's particle-steps per second over Stone Soup's, one
thread against one.

``observe`` (the issue's outside measurement): the wall time of :func:`locsec.sim.rollout.observe`
(``smooth=False``) re-filtering the 100 runs of one recorded nominal rollout of the letter
(initialisation, every step and the estimate and covariance after each), per filter and kernel,
and of Stone Soup's :class:`~locsec.interop.stonesoup.StoneSoupAdversary` on 3 of its runs, as
particle-steps per second (one timing each).

Agreement: ``kernel_agreement`` re-filters 100 nominal runs of every example network (letter,
bearing, RSS, mixed, uncertain nodes) with both kernels of both filters (``observe``): the
paired position-RMSE difference, final and mean over t, in paired standard errors;
``stonesoup_agreement``: the bootstrap filter and Stone Soup on 30 independent letter truths
(10 with ``--quick``), the per-step RMSE difference in standard errors.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import os
import time
import tracemalloc
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from common import median_seconds, write_results
from locsec.adversary import ParticleFilter, effective_sample_size, kernels
from locsec.config.scenario import letter_scenario, load_scenario
from locsec.core.streams import RunStreams
from locsec.models.plant import Plant
from locsec.sim.rollout import observe, rollout

RUNS = 100
BLOCK = 10
#: Stone Soup's state order (x, vx, y, vy) from locsec's (px, py, vx, vy).
TO_SS = [0, 2, 1, 3]
TARGET_RATE = 1.5e7
TARGET_RATIO = 5.0
TARGET_OVER_DRAWS = 2.0
EPOCH = datetime.datetime(2000, 1, 1)
FILTERS = ("rbpf", "bootstrap")
KERNELS = ("numpy", "numba")
ROOT = Path(__file__).resolve().parents[1]


# -- the letter truth ------------------------------------------------------------------------
def letter_truth(plant: Plant, start: np.ndarray, runs: int, seed: int) -> dict[str, np.ndarray]:
    """Nominal inputs ``(R, T, 2)``, true states ``(R, T+1, 4)`` and ranges ``(R, T, S)``."""
    rng = np.random.default_rng(seed)
    steps = plant.steps
    states = np.empty((runs, steps + 1, 4))
    inputs = np.empty((runs, steps, 2))
    ranges = np.empty((runs, steps, plant.network.n_nodes))
    states[:, 0] = start
    for t in range(steps):
        inputs[:, t] = plant.policy(t, states[:, t])
        noise = rng.standard_normal((runs, 4))
        states[:, t + 1] = plant.dynamics.step(states[:, t], inputs[:, t], noise)
        ranges[:, t] = plant.network.sample(states[:, t + 1, :2], rng)
    return {"states": states, "inputs": inputs, "ranges": ranges}


# -- locsec ------------------------------------------------------------------------------------
def build(scenario: Any, plant: Plant, filter_name: str, kernel: str, n: int) -> ParticleFilter:
    """The letter's adversary as ``filter_name`` with ``kernel`` and ``n`` particles."""
    base = scenario.with_updates({"adversary.filter": filter_name})
    return dataclasses.replace(base.build_adversary(plant, particles=n), kernel=kernel)


def streams(seed: int, runs: int) -> RunStreams:
    """The rollout's layout: one PCG64 stream per block of 10 runs."""
    sizes = [BLOCK] * (runs // BLOCK)
    return RunStreams([np.random.default_rng([seed, b]) for b in range(len(sizes))], sizes)


def snapshots(pf: ParticleFilter, truth: dict[str, np.ndarray], steps: int) -> list[Any]:
    """The filter state before each of the first ``steps`` steps (all runs)."""
    state = pf.init(streams(1, RUNS), RUNS)
    out = []
    for t in range(steps):
        out.append(state)
        state = pf.step(state, truth["inputs"][:, t], truth["ranges"][:, t], streams(2 + t, RUNS))
    return out


def halves(state: Any) -> list[Any]:
    """The runs of ``state`` in two equal consecutive groups (same state type)."""
    return [type(state)(*(np.array_split(f, 2)[k] for f in state)) for k in range(2)]


def timed(fn: Any, repeats: int) -> tuple[float, float]:
    """Median wall time and median thread CPU time of ``fn()`` (after a warm-up call)."""
    fn()
    wall, cpu = [], []
    for _ in range(repeats):
        c, t = time.thread_time(), time.perf_counter()
        fn()
        wall.append(time.perf_counter() - t)
        cpu.append(time.thread_time() - c)
    return float(np.median(wall)), float(np.median(cpu))


def numpy_draws(rng: RunStreams, n: int, m: int) -> None:
    rng.standard_normal((RUNS, n, m))
    rng.random((RUNS, 1))


def kernel_draws(rng: RunStreams, n: int, m: int) -> None:
    for gen, size in zip(rng.generators, rng.sizes, strict=True):
        kernels.draw(gen, "standard_normal", (size, n, m))
        kernels.draw(gen, "random", (size, 1))


def peak_step_mib(pf: ParticleFilter, state: Any, u: np.ndarray, r: np.ndarray) -> float:
    """Peak memory (MiB) allocated during one step, by ``tracemalloc``."""
    rng = streams(99, RUNS)
    tracemalloc.start()
    tracemalloc.reset_peak()
    pf.step(state, u, r, rng)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / 2**20


def bench_size(
    scenario: Any, plant: Plant, truth: dict, n: int, steps: int, repeats: int
) -> dict[str, Any]:
    """Every filter, kernel and draws-alone variant at ``n`` particles, interleaved."""
    u, r = truth["inputs"], truth["ranges"]
    filters = {
        f"{f}_{k}": build(scenario, plant, f, k, n)
        for f in FILTERS
        for k in KERNELS
        if k == "numpy" or kernels.available()
    }
    snaps = {name: snapshots(pf, truth, steps) for name, pf in filters.items()}
    rngs = {name: streams(50, RUNS) for name in filters}
    pairs = {name: [streams(60, RUNS // 2), streams(61, RUNS // 2)] for name in filters}
    draws: dict[str, Any] = {}
    for f in FILTERS:
        m = 2 if f == "rbpf" else 4
        draws[f"{f}_draws_numpy"] = (numpy_draws, m)
        if kernels.available():
            draws[f"{f}_draws_kernel"] = (kernel_draws, m)
    one: dict[str, list[tuple[float, float]]] = {k: [] for k in [*filters, *draws]}
    two: dict[str, list[float]] = {k: [] for k in filters}
    with ThreadPoolExecutor(2) as pool:
        for t in range(steps):
            for name, pf in filters.items():
                s = snaps[name][t]
                one[name].append(
                    timed(
                        lambda pf=pf, s=s, t=t, g=rngs[name]: pf.step(s, u[:, t], r[:, t], g),
                        repeats,
                    )
                )
                parts = halves(s)
                uh, rh = np.array_split(u[:, t], 2), np.array_split(r[:, t], 2)

                def both(pf=pf, parts=parts, uh=uh, rh=rh, g=pairs[name]) -> list[Any]:
                    return list(pool.map(lambda k: pf.step(parts[k], uh[k], rh[k], g[k]), range(2)))

                two[name].append(median_seconds(both, repeats))
            for name, (fn, m) in draws.items():
                g = streams(70, RUNS)
                one[name].append(timed(lambda fn=fn, g=g, m=m: fn(g, n, m), repeats))
    work = RUNS * n
    out: dict[str, Any] = {"particles": n, "runs": RUNS}
    for name in one:
        wall = float(np.mean([w for w, _ in one[name]]))
        cpu = float(np.mean([c for _, c in one[name]]))
        row: dict[str, Any] = {
            "one_thread": {
                "step_seconds": wall,
                "step_seconds_by_step": [w for w, _ in one[name]],
                "cpu_seconds": cpu,
                "particle_steps_per_second": work / wall,
                "particle_steps_per_cpu_second": work / cpu,
            }
        }
        if name in two:
            two_s = float(np.mean(two[name]))
            row["two_threads"] = {
                "step_seconds": two_s,
                "particle_steps_per_second": work / two_s,
                "speedup_over_one_thread": wall / two_s,
            }
            pf = filters[name]
            row["peak_step_mib"] = max(
                peak_step_mib(pf, snaps[name][t], u[:, t], r[:, t]) for t in range(steps)
            )
            s0 = snaps[name][0]
            row["state_mib"] = (s0.particles.nbytes + s0.log_weights.nbytes) / 2**20
            row["resampled_fraction_by_step"] = [
                resampled_fraction(pf, snaps[name][t], u[:, t], r[:, t]) for t in range(steps)
            ]
        out[name] = row
    for f in FILTERS:
        for k in KERNELS:
            name = f"{f}_{k}"
            if name not in out:
                continue
            step = out[name]["one_thread"]
            for d in ("numpy", "kernel"):
                ceiling = out.get(f"{f}_draws_{d}")
                if ceiling is not None:
                    c = ceiling["one_thread"]
                    step[f"over_draws_{d}"] = step["step_seconds"] / c["step_seconds"]
                    step[f"over_draws_{d}_cpu"] = step["cpu_seconds"] / c["cpu_seconds"]
    return out


def resampled_fraction(pf: ParticleFilter, state: Any, u: np.ndarray, r: np.ndarray) -> float:
    """Fraction of runs whose ESS falls below the threshold in this step (NumPy reference)."""
    ref = dataclasses.replace(pf, kernel="numpy")
    updated = ref.update(ref.predict(state, u, streams(98, RUNS)), r)
    ess = effective_sample_size(np.exp(updated.log_weights))
    return float(np.mean(ess < pf.ess_threshold * pf.n_particles))


# -- observe: re-filtering a recorded rollout, as measured from outside ---------------------------
def bench_observe(scenario: Any, plant: Plant, n: int, stonesoup_runs: int) -> dict[str, Any]:
    """``observe`` of one recorded nominal rollout by each filter and kernel (100 runs) and by
    Stone Soup (``stonesoup_runs`` of them): particle-steps per second, one timing each."""
    small = build(scenario, plant, "rbpf", "numpy", 200)
    result = rollout(plant, scenario.build_nominal(), small, scenario.build_start(), RUNS, seed=0)
    out: dict[str, Any] = {"particles": n, "runs": RUNS, "steps": plant.steps}
    for f in FILTERS:
        for k in KERNELS:
            if k == "numba" and not kernels.available():
                continue
            pf = build(scenario, plant, f, k, n)
            c, tic = time.process_time(), time.perf_counter()
            observe(result, plant, pf, 0, smooth=False)
            wall, cpu = time.perf_counter() - tic, time.process_time() - c
            work = RUNS * plant.steps * n
            out[f"{f}_{k}"] = {
                "wall_seconds": wall,
                "cpu_seconds": cpu,
                "particle_steps_per_second": work / wall,
            }
    try:
        from locsec.interop.stonesoup import StoneSoupAdversary
    except ImportError:  # pragma: no cover
        return out
    boot = build(scenario, plant, "bootstrap", "numpy", n)
    twin = StoneSoupAdversary.from_filter(boot)
    part = _runs_of(result, stonesoup_runs)
    tic = time.perf_counter()
    observe(part, plant, twin, 0, smooth=False)
    wall = time.perf_counter() - tic
    out["stonesoup"] = {
        "runs": stonesoup_runs,
        "wall_seconds": wall,
        "particle_steps_per_second": stonesoup_runs * plant.steps * n / wall,
    }
    for name in [k for k in out if k.endswith(("_numpy", "_numba"))]:
        out[name]["over_stonesoup"] = (
            out[name]["particle_steps_per_second"] / out["stonesoup"]["particle_steps_per_second"]
        )
    return out


def _runs_of(result: Any, runs: int) -> Any:
    """The first ``runs`` runs of a rollout (every per-run field cut)."""
    fields = {}
    for f in dataclasses.fields(result):
        value = getattr(result, f.name)
        if isinstance(value, np.ndarray) and value.ndim and value.shape[0] == result.runs:
            fields[f.name] = value[:runs]
    return dataclasses.replace(result, **fields)


# -- the compiled kernel against NumPy on every example network ---------------------------------
def kernel_agreement(runs: int) -> dict[str, Any]:
    """Paired RMSE difference (compiled minus NumPy) on the same nominal runs, in paired SE."""
    out: dict[str, Any] = {}
    worst = 0.0
    for name in ("letter", "bearing", "rss", "mixed", "uncertain_nodes"):
        s = (
            letter_scenario()
            if name == "letter"
            else load_scenario(ROOT / "scenarios" / f"{name}.toml")
        )
        plant = s.build_plant()
        for f in FILTERS:
            ref = build(s, plant, f, "numpy", s.adversary.particles)
            result = rollout(plant, s.build_nominal(), ref, s.build_start(), runs, seed=0)
            a = observe(result, plant, ref, 0, smooth=False)
            b = observe(result, plant, dataclasses.replace(ref, kernel="numba"), 0, smooth=False)
            row = paired(b, a)
            row["max_abs_estimate_difference_m"] = float(
                np.abs(b.estimates[..., :2] - a.estimates[..., :2]).max()
            )
            worst = max(worst, abs(row["final_in_se"]), abs(row["mean_in_se"]))
            out[f"{name}_{f}"] = row
    out["largest_paired_difference_in_se"] = worst
    out["agree_within_3_se"] = bool(worst <= 3.0)
    return out


def paired(b: Any, a: Any) -> dict[str, float]:
    """RMSE(b) - RMSE(a), final and mean over t = 1..T, with the paired SE (delta method)."""
    ea = np.sum((a.estimates[..., :2] - a.states[..., :2]) ** 2, axis=-1)
    eb = np.sum((b.estimates[..., :2] - b.states[..., :2]) ** 2, axis=-1)
    ra, rb = np.sqrt(ea.mean(axis=0)), np.sqrt(eb.mean(axis=0))
    per_run = (eb - ea) / (ra + rb)
    n = ea.shape[0]
    final_se = float(per_run[:, -1].std(ddof=1) / np.sqrt(n))
    mean_se = float(per_run[:, 1:].mean(axis=1).std(ddof=1) / np.sqrt(n))
    final, mean = float(rb[-1] - ra[-1]), float(rb[1:].mean() - ra[1:].mean())
    return {
        "final_rmse_numpy": float(ra[-1]),
        "final_rmse_numba": float(rb[-1]),
        "final_difference": final,
        "final_paired_se": final_se,
        "final_in_se": final / final_se if final_se > 0 else 0.0,
        "mean_difference": mean,
        "mean_paired_se": mean_se,
        "mean_in_se": mean / mean_se if mean_se > 0 else 0.0,
    }


# -- Stone Soup -------------------------------------------------------------------------------
class StoneSoupFilter:
    """The letter's bootstrap filter assembled from Stone Soup components (one track)."""

    def __init__(self, plant: Plant, scenario: Any, n: int) -> None:
        from stonesoup.base import Property
        from stonesoup.models.control.linear import LinearControlModel
        from stonesoup.models.measurement.nonlinear import NonLinearGaussianMeasurement
        from stonesoup.models.transition.linear import (
            CombinedLinearGaussianTransitionModel,
            LinearGaussianTimeInvariantTransitionModel,
        )
        from stonesoup.predictor.particle import ParticlePredictor
        from stonesoup.resampler.particle import ESSResampler, SystematicResampler
        from stonesoup.types.array import StateVectors

        class RangesToNodes(NonLinearGaussianMeasurement):
            """Ranges ``||p - q_j||`` to fixed nodes, Gaussian noise ``noise_covar``."""

            nodes: np.ndarray = Property(doc="Node positions, shape (S, 2)")

            @property
            def ndim_meas(self) -> int:
                return int(self.nodes.shape[0])

            def function(self, state: Any, noise: Any = False, **kwargs: Any) -> Any:
                sv = np.asarray(state.state_vector, dtype=float)
                dx = sv[0][None, :] - self.nodes[:, 0, None]
                dy = sv[2][None, :] - self.nodes[:, 1, None]
                out = np.sqrt(dx * dx + dy * dy)
                if isinstance(noise, bool) and noise:
                    noise = self.rvs(num_samples=out.shape[1], **kwargs)
                if not isinstance(noise, bool):
                    out = out + np.asarray(noise)
                return StateVectors(out)

        from stonesoup.updater.particle import ParticleUpdater

        dyn, net = plant.dynamics, plant.network
        q = np.asarray(dyn.q)
        if np.count_nonzero(q - np.diag(np.diag(q))):
            raise ValueError("the Stone Soup comparison assumes a diagonal Q")
        qd = np.diag(q)
        blocks = [
            LinearGaussianTimeInvariantTransitionModel(
                transition_matrix=np.array([[1.0, dyn.dt], [0.0, 1.0]]),
                covariance_matrix=np.diag([qd[axis], qd[axis + 2]]),
            )
            for axis in (0, 1)
        ]
        control = LinearControlModel(
            control_matrix=np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
        )
        self.measurement = RangesToNodes(
            ndim_state=4,
            mapping=(0, 2),
            noise_covar=np.diag(np.asarray(net.sigma) ** 2),
            nodes=np.asarray(net.nodes, dtype=float),
        )
        self.predictor = ParticlePredictor(
            CombinedLinearGaussianTransitionModel(blocks), control_model=control
        )
        self.updater = ParticleUpdater(
            self.measurement,
            # ESSResampler fixes its default threshold at the first call: give it explicitly.
            resampler=ESSResampler(threshold=0.5 * n, resampler=SystematicResampler()),
        )
        self.adversary = build(scenario, plant, "bootstrap", "numpy", n)
        self.dt = dyn.dt
        self.n = n

    def init(self, rng: np.random.Generator) -> Any:
        from stonesoup.types.array import StateVectors
        from stonesoup.types.state import ParticleState

        pf, n = self.adversary, self.n
        z = rng.standard_normal((n, 4))
        x = (pf.prior_mean + z * pf.prior_std)[:, TO_SS].T
        return ParticleState(StateVectors(x), log_weight=np.full(n, -np.log(n)), timestamp=EPOCH)

    def step(self, prior: Any, t: int, u: np.ndarray, r: np.ndarray) -> Any:
        """Step ``t -> t+1`` with input ``u`` ``(2,)`` and ranges ``r`` ``(S,)``."""
        from stonesoup.predictor.particle import ParticlePredictor
        from stonesoup.types.array import StateVector
        from stonesoup.types.detection import Detection
        from stonesoup.types.hypothesis import SingleHypothesis
        from stonesoup.types.state import State

        ParticlePredictor.predict.__wrapped__.cache_clear()  # no cache hits when re-timed
        when = EPOCH + datetime.timedelta(seconds=(t + 1) * self.dt)
        prediction = self.predictor.predict(
            prior, timestamp=when, control_input=State(StateVector(np.asarray(u, dtype=float)))
        )
        detection = Detection(
            StateVector(np.asarray(r, dtype=float)),
            timestamp=when,
            measurement_model=self.measurement,
        )
        return self.updater.update(SingleHypothesis(prediction, detection))

    @staticmethod
    def position(state: Any) -> np.ndarray:
        """Weighted mean position ``(px, py)``."""
        w = np.exp(np.asarray(state.log_weight, dtype=float))
        sv = np.asarray(state.state_vector, dtype=float)
        mean = sv @ (w / w.sum())
        return mean[[0, 2]]


def bench_stonesoup(
    plant: Plant, scenario: Any, truth: dict, n: int, steps: int, repeats: int, budget: float
) -> dict[str, Any]:
    """Stone Soup step time on one track (and two tracks in two threads), scaled to R runs."""
    ss = StoneSoupFilter(plant, scenario, n)
    u, r = truth["inputs"], truth["ranges"]
    np.random.seed(5)  # noqa: NPY002 (Stone Soup draws from the global generator)
    rng = np.random.default_rng(6)
    tracks = []
    for run in (0, 1):
        state = ss.init(rng)
        snaps = []
        for t in range(steps):
            snaps.append(state)
            state = ss.step(state, t, u[run, t], r[run, t])
        tracks.append(snaps)
    tic = time.perf_counter()
    ss.step(tracks[0][0], 0, u[0, 0], r[0, 0])
    probe = time.perf_counter() - tic
    calls = steps * (repeats + 1)
    if probe * calls * 2 > budget:
        return {"particles": n, "skipped": f"one step took {probe:.2f} s; budget {budget:.0f} s"}
    one, two = [], []
    with ThreadPoolExecutor(2) as pool:
        for t in range(steps):
            one.append(
                median_seconds(lambda t=t: ss.step(tracks[0][t], t, u[0, t], r[0, t]), repeats)
            )

            def both(t: int = t) -> list[Any]:
                return list(
                    pool.map(lambda k: ss.step(tracks[k][t], t, u[k, t], r[k, t]), range(2))
                )

            two.append(median_seconds(both, repeats))
    one_s, two_s = float(np.mean(one)), float(np.mean(two))
    return {
        "particles": n,
        "one_track_step_seconds": one_s,
        "one_track_step_seconds_by_step": one,
        "runs_scaled_to": RUNS,
        "step_seconds_for_100_runs": RUNS * one_s,
        "one_thread": {"particle_steps_per_second": n / one_s},
        "two_threads": {
            "two_track_step_seconds": two_s,
            "particle_steps_per_second": 2 * n / two_s,
        },
    }


# -- agreement ------------------------------------------------------------------------------
def agreement(plant: Plant, scenario: Any, n: int, repeats: int) -> dict[str, Any]:
    """Position RMSE per step of both filters on the same ``repeats`` truths."""
    ss = StoneSoupFilter(plant, scenario, n)
    start = scenario.build_start()
    truth = letter_truth(plant, start, repeats, seed=100)
    steps = plant.steps
    pf = build(scenario, plant, "bootstrap", "numpy", n)  # Stone Soup's filter: bootstrap
    rng = np.random.default_rng(101)
    state = pf.init(rng, repeats)
    err_ls = np.empty((repeats, steps))
    for t in range(steps):
        state = pf.step(state, truth["inputs"][:, t], truth["ranges"][:, t], rng)
        est = pf.estimate(state)[:, :2]
        err_ls[:, t] = np.linalg.norm(est - truth["states"][:, t + 1, :2], axis=1)
    np.random.seed(102)  # noqa: NPY002 (Stone Soup draws from the global generator)
    rng_ss = np.random.default_rng(103)
    err_ss = np.empty((repeats, steps))
    for run in range(repeats):
        state_ss = ss.init(rng_ss)
        for t in range(steps):
            state_ss = ss.step(state_ss, t, truth["inputs"][run, t], truth["ranges"][run, t])
            diff = ss.position(state_ss) - truth["states"][run, t + 1, :2]
            err_ss[run, t] = np.linalg.norm(diff)

    def rmse_and_se(err: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mse = np.mean(err**2, axis=0)
        se_mse = np.std(err**2, axis=0, ddof=1) / np.sqrt(repeats)
        rmse = np.sqrt(mse)
        return rmse, se_mse / (2 * rmse)  # delta method

    rmse_ls, se_ls = rmse_and_se(err_ls)
    rmse_ss, se_ss = rmse_and_se(err_ss)
    z = (rmse_ls - rmse_ss) / np.sqrt(se_ls**2 + se_ss**2)
    paired = err_ls**2 - err_ss**2
    z_paired = paired.mean(axis=0) / (paired.std(axis=0, ddof=1) / np.sqrt(repeats))
    return {
        "particles": n,
        "repeats": repeats,
        "steps": steps,
        "truth": "independent letter truths (nominal inputs, seed 100), same for both filters",
        "locsec_rmse_by_step": rmse_ls.tolist(),
        "locsec_rmse_se_by_step": se_ls.tolist(),
        "stonesoup_rmse_by_step": rmse_ss.tolist(),
        "stonesoup_rmse_se_by_step": se_ss.tolist(),
        "z_by_step": z.tolist(),
        "paired_mse_z_by_step": z_paired.tolist(),
        "max_abs_z": float(np.max(np.abs(z))),
        "agree_within_3_se": bool(np.all(np.abs(z) < 3.0)),
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, a few seconds")
    parser.add_argument("--repeats", type=int, default=3, help="timed calls per kept state")
    parser.add_argument("--steps", type=int, default=3, help="kept filter states timed")
    args = parser.parse_args(argv)
    load = os.getloadavg()[0]
    scenario = letter_scenario()
    plant = scenario.build_plant()
    truth = letter_truth(plant, scenario.build_start(), RUNS, seed=0)
    sizes = [1_000, 10_000] if args.quick else [1_000, 10_000, 100_000]
    steps = 1 if args.quick else args.steps
    repeats = 1 if args.quick else args.repeats
    if kernels.available():  # compile (or load from the cache) outside the timings
        for f in FILTERS:
            pf = build(scenario, plant, f, "numba", 10)
            pf.moments(pf.step(pf.init(streams(0, 10), 10), truth["inputs"][:10, 0],
                               truth["ranges"][:10, 0], streams(1, 10)))  # fmt: skip
            kernel_draws(streams(0, 10), 1, 2)

    variants = {str(n): bench_size(scenario, plant, truth, n, steps, repeats) for n in sizes}
    ss = {
        str(n): bench_stonesoup(plant, scenario, truth, n, steps, repeats, budget=60.0)
        for n in sizes
    }
    ratios: dict[str, Any] = {}
    for n, rows in variants.items():
        theirs = ss.get(n, {})
        if "one_thread" not in theirs:
            continue
        ss1 = theirs["one_thread"]["particle_steps_per_second"]
        ss2 = theirs["two_threads"]["particle_steps_per_second"]
        ratios[n] = {
            name: {
                "one_thread_vs_one_thread": row["one_thread"]["particle_steps_per_second"] / ss1,
                "two_threads_vs_two_threads": row["two_threads"]["particle_steps_per_second"] / ss2,
            }
            for name, row in rows.items()
            if isinstance(row, dict) and "two_threads" in row
        }
    outside = {
        str(n): bench_observe(scenario, plant, n, stonesoup_runs=3)
        for n in (sizes if not args.quick else sizes[:1])
    }
    agree = kernel_agreement(20 if args.quick else RUNS) if kernels.available() else {}
    check = agreement(plant, scenario, 1_000 if args.quick else 10_000, 10 if args.quick else 30)

    met: dict[str, Any] = {}
    for name in ("rbpf_numba", "bootstrap_numba", "rbpf_numpy", "bootstrap_numpy"):
        for n, rows in variants.items():
            row = rows.get(name)
            if row is None:
                continue
            one = row["one_thread"]
            ratio = ratios.get(n, {}).get(name, {}).get("one_thread_vs_one_thread")
            met[f"{name}_N{n}"] = {
                "speedup_over_stonesoup_one_thread": ratio,
                "speedup_met": None if ratio is None else bool(ratio >= TARGET_RATIO),
                "over_draws_numpy": one.get("over_draws_numpy"),
                "within_2x_of_numpy_draws": None
                if "over_draws_numpy" not in one
                else bool(one["over_draws_numpy"] <= TARGET_OVER_DRAWS),
                "over_draws_kernel": one.get("over_draws_kernel"),
                "within_2x_of_kernel_draws": None
                if "over_draws_kernel" not in one
                else bool(one["over_draws_kernel"] <= TARGET_OVER_DRAWS),
            }
            if n == "10000":
                rate = one["particle_steps_per_second"]
                met[f"{name}_N{n}"]["rate_met"] = bool(rate >= TARGET_RATE)
    results = {
        "quick": args.quick,
        "load_average_1m_at_start": load,
        "load_average_1m_at_end": os.getloadavg()[0],
        "scenario": "letter",
        "runs": RUNS,
        "timed_states": steps,
        "repeats": repeats,
        "stonesoup_input": (
            "the same known input as locsec, added to the velocities by a LinearControlModel"
        ),
        "stonesoup_transition": "two LinearGaussianTimeInvariantTransitionModel blocks "
        "F=[[1,dt],[0,1]], Q=1e-4 I (locsec's Q), combined",
        "variants": variants,
        "stonesoup": ss,
        "ratio_over_stonesoup": ratios,
        "observe": outside,
        "kernel_agreement": agree,
        "agreement": check,
        "targets": {
            "particle_steps_per_second_at_R100_N1e4": TARGET_RATE,
            "speedup_over_stonesoup": TARGET_RATIO,
            "step_over_draws_alone": TARGET_OVER_DRAWS,
            "met": met,
        },
    }
    write_results("filter", results)
    print_table(results)
    return results


def print_table(results: dict[str, Any]) -> None:
    """The headline table: particle-steps per second, one thread, and the ratios."""
    print(f"{'variant':22s} {'N':>7s} {'steps/s':>10s} {'x StoneSoup':>11s} "
          f"{'/draws np':>9s} {'/draws kernel':>13s} {'peak MiB':>9s}")  # fmt: skip
    for n, rows in results["variants"].items():
        ss = results["stonesoup"].get(n, {}).get("one_thread", {}).get("particle_steps_per_second")
        for name, row in rows.items():
            if not isinstance(row, dict):
                continue
            one = row["one_thread"]
            rate = one["particle_steps_per_second"]
            print(
                f"{name:22s} {n:>7s} {rate:10.3g} {rate / ss if ss else float('nan'):11.2f} "
                f"{one.get('over_draws_numpy', float('nan')):9.2f} "
                f"{one.get('over_draws_kernel', float('nan')):13.2f} "
                f"{row.get('peak_step_mib', float('nan')):9.1f}"
            )
        if ss:
            print(f"{'stonesoup':22s} {n:>7s} {ss:10.3g}")


if __name__ == "__main__":
    main()
