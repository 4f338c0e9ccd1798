"""The compiled step of the adversary's filters (``pip install 'locsec[fast]'``: numba).

:func:`fused_step` is one step of either particle filter, predict, the likelihood of every
sensor model of the network (range, bearing, RSS, TDOA; one node set or one per run), weights,
effective sample size and systematic resampling, in one pass per run (two when it resamples),
with no array of the particle count but the new state and two scratch rows: the ``(R, N, S)``
and ``(R, N, 4)`` temporaries of the NumPy path are gone. :func:`weighted_moments` is the
estimate and covariance of a state in the same way.

Random numbers: the kernels draw from the caller's generators themselves, in the NumPy filters'
order (a block's process noise, then its resampling uniforms, then its jitter), with NumPy's own
algorithms, so that both kernels use the same numbers bit for bit
(:mod:`locsec.adversary.numba_filter`). The results agree with the NumPy kernel to rounding, not
bit for bit (sums in another order, no BLAS), which is why the kernel is a setting:
``kernel="numba"``, or ``"auto"`` (the scenarios' default: numba where it is installed and the
motion model is the double integrator, else NumPy). A resampling scheme other than systematic
resamples with :mod:`locsec.core.resampling` after the kernel, from the same generators.

numba is imported at the first compiled call only (:func:`available` just looks for it), so a
command that never steps a filter does not pay for the import.
"""

from __future__ import annotations

import importlib.util
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from locsec.errors import LocsecError, ValidationError

if TYPE_CHECKING:  # (RunStreams itself is imported where it is needed)
    from locsec.core.streams import RandomSource

__all__ = [
    "KERNELS",
    "SensorTable",
    "available",
    "fused_step",
    "prior_particles",
    "resolve",
    "sensor_table",
    "weighted_moments",
]

FloatArray = NDArray[np.float64]

#: The ``kernel`` settings of the filters.
KERNELS = ("numpy", "numba", "auto")
_LOG_2PI = math.log(2.0 * math.pi)
#: The kinds and parameter columns of :mod:`locsec.adversary.numba_filter` (kept here so that
# building a
#: table does not import numba).
RANGE, RANGE_SCALED, BEARING, RSS, TDOA, TDOA_REFERENCE = 0, 1, 2, 3, 4, 5
STD, LOG_STD, INV_STD, HALF_EXPO, D0, P0, TEN_EXPO, WEIGHT = range(8)

_module: Any = None


def available() -> bool:
    """Whether numba is installed (looked up, not imported)."""
    return importlib.util.find_spec("numba") is not None


def resolve(kernel: str, linear: bool = True) -> str:
    """The kernel a ``kernel`` setting runs: ``"auto"`` is ``"numba"`` where numba is
    installed and the motion model is ``linear`` (the double integrator), else ``"numpy"``."""
    if kernel == "auto":
        return "numba" if linear and available() else "numpy"
    return kernel


def _compiled() -> Any:
    """The numba module, imported (and its cached kernels loaded) at the first call."""
    global _module
    if _module is None:
        try:
            from locsec.adversary import numba_filter as _numba_filter
        except ImportError as exc:  # numba missing or broken
            raise LocsecError(
                f"kernel = 'numba' needs numba: pip install 'locsec[fast]' ({exc})"
            ) from exc
        _module = _numba_filter
    return _module


