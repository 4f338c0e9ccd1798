"""Keep-out zones: discs and convex polygons, their signed distance and its derivatives.

The signed Euclidean distance ``sd_Z(p)`` (positive outside, minus the depth inside) is convex
for a convex zone; :mod:`locsec.models.safety` builds the HO-CBF rows on it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from locsec.checks import COORD_MAX, as_nonneg_scalar, as_points
from locsec.errors import ValidationError

__all__ = ["Disc", "Polygon", "Zone", "segment_distance", "segment_distances"]

FloatArray = NDArray[np.float64]


def _derivatives_of_distance(gap: FloatArray, dist: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Unit gradient ``gap / dist`` and Hessian ``(I - g g^T) / dist`` of ``||gap||``; at
    ``dist == 0`` the gradient is ``(1, 0)`` (a subgradient) and the Hessian 0."""
    zero = dist == 0.0
    safe = np.where(zero, 1.0, dist)
    grad = gap / safe[..., None]
    grad[zero] = (1.0, 0.0)
    eye = np.eye(2)
    hess = (eye - grad[..., :, None] * grad[..., None, :]) / safe[..., None, None]
    hess[zero] = 0.0
    return grad, hess


def segment_distance(zone: Disc | Polygon, a: FloatArray, b: FloatArray) -> FloatArray:
    """The minimum over ``s`` in [0, 1] of ``sd(a + s (b - a))`` for one zone and segments
    ``a -> b`` (each ``(..., 2)``), ``(...)``: trusted arrays (see
    :meth:`locsec.models.safety.Safety.segment_distance`)."""
    d = b - a
    if isinstance(zone, Disc):
        rel = np.asarray(zone.center) - a
        length2 = np.sum(d * d, axis=-1)
        s = np.clip(np.sum(rel * d, axis=-1) / np.where(length2 > 0, length2, 1.0), 0.0, 1.0)
        return zone.signed_distance(a + s[..., None] * d)
    return _polygon_segment_distance(zone, a, b)


def segment_distances(zones: Sequence[Disc | Polygon], a: FloatArray, b: FloatArray) -> FloatArray:
    """:func:`segment_distance` for every zone, ``(..., Z)``, bit for bit: the discs at once (a
    robot's look-ahead asks this at every step of every escape rule), the polygons one by one."""
    out = np.empty((*a.shape[:-1], len(zones)))
    discs = [(k, zone) for k, zone in enumerate(zones) if isinstance(zone, Disc)]
    if discs:
        centre = np.array([zone.center for _, zone in discs], dtype=np.float64)  # (D, 2)
        radius = np.array([zone.radius for _, zone in discs], dtype=np.float64)
        d = (b - a)[..., None, :]
        rel = centre - a[..., None, :]
        length2 = np.sum(d * d, axis=-1)
        s = np.clip(np.sum(rel * d, axis=-1) / np.where(length2 > 0, length2, 1.0), 0.0, 1.0)
        gap = a[..., None, :] + s[..., None] * d - centre
        out[..., [k for k, _ in discs]] = np.hypot(gap[..., 0], gap[..., 1]) - radius
    for k, zone in enumerate(zones):
        if not isinstance(zone, Disc):
            out[..., k] = segment_distance(zone, a, b)
    return out


