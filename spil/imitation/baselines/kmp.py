"""Kernelized movement primitives (KMP, Huang et al., 2019), the thesis's kernel baseline.

KMP is fitted on the probabilistic reference ``{t_n, (mu_n, Sigma_n)}`` of eq. (2.10) (GMR
output) and predicts, for a query ``t*``,

* mean        ``mu(t*)    = k* (K + lambda1 Sigma)^{-1} mu``,
* covariance  ``Sigma(t*) = (N / lambda2) (k(t*, t*) - k* (K + lambda2 Sigma)^{-1} k*^T)``,

where ``K = [k(t_i, t_j)]`` is the ``(N O) x (N O)`` block kernel matrix (``O`` outputs per
point), ``k* = [k(t*, t_1) ... k(t*, t_N)]`` its ``(O, N O)`` query row, ``mu`` the stacked
reference means and ``Sigma = blockdiag(Sigma_1, ..., Sigma_N)``.

Decisions (the thesis only says the hyperparameters are "selected according to Huang et al.
(2019)"):

* Kernel ``k(t, t') = exp(-h (s - s')^2) I_D`` on the clock ``s = time_scale * t`` with
  ``h = 6``, ``lambda1 = 1``, ``lambda2 = 60``: the values of Huang et al.'s reference
  implementation (``kh = 6``, ``lamda = 1``, ``lamdac = 60``), where ``h`` acts on seconds
  and every letter lasts 2 s. Thesis 9.1.2 treats its letters as 2-s trajectories too, so by
  default ``time_scale = 2`` maps our normalised-time reference onto that 2-s clock and
  ``h = 6`` means what it means in the paper (on normalised time it is ``h = 24``). KMP is
  not invariant to units: ``lambda1 Sigma`` shrinks the mean towards zero in proportion to
  the covariances' scale, and its fit improves with the number of reference points ``N``.
  For multi-dimensional inputs the same ``time_scale`` multiplies every input dimension.
* Position + velocity (``velocity=True``): the reference outputs are ``[x (D), xdot (D)]``
  and the kernel becomes the 2x2 block of Huang et al.'s time-driven KMP, built from the
  exact derivatives of the Gaussian kernel (the limit of their finite-difference version):
  ``[[k, c dk/dt'], [c dk/dt, c^2 d2k/dt dt']] (x) I_D`` (derivatives in the reference
  input ``t``) with ``c = 1 / duration``, because the reference velocities are real-time
  derivatives while its inputs are normalised time. ``duration`` defaults to the
  reference's ``duration`` (1 if it has none); it only converts velocities and is
  independent of ``time_scale``.
* Both systems are factorised by Cholesky once at fit time; predictions are vectorised over
  queries (queries are processed in chunks to bound memory). When ``N O`` exceeds
  ``max_system_size`` the reference is subsampled uniformly (first and last point kept)
  before fitting, so the dense solve stays affordable; ``N`` in the covariance scale is then
  the number of points actually used.
* The predicted covariance is a GP posterior covariance with noise ``lambda2 Sigma > 0`` and
  is SPD in exact arithmetic; round-off is guarded by a relative eigenvalue floor
  (``1e-10 trace/O``), which in practice never engages on LASA references.
* Via-points (``with_via_points``) follow Huang et al.'s insertion: the reference point
  nearest to the via-point input is replaced by the via-point (mean = desired value,
  covariance = via-point covariance), or the via-point is appended when no reference point is
  within ``replace_tol``; the new reference is refitted into a NEW ``KMP``. Quantities the
  via-point leaves free keep the KMP's current prediction as their mean and the covariance of
  the nearest reference point.

References
----------
Y. Huang, L. Rozo, J. Silverio, D. G. Caldwell, "Kernelized movement primitives",
The International Journal of Robotics Research 38(7), 833-852, 2019.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import cho_factor, cho_solve, solve_triangular

from spil._util.checks import as_float_array, check_magnitude, check_positive
from spil._util.linalg import symmetrize
from spil.imitation.base import BaseEstimator, check_is_fitted
from spil.imitation.baselines._common import default_via_covariance, floor_covariances
from spil.imitation.kernels import GaussianKernel
from spil.imitation.reference import ReferenceTrajectory
from spil.imitation.via_points import ViaPoint, parse_via_points, stack_via_points

__all__ = ["KMP"]

# Floats held by one chunk of the (N O) x (chunk O) triangular-solve workspace in predict.
_CHUNK_FLOATS = 4_000_000

_HALF_SPACING = 0.5 * (1.0 + 1e-6)


@dataclass(eq=False, repr=False)
class KMP(BaseEstimator):
    """Kernelized movement primitive fitted on a probabilistic reference (Huang et al., 2019).

    Parameters
    ----------
    kernel_h : float
        Gaussian kernel coefficient ``h`` in ``exp(-h time_scale^2 ||t - t'||^2)`` (default 6).
    time_scale : float
        Kernel clock per unit of reference input (default 2: normalised time as a 2-s
        trajectory, the setting of Huang et al.'s letters; use 1 for inputs in seconds).
    lambda1 : float
        Regularisation of the mean prediction (default 1).
    lambda2 : float
        Regularisation / scale of the covariance prediction (default 60).
    velocity : bool
        Treat the reference outputs as ``[position (D), velocity (D)]`` and use the
        derivative kernel (time input only).
    duration : float, optional
        Real duration used to turn normalised-time derivatives into real-time velocities;
        default: the reference's ``duration``, else 1.
    max_system_size : int
        Largest ``N O`` solved densely; larger references are subsampled uniformly.
    replace_tol : float, optional
        A via-point replaces the nearest reference point when their inputs are closer than
        this; default half the median spacing of the reference inputs (so inside the
        reference range a via-point replaces its nearest point, outside it is appended).

    Attributes
    ----------
    inputs_ : ndarray, shape (N, D_in)
    means_ : ndarray, shape (N, O)
    covariances_ : ndarray, shape (N, O, O)
        The reference points actually used (after subsampling / via-point insertion).
    n_points_ : int
    output_dim_ : int
        ``O`` (``D`` or ``2 D``).
    duration_ : float
    mean_coef_ : ndarray, shape (N, O)
        ``(K + lambda1 Sigma)^{-1} mu``, reshaped per point.
    cov_factor_ : ndarray, shape (N O, N O)
        Lower Cholesky factor of ``K + lambda2 Sigma``.

    Examples
    --------
    >>> kmp = KMP().fit(reference)                   # reference: ReferenceTrajectory (GMR)
    >>> means, covs = kmp.predict(np.linspace(0, 1, 200))
    >>> adapted = kmp.with_via_points([0.0, 0.5, 1.0], positions=targets)  # (3, D)
    """

    kernel_h: float = 6.0
    time_scale: float = 2.0
    lambda1: float = 1.0
    lambda2: float = 60.0
    velocity: bool = False
    duration: float | None = None
    max_system_size: int = 2000
    replace_tol: float | None = None

    _fitted_attribute = "mean_coef_"

    # -- fitting ------------------------------------------------------------------------
    def fit(self, reference: ReferenceTrajectory) -> KMP:
        """Factorise the KMP systems for ``reference``.

        Parameters
        ----------
        reference : ReferenceTrajectory
            Inputs ``(N, D_in)``, means ``(N, O)``, covariances ``(N, O, O)``; with
            ``velocity=True``, ``D_in = 1`` and ``O = 2 D`` ordered ``[position, velocity]``.

        Returns
        -------
        self
        """
        if not isinstance(reference, ReferenceTrajectory):
            raise TypeError(
                "reference must be an spil.imitation.reference.ReferenceTrajectory, got "
                f"{type(reference).__name__}"
            )
        self._check_hyperparameters()
        n_out = reference.output_dim
        if self.velocity:
            if reference.input_dim != 1:
                raise ValueError(
                    "velocity=True needs a time input: reference inputs must have shape "
                    f"(N, 1), got {reference.inputs.shape}"
                )
            if n_out % 2:
                raise ValueError(
                    "velocity=True needs reference means of shape (N, 2 D) ordered "
                    f"[position, velocity], got {reference.means.shape}"
                )
        max_points = max(2, self.max_system_size // n_out)
        if reference.n_points > max_points:
            step = int(np.ceil(reference.n_points / max_points))
            reference = reference.subsample(step)
        if self.duration is not None:
            duration = check_positive(self.duration, "duration")
        else:
            duration = float(reference.duration) if reference.duration is not None else 1.0
        return self._fit_arrays(
            np.array(reference.inputs),
            np.array(reference.means),
            np.array(reference.covariances),
            duration,
        )

    def _fit_arrays(self, inputs, means, covs, duration: float) -> KMP:
        n, n_out = means.shape
        self.duration_ = duration
        self.n_dims_ = n_out // 2 if self.velocity else n_out
        self.output_dim_ = n_out
        self.input_dim_ = inputs.shape[1]
        gram = self._block_kernel(inputs, inputs)  # (N O, N O)
        noise = _block_diag(covs)
        mean_factor = _cholesky(gram + self.lambda1 * noise, "K + lambda1 Sigma")
        cov_factor = _cholesky(gram + self.lambda2 * noise, "K + lambda2 Sigma")
        self.inputs_ = inputs
        self.means_ = means
        self.covariances_ = covs
        self.n_points_ = n
        self.mean_coef_ = cho_solve((mean_factor, True), means.reshape(-1)).reshape(n, n_out)
        self.cov_factor_ = cov_factor
        return self

    # -- prediction ---------------------------------------------------------------------
    def predict(self, t: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """KMP mean and covariance at the queries.

        Parameters
        ----------
        t : array_like, shape (Q,) or (Q, D_in)
            Query inputs (any real values; outside the reference range the mean decays to 0
            and the covariance grows to ``(N / lambda2) k(t, t)``, both finite).

        Returns
        -------
        means : ndarray, shape (Q, O)
        covs : ndarray, shape (Q, O, O), symmetric positive definite
        """
        check_is_fitted(self)
        x = self._as_inputs(t, "t")
        n, n_out = self.n_points_, self.output_dim_
        chunk = max(1, _CHUNK_FLOATS // (n * n_out * n_out))
        means = np.empty((x.shape[0], n_out))
        covs = np.empty((x.shape[0], n_out, n_out))
        prior = self._block_kernel(x[:1], x[:1])  # stationary kernel: k(t, t) is constant
        for start in range(0, x.shape[0], chunk):
            xq = x[start : start + chunk]
            q = xq.shape[0]
            cross = self._block_kernel(xq, self.inputs_)  # (q O, N O)
            means[start : start + q] = (cross @ self.mean_coef_.reshape(-1)).reshape(q, n_out)
            v = solve_triangular(self.cov_factor_, cross.T, lower=True, check_finite=False)
            v = v.reshape(n * n_out, q, n_out)
            reduction = np.einsum("mqa,mqb->qab", v, v)
            covs[start : start + q] = (n / self.lambda2) * (prior[None] - reduction)
        return means, floor_covariances(covs)

    # -- adaptation ---------------------------------------------------------------------
    def with_via_points(
        self,
        via_points: ViaPoint | Sequence[ViaPoint] | ArrayLike,
        positions: ArrayLike | None = None,
        velocities: ArrayLike | None = None,
        position_covariances: float | ArrayLike | None = None,
        velocity_covariances: float | ArrayLike | None = None,
    ) -> KMP:
        """Insert via-points into the reference and refit; returns a NEW ``KMP``.

        Parameters
        ----------
        via_points : ViaPoint, sequence of ViaPoint, or array_like of shape (J,) or (J, D_in)
            :class:`~spil.imitation.via_points.ViaPoint` objects (their ``covariance`` /
            ``velocity_covariance`` are the ones below; their ``weight`` must stay ``inf``),
            or, as a convenience, the via-point inputs (normalised time for time-driven
            references) with the arrays below
            (:func:`~spil.imitation.via_points.parse_via_points`).
        positions : array_like, shape (J, D), optional
            Desired positions; an all-``NaN`` row leaves the position free at that via-point.
        velocities : array_like, shape (J, D), optional
            Desired real-time velocities (needs ``velocity=True``); all-``NaN`` rows are free.
        position_covariances, velocity_covariances : float, (D, D) or (J, D, D), optional
            Via-point covariances; they replace ``Sigma_n`` of the replaced point, so a small
            value forces the trajectory through the point. Default
            ``1e-6 * trace(Sigma_n) / D * I`` with ``Sigma_n`` the covariance block of the
            nearest reference point (Huang et al. use a fixed ``1e-6`` in cm^2).

        Returns
        -------
        KMP
            A new model fitted on the modified reference (no further subsampling).
        """
        check_is_fitted(self)
        d = self.n_dims_
        vps = parse_via_points(
            via_points,
            positions,
            velocities,
            position_covariances,
            velocity_covariances,
            output_dim=d,
            input_dim=self.input_dim_,
        )
        via = stack_via_points(vps, d, "KMP")
        if np.any(via.has_velocity) and not self.velocity:
            raise ValueError(
                "velocity via-points need a position+velocity KMP: fit KMP(velocity=True) on "
                "a reference whose means are [position, velocity]"
            )
        inputs = self.inputs_.copy()
        means = self.means_.copy()
        covs = self.covariances_.copy()
        current_means, _ = self.predict(via.times)
        tol = self._replace_tol()
        replaceable = np.ones(self.n_points_, dtype=bool)  # each original point replaced once
        new_inputs, new_means, new_covs = [], [], []
        for j in range(via.n_points):
            dist = np.linalg.norm(self.inputs_ - via.times[j], axis=1)
            mean_j, cov_j = self._via_row(via, j, current_means[j], int(np.argmin(dist)))
            candidates = np.flatnonzero(replaceable & (dist <= tol))
            if candidates.size:
                idx = candidates[np.argmin(dist[candidates])]
                replaceable[idx] = False
                inputs[idx], means[idx], covs[idx] = via.times[j], mean_j, cov_j
            else:
                new_inputs.append(via.times[j])
                new_means.append(mean_j)
                new_covs.append(cov_j)
        if new_inputs:
            inputs = np.concatenate([inputs, np.asarray(new_inputs)], axis=0)
            means = np.concatenate([means, np.asarray(new_means)], axis=0)
            covs = np.concatenate([covs, np.asarray(new_covs)], axis=0)
        new = KMP(**self.get_params())
        return new._fit_arrays(inputs, means, symmetrize(covs), self.duration_)

    # -- kernel -------------------------------------------------------------------------
    def _block_kernel(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Block kernel matrix ``(P O, R O)`` between inputs ``a (P, D_in)`` and ``b (R, D_in)``.

        Rows/columns are point-major; within a point the outputs are ``[position dims,
        velocity dims]``.
        """
        h = self.kernel_h * self.time_scale**2  # coefficient on the reference input
        diff = a[:, None, :] - b[None, :, :]  # (P, R, D_in)
        k = GaussianKernel(h).matrix(a, b)
        d = self.n_dims_
        eye = np.eye(d)
        if not self.velocity:
            return np.einsum("pr,de->pdre", k, eye).reshape(a.shape[0] * d, b.shape[0] * d)
        c = 1.0 / self.duration_
        r = diff[..., 0]
        # Derivatives of exp(-h (ta - tb)^2): d/dtb = 2 h r k, d/dta = -2 h r k,
        # d2/dta dtb = (2 h - 4 h^2 r^2) k, with r = ta - tb.
        grid = np.empty((a.shape[0], 2, b.shape[0], 2))
        grid[:, 0, :, 0] = k
        grid[:, 0, :, 1] = c * 2.0 * h * r * k
        grid[:, 1, :, 0] = -c * 2.0 * h * r * k
        grid[:, 1, :, 1] = c * c * (2.0 * h - 4.0 * h * h * r * r) * k
        full = np.einsum("paqb,de->padqbe", grid, eye)
        return full.reshape(a.shape[0] * 2 * d, b.shape[0] * 2 * d)

    def _via_row(self, via, j: int, current: np.ndarray, nearest: int):
        """``(mean, covariance)`` of via-point ``j``'s reference row: the given positions /
        velocities and covariances (default :func:`default_via_covariance` of the nearest
        reference point's block), the current prediction and covariance where it is free."""
        d = self.n_dims_
        blocks = [(0, via.has_position, via.positions, via.position_covariances)]
        if self.velocity:
            blocks.append((d, via.has_velocity, via.velocities, via.velocity_covariances))
        ref_cov = self.covariances_[nearest]
        mean_j = current.copy()
        cov_j = np.zeros_like(ref_cov)
        for offset, has, values, given in blocks:
            sl = slice(offset, offset + d)
            if not has[j]:
                cov_j[sl, sl] = ref_cov[sl, sl]
                continue
            mean_j[sl] = values[j]
            if given[j] is not None:
                cov_j[sl, sl] = given[j]
            else:
                cov_j[sl, sl] = default_via_covariance(ref_cov[None, sl, sl])[0]
        return mean_j, cov_j

    # -- helpers ------------------------------------------------------------------------
    def _replace_tol(self) -> float:
        if self.replace_tol is not None:
            return check_positive(self.replace_tol, "replace_tol", allow_zero=True)
        if self.input_dim_ == 1:
            spacing: np.ndarray = np.diff(np.sort(self.inputs_[:, 0]))
            spacing = spacing[spacing > 0]
            # A hair above one half, so that a via-point exactly midway between two
            # reference points (t = 0.5 on an even grid) still replaces one of them.
            return _HALF_SPACING * float(np.median(spacing)) if spacing.size else 0.0
        dist = np.linalg.norm(self.inputs_[:, None] - self.inputs_[None], axis=-1)
        np.fill_diagonal(dist, np.inf)
        return _HALF_SPACING * float(np.median(dist.min(axis=1)))

    def _as_inputs(self, t, name: str) -> np.ndarray:
        arr = check_magnitude(as_float_array(t, name, ndim=(0, 1, 2)), name)
        if arr.ndim == 0:
            arr = arr.reshape(1, 1)
        elif arr.ndim == 1:
            arr = arr[:, None] if self.input_dim_ == 1 else arr[None, :]
        if arr.shape[1] != self.input_dim_:
            raise ValueError(
                f"{name} must have shape (Q,) or (Q, {self.input_dim_}), got {np.shape(t)}"
            )
        return arr

    def _check_hyperparameters(self) -> None:
        check_positive(self.kernel_h, "kernel_h")
        check_positive(self.time_scale, "time_scale")
        check_positive(self.lambda1, "lambda1")
        check_positive(self.lambda2, "lambda2")
        if not isinstance(self.velocity, (bool, np.bool_)):
            raise TypeError(f"velocity must be a bool, got {type(self.velocity).__name__}")
        if isinstance(self.max_system_size, bool) or not isinstance(
            self.max_system_size, (int, np.integer)
        ):
            raise TypeError("max_system_size must be an int")
        if self.max_system_size < 2:
            raise ValueError(f"max_system_size must be >= 2, got {self.max_system_size}")
        if self.replace_tol is not None:  # used by with_via_points, checked where it enters
            check_positive(self.replace_tol, "replace_tol", allow_zero=True)
        if self.duration is not None:
            check_positive(self.duration, "duration")


def _block_diag(covs: np.ndarray) -> np.ndarray:
    """``blockdiag(Sigma_1, ..., Sigma_N)`` of ``(N, O, O)`` as an ``(N O, N O)`` array."""
    n, o, _ = covs.shape
    out = np.zeros((n, o, n, o))
    idx = np.arange(n)
    out[idx, :, idx, :] = covs
    return out.reshape(n * o, n * o)


def _cholesky(a: np.ndarray, name: str) -> np.ndarray:
    try:
        return np.tril(cho_factor(symmetrize(a), lower=True, check_finite=False)[0])
    except np.linalg.LinAlgError:
        raise ValueError(
            f"{name} is not positive definite (duplicate inputs with near-zero covariance?)"
        ) from None
