"""Generic decoding (6.10)-(6.11) from ``alpha``-weighted moments, for ``a KL + b RKL`` splits.

For every split of the form ``Delta = a Delta_KL + b Delta_RKL`` (``a, b >= 0``; KL, reverse
KL and Jeffreys are ``(1, 0)``, ``(0, 1)`` and ``(1, 1)``) the weighted objectives depend on
the experts only through five ``alpha``-weighted moments, computed once per query in
``O(N)`` (:func:`weighted_moments`):

    W = sum_n w_n                      m  = sum_n w_n mu_n
    S = sum_n w_n (Sigma_n + mu_n mu_n^T)
    P = sum_n w_n P_n                  p  = sum_n w_n P_n mu_n       (P_n = Sigma_n^{-1})

With the spread ``M(mu) = sum_n w_n (Sigma_n + (mu - mu_n)(mu - mu_n)^T)
= S - mu m^T - m mu^T + W mu mu^T`` the two block objectives are (eqs. 7.1, 7.7 and 6.9)

    mean (6.10):   a sum_n w_n |mu - mu_n|^2_{Sigma^{-1}} + b sum_n w_n |mu - mu_n|^2_{P_n}
    cov  (6.11):   (a - b) W log|Sigma| + a Tr(Sigma^{-1} M(mu)) + b Tr(P Sigma)

Closed-form block minimisers (a decision: Newton's method on these objectives converges to
exactly these points, so we take them directly)
------------------------------------------------------------------------------------------
* The mean objective is quadratic in ``mu`` with Hessian ``2 (a W Sigma^{-1} + b P)``: one
  Newton step from any point is exact, ``mu = (a W Sigma^{-1} + b P)^{-1} (a Sigma^{-1} m + b p)``.
* Setting the covariance gradient ``(a - b) W Sigma^{-1} - a Sigma^{-1} M Sigma^{-1} + b P``
  to zero gives the quadratic matrix equation ``b Sigma P Sigma + (a - b) W Sigma = a M``.
  With ``Sigma = P^{-1/2} X P^{-1/2}`` it becomes ``b X^2 + (a - b) W X = a P^{1/2} M P^{1/2}``,
  so ``X`` shares the eigenvectors of ``N = P^{1/2} M P^{1/2}`` and each eigenvalue ``x`` is the
  positive root of ``b x^2 + (a - b) W x - a nu = 0`` (exactly one root is positive when
  ``a, b, nu > 0``; ``b = 0`` gives ``Sigma = M / W``, eq. 7.5, and ``a = 0`` gives
  ``Sigma = W P^{-1}``, eq. 7.11). This stationary point is the unique minimiser: the
  objective tends to infinity at the boundary of the SPD cone whenever ``M`` and ``P`` are
  positive definite, which the estimator's well-posedness screen guarantees.

Block-coordinate alternation between the two minimisers (as the numerical path does)
gives the same iterates as the per-point Newton iterations of
:func:`spil.imitation.numerical_decoding.minimize_separable`, without building ``Q x N x D x D``
arrays: each alternation costs ``O(Q D^3)`` after the ``O(Q N D^2)`` moments.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from spil._util.linalg import spd_inverse, symmetrize

# a query stops alternating once its iterates move less than this (same rule as the
# numerical path, so both stop after the same alternation)
_CHANGE_TOL = 1e-12


@dataclass(frozen=True)
class WeightedMoments:
    """The ``alpha``-weighted moments of the expert Gaussians, one row per query.

    Attributes
    ----------
    total : ndarray, shape (Q,)
        ``W = sum_n w_n``.
    mean : ndarray, shape (Q, D)
        ``m = sum_n w_n mu_n``.
    second : ndarray, shape (Q, D, D)
        ``S = sum_n w_n (Sigma_n + mu_n mu_n^T)``.
    precision : ndarray, shape (Q, D, D)
        ``P = sum_n w_n Sigma_n^{-1}``.
    precision_mean : ndarray, shape (Q, D)
        ``p = sum_n w_n Sigma_n^{-1} mu_n``.
    """

    total: np.ndarray
    mean: np.ndarray
    second: np.ndarray
    precision: np.ndarray
    precision_mean: np.ndarray

    def spread(self, mu: np.ndarray) -> np.ndarray:
        """``M(mu) = sum_n w_n (Sigma_n + (mu - mu_n)(mu - mu_n)^T)``, shape ``(Q, D, D)``."""
        cross = mu[:, :, None] * self.mean[:, None, :]
        outer = mu[:, :, None] * mu[:, None, :]
        spread = self.second - cross - np.swapaxes(cross, 1, 2)
        return symmetrize(spread + self.total[:, None, None] * outer)


def weighted_moments(
    weights: np.ndarray, means: np.ndarray, covariances: np.ndarray, precisions: np.ndarray
) -> WeightedMoments:
    """The moments of :class:`WeightedMoments` for weights ``(Q, N)`` (signed allowed).

    ``means (N, D)``, ``covariances (N, D, D)`` and ``precisions (N, D, D)`` are the expert
    statistics; each moment is one matrix product over ``N``.
    """
    n, d = means.shape
    q = weights.shape[0]
    second = covariances + means[:, :, None] * means[:, None, :]
    prec_mean = np.einsum("nij,nj->ni", precisions, means)
    return WeightedMoments(
        total=weights.sum(axis=1),
        mean=weights @ means,
        second=symmetrize((weights @ second.reshape(n, d * d)).reshape(q, d, d)),
        precision=symmetrize((weights @ precisions.reshape(n, d * d)).reshape(q, d, d)),
        precision_mean=weights @ prec_mean,
    )


def mean_step(
    kl_weight: float, rkl_weight: float, moments: WeightedMoments, sigma_inv: np.ndarray
) -> np.ndarray:
    """Minimiser of the weighted mean objective (6.10) at fixed ``Sigma^{-1} (Q, D, D)``."""
    a, b = kl_weight, rkl_weight
    hess = a * moments.total[:, None, None] * sigma_inv + b * moments.precision
    rhs = a * np.einsum("qij,qj->qi", sigma_inv, moments.mean) + b * moments.precision_mean
    return np.linalg.solve(symmetrize(hess), rhs[:, :, None])[:, :, 0]


def _positive_root(b: float, c: np.ndarray, a_nu: np.ndarray) -> np.ndarray:
    """The positive root of ``b x^2 + c x - a_nu = 0`` (``a_nu > 0``), free of cancellation."""
    disc = np.sqrt(c * c + 4.0 * b * a_nu)
    with np.errstate(divide="ignore", invalid="ignore"):
        # c >= 0: the textbook form would subtract nearly equal numbers; use the product form
        small = 2.0 * a_nu / (c + disc)
        large = (disc - c) / (2.0 * b) if b > 0 else small
    return np.where(c >= 0, small, large)


def cov_step(
    kl_weight: float, rkl_weight: float, moments: WeightedMoments, mu: np.ndarray
) -> np.ndarray:
    """Minimiser of the weighted covariance objective (6.11) at fixed ``mu (Q, D)``."""
    a, b = kl_weight, rkl_weight
    total = moments.total[:, None]
    if b == 0:
        return moments.spread(mu) / total[:, :, None]
    if a == 0:
        return total[:, :, None] * spd_inverse(moments.precision)
    pw, pv = np.linalg.eigh(moments.precision)
    sqrt_p = (pv * np.sqrt(pw)[:, None, :]) @ np.swapaxes(pv, 1, 2)
    isqrt_p = (pv / np.sqrt(pw)[:, None, :]) @ np.swapaxes(pv, 1, 2)
    nu, v = np.linalg.eigh(symmetrize(sqrt_p @ moments.spread(mu) @ sqrt_p))
    x = _positive_root(b, (a - b) * total, a * nu)
    half = isqrt_p @ v
    return symmetrize((half * x[:, None, :]) @ np.swapaxes(half, 1, 2))


def decode_from_moments(
    kl_weight: float,
    rkl_weight: float,
    moments: WeightedMoments,
    mu0: np.ndarray,
    sigma0: np.ndarray,
    n_alternations: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Alternate the mean and covariance block minimisers from ``(mu0 (Q, D), sigma0 (Q, D, D))``.

    Each query alternates until its own iterates move less than ``1e-12`` or
    ``n_alternations`` is reached, so its result does not depend on the rest of the batch.
    Returns ``(means (Q, D), covariances (Q, D, D))``.
    """
    sig = np.array(sigma0, dtype=float)
    mu = np.array(mu0, dtype=float)
    rows = np.arange(sig.shape[0])
    for _ in range(n_alternations):
        sub = _rows(moments, rows)
        mu_new = mean_step(kl_weight, rkl_weight, sub, spd_inverse(sig[rows]))
        sig_new = cov_step(kl_weight, rkl_weight, sub, mu_new)
        change = np.maximum(
            np.abs(mu_new - mu[rows]).max(axis=1), np.abs(sig_new - sig[rows]).max(axis=(1, 2))
        )
        mu[rows], sig[rows] = mu_new, sig_new
        rows = rows[change >= _CHANGE_TOL]
        if rows.size == 0:
            break
    return mu, sig


def _rows(moments: WeightedMoments, rows: np.ndarray) -> WeightedMoments:
    return WeightedMoments(*(getattr(moments, f.name)[rows] for f in fields(WeightedMoments)))