class SensorTable(NamedTuple):
    """A network's measurement model as the compiled likelihood reads it.

    Attributes
    ----------
    nodes : ndarray, shape (1, S, 2) or (R, S, 2)
        The node positions: one set, or each run's own (uncertain nodes).
    plain : bool
        The letter's range network (fixed-variance range noise on every node).
    kind : ndarray of int64, shape (S,)
        Each node's model: range, range with distance-dependent noise, bearing, RSS, TDOA, TDOA
        reference (no term of its own).
    group : ndarray of int64, shape (S,)
        A TDOA node's group (0 otherwise).
    params : ndarray, shape (S, 8)
        Noise std (dB for RSS), its log and inverse, half the range-noise exponent, ``d0``,
        ``p0_dbm``, ``10 * exponent`` (RSS), ``1 / sigma^2`` (TDOA).
    group_ref : ndarray of int64, shape (G,)
        Each TDOA group's reference node.
    group_total : ndarray, shape (G,)
        Each group's ``W = sum 1 / sigma_j^2``.
    const : float
        The likelihood's constant term.
    floor : float
        :data:`locsec.core.sensing.DISTANCE_FLOOR`.
    """

    nodes: FloatArray
    plain: bool
    kind: NDArray[np.int64]
    group: NDArray[np.int64]
    params: FloatArray
    group_ref: NDArray[np.int64]
    group_total: FloatArray
    const: float
    floor: float


def sensor_table(network: Any) -> SensorTable:
    """The :class:`SensorTable` of a :class:`~locsec.models.network.Network` or of a
    :class:`~locsec.models.uncertain.RunNetwork` (each run's own nodes, the same models)."""
    from locsec.core.sensing import DISTANCE_FLOOR

    base = getattr(network, "network", network)  # a RunNetwork's sensor models
    nodes = np.asarray(network.nodes, dtype=float)
    nodes = np.ascontiguousarray(nodes if nodes.ndim == 3 else nodes[None])
    n = base.n_nodes
    params = np.zeros((n, 8))
    kind = np.zeros(n, dtype=np.int64)
    group = np.zeros(n, dtype=np.int64)
    if base.plain:
        sigma = np.asarray(base.sigma, dtype=float)
        params[:, STD] = sigma
        params[:, INV_STD] = 1.0 / sigma
        const = float(-np.log(sigma).sum() - 0.5 * n * _LOG_2PI)
        empty = np.zeros(0, dtype=np.int64)
        return SensorTable(nodes, True, kind, group, params, empty, np.zeros(0), const, 0.0)
    groups = base._groups
    group_of = {int(j): g for g, idx in enumerate(groups.members) for j in idx}
    codes = {0: RANGE, 1: BEARING, 2: RSS}
    for j in range(n):
        std = base._std[j]
        params[j, STD] = std
        params[j, LOG_STD] = np.log(std)  # the scalar log of Network._loglik
        params[j, INV_STD] = 1.0 / std
        params[j, HALF_EXPO] = 0.5 * base._expo[j]
        params[j, D0] = base._d0[j]
        params[j, P0] = base._p0[j]
        params[j, TEN_EXPO] = 10.0 * base._expo[j]
        code = int(base._code[j])
        if code == 3:
            group[j] = group_of[j]
            kind[j] = TDOA_REFERENCE if j == groups.refs[group[j]] else TDOA
            params[j, WEIGHT] = 1.0 / base._std[j] ** 2
        elif code == 0 and base._expo[j] != 0.0:
            kind[j] = RANGE_SCALED
        else:
            kind[j] = codes[code]
    return SensorTable(
        nodes,
        False,
        kind,
        group,
        params,
        np.array(groups.refs, dtype=np.int64),
        np.array(groups.totals, dtype=float),
        base._loglik_constant(),
        DISTANCE_FLOOR,
    )


def _sources(rng: RandomSource, runs: int) -> list[tuple[Any, int, int]]:
    """``(generator, first run, end run)`` of each block of ``rng`` (a ``Generator``: one)."""
    from locsec.core.streams import RunStreams

    if isinstance(rng, RunStreams):
        if rng.runs != runs:
            raise ValidationError("rng", rng.runs, f"must have one stream per run ({runs})")
        bounds = np.concatenate([[0], np.cumsum(rng.sizes)]).astype(int)
        return [
            (g, int(a), int(b))
            for g, a, b in zip(rng.generators, bounds[:-1], bounds[1:], strict=True)
        ]
    if isinstance(rng, np.random.Generator):
        return [(rng, 0, runs)]
    raise ValidationError(
        "rng", type(rng).__name__, "must be a numpy.random.Generator or locsec RunStreams"
    )


