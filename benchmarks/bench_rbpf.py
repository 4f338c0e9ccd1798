"""Bootstrap against Rao-Blackwellised particle filter as the adversary: particle-count convergence.

What is measured
----------------
On the built-in letter scenario (100 runs, seed 0, the scenario's adversary settings: drawn prior
centre, applied input known, independent emulation), for each adversary filter
(:class:`locsec.adversary.ParticleFilter`, the bootstrap filter, and
:class:`locsec.adversary.RaoBlackwellisedFilter`, built with the same settings) and each
particle count ``N = 250, 500, 1000, 2000, 4000, 8000``, two rollouts
(:func:`locsec.sim.rollout.rollout`) on common random numbers: the nominal controller and the
letter's taylor controller at ``alpha = 1``. Recorded per rollout:

- ``final_rmse`` and ``final_rmse_se``: the adversary's position RMSE at ``t = T`` and its
  standard error (:func:`locsec.sim.metrics.adversary_rmse`, :func:`locsec.sim.metrics.rmse_se`);
  ``mean_rmse`` (over ``t = 1..T``) and its SE; the mean final PCRB for reference;
- for taylor, ``mean_det_j`` and ``sem_det_j`` per step (Fig. 2(b)).

The Fig. 2(b) criterion, per filter and per doubling ``N -> 2N``: the largest, over
``t = 1..T``, of ``|E det J_2N(t) - E det J_N(t)| / SE_2N(t)``; ``passes`` when below 1.
``converged_particles`` is the smallest ``N`` from which every further doubling passes (and,
since one seed's criterion is itself noisy, the same for ``--extra-seeds``, default 1 and 2,
from the taylor rollouts alone). Also recorded per doubling, for information: how far the final
RMSE moved, in units of its SE at ``2N``. Det J
at the true position depends on ``N`` only through the controller's certainty-equivalent
state (the agent's emulated filter, a filter of the same class), since the disturbances and
measurement noise are the same for every ``N`` (the nominal rollout's det J is the same at
every ``N``, a check recorded as ``nominal_det_j_identical``).

Step time: one ``step`` (predict, range update, systematic resampling below ESS ``0.5 N``) of
each filter on ``R = 50`` runs (one rollout chunk), at ``N = 2000`` and ``8000``, from the
filter's states after each of the first 5 steps along letter truths (nominal inputs); the
median of ``repeats`` calls of each state (after a warm-up), the two filters timed alternately
state by state, then the mean of those medians over the states. One thread.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import time
from typing import Any

import numpy as np

from common import median_seconds, write_results
from locsec.adversary import ParticleFilter, RaoBlackwellisedFilter
from locsec.config.scenario import letter_scenario
from locsec.sim import metrics
from locsec.sim.rollout import rollout

COUNTS = (250, 500, 1000, 2000, 4000, 8000)
TIMED_COUNTS = (2000, 8000)
RUNS = 100
SEED = 0
ALPHA = 1.0


def build(kind: str, base: ParticleFilter) -> ParticleFilter:
    """The adversary of ``kind`` with ``base``'s settings."""
    if kind == "bootstrap":
        return base
    settings = {f.name: getattr(base, f.name) for f in dataclasses.fields(base)}
    return RaoBlackwellisedFilter(**settings)


def summarise(result: Any) -> dict[str, Any]:
    rmse, se = metrics.adversary_rmse(result), metrics.rmse_se(result)
    return {
        "final_rmse": float(rmse[-1]),
        "final_rmse_se": float(se[-1]),
        "mean_rmse": float(rmse[1:].mean()),
        "mean_rmse_se": metrics.mean_rmse_se(result),
        "final_pcrb": float(result.pcrb[:, -1].mean()),
    }


