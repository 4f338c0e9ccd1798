"""Measurement models of the adversary's nodes: range, bearing, received power, time difference.

The letter's nodes measure ranges with noise of fixed variance, eq. (1), whose Fisher information
does not depend on the distance (Section II-A). Real networks measure bearings, received signal
strength or time differences, and their information falls with distance. Each model here is a
small frozen object with its parameters; a :class:`locsec.models.network.Network` mixes them node
by node.

Information of one node
-----------------------
For a node at ``q`` and the agent at ``p``, with ``d = ||q - p||``, ``u = (q - p) / d`` and
``u_perp`` the unit vector perpendicular to it, every model's Fisher information of ``p`` is

.. math:: J_j(p) = a_j(d)\\, u u^T + b_j(d)\\, u_\\perp u_\\perp^T,

a radial term ``a`` (along the line of sight) and a tangential term ``b``, both of the form

.. math:: a(d) = A_1 (d / d_0)^{-m} + A_2 / d^2, \\qquad b(d) = B / d^2.

- ``Range(sigma, exponent=n, d0)``: ``A_1 = 1 / sigma^2``, ``m = n``, ``A_2 = n^2 / 2``, ``B = 0``;
- ``Bearing(sigma)``: ``B = 1 / sigma^2``, the rest 0;
- ``RSS(sigma_db, exponent=n, ...)``: ``A_2 = kappa^2``, the rest 0;
- ``TDOA(sigma, reference)``: ``A_1 = 1 / sigma^2``, ``m = 0``, the rest 0, plus the coupling;

with ``kappa = 10 n / (sigma_db ln 10)``. The range term ``A_2`` is the information of a variance
that depends on the parameter: a Gaussian of variance ``v(d) = sigma^2 (d / d0)^n`` carries
``1 / v + v'^2 / (2 v^2) = 1 / v + n^2 / (2 d^2)`` along ``u``. ``Range(sigma)`` (``n = 0``) is
eq. (1) and its information ``u u^T / sigma^2`` is the letter's. A TDOA node measures its range
minus its reference node's, both with their own time-of-arrival noise, so the reference noise is
shared by every difference; the information of a TDOA group is (Sherman-Morrison on the
correlated covariance ``diag(sigma_j^2) + sigma_r^2 1 1^T``)

.. math:: J_g = \\sum_{j \\in g} w_j u_j u_j^T - v v^T / W,
          \\quad v = \\sum_{j \\in g} w_j u_j, \\quad W = \\sum_{j \\in g} w_j,
          \\quad w_j = 1 / \\sigma_j^2,

the sum running over the group's nodes, its reference included (the information of time of
arrival with an unknown emission time; :class:`locsec.models.network.Network` adds the coupling).

Measurements
------------
``Range``: ``r = d + sigma (d / d0)^(n/2) z``. ``Bearing``: the angle of the agent seen from the
node, ``theta = atan2(p_y - q_y, p_x - q_x) + sigma z`` wrapped to ``[-pi, pi)``; the likelihood
is a Gaussian in the wrapped residual (``sigma <= 1`` rad, where it is the wrapped normal's to
within its ``P(|z| > pi / sigma)`` tail). ``RSS``: ``P = p0_dbm - 10 n log10(d / d0) + sigma_db z``
(dBm, log-normal shadowing). ``TDOA``: ``m_j = d_j - d_r + sigma_j z_j - sigma_r z_r`` for each
node ``j`` of the group of reference ``r``; the reference's own entry is defined as exactly 0
(its difference with itself) and carries no likelihood term. ``z`` is standard normal, one per
node (common random numbers). Where a measurement's mean or noise is singular at the node itself
(``d -> 0``: RSS's log, a range noise that vanishes with distance) the distance is floored at
``DISTANCE_FLOOR * d0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from locsec.checks import as_points
from locsec.errors import ValidationError

__all__ = [
    "DISTANCE_FLOOR",
    "KINDS",
    "RSS",
    "TDOA",
    "Bearing",
    "InformationTerms",
    "Range",
    "SensorModel",
    "wrap_angle",
]

FloatArray = NDArray[np.float64]

#: Relative distance (in units of the model's ``d0``) below which a measurement's mean and noise
#: are evaluated at the floor instead (RSS's log and a vanishing range noise are singular at 0).
DISTANCE_FLOOR = 1e-9
_LN10 = math.log(10.0)
_LOG_2PI = math.log(2.0 * math.pi)
_REAL = (int, float, np.integer, np.floating)


def _real(name: str, value: object, low: float, high: float, *, open_low: bool = False) -> float:
    """A real number (no boolean, no string) in ``[low, high]`` (``(low, high]``), as a float."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, _REAL):
        raise ValidationError(name, value, "must be a real number")
    try:
        x = float(value)
    except OverflowError:
        raise ValidationError(name, value, "must be finite") from None
    if not math.isfinite(x):
        raise ValidationError(name, x, "must be a finite number")
    if x < low or x > high or (open_low and x == low):
        bracket = "(" if open_low else "["
        raise ValidationError(name, x, f"must be in {bracket}{low:g}, {high:g}]")
    return x


