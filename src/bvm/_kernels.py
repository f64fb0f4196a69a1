"""Numba kernels of the Bayesian Occupancy Filter (the fast path of :mod:`bvm.filter`).

Everything here works on *flat* float32 arrays in the structure-of-arrays layout of the
filter state: plane ``p = o * 7 + v`` (``o`` occupancy, ``v`` velocity hypothesis) holds
``N = n_rho * n_theta * n_phi`` cells, cell ``n = (i * n_theta + j) * n_phi + k``.
The readable reference is the NumPy path in :mod:`bvm.filter`; the tests check that the
two agree. Callers (``bvm.filter``) validate inputs; kernels assume:

- states are normalised per cell, finite and > 0,
- likelihood pairs are finite, >= 0 and not both zero, the larger member of each pair in
  ``[PAIR_MIN, PAIR_MAX]`` (``bvm.filter`` rescales pairs outside it).

Performance rules followed (PERFORMANCE-NOTES.md): structure-of-arrays planes,
``error_model='numpy'``, no array views or tuples of arrays inside ``prange`` bodies
(flat indexing only), one parallel loop over (rho, theta) rows with the contiguous
elevation axis innermost and its two boundary cells peeled off so that the interior loop
vectorises, float32 arithmetic throughout, fast polynomial logarithms.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, prange, types
from numba.extending import intrinsic

__all__ = [
    "sweep_kernel",
    "update_kernel",
    "check_likelihood_kernel",
    "entropy_kernel",
    "kl_kernel",
    "entropy_gain_kernel",
    "multiply_likelihood_kernel",
    "gradient_kernel",
    "log_parts",
]

_F = np.float32
N_VELOCITIES = 7
N_STATES = 2 * N_VELOCITIES
_INV7 = _F(1.0 / 7.0)
_INV6 = _F(1.0 / 6.0)
_ONE = _F(1.0)
_ZERO = _F(0.0)
_HALF = _F(0.5)
# Unsigned flat indices: Numba then emits no negative-index wraparound select, so the
# stencil loads stay affine (contiguous) and the elevation loop vectorises.
_U = np.uint64

# Fast natural logarithm (Cephes ``logf``: frexp, a degree-9 polynomial on
# [sqrt(1/2) - 1, sqrt(2) - 1], ln 2 split in two parts); relative error ~1e-7 for normal
# float32 inputs, written with selects only so that LLVM vectorises it.
_SQRTHF = _F(0.707106781186547524)
_LOG_C = tuple(
    _F(c)
    for c in (
        7.0376836292e-2, -1.1514610310e-1, 1.1676998740e-1, -1.2420140846e-1,
        1.4249322787e-1, -1.6668057665e-1, 2.0000714765e-1, -2.4999993993e-1,
        3.3333331174e-1,
    )
)
_LN2_HI = _F(0.693359375)
_LN2_LO = _F(-2.12194440e-4)

_KERNEL_OPTS = dict(cache=True, error_model="numpy", fastmath={"nsz", "arcp", "contract", "reassoc"})
# For the entropy and divergence sums: no "reassoc", with which LLVM may rewrite
# ``kl + p * (lp - lq)`` as ``(kl + p * lp) - p * lq`` (sharing ``p * lp`` with the
# entropy), a sum that cancels and loses about 1e-5 of the gain. Their accumulators are
# per cell, so the loops over cells vectorise without reassociation.
_METRIC_OPTS = dict(cache=True, error_model="numpy", fastmath={"nsz", "arcp", "contract"})


@intrinsic
def _f32_bits(typingctx, x):
    """Reinterpret a float32 as its int32 bit pattern (no conversion)."""
    if x != types.float32:
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(32))

    return types.int32(types.float32), codegen


@intrinsic
def _bits_f32(typingctx, x):
    """Reinterpret the low 32 bits of an integer as a float32."""
    if not isinstance(x, types.Integer):
        return None

    def codegen(context, builder, signature, args):
        val = args[0]
        if x.bitwidth > 32:
            val = builder.trunc(val, ir.IntType(32))
        return builder.bitcast(val, ir.FloatType())

    return types.float32(x), codegen


@njit(inline="always", **_KERNEL_OPTS)
def log_parts(x):
    """Natural log of a float32 ``x > 0`` in two parts: ``(e, f)`` with
    ``log x = e * LN2_HI + f``, ``e`` integral (as float32), ``LN2_HI = 0.693359375``
    (ln 2 rounded to 9 bits, so that ``e * LN2_HI`` is exact) and ``f`` the rest, within
    about ``ln(2) / 2 + 0.03``.

    For two close inputs the difference of the ``f`` parts keeps float32 accuracy that
    the full logarithms, rounded after adding ``e * LN2_HI``, lose. Relative error of the
    sum about 1e-7 for normal float32 inputs (finite for x = 0).
    """
    bits = _f32_bits(x)
    e = ((bits >> np.int32(23)) & np.int32(0xFF)) - np.int32(126)
    m = _bits_f32((bits & np.int32(0x007FFFFF)) | np.int32(0x3F000000))  # in [0.5, 1)
    small = m < _SQRTHF
    e = e - np.int32(1) if small else e
    m = (m + m - _ONE) if small else (m - _ONE)
    fe = _F(e)
    z = m * m
    c = _LOG_C
    y = c[0] * m + c[1]
    y = y * m + c[2]
    y = y * m + c[3]
    y = y * m + c[4]
    y = y * m + c[5]
    y = y * m + c[6]
    y = y * m + c[7]
    y = y * m + c[8]
    y = y * m * z
    y = y + _LN2_LO * fe
    y = y - _HALF * z
    return fe, m + y


# --------------------------------------------------------------------------- prediction
@njit(inline="always", **_KERNEL_OPTS)
def _occ(src, N, a):
    """P(O = 1) of cell ``a`` (a normalised state): sum of the seven occupied planes."""
    return (src[_U(7 * N + a)] + src[_U(8 * N + a)] + src[_U(9 * N + a)] + src[_U(10 * N + a)]
            + src[_U(11 * N + a)] + src[_U(12 * N + a)] + src[_U(13 * N + a)])


@njit(inline="always", **_KERNEL_OPTS)
def _alpha(src, N, v, a, m, eps, eps_v, outside, pv, joint):
    """Eq. (5) for one velocity hypothesis ``v`` with antecedent cell ``a``.

    ``m`` is 1 when the antecedent lies inside the grid and 0 when it lies outside (then
    ``a`` is any valid index and the antecedent is ``P(O = 1) = outside`` with the velocity
    prior). ``pv`` is the prior ``P(V = v)``, also the target of the velocity noise.
    Returns the unnormalised ``(alpha(O=0, v), alpha(O=1, v))`` without the constant factor
    ``P(A_C) = 1/7``.
    """
    q = m * _occ(src, N, a) + (_ONE - m) * outside
    if joint:
        # Joint option: (1 - eps_v) P(O^-1 = o', V = v | a) + eps_v P(V = v) P(O^-1 = o' | a).
        j0 = m * src[_U(v * N + a)] + (_ONE - m) * (_ONE - outside) * pv
        j1 = m * src[_U((7 + v) * N + a)] + (_ONE - m) * outside * pv
        n0 = (_ONE - eps_v) * j0 + eps_v * pv * (_ONE - q)
        n1 = (_ONE - eps_v) * j1 + eps_v * pv * q
        a1 = (_ONE - eps) * n1 + eps * n0
        a0 = (_ONE - eps) * n0 + eps * n1
        return a0, a1
    # Paper's eq. (5) as printed: P(v | a) * sum_o' P(O^-1 = o' | a) P(o | o'),
    # P(v | a) = (1 - eps_v) * marginal + eps_v P(V = v), P(o | o') = 1 - eps if o = o' else eps.
    w = m * (src[_U(v * N + a)] + src[_U((7 + v) * N + a)]) + (_ONE - m) * pv
    w = (_ONE - eps_v) * w + eps_v * pv
    qp = eps + (_ONE - eps - eps) * q
    a1 = w * qp
    return w - a1, a1


@njit(inline="always", **_KERNEL_OPTS)
def _cell(src, dst, lik, H, N, n, o1, m1, o2, m2, o3, m3, o4, m4, o5, m5, o6, m6,
          eps, eps_v, outside, decay, prior1, pstill, floor, tol, joint, fused, metrics):
    """Predict (eq. 5, then decay) and, if ``fused``, update (eqs. 6-8) cell ``n``.

    ``o<k>`` is the flat index offset of the antecedent ``a_k = c - v_k`` of velocity
    hypothesis ``k`` and ``m<k>`` (1 inside, 0 outside) its mask; ``o0 = 0`` (still).
    ``pstill`` is ``P(V = still)``; each moving hypothesis has ``(1 - pstill) / 6``.
    With ``metrics``, also writes the new state's entropy (eq. 12) to ``H[n]`` and returns
    ``(KL(new || old) if the cell changed else 0, 1 if it changed else 0)``, where it
    changed if one of its 14 probabilities moved by more than ``tol``; else ``(0, 0)``.
    """
    pmove = (_ONE - pstill) * _INV6
    b0, c0 = _alpha(src, N, 0, n, _ONE, eps, eps_v, outside, pstill, joint)
    b1, c1 = _alpha(src, N, 1, n + o1, m1, eps, eps_v, outside, pmove, joint)
    b2, c2 = _alpha(src, N, 2, n + o2, m2, eps, eps_v, outside, pmove, joint)
    b3, c3 = _alpha(src, N, 3, n + o3, m3, eps, eps_v, outside, pmove, joint)
    b4, c4 = _alpha(src, N, 4, n + o4, m4, eps, eps_v, outside, pmove, joint)
    b5, c5 = _alpha(src, N, 5, n + o5, m5, eps, eps_v, outside, pmove, joint)
    b6, c6 = _alpha(src, N, 6, n + o6, m6, eps, eps_v, outside, pmove, joint)
    s = b0 + b1 + b2 + b3 + b4 + b5 + b6 + c0 + c1 + c2 + c3 + c4 + c5 + c6
    # Normalise and relax toward the prior P(O) P(V): (1 - decay) * alpha / s + decay * prior;
    # d<o> is decay * P(O = o), the still hypothesis takes pstill of it, a moving one pmove.
    g = (_ONE - decay) / s
    d0 = decay * (_ONE - prior1)
    d1 = decay * prior1
    l0 = _ONE
    l1 = _ONE
    if fused:
        # Eqs. (6)-(8): beta = P(Z | o) * alpha, then normalise the 14 values.
        x0 = lik[_U(n)]
        x1 = lik[_U(N + n)]
        r = _ONE / max(x0, x1)
        l0 = max(x0 * r, floor)
        l1 = max(x1 * r, floor)
        t = (l0 * (b0 + b1 + b2 + b3 + b4 + b5 + b6) * g + l0 * d0
             + l1 * (c0 + c1 + c2 + c3 + c4 + c5 + c6) * g + l1 * d1)
        u = _ONE / t
        l0 = l0 * u
        l1 = l1 * u
    h0 = l0 * g
    h1 = l1 * g
    e0 = l0 * d0 * pmove
    e1 = l1 * d1 * pmove
    y0 = b0 * h0 + l0 * d0 * pstill
    y1 = b1 * h0 + e0
    y2 = b2 * h0 + e0
    y3 = b3 * h0 + e0
    y4 = b4 * h0 + e0
    y5 = b5 * h0 + e0
    y6 = b6 * h0 + e0
    y7 = c0 * h1 + l1 * d1 * pstill
    y8 = c1 * h1 + e1
    y9 = c2 * h1 + e1
    y10 = c3 * h1 + e1
    y11 = c4 * h1 + e1
    y12 = c5 * h1 + e1
    y13 = c6 * h1 + e1
    dst[_U(n)] = y0
    dst[_U(N + n)] = y1
    dst[_U(2 * N + n)] = y2
    dst[_U(3 * N + n)] = y3
    dst[_U(4 * N + n)] = y4
    dst[_U(5 * N + n)] = y5
    dst[_U(6 * N + n)] = y6
    dst[_U(7 * N + n)] = y7
    dst[_U(8 * N + n)] = y8
    dst[_U(9 * N + n)] = y9
    dst[_U(10 * N + n)] = y10
    dst[_U(11 * N + n)] = y11
    dst[_U(12 * N + n)] = y12
    dst[_U(13 * N + n)] = y13
    if not metrics:
        return _ZERO, _ZERO
    t = (_ZERO, _ZERO, _ZERO)
    t = _metric_terms(t, y0, src[_U(n)])
    t = _metric_terms(t, y1, src[_U(N + n)])
    t = _metric_terms(t, y2, src[_U(2 * N + n)])
    t = _metric_terms(t, y3, src[_U(3 * N + n)])
    t = _metric_terms(t, y4, src[_U(4 * N + n)])
    t = _metric_terms(t, y5, src[_U(5 * N + n)])
    t = _metric_terms(t, y6, src[_U(6 * N + n)])
    t = _metric_terms(t, y7, src[_U(7 * N + n)])
    t = _metric_terms(t, y8, src[_U(8 * N + n)])
    t = _metric_terms(t, y9, src[_U(9 * N + n)])
    t = _metric_terms(t, y10, src[_U(10 * N + n)])
    t = _metric_terms(t, y11, src[_U(11 * N + n)])
    t = _metric_terms(t, y12, src[_U(12 * N + n)])
    t = _metric_terms(t, y13, src[_U(13 * N + n)])
    H[_U(n)] = t[0]
    changed = _ONE if t[2] > tol else _ZERO
    return (t[1] if t[1] > _ZERO else _ZERO) * changed, changed


@njit(**_KERNEL_OPTS)  # the caller's flags: with others LLVM would not inline it
def _metric_terms(t, p, q):
    """Adds state ``p`` (new) against ``q`` (old) to ``t = (H, KL, max |p - q|)``: eq. (12)'s
    ``-p log p``, the divergence's ``p (log p - log q)`` (exponent parts cancelled first,
    see :func:`log_parts`) and the change. Not inlined by Numba (LLVM inlines it): 28
    logarithms inlined in Numba's IR would take minutes to compile."""
    ep, fp = log_parts(p)
    eq, fq = log_parts(q)
    a = abs(p - q)
    return (t[0] - p * (fp + _LN2_HI * ep), t[1] + p * ((fp - fq) + _LN2_HI * (ep - eq)),
            a if a > t[2] else t[2])


