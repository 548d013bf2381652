"""Fused loops for the sphere's batched sums (optional numba acceleration).

Each Karcher step of :func:`spil.imitation.manifolds.frechet.weighted_frechet_mean` on a sphere
needs, for every (query, reference point) pair with cosine ``c = u . p``, the factor
``f = theta / sin(theta)`` of ``Log_u(p) = r f (p - c u)`` and the squared angle
``theta^2`` of the objective. numpy evaluates them operation by operation: about a dozen
passes over each block plus a libm ``arctan`` at roughly 10 ns per entry, which dominates
the prediction time. With numba installed (``pip install spil[fast]``) the sphere instead
runs the compiled loops of :mod:`spil.imitation.manifolds._sphere_kernels`: cosines, both
terms and the sums over ``n`` in one vectorised pass per query, from one square root, one
division and a polynomial (2.3x faster per Frechet pass at ``N = Q = 1000``). The two
paths agree to about ``1e-15`` relative (tested). Without numba (or with
``SPIL_DISABLE_NUMBA=1``, or :data:`USE_NUMBA` set to ``False``) :func:`enabled` is false
and the numpy path runs; numba is imported on first use only, and only for batches of at
least :data:`MIN_COMPILED_PAIRS` pairs.

The formula. With ``h = cos(theta/2) = sqrt((1 + c) / 2)`` and ``tau = tan(theta/4)``,

    tau^2 = sin^2(theta/2) / (1 + h)^2 = (1 - c) / (2 (1 + h)^2)   in [0, 1) for c > -1,
    theta = 4 atan(tau) = 4 tau A(tau^2),   A(z) = atan(sqrt z) / sqrt z,
    f = theta / (2 sin(theta/2) h) = 2 A(tau^2) / ((1 + h) h),
    theta^2 = 16 tau^2 A(tau^2)^2,

so neither ``sin(theta/2)`` nor ``theta`` itself is needed and coincident points
(``c = 1``) give ``f = A(0) = 1`` and ``theta^2 = 0`` exactly. Every step is well conditioned
(no cancellation) for ``c`` in ``(-1, 1]``; rows with a pair nearer the antipode than
``1 + c = 1e-4`` are flagged and summed by the exact path (see ``sphere._NEAR_CUT``).
``A`` is analytic on the unit disc with its nearest singularity at ``z = -1``; its degree-19
Chebyshev interpolant on ``[0, 1]`` (:func:`atan_ratio_coefficients`, in the monomial basis
with ``A(0) = 1`` imposed) is accurate to ``1.3e-15`` relative in ``f`` and ``2.7e-15`` in
``theta^2`` over the whole range (measured against 40-digit arithmetic).
"""

from __future__ import annotations

import functools
from types import ModuleType

import numpy as np

from spil._util.compiled import NUMBA_ALLOWED, load_compiled

#: Use the compiled loops when numba is available (default: unless ``SPIL_DISABLE_NUMBA``).
USE_NUMBA = NUMBA_ALLOWED

# Degree-19 monomial coefficients of A(z) = atan(sqrt z) / sqrt z on [0, 1], from
# ``atan_ratio_coefficients()`` (the test re-derives them).
_A = (
    1.0,
    -0.33333333333348203,
    0.20000000002105603,
    -0.1428571438435439,
    0.1111111340035022,
    -0.0909094013718999,
    0.07692576337829565,
    -0.06668218058075581,
    0.058883657038086304,
    -0.05277739630255382,
    0.04775219987786839,
    -0.04295705265831201,
    0.03718123534927144,
    -0.02946272194385528,
    0.02017528712749481,
    -0.011256301403045652,
    0.004809290170669556,
    -0.001456260681152344,
    0.0002758026123046876,
    -2.44140625e-05,
)


def atan_ratio_coefficients(degree: int = 19) -> np.ndarray:
    """Monomial coefficients of the Chebyshev interpolant of ``atan(sqrt z) / sqrt z`` on
    ``[0, 1]`` with the constant term set to its exact value 1 (the source of ``_A``)."""

    def ratio(z):
        x = np.sqrt(z)
        out = np.ones_like(z)
        pos = x > 0
        out[pos] = np.arctan(x[pos]) / x[pos]
        return out

    cheb = np.polynomial.Chebyshev.interpolate(ratio, degree, domain=[0.0, 1.0])
    coef = cheb.convert(kind=np.polynomial.Polynomial).coef
    coef[0] = 1.0
    return coef