def _polygon_segment_distance(zone: Polygon, a: FloatArray, b: FloatArray) -> FloatArray:
    """:func:`segment_distance` of a convex polygon in closed form, segments ``a -> b``.

    Let ``g(s) = max_e n_e . (a + s d) - o_e`` (the largest edge-line value): ``g <= sd``
    everywhere and ``g = sd`` inside (and on) the polygon. If the segment meets the polygon,
    ``min sd`` is attained inside, so it is ``min g`` over ``[0, 1]``: ``g`` is convex and
    piecewise linear, its minimum at an end or where two edge lines cross. Else the two convex
    sets are apart and their distance is attained at a vertex of one: an end of the segment
    against the polygon, or a polygon vertex against the segment.
    """
    n, o, v, d = zone.normals, zone.offsets, zone.vertices, b - a
    c = np.einsum("...k,ek->...e", a, n) - o  # g's lines: c_e + s k_e, (..., E)
    k = np.einsum("...k,ek->...e", d, n)
    i, j = np.triu_indices(len(o), 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        cross = (c[..., j] - c[..., i]) / (k[..., i] - k[..., j])
    cross = np.where(np.isfinite(cross), np.clip(cross, 0.0, 1.0), 0.0)
    ends = np.broadcast_to(np.array([0.0, 1.0]), (*c.shape[:-1], 2))
    s = np.concatenate([ends, cross], axis=-1)  # (..., P) candidate minimisers of g
    lowest = np.min(np.max(c[..., None, :] + s[..., :, None] * k[..., None, :], axis=-1), axis=-1)
    # Apart: the ends against the polygon, the vertices against the segment.
    ends_sd = np.minimum(zone.signed_distance(a), zone.signed_distance(b))
    rel = v - a[..., None, :]  # (..., V, 2)
    length2 = np.sum(d * d, axis=-1)[..., None]
    t = np.clip(np.einsum("...vk,...k->...v", rel, d) / np.where(length2 > 0, length2, 1.0), 0, 1)
    gap = rel - t[..., None] * d[..., None, :]
    vertex = np.min(np.hypot(gap[..., 0], gap[..., 1]), axis=-1)
    return np.where(lowest <= 0.0, lowest, np.minimum(ends_sd, vertex))


@dataclass(frozen=True)
class Disc:
    """A circular keep-out zone.

    Parameters
    ----------
    center : (float, float)
        Centre in metres.
    radius : float
        Radius in metres, ``>= 0`` (0: a point, kept ``margin`` away).
    """

    center: tuple[float, float]
    radius: float

    def __post_init__(self) -> None:
        centre = as_points("center", self.center, 2, ndim=1)
        radius = as_nonneg_scalar("radius", self.radius)
        if radius > COORD_MAX:
            raise ValidationError("radius", radius, f"must be at most {COORD_MAX:g}")
        object.__setattr__(self, "center", (float(centre[0]), float(centre[1])))
        object.__setattr__(self, "radius", radius)

    def signed_distance(self, p: FloatArray) -> FloatArray:
        """``||p - center|| - radius`` for points ``(..., 2)``."""
        gap = p - np.asarray(self.center)
        return np.hypot(gap[..., 0], gap[..., 1]) - self.radius

    def derivatives(self, p: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Signed distance ``(...)``, its gradient ``(..., 2)`` and Hessian ``(..., 2, 2)``."""
        gap = p - np.asarray(self.center)
        dist = np.hypot(gap[..., 0], gap[..., 1])
        grad, hess = _derivatives_of_distance(gap, dist)
        return dist - self.radius, grad, hess


@dataclass(frozen=True)
class Polygon:
    """A convex polygonal keep-out zone.

    Parameters
    ----------
    vertices : array_like, shape (V, 2)
        At least 3 vertices in order (either orientation; stored counter-clockwise), forming a
        convex polygon of positive area; consecutive vertices distinct.
    """

    vertices: FloatArray
    normals: FloatArray = field(init=False, repr=False, compare=False)
    offsets: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        v = as_points("vertices", self.vertices, 2, ndim=2).copy()
        if v.shape[0] < 3:
            raise ValidationError("vertices", v, "needs at least 3 vertices")
        scale = max(1.0, float(np.abs(v).max()))
        edges = np.roll(v, -1, axis=0) - v
        lengths = np.hypot(edges[:, 0], edges[:, 1])
        # Areas and turns are measured against the polygon's own size (a 0.5 m square at 1e6 is
        # a square), plus what rounding the coordinates' magnitude leaves in them.
        size = float(np.ptp(v, axis=0).max())
        tol = 1e-12 * size**2 + 1e-13 * scale * size
        if np.any(lengths <= 1e-12 * scale):
            k = int(np.argmax(lengths <= 1e-12 * scale))
            raise ValidationError(
                f"vertices[{(k + 1) % len(v)}]",
                v[(k + 1) % len(v)].tolist(),
                f"repeats vertices[{k}]",
            )
        w = v - v[0]  # the shoelace about a vertex: no cancellation of large coordinates
        area = 0.5 * float(np.sum(w[:, 0] * np.roll(w[:, 1], -1) - np.roll(w[:, 0], -1) * w[:, 1]))
        if abs(area) <= tol:
            turns = edges[:, 0] * np.roll(edges[:, 1], -1) - edges[:, 1] * np.roll(edges[:, 0], -1)
            # No net area: collinear points (no turn anywhere), or an outline whose edges cross
            # and whose loops cancel (a bow tie).
            why = (
                "collinear points" if np.all(np.abs(turns) <= tol) else "its edges cross each other"
            )
            raise ValidationError("vertices", v, f"enclose no area ({why})")
        given = v.tolist()
        if area < 0:  # clockwise: reverse
            v = v[::-1].copy()
            edges = np.roll(v, -1, axis=0) - v
            lengths = np.hypot(edges[:, 0], edges[:, 1])
        turn = edges[:, 0] * np.roll(edges[:, 1], -1) - edges[:, 1] * np.roll(edges[:, 0], -1)
        # Convex: no right turn, and the edge directions turn once around (no star polygon).
        heading = np.arctan2(edges[:, 1], edges[:, 0])
        bend = np.mod(np.roll(heading, -1) - heading + np.pi, 2 * np.pi) - np.pi
        if np.any(turn < -tol):
            k = (int(np.argmax(turn < -tol)) + 1) % len(v)  # the vertex after edge k
            k = len(v) - 1 - k if area < 0 else k  # in the order given
            raise ValidationError(
                "vertices", given, f"must form a convex polygon (it bends inwards at [{k}])"
            )
        if abs(float(np.sum(bend)) - 2 * np.pi) > 1e-6:
            raise ValidationError(
                "vertices", given, "must form a convex polygon (its edges cross each other)"
            )
        normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1) / lengths[:, None]
        for name, arr in (("vertices", v), ("normals", normals)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        offsets = np.einsum("ek,ek->e", normals, v)
        offsets.setflags(write=False)
        object.__setattr__(self, "offsets", offsets)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Polygon) and np.array_equal(self.vertices, other.vertices)

    def __hash__(self) -> int:
        return hash(self.vertices.tobytes())

    def signed_distance(self, p: FloatArray) -> FloatArray:
        """Euclidean signed distance ``(...)`` of points ``(..., 2)`` (negative inside): the
        value of :meth:`derivatives`, bit for bit, without the gradient and Hessian."""
        v, n = self.vertices, self.normals
        edge = np.roll(v, -1, axis=0) - v
        inner = np.max(np.einsum("...k,ek->...e", p, n) - self.offsets, axis=-1)
        rel = p[..., None, :] - v  # (..., V, 2)
        tau = np.clip(np.einsum("...ek,ek->...e", rel, edge) / np.sum(edge * edge, axis=1), 0, 1)
        gap = rel - tau[..., None] * edge
        d_near = np.min(np.hypot(gap[..., 0], gap[..., 1]), axis=-1)
        return np.where((inner > 0.0) & (d_near > 0.0), d_near, inner)

    def derivatives(self, p: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Signed distance ``(...)``, a (sub)gradient ``(..., 2)`` and the Hessian
        ``(..., 2, 2)``.

        Inside (and on the boundary) the signed distance is ``max_e n_e . p - o_e`` over the
        edges, its gradient that edge's outward normal, its Hessian 0; outside it is the
        distance to the nearest boundary point ``q``, with gradient ``(p - q) / ||p - q||`` and
        Hessian 0 in an edge's region, ``(I - g g^T) / ||p - q||`` in a vertex's.
        """
        v, n = self.vertices, self.normals
        edge = np.roll(v, -1, axis=0) - v
        plane = np.einsum("...k,ek->...e", p, n) - self.offsets
        deepest = np.argmax(plane, axis=-1)
        inner = np.take_along_axis(plane, deepest[..., None], axis=-1)[..., 0]
        rel = p[..., None, :] - v  # (..., V, 2)
        tau = np.clip(np.einsum("...ek,ek->...e", rel, edge) / np.sum(edge * edge, axis=1), 0, 1)
        gap = rel - tau[..., None] * edge
        dist = np.hypot(gap[..., 0], gap[..., 1])
        near = np.argmin(dist, axis=-1)
        pick = near[..., None]
        d_near = np.take_along_axis(dist, pick, axis=-1)[..., 0]
        g_near = np.take_along_axis(gap, pick[..., None], axis=-2)[..., 0, :]
        t_near = np.take_along_axis(tau, pick, axis=-1)[..., 0]
        grad_out, hess_out = _derivatives_of_distance(g_near, d_near)
        at_vertex = (t_near <= 0.0) | (t_near >= 1.0)
        hess_out = np.where(at_vertex[..., None, None], hess_out, 0.0)
        outside = (inner > 0.0) & (d_near > 0.0)
        value = np.where(outside, d_near, inner)
        grad = np.where(outside[..., None], grad_out, n[deepest])
        hess = np.where(outside[..., None, None], hess_out, 0.0)
        return value, grad, hess


Zone = Disc | Polygon
