"""The adversary's particle filter step: locsec batched over runs against Stone Soup.

What is measured
----------------
One step of :meth:`locsec.adversary.ParticleFilter.step` (predict with the known input, update
with the three range measurements, systematic resampling of the runs whose effective sample size
is below ``0.5 N``) on the letter scenario, batched over ``R = 100`` Monte Carlo runs, for
``N = 1e3, 1e4, 1e5`` particles per run:

- ``one_thread``: one call over all 100 runs;
- ``two_threads``: the runs split in two halves of 50, each half with its own
  ``numpy.random.Generator``, stepped concurrently in a ``ThreadPoolExecutor(2)`` (NumPy releases
  the GIL; this is how :func:`locsec.simulate.rollout` uses two cores);
- ``peak_step_mib``: the peak of the memory allocated during one single-threaded step
  (``tracemalloc``, to which NumPy reports its array allocations), beside the size of the filter
  state it starts from.

How
---
A truth trajectory of the letter scenario (nominal inputs, disturbance ``Q``, noisy ranges) is
simulated with a fixed seed for all runs; the filter is run along it and its state after each of
the first ``steps`` measurements is kept. Each kept state is stepped ``repeats`` times with the
next input and measurement (after one untimed warm-up call) and the median wall time taken
(:func:`common.median_seconds`); the step time reported is the mean of these medians over the
kept states, so that steps with and without resampling are mixed as in a real run. Throughput is
``R * N`` particle-steps over that step time.

Stone Soup (``stonesoup``) runs the same filter one track at a time: ``ParticlePredictor`` with a
``CombinedLinearGaussianTransitionModel`` of two ``LinearGaussianTimeInvariantTransitionModel``
blocks ``F = [[1, dt], [0, 1]]``, ``Q = 1e-4 I`` (the constant-velocity model with exactly
locsec's discrete noise; Stone Soup's state order is ``(x, vx, y, vy)``), the same known input
through a ``LinearControlModel`` that adds it to the velocities, a ``ParticleUpdater`` with a
small ``NonLinearGaussianMeasurement`` subclass returning the three ranges, and an
``ESSResampler`` (threshold ``N / 2``) around ``SystematicResampler``. It is timed on one track
from the same kind of kept states (the predictor's LRU cache is cleared before each call so that
no call is a cache hit) and scaled to ``R = 100`` runs; also with two tracks stepped concurrently
in two threads (Stone Soup draws from NumPy's global, lock-protected generator and runs much
Python per step, so its threads gain little). Ratios are locsec over Stone Soup particle-steps per
second at equal ``N``: one thread against one, two against two, and locsec's two threads against
Stone Soup's one.

Agreement: on 30 independent letter truths (10 with ``--quick``; fixed seed), both filters start
from the same prior and run for the 10 steps (N = 1e4; 1e3 with ``--quick``); the position RMSE of
their MMSE estimates is compared step by step with its Monte Carlo standard error.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import os
import time
import tracemalloc
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from common import median_seconds, write_results
from locsec import kernels
from locsec.adversary import FilterState, ParticleFilter, effective_sample_size
from locsec.control.base import Plant
from locsec.scenario import letter_scenario

RUNS = 100
#: Stone Soup's state order (x, vx, y, vy) from locsec's (px, py, vx, vy).
TO_SS = [0, 2, 1, 3]
TARGET_RATE = 1e7
TARGET_RATIO = 5.0
EPOCH = datetime.datetime(2000, 1, 1)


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
def locsec_snapshots(
    pf: ParticleFilter, truth: dict[str, np.ndarray], steps: int, seed: int
) -> list[FilterState]:
    """The filter state before each of the first ``steps`` steps (all runs)."""
    rng = np.random.default_rng(seed)
    state = pf.init(rng, truth["inputs"].shape[0])
    out = []
    for t in range(steps):
        out.append(state)
        state = pf.step(state, truth["inputs"][:, t], truth["ranges"][:, t], rng)
    return out


def split(state: FilterState, parts: int) -> list[FilterState]:
    """The runs of ``state`` cut into ``parts`` equal consecutive groups."""
    return [
        FilterState(p, w)
        for p, w in zip(
            np.array_split(state.particles, parts),
            np.array_split(state.log_weights, parts),
            strict=True,
        )
    ]


def resampled_fraction(
    pf: ParticleFilter, state: FilterState, u: np.ndarray, r: np.ndarray, rng: np.random.Generator
) -> float:
    """Fraction of runs whose ESS falls below the threshold in this step."""
    updated = pf.update(pf.predict(state, u, rng), r)
    ess = effective_sample_size(np.exp(updated.log_weights))
    return float(np.mean(ess < pf.ess_threshold * pf.n_particles))


def peak_step_mib(
    pf: ParticleFilter, state: FilterState, u: np.ndarray, r: np.ndarray, rng: np.random.Generator
) -> float:
    """Peak memory (MiB) allocated during one step, by ``tracemalloc``."""
    tracemalloc.start()
    tracemalloc.reset_peak()
    pf.step(state, u, r, rng)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / 2**20


def bench_locsec(
    plant: Plant,
    scenario: Any,
    truth: dict,
    n: int,
    steps: int,
    repeats: int,
    kernel: str = "numpy",
) -> dict[str, Any]:
    pf = dataclasses.replace(scenario.build_adversary(plant, particles=n), kernel=kernel)
    if kernel != "numpy":  # compile outside the timing (numba caches it on disk afterwards)
        pf.step(
            pf.init(np.random.default_rng(0), 2),
            truth["inputs"][:2, 0],
            truth["ranges"][:2, 0],
            np.random.default_rng(0),
        )
    snaps = locsec_snapshots(pf, truth, steps, seed=1)
    u, r = truth["inputs"], truth["ranges"]
    rng = np.random.default_rng(2)
    one, two, fractions, peaks = [], [], [], []
    rngs = [np.random.default_rng(3), np.random.default_rng(4)]
    u_halves = [np.array_split(u, 2)[k] for k in range(2)]
    r_halves = [np.array_split(r, 2)[k] for k in range(2)]
    with ThreadPoolExecutor(2) as pool:
        for t, state in enumerate(snaps):
            one.append(
                median_seconds(lambda s=state, t=t: pf.step(s, u[:, t], r[:, t], rng), repeats)
            )
            halves = split(state, 2)

            def both(halves: list[FilterState] = halves, t: int = t) -> list[FilterState]:
                return list(
                    pool.map(
                        lambda k: pf.step(halves[k], u_halves[k][:, t], r_halves[k][:, t], rngs[k]),
                        range(2),
                    )
                )

            two.append(median_seconds(both, repeats))
            fractions.append(resampled_fraction(pf, state, u[:, t], r[:, t], rng))
            peaks.append(peak_step_mib(pf, state, u[:, t], r[:, t], rng))
    work = RUNS * n
    one_s, two_s = float(np.mean(one)), float(np.mean(two))
    state_mib = (snaps[0].particles.nbytes + snaps[0].log_weights.nbytes) / 2**20
    return {
        "particles": n,
        "runs": RUNS,
        "one_thread": {
            "step_seconds": one_s,
            "step_seconds_by_step": one,
            "particle_steps_per_second": work / one_s,
        },
        "two_threads": {
            "step_seconds": two_s,
            "step_seconds_by_step": two,
            "particle_steps_per_second": work / two_s,
            "speedup_over_one_thread": one_s / two_s,
        },
        "resampled_fraction_by_step": fractions,
        "state_mib": state_mib,
        "peak_step_mib": float(max(peaks)),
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
        self.adversary = scenario.build_adversary(plant)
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
    pf = scenario.build_adversary(plant, particles=n)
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
    ss_sizes = [1_000] if args.quick else [1_000, 10_000, 100_000]
    steps = 1 if args.quick else args.steps
    repeats = 1 if args.quick else args.repeats

    locsec_results = {n: bench_locsec(plant, scenario, truth, n, steps, repeats) for n in sizes}
    # The optional compiled kernel (the `fast` extra), same work, same random numbers.
    numba_results = (
        {n: bench_locsec(plant, scenario, truth, n, steps, repeats, kernel="numba") for n in sizes}
        if kernels.available()
        else {}
    )
    ss_results = {
        n: bench_stonesoup(plant, scenario, truth, n, steps, repeats, budget=30.0) for n in ss_sizes
    }

    ratios = {}
    for n, ours in locsec_results.items():
        theirs = ss_results.get(n)
        if theirs is None or "skipped" in theirs:
            continue
        ss1 = theirs["one_thread"]["particle_steps_per_second"]
        ss2 = theirs["two_threads"]["particle_steps_per_second"]
        ls1 = ours["one_thread"]["particle_steps_per_second"]
        ls2 = ours["two_threads"]["particle_steps_per_second"]
        ratios[str(n)] = {
            "one_thread_vs_one_thread": ls1 / ss1,
            "two_threads_vs_two_threads": ls2 / ss2,
            "two_threads_vs_stonesoup_one_thread": ls2 / ss1,
        }
        if n in numba_results:
            nb = numba_results[n]
            ratios[str(n)] |= {
                "numba_one_thread_vs_one_thread": nb["one_thread"]["particle_steps_per_second"]
                / ss1,
                "numba_two_threads_vs_two_threads": nb["two_threads"]["particle_steps_per_second"]
                / ss2,
            }

    check = agreement(plant, scenario, 1_000 if args.quick else 10_000, 10 if args.quick else 30)

    headline = locsec_results.get(10_000, {})
    rate1 = headline.get("one_thread", {}).get("particle_steps_per_second")
    rate2 = headline.get("two_threads", {}).get("particle_steps_per_second")
    ratio = ratios.get("10000", {})
    targets = {
        "particle_steps_per_second_at_R100_N1e4": TARGET_RATE,
        "speedup_over_stonesoup": TARGET_RATIO,
        "met": {
            "rate_one_thread": None if rate1 is None else bool(rate1 >= TARGET_RATE),
            "rate_two_threads": None if rate2 is None else bool(rate2 >= TARGET_RATE),
            "speedup_equal_threads_one": (
                None
                if "one_thread_vs_one_thread" not in ratio
                else bool(ratio["one_thread_vs_one_thread"] >= TARGET_RATIO)
            ),
            "speedup_equal_threads_two": (
                None
                if "two_threads_vs_two_threads" not in ratio
                else bool(ratio["two_threads_vs_two_threads"] >= TARGET_RATIO)
            ),
            "speedup_locsec_two_threads_vs_stonesoup_one": (
                None
                if "two_threads_vs_stonesoup_one_thread" not in ratio
                else bool(ratio["two_threads_vs_stonesoup_one_thread"] >= TARGET_RATIO)
            ),
        },
    }
    results = {
        "quick": args.quick,
        "load_average_1m_at_start": load,
        "scenario": "letter",
        "runs": RUNS,
        "timed_states": steps,
        "repeats": repeats,
        "stonesoup_input": (
            "the same known input as locsec, added to the velocities by a LinearControlModel"
        ),
        "stonesoup_transition": "two LinearGaussianTimeInvariantTransitionModel blocks "
        "F=[[1,dt],[0,1]], Q=1e-4 I (locsec's Q), combined",
        "locsec": {str(n): v for n, v in locsec_results.items()},
        "locsec_numba": {str(n): v for n, v in numba_results.items()},
        "stonesoup": {str(n): v for n, v in ss_results.items()},
        "ratio_locsec_over_stonesoup": ratios,
        "agreement": check,
        "targets": targets,
    }
    write_results("filter", results)
    return results


if __name__ == "__main__":
    import json

    print(json.dumps(main(), indent=2))
