"""The Hessian's sandwich ``sum_k G_k^T H_k G_k`` in blocks of rows (locsec.control.objective):
the same bits as in one call, the sum an independent einsum gives, and a long window is no
longer one uninterruptible product of gigabytes (a map's H = 80 plan made Ctrl-C wait 6.5 s)."""

from __future__ import annotations

import numpy as np
import pytest

from locsec.control import objective


def _one_call(gain: np.ndarray, h: np.ndarray) -> np.ndarray:
    # the products of every row at once, summed over k (the sandwich before its blocks)
    flat = objective.flatten_gain(gain)
    out = np.matmul(flat.transpose(0, 1, 3, 2), np.matmul(h, flat)).sum(axis=1)
    r, w = gain.shape[0], gain.shape[2]
    return out.reshape(r, w, 2, w, 2)


@pytest.mark.parametrize(("rows", "steps", "width"), [(7, 4, 5), (37, 12, 9), (1, 3, 2), (0, 2, 2)])
@pytest.mark.parametrize("entries", [1, 2000, 1 << 22])
def test_blocks_of_rows_give_the_same_bits(rows, steps, width, entries, monkeypatch):
    monkeypatch.setattr(objective, "SANDWICH_BLOCK_ENTRIES", entries)
    rng = np.random.default_rng(rows + steps + width)
    gain = rng.standard_normal((rows, steps, width, 2, 2))
    h = rng.standard_normal((rows, steps, 2, 2))
    got = objective._sandwich(gain, h)
    assert np.array_equal(got, _one_call(gain, h))
    # G[k, i] is the (2, 2) block gain[r, k, i]: sum_k G[k, i]^T H_k G[k, j], from its definition
    independent = np.einsum("rkiab,rkac,rkjcd->ribjd", gain, h, gain)
    np.testing.assert_allclose(got, independent, rtol=1e-12, atol=1e-12)


def test_a_long_window_is_made_in_blocks_of_bounded_size():
    # H = 80 at 100 rows: 1.6 GB of products in one call before
    rows = objective.sandwich_block_rows(80, 80)
    assert 1 <= rows < 100
    assert rows * 80 * 160**2 <= objective.SANDWICH_BLOCK_ENTRIES
    assert objective.sandwich_block_rows(5, 5) * 5 * 10**2 <= objective.SANDWICH_BLOCK_ENTRIES
    assert objective.sandwich_block_rows(10**4, 10**4) == 1  # never below one row
