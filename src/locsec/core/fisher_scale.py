"""The exact length scale of the range-FIM kernels (:mod:`locsec.core.fisher`, its docstring).

``det J`` depends only on bearings, so the kernels work on offsets ``(q_j - p) / s`` with ``s`` a
power of two at or above the largest coordinate magnitude of the agent and the nodes: scaling by
a power of two is exact, so no square overflows or underflows whatever the coordinates' size.
Here: ``1 / s`` per position, whether the kernels may skip the scaling (the common case), the
undoing of it on derivatives (saturating at ``+-FLOAT_MAX``), and the coincidence radius.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "COINCIDENT",
    "COINCIDENT2",
    "FLOAT_MAX",
    "UNSCALED_MAX",
    "UNSCALED_MIN",
    "Scale",
    "inverse_scale",
    "inverse_scale_one",
    "length_scale",
    "saturate",
    "unscale",
]

FloatArray = NDArray[np.float64]

#: Relative distance under which a node counts as coinciding with the agent and is left out:
#: the node's offset is below ``COINCIDENT`` times the length scale ``s``
#: (see :mod:`locsec.core.fisher`).
COINCIDENT = 1e-12
#: Derivatives whose exact value is beyond the float range are returned as ``+-FLOAT_MAX``.
FLOAT_MAX = float(np.finfo(np.float64).max)
#: Its square: the kernels compare squared offsets.
COINCIDENT2 = COINCIDENT * COINCIDENT
_EXPONENT_BITS = np.int64(0x7FF0000000000000)
_ONE_ULP_EXPONENT = np.int64(1 << 52)  # adds one to the exponent field
#: Smallest length scale: ``1 / s`` stays a finite power of two.
_MIN_SCALE = 2.0**-1000
#: Up to this ``1 / s`` the scaled derivative sums (< ~1e265) times ``(1/s)**2`` cannot overflow.
_SAFE_INV_SCALE = 2.0**40
#: Within this range of ``1 / s`` the one-position float path may skip the (exact) scaling.
UNSCALED_MIN = 2.0**-64
UNSCALED_MAX = 2.0**64


def inverse_scale(p: FloatArray, nodes: FloatArray) -> FloatArray:
    """``1 / s`` per position: ``s`` the power of two at or above every coordinate magnitude.

    ``s >= max(|p|_inf, max_j |q_j|_inf)``, so the scaled offsets ``(q_j - p) / s`` lie in
    ``[-2, 2]``: their squares neither overflow nor (above the coincidence radius) underflow.
    ``nodes`` is ``(S, 2)``, or ``(..., S, 2)`` with each position's own nodes.
    """
    if nodes.ndim > 2:  # per position: the largest of its own nodes
        q_abs: Any = np.abs(nodes).max(axis=(-2, -1), initial=0.0)
    else:
        q_abs = float(np.abs(nodes).max()) if nodes.size else 0.0
    a = np.asarray(np.maximum(np.abs(p[..., 0]), np.abs(p[..., 1])))  # 0-d for one position
    np.maximum(a, q_abs, out=a)
    # 2**(floor(log2 a) + 1), as frexp would give, from the exponent bits (two integer ops).
    bits = a.view(np.int64)
    bits &= _EXPONENT_BITS
    bits += _ONE_ULP_EXPONENT
    np.maximum(a, _MIN_SCALE, out=a)
    return np.divide(1.0, a, out=a)


class Scale(NamedTuple):
    """How the kernels treat lengths for a batch of positions (see :func:`length_scale`).

    ``mult`` is ``1 / s`` per position when the offsets are scaled, None when they are used as
    they are; ``thr2`` is the squared coincidence radius in the units the kernels compute in
    (``COINCIDENT**2``, or ``(COINCIDENT s)**2`` per position, shaped to broadcast).
    """

    mult: FloatArray | None
    thr2: float | FloatArray


def length_scale(p: FloatArray, nodes: FloatArray, lead: tuple[None, ...] = (None,)) -> Scale:
    """The length scale of each position; ``lead`` indexes ``1 / s`` to broadcast over nodes.

    When every ``1 / s`` lies in ``[2**-64, 2**64]`` the kernels skip the scaling: multiplying by
    a power of two commutes with rounding, so the unscaled arithmetic gives the same bits and no
    intermediate can overflow there (coordinates from ~1e-19 to ~1e19, the common case). Outside
    that range they scale, and :func:`unscale` restores the units of the derivatives.
    """
    inv_s = inverse_scale(p, nodes)
    if inv_s.size == 0 or (
        float(inv_s.min()) >= UNSCALED_MIN and float(inv_s.max()) <= UNSCALED_MAX
    ):
        return Scale(None, (COINCIDENT2 / (inv_s * inv_s))[(..., *lead)])
    return Scale(inv_s[(..., *lead)], COINCIDENT2)


def inverse_scale_one(px: float, py: float, q_abs: float) -> float:
    """:func:`inverse_scale` for one position, in floats (the same power of two)."""
    a = max(abs(px), abs(py), q_abs)
    if a == 0.0:  # as the array path's exponent bits give: 2**-1022, raised to _MIN_SCALE
        return 1.0 / _MIN_SCALE
    _, exponent = math.frexp(a)
    return 1.0 / max(math.ldexp(1.0, exponent), _MIN_SCALE)


def unscale(values: FloatArray, inv_s: FloatArray | None, power: int) -> FloatArray:
    """``values * inv_s**power`` in place, saturated at ``+-FLOAT_MAX`` (never inf or NaN).

    ``inv_s`` None: the values are already in the units of the inputs.
    """
    if power == 0 or inv_s is None:
        return values
    if inv_s.size == 0 or float(inv_s.max()) <= _SAFE_INV_SCALE:
        for _ in range(power):
            values *= inv_s
        return values
    with np.errstate(over="ignore"):
        for _ in range(power):
            values *= inv_s
    return np.clip(values, -FLOAT_MAX, FLOAT_MAX, out=values)


def saturate(x: float) -> float:
    return min(max(x, -FLOAT_MAX), FLOAT_MAX)
