"""Bounded cancellation of signed kernel weights, for scalar and for precision weighting.

Kernel-ridge weights ``alpha(x)`` (eq. 4.9) ring: some are negative. Split them as
``alpha = a^+ - a^-`` (both parts non-negative). Every closed-form decoding is a ratio of
``alpha``-weighted sums, and a negative part is shrunk, ``a^+ - c a^-`` with ``c in [0, 1]``,
until the ratio cannot amplify the reference by more than a factor ``rho`` (the estimator's
``max_cancellation``).

Scalar weights (KL mean, eq. 7.4)
---------------------------------
``mu = sum_n beta_n mu_n`` with ``beta = alpha / sum(alpha)``. With ``s^+ = sum a^+`` and
``s^- = sum a^-`` the cancellation ratio is ``||beta||_1 = (s^+ + c s^-) / (s^+ - c s^-)``;
it is at most ``rho`` iff ``c s^- <= r s^+`` with ``r = (rho - 1) / (rho + 1)``. Then, for
any point ``z``, ``||mu - z|| <= rho max_n ||mu_n - z||`` (:func:`scalar_shrink`).

Precision weights (reverse-KL mean, eq. 7.10; the Jeffreys mean)
----------------------------------------------------------------
Eq. (7.10) is ``mu = S^{-1} sum_n alpha_n P_n mu_n`` with ``S = sum_n alpha_n P_n`` and
``P_n = Sigma_n^{-1}``: every neighbour is weighted by the *matrix* ``alpha_n P_n``. Why it
blows up: a via-point with a tiny covariance has a huge precision ``P_v``, and the ringing
weight ``alpha_v(x)`` changes sign around it. Where ``alpha_v(x) < 0`` the sum
``S = A^+ - A^-`` (``A^+ = sum a^+_n P_n``, ``A^- = sum a^-_n P_n``) is a small difference of
two huge matrices, ``S^{-1}`` is huge, and so is the mean -- although the *scalar* weights are
perfectly well behaved (``||beta||_1`` about 2). The scalar ratio of ``alpha`` says nothing
about the cancellation of ``alpha_n P_n``, and a bound on it cannot fix this; a clip of the
mean would hide it.

The principled fix bounds the cancellation of the precision-weighted weights themselves, in
the Loewner order, by the cancellation the scalar weights already have: the precisions must
not amplify it. The test is the generalised eigenvalue
``lambda = lambda_max(A^+^{-1} c A^-)`` (:func:`precision_ratio`), compared with the scalar
ratio ``r_q = c s^- / s^+`` of the scalar-bounded weights: if every ``P_n`` is the same
matrix, ``lambda = r_q`` exactly, and the *amplification* ``a = lambda / r_q`` says how much
more precise the negatively weighted neighbours are than the positive ones. Smoothly varying
covariances amplify a little (at most 2.6 on the LASA references, thesis 9.1.1 settings); a
via-point with a tiny covariance and a ringing negative weight amplifies by up to ``1e16``.

Where the precisions amplify, each negative weight is capped by its precision:
``a^-_n -> a^-_n min(1, ell / u_n)`` with ``u_n = lambda_max(P_n)`` and
``ell = lambda_min(A^+ / s^+)`` (:func:`precision_cap`) -- a negative neighbour may pull with
at most the smallest precision of the positive neighbours' average. Rows no more precise
than that keep their weight, so the reference's own ringing is untouched and a via-point's
huge precision no longer multiplies its ringing. The capped negative part satisfies
``sum_n a^-_n min(1, ell/u_n) P_n <= ell s^- I <= (s^- / s^+) A^+``, so
``c A^-_capped <= r_q A^+``: no amplification at all. The negative part used is the blend
``(1 - theta) c A^- + theta c A^-_capped`` (continuous in ``x``) with

    theta = max(theta_a, theta_rho),
    theta_a = clip(log(a / AMPLIFY_FROM) / log(AMPLIFY_FULL / AMPLIFY_FROM), 0, 1)

(:func:`amplification_weight`; ``AMPLIFY_FROM = 3``, ``AMPLIFY_FULL = 6``): eq. (7.10) is
exact where ``a <= 3`` -- every ordinary reference --, fully capped where ``a >= 6``, and
``theta_rho``, the smallest ``theta`` meeting the bound ``r``, found by bisection
(:func:`blend_to_bound`; ``lambda`` of the blend is convex in ``theta``), guarantees in every
case

    c A^-_used <= r A^+       (r = (rho - 1) / (rho + 1)).

Then ``S = A^+ - c A^-_used >= (1 - r) A^+`` and the total precision mass
``T = A^+ + c A^-_used <= (1 + r) A^+``, so ``S >= T / rho``: the matrix analogue of the
scalar bound. The mean is eq. (7.10) exactly, with the final weights ``alpha~``. Writing
``x = mu - z`` and ``W_n = |alpha~_n| P_n`` (so ``sum_n W_n = T``),
``x^T S x = sum_n +-x^T W_n (mu_n - z) <= sqrt(x^T T x) sqrt(sum_n (mu_n - z)^T W_n (mu_n - z))``
(Cauchy-Schwarz twice), hence

    ||mu - z||_T^2 <= rho^2 sum_n ||mu_n - z||_{W_n}^2,

a bound that no scale of any covariance can break. In Euclidean norm, with
``kappa = max_n cond(Sigma_n)`` (1 for isotropic covariances, whatever their scales),
``||mu - z|| <= rho sqrt(kappa) max_n ||mu_n - z||``.

The covariance (7.11) is built from the same weights, so ``S / s`` is positive definite and
its inverse is projected onto the reference's eigenvalue range as before. The cap is active
only where the precisions amplify the cancellation more than threefold or push it past the
bound (next to tight via-points, at the ends of a reference, where the weights ring most,
or where its variance changes by decades within a kernel width).

The numerical decodings use the same weights. For the Jeffreys split the mean's matrix
weights are ``alpha_n (Sigma^{-1} + P_n)``, ``Sigma`` the learner's covariance: the scalar
bound covers the first term and the precision bound the second, so ``S >= T / rho`` holds
again, and the Euclidean bound has ``kappa`` the larger of ``max_n cond(Sigma_n)`` and
``cond(Sigma(x))``.
"""

