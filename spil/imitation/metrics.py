"""Imitation-fidelity metrics of thesis 9.1.1 (Table 9.1).

``C_m``   = sqrt( sum_n ||mu_hat(x_n) - mu_n||^2 )
``C_cov`` = sqrt( sum_n ||log(Sigma_n^{-1/2} Sigma_hat(x_n) Sigma_n^{-1/2})||_F^2 ),

the latter being the affine-invariant (geodesic) distance on SPD matrices, summed in
quadrature over the trajectory. (The thesis calls ``C_m`` an RMSE but defines it without
the ``1/N``; we follow the definition.)
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array
from spil._util.linalg import batched_cholesky, symmetrize

# Relative asymmetry ``max |M - M^T| / max |M|`` accepted in covariance inputs.
SYMMETRY_RTOL = 1e-10


def mean_error(predicted_means: ArrayLike, reference_means: ArrayLike) -> float:
    """``C_m`` between predicted ``(N, D)`` and reference ``(N, D)`` means."""
    ref = as_float_array(reference_means, "reference_means", ndim=2)
    pred = as_float_array(predicted_means, "predicted_means", shape=ref.shape)
    diff = pred - ref
    if not np.isfinite(diff).all():
        raise FloatingPointError("predicted_means - reference_means overflows float64")
    # scaled sum of squares: data near 1e300 would overflow when squared
    top = float(np.abs(diff).max(initial=0.0))
    if top == 0.0:
        return 0.0
    value = top * float(np.sqrt(np.sum((diff / top) ** 2)))
    if not np.isfinite(value):
        raise FloatingPointError("C_m overflows float64")
    return value


def _check_symmetric(m: np.ndarray, name: str) -> None:
    """Raise unless every matrix of ``m (N, D, D)`` is symmetric to ``SYMMETRY_RTOL`` of its
    largest entry (a non-symmetric "covariance" is an upstream bug, not rounding)."""
    if m.shape[-1] != m.shape[-2]:
        raise ValueError(f"{name} must have shape (N, D, D), got {m.shape}")
    scale = np.abs(m).max(axis=(-2, -1), initial=0.0)
    asym = np.abs(m - np.swapaxes(m, -1, -2)).max(axis=(-2, -1), initial=0.0)
    bad = np.flatnonzero(asym > SYMMETRY_RTOL * scale)
    if bad.size:
        n = int(bad[0])
        raise ValueError(
            f"{name} must contain symmetric matrices, but {name}[{n}] has "
            f"max |M - M^T| = {asym[n]:.3g} (relative {asym[n] / scale[n]:.3g} > {SYMMETRY_RTOL:g})"
        )


def spd_distances(a: ArrayLike, b: ArrayLike) -> np.ndarray:
    """Affine-invariant distances ``||log(B^{-1/2} A B^{-1/2})||_F`` for batches ``(N, D, D)``.

    Computed from the eigenvalues of ``L^{-1} A L^{-T}`` with ``B = L L^T`` (the same
    spectrum as ``B^{-1/2} A B^{-1/2}``).

    Raises
    ------
    ValueError
        If the shapes differ or are not ``(N, D, D)``, or if a matrix of ``a`` or ``b`` is
        not symmetric to a relative ``SYMMETRY_RTOL`` (rounding-level asymmetry is accepted
        and symmetrised away) or not positive definite.
    """
    return _spd_distances(a, b, "a", "b")


def _spd_distances(a, b, name_a: str, name_b: str) -> np.ndarray:
    b = as_float_array(b, name_b, ndim=3)
    a = as_float_array(a, name_a, shape=b.shape)
    _check_symmetric(b, name_b)
    _check_symmetric(a, name_a)
    # each matrix divided by its largest entry: the generalised eigenvalues of a 1e300 and a
    # 1e-300 covariance (ratio 1e600) are then formed as log-ratio + log of O(1) numbers
    sa = np.abs(a).max(axis=(-2, -1), initial=0.0)
    sb = np.abs(b).max(axis=(-2, -1), initial=0.0)
    if np.any(sa == 0) or np.any(sb == 0):
        raise ValueError(f"{name_a} and {name_b} must contain positive definite matrices")
    a, b = a / sa[:, None, None], b / sb[:, None, None]
    try:
        chol = batched_cholesky(b)
    except ValueError:
        raise ValueError(f"{name_b} must contain positive definite matrices") from None
    x = np.linalg.solve(chol, a)  # L^{-1} A
    m = np.linalg.solve(chol, np.swapaxes(x, 1, 2))  # L^{-1} A^T L^{-T}, A symmetric
    w = np.linalg.eigvalsh(symmetrize(m))
    if np.any(w <= 0) or not np.all(np.isfinite(w)):
        raise ValueError(f"{name_a} must contain positive definite matrices")
    logw = np.log(w) + (np.log(sa) - np.log(sb))[:, None]
    return np.sqrt(np.sum(logw**2, axis=-1))


def covariance_error(predicted_covariances: ArrayLike, reference_covariances: ArrayLike) -> float:
    """``C_cov`` between predicted and reference covariances ``(N, D, D)``.

    Both must hold symmetric positive definite matrices; see :func:`spd_distances`.
    """
    names = ("predicted_covariances", "reference_covariances")
    dist = _spd_distances(predicted_covariances, reference_covariances, *names)
    return float(np.sqrt(np.sum(dist**2)))


def mahalanobis_to_mixture(
    q: ArrayLike, weights: ArrayLike, means: ArrayLike, covariances: ArrayLike
) -> np.ndarray:
    """Activation-weighted Mahalanobis distance of a trajectory to a time-varying mixture.

    ``d_t = sum_k pi_k(t) sqrt((q_t - mu_k(t))^T Sigma_k(t)^{-1} (q_t - mu_k(t)))`` per step,
    the distance of a joint trajectory to the joint-space mixture of thesis eq. (10.5)
    (``p(q(t)) = sum_k pi_k(t) N(mu_k(t), Sigma_k(t))``). Each term is a triangular solve
    with the Cholesky factor of ``Sigma_k(t)`` (no inverse formed); vectorised over time.

    Parameters
    ----------
    q : array_like, shape (T, d)
        The trajectory.
    weights : array_like, shape (T, K)
        Activations ``pi_k(t)`` (not renormalised; rows of a mixture sum to one).
    means : array_like, shape (T, K, d)
    covariances : array_like, shape (T, K, d, d)
        Symmetric positive definite.

    Returns
    -------
    numpy.ndarray, shape (T,)

    Raises
    ------
    ValueError
        On mismatched shapes, non-finite entries or a covariance that is not SPD.
    """
    q = as_float_array(q, "q", ndim=2)
    n_steps, dim = q.shape
    weights = as_float_array(weights, "weights", shape=(n_steps, None))
    n_comp = weights.shape[1]
    means = as_float_array(means, "means", shape=(n_steps, n_comp, dim))
    covs = as_float_array(covariances, "covariances", shape=(n_steps, n_comp, dim, dim))
    # (T K, d, d): an asymmetric matrix is reported by its flat index t K + k
    _check_symmetric(covs.reshape(-1, dim, dim), "covariances")
    try:
        chol = batched_cholesky(covs)
    except ValueError:
        raise ValueError("covariances must be symmetric positive definite") from None
    diff = q[:, None, :] - means  # (T, K, d)
    z = np.linalg.solve(chol, diff[..., None])[..., 0]  # L^{-1} (q - mu), triangular L
    return np.sum(weights * np.sqrt(np.sum(z**2, axis=-1)), axis=1)


def iqr_summary(values: ArrayLike, axis: int | None = None) -> dict:
    """Median and interquartile range of ``values``, the aggregate of repeated runs (seeds).

    Quartiles by numpy's default (linear) interpolation. With ``axis=None`` the result holds
    floats: ``{"median", "iqr": [q25, q75], "n"}``; with an ``axis``, lists over the other
    axis (``n`` the length of ``axis``). Empty input gives ``None`` entries and ``n = 0``
    (a budget no seed reached). Pure: no I/O, no state.

    Raises
    ------
    ValueError
        If ``values`` holds NaN or inf (a crashed run must be dropped, not averaged in).
    """
    arr = as_float_array(values, "values")
    if arr.size == 0:
        return {"median": None, "iqr": [None, None], "n": 0}
    if axis is None:
        q25, q75 = np.percentile(arr, [25, 75])
        median = float(np.median(arr))
        return {"median": median, "iqr": [float(q25), float(q75)], "n": int(arr.size)}
    q25, q75 = np.percentile(arr, [25, 75], axis=axis)
    return {
        "median": np.median(arr, axis=axis).tolist(),
        "iqr": [q25.tolist(), q75.tolist()],
        "n": int(arr.shape[axis]),
    }