def wrap_angle(x: ArrayLike) -> FloatArray:
    """Angles wrapped to ``[-pi, pi)``."""
    return np.mod(np.asarray(x, dtype=float) + np.pi, 2.0 * np.pi) - np.pi


class InformationTerms(NamedTuple):
    """Radial and tangential information of a node and their first two distance derivatives.

    ``a, da, d2a`` are ``a(d), a'(d), a''(d)`` (along the line of sight), ``b, db, d2b`` the same
    for the tangential term (see the module docstring).
    """

    a: FloatArray
    da: FloatArray
    d2a: FloatArray
    b: FloatArray
    db: FloatArray
    d2b: FloatArray


class Coefficients(NamedTuple):
    """``a(d) = a1 (d / d0)^-m + a2 / d^2``, ``b(d) = b2 / d^2`` (per node or scalars)."""

    a1: float | FloatArray
    m: float | FloatArray
    d0: float | FloatArray
    a2: float | FloatArray
    b2: float | FloatArray


def information_terms(d: FloatArray, c: Coefficients, order: int = 2) -> InformationTerms:
    """:class:`InformationTerms` at distances ``d > 0`` for coefficients ``c`` (broadcast).

    Derivatives above ``order`` are returned as zeros of the right shape (not computed).
    """
    inv = 1.0 / d
    inv2 = inv * inv
    m = np.asarray(c.m, dtype=float)
    if np.all(m == 0.0):
        power = c.a1 * np.ones_like(d)
    else:
        power = c.a1 * (d / c.d0) ** (-m)
    a = power + c.a2 * inv2
    b = c.b2 * inv2
    zero = np.zeros_like(a)
    if order < 1:
        return InformationTerms(a, zero, zero, b, zero, zero)
    da = -(m * power + 2.0 * c.a2 * inv2) * inv
    db = -2.0 * c.b2 * inv2 * inv
    if order < 2:
        return InformationTerms(a, da, zero, b, db, zero)
    d2a = (m * (m + 1.0) * power + 6.0 * c.a2 * inv2) * inv2
    d2b = 6.0 * c.b2 * inv2 * inv2
    return InformationTerms(a, da, d2a, b, db, d2b)


def _distance(p: ArrayLike, node: ArrayLike) -> FloatArray:
    p_arr = as_points("p", p)
    q = as_points("node", node, ndim=1)
    return np.hypot(p_arr[..., 0] - q[0], p_arr[..., 1] - q[1])