_WORD = (1 << 64) - 1


def _open_source(gen: np.random.Generator) -> tuple[Any, NDArray[np.uint64], dict | None]:
    """The kernel's source for ``gen``: ``None`` and its PCG64 words (``hi, lo, inc_hi,
    inc_lo``), or ``gen`` itself for another bit generator (see
    :mod:`locsec.adversary.numba_filter`); with the bit generator's state dict to write back."""
    bit = gen.bit_generator
    if type(bit) is np.random.PCG64:
        # NumPy's stubs type PCG64.state as a TypedDict; it is a plain dict, and the words go
        # back into it (_close_source).
        saved: dict[str, Any] = dict(bit.state)
        s, inc = saved["state"]["state"], saved["state"]["inc"]
        words = np.array([s >> 64, s & _WORD, inc >> 64, inc & _WORD], dtype=np.uint64)
        return None, words, saved
    return gen, np.zeros(4, dtype=np.uint64), None


def _close_source(gen: np.random.Generator, words: NDArray[np.uint64], saved: dict | None) -> None:
    """Write the kernel's PCG64 words back into ``gen``."""
    if saved is None:
        return
    saved["state"]["state"] = (int(words[0]) << 64) | int(words[1])
    gen.bit_generator.state = saved


def fused_step(
    particles: FloatArray,
    log_weights: FloatArray,
    noise_map: FloatArray,
    dt: float,
    u: FloatArray,
    ranges: FloatArray,
    table: SensorTable,
    rng: RandomSource,
    threshold: float,
    systematic: bool,
    roughening: float = 0.0,
    moments: int = 0,
) -> tuple[FloatArray, FloatArray, FloatArray | None, FloatArray | None]:
    """One step of a particle filter, compiled: new particles ``(R, N, 4)``, normalised
    log-weights ``(R, N)`` (the inputs are not modified) and, with ``moments``, the weighted
    mean ``(R, 4)`` (``moments >= 1``) and covariance ``(R, 4, 4)`` (``moments = 2``) of the
    new state (else None), computed while each run is in the cache (as
    :func:`weighted_moments`).

    Parameters
    ----------
    particles, log_weights : ndarray, shapes (R, N, 4), (R, N)
        The state (positions and velocities; the Rao-Blackwellised filter's velocity columns are
        its conditional means).
    noise_map : ndarray, shape (1 or R, m, 4)
        The move is ``z @ noise_map + A x + (0, u)`` with ``m`` standard normals ``z`` per
        particle: ``m = 4``, ``L^T`` (``L L^T = Q``), for the bootstrap filter; ``m = 2``, each
        run's own map, for the Rao-Blackwellised proposal.
    dt : float
        ``A = [[I, dt I], [0, I]]`` (eq. (2)).
    u : ndarray, shape (R, 2)
        The input the motion model uses.
    ranges : ndarray, shape (R, S)
        This step's measurements (finite).
    table : SensorTable
    rng : numpy.random.Generator or RunStreams
        Drawn from as the NumPy filters draw: per block, ``(R_b, N, m)`` normals, then (with
        ``systematic``) ``(R_b, 1)`` uniforms, then (with ``roughening``) ``(R_b, N, 4)``
        normals.
    threshold : float
        Resample a run whose effective sample size is below it (``ess_threshold * N``).
    systematic : bool
        Resample here (systematic resampling); False: the caller resamples.
    roughening : float
        ``K N^(-1/4)`` of Gordon et al.'s jitter (0: none).
    moments : {0, 1, 2}
        Also the mean (1) or the mean and the covariance (2); only with ``systematic`` (the
        caller's resampling would change the state afterwards).
    """
    mod = _compiled()
    if moments and not systematic:
        raise ValueError("the moments of the step need the kernel's systematic resampling")
    runs, n = log_weights.shape
    if table.nodes.shape[0] not in (1, runs):
        raise ValidationError(
            "network.nodes", table.nodes.shape, f"must be one node set or one per run ({runs})"
        )
    x = np.ascontiguousarray(particles, dtype=float)
    lw = np.ascontiguousarray(log_weights, dtype=float)
    out_x = np.empty_like(x)
    out_lw = np.empty_like(lw)
    ess = np.empty(runs)
    scratch_x = np.empty((n, 4))
    scratch_w = np.empty(n)
    px = np.empty(n)
    py = np.empty(n)
    owner = np.empty(n + 1, dtype=np.int64)
    mean = np.empty((runs if moments >= 1 else 0, 4))
    cov = np.empty((runs if moments >= 2 else 0, 4, 4))
    nmap = np.ascontiguousarray(noise_map, dtype=float)
    u = np.ascontiguousarray(u, dtype=float)
    r = np.ascontiguousarray(ranges, dtype=float)
    for gen, lo, hi in _sources(rng, runs):
        src, words, saved = _open_source(gen)
        try:
            mod.step_block(
                src, words, x, lw, out_x, out_lw, ess, lo, hi, nmap, float(dt), u, r,
                table.nodes, table.plain, table.kind, table.group, table.params,
                table.group_ref, table.group_total, table.const, table.floor, float(threshold),
                bool(systematic), float(roughening), float(-np.log(n)), scratch_x, scratch_w,
                px, py, owner, mean, cov,
            )  # fmt: skip
        finally:
            _close_source(gen, words, saved)
    return out_x, out_lw, (mean if moments >= 1 else None), (cov if moments >= 2 else None)