@functools.cache
def _kernels():
    """The compiled-loop module, or ``None`` without a working numba (imported once)."""
    return load_compiled("spil.imitation.manifolds._sphere_kernels", "the numpy path")


def _loops() -> ModuleType:
    """The compiled loops, on the paths :func:`enabled` chose (they need numba)."""
    kernels = _kernels()
    if kernels is None:
        raise RuntimeError("the compiled sphere loops need numba, which is not available")
    return kernels


#: Smallest batch (queries x reference points) given to the compiled loops. Importing numba
#: and loading the cached loops costs about a second per process, which the loops only win
#: back on large batches; smaller ones (an environment's prior at reset: 721 x 200) take the
#: numpy path, so short-lived processes never import numba. The choice depends on the batch
#: size alone, so a given call always takes the same path.
MIN_COMPILED_PAIRS = 1 << 18


def enabled(pairs: int | None = None) -> bool:
    """Whether the sphere uses the compiled loops (:data:`USE_NUMBA` and numba works), for a
    batch of ``pairs`` (query, point) pairs if given (see :data:`MIN_COMPILED_PAIRS`)."""
    if pairs is not None and pairs < MIN_COMPILED_PAIRS:
        return False
    return USE_NUMBA and _kernels() is not None


def sphere_log_sum(
    um: np.ndarray, up_t: np.ndarray, w: np.ndarray, antipodal: bool, cut: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(sum_n w_qn f_qn p_n, sum_n w_qn theta_qn^2, flagged)`` for unit queries ``um (Q, A)``,
    unit reference points ``up_t (A, N)`` and weights ``w (Q, N)``; ``f = theta / sin theta``.
    With ``antipodal`` each pair is first flipped into one hemisphere (``p ~ -p``). Rows
    with a cosine below ``cut`` are ``flagged``: their sums are not accurate and must be
    recomputed by the exact path. The sums are not projected onto the tangent space."""
    return _loops().log_sum(um, up_t, w, 1.0 if antipodal else 0.0, cut)


def transport_terms(
    c: np.ndarray, w: np.ndarray, uu: np.ndarray, flat_t: np.ndarray, h: np.ndarray
) -> None:
    """Per-pair factors of ``Sphere.weighted_transported_covariance`` for a block of
    cosines ``c (k, N)`` (``1 + c >= 1e-4``): ``c <- w / (1 + c)`` and
    ``h <- w (u^T S_n u) / (1 + c)^2``, with ``u^T S_n u = uu @ flat_t`` (packed)."""
    _loops().transport_terms(c, w, uu, flat_t, h)


def transport_terms_signed(
    c: np.ndarray, w: np.ndarray, uu: np.ndarray, flat_t: np.ndarray, h: np.ndarray
) -> None:
    """:func:`transport_terms` for antipodally identified spheres from the raw cosines
    ``c (k, N)``: each pair is first flipped into one hemisphere (``s = -1`` where ``c < 0``,
    ``c <- |c|``), and ``c <- s w / (1 + |c|)`` carries the sign of the flipped point
    (``h`` has none, as ``p p^T`` does not change). Saves three passes over the block."""
    _loops().transport_terms_signed(c, w, uu, flat_t, h)


def signed_row_sums(a: np.ndarray, block_rows: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Row sums and absolute row sums ``||a_q||_1`` of a ``(Q, N)`` array in one pass
    (compiled when :func:`enabled`, else in cache-sized row blocks). NaN propagates."""
    if a.dtype == np.float64 and a.ndim == 2 and enabled(a.size):
        return _loops().row_sums(a)
    total = a.sum(axis=1)
    l1 = np.empty(len(a))
    buf = np.empty((min(block_rows, len(a)), a.shape[1]))
    for start in range(0, len(a), block_rows):
        part = a[start : start + block_rows]
        l1[start : start + len(part)] = np.abs(part, out=buf[: len(part)]).sum(axis=1)
    return total, l1