@njit(inline="always", **_KERNEL_OPTS)
def _sweep(src, dst, lik, H, R, T, P, wraps, eps, eps_v, outside, decay, prior1, pstill, floor, tol,
           joint, fused, metrics):
    """One pass over the grid; returns ``(sum of KL over the changed cells, their count)``
    when ``metrics`` (see :func:`_cell`), else ``(0, 0)``."""
    N = R * T * P
    TP = T * P
    n_rows = R * T
    row_kl = np.zeros(n_rows if metrics else 1, dtype=np.float64)
    row_n = np.zeros(n_rows if metrics else 1, dtype=np.float64)
    for row in prange(n_rows):
        i = row // T
        j = row - i * T
        base = row * P
        # +rho (v1): antecedent i - 1; -rho (v2): i + 1.
        o1 = -TP if i > 0 else 0
        m1 = _ONE if i > 0 else _ZERO
        o2 = TP if i < R - 1 else 0
        m2 = _ONE if i < R - 1 else _ZERO
        # +theta (v3): antecedent j - 1; -theta (v4): j + 1; azimuth wraps on a full circle.
        if j > 0:
            o3 = -P
            m3 = _ONE
        elif wraps:
            o3 = (T - 1) * P
            m3 = _ONE
        else:
            o3 = 0
            m3 = _ZERO
        if j < T - 1:
            o4 = P
            m4 = _ONE
        elif wraps:
            o4 = -(T - 1) * P
            m4 = _ONE
        else:
            o4 = 0
            m4 = _ZERO
        # +phi (v5): antecedent k - 1; -phi (v6): k + 1; peel the two boundary cells.
        if P == 1:
            kl, ch = _cell(src, dst, lik, H, N, base, o1, m1, o2, m2, o3, m3, o4, m4, 0, _ZERO, 0, _ZERO,
                           eps, eps_v, outside, decay, prior1, pstill, floor, tol, joint, fused, metrics)
        else:
            kl, ch = _cell(src, dst, lik, H, N, base, o1, m1, o2, m2, o3, m3, o4, m4, 0, _ZERO, 1, _ONE,
                           eps, eps_v, outside, decay, prior1, pstill, floor, tol, joint, fused, metrics)
            for k in range(1, P - 1):
                a, b = _cell(src, dst, lik, H, N, base + k, o1, m1, o2, m2, o3, m3, o4, m4, -1, _ONE, 1, _ONE,
                             eps, eps_v, outside, decay, prior1, pstill, floor, tol, joint, fused, metrics)
                kl += a
                ch += b
            a, b = _cell(src, dst, lik, H, N, base + P - 1, o1, m1, o2, m2, o3, m3, o4, m4, -1, _ONE, 0, _ZERO,
                         eps, eps_v, outside, decay, prior1, pstill, floor, tol, joint, fused, metrics)
            kl += a
            ch += b
        if metrics:
            row_kl[row] = kl
            row_n[row] = ch
    return row_kl.sum(), int(row_n.sum())