def prior_particles(
    rng: RandomSource, runs: int, n: int, mean: FloatArray, std: FloatArray, drawn: int
) -> FloatArray:
    """Particles ``(R, N, 4)`` of a Gaussian prior, compiled: ``mean + z * std`` in the first
    ``drawn`` columns (``z`` standard normals drawn as NumPy's ``rng.standard_normal((R, N,
    drawn))``), ``mean`` in the others (``mean`` ``(4,)`` or each run's ``(R, 4)``)."""
    mod = _compiled()
    out = np.empty((runs, n, 4))
    mean = np.asarray(mean, dtype=float)
    centre = np.ascontiguousarray(np.broadcast_to(mean, (1, 4) if mean.ndim == 1 else (runs, 4)))
    std = np.ascontiguousarray(std, dtype=float)
    for gen, lo, hi in _sources(rng, runs):
        src, words, saved = _open_source(gen)
        try:
            mod.prior_block(src, words, out, lo, hi, centre, std, int(drawn))
        finally:
            _close_source(gen, words, saved)
    return out


def weighted_moments(
    particles: FloatArray, log_weights: FloatArray, covariance: bool = True
) -> tuple[FloatArray, FloatArray | None]:
    """MMSE estimate ``sum_n w_n x_n`` ``(R, 4)`` and weighted covariance ``(R, 4, 4)`` (None
    without ``covariance``) of normalised log-weights, compiled (no array of the particle count).
    """
    mod = _compiled()
    x = np.ascontiguousarray(particles, dtype=float)
    lw = np.ascontiguousarray(log_weights, dtype=float)
    runs, n = lw.shape
    mean = np.empty((runs, 4))
    cov = np.empty((runs if covariance else 0, 4, 4))
    mod.moments(x, lw, mean, cov, np.empty(n))
    return mean, (cov if covariance else None)


def draw(gen: np.random.Generator, method: str, size: int | Sequence[int]) -> FloatArray:
    """``gen.standard_normal(size)`` or ``gen.random(size)`` drawn by the compiled kernels'
    generator (the same numbers; for tests and the benchmarks' ceiling)."""
    mod = _compiled()
    out = np.empty(size)
    src, words, saved = _open_source(gen)
    try:
        fill = mod.fill_normal if method == "standard_normal" else mod.fill_uniform
        fill(src, words, out.reshape(-1))
    finally:
        _close_source(gen, words, saved)
    return out