def convergence(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The Fig. 2(b) criterion over the doublings of ``rows`` (ordered by N)."""
    doublings = []
    for prev, cur in itertools.pairwise(rows):
        change = np.abs(np.array(cur["mean_det_j"]) - np.array(prev["mean_det_j"]))[1:]
        sem = np.array(cur["sem_det_j"])[1:]
        ratio = float(np.max(change / sem))
        row = {
            "from": prev["particles"],
            "to": cur["particles"],
            "max_change_over_se": ratio,
            "worst_step": int(np.argmax(change / sem)) + 1,
            "passes": ratio < 1.0,
        }
        for ctrl in ("nominal", "taylor"):  # the final RMSE's move, for information
            if ctrl in cur:
                move = abs(cur[ctrl]["final_rmse"] - prev[ctrl]["final_rmse"])
                row[f"{ctrl}_final_rmse_change_over_se"] = move / cur[ctrl]["final_rmse_se"]
        doublings.append(row)
    converged = None
    for k in range(len(doublings)):
        if all(d["passes"] for d in doublings[k:]):
            converged = doublings[k]["from"]
            break
    return {"doublings": doublings, "converged_particles": converged}


def convergence_study(
    counts: tuple[int, ...], runs: int, seed: int = SEED, with_nominal: bool = True
) -> dict[str, Any]:
    scenario = letter_scenario()
    plant = scenario.build_plant()
    start = scenario.build_start()
    nominal_ctrl = scenario.build_nominal()
    taylor = scenario.build_controller(name="taylor", alpha=ALPHA)
    emulation = scenario.adversary.emulation
    out: dict[str, Any] = {}
    nominal_det_j = []
    for kind in ("bootstrap", "rbpf"):
        rows = []
        for n in counts:
            adversary = build(kind, scenario.build_adversary(plant, particles=n))
            tic = time.perf_counter()
            tay = rollout(plant, taylor, adversary, start, runs, seed, emulation=emulation)
            row: dict[str, Any] = {
                "particles": n,
                "taylor": summarise(tay),
                "mean_det_j": metrics.mean_det_j(tay).tolist(),
                "sem_det_j": metrics.sem_det_j(tay).tolist(),
            }
            if with_nominal:
                nom = rollout(
                    plant, nominal_ctrl, adversary, start, runs, seed, emulation=emulation
                )
                nominal_det_j.append(nom.det_j)
                row["nominal"] = summarise(nom)
            row["wall_seconds"] = time.perf_counter() - tic
            rows.append(row)
            print(
                f"seed {seed} {kind:9s} N={n:5d} taylor final RMSE"
                f" {row['taylor']['final_rmse']:.3f} ({row['wall_seconds']:.1f} s)",
                flush=True,
            )
        out[kind] = {"rows": rows, **convergence(rows)}
    if with_nominal:
        out["nominal_det_j_identical"] = all(
            np.array_equal(nominal_det_j[0], d) for d in nominal_det_j
        )
    return out


def letter_truth(plant: Any, start: np.ndarray, runs: int, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    steps = plant.steps
    states = np.empty((runs, steps + 1, 4))
    inputs = np.empty((runs, steps, 2))
    ranges = np.empty((runs, steps, plant.network.n_nodes))
    states[:, 0] = start
    for t in range(steps):
        inputs[:, t] = plant.policy(t, states[:, t])
        states[:, t + 1] = plant.dynamics.step(
            states[:, t], inputs[:, t], rng.standard_normal((runs, 4))
        )
        ranges[:, t] = plant.network.sample(states[:, t + 1, :2], rng)
    return {"inputs": inputs, "ranges": ranges}


def step_times(counts: tuple[int, ...], repeats: int, steps: int = 5) -> dict[str, Any]:
    scenario = letter_scenario()
    plant = scenario.build_plant()
    runs = 50
    truth = letter_truth(plant, scenario.build_start(), runs, seed=11)
    u, r = truth["inputs"], truth["ranges"]
    out: dict[str, Any] = {}
    for n in counts:
        base = scenario.build_adversary(plant, particles=n)
        filters = {kind: build(kind, base) for kind in ("bootstrap", "rbpf")}
        snaps: dict[str, list[Any]] = {}
        for kind, pf in filters.items():
            rng = np.random.default_rng(1)
            state = pf.init(rng, runs)
            snaps[kind] = []
            for t in range(steps):
                snaps[kind].append(state)
                state = pf.step(state, u[:, t], r[:, t], rng)
        medians: dict[str, list[float]] = {kind: [] for kind in filters}
        for t in range(steps):
            for kind, pf in filters.items():  # alternately, state by state
                rng = np.random.default_rng(2)
                s = snaps[kind][t]
                medians[kind].append(
                    median_seconds(
                        lambda pf=pf, s=s, t=t, rng=rng: pf.step(s, u[:, t], r[:, t], rng), repeats
                    )
                )
        boot = float(np.mean(medians["bootstrap"]))
        rbpf = float(np.mean(medians["rbpf"]))
        out[str(n)] = {
            "runs": runs,
            "bootstrap_step_seconds": boot,
            "rbpf_step_seconds": rbpf,
            "rbpf_over_bootstrap": rbpf / boot,
            "bootstrap_by_step": medians["bootstrap"],
            "rbpf_by_step": medians["rbpf"],
        }
        print(f"N={n}: step bootstrap {1e3 * boot:.2f} ms, RBPF {1e3 * rbpf:.2f} ms", flush=True)
    return out


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--quick", action="store_true", help="N up to 1000, 20 runs, 3 repeats")
    parser.add_argument(
        "--extra-seeds",
        type=int,
        nargs="*",
        default=[1, 2],
        help="further seeds for the det J criterion alone (taylor rollouts only)",
    )
    args = parser.parse_args(argv)
    counts = COUNTS[:3] if args.quick else COUNTS
    runs = 20 if args.quick else RUNS
    repeats = 3 if args.quick else args.repeats
    results = {
        "settings": {
            "scenario": "letter",
            "quick": args.quick,
            "runs": runs,
            "seed": SEED,
            "particle_counts": list(counts),
            "taylor_alpha": ALPHA,
        },
        "convergence": convergence_study(counts, runs),
        "criterion_other_seeds": {
            str(seed): {
                kind: {
                    "max_change_over_se": [
                        d["max_change_over_se"] for d in study[kind]["doublings"]
                    ],
                    "converged_particles": study[kind]["converged_particles"],
                }
                for kind in ("bootstrap", "rbpf")
            }
            for seed in ([] if args.quick else args.extra_seeds)
            for study in [convergence_study(counts, runs, seed, with_nominal=False)]
        },
        "step_time": step_times(TIMED_COUNTS[:1] if args.quick else TIMED_COUNTS, repeats),
    }
    write_results("rbpf", results)
    return results


if __name__ == "__main__":
    import json

    out = main()
    print(json.dumps({k: out[k] for k in ("step_time",)}, indent=2))
    for kind in ("bootstrap", "rbpf"):
        conv = out["convergence"][kind]
        print(kind, "converged at", conv["converged_particles"])
        for d in conv["doublings"]:
            print(f"  {d['from']:5d} -> {d['to']:5d}: {d['max_change_over_se']:.2f} SE")
        for seed, other in out["criterion_other_seeds"].items():
            ratios = ", ".join(f"{v:.2f}" for v in other[kind]["max_change_over_se"])
            print(f"  seed {seed}: {ratios} SE; converged at {other[kind]['converged_particles']}")
