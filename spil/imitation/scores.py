"""Held-out scores of a predicted trajectory against a demonstration it was not fitted on.

The fidelity metrics of thesis 9.1.1 (:mod:`spil.imitation.metrics`) compare a prediction
with the reference it was fitted to. These compare it with a demonstration ``y (T, D)``
kept out of the fit:

``gaussian_nll``     the negative log-likelihood of ``y_t`` under the predicted per-time
                     Gaussian ``N(mu_t, Sigma_t)``, per time step (nats, full normalising
                     constant): ``0.5 (D log 2 pi + log det Sigma_t + r_t^T Sigma_t^{-1} r_t)``,
                     ``r_t = y_t - mu_t``. A proper score: it is lowest, in expectation, for
                     the true distribution, so it rewards the right mean *and* the right
                     spread.
``rmse``             ``sqrt(mean_t ||y_t - mu_t||^2)`` on the same clock.
``discrete_frechet`` the discrete Frechet distance between two polylines (Eiter and
                     Mannila, 1994): the least, over monotone couplings of their vertices,
                     of the largest coupled distance. With :func:`arc_length_resample`
                     it is free of the paths' timing, so it is fair to autonomous systems.

References
----------
T. Eiter and H. Mannila, "Computing discrete Frechet distance", Technical Report
CD-TR 94/64, Technische Universitat Wien, 1994.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array, check_int

__all__ = ["arc_length_resample", "discrete_frechet", "gaussian_nll", "rmse"]

_LOG_2PI = float(np.log(2.0 * np.pi))


def gaussian_nll(y: ArrayLike, means: ArrayLike, covariances: ArrayLike) -> np.ndarray:
    """Per-step negative log-likelihood ``-log N(y_t; mu_t, Sigma_t)``, shape ``(T,)`` (nats).

    Parameters
    ----------
    y, means : array_like, shape (T, D)
        Observed points and predicted means (same unit, e.g. mm).
    covariances : array_like, shape (T, D, D)
        Predicted covariances, symmetric positive definite (unit squared).

    Returns
    -------
    ndarray, shape (T,)
        ``0.5 (D log 2 pi + log det Sigma_t + r_t^T Sigma_t^{-1} r_t)`` with the full
        constant, so that it equals ``-scipy.stats.multivariate_normal.logpdf``.

    Raises
    ------
    ValueError
        On mismatched shapes, NaN/inf, or a covariance that is not positive definite.
    """
    obs = as_float_array(y, "y", ndim=2)
    mu = as_float_array(means, "means", shape=obs.shape)
    cov = as_float_array(covariances, "covariances", shape=(*obs.shape, obs.shape[1]))
    try:
        chol = np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        raise ValueError("covariances must all be symmetric positive definite") from None
    white = np.linalg.solve(chol, (obs - mu)[..., None])[..., 0]
    logdet = 2.0 * np.sum(np.log(np.diagonal(chol, axis1=1, axis2=2)), axis=1)
    return 0.5 * (obs.shape[1] * _LOG_2PI + logdet + np.sum(white**2, axis=1))


def rmse(y: ArrayLike, means: ArrayLike) -> float:
    """``sqrt(mean_t ||y_t - mu_t||^2)`` for ``y, means (T, D)`` (the unit of ``y``)."""
    obs = as_float_array(y, "y", ndim=2)
    mu = as_float_array(means, "means", shape=obs.shape)
    return float(np.sqrt(np.mean(np.sum((obs - mu) ** 2, axis=1))))


def arc_length_resample(path: ArrayLike, n_points: int) -> np.ndarray:
    """``n_points`` points equally spaced in arc length along the polyline ``path (T, D)``.

    The first and last vertices are kept; a path of zero length returns its first point
    repeated. Timing is discarded: a path traversed slowly or fast gives the same points.
    """
    p = as_float_array(path, "path", ndim=2)
    n = check_int(n_points, "n_points", minimum=2)
    if p.shape[0] < 2:
        raise ValueError(f"path must have at least 2 points, got shape {p.shape}")
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] == 0.0:
        return np.repeat(p[:1], n, axis=0)
    keep = np.concatenate([[True], seg > 0])  # repeated vertices would stall np.interp
    target = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(target, s[keep], p[keep, j]) for j in range(p.shape[1])])


def discrete_frechet(a: ArrayLike, b: ArrayLike) -> float:
    """Discrete Frechet distance between polylines ``a (n, D)`` and ``b (m, D)``.

    The dynamic programme ``c(i, j) = max(d(i, j), min(c(i-1, j), c(i, j-1), c(i-1, j-1)))``
    (Eiter and Mannila) evaluated one anti-diagonal ``i + j = k`` at a time: every cell of a
    diagonal depends only on the two diagonals before it, so each is one vectorised step
    (``n + m - 1`` steps, ``O(n m)`` work).
    """
    p = as_float_array(a, "a", ndim=2)
    q = as_float_array(b, "b", shape=(None, p.shape[1]))
    n, m = p.shape[0], q.shape[0]
    if n < 1 or m < 1:
        raise ValueError("a and b must hold at least one point each")
    dist = np.sqrt(np.sum((p[:, None, :] - q[None, :, :]) ** 2, axis=2))
    # c[i + 1, j + 1] holds cell (i, j); the border is +inf except c[0, 0], which lets
    # cell (0, 0) take d(0, 0)
    c = np.full((n + 1, m + 1), np.inf)
    c[0, 0] = 0.0
    for k in range(n + m - 1):
        i = np.arange(max(0, k - m + 1), min(k, n - 1) + 1)
        j = k - i
        prev = np.minimum(np.minimum(c[i, j + 1], c[i + 1, j]), c[i, j])
        c[i + 1, j + 1] = np.maximum(dist[i, j], prev)
    return float(c[n, m])
