"""Compiled loops behind :mod:`spil.imitation.manifolds._fused` (imported only with numba).

``error_model="numpy"`` drops Python's zero-division check, whose branch would stop the
loops from vectorising (every divisor here is bounded away from zero). ``reassoc`` lets the
row sums vectorise and ``contract`` allows fused multiply-adds; the kernels that must
propagate NaN do not assume finite values.
"""

from __future__ import annotations

import functools

import numba
import numpy as np

from spil.imitation.manifolds._fused import _A

_jit = functools.partial(numba.njit, error_model="numpy", cache=True)
_FAST = {"nnan", "ninf", "nsz", "contract", "reassoc"}


@_jit(fastmath=_FAST, inline="always")
def _pair_terms(x: float) -> tuple[float, float]:
    """``(theta / sin theta, theta^2)`` from a cosine ``x`` in ``(-1, 1]`` (module
    :mod:`spil.imitation.manifolds._fused` derives the formula)."""
    h = np.sqrt(0.5 + 0.5 * x)
    inv = 1.0 / ((1.0 + h) * h)
    r = h * inv
    z = 0.5 * (1.0 - x) * r * r  # tan^2(theta / 4)
    z2 = z * z  # Horner in z^2 on the even and odd halves: two shorter chains
    e = _A[18]
    e = e * z2 + _A[16]
    e = e * z2 + _A[14]
    e = e * z2 + _A[12]
    e = e * z2 + _A[10]
    e = e * z2 + _A[8]
    e = e * z2 + _A[6]
    e = e * z2 + _A[4]
    e = e * z2 + _A[2]
    e = e * z2 + _A[0]
    o = _A[19]
    o = o * z2 + _A[17]
    o = o * z2 + _A[15]
    o = o * z2 + _A[13]
    o = o * z2 + _A[11]
    o = o * z2 + _A[9]
    o = o * z2 + _A[7]
    o = o * z2 + _A[5]
    o = o * z2 + _A[3]
    o = o * z2 + _A[1]
    a = e + z * o
    return 2.0 * a * inv, 16.0 * z * a * a


@_jit(fastmath=_FAST)
def log_sum(um, up_t, w, flip, cut):
    """See :func:`spil.imitation.manifolds._fused.sphere_log_sum`. One query at a time: its
    cosines into a length-N row, the per-pair terms in place, then the sums over ``n``."""
    n_query, a_dim = um.shape
    n = up_t.shape[1]
    step = np.empty((n_query, a_dim))
    objective = np.empty(n_query)
    flagged = np.zeros(n_query, dtype=np.bool_)
    row = np.empty(n)
    for q in range(n_query):
        for j in range(n):
            row[j] = 0.0
        for d in range(a_dim):
            ud = um[q, d]
            for j in range(n):
                row[j] += ud * up_t[d, j]
        acc = 0.0
        near = 0.0  # > 0 iff some cosine is below cut (a min-reduction would not vectorise)
        for j in range(n):
            sign = 1.0 + flip * (np.copysign(1.0, row[j]) - 1.0)  # flip: into one hemisphere
            x = row[j] * sign
            near += max(cut - x, 0.0)
            f, theta2 = _pair_terms(min(max(x, cut), 1.0))
            row[j] = f * w[q, j] * sign
            acc += theta2 * w[q, j]
        objective[q] = acc
        flagged[q] = near > 0.0
        for d in range(a_dim):
            s = 0.0
            for j in range(n):
                s += row[j] * up_t[d, j]
            step[q, d] = s
    return step, objective, flagged


@_jit(fastmath={"nnan", "ninf", "nsz", "contract"})
def transport_terms(c, w, uu, flat_t, h):
    """See :func:`spil.imitation.manifolds._fused.transport_terms`."""
    k, n = c.shape
    for q in range(k):
        for j in range(n):
            h[q, j] = 0.0
        for m in range(flat_t.shape[0]):
            coef = uu[q, m]
            for j in range(n):
                h[q, j] += coef * flat_t[m, j]
        for j in range(n):
            g = 1.0 / (1.0 + c[q, j])
            wg = w[q, j] * g
            c[q, j] = wg
            h[q, j] *= g * wg


@_jit(fastmath={"nnan", "ninf", "contract"})
def transport_terms_signed(c, w, uu, flat_t, h):
    """See :func:`spil.imitation.manifolds._fused.transport_terms_signed` (no ``nsz``: the
    sign of a zero cosine decides the representative)."""
    k, n = c.shape
    for q in range(k):
        for j in range(n):
            h[q, j] = 0.0
        for m in range(flat_t.shape[0]):
            coef = uu[q, m]
            for j in range(n):
                h[q, j] += coef * flat_t[m, j]
        for j in range(n):
            x = c[q, j]
            s = -1.0 if x < 0.0 else 1.0
            g = 1.0 / (1.0 + x * s)
            wg = w[q, j] * g
            c[q, j] = wg * s
            h[q, j] *= g * wg


@_jit(fastmath={"contract", "reassoc"})
def row_sums(a):
    """See :func:`spil.imitation.manifolds._fused.signed_row_sums` (no finite-math flags: NaN
    must reach the sums, where callers detect it)."""
    k, n = a.shape
    total = np.empty(k)
    l1 = np.empty(k)
    for q in range(k):
        s = 0.0
        m = 0.0
        for j in range(n):
            s += a[q, j]
            m += abs(a[q, j])
        total[q] = s
        l1[q] = m
    return total, l1
