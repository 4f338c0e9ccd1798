"""Cost of det J and its gradient per node and position for every sensor model, S = 10 .. 10 000.

What is measured
----------------
For each model of :mod:`locsec.core.sensing` (range with distance-dependent noise, bearing, RSS,
TDOA against one reference, and a mix of all four) and the letter's range network (the fast path
of :mod:`locsec.core.fisher`, for reference), :meth:`locsec.models.network.Network.det_fim` and
:meth:`~locsec.models.network.Network.grad_det_fim` for ``S = 10, 100, 1000, 10000`` random nodes
on a batch of ``max(100, 1e6 // S)`` positions, so that every call does about the same number of
node-position terms: nanoseconds per node-position, and the ratio of that cost at ``S = 10000``
to ``S = 10`` (flat within 2x is the target: O(S) per position, no hidden O(S^2)).

Optionally (``--ewgeo``, where the ``ewgeo`` package imports: it needs Python >= 3.12), the FIM
of bearing and TDOA networks of 2 to 50 nodes is compared with the inverse of ewgeo's CRLB
(``ewgeo.triang.perf.compute_crlb``, ``ewgeo.tdoa.perf.compute_crlb`` with a reference index
and TOA variances in m^2): the largest relative difference is recorded.

How
---
Nodes and positions are uniform in a 100 m square (fixed seed); noise parameters uniform in
fixed ranges. Each figure is the median (:func:`common.median_seconds`) of repeated calls after
a warm-up call.
"""

from __future__ import annotations

import argparse
import os
from typing import Any

import numpy as np

from common import median_seconds, write_results
from locsec.core.sensing import RSS, TDOA, Bearing, Range
from locsec.models.network import Network

NODE_COUNTS = (10, 100, 1000, 10_000)
WORK = 1_000_000
TARGET_FLATNESS = 2.0
MODELS = ("letter_range", "range_exponent", "bearing", "rss", "tdoa", "mixed")


def sensors(model: str, s: int, rng: np.random.Generator) -> Any:
    if model == "range_exponent":
        return [Range(float(x), 2.0, 10.0) for x in rng.uniform(0.5, 2, s)]
    if model == "bearing":
        return [Bearing(float(x)) for x in rng.uniform(0.01, 0.2, s)]
    if model == "rss":
        return [RSS(float(x), 3.0) for x in rng.uniform(2, 8, s)]
    if model == "tdoa":
        return [TDOA(float(x), 0) for x in rng.uniform(0.3, 2, s)]
    if model == "mixed":  # range, bearing, RSS, TDOA in turn; node 3 is the TDOA reference
        cycle = [Range(1.0, 2.0, 10.0), Bearing(0.05), RSS(4.0, 3.0), TDOA(0.5, 3)]
        return [cycle[j % 4] for j in range(s)]
    return None


def instance(model: str, s: int, positions: int, seed: int) -> tuple[Network, np.ndarray]:
    rng = np.random.default_rng(seed)
    nodes = rng.uniform(0.0, 100.0, (s, 2))
    p = rng.uniform(0.0, 100.0, (positions, 2))
    if model == "letter_range":
        return Network(nodes, rng.uniform(0.5, 2.0, s)), p
    return Network(nodes, sensors=sensors(model, s, rng)), p