def _make_sweep(joint: bool, fused: bool, metrics: bool):
    """The compiled pass for one combination of the options (compile-time constants)."""

    @njit(parallel=True, **_KERNEL_OPTS)
    def kernel(src, dst, lik, H, R, T, P, wraps, eps, eps_v, outside, decay, prior1, pstill, floor, tol):
        return _sweep(src, dst, lik, H, R, T, P, wraps, eps, eps_v, outside, decay, prior1, pstill, floor, tol,
                      joint, fused, metrics)

    return kernel


# (joint prediction, fused update, metrics) -> kernel; each compiles on first use.
_SWEEPS = {(j, f, m): _make_sweep(j, f, m) for j in (False, True) for f in (False, True) for m in (False, True)}
_NO_H = np.zeros(1, dtype=np.float32)


def _params(config):
    return (
        _F(config.eps), _F(config.eps_v), _F(config.outside_prior),
        _F(config.decay), _F(config.prior_occupancy), _F(config.p_still),
    )


def sweep_kernel(src, dst, lik, shape, wraps, config, *, H=None, tol=0.0):
    """Predict (eq. 5, decay) from flat ``src`` into flat ``dst`` (distinct arrays), and:

    - with ``lik`` (flat ``(2, N)``), update (eqs. 6-8) in the same pass; ``None``: predict only;
    - with ``H`` (flat ``N``), also write the new state's entropy (eq. 12) into ``H`` and
      return ``(sum of KL(dst || src) over the changed cells, their count)``, a cell having
      changed when one of its 14 probabilities moved by more than ``tol``; else ``(0.0, 0)``.
    """
    R, T, P = shape
    fn = _SWEEPS[(config.prediction == "joint", lik is not None, H is not None)]
    total, count = fn(src, dst, src if lik is None else lik, _NO_H if H is None else H, R, T, P, bool(wraps),
                      *_params(config), _F(config.likelihood_ratio_floor), _F(tol))
    return float(total), int(count)


