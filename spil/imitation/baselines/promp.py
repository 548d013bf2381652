"""Probabilistic movement primitives (ProMP) with normalised RBF features, the thesis baseline.

A ProMP (Paraschos et al., 2013) represents every demonstration by the weights ``w`` of a
linear model ``y(z) = Psi(z)^T w`` in normalised time ``z in [0, 1]`` and models the
demonstrations as samples of ``w ~ N(mu_w, Sigma_w)``. The trajectory distribution is then
``y(z) ~ N(Psi(z)^T mu_w, Psi(z)^T Sigma_w Psi(z))``; via-points are added by Gaussian
conditioning of the weight distribution. Thesis section 9.1.1 uses 30 Gaussian RBFs.

Formulation choices (documented because ProMP variants differ):

* Features: ``n_basis`` Gaussians centred uniformly on ``[0, 1]`` with standard deviation
  ``width`` (default ``0.5 / (n_basis * sqrt(-2 ln 0.7))``: each basis function has fallen to
  0.7 of its peak half a centre-spacing ``1/n_basis`` away), normalised to sum to one at every
  ``z``. This is the basis of ``movement_primitives.promp.ProMP`` (overlap 0.7), which makes
  the two directly comparable. The normalisation is evaluated in log-space, so queries far
  outside ``[0, 1]`` stay finite: there the features tend to the nearest end basis function
  and the prediction to a constant.
* Weights per demonstration: ridge regression ``(Phi^T Phi + ridge I)^{-1} Phi^T Y`` on that
  demonstration's own normalised time stamps (lengths may differ).
* Weight distribution: sample mean and maximum-likelihood covariance (divide by ``M``) over
  the ``M`` demonstrations. With ``M = 7`` demos and ``n_basis * D = 60`` weights the sample
  covariance has rank ``<= 6``, so ``cov_reg * trace(Sigma_w) / (n_basis D) * I`` is added
  (``cov_reg = 1e-6`` by default): weight directions no demonstration varied along get a
  variance a millionth of the average one, and ``Sigma_w`` is SPD.
* Weight vectors are ordered dims-major, ``w = [w_dim0 (n_basis,), w_dim1, ...]``, as in
  ``movement_primitives``.
* Time: predictions and via-points take the normalised time ``z``; velocities are
  derivatives with respect to real time, ``dy/dt = (1/duration_) dy/dz``, where
  ``duration_`` is the mean demonstration duration (1 when the demonstrations are given on
  ``[0, 1]``). This matches the GMR reference, whose inputs are normalised time and whose
  velocities are real-time finite differences.

References
----------
A. Paraschos, C. Daniel, J. Peters, G. Neumann, "Probabilistic movement primitives",
Advances in Neural Information Processing Systems 26, 2013.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import cho_factor, cho_solve

from spil._util.checks import as_float_array, check_magnitude, check_positive
from spil._util.linalg import symmetrize
from spil.imitation.base import BaseEstimator, check_is_fitted
from spil.imitation.baselines._common import DEFAULT_VIA_POINT_RELATIVE_VARIANCE, floor_covariances
from spil.imitation.via_points import ViaPoint, parse_via_points, stack_via_points

if TYPE_CHECKING:
    from spil.imitation.data import Demonstrations

__all__ = ["ProMP"]

_OVERLAP = 0.7


@dataclass(eq=False, repr=False)
class ProMP(BaseEstimator):
    """Probabilistic movement primitive over normalised time (Paraschos et al., 2013).

    Parameters
    ----------
    n_basis : int
        Number of normalised Gaussian basis functions per output dimension (thesis: 30).
    width : float, optional
        Standard deviation of each Gaussian in normalised time. Default
        ``0.5 / (n_basis * sqrt(-2 ln 0.7))`` (the ``movement_primitives`` basis).
    ridge : float
        Ridge added to ``Phi^T Phi`` when regressing each demonstration's weights.
    cov_reg : float
        Relative regulariser of the weight covariance (see the module notes); ``0`` disables
        it, in which case ``Sigma_w`` is generally singular with few demonstrations.

    Attributes
    ----------
    centers_ : ndarray, shape (n_basis,)
    width_ : float
    n_dims_ : int
        Output dimension ``D``.
    duration_ : float
        Mean demonstration duration (time unit of the demonstrations).
    demo_weights_ : ndarray, shape (M, n_basis * D)
        Ridge weights of each demonstration (dims-major).
    weight_mean_ : ndarray, shape (n_basis * D,)
    weight_cov_ : ndarray, shape (n_basis * D, n_basis * D)

    Examples
    --------
    >>> from spil.imitation.data import load_lasa
    >>> promp = ProMP(n_basis=30).fit(load_lasa("CShape"))
    >>> means, covs = promp.predict(np.linspace(0, 1, 100))  # (100, 2), (100, 2, 2)
    >>> adapted = promp.with_via_points([0.5], positions=[[-50.0, 0.0]])
    """

    n_basis: int = 30
    width: float | None = None
    ridge: float = 1e-8
    cov_reg: float = 1e-6

    _fitted_attribute = "weight_mean_"

    # -- fitting ------------------------------------------------------------------------
    def fit(self, demos: Demonstrations | Sequence[tuple[ArrayLike, ArrayLike]]) -> ProMP:
        """Fit the weight distribution to demonstrations.

        Parameters
        ----------
        demos : spil.imitation.data.Demonstrations or sequence of (times, positions)
            At least 2 demonstrations; ``times`` ``(T_m,)`` strictly increasing (any unit,
            mapped per demonstration onto ``[0, 1]``), ``positions`` ``(T_m, D)``.

        Returns
        -------
        self
        """
        self._check_hyperparameters()
        norm_times, positions, durations = _demonstration_arrays(demos)
        n_dims = positions[0].shape[1]
        centers = np.linspace(0.0, 1.0, self.n_basis)
        width = self._resolved_width()
        weights = np.empty((len(positions), self.n_basis * n_dims))
        eye = np.eye(self.n_basis)
        for m, (z, y) in enumerate(zip(norm_times, positions)):
            phi = _normalized_rbf(z, centers, width)
            gram = phi.T @ phi + self.ridge * eye
            w = cho_solve(cho_factor(gram, lower=True), phi.T @ y)  # (n_basis, D)
            weights[m] = w.T.ravel()
        mean = weights.mean(axis=0)
        centered = weights - mean
        cov = centered.T @ centered / weights.shape[0]
        n_w = cov.shape[0]
        scale = np.trace(cov) / n_w
        cov = symmetrize(cov) + self.cov_reg * (scale if scale > 0 else 1.0) * np.eye(n_w)

        return self._set_state(
            centers, width, n_dims, float(np.mean(durations)), weights, mean, cov
        )

    def _set_state(
        self, centers, width, n_dims, duration, demo_weights, weight_mean, weight_cov
    ) -> ProMP:
        """Store the learned state (``fit`` and :meth:`with_via_points` build it)."""
        self.centers_ = centers
        self.width_ = width
        self.n_dims_ = n_dims
        self.duration_ = duration
        self.demo_weights_ = demo_weights
        self.weight_mean_ = weight_mean
        self.weight_cov_ = weight_cov
        return self

    # -- prediction ---------------------------------------------------------------------
    def basis(self, t: ArrayLike) -> np.ndarray:
        """Normalised RBF features ``phi(z)``, shape ``(Q, n_basis)``, rows sum to one."""
        check_is_fitted(self)
        z = as_float_array(t, "t", ndim=(0, 1)).reshape(-1)
        return _normalized_rbf(z, self.centers_, self.width_)

    def basis_derivative(self, t: ArrayLike) -> np.ndarray:
        """``d phi / d t`` in real time (``(1/duration_) d phi / dz``), shape ``(Q, n_basis)``."""
        check_is_fitted(self)
        z = as_float_array(t, "t", ndim=(0, 1)).reshape(-1)
        return _normalized_rbf_derivative(z, self.centers_, self.width_) / self.duration_

    def predict(self, t: ArrayLike, *, velocity: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Per-time marginal of the trajectory distribution.

        Parameters
        ----------
        t : array_like, shape (Q,)
            Normalised times (any real value; ``[0, 1]`` spans the demonstrations).
        velocity : bool
            Also return velocities (real-time derivative), jointly with the positions.

        Returns
        -------
        means : ndarray, shape (Q, D), or (Q, 2 D) ``[position, velocity]`` if ``velocity``
        covs : ndarray, shape (Q, D, D), or (Q, 2 D, 2 D); symmetric positive definite
        """
        check_is_fitted(self)
        z = check_magnitude(as_float_array(t, "t", ndim=(0, 1)).reshape(-1), "t")
        features = [_normalized_rbf(z, self.centers_, self.width_)]
        if velocity:
            features.append(
                _normalized_rbf_derivative(z, self.centers_, self.width_) / self.duration_
            )
        psi = np.stack(features, axis=1)  # (Q, A, K) with A = 1 or 2 feature kinds
        n_q, n_a, n_k = psi.shape
        d = self.n_dims_
        w_mean = self.weight_mean_.reshape(d, n_k)  # dims-major
        w_cov = self.weight_cov_.reshape(d, n_k, d, n_k)
        means = np.einsum("qak,dk->qad", psi, w_mean).reshape(n_q, n_a * d)
        # Two contractions (one BLAS matmul, one batched product) instead of one 4-operand
        # einsum: psi^T S first, then psi again.
        left = psi.reshape(n_q * n_a, n_k) @ w_cov.transpose(1, 0, 2, 3).reshape(n_k, -1)
        left = left.reshape(n_q, n_a, d, d, n_k)  # (Q, A, D, E, L)
        covs = np.einsum("qadel,qbl->qadbe", left, psi)
        covs = covs.reshape(n_q, n_a * d, n_a * d)
        return means, floor_covariances(covs)

    # -- adaptation ---------------------------------------------------------------------
    def with_via_points(
        self,
        via_points: ViaPoint | Sequence[ViaPoint] | ArrayLike,
        positions: ArrayLike | None = None,
        velocities: ArrayLike | None = None,
        position_covariances: float | ArrayLike | None = None,
        velocity_covariances: float | ArrayLike | None = None,
    ) -> ProMP:
        """Condition the weight distribution on via-points; returns a NEW ``ProMP``.

        All via-points are conditioned on jointly (Paraschos et al., 2013, eqs. 5-6):
        ``mu_w' = mu_w + S H^T (H S H^T + R)^{-1} (y* - H mu_w)`` and
        ``S' = S - S H^T (H S H^T + R)^{-1} H S``, where the rows of ``H`` are the position
        features ``phi(z_j)`` and/or the velocity features ``d phi / dt (z_j)`` of every
        constrained output, and ``R`` is the block-diagonal via-point covariance.

        Parameters
        ----------
        via_points : ViaPoint, sequence of ViaPoint, or array_like of shape (J,)
            :class:`~spil.imitation.via_points.ViaPoint` objects at normalised times (their
            ``covariance`` / ``velocity_covariance`` are the ones below; their ``weight``
            must stay ``inf``), or, as a convenience, the normalised via-point times with
            the arrays below (:func:`~spil.imitation.via_points.parse_via_points`).
        positions : array_like, shape (J, D), optional
            Desired positions; an all-``NaN`` row leaves the position free at that time.
        velocities : array_like, shape (J, D), optional
            Desired real-time velocities; all-``NaN`` rows are free.
        position_covariances, velocity_covariances : float, (D, D) or (J, D, D), optional
            Via-point covariance (how tightly the via-point is enforced). Default
            ``1e-6 * lambda_min(H Sigma_w H^T) * I``: every constrained direction is met to
            about 1e-6 of its prior deviation (also when the via-points are strongly
            correlated under the prior) and the conditioned covariance stays SPD.

        Returns
        -------
        ProMP
            A copy with ``weight_mean_`` and ``weight_cov_`` conditioned.
        """
        check_is_fitted(self)
        vps = parse_via_points(
            via_points,
            positions,
            velocities,
            position_covariances,
            velocity_covariances,
            output_dim=self.n_dims_,
        )
        via = stack_via_points(vps, self.n_dims_, "ProMP")
        h, y, noise_blocks = self._observations(via)
        new_mean, new_cov = self._conditioned(h, y, noise_blocks)
        return ProMP(**self.get_params())._set_state(
            self.centers_,
            self.width_,
            self.n_dims_,
            self.duration_,
            self.demo_weights_,
            new_mean,
            new_cov,
        )

    def _observations(self, via) -> tuple[np.ndarray, np.ndarray, list]:
        """``H (n_obs, D K)``, ``y* (n_obs,)`` and the given covariance block (or ``None``)
        of every constrained position / velocity of the stacked via-points ``via``."""
        z = via.times[:, 0]
        phi = _normalized_rbf(z, self.centers_, self.width_)
        dphi = _normalized_rbf_derivative(z, self.centers_, self.width_) / self.duration_
        rows, targets, noise_blocks = [], [], []
        eye_d = np.eye(self.n_dims_)
        for has, values, feats, given in (
            (via.has_position, via.positions, phi, via.position_covariances),
            (via.has_velocity, via.velocities, dphi, via.velocity_covariances),
        ):
            for j in np.flatnonzero(has):
                # Row block for output dims e: H[e, d*K + k] = delta_{ed} feats[j, k].
                rows.append(np.kron(eye_d, feats[j][None, :]))
                targets.append(values[j])
                noise_blocks.append(given[j])  # None: the default of _conditioned
        return np.concatenate(rows, axis=0), np.concatenate(targets), noise_blocks

    def _conditioned(
        self, h: np.ndarray, y: np.ndarray, noise_blocks: list
    ) -> tuple[np.ndarray, np.ndarray]:
        """The weight mean and covariance conditioned on ``H w = y* + noise`` (eqs. 5-6)."""
        d, n_obs = self.n_dims_, h.shape[0]
        s = self.weight_cov_
        sh = s @ h.T  # (D*K, n_obs)
        prior = symmetrize(h @ sh)
        # Default via-point covariance: a millionth of the smallest prior variance over all
        # constrained directions jointly, so every direction is met to ~1e-6 of its prior
        # deviation even when the via-points are strongly correlated under the prior.
        default = DEFAULT_VIA_POINT_RELATIVE_VARIANCE * max(
            float(np.linalg.eigvalsh(prior)[0]), np.finfo(float).tiny
        )
        r = np.zeros((n_obs, n_obs))
        for i, block in enumerate(noise_blocks):
            r[i * d : (i + 1) * d, i * d : (i + 1) * d] = (
                default * np.eye(d) if block is None else block
            )
        try:
            factor = cho_factor(prior + r, lower=True)
        except np.linalg.LinAlgError:
            raise ValueError(
                "via-points are inconsistent (e.g. the same quantity constrained twice at "
                "one time with zero covariance); give them a covariance"
            ) from None
        gain_t = cho_solve(factor, sh.T)  # (n_obs, D*K) = (H S H^T + R)^{-1} H S
        new_mean = self.weight_mean_ + gain_t.T @ (y - h @ self.weight_mean_)
        return new_mean, symmetrize(s - sh @ gain_t)

    # -- helpers ------------------------------------------------------------------------
    def _resolved_width(self) -> float:
        if self.width is None:
            return 0.5 / (self.n_basis * np.sqrt(-2.0 * np.log(_OVERLAP)))
        return check_positive(self.width, "width")

    def _check_hyperparameters(self) -> None:
        if isinstance(self.n_basis, bool) or not isinstance(self.n_basis, (int, np.integer)):
            raise TypeError(f"n_basis must be an int >= 1, got {type(self.n_basis).__name__}")
        if self.n_basis < 1:
            raise ValueError(f"n_basis must be >= 1, got {self.n_basis}")
        check_positive(self.ridge, "ridge")
        check_positive(self.cov_reg, "cov_reg", allow_zero=True)
        self._resolved_width()