class _Model:
    """Shared methods of the models (their coefficients define the information)."""

    kind: ClassVar[str]

    def coefficients(self) -> Coefficients:  # pragma: no cover - every model overrides it
        raise NotImplementedError

    def information(self, distance: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Radial and tangential information ``(a(d), b(d))`` at distances ``d > 0``.

        ``J_j = a u u^T + b u_perp u_perp^T`` (module docstring); for TDOA the node's own
        time-of-arrival term (the group's coupling is the network's).
        """
        t = information_terms(self._checked_distance(distance), self.coefficients(), order=0)
        return t.a, t.b

    def information_derivatives(self, distance: ArrayLike) -> InformationTerms:
        """``a, a', a'', b, b', b''`` at distances ``d > 0`` (for the gradient and Hessian)."""
        return information_terms(self._checked_distance(distance), self.coefficients())

    def node_information(self, p: ArrayLike, node: ArrayLike) -> FloatArray:
        """This node's FIM ``J_j(p)`` (shape ``(..., 2, 2)``; zero where ``p`` is the node)."""
        p_arr = as_points("p", p)
        q = as_points("node", node, ndim=1)
        dx, dy = q[0] - p_arr[..., 0], q[1] - p_arr[..., 1]
        d = np.hypot(dx, dy)
        far = d > 0
        safe = np.where(far, d, 1.0)
        t = information_terms(safe, self.coefficients(), order=0)
        ux, uy = dx / safe, dy / safe
        a, b = np.where(far, t.a, 0.0), np.where(far, t.b, 0.0)
        out = np.empty((*d.shape, 2, 2))
        out[..., 0, 0] = a * ux * ux + b * uy * uy
        out[..., 1, 1] = a * uy * uy + b * ux * ux
        out[..., 0, 1] = out[..., 1, 0] = (a - b) * ux * uy
        return out

    @staticmethod
    def _checked_distance(distance: ArrayLike) -> FloatArray:
        from locsec.checks import as_array

        d = as_array("distance", distance)
        if d.size and not (d.min() > 0 and np.isfinite(d).all()):
            raise ValidationError("distance", distance, "must be finite and > 0")
        return d


@dataclass(frozen=True)
class Range(_Model):
    """Range measurement ``r = d + sigma (d / d0)^(exponent/2) z``, eq. (1) for ``exponent = 0``.

    Parameters
    ----------
    sigma : float
        Noise standard deviation at distance ``d0`` (m), in ``[1e-9, 1e9]``.
    exponent : float
        The noise variance grows as ``(d / d0)^exponent``, in ``[0, 8]`` (0: the letter's fixed
        variance).
    d0 : float
        Reference distance (m), in ``[1e-9, 1e9]``; irrelevant when ``exponent`` is 0.
    """

    sigma: float
    exponent: float = 0.0
    d0: float = 1.0
    kind: ClassVar[str] = "range"

    def __post_init__(self) -> None:
        object.__setattr__(self, "sigma", _real("sigma", self.sigma, 1e-9, 1e9))
        object.__setattr__(self, "exponent", _real("exponent", self.exponent, 0.0, 8.0))
        object.__setattr__(self, "d0", _real("d0", self.d0, 1e-9, 1e9))

    def coefficients(self) -> Coefficients:
        n = self.exponent
        return Coefficients(1.0 / self.sigma**2, n, self.d0, 0.5 * n * n, 0.0)

    def mean(self, p: ArrayLike, node: ArrayLike) -> FloatArray:
        """Noise-free measurement: the distance ``d``."""
        return _distance(p, node)

    def std(self, p: ArrayLike, node: ArrayLike) -> FloatArray:
        """Noise standard deviation ``sigma (d / d0)^(exponent/2)`` (distance floored)."""
        return range_std(_distance(p, node), self.sigma, self.exponent, self.d0)


@dataclass(frozen=True)
class Bearing(_Model):
    """Angle of arrival: ``theta = atan2(p_y - q_y, p_x - q_x) + sigma z`` (rad, wrapped).

    Information ``u_perp u_perp^T / (sigma^2 d^2)``.

    Parameters
    ----------
    sigma : float
        Bearing noise standard deviation (rad), in ``[1e-9, 1]``.
    """

    sigma: float
    kind: ClassVar[str] = "bearing"

    def __post_init__(self) -> None:
        object.__setattr__(self, "sigma", _real("sigma", self.sigma, 1e-9, 1.0))

    def coefficients(self) -> Coefficients:
        return Coefficients(0.0, 0.0, 1.0, 0.0, 1.0 / self.sigma**2)

    def mean(self, p: ArrayLike, node: ArrayLike) -> FloatArray:
        """Noise-free bearing of the agent seen from the node, in ``(-pi, pi]``."""
        p_arr = as_points("p", p)
        q = as_points("node", node, ndim=1)
        return np.arctan2(p_arr[..., 1] - q[1], p_arr[..., 0] - q[0])


@dataclass(frozen=True)
class RSS(_Model):
    """Received power ``P = p0_dbm - 10 exponent log10(d / d0) + sigma_db z`` (dBm).

    Log-normal shadowing; information ``(10 exponent / (sigma_db ln 10))^2 / d^2`` along the
    line of sight.

    Parameters
    ----------
    sigma_db : float
        Shadowing standard deviation (dB), in ``[1e-6, 100]``.
    exponent : float
        Path-loss exponent, in ``(0, 10]`` (2: free space).
    p0_dbm : float
        Power received at ``d0`` (dBm), in ``[-300, 300]``.
    d0 : float
        Reference distance (m), in ``[1e-9, 1e9]``.
    """

    sigma_db: float
    exponent: float
    p0_dbm: float = -40.0
    d0: float = 1.0
    kind: ClassVar[str] = "rss"

    def __post_init__(self) -> None:
        object.__setattr__(self, "sigma_db", _real("sigma_db", self.sigma_db, 1e-6, 100.0))
        object.__setattr__(
            self, "exponent", _real("exponent", self.exponent, 0.0, 10.0, open_low=True)
        )
        object.__setattr__(self, "p0_dbm", _real("p0_dbm", self.p0_dbm, -300.0, 300.0))
        object.__setattr__(self, "d0", _real("d0", self.d0, 1e-9, 1e9))

    def coefficients(self) -> Coefficients:
        kappa = 10.0 * self.exponent / (self.sigma_db * _LN10)
        return Coefficients(0.0, 0.0, self.d0, kappa * kappa, 0.0)

    def mean(self, p: ArrayLike, node: ArrayLike) -> FloatArray:
        """Noise-free received power (dBm), the distance floored at ``DISTANCE_FLOOR * d0``."""
        return rss_mean(_distance(p, node), self.p0_dbm, self.exponent, self.d0)


@dataclass(frozen=True)
class TDOA(_Model):
    """Time difference of arrival against a reference node, in metres (times the wave speed).

    Node ``j`` measures ``m_j = d_j - d_r + sigma_j z_j - sigma_r z_r``: its own and the
    reference's time-of-arrival noise, so every difference of a group shares the reference's
    noise (correlated, included in the sampling, the likelihood and the FIM). The reference node
    is itself a ``TDOA`` node whose ``reference`` is its own index; its entry of a measurement
    vector is exactly 0.

    Parameters
    ----------
    sigma : float
        This node's time-of-arrival noise standard deviation (m), in ``[1e-9, 1e9]``.
    reference : int
        Index of the group's reference node in the network (``>= 0``, not a boolean).
    """

    sigma: float
    reference: int
    kind: ClassVar[str] = "tdoa"

    def __post_init__(self) -> None:
        object.__setattr__(self, "sigma", _real("sigma", self.sigma, 1e-9, 1e9))
        ref = self.reference
        if isinstance(ref, bool | np.bool_) or not isinstance(ref, int | np.integer) or ref < 0:
            raise ValidationError("reference", ref, "must be a node index (an integer >= 0)")
        object.__setattr__(self, "reference", int(ref))

    def coefficients(self) -> Coefficients:
        return Coefficients(1.0 / self.sigma**2, 0.0, 1.0, 0.0, 0.0)


#: The model of each ``kind`` name (as scenario files spell it).
KINDS: dict[str, type[_Model]] = {"range": Range, "bearing": Bearing, "rss": RSS, "tdoa": TDOA}
SensorModel = Range | Bearing | RSS | TDOA


# -- measurement kernels shared by the models and the network (parameters broadcast) ---------
def range_std(d: FloatArray, sigma: ArrayLike, exponent: ArrayLike, d0: ArrayLike) -> FloatArray:
    """``sigma (max(d / d0, floor))^(exponent / 2)``."""
    exponent = np.asarray(exponent, dtype=float)
    if np.all(exponent == 0.0):
        return np.broadcast_to(np.asarray(sigma, dtype=float), d.shape).copy()
    ratio = np.maximum(d / np.asarray(d0, dtype=float), DISTANCE_FLOOR)
    return sigma * ratio ** (0.5 * exponent)


def rss_mean(d: FloatArray, p0: ArrayLike, exponent: ArrayLike, d0: ArrayLike) -> FloatArray:
    """``p0 - 10 n log10(max(d / d0, floor))``."""
    ratio = np.maximum(d / np.asarray(d0, dtype=float), DISTANCE_FLOOR)
    return p0 - 10.0 * np.asarray(exponent) * np.log10(ratio)


def gaussian_logpdf(resid: FloatArray, std: ArrayLike) -> FloatArray:
    """``log N(resid; 0, std^2)``."""
    z = resid / np.asarray(std, dtype=float)
    return -0.5 * z * z - np.log(std) - 0.5 * _LOG_2PI