# ------------------------------------------------------------------------------ update
@njit(parallel=True, **_KERNEL_OPTS)
def update_kernel(src, dst, lik, N, floor):
    """Eqs. (6)-(8) per cell. ``dst`` may be ``src`` (in place) but vectorises only when distinct."""
    n_blocks = (N + _BLOCK - 1) // _BLOCK
    for b in prange(n_blocks):
        start = b * _BLOCK
        stop = min(start + _BLOCK, N)
        for n in range(start, stop):
            x0 = lik[_U(n)]
            x1 = lik[_U(N + n)]
            r = _ONE / max(x0, x1)
            l0 = max(x0 * r, floor)
            l1 = max(x1 * r, floor)
            s0 = _ZERO
            s1 = _ZERO
            for v in range(N_VELOCITIES):
                s0 += src[_U(v * N + n)]
                s1 += src[_U((7 + v) * N + n)]
            u = _ONE / (l0 * s0 + l1 * s1)
            l0 = l0 * u
            l1 = l1 * u
            for v in range(N_VELOCITIES):
                dst[_U(v * N + n)] = src[_U(v * N + n)] * l0
                dst[_U((7 + v) * N + n)] = src[_U((7 + v) * N + n)] * l1


_BLOCK = 4096  # cells per block of the reductions (partial sums per block, then a total)
_BIG = np.float32(np.finfo(np.float32).max)
#: Range of a pair's larger member that the kernels take as it is: ``1 / max(x0, x1)`` is then
#: a normal float32 (a subnormal pair would make it infinite, and the cell NaN).
PAIR_MIN = np.float32(np.finfo(np.float32).tiny)
PAIR_MAX = np.float32(1.0 / np.finfo(np.float32).tiny)


