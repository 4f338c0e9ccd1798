"""Adversarial sensing nodes and the range measurement model, eq. (1)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from locsec.errors import ValidationError, require_finite
from locsec.fisher import _det_fim, _fim, _grad_det_fim
from locsec.validate import RII_SUM_MAX, as_array, as_nodes, as_points

__all__ = ["Network"]

_LOG_2PI = float(np.log(2.0 * np.pi))
#: Smallest accepted range noise std: below it ``(sum of 1/sigma^2)^2`` can overflow a float.
MIN_SIGMA = 1e-50


def _per_node(name: str, value: ArrayLike, n_nodes: int) -> NDArray[np.float64]:
    """A scalar or one value per node, as an ``(S,)`` array."""
    arr = as_array(name, value)  # strict: no booleans, strings or None
    if arr.ndim == 0:
        return np.full(n_nodes, float(arr))
    if arr.shape != (n_nodes,):
        raise ValidationError(name, arr, f"must be one number or one per node ({n_nodes})")
    return arr.copy()


@dataclass(frozen=True)
class Network:
    """Static adversarial range network.

    Range measurements follow eq. (1): ``r_j = ||p - q_j|| + n_j``, ``n_j ~ N(0, sigma_j**2)``
    independent across nodes and time.

    Parameters
    ----------
    nodes : array_like, shape (S, 2)
        Node positions ``q_j`` in metres; at least one node, all distinct and finite.
    sigma : float or array_like, shape (S,)
        Range noise standard deviations ``sigma_j`` (positive, finite).
    rii : float or array_like, shape (S,), optional
        Range information intensities ``lambda_j`` used for the FIM. Default ``1 / sigma_j**2``,
        the Fisher information of one Gaussian range measurement.
    """

    nodes: NDArray[np.float64]
    sigma: NDArray[np.float64] = field(default_factory=lambda: np.array(1.0))
    rii: NDArray[np.float64] | None = None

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
        sigma = _per_node("sigma", self.sigma, nodes.shape[0])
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

    @property
    def n_nodes(self) -> int:
        """Number of nodes ``S``."""
        return int(self.nodes.shape[0])

    def ranges(self, p: ArrayLike) -> NDArray[np.float64]:
        """True distances ``d_j = ||p - q_j||``, shape ``(..., S)``, for ``p`` ``(..., 2)``."""
        p = as_points("p", p)
        dx = p[..., 0, None] - self.nodes[:, 0]
        dy = p[..., 1, None] - self.nodes[:, 1]
        return np.sqrt(dx * dx + dy * dy)

    def sample(
        self, p: ArrayLike, rng: np.random.Generator | None = None, noise: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """Noisy ranges, eq. (1).

        Parameters
        ----------
        p : array_like, shape (..., 2)
        rng : numpy.random.Generator, optional
            Source of the noise when ``noise`` is not given.
        noise : array_like, shape (..., S), optional
            Standard-normal draws to scale by ``sigma`` (for common random numbers).
        """
        d = self.ranges(p)
        if noise is None:
            if rng is None:
                raise ValueError("sample needs rng or noise")
            noise = rng.standard_normal(d.shape)
        return d + self.sigma * np.asarray(noise, dtype=float)

    def log_likelihood(self, r: ArrayLike, p: ArrayLike) -> NDArray[np.float64]:
        """Gaussian log-likelihood ``log p(r | p)`` summed over nodes.

        ``r`` of shape ``(..., S)`` and ``p`` of shape ``(..., 2)`` broadcast against each other
        (e.g. ``r[:, None, :]`` against particles ``(R, N, 2)``).
        """
        resid = (np.asarray(r, dtype=float) - self.ranges(p)) / self.sigma
        const = -np.log(self.sigma).sum() - 0.5 * self.n_nodes * _LOG_2PI
        return const - 0.5 * np.einsum("...s,...s->...", resid, resid)

    def particle_log_likelihood(self, r: ArrayLike, particles: ArrayLike) -> NDArray[np.float64]:
        """``log p(r_r | particle)`` for ranges ``(R, S)`` and particles ``(R, N, >=2)``.

        The same number as ``log_likelihood(r[:, None, :], particles[..., :2])``, accumulated one
        node at a time in place so that no ``(R, N, S)`` temporary is made (the filter's hot path).
        """
        r = np.asarray(r, dtype=float)
        particles = np.asarray(particles, dtype=float)
        px = np.ascontiguousarray(particles[..., 0])
        py = np.ascontiguousarray(particles[..., 1])
        acc = np.zeros(px.shape)
        dx = np.empty_like(px)
        dy = np.empty_like(px)
        for j in range(self.n_nodes):
            np.subtract(px, self.nodes[j, 0], out=dx)
            np.subtract(py, self.nodes[j, 1], out=dy)
            dx *= dx
            dy *= dy
            dx += dy
            np.sqrt(dx, out=dx)
            np.subtract(r[:, j, None], dx, out=dx)
            dx *= 1.0 / self.sigma[j]
            dx *= dx
            acc += dx
        acc *= -0.5
        acc += -np.log(self.sigma).sum() - 0.5 * self.n_nodes * _LOG_2PI
        return acc

    def fim(self, p: ArrayLike) -> NDArray[np.float64]:
        """FIM ``J(p)`` with this network's RIIs (see :func:`locsec.fisher.fim`)."""
        return _fim(as_points("p", p), self.nodes, self.rii)

    def det_fim(self, p: ArrayLike) -> NDArray[np.float64]:
        """``det J(p)`` with this network's RIIs (see :func:`locsec.fisher.det_fim`)."""
        return _det_fim(as_points("p", p), self.nodes, self.rii)

    def grad_det_fim(self, p: ArrayLike) -> NDArray[np.float64]:
        """Gradient of ``det J`` at ``p`` (see :func:`locsec.fisher.grad_det_fim`)."""
        return _grad_det_fim(as_points("p", p), self.nodes, self.rii)
