"""Cost of det J and its gradient per node and position, from 3 to 10 000 range nodes.

What is measured
----------------
- :func:`locsec.core.fisher.det_fim` and :func:`locsec.core.fisher.grad_det_fim` (both O(S) per
position)
  for ``S = 3, 10, 100, 1000, 10000`` random nodes, on a batch of ``max(100, 1e6 // S)``
  positions, so that every call does about the same number of node-position terms: nanoseconds
  per node-position, and the ratio of that cost at ``S = 10000`` to ``S = 10`` (flat within 2x is
  the target).
- :func:`locsec.core.fisher.det_fim_pairwise`, eq. (3) summed over pairs in O(S^2), for
  ``S <= 1000`` and about 4e6 node-pair-position terms per call (at least one position), for
  contrast: nanoseconds per node-position and per pair-position, and its cost relative to
  :func:`det_fim` at the same ``S``. Its values are checked against :func:`det_fim`.

How
---
Nodes and positions are uniform in a 100 m square (fixed seed); every node has its own range
information intensity ``1 / sigma_j^2`` with ``sigma_j`` uniform in [0.5, 2] m, as a
:class:`locsec.models.network.Network` passes them. Each figure is the median
(:func:`common.median_seconds`) of repeated calls after a warm-up call.
"""

from __future__ import annotations

import argparse
import os
from typing import Any

import numpy as np

from common import median_seconds, write_results
from locsec.core.fisher import det_fim, det_fim_pairwise, grad_det_fim

NODE_COUNTS = (3, 10, 100, 1000, 10_000)
WORK = 1_000_000
PAIR_WORK = 4_000_000
PAIR_MAX_NODES = 1000
TARGET_FLATNESS = 2.0


def instance(s: int, positions: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    nodes = rng.uniform(0.0, 100.0, (s, 2))
    rii = 1.0 / rng.uniform(0.5, 2.0, s) ** 2
    p = rng.uniform(0.0, 100.0, (positions, 2))
    return nodes, rii, p


def bench_linear(s: int, work: int, repeats: int) -> dict[str, Any]:
    positions = max(100, work // s)
    nodes, rii, p = instance(s, positions, seed=s)
    t_det = median_seconds(lambda: det_fim(p, nodes, rii), repeats)
    t_grad = median_seconds(lambda: grad_det_fim(p, nodes, rii), repeats)
    terms = positions * s
    return {
        "nodes": s,
        "positions": positions,
        "det_fim": {"seconds": t_det, "ns_per_node_position": t_det / terms * 1e9},
        "grad_det_fim": {"seconds": t_grad, "ns_per_node_position": t_grad / terms * 1e9},
    }


def bench_pairwise(s: int, work: int, repeats: int) -> dict[str, Any]:
    positions = max(1, work // (s * s))
    nodes, rii, p = instance(s, positions, seed=s + 1)
    t_pair = median_seconds(lambda: det_fim_pairwise(p, nodes, rii), repeats)
    t_lin = median_seconds(lambda: det_fim(p, nodes, rii), repeats)
    exact = det_fim(p, nodes, rii)
    rel = np.max(np.abs(det_fim_pairwise(p, nodes, rii) - exact) / np.maximum(exact, 1e-300))
    return {
        "nodes": s,
        "positions": positions,
        "seconds": t_pair,
        "ns_per_node_position": t_pair / (positions * s) * 1e9,
        "ns_per_pair_position": t_pair / (positions * s * s) * 1e9,
        "ratio_over_det_fim_same_batch": t_pair / t_lin,
        "max_relative_difference_vs_det_fim": float(rel),
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, a few seconds")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    repeats = 1 if args.quick else args.repeats
    work = WORK // 10 if args.quick else WORK
    pair_work = PAIR_WORK // 10 if args.quick else PAIR_WORK
    load = os.getloadavg()[0]
    linear = {str(s): bench_linear(s, work, repeats) for s in NODE_COUNTS}
    pairwise = {
        str(s): bench_pairwise(s, pair_work, repeats) for s in NODE_COUNTS if s <= PAIR_MAX_NODES
    }
    flat = {
        fn: linear["10000"][fn]["ns_per_node_position"] / linear["10"][fn]["ns_per_node_position"]
        for fn in ("det_fim", "grad_det_fim")
    }
    results = {
        "quick": args.quick,
        "load_average_1m_at_start": load,
        "node_position_terms_per_call": work,
        "linear": linear,
        "pairwise": pairwise,
        "flatness_ratio_S10000_over_S10": flat,
        "targets": {
            "flatness_ratio_max": TARGET_FLATNESS,
            "met": {fn: bool(r <= TARGET_FLATNESS) for fn, r in flat.items()},
        },
    }
    write_results("fisher", results)
    return results


if __name__ == "__main__":
    import json

    print(json.dumps(main(), indent=2))