@njit(parallel=True, cache=True, error_model="numpy")
def check_likelihood_kernel(lik, N):
    """Counts ``(non-finite, negative, both-zero, informative, out-of-scale)`` cells of a likelihood.

    A cell is *out of scale* when it is otherwise valid but the larger member of its pair lies
    outside ``[PAIR_MIN, PAIR_MAX]`` (e.g. both subnormal): the caller rescales such pairs.
    No fastmath here: NaN must compare as NaN. Branch-free per cell so that it vectorises.
    """
    n_blocks = (N + _BLOCK - 1) // _BLOCK
    counts = np.zeros((n_blocks, 5), dtype=np.int64)
    for b in prange(n_blocks):
        start = b * _BLOCK
        stop = min(start + _BLOCK, N)
        n_bad = 0
        n_neg = 0
        n_zero = 0
        n_inf = 0
        n_scale = 0
        for n in range(start, stop):
            x0 = lik[_U(n)]
            x1 = lik[_U(N + n)]
            m = max(x0, x1)
            n_bad += 0 if (abs(x0) <= _BIG) & (abs(x1) <= _BIG) else 1
            n_neg += 1 if (x0 < _ZERO) | (x1 < _ZERO) else 0
            n_zero += 1 if (x0 == _ZERO) & (x1 == _ZERO) else 0
            n_inf += 1 if x0 != x1 else 0
            n_scale += 1 if ((m > _ZERO) & (m < PAIR_MIN)) | ((m > PAIR_MAX) & (m <= _BIG)) else 0
        counts[b, 0] = n_bad
        counts[b, 1] = n_neg
        counts[b, 2] = n_zero
        counts[b, 3] = n_inf
        counts[b, 4] = n_scale
    total = counts.sum(axis=0)
    return total[0], total[1], total[2], total[3], total[4]


