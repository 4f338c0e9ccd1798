r"""Nodes the agent knows only roughly (the letter's footnote 1).

The letter's agent knows every node exactly. Here each node may carry

- ``position_std`` ``s_j``: its true position is ``q_j + s_j z``, ``z ~ N(0, I_2)``, around the
  nominal position ``q_j`` the agent was told; or
- ``candidates``: a finite set of possible positions, one of them (uniformly) the true one.

Three objects carry this through a Monte Carlo study:

:class:`NodeUncertainty`
    The description; :meth:`NodeUncertainty.draw` gives node sets. In a rollout every run draws
    its own true nodes from it (the adversary knows its own nodes: the worst case for the agent).
:class:`RunNetwork`
    Each run's true network: what the adversary measures with and filters with, and where the
    recorded ``det J`` and PCRB are evaluated. Every sensor model of :mod:`locsec.core.sensing`.
:class:`NetworkEnsemble`
    What a controller plans against with ``controller.nodes``: ``"expected"`` averages ``det J``
    over ``K`` node sets drawn once from the description,

    .. math:: \bar f(p) = \frac{1}{K} \sum_k \det J_k(p),

    ``"worst"`` takes their smooth maximum, the power mean

    .. math:: M_q(p) = \Big(\frac{1}{K} \sum_k \det J_k(p)^q\Big)^{1/q},
              \qquad K^{-1/q} \max_k \det J_k \le M_q \le \max_k \det J_k,

    (``q = 16`` by default: within 16 % of the maximum for ``K = 16``; scale-free, unlike a
    log-sum-exp with a fixed temperature), with its exact gradient and Hessian. It is a
    :class:`~locsec.models.network.Network` (at the nominal positions) whose ``det J`` and
    derivatives are the combination, so every controller uses it unchanged: the Taylor step of P2
    (13) becomes ``clip(-alpha dt grad f / 2, -D, D)`` with the combined gradient.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Literal, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from locsec.checks import COORD_MAX, as_points
from locsec.errors import LocsecError, ValidationError, require_finite
from locsec.models.network import Network

__all__ = [
    "NODE_PLANNING",
    "NetworkEnsemble",
    "NodeUncertainty",
    "RunNetwork",
    "planning_network",
]

FloatArray = NDArray[np.float64]
NodePlanning = Literal["nominal", "expected", "worst"]
NODE_PLANNING: tuple[str, ...] = ("nominal", "expected", "worst")
#: Largest accepted node position std (m).
MAX_POSITION_STD = 1e4


@dataclass(frozen=True)
class NodeUncertainty:
    """How well the agent knows each node's position.

    Parameters
    ----------
    std : array_like, shape (S,)
        Per-coordinate standard deviation ``s_j >= 0`` of node ``j``'s true position around its
        nominal one (0: known exactly).
    candidates : sequence of S entries, each None or array_like of shape (K_j, 2)
        The possible true positions of node ``j`` (one drawn uniformly per run). A node has
        ``std`` 0 or no candidates, not both.
    """

    std: FloatArray
    candidates: tuple[FloatArray | None, ...] = ()

    if TYPE_CHECKING:

        def __init__(  # what the constructor takes (the fields hold the checked arrays)
            self, std: ArrayLike, candidates: Sequence[ArrayLike | None] = ()
        ) -> None: ...

    def __post_init__(self) -> None:
        std = np.array(self.std, dtype=float).reshape(-1)
        require_finite("position_std", std)
        bad = (std < 0) | (std > MAX_POSITION_STD)
        if np.any(bad):
            j = int(np.argmax(bad))
            raise ValidationError(
                f"node[{j}].position_std", float(std[j]), f"must be in [0, {MAX_POSITION_STD:g}] m"
            )
        n = std.shape[0]
        cands = tuple(self.candidates) if self.candidates else (None,) * n
        if len(cands) != n:
            raise ValidationError("candidates", len(cands), f"must have one entry per node ({n})")
        checked: list[FloatArray | None] = []
        for j, c in enumerate(cands):
            if c is None:
                checked.append(None)
                continue
            arr = np.array(c, dtype=float)
            if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 1:
                raise ValidationError(
                    f"node[{j}].candidates", c, "must be a non-empty list of [x, y] pairs"
                )
            require_finite(f"node[{j}].candidates", arr)
            if np.any(np.abs(arr) > COORD_MAX):
                raise ValidationError(
                    f"node[{j}].candidates", c, f"must be within +-{COORD_MAX:g} m"
                )
            if std[j] > 0:
                raise ValidationError(
                    f"node[{j}].candidates", c, "give position_std or candidates, not both"
                )
            arr.setflags(write=False)
            checked.append(arr)
        std.setflags(write=False)
        object.__setattr__(self, "std", std)
        object.__setattr__(self, "candidates", tuple(checked))

    @property
    def n_nodes(self) -> int:
        return int(self.std.shape[0])

    def check_nodes(self, nodes: ArrayLike) -> None:
        """Refuse candidates that can put two nodes at one place: a candidate equal to an
        exactly known node, or to a candidate of another node (Gaussian draws coincide with
        probability 0)."""
        nodes = np.asarray(nodes, dtype=float)
        if nodes.shape != (self.n_nodes, 2):
            raise ValidationError("nodes", nodes.shape, f"must be ({self.n_nodes}, 2)")
        places: list[tuple[int, FloatArray]] = []
        for i in range(self.n_nodes):
            node_candidates = self.candidates[i]
            if node_candidates is not None:
                places += [(i, c) for c in node_candidates]
            elif self.std[i] == 0:
                places.append((i, nodes[i]))
        for j, cands in enumerate(self.candidates):
            if cands is None:
                continue
            for k, c in enumerate(cands):
                for i, other in places:
                    if i != j and np.array_equal(c, other):
                        raise ValidationError(
                            f"node[{j}].candidates[{k}]",
                            c.tolist(),
                            f"coincides with a possible position of node[{i}]",
                        )

    @property
    def is_exact(self) -> bool:
        """True when every node is known exactly (nothing to draw)."""
        return not np.any(self.std > 0) and all(c is None for c in self.candidates)

    def draw(self, nodes: ArrayLike, normal: ArrayLike, uniform: ArrayLike) -> FloatArray:
        """Node sets from given random numbers (for common random numbers).

        Parameters
        ----------
        nodes : array_like, shape (S, 2)
            Nominal positions.
        normal : array_like, shape (..., S, 2)
            Standard-normal draws (the Gaussian nodes).
        uniform : array_like, shape (..., S)
            Uniform draws on ``[0, 1)`` (which candidate).

        Returns
        -------
        ndarray, shape (..., S, 2)
        """
        nodes = np.asarray(nodes, dtype=float)
        if nodes.shape != (self.n_nodes, 2):
            raise ValidationError("nodes", nodes.shape, f"must be ({self.n_nodes}, 2)")
        require_finite("nodes", nodes)
        normal = np.asarray(normal, dtype=float)
        uniform = np.asarray(uniform, dtype=float)
        require_finite("normal", normal)
        if normal.shape[-2:] != (self.n_nodes, 2):
            raise ValidationError("normal", normal.shape, f"must end in ({self.n_nodes}, 2)")
        if uniform.shape[-1:] != (self.n_nodes,) or not np.all((uniform >= 0) & (uniform < 1)):
            raise ValidationError(
                "uniform", uniform.shape, f"must be draws in [0, 1) ending in ({self.n_nodes},)"
            )
        out = nodes + self.std[:, None] * normal
        for j, c in enumerate(self.candidates):
            if c is not None:
                pick = np.minimum((uniform[..., j] * c.shape[0]).astype(np.intp), c.shape[0] - 1)
                out[..., j, :] = c[pick]
        return out

    def draw_runs(self, nodes: ArrayLike, stream: Any, runs: int) -> FloatArray:
        """Each run's true node set ``(R, S, 2)`` from a run-wise stream (its normal draws,
        then its uniform ones: :class:`locsec.core.streams.RunStreams`, stream 9 of a rollout)."""
        normal = stream.standard_normal((runs, self.n_nodes, 2))
        uniform = stream.random((runs, self.n_nodes))
        return self.draw(nodes, normal, uniform)

    def sample(self, nodes: ArrayLike, rng: np.random.Generator, count: int) -> FloatArray:
        """``count`` node sets ``(count, S, 2)`` drawn with ``rng``."""
        if isinstance(count, bool) or not isinstance(count, int | np.integer) or count < 0:
            raise ValidationError("count", count, "must be a non-negative integer")
        if not isinstance(rng, np.random.Generator):
            raise ValidationError("rng", rng, "must be a numpy.random.Generator")
        normal = rng.standard_normal((count, self.n_nodes, 2))
        uniform = rng.random((count, self.n_nodes))
        return self.draw(nodes, normal, uniform)


def _with_nodes(network: Network, nodes: FloatArray) -> Network:
    """``network`` with its node positions replaced, unchecked (for arrays of node sets)."""
    net = copy.copy(network)
    object.__setattr__(net, "nodes", nodes)
    return net


class RunNetwork:
    """Each run's own true nodes, with the sensor models of ``network``.

    The methods the rollout needs of the adversary's network, batched over runs (axis 0 of
    every argument is the run): measurements (:meth:`sample`, eq. (1) for range nodes), the
    particle filter's likelihood (:meth:`particle_log_likelihood`), and ``det J`` and the
    measurement information along the true paths (:meth:`det_fim`, :meth:`measurement_fim`;
    one vectorised pass over all runs, with each position's run's nodes).

    Parameters
    ----------
    network : Network
        The sensor models (and the nominal positions, unused here).
    nodes : array_like, shape (R, S, 2)
        Each run's true node positions.
    """

    plain = False

    def __init__(self, network: Network, nodes: ArrayLike) -> None:
        nodes = np.array(nodes, dtype=float)
        if nodes.ndim != 3 or nodes.shape[1:] != network.nodes.shape:
            raise ValidationError(
                "true_nodes", nodes.shape, f"must be (runs, {network.n_nodes}, 2)"
            )
        require_finite("true_nodes", nodes)
        nodes.setflags(write=False)
        self.network = network
        self.nodes = nodes
        self.sensors = network.sensors
        self.sigma = network.sigma

    @property
    def runs(self) -> int:
        return int(self.nodes.shape[0])

    @property
    def n_nodes(self) -> int:
        return int(self.nodes.shape[1])

    def _view(self, inner: int) -> Network:
        """The network with nodes ``(R, 1 x inner, S, 2)``: broadcasts against ``(R, ..., 2)``."""
        shape = (self.runs,) + (1,) * inner + self.nodes.shape[1:]
        return _with_nodes(self.network, self.nodes.reshape(shape))

    def ranges(self, p: ArrayLike) -> FloatArray:
        """Distances ``(R, ..., S)`` of positions ``(R, ..., 2)`` from each run's nodes."""
        p = np.asarray(p, dtype=float)
        return self._view(p.ndim - 2).ranges(p)

    def sample(self, p: ArrayLike, noise: ArrayLike) -> FloatArray:
        """Measurements ``(R, S)`` at positions ``(R, 2)`` from standard-normal ``noise``."""
        return self._view(0).sample(p, noise=noise)

    def particle_log_likelihood(self, r: ArrayLike, particles: ArrayLike) -> FloatArray:
        """``log p(r_r | particle)`` for measurements ``(R, S)``, particles ``(R, N, >=2)``."""
        return self._view(1).particle_log_likelihood(r, particles)

    def member(self, run: int) -> Network:
        """Run ``run``'s network, as a checked :class:`~locsec.models.network.Network`."""
        return replace(self.network, nodes=self.nodes[run])

    def _range_fim(self, p: FloatArray, lam: FloatArray) -> FloatArray:
        """``sum_j lam_j u_j u_j^T`` (eq. (3)'s FIM) of a range network, vectorised over runs;
        a node at the position adds nothing (as :func:`locsec.core.fisher.fim`)."""
        nodes = self.nodes.reshape((self.runs,) + (1,) * (p.ndim - 2) + self.nodes.shape[1:])
        d = p[..., None, :] - nodes
        r2 = np.einsum("...si,...si->...s", d, d)
        w = np.divide(lam, r2, out=np.zeros_like(r2), where=r2 > 1e-24)
        return np.einsum("...s,...si,...sj->...ij", w, d, d)

    def det_fim(self, p: ArrayLike) -> FloatArray:
        """``det J`` at positions ``(R, ..., 2)``, each run with its own nodes."""
        p = self._points(p)
        if self.network.plain:
            rii = self.network.rii
            assert rii is not None  # a range network's (Network sets it when plain)
            j = self._range_fim(p, rii)
            return np.maximum(j[..., 0, 0] * j[..., 1, 1] - j[..., 0, 1] * j[..., 1, 0], 0.0)
        return self.network._evaluate(p, 0, self._nodes_at(p))[3]

    def measurement_fim(self, p: ArrayLike) -> FloatArray:
        """The likelihood's information ``(R, ..., 2, 2)`` at positions ``(R, ..., 2)``."""
        p = self._points(p)
        if self.network.plain:
            sigma = self.network.sigma
            assert sigma is not None  # a range network's (Network sets it when plain)
            return self._range_fim(p, 1.0 / sigma**2)
        return self.network._evaluate(p, 0, self._nodes_at(p))[0]

    def _points(self, p: ArrayLike) -> FloatArray:
        """Checked positions ``(R, ..., 2)``: one leading entry per run."""
        p = as_points("p", p)
        if p.ndim < 2 or p.shape[0] != self.runs:
            raise ValidationError("p", p.shape, f"must have the runs ({self.runs}) as axis 0")
        return p

    def _nodes_at(self, p: FloatArray) -> FloatArray:
        """Each position's run's nodes, ``(R, ..., S, 2)`` for positions ``(R, ..., 2)``."""
        shape = (self.runs,) + (1,) * (p.ndim - 2) + self.nodes.shape[1:]
        return np.broadcast_to(self.nodes.reshape(shape), (*p.shape[:-1], *self.nodes.shape[1:]))