def bench(model: str, s: int, work: int, repeats: int) -> dict[str, Any]:
    positions = max(100, work // s)
    net, p = instance(model, s, positions, seed=s)
    t_det = median_seconds(lambda: net.det_fim(p), repeats)
    t_grad = median_seconds(lambda: net.grad_det_fim(p), repeats)
    terms = positions * s
    return {
        "nodes": s,
        "positions": positions,
        "det_fim": {"seconds": t_det, "ns_per_node_position": t_det / terms * 1e9},
        "grad_det_fim": {"seconds": t_grad, "ns_per_node_position": t_grad / terms * 1e9},
    }


def ewgeo_check(seed: int = 0) -> dict[str, Any]:
    """Largest relative differences of our FIM from ewgeo's (bearing and TDOA networks).

    Two references: ``F = H C^-1 H^T`` from ewgeo's measurement Jacobian and its covariance
    (for TDOA resampled to the reference index, which adds the shared reference noise), on
    2 to 50 nodes; and the inverse of ewgeo's CRLB where the FIM is invertible.
    """
    from ewgeo.tdoa import model as tdoa_model
    from ewgeo.tdoa import perf as tdoa_perf
    from ewgeo.triang import model as aoa_model
    from ewgeo.triang import perf as aoa_perf
    from ewgeo.utils.covariance import CovarianceMatrix

    rng = np.random.default_rng(seed)
    out: dict[str, Any] = {}
    for name in ("bearing", "tdoa"):
        worst_fim = worst_crlb = 0.0
        cases = crlb_cases = 0
        for s in (2, 3, 5, 10, 20, 50):
            for _ in range(4):
                nodes = rng.uniform(-50, 50, (s, 2))
                p = rng.uniform(-60, 60, 2)
                if name == "bearing":
                    sig = rng.uniform(0.05, 0.3, s)
                    net = Network(nodes, sensors=[Bearing(float(x)) for x in sig])
                    cov = CovarianceMatrix(np.diag(sig**2))
                    jac = np.asarray(aoa_model.jacobian(nodes.T, p[:, None])).reshape(2, -1)
                    ref = jac @ np.linalg.solve(cov.cov, jac.T)  # before compute_crlb uses cov
                    crlb = aoa_perf.compute_crlb(nodes.T, p[:, None], cov)
                else:
                    sig = rng.uniform(0.3, 3, s)
                    net = Network(nodes, sensors=[TDOA(float(x), 0) for x in sig])
                    toa = CovarianceMatrix(np.diag(sig**2))
                    cov = toa.resample(ref_idx=0)
                    jac = np.asarray(tdoa_model.jacobian(nodes.T, p[:, None], ref_idx=0))
                    jac = jac.reshape(2, -1)
                    ref = jac @ np.linalg.solve(cov.cov, jac.T)
                    crlb = tdoa_perf.compute_crlb(
                        nodes.T, p[:, None], toa, ref_idx=0, variance_is_toa=False
                    )
                ours = net.fim(p)
                worst_fim = max(worst_fim, float(np.abs(ours - ref).max() / np.abs(ref).max()))
                cases += 1
                first = crlb[0] if isinstance(crlb, list) else crlb
                bound = np.asarray(getattr(first, "cov", first), dtype=float).reshape(2, 2)
                # ewgeo inverts with pinvh: compare where both matrices are well conditioned.
                if np.linalg.cond(ours) < 1e8 and np.linalg.cond(bound) < 1e8:
                    inv = np.linalg.inv(bound)
                    worst_crlb = max(
                        worst_crlb, float(np.abs(ours - inv).max() / np.abs(inv).max())
                    )
                    crlb_cases += 1
        out[name] = {
            "fim_cases": cases,
            "fim_max_relative_difference": worst_fim,
            "crlb_cases": crlb_cases,
            "inverse_crlb_max_relative_difference": worst_crlb,
        }
    return out


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, a few seconds")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--ewgeo", action="store_true", help="also compare with ewgeo's CRLBs")
    args = parser.parse_args(argv)
    repeats = 1 if args.quick else args.repeats
    work = WORK // 10 if args.quick else WORK
    load = os.getloadavg()[0]
    per_model = {
        model: {str(s): bench(model, s, work, repeats) for s in NODE_COUNTS} for model in MODELS
    }
    flat = {
        model: {
            fn: rows["10000"][fn]["ns_per_node_position"] / rows["10"][fn]["ns_per_node_position"]
            for fn in ("det_fim", "grad_det_fim")
        }
        for model, rows in per_model.items()
    }
    results: dict[str, Any] = {
        "quick": args.quick,
        "load_average_1m_at_start": load,
        "node_position_terms_per_call": work,
        "models": per_model,
        "flatness_ratio_S10000_over_S10": flat,
        "targets": {
            "flatness_ratio_max": TARGET_FLATNESS,
            "met": {
                model: {fn: bool(r <= TARGET_FLATNESS) for fn, r in ratios.items()}
                for model, ratios in flat.items()
            },
        },
    }
    if args.ewgeo:
        results["ewgeo"] = ewgeo_check()
    write_results("sensing", results)
    return results


if __name__ == "__main__":
    import json

    print(json.dumps(main(), indent=2))
