"""KL divergence from a Gaussian mixture to a Gaussian by the variational approximation.

The sequencing cost of chapter 10 compares, at every time step, the joint-space
reference mixture ``f = sum_k pi_k N(mu_k, Sigma_k)`` (eq. 10.5) with the
Gaussian ``g = N(mu^C, Sigma^C)`` that inverse kinematics propagates (eq. 10.4).
``KL(f || g)`` has no closed form; eq. (10.8) (Hershey & Olsen 2007) replaces it by::

    D_var(f || g) = sum_k pi_k log( sum_k' pi_k' exp(-KL(f_k || f_k')) / exp(-KL(f_k || g)) )
                  = S(f) + sum_k pi_k KL(f_k || g),
    S(f)          = sum_k pi_k log sum_k' pi_k' exp(-KL(f_k || f_k')),

with Gaussian-to-Gaussian divergences in closed form (eq. 10.15). ``S(f)`` does not depend
on ``g``, so a rollout that changes only ``g`` can compute it once (:func:`mixture_self_term`).

Properties (all tested):

* exact when the mixture has one component (``S = 0``);
* ``S(f)`` is the lower bound (10.10)-(10.12) on ``E_f[log f]`` plus the mixture entropy
  terms, while ``E_f[log g]`` (10.14) is exact, so ``D_var(f || g) <= KL(f || g)``: the
  approximation never overestimates the true divergence. It can in principle be negative;
  for the mixtures of the sequencing task it is not;
* invariant to the order of the components; components with ``pi_k = 0`` drop out
  (log-sum-exp with zero weights, no ``log 0``).

References
----------
J. R. Hershey, P. A. Olsen, "Approximating the Kullback Leibler divergence between Gaussian
mixture models", ICASSP 2007. J.-L. Durrieu, J.-P. Thiran, F. Kelly, "Lower and upper bounds
for approximation of the Kullback-Leibler divergence between Gaussian mixture models",
ICASSP 2012.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import logsumexp

from spil._util.checks import as_float_array

__all__ = [
    "gaussian_entropy",
    "gaussian_kl",
    "kl_gmm_gaussian",
    "kl_objective",
    "mixture_self_term",
]

_LOG_2PI_E = float(np.log(2.0 * np.pi) + 1.0)


_SYMMETRY_RTOL = 1e-8  # allowed |A - A^T|, relative to max |A| of each matrix


def _check_symmetric(cov: np.ndarray, name: str) -> None:
    """Raise ``ValueError`` unless every matrix of ``cov`` (..., D, D) is symmetric.

    ``numpy.linalg.cholesky`` reads one triangle only, so it accepts asymmetric input.
    """
    if cov.size == 0:
        return
    asym = np.abs(cov - np.swapaxes(cov, -1, -2)).max(axis=(-2, -1))
    scale = np.abs(cov).max(axis=(-2, -1))
    bad = asym > _SYMMETRY_RTOL * scale
    if np.any(bad):
        worst = float(np.max(np.divide(asym, scale, out=np.zeros_like(asym), where=bad)))
        raise ValueError(
            f"{name} must be symmetric (|A - A^T| <= {_SYMMETRY_RTOL:g} max|A|), "
            f"got a relative asymmetry of {worst:.3g}"
        )


def _cholesky(cov: np.ndarray, name: str) -> np.ndarray:
    _check_symmetric(cov, name)
    try:
        return np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        raise ValueError(f"{name} must be symmetric positive definite") from None


def _half_logdet(chol: np.ndarray) -> np.ndarray:
    return np.sum(np.log(np.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)


def _kl_from_factors(mean_p, chol_p, mean_q, chol_q) -> np.ndarray:
    """KL(N(mean_p, L_p L_p^T) || N(mean_q, L_q L_q^T)) for broadcastable batches (eq. 10.15)."""
    d = mean_p.shape[-1]
    # tr(Sigma_q^{-1} Sigma_p) = ||L_q^{-1} L_p||_F^2; the Mahalanobis term is ||L_q^{-1} dmu||^2.
    m = np.linalg.solve(chol_q, chol_p)
    z = np.linalg.solve(chol_q, (mean_q - mean_p)[..., None])[..., 0]
    trace = np.sum(m * m, axis=(-2, -1))
    maha = np.sum(z * z, axis=-1)
    logdet_ratio = 2.0 * (_half_logdet(chol_q) - _half_logdet(chol_p))
    return 0.5 * (trace + maha + logdet_ratio - d)


def gaussian_kl(
    mean_p: ArrayLike, cov_p: ArrayLike, mean_q: ArrayLike, cov_q: ArrayLike
) -> np.ndarray:
    """Closed-form ``KL(N(mean_p, cov_p) || N(mean_q, cov_q))`` (eq. 10.15), batched.

    Parameters
    ----------
    mean_p, mean_q : array_like, shape (..., D)
    cov_p, cov_q : array_like, shape (..., D, D)
        Symmetric positive definite; leading dimensions broadcast against each other.

    Returns
    -------
    ndarray, shape (...)
    """
    mean_p = as_float_array(mean_p, "mean_p", ndim=range(1, 8))
    d = mean_p.shape[-1]
    mean_q = as_float_array(mean_q, "mean_q", ndim=range(1, 8))
    cov_p = as_float_array(cov_p, "cov_p", ndim=range(2, 9))
    cov_q = as_float_array(cov_q, "cov_q", ndim=range(2, 9))
    for name, arr, tail in (
        ("mean_q", mean_q, (d,)),
        ("cov_p", cov_p, (d, d)),
        ("cov_q", cov_q, (d, d)),
    ):
        if arr.shape[-len(tail) :] != tail:
            raise ValueError(f"{name} must end with shape {tail}, got {arr.shape}")
    return _kl_from_factors(mean_p, _cholesky(cov_p, "cov_p"), mean_q, _cholesky(cov_q, "cov_q"))


def gaussian_entropy(cov: ArrayLike) -> np.ndarray:
    """Differential entropy ``1/2 log |2 pi e Sigma|`` (eq. 10.13) of covariances (..., D, D)."""
    cov = as_float_array(cov, "cov", ndim=range(2, 9))
    d = cov.shape[-1]
    return 0.5 * d * _LOG_2PI_E + _half_logdet(_cholesky(cov, "cov"))


def check_mixture(
    weights: ArrayLike, means: ArrayLike, covariances: ArrayLike, *, sum_tol: float | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Time-varying mixture arrays ``weights (T, K)``, ``means (T, K, D)``, ``covariances
    (T, K, D, D)`` (eq. 10.5) as float arrays, each error naming the array.

    The weights must be non-negative and, with ``sum_tol``, sum to one within it at every
    time step; with ``sum_tol=None`` (activations, eq. 10.1) every row needs a positive
    entry instead. The covariances are not factorised here.
    """
    mu = as_float_array(means, "means", ndim=3)
    t, k, d = mu.shape
    w = as_float_array(weights, "weights", shape=(t, k))
    cov = as_float_array(covariances, "covariances", shape=(t, k, d, d))
    if np.any(w < 0):
        raise ValueError("weights must be non-negative")
    total = w.sum(axis=1)
    if sum_tol is None and np.any(total <= 0):
        raise ValueError("every row of weights needs at least one positive activation")
    if sum_tol is not None and np.any(np.abs(total - 1.0) > sum_tol):
        raise ValueError("weights must sum to 1 over the components at every time step")
    return w, mu, cov