# ---------------------------------------------------------------- entropy, divergence
# Cells per block of the entropy/divergence passes. Each block accumulates over the 14
# planes plane by plane, so the innermost loop runs over contiguous cells and vectorises
# (a per-cell loop over the planes, stride N, does not); three float32 accumulators of
# this many cells (24 KiB) stay in the L1 cache.
_METRIC_BLOCK = 2048


@njit(inline="always", **_METRIC_OPTS)
def _metric_block(new, old, H, kl, diff, N, start, w, want_h, want_kl):
    """Accumulate over the 14 states, for cells ``n = start .. start + w - 1``:

    - ``H[n] = -sum_s p_s log p_s`` (eq. 12) if ``want_h``,
    - ``kl[n] = sum_s p_s (log p_s - log q_s)`` and ``diff[n] = max_s |p_s - q_s|`` if ``want_kl``,

    with ``p = new``, ``q = old``. ``want_*`` are compile-time constants after inlining.
    No log of the ratio ``p / q``: the division would cost more than a logarithm.
    """
    stop = start + w
    for n in range(start, stop):
        if want_h:
            H[_U(n)] = _ZERO
        if want_kl:
            kl[_U(n)] = _ZERO
            diff[_U(n)] = _ZERO
    for s in range(N_STATES):
        off = s * N
        for n in range(start, stop):
            p = new[_U(off + n)]
            ep, fp = log_parts(p)
            if want_h:
                H[_U(n)] -= p * (fp + _LN2_HI * ep)
            if want_kl:
                q = old[_U(off + n)]
                eq, fq = log_parts(q)
                # log p - log q with the exponents' parts cancelled first (see log_parts).
                kl[_U(n)] += p * ((fp - fq) + _LN2_HI * (ep - eq))
                a = abs(p - q)
                d = diff[_U(n)]
                diff[_U(n)] = a if a > d else d


@njit(parallel=True, **_METRIC_OPTS)
def entropy_kernel(src, dst, N):
    """Eq. (12): ``dst[n] = -sum_s p_s log p_s`` over the 14 joint states (nats)."""
    n_blocks = (N + _METRIC_BLOCK - 1) // _METRIC_BLOCK
    for b in prange(n_blocks):
        start = b * _METRIC_BLOCK
        _metric_block(src, src, dst, dst, dst, N, start, min(_METRIC_BLOCK, N - start), True, False)


@njit(parallel=True, **_METRIC_OPTS)
def kl_kernel(new, old, dst, N):
    """``dst[n] = sum_s new_s log(new_s / old_s)`` (nats), clipped at 0."""
    diff = np.empty(N, dtype=np.float32)
    n_blocks = (N + _METRIC_BLOCK - 1) // _METRIC_BLOCK
    for b in prange(n_blocks):
        start = b * _METRIC_BLOCK
        w = min(_METRIC_BLOCK, N - start)
        _metric_block(new, old, dst, dst, diff, N, start, w, False, True)
        for n in range(start, start + w):
            dst[_U(n)] = dst[_U(n)] if dst[_U(n)] > _ZERO else _ZERO


