"""The det J engine's sums over nodes add the terms left to right, as the node-by-node path
does, whatever the batch (:func:`locsec.core.fisher._node_sum`): the two paths give the same
bits, so a result does not depend on the batch size that picks one. Root cause of the speed
defect this file also guards: the sum was a Python loop over the nodes (1000 steps per sum
with 1000 nodes; a Taylor decision over 4096 node sets of 1000 nodes took over 100 s)."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import traced_peak
from locsec.core.fisher import _node_sum, det_fim


@pytest.mark.parametrize("shape", [(3, 8), (5, 9), (2, 4, 65), (1, 1000), (300, 17)])
def test_the_node_sum_is_the_left_to_right_sum_bit_for_bit(shape):
    rng = np.random.default_rng(sum(shape))
    terms = rng.standard_normal(shape) * 10.0 ** rng.uniform(-8, 8, shape)
    expected = terms[..., 0].copy()
    for j in range(1, shape[-1]):
        expected += terms[..., j]
    assert np.array_equal(_node_sum(terms), expected)
    assert np.array_equal(_node_sum(np.asfortranarray(terms)), expected)


def test_det_j_of_a_position_does_not_depend_on_its_batch():
    rng = np.random.default_rng(7)
    nodes = rng.uniform(-50, 50, (200, 2))
    p = rng.uniform(-50, 50, (4096, 2))
    whole = det_fim(p, nodes, 1.0)
    for k in (0, 17, 4095):
        assert det_fim(p[k : k + 1], nodes, 1.0)[0] == whole[k]


def test_a_sum_over_many_nodes_holds_one_block_at_a_time():
    # 8 blocks of 256 nodes over 5000 points: one block's (points, 256) terms are 10 MiB each.
    # The sums once kept a view of each block's running sums alive: 24 such arrays at the end.
    from locsec.core.fisher import _NODE_BLOCK

    rng = np.random.default_rng(3)
    nodes = rng.uniform(-50, 50, (8 * _NODE_BLOCK, 2))
    p = rng.uniform(-50, 50, (5000, 2))
    block = p.shape[0] * _NODE_BLOCK * 8
    peak = traced_peak(lambda: det_fim(p, nodes, 1.0))
    assert peak < 12 * block, peak / block


def test_the_principal_frame_in_blocks_of_positions_gives_the_same_bits(monkeypatch):
    import locsec.core.fisher as fisher

    rng = np.random.default_rng(11)
    nodes = rng.uniform(-50, 50, (40, 2))
    # far from every node the double-angle sums cancel: the principal frame computes det J
    p = rng.uniform(-1.0, 1.0, (300, 2)) * 1e7
    total, c_sum, s_sum = fisher._sums(p, nodes, 1.0)
    assert fisher._cancelled(total, c_sum, s_sum).all()
    whole = fisher.det_fim_unchecked(p, nodes, 1.0), fisher.grad_det_fim_unchecked(p, nodes, 1.0)
    whole_peak = traced_peak(lambda: fisher._principal(p, nodes, 1.0, True))
    monkeypatch.setattr(fisher, "PRINCIPAL_BLOCK_ENTRIES", 7 * 40)  # blocks of 7 positions
    blocks = fisher.det_fim_unchecked(p, nodes, 1.0), fisher.grad_det_fim_unchecked(p, nodes, 1.0)
    for got, want in zip(blocks, whole, strict=True):
        np.testing.assert_array_equal(got, want)
    # a block's temporaries at a time, not the 300 positions' (300 / 7: ~40 times fewer)
    assert traced_peak(lambda: fisher._principal(p, nodes, 1.0, True)) < whole_peak / 10
