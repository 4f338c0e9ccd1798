"""The compiled (numba) bodies of :mod:`locsec.adversary.kernels`; imported only when a kernel runs.

Every function is ``nogil`` (threads step their own runs at once) and cached on disk.

Random numbers: a kernel draws the filter's normals and uniforms itself, from the caller's
``numpy.random.Generator`` streams and in the order in which the NumPy filters draw them, so that
both paths use the same numbers. The source ``src`` of a kernel is either

- ``None``: the generator is a ``PCG64`` (every stream locsec makes), whose 128-bit state
  ``(hi, lo, inc_hi, inc_lo)`` the caller passes in and reads back; the kernel steps it inline
  (:func:`_pcg_next`: NumPy's ``PCG64``, XSL-RR output of a 128-bit LCG) and draws normals with
  NumPy's own ziggurat (:func:`_pcg_normal`: ``random_standard_normal`` of NumPy's
  ``distributions.c``, its tables from numba's copy), about twice as fast as a call per number;
- a ``Generator`` (any other bit generator): numba's ``Generator.standard_normal`` and
  ``random``, which call it number by number.

Both give NumPy's streams bit for bit (``tests/adversary/test_kernels.py``).
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic, overload
from numba.np.random._constants import (
    fi_double,
    ki_double,
    wi_double,
    ziggurat_nor_inv_r,
    ziggurat_nor_r,
)

#: Node kinds of a sensor table (:func:`locsec.adversary.kernels.sensor_table`).
RANGE, RANGE_SCALED, BEARING, RSS, TDOA, TDOA_REFERENCE = 0, 1, 2, 3, 4, 5
#: Columns of a sensor table's ``params``.
STD, LOG_STD, INV_STD, HALF_EXPO, D0, P0, TEN_EXPO, WEIGHT = range(8)

_PI = math.pi
_TWO_PI = 2.0 * math.pi
_U64 = np.uint64
#: PCG64's multiplier (``PCG_DEFAULT_MULTIPLIER_128``), high and low words.
_MULT_HI = _U64(0x2360ED051FC65DA4)
_MULT_LO = _U64(0x4385DF649FCCF645)
_MASK52 = _U64(0x000FFFFFFFFFFFFF)
_DOUBLE_UNIT = 1.0 / 9007199254740992.0  # 2**-53


# -- NumPy's PCG64 and its ziggurat normal, inline -------------------------------------------
@intrinsic
def _lcg(typingctx, hi, lo, inc_hi, inc_lo):
    """``(hi, lo) <- (hi, lo) * MULT + (inc_hi, inc_lo)`` modulo ``2**128``, in LLVM's i128."""
    sig = types.UniTuple(types.uint64, 2)(types.uint64, types.uint64, types.uint64, types.uint64)

    def codegen(context, builder, signature, args):
        wide = ir.IntType(128)
        word = ir.IntType(64)
        shift = ir.Constant(wide, 64)

        def join(high, low):
            wide_high = builder.shl(builder.zext(high, wide), shift)
            return builder.or_(wide_high, builder.zext(low, wide))

        mult = ir.Constant(wide, (int(_MULT_HI) << 64) | int(_MULT_LO))
        state = builder.add(builder.mul(join(args[0], args[1]), mult), join(args[2], args[3]))
        high = builder.trunc(builder.lshr(state, shift), word)
        return context.make_tuple(
            builder, signature.return_type, [high, builder.trunc(state, word)]
        )

    return sig, codegen


@njit(cache=True, nogil=True, inline="always")
def _pcg_next(hi, lo, inc_hi, inc_lo):
    """NumPy's ``pcg64_next64``: step the LCG, then the XSL-RR output of the new state."""
    hi, lo = _lcg(hi, lo, inc_hi, inc_lo)
    x = hi ^ lo
    rot = hi >> _U64(58)
    return (x >> rot) | (x << ((_U64(64) - rot) & _U64(63))), hi, lo


@njit(cache=True, nogil=True, inline="always")
def _pcg_double(hi, lo, inc_hi, inc_lo):
    """NumPy's ``next_double``: the top 53 bits of the next output over ``2**53``."""
    r, hi, lo = _pcg_next(hi, lo, inc_hi, inc_lo)
    return np.int64(r >> _U64(11)) * _DOUBLE_UNIT, hi, lo