def _normalized_rbf(z: np.ndarray, centers: np.ndarray, width: float) -> np.ndarray:
    """Normalised Gaussian features, shape ``(Q, K)``; log-sum-exp keeps far queries finite."""
    d = (z[:, None] - centers[None, :]) / width
    # logits minus their maximum, -(d^2 - d_min^2) / 2, factored so that far queries
    # (|d| ~ 1e150) do not square to inf and give inf - inf = NaN
    d_min = np.take_along_axis(d, np.abs(d).argmin(axis=1)[:, None], axis=1)
    act = np.exp(-0.5 * (d - d_min) * (d + d_min))
    return act / act.sum(axis=1, keepdims=True)


def _normalized_rbf_derivative(z: np.ndarray, centers: np.ndarray, width: float) -> np.ndarray:
    """``d phi_k / dz = phi_k (c_k - sum_j phi_j c_j) / width^2``, shape ``(Q, K)``.

    Written with the feature-weighted mean centre so that ``z`` cancels analytically, which
    keeps the derivative accurate (and tending to zero) far outside ``[0, 1]``.
    """
    phi = _normalized_rbf(z, centers, width)
    center_mean = phi @ centers
    return phi * (centers[None, :] - center_mean[:, None]) / width**2


def _demonstration_arrays(demos):
    """Normalised times, positions and durations of a demonstration set, validated."""
    if hasattr(demos, "normalized_times") and hasattr(demos, "positions"):
        norm_times = [np.asarray(z, dtype=float) for z in demos.normalized_times]
        positions = [np.asarray(p, dtype=float) for p in demos.positions]
        durations = np.asarray(demos.durations, dtype=float)
        return norm_times, positions, durations
    if isinstance(demos, (str, bytes)) or not hasattr(demos, "__len__"):
        raise TypeError(
            "demos must be an spil.imitation.data.Demonstrations or a sequence of "
            f"(times (T_m,), positions (T_m, D)) pairs, got {type(demos).__name__}"
        )
    if len(demos) < 2:
        raise ValueError(f"demos must hold at least 2 demonstrations, got {len(demos)}")
    norm_times, positions, durations = [], [], []
    for m, pair in enumerate(demos):
        if not isinstance(pair, (tuple, list)) or len(pair) != 2:
            raise TypeError(f"demos[{m}] must be a (times, positions) pair")
        t = as_float_array(pair[0], f"demos[{m}] times", ndim=1)
        y = as_float_array(pair[1], f"demos[{m}] positions", ndim=(1, 2))
        y = y[:, None] if y.ndim == 1 else y
        if y.shape[0] != t.shape[0] or t.shape[0] < 2:
            raise ValueError(
                f"demos[{m}]: positions must have shape (T_m, D) with T_m = len(times) >= 2, "
                f"got times {t.shape} and positions {y.shape}"
            )
        if positions and y.shape[1] != positions[0].shape[1]:
            raise ValueError(
                f"demos[{m}] positions have {y.shape[1]} dimension(s), demos[0] has "
                f"{positions[0].shape[1]}"
            )
        if not np.all(np.diff(t) > 0):
            raise ValueError(f"demos[{m}] times must be strictly increasing")
        duration = t[-1] - t[0]
        norm_times.append((t - t[0]) / duration)
        positions.append(y)
        durations.append(duration)
    return norm_times, positions, np.asarray(durations)
