"""Multivariate Gaussian log-densities through Cholesky factors (eq. 2.2).

``log N(x | mu, Sigma) = -1/2 (D log 2 pi + log|Sigma| + ||L^{-1}(x - mu)||^2)`` with
``Sigma = L L^T``. The whitened residual ``z = L^{-1}(x - mu)`` is exposed on its own
because Gaussian mixture regression reuses it for the conditional mean (eq. 2.18).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import solve_triangular

from spil._util.checks import as_float_array, check_magnitude

__all__ = ["LOG_2PI", "cholesky_factors", "whiten", "log_density_from_whitened", "log_gaussian"]

LOG_2PI = float(np.log(2.0 * np.pi))


def cholesky_factors(covariances: np.ndarray, name: str = "covariances") -> np.ndarray:
    """Lower Cholesky factors of a stack of covariances ``(K, D, D)``.

    Raises
    ------
    ValueError
        Naming the first component that is not symmetric positive definite.
    """
    cov = np.asarray(covariances, dtype=float)
    try:
        return np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        pass
    for k in range(cov.shape[0]):
        try:
            np.linalg.cholesky(cov[k])
        except np.linalg.LinAlgError:
            raise ValueError(
                f"{name}[{k}] is not symmetric positive definite "
                f"(smallest eigenvalue {np.linalg.eigvalsh(0.5 * (cov[k] + cov[k].T))[0]:.3g})"
            ) from None
    raise ValueError(f"{name} is not symmetric positive definite")  # pragma: no cover


def whiten(x: np.ndarray, means: np.ndarray, chols: np.ndarray) -> np.ndarray:
    """Whitened residuals ``z_k = L_k^{-1} (x - mu_k)`` for every component.

    Parameters
    ----------
    x : ndarray, shape (N, D)
    means : ndarray, shape (K, D)
    chols : ndarray, shape (K, D, D)
        Lower Cholesky factors ``L_k``.

    Returns
    -------
    ndarray, shape (K, N, D)
    """
    out = np.empty((means.shape[0], x.shape[0], x.shape[1]))
    for k in range(means.shape[0]):
        out[k] = solve_triangular(chols[k], (x - means[k]).T, lower=True, check_finite=False).T
    return out


def log_density_from_whitened(z: np.ndarray, chols: np.ndarray) -> np.ndarray:
    """``log N`` from whitened residuals ``z (K, N, D)`` and factors ``(K, D, D)`` -> ``(N, K)``."""
    d = z.shape[-1]
    half_logdet = np.sum(np.log(np.diagonal(chols, axis1=-2, axis2=-1)), axis=-1)  # (K,)
    maha = np.einsum("knd,knd->nk", z, z)
    return -0.5 * (d * LOG_2PI + maha) - half_logdet


def log_gaussian(x: ArrayLike, mean: ArrayLike, covariance: ArrayLike) -> np.ndarray:
    """Log-density of one Gaussian ``N(mean, covariance)`` at the rows of ``x``.

    Parameters
    ----------
    x : array_like, shape (N, D)
    mean : array_like, shape (D,)
    covariance : array_like, shape (D, D)
        Symmetric positive definite.

    Returns
    -------
    ndarray, shape (N,)
    """
    mean = as_float_array(mean, "mean", ndim=1)
    d = mean.shape[0]
    x = as_float_array(x, "x", shape=(None, d))
    check_magnitude(x - mean, "x - mean")  # its square must not overflow
    cov = as_float_array(covariance, "covariance", shape=(d, d))
    chol = cholesky_factors(cov[None], "covariance")
    return log_density_from_whitened(whiten(x, mean[None], chol), chol)[:, 0]