@njit(cache=True, nogil=True)
def _pcg_normal_tail(hi, lo, inc_hi, inc_lo, idx, rabs, x):
    """The rare branches of :func:`_pcg_normal` (0.7 % of the draws): the tail and the wedges,
    then new tries, as NumPy's ``random_standard_normal`` (not inlined: it is cold)."""
    while True:
        if idx == 0:
            while True:
                u1, hi, lo = _pcg_double(hi, lo, inc_hi, inc_lo)
                xx = -ziggurat_nor_inv_r * np.log1p(-u1)
                u2, hi, lo = _pcg_double(hi, lo, inc_hi, inc_lo)
                yy = -np.log1p(-u2)
                if yy + yy > xx * xx:
                    if (rabs >> _U64(8)) & _U64(1):
                        return -(ziggurat_nor_r + xx), hi, lo
                    return ziggurat_nor_r + xx, hi, lo
        u, hi, lo = _pcg_double(hi, lo, inc_hi, inc_lo)
        if (fi_double[idx - 1] - fi_double[idx]) * u + fi_double[idx] < np.exp(-0.5 * x * x):
            return x, hi, lo
        r, hi, lo = _pcg_next(hi, lo, inc_hi, inc_lo)
        idx = r & _U64(0xFF)
        r >>= _U64(8)
        rabs = (r >> _U64(1)) & _MASK52
        x = np.int64(rabs) * wi_double[idx]
        if r & _U64(1):
            x = -x
        if rabs < ki_double[idx]:
            return x, hi, lo


@njit(cache=True, nogil=True, inline="always")
def _pcg_normal(hi, lo, inc_hi, inc_lo):
    """NumPy's ``random_standard_normal`` on PCG64: ``(x, hi, lo)``. The sign multiplies by
    ``+-1`` (exact) instead of a branch that is mispredicted half of the time; ``rabs < 2**52``
    converts to a double exactly as a signed integer."""
    r, hi, lo = _pcg_next(hi, lo, inc_hi, inc_lo)
    idx = r & _U64(0xFF)
    r >>= _U64(8)
    rabs = (r >> _U64(1)) & _MASK52
    x = np.int64(rabs) * wi_double[idx] * (1.0 - 2.0 * np.int64(r & _U64(1)))
    if rabs < ki_double[idx]:
        return x, hi, lo
    return _pcg_normal_tail(hi, lo, inc_hi, inc_lo, idx, rabs, x)


def normal(src, hi, lo, inc_hi, inc_lo):  # pragma: no cover
    """A standard normal from ``src`` (see the module docstring): ``(z, hi, lo)``."""
    raise NotImplementedError("compiled only")


def uniform(src, hi, lo, inc_hi, inc_lo):  # pragma: no cover
    """A uniform on ``[0, 1)`` from ``src``: ``(u, hi, lo)``."""
    raise NotImplementedError("compiled only")


@overload(normal)
def _normal_impl(src, hi, lo, inc_hi, inc_lo):
    if isinstance(src, types.NoneType):

        def inline_pcg(src, hi, lo, inc_hi, inc_lo):
            return _pcg_normal(hi, lo, inc_hi, inc_lo)

        return inline_pcg

    def generator(src, hi, lo, inc_hi, inc_lo):
        return src.standard_normal(), hi, lo

    return generator


@overload(uniform)
def _uniform_impl(src, hi, lo, inc_hi, inc_lo):
    if isinstance(src, types.NoneType):

        def inline_pcg(src, hi, lo, inc_hi, inc_lo):
            return _pcg_double(hi, lo, inc_hi, inc_lo)

        return inline_pcg

    def generator(src, hi, lo, inc_hi, inc_lo):
        return src.random(), hi, lo

    return generator


@njit(cache=True, nogil=True)
def fill_normal(src, state, out):
    """``out`` (1-d) filled with standard normals from ``src`` (``state`` updated): the same
    numbers as ``Generator.standard_normal(out=out)`` (tests; the benchmarks' ceiling)."""
    hi, lo, inc_hi, inc_lo = state[0], state[1], state[2], state[3]
    for k in range(out.shape[0]):
        out[k], hi, lo = normal(src, hi, lo, inc_hi, inc_lo)
    state[0] = hi
    state[1] = lo


