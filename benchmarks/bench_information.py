"""The posterior information recursion against Stone Soup's ``PCRBMetric``, on the letter's paths.

What is measured
----------------
- The position PCRB ``sqrt(trace([J_t^{-1}]_pp))`` and the whole bound ``J_t^{-1}`` of
  :func:`locsec.core.information.posterior_bound` (batched over runs) against Stone Soup's
  ``stonesoup.metricgenerator.pcrbmetric.PCRBMetric`` (the Riccati recursion of Tichavsky et al.,
  1998, one path at a time, ``J_t = inv(F J_{t-1}^{-1} F^T + Q) + sum_j H_j^T R^-1 H_j``), run
  through a ``MultiManager`` and ``PCRBMetric.compute_metric``: the maximum relative difference
  over all runs and steps (of the position bound, and of each ``J_t^{-1}`` relative to its
  largest entry).
- Wall time of each for ``R`` paths: median of repeats (:func:`common.median_seconds`); for
  Stone Soup, of ``PCRBMetric.compute_metric`` alone (its path objects built beforehand), for
  locsec of :func:`locsec.core.information.position_pcrb` on the ``(R, T+1, 2)`` positions.

How
---
The letter's Section IV: nodes (5,3), (5,10), (10,10), range noise std 1, ``Q = 1e-4 I``, 10
steps from rest at the origin under the nominal schedule, the scenario's adversary prior
(std 1, 1, 0.1, 0.1). ``R`` paths are drawn with the disturbance (fixed seed). Stone Soup gets
the same transition model (``LinearGaussianTimeInvariantTransitionModel`` with eq. (2)'s ``F``
and ``Q``) and two equivalent range models, each placed at every node by ``translation_offset``
as ``PCRBMetric`` does:

- ``range``: a one-dimensional range-only model written here (``r = ||p - q||``, noise
  variance ``sigma^2``, the analytic Jacobian ``[u^T, 0]``), the exact equivalent of eq. (1);
- ``bearing-range``: Stone Soup's own ``CartesianToBearingRange`` with an uninformative bearing
  (variance ``1e12`` rad^2) and its default numerical Jacobian: the off-the-shelf route, whose
  difference also contains the finite-difference error of that Jacobian.

Stone Soup is optional (``pip install 'locsec[bench]'``); without it the script says so and
exits with status 0, writing nothing.
"""

from __future__ import annotations

import argparse
import datetime as dt
import sys
from typing import Any

import numpy as np

from common import median_seconds, write_results
from locsec.config.scenario import letter_scenario
from locsec.core import information

BEARING_VARIANCE = 1e12


def letter_paths(runs: int, seed: int) -> tuple[Any, np.ndarray, np.ndarray]:
    """The letter's plant, ``R`` true state paths ``(R, T+1, 4)`` and the prior std."""
    scenario = letter_scenario()
    plant = scenario.build_plant()
    adversary = scenario.build_adversary(plant, particles=10)
    rng = np.random.default_rng(seed)
    x = np.broadcast_to(scenario.build_start(), (runs, 4)).copy()
    states = [x]
    for t in range(plant.steps):
        x = plant.dynamics.step(x, plant.policy(t, x), rng.standard_normal((runs, 4)))
        states.append(x)
    return plant, np.stack(states, axis=1), np.asarray(adversary.prior_std)


def stonesoup_models(plant: Any) -> dict[str, Any]:
    """Stone Soup's transition model and the two range models (see the module docstring)."""
    from stonesoup.base import Property
    from stonesoup.models.measurement.nonlinear import (
        CartesianToBearingRange,
        NonLinearGaussianMeasurement,
    )
    from stonesoup.models.transition.linear import LinearGaussianTimeInvariantTransitionModel
    from stonesoup.types.array import StateVector

    class RangeOnly(NonLinearGaussianMeasurement):
        """Range ``||p - offset||`` of the mapped position, eq. (1), with its analytic Jacobian."""

        translation_offset: StateVector = Property(default=None, doc="Node position")

        @property
        def ndim_meas(self) -> int:
            return 1

        def function(self, state: Any, noise: Any = False, **kwargs: Any) -> StateVector:
            q = np.asarray(self.translation_offset, dtype=float).reshape(-1)[:2, None]
            d = np.asarray(state.state_vector[self.mapping, :], dtype=float) - q
            r = np.sqrt(np.sum(d**2, axis=0))
            return StateVector(r[None, :])

        def jacobian(self, state: Any, **kwargs: Any) -> np.ndarray:
            d = np.asarray(state.state_vector[self.mapping, 0], dtype=float)
            d = d - np.asarray(self.translation_offset, dtype=float).reshape(-1)[:2]
            out = np.zeros((1, self.ndim_state))
            out[0, list(self.mapping)] = d / np.linalg.norm(d)
            return out

    sigma = np.asarray(plant.network.sigma, dtype=float)
    if not np.allclose(sigma, sigma[0]):
        raise SystemExit("PCRBMetric uses one measurement covariance for every sensor")
    origin = StateVector([0.0, 0.0])
    return {
        "transition": LinearGaussianTimeInvariantTransitionModel(
            transition_matrix=plant.dynamics.a, covariance_matrix=plant.dynamics.q
        ),
        "range": RangeOnly(
            ndim_state=4,
            mapping=(0, 1),
            noise_covar=np.array([[sigma[0] ** 2]]),
            translation_offset=origin,
        ),
        "bearing-range": CartesianToBearingRange(
            ndim_state=4,
            mapping=(0, 1),
            noise_covar=np.diag([BEARING_VARIANCE, sigma[0] ** 2]),
            translation_offset=origin,
        ),
    }


