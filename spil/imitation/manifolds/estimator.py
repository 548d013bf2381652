"""Imitation with manifold-valued outputs by structured prediction (chapter 8, Algorithm 3).

Given a reference ``{x_n, (mu_n, Sigma_n)}`` with ``mu_n`` on a manifold ``M`` (for example
from :class:`spil.imitation.manifolds.gmr.RiemannianGMR`), predict at a query ``x``

- the mean: the ``alpha(x)``-weighted Frechet mean (8.6), solved for all queries at once by
  :func:`spil.imitation.manifolds.frechet.weighted_frechet_mean` (safeguarded Karcher steps with
  retraction; see that module for the step-size choice and the behaviour under negative
  weights);
- the covariance: the weighted average (8.9) of the reference covariances parallel-
  transported to the predicted mean (8.10)-(8.11), or (8.8) with ``covariance="full"``.

The weights are the kernel-ridge weights ``alpha(x) = (K + N' lambda W^{-1})^{-1} k_x``
(eqs. 4.9, 6.6) of :mod:`spil.imitation.solvers`; via-points are weighted extra data (6.4-6.6).

Decisions on loose spots
------------------------
* Negative weights. As in :class:`spil.imitation.estimator.StructuredPredictionEstimator`, the
  cancellation ratio ``||alpha||_1 / sum(alpha)`` is bounded by ``max_cancellation`` (the
  negative part is shrunk only where the bound is violated, i.e. far outside the data), so
  every query has a positive weight sum and (8.6) is well posed; the Frechet solver is
  monotone in the objective, so negative weights cannot make it diverge.
* SPD covariances. (8.9) with signed weights can be indefinite. Predictions are clipped in
  intrinsic coordinates to the eigenvalue range of the reference widened by ``eig_margin``
  (only the lower bound for (8.8), whose spread term legitimately inflates the covariance).
  The result is SPD on the tangent space and exactly orthogonal to the normal directions.
* Guarantees checked on every prediction: means on the manifold to ``1e-12 L`` and
  covariances SPD in the tangent space; a violation raises ``FloatingPointError``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, overload

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import (
    as_float_array,
    as_sample_weight,
    check_choice,
    check_int,
    check_positive,
)
from spil._util.linalg import symmetrize
from spil.imitation.base import BaseEstimator, check_is_fitted
from spil.imitation.kernels import DEFAULT_KAPPA, GaussianKernel, as_kernel
from spil.imitation.manifolds._fused import signed_row_sums
from spil.imitation.manifolds.base import Manifold
from spil.imitation.manifolds.frechet import FrechetResult, weighted_frechet_mean
from spil.imitation.manifolds.reference import ManifoldReference
from spil.imitation.solvers import make_kernel_weights
from spil.imitation.via_points import ViaPoint, parse_via_points


@dataclass(frozen=True)
class ManifoldTrajectory:
    """A predicted trajectory on a manifold.

    Attributes
    ----------
    inputs : (T, D_in)
    means : (T, A)          on the manifold
    covariances : (T, A, A) tangent covariances (SPD on the tangent space)
    velocities : (T, A)     tangent vectors ``d mu / d x`` (per input unit; divide by the
                            duration for a phase in ``[0, 1]`` to get per-second velocities)
    """

    inputs: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    velocities: np.ndarray


@dataclass(eq=False, repr=False)
class ManifoldStructuredPredictionEstimator(BaseEstimator):
    """Structured-prediction imitation with manifold outputs (Algorithm 3).

    Parameters
    ----------
    manifold : Manifold
    kernel : GaussianKernel or float, optional
        The kernel ``k(x, x') = exp(-kappa ||x - x'||^2)`` (a number is its ``kappa``;
        default ``GaussianKernel(6.0)``). ``kappa=`` is the keyword convenience for the same.
    reg : float
        Ridge parameter ``lambda`` of (4.9)/(6.6).
    solver : {"auto", "exact", "nystrom"}
        Kernel-ridge solver of :mod:`spil.imitation.solvers` (``"auto"``: exact up to 200
        reference points, Nystrom beyond).
    n_inducing : int, optional
        Inducing points for the Nystrom solver.
    covariance : {"transported", "full"}
        Eq. (8.9) (default, as in the thesis's experiments) or (8.8).
    tol : float
        Frechet-mean gradient tolerance relative to the manifold length scale.
    max_iter : int
        Iteration cap of the Frechet solver.
    max_cancellation : float
        Bound on ``||alpha||_1 / sum(alpha)`` (see the module notes).
    eig_margin : float
        Widening factor of the reference eigenvalue range used to clip covariances.

    References
    ----------
    Rudi, Ciliberto, Marconi & Rosasco (2018), "Manifold structured prediction", NeurIPS.
    """

    manifold: Manifold
    kernel: GaussianKernel | float | None = None
    reg: float = 1e-6
    solver: str = "auto"
    n_inducing: int | None = None
    covariance: str = "transported"
    tol: float = 1e-10
    max_iter: int = 100
    max_cancellation: float = 5.0
    eig_margin: float = 2.0
    kappa: float = DEFAULT_KAPPA

    _fitted_attribute = "reference_"

    # ------------------------------------------------------------------ fitting
    def _validate_params(self) -> None:
        if not isinstance(self.manifold, Manifold):
            raise TypeError(f"manifold must be a Manifold, got {type(self.manifold).__name__}")
        self.kernel_ = as_kernel(self.kernel, self.kappa)
        check_positive(self.reg, "reg")
        check_choice(self.solver, "solver", ("exact", "nystrom", "auto"))
        if self.n_inducing is not None:
            check_int(self.n_inducing, "n_inducing")
        check_choice(self.covariance, "covariance", ("transported", "full"))
        check_positive(self.tol, "tol")
        check_int(self.max_iter, "max_iter")
        if check_positive(self.max_cancellation, "max_cancellation") < 1:
            raise ValueError("max_cancellation must be >= 1")
        check_positive(self.eig_margin, "eig_margin")

    def fit(
        self, reference: ManifoldReference, sample_weight: ArrayLike | None = None
    ) -> ManifoldStructuredPredictionEstimator:
        """Fit the kernel-ridge weights on ``reference`` (weights ``w_n`` of eq. 6.5 optional)."""
        self._validate_params()
        if not isinstance(reference, ManifoldReference):
            raise TypeError(
                f"reference must be a ManifoldReference, got {type(reference).__name__}"
            )
        if reference.manifold != self.manifold:
            raise ValueError(
                f"reference lives on {reference.manifold!r}, the estimator on {self.manifold!r}"
            )
        n = reference.n_points
        sample_weight = as_sample_weight(sample_weight, n)
        solver = make_kernel_weights(
            self.solver, n, self.kernel_, self.reg, n_inducing=self.n_inducing
        )
        self.weights_solver_ = solver.fit(reference.inputs, sample_weight)
        self.reference_ = reference
        self.sample_weight_ = sample_weight
        lam = np.linalg.eigvalsh(reference.intrinsic_covariances())
        self.eig_bounds_ = (float(lam.min()) / self.eig_margin, float(lam.max()) * self.eig_margin)
        return self

    def _queries(self, inputs) -> np.ndarray:
        x = as_float_array(inputs, "inputs", ndim=(1, 2))
        if x.ndim == 1:
            x = x[:, None]
        d = self.reference_.input_dim
        if x.shape[1] != d:
            raise ValueError(f"inputs must have shape (Q,) or (Q, {d}), got {x.shape}")
        return x

    # -------------------------------------------------------------- prediction
    def weights(self, inputs: ArrayLike) -> np.ndarray:
        """Kernel-ridge weights ``alpha(x)`` (eq. 4.9/6.6), shape ``(Q, N)``."""
        check_is_fitted(self)
        return self.weights_solver_.weights(self._queries(inputs))

    def effective_weights(self, inputs: ArrayLike) -> np.ndarray:
        """Normalised weights with bounded cancellation, ``(Q, N)``, rows summing to one."""
        alpha, total, _ = self._bounded_weights(inputs)
        return alpha / total[:, None]

    def _bounded_weights(self, inputs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Row-rescaled weights with bounded cancellation, their row sums (all > 0) and
        absolute row sums; every use normalises by the sum, so the ``(Q, N)`` division is
        left to the caller."""
        check_is_fitted(self)
        alpha = self.weights_solver_.weights(self._queries(inputs), rescaled=True)
        return _bound_cancellation(alpha, self.max_cancellation)

    @overload
    def predict_mean(
        self, inputs: ArrayLike, return_result: Literal[False] = ...
    ) -> np.ndarray: ...
    @overload
    def predict_mean(
        self, inputs: ArrayLike, return_result: Literal[True]
    ) -> tuple[np.ndarray, FrechetResult]: ...
    def predict_mean(
        self, inputs: ArrayLike, return_result: bool = False
    ) -> np.ndarray | tuple[np.ndarray, FrechetResult]:
        """Means ``(Q, A)`` by the weighted Frechet mean (8.6)."""
        alpha, total, l1 = self._bounded_weights(inputs)
        result = weighted_frechet_mean(
            self.manifold,
            self.reference_.means,
            alpha,
            tol=self.tol,
            max_iter=self.max_iter,
            row_sums=(total, l1),
        )
        self._check_means(result.means)
        return (result.means, result) if return_result else result.means

    @overload
    def predict(
        self, inputs: ArrayLike, return_result: Literal[False] = ...
    ) -> tuple[np.ndarray, np.ndarray]: ...
    @overload
    def predict(
        self, inputs: ArrayLike, return_result: Literal[True]
    ) -> tuple[np.ndarray, np.ndarray, FrechetResult]: ...
    def predict(
        self, inputs: ArrayLike, return_result: bool = False
    ) -> tuple[np.ndarray, np.ndarray] | tuple[np.ndarray, np.ndarray, FrechetResult]:
        """Predict means ``(Q, A)`` and tangent covariances ``(Q, A, A)`` (Algorithm 3).

        With ``return_result=True`` also returns the :class:`FrechetResult` diagnostics.
        """
        alpha, total, l1 = self._bounded_weights(inputs)
        ref = self.reference_
        result: FrechetResult = weighted_frechet_mean(
            self.manifold,
            ref.means,
            alpha,
            tol=self.tol,
            max_iter=self.max_iter,
            row_sums=(total, l1),
        )
        mu = result.means
        self._check_means(mu)
        m = self.manifold
        cov = m.weighted_transported_covariance(mu, ref.means, ref.covariances, alpha)
        lo, hi = self.eig_bounds_
        if self.covariance == "full":
            logs = m.log(mu[:, None, :], ref.means[None])
            cov = cov + np.einsum("qn,qna,qnb->qab", alpha, logs, logs)
            hi = np.inf
        cov /= total[:, None, None]
        intrinsic = m.covariance_to_intrinsic(mu, cov)
        lam, vec = np.linalg.eigh(intrinsic)
        intrinsic = symmetrize((vec * np.clip(lam, lo, hi)[:, None, :]) @ np.swapaxes(vec, 1, 2))
        cov = m.covariance_from_intrinsic(mu, intrinsic)
        if not np.all(np.isfinite(cov)) or not np.all(np.linalg.eigvalsh(intrinsic) > 0):
            raise FloatingPointError("predicted covariances are not SPD on the tangent space")
        return (mu, cov, result) if return_result else (mu, cov)

    def _check_means(self, mu: np.ndarray) -> None:
        err = self.manifold.on_manifold_error(mu)
        if (
            not np.all(np.isfinite(mu))
            or np.max(err, initial=0.0) > 1e-12 * self.manifold.length_scale
        ):
            raise FloatingPointError("predicted means left the manifold")

    def trajectory(self, inputs: ArrayLike, step: float = 1e-4) -> ManifoldTrajectory:
        """Means, covariances and velocities ``d mu/dx`` at ``inputs``.

        Velocities are central differences of the mean along the manifold,
        ``(Log_mu(mu(x + h)) - Log_mu(mu(x - h))) / (2 h)``, for the first input
        dimension; they are tangent at ``mu(x)`` by construction.
        """
        check_is_fitted(self)
        x = self._queries(inputs)
        h = check_positive(step, "step")
        shift = np.zeros_like(x)
        shift[:, 0] = h
        mu, cov = self.predict(x)
        around = self.predict_mean(np.concatenate([x + shift, x - shift]))
        plus, minus = around[: len(x)], around[len(x) :]
        m = self.manifold
        vel = (m.log(mu, plus) - m.log(mu, minus)) / (2 * h)
        return ManifoldTrajectory(x, mu, cov, m.project_tangent(mu, vel))

    # -------------------------------------------------------------- adaptation
    def with_via_points(
        self,
        via_points: ViaPoint | Sequence[ViaPoint] | ArrayLike,
        points: ArrayLike | None = None,
        covariances: ArrayLike | None = None,
        weight: float = 1e6,
        project: bool = False,
    ) -> ManifoldStructuredPredictionEstimator:
        """A new estimator whose trajectory passes through via-points (eqs. 6.4-6.6).

        Parameters
        ----------
        via_points : ViaPoint, sequence of ViaPoint, or array_like (J,) or (J, D_in)
            :class:`~spil.imitation.via_points.ViaPoint` objects whose ``position`` is a
            point of the manifold in ambient coordinates ``(A,)`` (no velocity; the
            covariance, a tangent covariance, goes in ``covariances``), or, as a
            convenience, the via-point inputs with ``points`` (both forms go through
            :func:`spil.imitation.via_points.parse_via_points`).
        points : (J, A), optional
            The array form's via-points. Off the manifold is a ``ValueError`` unless
            ``project=True`` (in either form).
        covariances : (J, A, A), optional
            Desired tangent covariances; default the smallest reference eigenvalue times
            the tangent projector.
        weight : float
            Repetition weight ``w_j`` of eq. (6.5) of the array form's via-points, and of
            ViaPoint objects left hard (``weight=inf``, their default): this estimator refits
            with sample weights, where a hard row is only a limit; a finite
            ``ViaPoint.weight`` is used as given. The residual at the via-point falls like
            ``1 / w_j``, while the rest of the reference is regularised with ``N' lambda``
            (``N' = N + sum w_j``), which distorts the far field once ``w_j lambda`` is
            large. Measured on the sphere experiment of ``scripts/benchmark_manifolds.py``
            (kappa = 200, N = 1000, a via-point 0.25 L from the reproduction): the
            residual is 6e-4 / 7e-6 / 9e-8 L for ``weight = 1e4 / 1e6 / 1e8`` at
            ``reg = 1e-10``, while more than 0.15 from the via input the trajectory moves
            by about 9e-3 L at every weight (1.5e-2 L at ``reg = 1e-8, weight = 1e8``):
            that is the Gaussian kernel's ringing, set by kappa rather than by the weight.
        """
        check_is_fitted(self)
        ref = self.reference_
        m = self.manifold
        w_default = check_positive(weight, "weight")
        vps = parse_via_points(
            via_points,
            points,
            output_dim=m.ambient_dim,
            input_dim=ref.input_dim,
            weight=w_default,
            names=("inputs", "points"),
        )
        for v in vps:
            if v.velocity is not None or v.covariance is not None:
                raise ValueError(
                    "manifold via-points are positions only; give tangent covariances "
                    "through covariances="
                )
        j = len(vps)
        x = np.array([v.input for v in vps])
        p = m.check_points(np.array([v.position for v in vps]), "points", project=project)
        if covariances is None:
            lo = self.eig_bounds_[0] * self.eig_margin
            cov = m.covariance_from_intrinsic(
                p, np.broadcast_to(lo * np.eye(m.dim), (j, m.dim, m.dim))
            )
        else:
            cov = as_float_array(
                covariances, "covariances", shape=(j, m.ambient_dim, m.ambient_dim)
            )
        w = np.array([w_default if v.is_hard else v.weight for v in vps])
        augmented = ManifoldReference(
            m,
            np.concatenate([ref.inputs, x]),
            np.concatenate([ref.means, p]),
            np.concatenate([ref.covariances, cov]),
            ref.duration,
        )
        sample_weight = np.concatenate([self.sample_weight_, w])
        new = type(self)(**self.get_params())
        return new.fit(augmented, sample_weight=sample_weight)


def _bound_cancellation(alpha: np.ndarray, rho: float):
    """Shrink negative weights so ``||alpha||_1 / sum(alpha) <= rho``; returns the weights
    (``alpha`` itself, modified in place where the bound is violated), their row sums and
    their absolute row sums.

    Same policy as :class:`spil.imitation.estimator.StructuredPredictionEstimator`: with
    ``P = sum alpha^+`` and ``M = sum alpha^-`` the largest ``c in [0, 1]`` with
    ``(P + c M) <= rho (P - c M)`` is ``c = P (rho - 1) / ((rho + 1) M)``."""
    total, l1 = signed_row_sums(alpha)
    bad = ~(l1 <= rho * total)  # also catches total <= 0 and NaN
    if np.any(bad):
        a = alpha[bad]
        pos = np.maximum(a, 0.0)
        neg = pos - a
        p, m = pos.sum(axis=1), neg.sum(axis=1)
        safe_m = np.where(m > 0, m, 1.0)
        c = np.where(m > 0, p * (rho - 1.0) / ((rho + 1.0) * safe_m), 1.0)
        bounded = pos - np.clip(c, 0.0, 1.0)[:, None] * neg
        sums = bounded.sum(axis=1)
        if not np.all(sums > 0):
            raise FloatingPointError("kernel weights vanished for some queries")
        alpha[bad] = bounded
        total[bad] = sums
        l1[bad] = np.abs(bounded).sum(axis=1)
    return alpha, total, l1