def _check_mixture(weights, means, covariances):
    weights, means, covariances = check_mixture(weights, means, covariances, sum_tol=1e-6)
    return weights / weights.sum(axis=1)[:, None], means, covariances


def _self_term_from_factors(weights, means, chols) -> np.ndarray:
    # pairwise[t, k, k'] = KL(f_k || f_k')
    pairwise = _kl_from_factors(
        means[:, :, None, :], chols[:, :, None], means[:, None, :, :], chols[:, None]
    )
    inner = logsumexp(-pairwise, b=weights[:, None, :], axis=2)  # (T, K)
    # Components with zero weight contribute nothing (and their inner value is irrelevant).
    return np.sum(np.where(weights > 0, weights * inner, 0.0), axis=1)


def mixture_self_term(weights: ArrayLike, means: ArrayLike, covariances: ArrayLike) -> np.ndarray:
    """``S_t = sum_k pi_k log sum_k' pi_k' exp(-KL(f_k || f_k'))``, the ``g``-free part of (10.8).

    Parameters
    ----------
    weights : array_like, shape (T, K)
        Mixing weights ``pi_k(t)`` (non-negative, summing to 1 per row).
    means : array_like, shape (T, K, D)
    covariances : array_like, shape (T, K, D, D)

    Returns
    -------
    ndarray, shape (T,)
        Always ``<= 0``.
    """
    weights, means, covariances = _check_mixture(weights, means, covariances)
    return _self_term_from_factors(weights, means, _cholesky(covariances, "covariances"))


def kl_gmm_gaussian(
    weights: ArrayLike,
    means: ArrayLike,
    covariances: ArrayLike,
    mean: ArrayLike,
    covariance: ArrayLike,
    *,
    self_term: ArrayLike | None = None,
) -> np.ndarray:
    """Variational approximation of ``KL(sum_k pi_k N(mu_k, Sigma_k) || N(mu, Sigma))``, eq. (10.8).

    Vectorised over time steps.

    Parameters
    ----------
    weights : array_like, shape (T, K)
        Mixing weights ``pi_k(t)`` (non-negative, summing to 1 per row).
    means : array_like, shape (T, K, D)
        Component means ``mu_k(t)``.
    covariances : array_like, shape (T, K, D, D)
        Component covariances ``Sigma_k(t)`` (SPD).
    mean : array_like, shape (T, D)
        Mean of the Gaussian ``mu(t)``.
    covariance : array_like, shape (T, D, D)
        Covariance of the Gaussian ``Sigma(t)`` (SPD).
    self_term : array_like, shape (T,), optional
        :func:`mixture_self_term` of the same mixture, if already computed.

    Returns
    -------
    ndarray, shape (T,)
        ``D_var`` per time step; a lower bound on the true divergence.
    """
    weights, means, covariances = _check_mixture(weights, means, covariances)
    t, _, d = means.shape
    mean = as_float_array(mean, "mean", shape=(t, d))
    covariance = as_float_array(covariance, "covariance", shape=(t, d, d))
    chols = _cholesky(covariances, "covariances")
    chol_g = _cholesky(covariance, "covariance")
    if self_term is None:
        self_term = _self_term_from_factors(weights, means, chols)
    else:
        self_term = as_float_array(self_term, "self_term", shape=(t,))
    cross = _kl_from_factors(means, chols, mean[:, None, :], chol_g[:, None])  # (T, K)
    return self_term + np.sum(weights * cross, axis=1)


def kl_objective(
    weights: ArrayLike,
    means: ArrayLike,
    covariances: ArrayLike,
    mean: ArrayLike,
    covariance: ArrayLike,
    *,
    self_term: ArrayLike | None = None,
) -> float:
    """``J_KL = sum_t D_var(p(q_t^J) || p(q_t^C))``, eq. (10.6) with (10.8); same arguments as
    :func:`kl_gmm_gaussian`."""
    return float(
        np.sum(kl_gmm_gaussian(weights, means, covariances, mean, covariance, self_term=self_term))
    )