@njit(parallel=True, **_METRIC_OPTS)
def entropy_gain_kernel(new, old, H, N, tol):
    """:func:`entropy_kernel` of ``new`` into ``H``, and ``(sum of KL(new || old) over the
    changed cells, their count)`` in the same pass; a cell changed when one of its 14
    probabilities moved by more than ``tol``. KL per cell clipped at 0."""
    n_blocks = (N + _METRIC_BLOCK - 1) // _METRIC_BLOCK
    sums = np.zeros(n_blocks, dtype=np.float64)
    counts = np.zeros(n_blocks, dtype=np.int64)
    kl = np.empty(N, dtype=np.float32)
    diff = np.empty(N, dtype=np.float32)
    for b in prange(n_blocks):
        start = b * _METRIC_BLOCK
        w = min(_METRIC_BLOCK, N - start)
        _metric_block(new, old, H, kl, diff, N, start, w, True, True)
        total = 0.0  # float64: the order of a vectorised float32 sum would show in the mean
        count = 0
        for n in range(start, start + w):
            changed = diff[_U(n)] > tol
            d = kl[_U(n)]
            total += d if changed and d > _ZERO else _ZERO
            count += 1 if changed else 0
        sums[b] = total
        counts[b] = count
    return sums.sum(), counts.sum()


# ------------------------------------------------------------------- likelihood product
@njit(parallel=True, cache=True, error_model="numpy")
def multiply_likelihood_kernel(acc, lik, out, N):
    """``out = acc * lik`` per cell (eq. 6's product over sensors), the pair rescaled to a
    maximum of 1, in float64 so that a product of two small values cannot underflow to
    (0, 0). Both inputs: validated pairs (finite, >= 0, not both zero); ``out`` may be
    ``acc``.

    Returns the number of *contradicting* cells, where one factor is (x, 0) and the other
    (0, y): their product is (0, 0).
    """
    n_blocks = (N + _BLOCK - 1) // _BLOCK
    conflicts = np.zeros(n_blocks, dtype=np.int64)
    for b in prange(n_blocks):
        start = b * _BLOCK
        stop = min(start + _BLOCK, N)
        bad = 0
        for n in range(start, stop):
            a0 = np.float64(acc[_U(n)])
            a1 = np.float64(acc[_U(N + n)])
            x0 = np.float64(lik[_U(n)])
            x1 = np.float64(lik[_U(N + n)])
            # Products of two float32 values neither underflow nor overflow in float64.
            y0 = a0 * x0
            y1 = a1 * x1
            m = max(y0, y1)
            # Branch-free so that the loop vectorises; a contradicting cell gets (0, 0),
            # which the caller reports.
            bad += 1 if m == 0.0 else 0
            r = 1.0 / (m if m > 0.0 else 1.0)
            out[_U(n)] = np.float32(y0 * r)
            out[_U(N + n)] = np.float32(y1 * r)
        conflicts[b] = bad
    return conflicts.sum()


# ------------------------------------------------------------------- entropy gradient
@njit(parallel=True, **_KERNEL_OPTS)
def gradient_kernel(H, g, R, T, P, wraps):
    """Eq. (13), flat: ``g[a * N + n] = H[n] - H[predecessor of n along axis a]``, 0 where
    there is none (first distance and elevation layers; first azimuth column unless the
    azimuth wraps). ``H``: ``N = R * T * P`` values; ``g``: ``3 * N``."""
    N = R * T * P
    TP = T * P
    for row in prange(R * T):
        i = row // T
        j = row - i * T
        base = row * P
        if i > 0:
            for k in range(P):
                g[_U(base + k)] = H[_U(base + k)] - H[_U(base - TP + k)]
        else:
            for k in range(P):
                g[_U(base + k)] = _ZERO
        if j > 0 or wraps:
            prev = base - P if j > 0 else base + (T - 1) * P
            for k in range(P):
                g[_U(N + base + k)] = H[_U(base + k)] - H[_U(prev + k)]
        else:
            for k in range(P):
                g[_U(N + base + k)] = _ZERO
        g[_U(2 * N + base)] = _ZERO
        for k in range(1, P):
            g[_U(2 * N + base + k)] = H[_U(base + k)] - H[_U(base + k - 1)]