from __future__ import annotations

import numpy as np

from spil._util.linalg import symmetrize

__all__ = [
    "cancellation_margin",
    "scalar_shrink",
    "precision_ratio",
    "amplification_weight",
    "blend_to_bound",
    "scalar_ratio",
    "precision_cap",
    "cap_factors",
    "REL_EIG_FLOOR",
]

# Relative eigenvalue floor of a returned covariance, ``lambda_min >= REL_EIG_FLOOR lambda_max``:
# a symmetric matrix reassembled from its eigen-decomposition carries rounding of about
# ``D eps lambda_max`` on every eigenvalue, so a smaller floor would not survive Cholesky.
REL_EIG_FLOOR = 1e-12


def cancellation_margin(rho: float) -> float:
    """``r = (rho - 1) / (rho + 1)``: the largest allowed ratio of negative to positive mass."""
    return (float(rho) - 1.0) / (float(rho) + 1.0)


def scalar_shrink(pos_sum: np.ndarray, neg_sum: np.ndarray, rho: float) -> np.ndarray:
    """The largest ``c in [0, 1]`` with ``c s^- <= r s^+`` (so ``||beta||_1 <= rho``).

    Parameters
    ----------
    pos_sum, neg_sum : ndarray, shape (Q,)
        ``s^+ = sum_n a^+_n`` and ``s^- = sum_n a^-_n``, both non-negative.
    rho : float
        The bound ``>= 1``.

    Returns
    -------
    ndarray, shape (Q,)
    """
    r = cancellation_margin(rho)
    with np.errstate(divide="ignore", invalid="ignore"):
        c = np.where(neg_sum > 0, r * pos_sum / neg_sum, 1.0)
    return np.clip(np.nan_to_num(c, nan=0.0, posinf=1.0), 0.0, 1.0)


