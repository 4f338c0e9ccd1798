"""Adversarial sensing nodes: the range measurement model, eq. (1), and the models of
:mod:`locsec.core.sensing` mixed node by node."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from locsec.checks import RII_SUM_MAX, as_array, as_nodes, as_points
from locsec.core.fisher import (
    det_fim_unchecked,
    fim_unchecked,
    grad_det_fim_unchecked,
    hess_det_fim_unchecked,
)
from locsec.core.sensing import (
    RSS,
    TDOA,
    Bearing,
    Coefficients,
    Range,
    range_std,
    rss_mean,
    wrap_angle,
)
from locsec.core.sensor_fim import TdoaGroups, sensor_fim
from locsec.errors import ValidationError, require_finite

__all__ = ["Network"]

FloatArray = NDArray[np.float64]

_LOG_2PI = float(np.log(2.0 * np.pi))
#: Smallest accepted range noise std: below it ``(sum of 1/sigma^2)^2`` can overflow a float.
MIN_SIGMA = 1e-50
_MODELS = (Range, Bearing, RSS, TDOA)
_KIND_CODE = {"range": 0, "bearing": 1, "rss": 2, "tdoa": 3}


def _per_node(name: str, value: ArrayLike, n_nodes: int) -> NDArray[np.float64]:
    """A scalar or one value per node, as an ``(S,)`` array."""
    arr = as_array(name, value)  # strict: no booleans, strings or None
    if arr.ndim == 0:
        return np.full(n_nodes, float(arr))
    if arr.shape != (n_nodes,):
        raise ValidationError(name, arr, f"must be one number or one per node ({n_nodes})")
    return arr.copy()


def _sensor_list(sensors: object, n_nodes: int) -> tuple[Any, ...]:
    """One model per node from one model or a sequence of ``S`` models (checked)."""
    if isinstance(sensors, _MODELS):
        return (sensors,) * n_nodes
    if isinstance(sensors, str | bytes) or not isinstance(sensors, Sequence | np.ndarray):
        raise ValidationError(
            "sensors", sensors, "must be a sensor model (Range, Bearing, RSS, TDOA) or one per node"
        )
    models = tuple(sensors)
    if len(models) != n_nodes:
        raise ValidationError(
            "sensors", f"{len(models)} models", f"must be one model or one per node ({n_nodes})"
        )
    for j, m in enumerate(models):
        if not isinstance(m, _MODELS):
            raise ValidationError(
                f"sensors[{j}]", m, "must be a sensor model (Range, Bearing, RSS, TDOA)"
            )
    return models


@dataclass(frozen=True)
class Network:
    """Static adversarial sensing network.

    Without ``sensors`` (the default) it is the letter's range network: measurements follow
    eq. (1), ``r_j = ||p - q_j|| + n_j``, ``n_j ~ N(0, sigma_j**2)`` independent across nodes and
    time, and every method runs the range-only kernels of :mod:`locsec.core.fisher` (the fast path).
    With ``sensors`` each node measures with its own model of :mod:`locsec.core.sensing` (range with
    distance-dependent noise, bearing, received power, time difference); the information of node
    ``j`` is ``a_j(d) u u^T + b_j(d) u_perp u_perp^T`` (plus the coupling of a TDOA group) and
    every method stays O(S) per position. A network whose sensors are all ``Range(sigma)``
    (exponent 0) is the range network with those ``sigma`` and takes the fast path.

    Parameters
    ----------
    nodes : array_like, shape (S, 2)
        Node positions ``q_j`` in metres; at least one node, all distinct and finite.
    sigma : float or array_like, shape (S,), optional
        Range noise standard deviations ``sigma_j`` (positive, finite); default 1. Only without
        ``sensors`` (each model carries its own noise).
    rii : float or array_like, shape (S,), optional
        Range information intensities ``lambda_j`` used for the FIM. Default ``1 / sigma_j**2``,
        the Fisher information of one Gaussian range measurement. Only for range networks.
    sensors : sensor model or sequence of S models, optional
        :class:`~locsec.core.sensing.Range`, :class:`~locsec.core.sensing.Bearing`,
        :class:`~locsec.core.sensing.RSS` or :class:`~locsec.core.sensing.TDOA`: one for every
        node, or one per node. Stored as a tuple of ``S`` models; None for the range network.

    Attributes
    ----------
    plain : bool
        True for the letter's range network (fixed-variance range noise on every node): the
        fast path. Then ``sigma`` and ``rii`` are arrays; otherwise both are None and the
        likelihood's information is :meth:`fim` (:meth:`measurement_fim`).
    """

    nodes: NDArray[np.float64]
    sigma: NDArray[np.float64] | None = None
    rii: NDArray[np.float64] | None = None
    sensors: Any = None
    plain: bool = field(init=False, default=True)

    if TYPE_CHECKING:  # sensor networks' arrays, set by __post_init__ (not dataclass fields)
        _a1: FloatArray = field(init=False, repr=False, compare=False)
        _m: FloatArray = field(init=False, repr=False, compare=False)
        _d0: FloatArray = field(init=False, repr=False, compare=False)
        _a2: FloatArray = field(init=False, repr=False, compare=False)
        _b2: FloatArray = field(init=False, repr=False, compare=False)
        _code: NDArray[np.intp] = field(init=False, repr=False, compare=False)
        _std: FloatArray = field(init=False, repr=False, compare=False)
        _expo: FloatArray = field(init=False, repr=False, compare=False)
        _p0: FloatArray = field(init=False, repr=False, compare=False)
        _groups: TdoaGroups = field(init=False, repr=False, compare=False)
        _coefficients: Coefficients = field(init=False, repr=False, compare=False)

        def __init__(  # what the constructor takes (the fields hold the checked arrays)
            self,
            nodes: ArrayLike,
            sigma: ArrayLike | None = None,
            rii: ArrayLike | None = None,
            sensors: Any = None,
        ) -> None: ...

    def __post_init__(self) -> None:
        nodes = np.array(as_array("nodes", self.nodes))  # a strict conversion, then a copy
        if nodes.ndim != 2 or nodes.shape[1] != 2:
            raise ValidationError("nodes", nodes, "must be a list of [x, y] pairs")
        if nodes.shape[0] == 0:
            raise ValidationError("nodes", [], "needs at least one node")
        require_finite("nodes", nodes)
        as_nodes("nodes", nodes)  # and within +-COORD_MAX
        _, first, inverse = np.unique(nodes, axis=0, return_index=True, return_inverse=True)
        repeated = np.flatnonzero(first[inverse.ravel()] != np.arange(nodes.shape[0]))
        if repeated.size:
            k = int(repeated[0])
            earlier = int(first[inverse.ravel()[k]])
            raise ValidationError(f"nodes[{k}]", nodes[k], f"duplicates nodes[{earlier}]")
        n = nodes.shape[0]
        models = None
        if self.sensors is not None:
            models = _sensor_list(self.sensors, n)
            plain = all(type(m) is Range and m.exponent == 0.0 for m in models)
            # (a sigma equal to the models', as dataclasses.replace passes it back, is accepted)
            if self.sigma is not None and not (
                plain
                and np.array_equal(np.asarray(self.sigma, dtype=float), [m.sigma for m in models])
            ):
                raise ValidationError(
                    "sigma", self.sigma, "is set by the sensor models: give sensors or sigma"
                )
            if not plain and self.rii is not None:
                raise ValidationError(
                    "rii", self.rii, "applies to range networks only (the models give J)"
                )
            object.__setattr__(self, "sensors", models)
            object.__setattr__(self, "plain", plain)
            if not plain:
                self._setup_sensors(nodes, models)
                nodes.setflags(write=False)
                object.__setattr__(self, "nodes", nodes)
                object.__setattr__(self, "sigma", None)
                object.__setattr__(self, "rii", None)
                return
            sigma_in: ArrayLike = np.array([m.sigma for m in models])
        else:
            sigma_in = 1.0 if self.sigma is None else self.sigma
        sigma = _per_node("sigma", sigma_in, n)
        require_finite("sigma", sigma)
        if np.any(sigma <= 0):
            i = int(np.argmax(sigma <= 0))
            raise ValidationError(f"sigma[{i}]", float(sigma[i]), "must be positive")
        tiny = sigma < MIN_SIGMA
        if np.any(tiny):
            i = int(np.argmax(tiny))
            raise ValidationError(
                f"sigma[{i}]", float(sigma[i]), f"is below {MIN_SIGMA:g}: its information overflows"
            )
        if self.rii is None:
            rii = (1.0 / sigma) ** 2
        else:
            rii = _per_node("rii", self.rii, nodes.shape[0])
            require_finite("rii", rii)
            if np.any(rii < 0) or np.any(rii > MIN_SIGMA**-2):
                i = int(np.argmax((rii < 0) | (rii > MIN_SIGMA**-2)))
                raise ValidationError(f"rii[{i}]", float(rii[i]), "must be in [0, 1e100]")
            if rii.sum() > RII_SUM_MAX:
                raise ValidationError("rii", rii, f"must sum to at most {RII_SUM_MAX:g}")
        for name, arr in (("nodes", nodes), ("sigma", sigma), ("rii", rii)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    def _setup_sensors(self, nodes: FloatArray, models: tuple[Any, ...]) -> None:
        """Per-node parameter arrays of the sensor models and the TDOA groups (checked)."""
        n = nodes.shape[0]
        coef = [m.coefficients() for m in models]
        arrays = {
            "_a1": np.array([c.a1 for c in coef], dtype=float),
            "_m": np.array([c.m for c in coef], dtype=float),
            "_d0": np.array([c.d0 for c in coef], dtype=float),
            "_a2": np.array([c.a2 for c in coef], dtype=float),
            "_b2": np.array([c.b2 for c in coef], dtype=float),
            "_code": np.array([_KIND_CODE[m.kind] for m in models], dtype=np.intp),
            # The noise std of each model (sigma_db for RSS) and its exponent, reference, p0.
            "_std": np.array([getattr(m, "sigma", getattr(m, "sigma_db", 0.0)) for m in models]),
            "_expo": np.array([getattr(m, "exponent", 0.0) for m in models], dtype=float),
            "_p0": np.array([getattr(m, "p0_dbm", 0.0) for m in models], dtype=float),
        }
        refs: dict[int, list[int]] = {}
        for j, m in enumerate(models):
            if type(m) is not TDOA:
                continue
            r = m.reference
            if r >= n:
                raise ValidationError(
                    f"sensors[{j}].reference", r, f"must be a node index below {n}"
                )
            ref_model = models[r]
            if type(ref_model) is not TDOA or ref_model.reference != r:
                raise ValidationError(
                    f"sensors[{j}].reference",
                    r,
                    f"node {r} must be a TDOA node with reference = {r} (the group's reference)",
                )
            refs.setdefault(r, []).append(j)
        for r, group in refs.items():
            if len(group) < 2:  # a reference alone: a difference with nothing, no information
                raise ValidationError(
                    f"sensors[{r}].reference",
                    r,
                    "a TDOA reference needs at least one other TDOA node with reference = "
                    f"{r} (alone it measures nothing)",
                )
        members = tuple(np.array(sorted(v), dtype=np.intp) for v in refs.values())
        weights = tuple(1.0 / arrays["_std"][idx] ** 2 for idx in members)
        groups = TdoaGroups(tuple(refs), members, weights, tuple(float(w.sum()) for w in weights))
        for name, arr in arrays.items():
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "_groups", groups)
        object.__setattr__(
            self,
            "_coefficients",
            Coefficients(*(arrays[k] for k in ("_a1", "_m", "_d0", "_a2", "_b2"))),
        )

    @property
    def _range_sigma(self) -> FloatArray:
        """``sigma`` of a range network (``plain``)."""
        assert self.sigma is not None  # plain: __post_init__ sets it to an array
        return self.sigma

    @property
    def _range_rii(self) -> FloatArray:
        """``rii`` of a range network (``plain``)."""
        assert self.rii is not None  # plain: __post_init__ sets it to an array
        return self.rii

    @property
    def n_nodes(self) -> int:
        """Number of nodes ``S``."""
        return int(self.nodes.shape[-2])

    @property
    def kinds(self) -> tuple[str, ...]:
        """Each node's measurement: ``"range"``, ``"bearing"``, ``"rss"`` or ``"tdoa"``."""
        if self.sensors is None:
            return ("range",) * self.n_nodes
        return tuple(m.kind for m in self.sensors)

    def ranges(self, p: ArrayLike) -> NDArray[np.float64]:
        """True distances ``d_j = ||p - q_j||``, shape ``(..., S)``, for ``p`` ``(..., 2)``."""
        p = as_points("p", p)
        # nodes[..., j, :]: also a per-run node set (locsec.models.uncertain.RunNetwork's views)
        dx = p[..., 0, None] - self.nodes[..., 0]
        dy = p[..., 1, None] - self.nodes[..., 1]
        return np.sqrt(dx * dx + dy * dy)

    # -- measurements ------------------------------------------------------------------------
    def mean_measurement(self, p: ArrayLike) -> NDArray[np.float64]:
        """Noise-free measurements ``(..., S)`` at ``p`` (ranges, bearings, dBm, differences).

        A TDOA reference's entry is 0 (see :class:`~locsec.core.sensing.TDOA`).
        """
        p = as_points("p", p)
        if self.plain:
            return self.ranges(p)
        return self._mean_and_std(p)[0]

    def _mean_and_std(self, p: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Mean ``(..., S)`` and the independent noise std ``(..., S)`` of every node."""
        d = self.ranges(p)
        code = self._code
        mean = d.copy()
        std = np.broadcast_to(self._std, d.shape).copy()
        rng_nodes = code == 0
        if np.any(rng_nodes & (self._expo != 0.0)):
            std[..., rng_nodes] = range_std(
                d[..., rng_nodes], self._std[rng_nodes], self._expo[rng_nodes], self._d0[rng_nodes]
            )
        brg = code == 1
        if np.any(brg):
            q = self.nodes[..., brg, :]
            mean[..., brg] = np.arctan2(p[..., 1, None] - q[..., 1], p[..., 0, None] - q[..., 0])
        rss = code == 2
        if np.any(rss):
            mean[..., rss] = rss_mean(d[..., rss], self._p0[rss], self._expo[rss], self._d0[rss])
        for ref, idx in zip(self._groups.refs, self._groups.members, strict=True):
            mean[..., idx] = d[..., idx] - d[..., ref, None]
        return mean, std

    def sample(
        self, p: ArrayLike, rng: np.random.Generator | None = None, noise: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """Noisy measurements, one per node: eq. (1) for a range network.

        Parameters
        ----------
        p : array_like, shape (..., 2)
        rng : numpy.random.Generator, optional
            Source of the noise when ``noise`` is not given.
        noise : array_like, shape (..., S), optional
            Standard-normal draws to scale by each node's noise (for common random numbers).
            A TDOA node's difference takes its own draw minus its reference's (scaled by each
            one's ``sigma``); the reference's entry is 0. Bearings are wrapped to ``[-pi, pi)``.
        """
        if self.plain:
            d = self.ranges(p)
            if noise is None:
                if rng is None:
                    raise ValueError("sample needs rng or noise")
                noise = rng.standard_normal(d.shape)
            return d + self._range_sigma * np.asarray(noise, dtype=float)
        p = as_points("p", p)
        mean, std = self._mean_and_std(p)
        if noise is None:
            if rng is None:
                raise ValueError("sample needs rng or noise")
            noise = rng.standard_normal(mean.shape)
        z = np.asarray(noise, dtype=float)
        out = mean + std * z
        brg = self._code == 1
        if np.any(brg):
            out[..., brg] = wrap_angle(out[..., brg])
        for ref, idx in zip(self._groups.refs, self._groups.members, strict=True):
            out[..., idx] -= (std[..., ref] * z[..., ref])[..., None]
            out[..., ref] = 0.0
        return out

    def log_likelihood(self, r: ArrayLike, p: ArrayLike) -> NDArray[np.float64]:
        """Log-likelihood ``log p(r | p)`` summed over nodes.

        ``r`` of shape ``(..., S)`` and ``p`` of shape ``(..., 2)`` broadcast against each other
        (e.g. ``r[:, None, :]`` against particles ``(R, N, 2)``). Gaussian for every model
        (bearings: in the wrapped residual); a TDOA group's differences are jointly Gaussian
        with the shared reference noise, covariance ``diag(sigma_j^2) + sigma_r^2 1 1^T``.
        """
        if self.plain:
            sigma = self._range_sigma
            resid = (np.asarray(r, dtype=float) - self.ranges(p)) / sigma
            const = -np.log(sigma).sum() - 0.5 * self.n_nodes * _LOG_2PI
            return const - 0.5 * np.einsum("...s,...s->...", resid, resid)
        r = np.asarray(r, dtype=float)
        p = as_points("p", p)
        return self._loglik(lambda j: r[..., j], p[..., 0], p[..., 1])

    def particle_log_likelihood(self, r: ArrayLike, particles: ArrayLike) -> NDArray[np.float64]:
        """``log p(r_r | particle)`` for measurements ``(R, S)`` and particles ``(R, N, >=2)``.

        The same number as ``log_likelihood(r[:, None, :], particles[..., :2])``, accumulated one
        node at a time in place so that no ``(R, N, S)`` temporary is made (the filter's hot path).
        """
        r = np.asarray(r, dtype=float)
        particles = np.asarray(particles, dtype=float)
        px = np.ascontiguousarray(particles[..., 0])
        py = np.ascontiguousarray(particles[..., 1])
        if not self.plain:
            return self._loglik(lambda j: r[:, j, None], px, py)
        sigma = self._range_sigma
        acc = np.zeros(px.shape)
        dx = np.empty_like(px)
        dy = np.empty_like(px)
        for j in range(self.n_nodes):
            np.subtract(px, self.nodes[..., j, 0], out=dx)
            np.subtract(py, self.nodes[..., j, 1], out=dy)
            dx *= dx
            dy *= dy
            dx += dy
            np.sqrt(dx, out=dx)
            np.subtract(r[:, j, None], dx, out=dx)
            dx *= 1.0 / sigma[j]
            dx *= dx
            acc += dx
        acc *= -0.5
        acc += -np.log(sigma).sum() - 0.5 * self.n_nodes * _LOG_2PI
        return acc

    def _loglik(
        self, column: Callable[[int], FloatArray], px: FloatArray, py: FloatArray
    ) -> FloatArray:
        """The sensor models' log-likelihood, one node at a time (``column(j)``: ``r[..., j]``)."""
        groups = self._groups
        group_of = {int(j): k for k, idx in enumerate(groups.members) for j in idx}
        dist = {}
        for ref in groups.refs:
            dist[ref] = np.hypot(px - self.nodes[..., ref, 0], py - self.nodes[..., ref, 1])
        first: list[Any] = [0.0] * len(groups.refs)  # sum w e, per group
        second: list[Any] = [0.0] * len(groups.refs)  # sum w e^2, per group
        acc: Any = 0.0
        for j in range(self.n_nodes):
            code = int(self._code[j])
            qx, qy = self.nodes[..., j, 0], self.nodes[..., j, 1]
            r_j = column(j)
            if code == 3:
                k = group_of[j]
                ref = groups.refs[k]
                if j == ref:
                    continue  # its entry is 0 by definition: no likelihood term
                d = np.hypot(px - qx, py - qy)
                e = r_j - (d - dist[ref])
                w = 1.0 / self._std[j] ** 2
                first[k] = first[k] + w * e
                second[k] = second[k] + w * e * e
                continue
            if code == 1:
                theta = np.arctan2(py - qy, px - qx)
                resid = wrap_angle(r_j - theta)
                std: Any = self._std[j]
            else:
                d = np.hypot(px - qx, py - qy)
                if code == 2:
                    resid = r_j - rss_mean(d, self._p0[j], self._expo[j], self._d0[j])
                    std = self._std[j]
                else:
                    resid = r_j - d
                    std = (
                        range_std(d, self._std[j], self._expo[j], self._d0[j])
                        if self._expo[j] != 0.0
                        else self._std[j]
                    )
            z = resid / std
            acc = acc - 0.5 * z * z - np.log(std)
        for k, total in enumerate(groups.totals):
            # Sherman-Morrison: e^T S^-1 e = sum w e^2 - (sum w e)^2 / W; det S = prod sigma^2 W.
            acc = acc - 0.5 * (second[k] - first[k] * first[k] / total)
        shape = np.broadcast_shapes(np.shape(px), np.shape(column(0)))
        return np.broadcast_to(acc + self._loglik_constant(), shape).astype(float, copy=True)

    def _loglik_constant(self) -> float:
        """The constant term of :meth:`_loglik` (also the compiled kernel's,
        :func:`locsec.adversary.kernels.sensor_table`): ``-log(2 pi) / 2`` per node outside the TDOA
        groups, and each group's ``-log det S / 2`` and Gaussian constant."""
        groups = self._groups
        const = 0.0
        for j in range(self.n_nodes):
            if int(self._code[j]) != 3:
                const -= 0.5 * _LOG_2PI
        for idx, total in zip(groups.members, groups.totals, strict=True):
            sig = self._std[idx]
            const -= float(np.log(sig).sum()) + 0.5 * np.log(total)
            const -= 0.5 * (len(idx) - 1) * _LOG_2PI
        return float(const)

    # -- information -------------------------------------------------------------------------
    def fim(self, p: ArrayLike) -> NDArray[np.float64]:
        """FIM ``J(p)``, shape ``(..., 2, 2)``: the range FIM with this network's RIIs (see
        :func:`locsec.core.fisher.fim`), or ``sum_j a_j u u^T + b_j u_perp u_perp^T`` with the TDOA
        groups' coupling for sensor models (:mod:`locsec.core.sensing`)."""
        p = as_points("p", p)
        if self.plain:
            return fim_unchecked(p, self.nodes, self._range_rii)
        return self._evaluate(p, 0)[0]

    def measurement_fim(self, p: ArrayLike) -> NDArray[np.float64]:
        """The Fisher information of the measurement likelihood at ``p``, ``(..., 2, 2)``.

        What the adversary's filter learns per step (the ``M(p)`` of the information
        recursion): ``sum_j u u^T / sigma_j^2`` for a range network, whatever ``rii`` says the
        secrecy metric should use; :meth:`fim` for sensor models.
        """
        p = as_points("p", p)
        if self.plain:
            return fim_unchecked(p, self.nodes, 1.0 / self._range_sigma**2)
        return self._evaluate(p, 0)[0]

    def measurement_fim_derivative(self, p: ArrayLike) -> NDArray[np.float64]:
        """``d M / d p_e`` of :meth:`measurement_fim`, shape ``(..., 2[e], 2, 2)``."""
        p = as_points("p", p)
        if self.plain:
            return self._plain_engine(1.0 / self._range_sigma**2)._evaluate(p, 1)[1]
        return self._evaluate(p, 1)[1]

    def fim_derivative(self, p: ArrayLike) -> NDArray[np.float64]:
        """``d J / d p_e`` of :meth:`fim`, shape ``(..., 2[e], 2, 2)``."""
        p = as_points("p", p)
        if self.plain:
            return self._plain_engine(self._range_rii)._evaluate(p, 1)[1]
        return self._evaluate(p, 1)[1]

    def det_fim(self, p: ArrayLike) -> NDArray[np.float64]:
        """``det J(p)``, shape ``(...)`` (range network: :func:`locsec.core.fisher.det_fim`)."""
        return self.det_fim_unchecked(as_points("p", p))

    def grad_det_fim(self, p: ArrayLike) -> NDArray[np.float64]:
        """Gradient of ``det J`` at ``p``, ``(..., 2)`` (see
        :func:`locsec.core.fisher.grad_det_fim`)."""
        return self.grad_det_fim_unchecked(as_points("p", p))

    def hess_det_fim(self, p: ArrayLike) -> NDArray[np.float64]:
        """Hessian of ``det J`` at ``p``, ``(..., 2, 2)``
        (:func:`locsec.core.fisher.hess_det_fim`)."""
        return self.hess_det_fim_unchecked(as_points("p", p))

    # Trusted variants (a float array ``(..., 2)`` within the coordinate range): solver loops.
    def det_fim_unchecked(self, p: FloatArray) -> FloatArray:
        if self.plain:
            return det_fim_unchecked(p, self.nodes, self._range_rii)
        return self._evaluate(p, 0)[3]

    def grad_det_fim_unchecked(self, p: FloatArray) -> FloatArray:
        if self.plain:
            return grad_det_fim_unchecked(p, self.nodes, self._range_rii)
        return self._evaluate(p, 1)[4]

    def hess_det_fim_unchecked(self, p: FloatArray) -> FloatArray:
        if self.plain:
            return hess_det_fim_unchecked(p, self.nodes, self._range_rii)
        return self._evaluate(p, 2)[5]

    def _plain_engine(self, lam: FloatArray) -> Network:
        """This range network as range sensor models with information ``lam`` (for dJ/dp)."""
        sig = 1.0 / np.sqrt(np.maximum(lam, 1e-300))
        net = object.__new__(Network)
        object.__setattr__(net, "nodes", self.nodes)
        object.__setattr__(net, "plain", False)
        n = self.n_nodes
        zeros = np.zeros(n)
        arrays = {"_a1": np.asarray(lam, float) * np.ones(n), "_m": zeros, "_d0": np.ones(n)}
        arrays |= {"_a2": zeros, "_b2": zeros, "_code": np.zeros(n, np.intp), "_std": sig}
        for name, arr in arrays.items():
            object.__setattr__(net, name, arr)
        object.__setattr__(net, "_groups", TdoaGroups((), (), (), ()))
        object.__setattr__(
            net, "_coefficients", Coefficients(arrays["_a1"], zeros, arrays["_d0"], zeros, zeros)
        )
        return net

    def _evaluate(
        self, p: FloatArray, order: int, nodes: FloatArray | None = None
    ) -> tuple[Any, ...]:
        """``J``, ``dJ/dp``, ``d2J/dp2``, ``det J``, its gradient and Hessian (up to ``order``)
        of the sensor models (:func:`locsec.core.sensor_fim.sensor_fim`).

        ``nodes`` ``(*lead, S, 2)``, if given, are each position's own node positions (the
        sensor models stay this network's): one pass for many runs' node sets
        (:class:`locsec.models.uncertain.RunNetwork`); default ``self.nodes`` for every position.
        """
        return sensor_fim(p, order, self.nodes, self._coefficients, self._groups, nodes)