def stonesoup_setup(
    models: dict[str, Any], kind: str, plant: Any, states: np.ndarray, prior_std: np.ndarray
) -> tuple[Any, Any, list[Any]]:
    """Stone Soup's ``PCRBMetric``, a ``MultiManager`` holding the paths, and the paths."""
    from stonesoup.metricgenerator.manager import MultiManager
    from stonesoup.metricgenerator.pcrbmetric import PCRBMetric
    from stonesoup.types.groundtruth import GroundTruthPath, GroundTruthState
    from stonesoup.types.state import GaussianState

    start = dt.datetime(2026, 1, 1)
    step = dt.timedelta(seconds=plant.dynamics.dt)
    paths = [
        GroundTruthPath(
            [GroundTruthState(x.reshape(4, 1), timestamp=start + k * step) for k, x in enumerate(r)]
        )
        for r in states
    ]
    generator = PCRBMetric(
        prior=GaussianState(states[0, 0].reshape(4, 1), np.diag(prior_std**2), timestamp=start),
        transition_model=models["transition"],
        measurement_model=models[kind],
        sensor_locations=_node_columns(plant.network.nodes),
        position_mapping=(0, 1),
        truths_key="truths",
        generator_name="pcrb",
    )
    manager = MultiManager([generator])
    manager.add_data({"truths": paths})
    return generator, manager, paths


def stonesoup_pcrb(generator: Any, manager: Any, paths: list[Any]) -> tuple[np.ndarray, np.ndarray]:
    """Stone Soup's ``inverse_j`` ``(R, T+1, 4, 4)`` and position RMSE bound ``(R, T+1)``."""
    # compute_metric, not manager.generate_metrics(): the latter keys the metrics by title, so
    # with several paths only one survives (Stone Soup 1.9.1).
    metrics = generator.compute_metric(manager)
    by_path = {_key(m.value["track"]): m.value for m in metrics}  # the manager keeps a set
    values = [by_path[_key(path)] for path in paths]
    return (
        np.stack([np.asarray(v["inverse_j"], dtype=float) for v in values]),
        np.stack([np.asarray(v["position_RMSE"], dtype=float) for v in values]),
    )


def _node_columns(nodes: np.ndarray) -> Any:
    """The nodes as Stone Soup ``StateVectors`` whose column ``[:, i]`` is a 2x1 ``StateVector``.

    ``PCRBMetric`` sets ``translation_offset = sensor_locations[:, i]``, which plain
    ``StateVectors`` return 1-D (Stone Soup 1.9.1), while ``CartesianToBearingRange`` indexes the
    offset as a column (``[0, 0]``); its own tests use a linear model without an offset.
    """
    from stonesoup.types.array import StateVector, StateVectors

    class Columns(StateVectors):
        def __getitem__(self, key: Any) -> Any:
            out = super().__getitem__(key)
            if isinstance(key, tuple) and len(key) == 2 and isinstance(key[1], int | np.integer):
                return StateVector(np.asarray(out, dtype=float).reshape(-1, 1))
            return out

    return Columns(np.asarray(nodes, dtype=float).T)


def _key(path: Any) -> bytes:
    """A path's identity by its states' values (the manager may hand back copies)."""
    return np.concatenate([np.asarray(s.state_vector, dtype=float).ravel() for s in path]).tobytes()


def max_rel(got: np.ndarray, ref: np.ndarray, axes: tuple[int, ...] | None = None) -> float:
    """``max |got - ref| / |ref|`` (relative to the largest entry over ``axes`` if given)."""
    scale = np.abs(ref) if axes is None else np.abs(ref).max(axis=axes, keepdims=True)
    return float(np.max(np.abs(got - ref) / scale))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-write", action="store_true", help="print only")
    args = parser.parse_args(argv)
    try:
        import stonesoup
    except ImportError:
        print("bench_information: skipped, stonesoup is not installed (pip install locsec[bench])")
        return 0

    plant, states, prior_std = letter_paths(args.runs, args.seed)
    positions = states[..., :2]
    ours = information.posterior_bound(positions, plant.network, plant.dynamics, prior_std)
    ours_pos = information.position_pcrb(positions, plant.network, plant.dynamics, prior_std)
    models = stonesoup_models(plant)
    out: dict[str, Any] = {
        "stonesoup": stonesoup.__version__,
        "runs": args.runs,
        "steps": plant.steps,
        "repeats": args.repeats,
        "seed": args.seed,
        "locsec_seconds": median_seconds(
            lambda: information.position_pcrb(positions, plant.network, plant.dynamics, prior_std),
            repeats=args.repeats,
        ),
        "models": {},
    }
    for kind in ("range", "bearing-range"):
        setup = stonesoup_setup(models, kind, plant, states, prior_std)
        inverse_j, pos_rmse = stonesoup_pcrb(*setup)
        seconds = median_seconds(
            lambda setup=setup: setup[0].compute_metric(setup[1]), repeats=args.repeats
        )
        out["models"][kind] = {
            "max_rel_diff_position_bound": max_rel(ours_pos, pos_rmse),
            "max_rel_diff_bound_matrix": max_rel(ours, inverse_j, axes=(-2, -1)),
            "stonesoup_seconds": seconds,
            "speedup": seconds / out["locsec_seconds"],
        }
    out["final_position_bound_mean"] = float(ours_pos[:, -1].mean())
    for kind, row in out["models"].items():
        print(
            f"{kind:>14}: max rel diff {row['max_rel_diff_position_bound']:.2e} (position bound), "
            f"{row['max_rel_diff_bound_matrix']:.2e} (J^-1); Stone Soup "
            f"{row['stonesoup_seconds'] * 1e3:.1f} ms vs locsec "
            f"{out['locsec_seconds'] * 1e3:.3f} ms for {args.runs} paths ({row['speedup']:.0f}x)"
        )
    if not args.no_write:
        print(write_results("information", out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
