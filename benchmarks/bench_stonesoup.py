"""A Stone Soup particle filter re-filtering locsec rollouts (:mod:`locsec.interop.stonesoup`).

What is measured
----------------
On the letter's scenario (Section IV: nodes (5,3), (5,10), (10,10), range noise std 1,
``Q = 1e-4 I``, 10 steps, the scenario's adversary prior), for the nominal schedule and the
scenario's secrecy controller, ``--runs`` runs per seed and ``--seeds`` seeds:

- the position RMSE of the adversary's estimate at the final step and averaged over
  ``t = 1..T``, for locsec's bootstrap :class:`~locsec.adversary.ParticleFilter` (the filter
  of the rollout), the scenario's own adversary (the Rao-Blackwellised filter) re-filtering
  the same ranges, and :class:`~locsec.interop.stonesoup.StoneSoupAdversary` (Stone Soup's
  ``ParticlePredictor`` / ``ParticleUpdater`` / ESS resampler, one track per run) built from
  the bootstrap filter's settings, through :func:`locsec.sim.rollout.observe`;
- the paired difference Stone Soup minus each locsec filter with the standard error of the
  paired difference over runs (delta method: per run ``(e_ss^2 - e_locsec^2) / (2 RMSE)``),
  and its ratio (the number of standard errors);
- the wall time of ``observe`` with Stone Soup and with the locsec bootstrap filter (one
  timing each: Stone Soup's runs take seconds);
- Stone Soup's ``PCRBMetric`` (:func:`~locsec.interop.stonesoup.stonesoup_pcrb`) against
  ``Rollout.pcrb`` along the true paths: the largest relative difference, and both wall times
  (locsec's from :func:`locsec.core.information.position_pcrb`, median of repeats).

Stone Soup is optional (``pip install 'locsec[bench]'``); without it the script says so and
exits with status 0, writing nothing.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

import numpy as np

from common import median_seconds, write_results
from locsec.adversary import ParticleFilter
from locsec.config.scenario import letter_scenario
from locsec.core import information
from locsec.sim.results import Rollout
from locsec.sim.rollout import observe, rollout


def paired_rmse_difference(a: Rollout, b: Rollout) -> dict[str, float]:
    """RMSE(a) - RMSE(b), final step and mean over t = 1..T, with paired standard errors."""
    ea = np.sum((a.estimates[..., :2] - a.states[..., :2]) ** 2, axis=-1)
    eb = np.sum((b.estimates[..., :2] - b.states[..., :2]) ** 2, axis=-1)
    ra, rb = np.sqrt(ea.mean(axis=0)), np.sqrt(eb.mean(axis=0))
    per_run = (ea - eb) / (ra + rb)  # (e_a^2 - e_b^2) / (2 RMSE), RMSE the mean of both
    n = ea.shape[0]
    final_se = float(per_run[:, -1].std(ddof=1) / np.sqrt(n))
    mean_se = float(per_run[:, 1:].mean(axis=1).std(ddof=1) / np.sqrt(n))
    final = float(ra[-1] - rb[-1])
    mean = float(ra[1:].mean() - rb[1:].mean())
    return {
        "final_rmse_a": float(ra[-1]),
        "final_rmse_b": float(rb[-1]),
        "mean_rmse_a": float(ra[1:].mean()),
        "mean_rmse_b": float(rb[1:].mean()),
        "final_difference": final,
        "final_paired_se": final_se,
        "final_in_se": final / final_se,
        "mean_difference": mean,
        "mean_paired_se": mean_se,
        "mean_in_se": mean / mean_se,
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--particles", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--quick", action="store_true", help="40 runs, 1 seed, 1000 particles")
    parser.add_argument("--no-write", action="store_true", help="print only")
    args = parser.parse_args(argv)
    try:
        import stonesoup
    except ImportError:
        print("bench_stonesoup: skipped, stonesoup is not installed (pip install locsec[bench])")
        return {}
    from locsec.interop.stonesoup import StoneSoupAdversary, stonesoup_pcrb

    if args.quick:
        args.runs, args.seeds, args.particles, args.repeats = 40, 1, 1000, 2
    scenario = letter_scenario()
    plant = scenario.build_plant()
    base = scenario.build_adversary(plant, particles=args.particles)
    bootstrap = ParticleFilter(
        plant.dynamics,
        plant.network,
        n_particles=args.particles,
        prior_mean=base.prior_mean,
        prior_std=base.prior_std,
        prior_center=base.prior_center,
        input_knowledge=base.input_knowledge,
        ess_threshold=base.ess_threshold,
    )
    twin = StoneSoupAdversary.from_filter(bootstrap)
    controllers = {"nominal": scenario.build_nominal(), "secrecy": scenario.build_controller()}
    out: dict[str, Any] = {
        "stonesoup": stonesoup.__version__,
        "runs": args.runs,
        "seeds": args.seeds,
        "particles": args.particles,
        "steps": plant.steps,
        "controllers": {},
    }
    worst = 0.0
    for label, controller in controllers.items():
        rows = []
        for seed in range(args.seeds):
            result = rollout(plant, controller, bootstrap, scenario.build_start(), args.runs, seed)
            tic = time.perf_counter()
            ss = observe(result, plant, twin, seed)
            ss_seconds = time.perf_counter() - tic
            tic = time.perf_counter()
            observe(result, plant, bootstrap, seed)
            locsec_seconds = time.perf_counter() - tic
            rbpf = observe(result, plant, base, seed)
            row = {
                "seed": seed,
                "vs_bootstrap": paired_rmse_difference(ss, result),
                "vs_rbpf": paired_rmse_difference(ss, rbpf),
                "observe_seconds_stonesoup": ss_seconds,
                "observe_seconds_locsec_bootstrap": locsec_seconds,
            }
            for key in ("vs_bootstrap", "vs_rbpf"):
                worst = max(worst, abs(row[key]["final_in_se"]), abs(row[key]["mean_in_se"]))
            rows.append(row)
            b, r = row["vs_bootstrap"], row["vs_rbpf"]
            print(
                f"{label} seed {seed}: final RMSE Stone Soup {b['final_rmse_a']:.4f}, "
                f"bootstrap {b['final_rmse_b']:.4f}, RBPF {r['final_rmse_b']:.4f}; paired "
                f"differences {b['final_difference']:+.4f} ({b['final_in_se']:+.2f} SE), "
                f"{r['final_difference']:+.4f} ({r['final_in_se']:+.2f} SE); mean RMSE "
                f"{b['mean_rmse_a']:.4f}, {b['mean_rmse_b']:.4f}, {r['mean_rmse_b']:.4f}; "
                f"{b['mean_difference']:+.4f} ({b['mean_in_se']:+.2f} SE), "
                f"{r['mean_difference']:+.4f} ({r['mean_in_se']:+.2f} SE); observe "
                f"{ss_seconds:.2f} s vs {locsec_seconds:.3f} s"
            )
        out["controllers"][label] = rows
    out["largest_paired_difference_in_se"] = worst
    out["agree_within_3_se"] = bool(worst <= 3.0)

    result = rollout(plant, controllers["nominal"], bootstrap, scenario.build_start(), args.runs, 0)
    tic = time.perf_counter()
    bound = stonesoup_pcrb(result.states, plant.network, plant.dynamics, bootstrap.prior_std)
    ss_pcrb_seconds = time.perf_counter() - tic
    positions = result.states[..., :2]
    out["pcrb"] = {
        "max_rel_difference": float(np.max(np.abs(bound - result.pcrb) / result.pcrb)),
        "final_bound_mean": float(result.pcrb[:, -1].mean()),
        "stonesoup_seconds": ss_pcrb_seconds,
        "locsec_seconds": median_seconds(
            lambda: information.position_pcrb(
                positions, plant.network, plant.dynamics, bootstrap.prior_std
            ),
            repeats=args.repeats,
        ),
    }
    p = out["pcrb"]
    print(
        f"PCRB: max rel difference {p['max_rel_difference']:.2e} over {args.runs} paths; "
        f"Stone Soup {p['stonesoup_seconds']:.3f} s vs locsec {p['locsec_seconds'] * 1e3:.3f} ms"
    )
    print(f"largest paired difference {worst:.2f} SE (agree within 3 SE: {worst <= 3.0})")
    if not args.no_write:
        print(write_results("stonesoup", out))
    return out


if __name__ == "__main__":
    main()
    sys.exit(0)
