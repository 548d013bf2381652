"""Forcing-term function approximator of a DMP, Eqs. (11.5)-(11.7).

The forcing term is linear in its weights,

    f(s) = sum_j w_j * Psi_j(s) * s / sum_k Psi_k(s),   Psi_j(s) = exp(-h_j (s - c_j)^2 / 2),

so fitting it to one demonstration is a linear regression.  This module only
knows about the phase ``s``; the goal-amplitude factor ``(g - y0)`` of
Eq. (11.6) is applied by the primitive (:mod:`spil.imitation.dmp.dmp`), which keeps
the function approximator reusable and independent of the dynamics.

Two estimators are provided:

* ``ridge``: global least squares on the normalised features with a small
  Tikhonov term; this is the exact minimiser of the squared forcing error of
  the model (11.5)-(11.6).
* ``lwr``: locally weighted regression of Ijspeert et al. (2013), one
  weighted scalar regression per kernel.  It is cheaper to reason about, but
  only approximates the least-squares solution of the normalised model.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy import linalg

from spil._util.checks import as_float_array, check_int, check_magnitude, check_positive


class NormalizedGaussianBasis:
    """Normalised Gaussian kernels in phase space, Eqs. (11.6)-(11.7).

    Centres are spaced evenly in *time* over the demonstrated movement,
    ``c_j = exp(-alpha_s * j / (p - 1))``, so that every part of the movement gets the
    same number of kernels; widths ``h_j`` are chosen so that neighbouring kernels
    cross at height ``overlap``.

    Parameters
    ----------
    n_basis : int
        Number of kernels ``p`` (>= 1).
    alpha_s : float
        Decay constant of the canonical system the phase comes from.
    overlap : float
        Height in (0, 1) at which two neighbouring kernels intersect.

    Attributes
    ----------
    centers : ndarray, shape (p,)
    widths : ndarray, shape (p,)
        The ``h_j`` of Eq. (11.7).
    """

    def __init__(
        self, n_basis: int = 20, alpha_s: float = 25.0 / 3.0, overlap: float = 0.5
    ) -> None:
        self.n_basis = check_int(n_basis, "n_basis")
        self.alpha_s = check_positive(alpha_s, "alpha_s")
        overlap = check_positive(overlap, "overlap")
        if overlap >= 1:
            raise ValueError(f"overlap must lie in (0, 1), got {overlap!r}")
        self.overlap = overlap
        u = np.linspace(0.0, 1.0, self.n_basis)
        self.centers = np.exp(-self.alpha_s * u)
        if self.n_basis == 1:
            gaps = np.ones(1)
        else:
            gaps = np.abs(np.diff(self.centers))
            gaps = np.append(gaps, gaps[-1])
        self.widths = -2.0 * np.log(overlap) / gaps**2

    def kernels(self, s: ArrayLike) -> np.ndarray:
        """Unnormalised kernels ``Psi_j(s)``, Eq. (11.7): ``(T,)`` -> ``(T, p)``."""
        s = as_float_array(s, "s", ndim=1)
        return np.exp(-0.5 * self.widths * (s[:, None] - self.centers) ** 2)

    def features(self, s: ArrayLike) -> np.ndarray:
        """Regressors ``Psi_j(s) s / sum_k Psi_k(s)`` of Eq. (11.6) without the goal factor.

        Parameters
        ----------
        s : array_like, shape (T,)
            Phase values in (0, 1].

        Returns
        -------
        ndarray, shape (T, p)
            Rows sum to ``s``.
        """
        s = as_float_array(s, "s", ndim=1)
        # Normalise in log space: far from every centre the raw kernels underflow
        # together and the plain ratio would be 0/0.
        log_psi = -0.5 * self.widths * (s[:, None] - self.centers) ** 2
        log_psi -= log_psi.max(axis=1, keepdims=True)
        psi = np.exp(log_psi)
        return psi * (s / psi.sum(axis=1))[:, None]

    def __repr__(self) -> str:
        return (
            f"NormalizedGaussianBasis(n_basis={self.n_basis}, alpha_s={self.alpha_s!r}, "
            f"overlap={self.overlap!r})"
        )


def ridge_weights(features: ArrayLike, targets: ArrayLike, reg: float = 1e-10) -> np.ndarray:
    """Least-squares weights of the linear forcing model, ``argmin |A W - F|^2 + reg |W|^2``.

    Parameters
    ----------
    features : array_like, shape (T, p)
        Regressors ``A`` (e.g. :meth:`NormalizedGaussianBasis.features` times the goal factor).
    targets : array_like, shape (T, D)
        Forcing values ``F`` to reproduce, one column per degree of freedom.
    reg : float
        Tikhonov coefficient (>= 0).  The last kernels sit where ``s`` is almost
        zero, so their columns are tiny and a small ``reg`` keeps the normal
        equations positive definite.

    Returns
    -------
    ndarray, shape (D, p)
    """
    A = check_magnitude(as_float_array(features, "features", ndim=2), "features")
    F = as_float_array(targets, "targets", ndim=2)
    if F.shape[0] != A.shape[0]:
        raise ValueError(
            f"targets must have shape (T, D) with T = {A.shape[0]} rows, got {F.shape}"
        )
    reg = check_positive(reg, "reg", allow_zero=True)
    gram = A.T @ A
    gram[np.diag_indices_from(gram)] += reg
    return linalg.solve(gram, A.T @ F, assume_a="pos").T


def lwr_weights(
    kernels: ArrayLike, regressor: ArrayLike, targets: ArrayLike, reg: float = 1e-10
) -> np.ndarray:
    """Locally weighted regression weights (Ijspeert et al., 2013, eq. 2.14).

    For each kernel ``j`` independently,
    ``w_j = sum_t Psi_j(t) x_t F_t / (sum_t Psi_j(t) x_t^2 + reg)``.

    Parameters
    ----------
    kernels : array_like, shape (T, p)
        Unnormalised kernels ``Psi_j``.
    regressor : array_like, shape (T,) or (T, D)
        ``x_t``: the phase times the goal factor (here ``s``).
    targets : array_like, shape (T, D)

    Returns
    -------
    ndarray, shape (D, p)
    """
    psi = as_float_array(kernels, "kernels", ndim=2)
    F = as_float_array(targets, "targets", ndim=2)
    x = as_float_array(regressor, "regressor", ndim=(1, 2))
    if x.ndim == 1:
        x = x[:, None]
    if F.shape[0] != psi.shape[0] or x.shape[0] != psi.shape[0]:
        raise ValueError("kernels, regressor and targets must have the same number of rows T")
    reg = check_positive(reg, "reg", allow_zero=True)
    num = np.einsum("tp,td,td->dp", psi, x, F)
    den = np.einsum("tp,td->dp", psi, np.broadcast_to(x, F.shape) ** 2) + reg
    return num / den