def precision_ratio(pos_prec: np.ndarray, neg_prec: np.ndarray) -> np.ndarray:
    """``lambda_max(A^+^{-1} A^-)`` for stacks ``(Q, D, D)`` of symmetric PSD matrices.

    Both are divided by ``tr(A^+ + A^-)`` first (the ratio is scale free), so precisions of
    any magnitude neither overflow nor underflow; ``A^+`` is whitened with its eigenvalues
    floored at ``1e-300``, so a singular ``A^+`` gives a huge ratio, never NaN.
    """
    pos = symmetrize(np.asarray(pos_prec, dtype=float))
    neg = symmetrize(np.asarray(neg_prec, dtype=float))
    scale = np.trace(pos + neg, axis1=1, axis2=2)
    scale = np.where(scale > 0, scale, 1.0)[:, None, None]
    w, v = np.linalg.eigh(pos / scale)
    white = v / np.sqrt(np.maximum(w, 1e-300))[:, None, :]
    m = np.swapaxes(white, 1, 2) @ (neg / scale) @ white
    return np.linalg.eigvalsh(symmetrize(m))[:, -1]


AMPLIFY_FROM = 3.0
"""Precision amplification of the cancellation up to which eq. (7.10) is left exact."""
AMPLIFY_FULL = 6.0
"""Amplification from which the negative rows are capped completely."""


def amplification_weight(lam: np.ndarray, r_q: np.ndarray) -> np.ndarray:
    """``theta_a (Q,)``: 0 up to an amplification ``lam / r_q`` of 3, 1 from 6, log-linear."""
    with np.errstate(divide="ignore", invalid="ignore"):
        amp = np.where(r_q > 0, lam / r_q, np.where(lam > 0, np.inf, 0.0))
        t = np.log(amp / AMPLIFY_FROM) / np.log(AMPLIFY_FULL / AMPLIFY_FROM)
    return np.clip(np.nan_to_num(t, nan=0.0, posinf=1.0, neginf=0.0), 0.0, 1.0)


def blend_to_bound(
    pos_prec: np.ndarray,
    neg0: np.ndarray,
    neg1: np.ndarray,
    target: float,
    theta0: np.ndarray,
    n_steps: int = 40,
) -> np.ndarray:
    """The smallest ``theta in [theta0, 1]`` with ``(1 - theta) N_0 + theta N_1 <= t A^+``.

    ``N_0`` and ``N_1`` (which meets the bound) are ``(Q, D, D)``; the generalised eigenvalue
    of the blend is convex in ``theta``, so bisection (``n_steps`` halvings, vectorised over
    queries) converges to it; the upper end is returned, which meets the bound.
    """

    def meets(theta):
        blend = (1.0 - theta)[:, None, None] * neg0 + theta[:, None, None] * neg1
        return precision_ratio(pos_prec, blend) <= target * (1.0 + 1e-12)

    theta0 = np.asarray(theta0, dtype=float)
    done = meets(theta0)
    lo = theta0.copy()
    hi = np.where(done, theta0, 1.0)
    for _ in range(n_steps):
        if done.all():
            break
        mid = 0.5 * (lo + hi)
        ok = meets(mid)
        hi = np.where(ok & ~done, mid, hi)
        lo = np.where(ok | done, lo, mid)
    return hi


def scalar_ratio(pos_sum: np.ndarray, neg_sum: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``r_q = c s^- / s^+`` ``(Q,)``, the cancellation ratio of the scalar-bounded weights."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(pos_sum > 0, c * neg_sum / pos_sum, 0.0)


def precision_cap(pos_prec: np.ndarray, pos_sum: np.ndarray) -> np.ndarray:
    """``ell = lambda_min(A^+ / s^+)`` ``(Q,)``: the cap on a negative row's precision."""
    with np.errstate(divide="ignore", invalid="ignore"):
        avg = np.asarray(pos_prec, dtype=float) / pos_sum[:, None, None]
    return np.maximum(np.linalg.eigvalsh(symmetrize(avg))[:, 0], 0.0)


def cap_factors(ell: np.ndarray, top: np.ndarray) -> np.ndarray:
    """``min(1, ell_q / u_n)``, shape ``(Q, N)``, for ``ell (Q,)`` and ``u = top (N,)``."""
    return np.minimum(1.0, ell[:, None] / top[None, :])
