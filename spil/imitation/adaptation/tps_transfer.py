"""Probabilistic trajectory transfer by covariance-weighted thin-plate-spline registration (ch. 12).

A warp ``f : R^D -> R^D`` is fitted so that the landmark points ``x_i`` of a probabilistic
trajectory move onto new positions ``y_i``, with each landmark's residual weighted by its
inverse covariance (eq. 12.1),

    E(f) = sum_i (y_i - f(x_i))^T Sigma_i^{-1} (y_i - f(x_i)) + lambda J(f),

and then applied to the whole trajectory: means are warped, covariances are pushed through the
Jacobian of the warp, ``Sigma' = J_f(mu) Sigma J_f(mu)^T``.

Derivation (replaces the garbled closed form 12.4-12.7)
-------------------------------------------------------
By the representer theorem the minimiser is ``f(x) = sum_j phi(||x - x_j||) c_j + A^T [x; 1]``
with ``c_j in R^D`` and the side condition ``P^T C = 0`` (``P = [X 1]``, shape ``(P, D+1)``), and
``J(f) = tr(C^T G C)`` with ``G_ij = phi(||x_i - x_j||)``. ``J`` is the thin-plate seminorm
(12.2) up to a positive constant that depends only on ``D``; ``lambda`` is defined on
``tr(C^T G C)``, which is the convention of :class:`scipy.interpolate.RBFInterpolator`'s
``smoothing``. Stack ``c = vec(C)`` and ``a = vec(A)`` row-major and write
``G_k = G (x) I_D``, ``P_k = P (x) I_D``, ``S = blockdiag(Sigma_i)``, ``Q = S^{-1}``. Setting the
gradient of ``E`` w.r.t. ``c`` to zero gives ``G_k [Q (y - G_k c - P_k a) - lambda c] = 0``,
satisfied by ``Q r = lambda c`` (``r`` the residuals); the gradient w.r.t. ``a`` gives
``P_k^T Q r = 0``, which is then the side condition itself. Hence the KKT system

    [[G_k + lambda S, P_k], [P_k^T, 0]] [c; a] = [y; 0],

i.e. the isotropic smoothing ``lambda I`` of an ordinary smoothing spline becomes
``lambda Sigma_i`` per landmark, and the residual of landmark ``i`` is ``r_i = lambda Sigma_i c_i``:
high-variance landmarks are allowed to deviate more, and every landmark is interpolated as
``lambda -> 0``. With ``Sigma_i = I`` this is exactly ``RBFInterpolator(smoothing=lambda)``, and
with ``Sigma_i = s_i I`` it is ``smoothing = lambda * s_i``. The problem is convex (``G`` is
conditionally positive definite on the null space of ``P_k^T``), so this stationary point is
the minimiser. We solve it as the thesis intended, by separating the affine and the non-affine
parts with a QR decomposition ``P_k = [Q_1 Q_2] [R; 0]``: ``c = Q_2 gamma`` with
``(Q_2^T (G_k + lambda S) Q_2) gamma = Q_2^T y`` (a positive definite system, Cholesky), then
``R a = Q_1^T (y - (G_k + lambda S) c)``. Unlike 12.4, full (non-diagonal) covariances are
handled.

Kernels. The thesis's ``g_j = ||.||^2`` is not a thin-plate kernel (a quadratic in ``x`` lies
in the span of the polynomial part and warps nothing). The kernel that minimises the
second-order energy (12.2) is ``r^2 log r`` in 2-D and ``-r`` in 3-D (in 1-D: ``r^3``, the
natural cubic spline); ``kernel="auto"`` picks it from the dimension.

References
----------
G. Wahba, "Spline Models for Observational Data", SIAM, 1990.
J. Schulman et al., "Learning from demonstrations through the use of non-rigid registration",
Robotics Research, 2016.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array, check_choice, check_positive
from spil._util.linalg import floor_eigenvalues, is_spd, symmetrize
from spil.imitation.base import BaseEstimator, check_is_fitted
from spil.imitation.reference import ReferenceTrajectory

__all__ = ["ProbabilisticThinPlateSpline", "transfer_reference", "KERNELS"]

KERNELS = ("auto", "thin_plate_spline", "linear", "cubic")

# The kernel that minimises the integrated squared second derivatives (12.2) in R^D.
_THIN_PLATE_KERNEL = {1: "cubic", 2: "thin_plate_spline", 3: "linear"}

# Relative floor on the eigenvalues of pushed-forward covariances: a warp that folds
# (det J = 0) would otherwise return a singular covariance.
_EIGEN_FLOOR = 1e-12


def _radial(name: str, r: np.ndarray) -> np.ndarray:
    if name == "thin_plate_spline":
        with np.errstate(divide="ignore", invalid="ignore"):
            out = r * r * np.log(r)
        return np.where(r > 0, out, 0.0)
    if name == "linear":
        return -r
    return r**3


def _radial_derivative_over_r(name: str, r: np.ndarray) -> np.ndarray:
    """``phi'(r) / r``, which multiplies ``x - x_j`` in the gradient of ``phi(||x - x_j||)``.

    At ``r = 0`` the gradient term is zero for ``r^2 log r`` and ``r^3`` (``(x - x_j) -> 0``
    faster than the factor blows up). For ``-r`` the warp has a cone at each landmark and no
    derivative there; we use zero, the symmetric (central) derivative along every line
    through the landmark.
    """
    positive = r > 0
    safe = np.where(positive, r, 1.0)
    if name == "thin_plate_spline":
        out = 2.0 * np.log(safe) + 1.0
    elif name == "linear":
        out = -1.0 / safe
    else:
        out = 3.0 * r
    return np.where(positive, out, 0.0)


def _pairwise(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    diff = a[:, None, :] - b[None, :, :]
    return diff, np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))


class ProbabilisticThinPlateSpline(BaseEstimator):
    """Thin-plate-spline warp fitted with per-landmark covariance weighting (eqs. 12.1-12.3).

    Parameters
    ----------
    smoothing : float, default 0.0
        ``lambda >= 0`` of eq. (12.1), defined on the seminorm ``tr(C^T G C)`` (the
        convention of ``scipy.interpolate.RBFInterpolator``). ``0`` interpolates the
        landmarks exactly whatever their covariances.
    kernel : {"auto", "thin_plate_spline", "linear", "cubic"}
        Radial function: ``r^2 log r``, ``-r`` or ``r^3``. ``"auto"`` picks the thin-plate
        kernel of the dimension (1-D cubic, 2-D ``r^2 log r``, 3-D ``-r``); for ``D > 3``
        a kernel must be named.

    Attributes
    ----------
    sources_ : ndarray, shape (P, D)
        Landmark positions ``x_i`` before the warp.
    coefficients_ : ndarray, shape (P, D)
        Warping coefficients ``c_j`` (``omega`` of eq. 12.3, transposed).
    affine_ : ndarray, shape (D + 1, D)
        Affine part: ``f(x) = ... + affine_[:D].T x + affine_[D]`` (``B`` of eq. 12.3).
    kernel_ : str
        The radial function used.
    """

    def __init__(self, smoothing: float = 0.0, kernel: str = "auto") -> None:
        self.smoothing = smoothing
        self.kernel = kernel

    def fit(
        self, sources: ArrayLike, targets: ArrayLike, covariances: ArrayLike | None = None
    ) -> ProbabilisticThinPlateSpline:
        """Fit the warp that moves ``sources`` onto ``targets``.

        Parameters
        ----------
        sources : array_like, shape (P, D)
            Landmark positions ``x_i``, pairwise distinct, not all on one hyperplane.
        targets : array_like, shape (P, D)
            Desired positions ``y_i``.
        covariances : array_like, shape (P, D, D), optional
            Landmark covariances ``Sigma_i`` (SPD). Default: identity.

        Returns
        -------
        self
        """
        lam = check_positive(self.smoothing, "smoothing", allow_zero=True)
        check_choice(self.kernel, "kernel", KERNELS)
        x = as_float_array(sources, "sources", ndim=2)
        p, d = x.shape
        y = as_float_array(targets, "targets", shape=(p, d))
        if self.kernel == "auto":
            if d not in _THIN_PLATE_KERNEL:
                raise ValueError(
                    f"kernel='auto' knows the thin-plate kernel for D <= 3, got D = {d}; "
                    "name a kernel explicitly"
                )
            kernel = _THIN_PLATE_KERNEL[d]
        else:
            kernel = self.kernel
        if covariances is None:
            cov = np.broadcast_to(np.eye(d), (p, d, d))
        else:
            cov = as_float_array(covariances, "covariances", shape=(p, d, d))
            if not is_spd(cov):
                raise ValueError("covariances must all be symmetric positive definite")
            cov = symmetrize(cov)
        if p < d + 1:
            raise ValueError(f"need at least D + 1 = {d + 1} landmarks, got {p}")

        _, dist = _pairwise(x, x)
        if np.any(dist[~np.eye(p, dtype=bool)] == 0.0):
            raise ValueError("sources must be pairwise distinct")
        eye_d = np.eye(d)
        gram = np.kron(_radial(kernel, dist), eye_d)
        # blockdiag(Sigma_i) as a (PD, PD) matrix.
        block = np.zeros((p, d, p, d))
        block[np.arange(p), :, np.arange(p), :] = cov
        system = gram + lam * block.reshape(p * d, p * d)
        poly = np.kron(np.hstack([x, np.ones((p, 1))]), eye_d)  # (PD, (D+1)D)

        q, r = np.linalg.qr(poly, mode="complete")
        n_affine = poly.shape[1]
        diag = np.abs(np.diag(r[:n_affine]))
        if diag.min() <= 1e-10 * max(diag.max(), 1e-300):
            raise ValueError("sources lie on a hyperplane: the affine part is not identifiable")
        q1, q2 = q[:, :n_affine], q[:, n_affine:]
        rhs = y.reshape(-1)
        if q2.shape[1]:
            reduced = symmetrize(q2.T @ system @ q2)
            try:
                gamma = sla.cho_solve(sla.cho_factor(reduced, lower=True), q2.T @ rhs)
            except np.linalg.LinAlgError:
                raise ValueError(
                    "the reduced thin-plate system is not positive definite "
                    "(duplicated or degenerate landmarks)"
                ) from None
            c = q2 @ gamma
        else:
            c = np.zeros(p * d)
        a = sla.solve_triangular(r[:n_affine], q1.T @ (rhs - system @ c))

        self.sources_ = x
        self.coefficients_ = c.reshape(p, d)
        self.affine_ = a.reshape(d + 1, d)
        self.kernel_ = kernel
        self.residuals_ = y - self.transform(x)
        return self

    def _check_points(self, points, name: str) -> np.ndarray:
        check_is_fitted(self, "coefficients_")
        d = self.sources_.shape[1]
        return as_float_array(points, name, shape=(None, d))

    def transform(self, points: ArrayLike) -> np.ndarray:
        """Warp points, ``f(x)`` of eq. (12.3).

        Parameters
        ----------
        points : array_like, shape (Q, D)

        Returns
        -------
        ndarray, shape (Q, D)
        """
        x = self._check_points(points, "points")
        _, dist = _pairwise(x, self.sources_)
        return (
            _radial(self.kernel_, dist) @ self.coefficients_
            + x @ self.affine_[:-1]
            + self.affine_[-1]
        )

    def jacobian(self, points: ArrayLike) -> np.ndarray:
        """Jacobian ``J[q, a, b] = d f_a / d x_b`` of the warp, shape ``(Q, D, D)``."""
        x = self._check_points(points, "points")
        diff, dist = _pairwise(x, self.sources_)
        g = _radial_derivative_over_r(self.kernel_, dist)
        return np.einsum("qj,ja,qjb->qab", g, self.coefficients_, diff) + self.affine_[:-1].T

    def transform_gaussians(
        self, means: ArrayLike, covariances: ArrayLike
    ) -> tuple[np.ndarray, np.ndarray]:
        """Push Gaussians through the warp: ``(f(mu), J Sigma J^T)`` (first-order, i.e. exact
        for the affine part and a linearisation of the non-affine one).

        Parameters
        ----------
        means : array_like, shape (Q, D)
        covariances : array_like, shape (Q, D, D)

        Returns
        -------
        means : ndarray, shape (Q, D)
        covariances : ndarray, shape (Q, D, D), symmetric positive definite
        """
        mu = self._check_points(means, "means")
        q, d = mu.shape
        cov = as_float_array(covariances, "covariances", shape=(q, d, d))
        jac = self.jacobian(mu)
        pushed = symmetrize(jac @ cov @ np.swapaxes(jac, -1, -2))
        top = np.linalg.eigvalsh(pushed)[:, -1]
        if np.any(top <= 0):
            raise ValueError("the warp maps a covariance to zero (degenerate Jacobian)")
        return self.transform(mu), floor_eigenvalues(pushed, _EIGEN_FLOOR * top)

    def bending_energy(self) -> float:
        """``tr(C^T G C)``, the seminorm ``J(f)`` penalised in eq. (12.1)."""
        check_is_fitted(self, "coefficients_")
        _, dist = _pairwise(self.sources_, self.sources_)
        c = self.coefficients_
        return float(np.einsum("ia,ij,ja->", c, _radial(self.kernel_, dist), c))


def transfer_reference(
    reference: ReferenceTrajectory,
    landmark_indices: ArrayLike,
    targets: ArrayLike,
    smoothing: float = 0.0,
    kernel: str = "auto",
    landmark_covariances: ArrayLike | None = None,
) -> tuple[ReferenceTrajectory, ProbabilisticThinPlateSpline]:
    """Transfer a probabilistic trajectory onto new landmark positions (ch. 12, Fig. 12.1).

    The landmarks are the reference's own means ``mu_{l_i}``, weighted by their covariances
    ``Sigma_{l_i}`` (eq. 12.1) unless ``landmark_covariances`` overrides them.

    Parameters
    ----------
    reference : ReferenceTrajectory
        The trajectory to warp, outputs of dimension ``D``.
    landmark_indices : array_like of int, shape (P,)
        Indices ``l_i`` into the reference's time steps.
    targets : array_like, shape (P, D)
        New landmark positions ``mu'_i``.
    smoothing : float
        ``lambda`` of eq. (12.1), see :class:`ProbabilisticThinPlateSpline`.
    kernel : str
        See :class:`ProbabilisticThinPlateSpline`.
    landmark_covariances : array_like, shape (P, D, D), optional

    Returns
    -------
    transferred : ReferenceTrajectory
        Same inputs, warped means ``(N, D)`` and pushed-forward covariances ``(N, D, D)``.
    warp : ProbabilisticThinPlateSpline
        The fitted warp.
    """
    if not isinstance(reference, ReferenceTrajectory):
        raise TypeError(f"reference must be a ReferenceTrajectory, got {type(reference).__name__}")
    idx = np.asarray(landmark_indices)
    if idx.ndim != 1 or not np.issubdtype(idx.dtype, np.integer):
        raise TypeError("landmark_indices must be a 1-D array of integers")
    if np.any(idx < 0) or np.any(idx >= reference.n_points):
        raise ValueError(f"landmark_indices must lie in [0, {reference.n_points - 1}]")
    cov = reference.covariances[idx] if landmark_covariances is None else landmark_covariances
    warp = ProbabilisticThinPlateSpline(smoothing=smoothing, kernel=kernel).fit(
        reference.means[idx], targets, cov
    )
    means, covs = warp.transform_gaussians(reference.means, reference.covariances)
    return ReferenceTrajectory(reference.inputs, means, covs, reference.duration), warp
