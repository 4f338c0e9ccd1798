"""The det J engine's sums over nodes add the terms left to right, as the node-by-node path
does, whatever the batch (:func:`locsec.core.fisher._node_sum`): the two paths give the same
bits, so a result does not depend on the batch size that picks one. Root cause of the speed
defect this file also guards: the sum was a Python loop over the nodes (1000 steps per sum
with 1000 nodes; a Taylor decision over 4096 node sets of 1000 nodes took over 100 s)."""

from __future__ import annotations

import numpy as np
import pytest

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