@njit(cache=True, nogil=True)
def fill_uniform(src, state, out):
    """``out`` (1-d) filled with uniforms: ``Generator.random(out=out)``'s numbers."""
    hi, lo, inc_hi, inc_lo = state[0], state[1], state[2], state[3]
    for k in range(out.shape[0]):
        out[k], hi, lo = uniform(src, hi, lo, inc_hi, inc_lo)
    state[0] = hi
    state[1] = lo


# -- a vectorisable exp ---------------------------------------------------------------------
@intrinsic
def _as_double(typingctx, bits):
    """The double whose IEEE 754 bits are the int64 ``bits``."""
    sig = types.float64(types.int64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return sig, codegen


@intrinsic
def _as_bits(typingctx, x):
    """The IEEE 754 bits of the double ``x`` as an int64."""
    sig = types.int64(types.float64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return sig, codegen


_LOG2E = 1.4426950408889634
_LN2_HI = 6.93147180369123816490e-01  # 0x3FE62E42FEE00000: k * _LN2_HI is exact
_LN2_LO = 1.90821492927058770002e-10
_SHIFT = 6755399441055744.0  # 1.5 * 2**52: x + _SHIFT rounds x to an integer in the low bits
_SHIFT_BITS = np.int64(0x4338000000000000)


@njit(cache=True, nogil=True, inline="always")
def vexp(x):
    """``exp(x)`` within one unit in the last place of ``math.exp`` (tested), with no call and
    no branch, so that loops of it vectorise (numba has no vector exp without SVML).

    ``x = k ln 2 + r``, ``|r| <= ln(2) / 2`` (Cody and Waite's two-part ``ln 2``); ``exp(r)`` by
    its Taylor polynomial to degree 13 (remainder below ``1e-17``); ``2^k`` applied as two
    factors so that subnormal results round once. ``x`` is clamped to ``[-746, 709]`` (below
    ``-745.2`` the result is 0; ``-inf`` gives 0; not for NaN).
    """
    x = min(max(x, -746.0), 709.0)
    shifted = x * _LOG2E + _SHIFT
    k = _as_bits(shifted) - _SHIFT_BITS
    kf = shifted - _SHIFT
    r = (x - kf * _LN2_HI) - kf * _LN2_LO
    p = 1.6059043836821613e-10  # 1 / 13!
    p = p * r + 2.08767569878681e-09
    p = p * r + 2.505210838544172e-08
    p = p * r + 2.755731922398589e-07
    p = p * r + 2.7557319223985893e-06
    p = p * r + 2.48015873015873e-05
    p = p * r + 0.0001984126984126984
    p = p * r + 0.001388888888888889
    p = p * r + 0.008333333333333333
    p = p * r + 0.041666666666666664
    p = p * r + 0.16666666666666666
    p = p * r + 0.5
    p = 1.0 + (r + r * r * p)
    half = k >> 1
    return p * _as_double((half + 1023) << 52) * _as_double((k - half + 1023) << 52)


@njit(cache=True, nogil=True)
def fill_exp(x, out):
    """``out[k] = vexp(x[k])`` (1-d; tests)."""
    for k in range(x.shape[0]):
        out[k] = vexp(x[k])


# -- one run's passes ------------------------------------------------------------------------
@njit(cache=True, nogil=True, inline="always")
def _scaled_power(ratio, half):
    """``ratio ** half`` as NumPy's ``power`` computes it (its exact special cases first)."""
    if half == 0.5:
        return math.sqrt(ratio)
    if half == 1.0:
        return ratio
    if half == 2.0:
        return ratio * ratio
    return ratio**half


@njit(cache=True, nogil=True)
def _move2(src, hi, lo, inc_hi, inc_lo, xi, out, a, dt, ux, uy, px, py):  # fmt: skip
    """Rao-Blackwellised proposal of one run: ``z @ a + A x + (0, u)``, two normals ``z`` per
    particle (``a`` ``(2, 4)``), the operations of ``RaoBlackwellisedFilter.predict``; the new
    positions also into the rows ``px``, ``py`` (contiguous: the likelihood's loops vectorise).
    """
    for k in range(xi.shape[0]):
        z0, hi, lo = normal(src, hi, lo, inc_hi, inc_lo)
        z1, hi, lo = normal(src, hi, lo, inc_hi, inc_lo)
        x2 = xi[k, 2]
        x3 = xi[k, 3]
        p0 = (z0 * a[0, 0] + z1 * a[1, 0]) + (xi[k, 0] + dt * x2)
        p1 = (z0 * a[0, 1] + z1 * a[1, 1]) + (xi[k, 1] + dt * x3)
        out[k, 0] = p0
        out[k, 1] = p1
        out[k, 2] = ((z0 * a[0, 2] + z1 * a[1, 2]) + x2) + ux
        out[k, 3] = ((z0 * a[0, 3] + z1 * a[1, 3]) + x3) + uy
        px[k] = p0
        py[k] = p1
    return hi, lo


@njit(cache=True, nogil=True)
def _move4(src, hi, lo, inc_hi, inc_lo, xi, out, a, diagonal, dt, ux, uy, px, py):  # fmt: skip
    """Bootstrap prediction of one run, eq. (2): ``z @ a + A x + (0, u)``, four normals ``z``
    per particle (``a = L^T``, ``L L^T = Q``), the operations of ``ParticleFilter.predict``;
    the new positions also into ``px``, ``py``."""
    for k in range(xi.shape[0]):
        z0, hi, lo = normal(src, hi, lo, inc_hi, inc_lo)
        z1, hi, lo = normal(src, hi, lo, inc_hi, inc_lo)
        z2, hi, lo = normal(src, hi, lo, inc_hi, inc_lo)
        z3, hi, lo = normal(src, hi, lo, inc_hi, inc_lo)
        x2 = xi[k, 2]
        x3 = xi[k, 3]
        if diagonal:  # Q diagonal: NumPy's z * sqrt(diag Q) (the sums below add exact zeros)
            w0 = z0 * a[0, 0]
            w1 = z1 * a[1, 1]
            w2 = z2 * a[2, 2]
            w3 = z3 * a[3, 3]
        else:
            w0 = z0 * a[0, 0] + z1 * a[1, 0] + z2 * a[2, 0] + z3 * a[3, 0]
            w1 = z0 * a[0, 1] + z1 * a[1, 1] + z2 * a[2, 1] + z3 * a[3, 1]
            w2 = z0 * a[0, 2] + z1 * a[1, 2] + z2 * a[2, 2] + z3 * a[3, 2]
            w3 = z0 * a[0, 3] + z1 * a[1, 3] + z2 * a[2, 3] + z3 * a[3, 3]
        p0 = w0 + (xi[k, 0] + dt * x2)
        p1 = w1 + (xi[k, 1] + dt * x3)
        out[k, 0] = p0
        out[k, 1] = p1
        out[k, 2] = (w2 + x2) + ux
        out[k, 3] = (w3 + x3) + uy
        px[k] = p0
        py[k] = p1
    return hi, lo


@njit(cache=True, nogil=True)
def _weigh_plain(px, py, lw_old, lw_new, nodes, r, params, const):
    """``lw_new = lw_old + log p(r | p)`` of one run's positions ``(px, py)`` for a range
    network: the operations of ``Network.particle_log_likelihood``, in its order (node by node,
    the squared residuals summed in ``lw_new``)."""
    n = px.shape[0]
    for k in range(n):
        lw_new[k] = 0.0
    for j in range(params.shape[0]):
        qx = nodes[j, 0]
        qy = nodes[j, 1]
        rj = r[j]
        inv = params[j, INV_STD]
        for k in range(n):
            dx = px[k] - qx
            dy = py[k] - qy
            e = (rj - math.sqrt(dx * dx + dy * dy)) * inv
            lw_new[k] += e * e
    for k in range(n):
        lw_new[k] = lw_old[k] + (lw_new[k] * -0.5 + const)


@njit(cache=True, nogil=True)
def _weigh_models(px, py, lw_old, lw_new, nodes, r, kind, group, params, group_ref,
                  group_total, const, floor):  # fmt: skip
    """As :func:`_weigh_plain` for a network of sensor models: ``Network._loglik``'s operations
    in its order (the nodes one by one, then each TDOA group's Sherman-Morrison term)."""
    s = kind.shape[0]
    n_groups = group_ref.shape[0]
    dref = np.empty(n_groups)
    first = np.empty(n_groups)
    second = np.empty(n_groups)
    for k in range(px.shape[0]):
        x = px[k]
        y = py[k]
        for g in range(n_groups):
            ref = group_ref[g]
            dref[g] = math.hypot(x - nodes[ref, 0], y - nodes[ref, 1])
            first[g] = 0.0
            second[g] = 0.0
        acc = 0.0
        for j in range(s):
            kj = kind[j]
            if kj == TDOA_REFERENCE:
                continue
            qx = nodes[j, 0]
            qy = nodes[j, 1]
            if kj == BEARING:
                resid = (r[j] - math.atan2(y - qy, x - qx) + _PI) % _TWO_PI - _PI
                z = resid / params[j, STD]
                acc = acc - 0.5 * z * z - params[j, LOG_STD]
                continue
            d = math.hypot(x - qx, y - qy)
            if kj == TDOA:
                g = group[j]
                e = r[j] - (d - dref[g])
                w = params[j, WEIGHT]
                first[g] = first[g] + w * e
                second[g] = second[g] + w * e * e
            elif kj == RSS:
                ratio = max(d / params[j, D0], floor)
                resid = r[j] - (params[j, P0] - params[j, TEN_EXPO] * math.log10(ratio))
                z = resid / params[j, STD]
                acc = acc - 0.5 * z * z - params[j, LOG_STD]
            elif kj == RANGE_SCALED:
                ratio = max(d / params[j, D0], floor)
                sd = params[j, STD] * _scaled_power(ratio, params[j, HALF_EXPO])
                z = (r[j] - d) / sd
                acc = acc - 0.5 * z * z - math.log(sd)
            else:
                z = (r[j] - d) / params[j, STD]
                acc = acc - 0.5 * z * z - params[j, LOG_STD]
        for g in range(n_groups):
            acc = acc - 0.5 * (second[g] - first[g] * first[g] / group_total[g])
        lw_new[k] = lw_old[k] + (acc + const)


@njit(cache=True, nogil=True)
def _normalise(lw_old, lw, scratch_w):
    """Normalise one run's log-weights ``lw`` in place (``bootstrap.normalise_log_weights``),
    keeping the previous ones ``lw_old`` where every new one is ``-inf`` or any is NaN
    (``ParticleFilter.reweight``). Leaves ``e = exp(lw - max)`` in ``scratch_w`` and returns
    ``(sum e, sum e^2)``: the effective sample size is ``(sum e)^2 / sum e^2``."""
    n = lw.shape[0]
    top = -np.inf
    bad = False
    for k in range(n):
        v = lw[k]
        if v != v:
            bad = True
        elif v > top:
            top = v
    if bad or not (-np.inf < top < np.inf):
        top = -np.inf
        for k in range(n):
            lw[k] = lw_old[k]
            top = max(top, lw_old[k])
    for k in range(n):  # vectorised
        v = lw[k] - top
        lw[k] = v
        scratch_w[k] = vexp(v)
    total = 0.0
    total_sq = 0.0
    for k in range(n):
        e = scratch_w[k]
        total += e
        total_sq += e * e
    shift = math.log(total)
    for k in range(n):
        lw[k] -= shift
    return total, total_sq


@njit(cache=True, nogil=True)
def _systematic(xi, e, total, uniform, scratch_x, owner):
    """Systematic resampling of one run in place (``resampling._systematic_from``): particle
    ``k`` gets the output slots ``[b_(k-1), b_k)``, ``b_k = ceil(N c_k - u)`` clipped to
    ``[0, N]`` (``b_(N-1) = N``), ``c`` the cumulative weights (``e``, unnormalised, over their
    sum ``total``). Without a branch per copy: each particle marks the first slot of its range
    in ``owner`` (``N + 1`` entries; a later particle with the same first slot, the one that has
    copies, overwrites it), and slot ``p``'s ancestor is the largest mark up to ``p``."""
    n = xi.shape[0]
    factor = n / total
    owner[: n + 1] = 0
    running = 0.0
    previous = 0.0
    for k in range(n - 1):
        owner[np.int64(previous)] = k
        running += e[k]
        previous = min(max(np.ceil(running * factor - uniform), 0.0), float(n))
    owner[np.int64(previous)] = n - 1
    scratch_x[:n] = xi
    a = 0
    for p in range(n):
        a = max(a, owner[p])
        xi[p, 0] = scratch_x[a, 0]
        xi[p, 1] = scratch_x[a, 1]
        xi[p, 2] = scratch_x[a, 2]
        xi[p, 3] = scratch_x[a, 3]


@njit(cache=True, nogil=True)
def _roughen(src, hi, lo, inc_hi, inc_lo, xi, rough, apply):
    """Gordon et al.'s jitter: ``4 N`` normals drawn; if ``apply`` (the run was resampled)
    each component moved by ``rough`` times its range times its normal."""
    n = xi.shape[0]
    spread = np.zeros(4)
    if apply:
        for c in range(4):
            low = xi[0, c]
            high = xi[0, c]
            for k in range(n):
                low = min(low, xi[k, c])
                high = max(high, xi[k, c])
            spread[c] = (high - low) * rough
    for k in range(n):
        for c in range(4):
            z, hi, lo = normal(src, hi, lo, inc_hi, inc_lo)
            if apply:
                xi[k, c] = xi[k, c] + spread[c] * z
    return hi, lo


# -- the step and the moments ---------------------------------------------------------------
@njit(cache=True, nogil=True)
def step_block(src, state, x, lw, out_x, out_lw, ess, lo_run, hi_run, noise_map, dt, u, r,
               nodes, plain, kind, group, params, group_ref, group_total, const, floor,
               threshold, systematic, rough, log_uniform, scratch_x, scratch_w, px, py,
               owner, mean, cov):  # fmt: skip
    """One filter step of runs ``lo_run .. hi_run - 1``, every draw from ``src`` (the module
    docstring; ``state`` the PCG64 words, read and written back).

    Phase 1, run by run: draw the ``m`` normals of each particle (``m = noise_map.shape[1]``:
    2 for the Rao-Blackwellised filter, 4 for the bootstrap one) and move it
    (``z @ noise_map + A x + (0, u)``); add each particle's measurement log-likelihood to its
    log-weight; normalise the run's log-weights; its effective sample size into ``ess``. A run
    below ``threshold`` (with ``systematic``) keeps its ``exp(lw - max)`` instead of its
    log-weights in ``out_lw`` until phase 2 resamples it. Phase 2 (with
    ``systematic``): one uniform per run, then each run below ``threshold`` resampled
    systematically in place, its log-weights set to ``log_uniform``, and roughened with
    ``rough > 0`` (``4 N`` normals per run, drawn for every run). The draws are NumPy's in
    NumPy's order: the block's process noise, then its uniforms, then its jitter.

    With rows in ``mean`` (``(R, 4)``, else ``(0, 4)``; with ``systematic`` only) each run's
    weighted mean, and its covariance with rows in ``cov``, as :func:`moments` computes them,
    once the run's particles are final (while they are in the cache).
    """
    hi, lo, inc_hi, inc_lo = state[0], state[1], state[2], state[3]
    with_mean = systematic and mean.shape[0] > 0
    shared_map = noise_map.shape[0] == 1
    shared_nodes = nodes.shape[0] == 1
    two = noise_map.shape[1] == 2
    diagonal = True
    for j in range(noise_map.shape[1]):
        for c in range(4):
            if j != c and noise_map[0, j, c] != 0.0:
                diagonal = False
    diagonal = diagonal and shared_map and not two
    totals = np.empty(hi_run - lo_run)
    for i in range(lo_run, hi_run):
        a = noise_map[0] if shared_map else noise_map[i]
        q = nodes[0] if shared_nodes else nodes[i]
        ux = u[i, 0]
        uy = u[i, 1]
        if two:
            hi, lo = _move2(src, hi, lo, inc_hi, inc_lo, x[i], out_x[i], a, dt, ux, uy, px, py)
        else:
            hi, lo = _move4(
                src, hi, lo, inc_hi, inc_lo, x[i], out_x[i], a, diagonal, dt, ux, uy, px, py
            )
        if plain:
            _weigh_plain(px, py, lw[i], out_lw[i], q, r[i], params, const)
        else:
            _weigh_models(px, py, lw[i], out_lw[i], q, r[i], kind, group, params, group_ref,
                          group_total, const, floor)  # fmt: skip
        total, total_sq = _normalise(lw[i], out_lw[i], scratch_w)
        totals[i - lo_run] = total
        ess[i] = total * total / total_sq
        if systematic and ess[i] < threshold:
            out_lw[i] = scratch_w  # its weights for phase 2 (its log-weights become uniform)
        elif with_mean:  # final: not resampled
            _run_moments(out_x[i], out_lw[i], mean, cov, i, scratch_w)
    if systematic:
        uniforms = np.empty(hi_run - lo_run)
        for i in range(lo_run, hi_run):
            uniforms[i - lo_run], hi, lo = uniform(src, hi, lo, inc_hi, inc_lo)
        for i in range(lo_run, hi_run):
            todo = ess[i] < threshold
            if todo:
                _systematic(
                    out_x[i], out_lw[i], totals[i - lo_run], uniforms[i - lo_run], scratch_x, owner
                )
                out_lw[i] = log_uniform
            if rough > 0.0:
                hi, lo = _roughen(src, hi, lo, inc_hi, inc_lo, out_x[i], rough, todo)
            if todo and with_mean:
                _run_moments(out_x[i], out_lw[i], mean, cov, i, scratch_w)
    state[0] = hi
    state[1] = lo


@njit(cache=True, nogil=True)
def prior_block(src, state, out, lo_run, hi_run, mean, std, m):
    """Prior particles of runs ``lo_run .. hi_run - 1``: ``mean + z * std`` in the first ``m``
    columns (``m`` normals per particle, NumPy's ``(R_b, N, m)`` draws in order), ``mean`` in
    the others (``mean`` ``(1 or R, 4)``; the filters' ``init``)."""
    hi, lo, inc_hi, inc_lo = state[0], state[1], state[2], state[3]
    shared = mean.shape[0] == 1
    for i in range(lo_run, hi_run):
        c = mean[0] if shared else mean[i]
        for k in range(out.shape[1]):
            for j in range(m):
                z, hi, lo = normal(src, hi, lo, inc_hi, inc_lo)
                out[i, k, j] = c[j] + z * std[j]
            for j in range(m, 4):
                out[i, k, j] = c[j]
    state[0] = hi
    state[1] = lo


@njit(cache=True, nogil=True)
def _run_moments(xi, lwi, mean, cov, i, scratch_w):
    """Run ``i``'s weighted mean into ``mean[i]`` and, if ``cov`` has rows, its weighted
    covariance into ``cov[i]``: ``ParticleFilter.estimate``'s ``sum_n w_n x_n`` and
    ``covariance``'s centred ``sum_n w_n d_n d_n^T``, ``w = exp(lw)`` (normalised)."""
    n = lwi.shape[0]
    for k in range(n):  # vectorised
        scratch_w[k] = vexp(lwi[k])
    m0 = 0.0
    m1 = 0.0
    m2 = 0.0
    m3 = 0.0
    for k in range(n):
        w = scratch_w[k]
        m0 += w * xi[k, 0]
        m1 += w * xi[k, 1]
        m2 += w * xi[k, 2]
        m3 += w * xi[k, 3]
    mean[i, 0] = m0
    mean[i, 1] = m1
    mean[i, 2] = m2
    mean[i, 3] = m3
    if cov.shape[0] == 0:
        return
    c00 = c01 = c02 = c03 = c11 = c12 = c13 = c22 = c23 = c33 = 0.0
    for k in range(n):
        w = scratch_w[k]
        d0 = xi[k, 0] - m0
        d1 = xi[k, 1] - m1
        d2 = xi[k, 2] - m2
        d3 = xi[k, 3] - m3
        w0 = w * d0
        w1 = w * d1
        w2 = w * d2
        w3 = w * d3
        c00 += w0 * d0
        c01 += w0 * d1
        c02 += w0 * d2
        c03 += w0 * d3
        c11 += w1 * d1
        c12 += w1 * d2
        c13 += w1 * d3
        c22 += w2 * d2
        c23 += w2 * d3
        c33 += w3 * d3
    cov[i, 0, 0] = c00
    cov[i, 1, 1] = c11
    cov[i, 2, 2] = c22
    cov[i, 3, 3] = c33
    cov[i, 0, 1] = cov[i, 1, 0] = c01
    cov[i, 0, 2] = cov[i, 2, 0] = c02
    cov[i, 0, 3] = cov[i, 3, 0] = c03
    cov[i, 1, 2] = cov[i, 2, 1] = c12
    cov[i, 1, 3] = cov[i, 3, 1] = c13
    cov[i, 2, 3] = cov[i, 3, 2] = c23


@njit(cache=True, nogil=True)
def moments(x, lw, mean, cov, scratch_w):
    """Weighted mean ``(R, 4)`` and covariance ``(R, 4, 4)`` (if ``cov`` has rows) of
    normalised particles, run by run (:func:`_run_moments`; no array of the particle count but
    ``scratch_w``)."""
    for i in range(lw.shape[0]):
        _run_moments(x[i], lw[i], mean, cov, i, scratch_w)