@dataclass(frozen=True)
class NetworkEnsemble(Network):
    """A network whose ``det J`` combines ``K`` node sets: a controller's planning network.

    ``nodes`` (and the sensor models) are the nominal network's; :meth:`det_fim`,
    :meth:`grad_det_fim` and :meth:`hess_det_fim` give the mean over ``members``
    (``mode = "expected"``) or their power mean of order ``power`` (``"worst"``; see the
    module docstring) at each position; the window objectives of the optimising controllers
    take the worst node set over the whole window instead, the power mean of the members'
    window costs (:class:`locsec.control.objective.WindowObjective`). :meth:`fim` is the mean
    information of the members; the measurement methods (:meth:`sample`, the likelihoods) are
    the nominal network's.

    Parameters
    ----------
    members : tuple of Network
        The node sets' networks (same sensor models, drawn positions).
    mode : {"expected", "worst"}
    power : float
        Order ``q >= 1`` of the power mean of ``"worst"``.
    """

    members: tuple[Network, ...] = ()
    mode: Literal["expected", "worst"] = "expected"
    power: float = 16.0
    plain: bool = field(init=False, default=False)

    if TYPE_CHECKING:  # the nominal network, set by __post_init__ (not a dataclass field)
        _nominal: Network = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.members:
            raise ValidationError("node_draws", 0, "must be at least 1")
        if any(m.n_nodes != self.n_nodes for m in self.members):
            raise ValidationError("members", len(self.members), "must have the network's nodes")
        if self.mode not in ("expected", "worst"):
            raise ValidationError("nodes", self.mode, "must be 'expected' or 'worst'")
        require_finite("worst_power", self.power)
        if self.power < 1:
            raise ValidationError("worst_power", self.power, "must be >= 1")
        object.__setattr__(self, "members", tuple(self.members))
        # What the agent would measure with: the nominal positions (for the measurement methods).
        object.__setattr__(self, "_nominal", self._nominal_network())
        # Not the range fast path: every caller goes through the combined det J below.
        object.__setattr__(self, "plain", False)

    def _nominal_network(self) -> Network:
        """The network of the nominal positions, with this one's sensor models."""
        if self.sensors is not None:
            return Network(self.nodes, sensors=self.sensors)
        # Without models, Network.__post_init__ has set sigma and rii (one per node).
        assert self.sigma is not None and self.rii is not None
        return Network(self.nodes, self.sigma, self.rii)

    # Measurements: the nominal network's (an ensemble plans; it measures nothing itself).
    def mean_measurement(self, p: ArrayLike) -> FloatArray:
        return self._nominal.mean_measurement(p)

    def sample(
        self, p: ArrayLike, rng: np.random.Generator | None = None, noise: ArrayLike | None = None
    ) -> FloatArray:
        return self._nominal.sample(p, rng, noise)

    def log_likelihood(self, r: ArrayLike, p: ArrayLike) -> FloatArray:
        return self._nominal.log_likelihood(r, p)

    def particle_log_likelihood(self, r: ArrayLike, particles: ArrayLike) -> FloatArray:
        return self._nominal.particle_log_likelihood(r, particles)

    def _weights(self, f: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The power mean ``M`` and ``c_k = dM/df_k`` of values ``f`` ``(K, ...)``."""
        k = f.shape[0]
        q = float(self.power)
        top = f.max(axis=0)
        safe = np.where(top > 0, top, 1.0)
        ratio = f / safe
        s = np.mean(ratio**q, axis=0)
        scale = s ** (1.0 / q)
        mean = top * scale
        # c_k = (f_k / M)^(q-1) / K, with f_k / M = ratio_k / scale (in [0, K^(1/q)]).
        c = (ratio / np.where(top > 0, scale, 1.0)) ** (q - 1.0) / k
        c = np.where(top > 0, c, 1.0 / k)  # all zero: the mean's weights
        return mean, c

    def _combine(self, order: int, p: FloatArray) -> FloatArray:
        f = np.stack([m.det_fim_unchecked(p) for m in self.members])
        if self.mode == "expected":
            if order == 0:
                return f.mean(axis=0)
            if order == 1:
                return np.mean([m.grad_det_fim_unchecked(p) for m in self.members], axis=0)
            return np.mean([m.hess_det_fim_unchecked(p) for m in self.members], axis=0)
        mean, c = self._weights(f)
        if order == 0:
            return mean
        g = np.stack([m.grad_det_fim_unchecked(p) for m in self.members])
        grad = np.einsum("k...,k...e->...e", c, g)
        if order == 1:
            return grad
        h = np.stack([m.hess_det_fim_unchecked(p) for m in self.members])
        c_over_f, inv_mean = self._curvature(f, mean)
        outer = np.einsum("k...,k...a,k...b->...ab", c_over_f, g, g)
        correction = (float(self.power) - 1.0) * (
            outer - inv_mean[..., None, None] * np.einsum("...a,...b->...ab", grad, grad)
        )
        return np.einsum("k...,k...ab->...ab", c, h) + correction

    def _curvature(self, f: FloatArray, mean: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``c_k / f_k`` ``(K, ...)`` and ``1 / M`` of the power mean's second derivative,
        ``d c_k / d f_l = (q - 1)(delta_kl c_k / f_k - c_k c_l / M)``: ``c_k / f_k`` written as
        ``(f_k / M)^(q-2) / (K M)``, and 0 where ``f_k = 0`` (a minimum of ``f_k >= 0``, where
        its gradient is 0) or ``M = 0``."""
        q, k = float(self.power), f.shape[0]
        pos = mean > 0
        m_safe = np.where(pos, mean, 1.0)
        live = pos & (f > 0)
        c_over_f = np.where(
            live, np.power(np.where(live, f / m_safe, 1.0), q - 2.0) / (k * m_safe), 0.0
        )
        return c_over_f, np.where(pos, 1.0 / m_safe, 0.0)

    def det_fim_unchecked(self, p: FloatArray) -> FloatArray:
        return self._combine(0, p)

    def grad_det_fim_unchecked(self, p: FloatArray) -> FloatArray:
        return self._combine(1, p)

    def hess_det_fim_unchecked(self, p: FloatArray) -> FloatArray:
        return self._combine(2, p)

    def fim(self, p: ArrayLike) -> FloatArray:
        """The members' mean FIM at ``p`` (the expected information)."""
        return np.mean([m.fim(p) for m in self.members], axis=0)

    def measurement_fim(self, p: ArrayLike) -> FloatArray:
        raise LocsecError(
            "planning against uncertain nodes (controller.nodes = 'expected' or 'worst') "
            "supports the det_j objective only"
        )

    measurement_fim_derivative = measurement_fim
    fim_derivative = measurement_fim


def planning_network(
    network: Network,
    uncertainty: NodeUncertainty | None,
    mode: str = "nominal",
    draws: int = 16,
    power: float = 16.0,
    seed: int = 0,
) -> Network:
    """The network a controller plans with (``controller.nodes``).

    ``"nominal"`` (or no uncertainty): ``network`` itself. ``"expected"`` / ``"worst"``: a
    :class:`NetworkEnsemble` of ``draws`` node sets drawn once from ``uncertainty`` with a
    generator of its own (``SeedSequence(seed)``'s child at a key no rollout stream uses), so
    that the plan does not depend on the truth's draws.
    """
    if mode not in NODE_PLANNING:
        raise ValidationError("nodes", mode, f"must be one of {list(NODE_PLANNING)}")
    if mode == "nominal" or uncertainty is None or uncertainty.is_exact:
        return network
    if isinstance(draws, bool) or not isinstance(draws, int | np.integer) or draws < 1:
        raise ValidationError("node_draws", draws, "must be a positive integer")
    rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(2**32 - 1,)))
    sets = uncertainty.sample(network.nodes, rng, int(draws))
    members = tuple(_member(network, s, k) for k, s in enumerate(sets))
    return NetworkEnsemble(
        network.nodes,
        network.sigma if network.sensors is None else None,
        network.rii if network.sensors is None else None,
        network.sensors,
        members=members,
        mode=cast('Literal["expected", "worst"]', mode),  # checked above: not "nominal"
        power=power,
    )


def _member(network: Network, nodes: FloatArray, k: int) -> Network:
    try:
        return replace(network, nodes=nodes)
    except ValidationError as exc:
        raise ValidationError(
            f"node_draws[{k}].{exc.field}", exc.value, f"{exc.reason} (a drawn node set)"
        ) from None
