"""Small batched linear-algebra helpers for symmetric positive definite matrices.

All functions take batches with the batch dimension first, ``(..., D, D)``.
Solves go through Cholesky factors; nothing here forms an explicit inverse
to solve a system.
"""

from __future__ import annotations

import numpy as np


def symmetrize(a: np.ndarray) -> np.ndarray:
    """Return ``(A + A^T) / 2`` over the last two axes."""
    return 0.5 * (a + np.swapaxes(a, -1, -2))


def is_spd(a: np.ndarray) -> bool:
    """True if every matrix of the batch ``(..., D, D)`` is symmetric positive definite."""
    a = np.asarray(a, dtype=float)
    if a.ndim < 2 or a.shape[-1] != a.shape[-2] or not np.all(np.isfinite(a)):
        return False
    scale = np.max(np.abs(a)) if a.size else 1.0
    # np.allclose(a, a^T, rtol=1e-10, atol=1e-12 scale) written out: the same test (the
    # values are finite here) without allclose's overhead, which dominates for small batches
    at = np.swapaxes(a, -1, -2)
    if not np.all(np.abs(a - at) <= 1e-12 * max(scale, 1e-300) + 1e-10 * np.abs(at)):
        return False
    try:
        np.linalg.cholesky(a)
    except np.linalg.LinAlgError:
        return False
    return True


def batched_cholesky(a: np.ndarray) -> np.ndarray:
    """Lower Cholesky factors of a batch ``(..., D, D)``; raises ``ValueError`` if not SPD."""
    try:
        return np.linalg.cholesky(a)
    except np.linalg.LinAlgError:
        raise ValueError("matrix is not symmetric positive definite") from None


def logdet_spd(a: np.ndarray) -> np.ndarray:
    """``log |A|`` of a batch of SPD matrices via Cholesky, shape ``(...)``."""
    chol = batched_cholesky(a)
    return 2.0 * np.sum(np.log(np.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)


def spd_inverse(a: np.ndarray) -> np.ndarray:
    """Inverse of a batch of SPD matrices via Cholesky (for when the matrix itself is needed,
    e.g. a precision in a sum; never to solve a single system)."""
    chol = batched_cholesky(a)
    d = a.shape[-1]
    eye = np.broadcast_to(np.eye(d), a.shape)
    # L^{-1} by triangular solve, then A^{-1} = L^{-T} L^{-1}.
    linv = np.linalg.solve(chol, eye)
    return symmetrize(np.swapaxes(linv, -1, -2) @ linv)


def floor_eigenvalues(a: np.ndarray, floor: np.ndarray | float) -> np.ndarray:
    """Project symmetric matrices onto ``{S : lambda_min(S) >= floor}`` (Frobenius projection).

    ``floor`` broadcasts against the batch shape ``a.shape[:-2]``.
    """
    a = symmetrize(np.asarray(a, dtype=float))
    w, v = np.linalg.eigh(a)
    w = np.maximum(w, np.asarray(floor, dtype=float)[..., None])
    return symmetrize((v * w[..., None, :]) @ np.swapaxes(v, -1, -2))


def spd_logm(a: np.ndarray) -> np.ndarray:
    """Matrix logarithm of SPD matrices by ``eigh``."""
    w, v = np.linalg.eigh(symmetrize(a))
    if np.any(w <= 0):
        raise ValueError("spd_logm needs positive definite matrices")
    return (v * np.log(w)[..., None, :]) @ np.swapaxes(v, -1, -2)


def clip_spectrum(
    a: np.ndarray, lo: float, hi: float = np.inf, rel_floor: float = 1e-12
) -> np.ndarray:
    """Project symmetric matrices onto eigenvalues in ``[max(lo, rel_floor lambda_max), hi]``.

    The relative floor keeps every result positive definite *in floating point*: the
    reassembled ``V diag(w) V^T`` carries rounding of about ``D eps lambda_max`` on each
    eigenvalue, so an eigenvalue below ``~1e-15 lambda_max`` would not pass Cholesky.
    Matrices already inside the interval are returned unchanged (symmetrised).
    """
    a = symmetrize(np.asarray(a, dtype=float))
    w = np.linalg.eigvalsh(a)
    top = np.minimum(w[..., -1:], hi)
    floor = np.maximum(lo, rel_floor * np.maximum(top, 0.0))
    outside = (w[..., 0] < floor[..., 0]) | (w[..., -1] > hi)
    if not outside.any():  # the common case: eigenvalues only, no eigenvectors
        return a
    w, v = np.linalg.eigh(a[outside])
    w = np.clip(w, floor[outside], hi)
    out = a.copy()
    out[outside] = symmetrize((v * w[..., None, :]) @ np.swapaxes(v, -1, -2))
    return out
