"""Kernels on Euclidean inputs (thesis ch. 3 and 9.1.1).

The structured-prediction estimator uses the Gaussian (RBF) kernel
``k(x, x') = exp(-kappa * ||x - x'||^2)`` with ``kappa = 6`` by default (thesis 9.1.1).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from spil.imitation._checks import as_float_array, check_magnitude, check_positive

DEFAULT_KAPPA = 6.0


def as_inputs(x: ArrayLike, name: str = "inputs", dim: int | None = None) -> np.ndarray:
    """Validate kernel inputs: ``(N,)`` or ``(N, D_in)`` -> ``(N, D_in)`` float64."""
    arr = check_magnitude(as_float_array(x, name, ndim=(0, 1, 2)), name)
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    elif arr.ndim == 1:
        arr = arr[:, None] if dim in (None, 1) else arr[None, :]
    if dim is not None and arr.shape[1] != dim:
        raise ValueError(f"{name} must have shape (Q, {dim}), got {arr.shape}")
    return arr


def squared_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pairwise squared distances ``(n, m)`` between the rows of ``a (n, d)`` and ``b (m, d)``.

    Low input dimensions (time, phase) use exact differences, which keep full relative
    precision near zero distance; higher ones use the Gram expansion (clipped at zero).
    """
    if a.shape[1] <= 3:
        out = None
        for j in range(a.shape[1]):
            diff = a[:, j, None] - b[None, :, j]
            diff *= diff
            if out is None:
                out = diff
            else:
                out += diff
        return np.zeros((a.shape[0], b.shape[0])) if out is None else out
    sq = np.einsum("ij,ij->i", a, a)[:, None] + np.einsum("ij,ij->i", b, b)[None, :]
    return np.maximum(sq - 2.0 * (a @ b.T), 0.0)


def rbf_kernel(a: ArrayLike, b: ArrayLike, kappa: float = DEFAULT_KAPPA) -> np.ndarray:
    """Gaussian kernel matrix ``exp(-kappa ||a_i - b_j||^2)``, shape ``(n, m)``."""
    kappa = check_positive(kappa, "kappa")
    a = as_inputs(a, "a")
    b = as_inputs(b, "b", dim=a.shape[1])
    return np.exp(-kappa * squared_distances(a, b))


def rbf_kernel_rescaled(
    a: np.ndarray, b: np.ndarray, kappa: float
) -> tuple[np.ndarray, np.ndarray]:
    """Row-rescaled Gaussian kernel that cannot underflow.

    Returns ``(k_tilde, log_scale)`` with ``k(a_i, b_j) = k_tilde[i, j] * exp(-log_scale[i])``
    and ``max_j k_tilde[i, j] = 1``. Far from the data the plain kernel underflows to
    zero for every ``j`` and any ratio of kernel sums becomes 0/0; ratios of row-rescaled
    sums are unaffected by the positive per-row factor.
    """
    d2 = squared_distances(a, b)
    d2_min = d2.min(axis=1)
    # in place: -kappa * (d2 - d2_min), then exp
    d2 -= d2_min[:, None]
    d2 *= -kappa
    return np.exp(d2, out=d2), kappa * d2_min
