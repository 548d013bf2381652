"""Position + velocity outputs with derivative kernels, via-velocities and jerk minimisation
(thesis 7.3-7.4, eqs. 7.12-7.30, Table 7.2), KL imitation mode.

The mean is the kernel ridge regression of positions and velocities on shared weights
``W`` (7.16): position rows use ``phi(t)``, velocity rows its time derivative, so the
prediction ``y_t = [W^T phi_t; W^T dot-phi_t]`` (7.14) has a velocity that is *exactly* the
time derivative of its position. In kernel form (7.19)-(7.21)

    mu^(a)(t) = k^(a)(t)^T (K + diag(r))^{-1} Y,

where ``K`` stacks the derivative kernels of Table 7.2 over the rows (position, velocity and,
with jerk minimisation, zero-acceleration rows, 7.25-7.29) and ``k^(a)(t)`` are the kernels
against the ``a``-th derivative at the query. The derivative kernels are analytic
(:mod:`spil.imitation.derivative_kernels`); ``derivatives="finite_difference"`` keeps
the thesis's central differences with step ``delta``.

Decisions on loose spots
------------------------
- Regulariser: (7.17) has ``N lambda``, (7.19) and (7.30) drop the ``N``. We use ``N lambda``
  with ``N`` the number of time steps (not rows), matching (4.9) and the ``1/N`` average of
  (7.16), so ``reg`` means the same as for the position-only estimator.
- The mean is not normalised by the sum of weights (unlike the KL mean 7.4): (7.22) is solved
  directly, which is what keeps the velocity the derivative of the position.
- Covariance: the thesis gives none for this estimator. We decode the position covariance
  with the KL rule (7.6), ``Sigma(t) = sum_n a_n(t) Sigma_n / sum_n a_n(t)``, with the
  weights ``a(t) = (K_pp + diag(r_p))^{-1} k_p(t)`` of the position rows alone (the reference
  positions plus the via-point positions). The weights of the position rows *inside* the
  derivative system are not usable: part of the position prediction is carried by the
  velocity rows, and their normalised average is biased (by ~30 % on a linearly growing
  covariance). Kernel-ridge weights can be negative, so the average is projected onto
  ``{Sigma : eig >= floor}`` with ``floor = 1e-6`` times the smallest eigenvalue of the
  reference and via-point covariances: every returned covariance is SPD.
- Jerk minimisation (7.25-7.30) adds, at every time step, an acceleration row with target
  zero, counted ``acceleration_weight`` times (the thesis's equal weighting is 1). It damps
  accelerations, hence their rate of change; the test checks the integrated squared jerk
  drops while via-point constraints still hold.
- Reference velocities, when not given, are ``numpy.gradient`` of the reference means over
  the reference inputs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike

from spil._util.checks import (
    as_float_array,
    as_sample_weight,
    check_choice,
    check_magnitude,
    check_positive,
)
from spil._util.linalg import floor_eigenvalues, symmetrize
from spil.imitation.base import BaseEstimator, check_is_fitted
from spil.imitation.bordered import BorderedSystem
from spil.imitation.kernels import DEFAULT_KAPPA, GaussianKernel, as_kernel
from spil.imitation.reference import ReferenceTrajectory
from spil.imitation.via_points import ViaPoint, as_via_points

__all__ = ["KinematicEstimator", "integrated_squared_jerk"]

_DERIVATIVES = ("analytic", "finite_difference")


@dataclass(eq=False, repr=False)
class KinematicEstimator(BaseEstimator):
    """Structured prediction of position and velocity from time (eqs. 7.12-7.30).

    Parameters
    ----------
    kernel : GaussianKernel or float, optional
        The kernel ``k(t, s) = exp(-kappa (t - s)^2)`` on the reference's input unit, whose
        derivative kernels (Table 7.2) build the system; a number is its ``kappa``
        (default ``GaussianKernel(6.0)``). ``kappa=`` is the keyword convenience for the same.
    reg : float
        ``lambda``; every row has regulariser ``N lambda / w`` (``w`` its weight).
    velocity_weight : float
        Weight of the reference velocity rows relative to the position rows (7.16 uses 1).
    minimize_jerk : bool
        Add the zero-acceleration rows of eq. (7.25).
    acceleration_weight : float
        Weight of those rows (1 in the thesis).
    derivatives : {"analytic", "finite_difference"}
        Derivative kernels exactly, or by the central differences of Table 7.2.
    delta : float
        Step of the finite differences.

    Attributes
    ----------
    row_inputs_ : ndarray, shape (R,)
        Time of every row (reference rows first, then via-point rows).
    row_orders_ : ndarray of int, shape (R,)
        Derivative order of every row (0 position, 1 velocity, 2 acceleration).
    coef_ : ndarray, shape (R, D)
        ``(K + diag(r))^{-1} Y`` for the row targets ``Y``.
    cov_inputs_ : ndarray, shape (R_p,)
        Times of the position rows used for the covariance decoding.
    cov_coef_ : ndarray, shape (R_p, 1 + D*D)
        ``(K_pp + diag(r_p))^{-1} [1, Sigma]``.
    output_dim_ : int
        ``D``.
    via_points_ : tuple of ViaPoint
        Via-points added with :meth:`with_via_points`.
    """

    kernel: GaussianKernel | float | None = None
    reg: float = 1e-6
    velocity_weight: float = 1.0
    minimize_jerk: bool = False
    acceleration_weight: float = 1.0
    derivatives: str = "analytic"
    delta: float = 1e-3
    kappa: float = DEFAULT_KAPPA

    _fitted_attribute = "coef_"
    # the learned state, all of it (with_via_points builds a new estimator from it)
    _STATE = (
        "kernel_",
        "reg_scale_",
        "output_dim_",
        "row_inputs_",
        "row_orders_",
        "targets_",
        "system_",
        "base_coef_",
        "coef_",
        "cov_inputs_",
        "cov_features_",
        "cov_system_",
        "cov_base_coef_",
        "cov_coef_",
        "covariance_floor_",
        "via_points_",
    )

    def _with_state(self, **changes) -> KinematicEstimator:
        """A new estimator with this one's hyperparameters and learned state, ``changes``
        replacing parts of the state."""
        unknown = set(changes) - set(self._STATE)
        if unknown:
            raise AttributeError(f"not learned state of KinematicEstimator: {sorted(unknown)}")
        out = type(self)(**self.get_params())
        for name in self._STATE:
            setattr(out, name, changes[name] if name in changes else getattr(self, name))
        return out

    # ------------------------------------------------------------------ kernels
    def _kernel(self, t, s, order_t, order_s, row_log_scale=None) -> np.ndarray:
        kernel = self.kernel_
        if self.derivatives == "analytic":
            return kernel.derivative(t, s, order_t, order_s, row_log_scale)
        t = np.asarray(t, dtype=float)
        s = np.asarray(s, dtype=float)
        ot = np.broadcast_to(order_t, t.shape)
        os_ = np.broadcast_to(order_s, s.shape)
        out = np.empty((t.shape[0], s.shape[0]))
        for a in np.unique(ot):
            for b in np.unique(os_):
                rows, cols = ot == a, os_ == b
                out[np.ix_(rows, cols)] = kernel.finite_difference(
                    t[rows], s[cols], int(a), int(b), self.delta
                )
        if row_log_scale is not None:
            out *= np.exp(np.asarray(row_log_scale))[:, None]
        return out

    # ---------------------------------------------------------------------- fit
    def fit(
        self,
        reference: ReferenceTrajectory,
        velocities: ArrayLike | None = None,
        sample_weight: ArrayLike | None = None,
    ) -> KinematicEstimator:
        """Fit on a time-indexed reference.

        Parameters
        ----------
        reference : ReferenceTrajectory
            Scalar inputs ``(N, 1)`` (time), means ``(N, D)`` (positions), covariances.
        velocities : array_like, shape (N, D), optional
            Reference velocities ``dot-mu_n``; default ``numpy.gradient`` of the means.
        sample_weight : array_like, shape (N,), optional
            Per-time-step weights (6.5), applied to all rows of that time step.

        Returns
        -------
        self
        """
        self.kernel_ = as_kernel(self.kernel, self.kappa)
        lam = check_positive(self.reg, "reg")
        vw = check_positive(self.velocity_weight, "velocity_weight")
        aw = check_positive(self.acceleration_weight, "acceleration_weight")
        check_choice(self.derivatives, "derivatives", _DERIVATIVES)
        check_positive(self.delta, "delta")
        if not isinstance(reference, ReferenceTrajectory):
            raise TypeError(
                f"reference must be a ReferenceTrajectory, got {type(reference).__name__}"
            )
        if reference.input_dim != 1:
            raise ValueError(
                "KinematicEstimator needs scalar (time) inputs, "
                f"got input_dim={reference.input_dim}"
            )
        t = reference.inputs[:, 0]
        n, d = reference.means.shape
        if n < 2 or np.any(np.diff(t) <= 0):
            raise ValueError("reference inputs must be at least two strictly increasing times")
        if velocities is None:
            vel = np.gradient(reference.means, t, axis=0)
        else:
            vel = as_float_array(velocities, "velocities", shape=(n, d))
        w = as_sample_weight(sample_weight, n)

        blocks = [(0, reference.means, w), (1, vel, w * vw)]
        if self.minimize_jerk:
            blocks.append((2, np.zeros((n, d)), w * aw))
        self.reg_scale_ = n * lam
        self.output_dim_ = d
        self.row_inputs_ = np.concatenate([t for _ in blocks])
        self.row_orders_ = np.concatenate([np.full(n, o) for o, _, _ in blocks])
        row_reg = np.concatenate([self.reg_scale_ / ww for _, _, ww in blocks])
        self.targets_ = np.concatenate([y for _, y, _ in blocks])
        self.system_ = self._factor(self.row_inputs_, self.row_orders_, row_reg)
        self.base_coef_ = self.system_.base_solve(self.targets_)
        self.coef_ = self.base_coef_

        self.cov_inputs_ = t.copy()
        self.cov_features_ = np.column_stack([np.ones(n), reference.covariances.reshape(n, d * d)])
        self.cov_system_ = self._factor(t, np.zeros(n, int), self.reg_scale_ / w)
        self.cov_base_coef_ = self.cov_system_.base_solve(self.cov_features_)
        self.cov_coef_ = self.cov_base_coef_
        self.covariance_floor_ = 1e-6 * float(np.linalg.eigvalsh(reference.covariances)[:, 0].min())
        self.via_points_ = ()
        return self

    def _factor(self, times, orders, row_reg) -> BorderedSystem:
        gram = symmetrize(self._kernel(times, times, orders, orders))
        gram[np.diag_indices_from(gram)] += row_reg
        try:
            cho = sla.cho_factor(gram, lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            raise ValueError(
                "the derivative-kernel system is not positive definite; increase reg"
            ) from None
        return BorderedSystem(cho)

    def _times(self, inputs) -> np.ndarray:
        check_is_fitted(self)
        x = check_magnitude(as_float_array(inputs, "inputs", ndim=(0, 1, 2)), "inputs")
        if x.ndim == 2:
            if x.shape[1] != 1:
                raise ValueError(f"inputs must have shape (Q,) or (Q, 1), got {x.shape}")
            x = x[:, 0]
        return np.atleast_1d(x)

    # ------------------------------------------------------------------ predict
    def predict_derivative(self, inputs: ArrayLike, order: int = 0) -> np.ndarray:
        """The ``order``-th time derivative of the predicted mean, shape ``(Q, D)``."""
        if isinstance(order, bool) or int(order) != order or order < 0:
            raise ValueError(f"order must be a non-negative integer, got {order!r}")
        t = self._times(inputs)
        k = self._kernel(t, self.row_inputs_, int(order), self.row_orders_)
        return k @ self.coef_

    def predict_covariance(self, inputs: ArrayLike) -> np.ndarray:
        """Position covariances by the KL decoding (7.6) of the position rows, ``(Q, D, D)``."""
        t = self._times(inputs)
        d = self.output_dim_
        d2 = (t[:, None] - self.cov_inputs_[None, :]) ** 2
        # Rescaling each query row cancels in the ratio and avoids 0/0 far from the data.
        k = self._kernel(t, self.cov_inputs_, 0, 0, self.kernel_.kappa * d2.min(axis=1))
        out = k @ self.cov_coef_
        total = out[:, 0]
        if np.any(total <= 0):
            raise ValueError(
                "the covariance decoding weights do not sum to a positive value at some inputs "
                "(queries far outside the reference's time range?)"
            )
        cov = out[:, 1:].reshape(-1, d, d) / total[:, None, None]
        return floor_eigenvalues(symmetrize(cov), self.covariance_floor_)

    def predict(self, inputs: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Mean positions ``(Q, D)`` and covariances ``(Q, D, D)``."""
        return self.predict_derivative(inputs, 0), self.predict_covariance(inputs)

    def predict_kinematics(self, inputs: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions ``(Q, D)``, velocities ``(Q, D)`` and position covariances ``(Q, D, D)``."""
        return (
            self.predict_derivative(inputs, 0),
            self.predict_derivative(inputs, 1),
            self.predict_covariance(inputs),
        )

    # --------------------------------------------------------------- adaptation
    def with_via_points(self, via_points: ViaPoint | Sequence[ViaPoint]) -> KinematicEstimator:
        """A new estimator whose trajectory also passes through ``via_points`` (eqs. 6.6, 7.24).

        A via-point with a position adds a position row (and its covariance, default the
        current prediction, to the covariance decoding); one with a velocity adds a velocity
        row; each row has regulariser ``N lambda / w_j``. The fitted factorisation is reused
        (:class:`~spil.imitation.bordered.BorderedSystem`); ``self`` is not modified.

        Parameters
        ----------
        via_points : ViaPoint or sequence of ViaPoint
            Scalar inputs (times) and ``D``-dimensional positions/velocities.

        Returns
        -------
        KinematicEstimator
        """
        check_is_fitted(self)
        vps = as_via_points(via_points)
        d = self.output_dim_
        times, orders, targets, regs, covs = [], [], [], [], []
        for v in vps:
            if v.input.shape != (1,):
                raise ValueError(f"via-point inputs must be scalar times, got {v.input.shape}")
            if v.velocity_covariance is not None:
                raise ValueError(
                    "KinematicEstimator decodes no velocity covariance: a via-point's "
                    "velocity_covariance has no meaning here (use its weight)"
                )
            if v.output_dim != d:
                raise ValueError(f"via-points must have dimension D = {d}, got {v.output_dim}")
            for order, value in ((0, v.position), (1, v.velocity)):
                if value is None:
                    continue
                times.append(v.input[0])
                orders.append(order)
                targets.append(value)
                regs.append(self.reg_scale_ * v.regularizer_scale)
                if order == 0:
                    covs.append(
                        self.predict_covariance(v.input)[0]
                        if v.covariance is None
                        else v.covariance
                    )
        times = np.asarray(times)
        orders = np.asarray(orders)
        regs = np.asarray(regs)
        system = self._grow(self.system_, self.row_inputs_, self.row_orders_, times, orders, regs)
        all_targets = np.vstack([self.targets_, targets])
        state = {
            "system_": system,
            "row_inputs_": np.concatenate([self.row_inputs_, times]),
            "row_orders_": np.concatenate([self.row_orders_, orders]),
            "targets_": all_targets,
            "coef_": system.solve(all_targets, base_solution=self.base_coef_),
            "via_points_": self.via_points_ + tuple(vps),
        }
        if covs:
            pos = orders == 0
            covs = np.asarray(covs)
            zero = np.zeros(int(pos.sum()), int)
            cov_system = self._grow(
                self.cov_system_, self.cov_inputs_, 0, times[pos], zero, regs[pos]
            )
            new_features = np.column_stack([np.ones(len(covs)), covs.reshape(-1, d * d)])
            cov_features = np.vstack([self.cov_features_, new_features])
            via_floor = 1e-6 * float(np.linalg.eigvalsh(covs)[:, 0].min())
            state.update(
                cov_system_=cov_system,
                cov_inputs_=np.concatenate([self.cov_inputs_, times[pos]]),
                cov_features_=cov_features,
                cov_coef_=cov_system.solve(cov_features, base_solution=self.cov_base_coef_),
                covariance_floor_=min(self.covariance_floor_, via_floor),
            )
        return self._with_state(**state)

    def _grow(self, system, row_t, row_o, new_t, new_o, new_reg) -> BorderedSystem:
        n_base = system.n_base
        row_o = np.broadcast_to(row_o, row_t.shape)
        corner = symmetrize(self._kernel(new_t, new_t, new_o, new_o)) + np.diag(new_reg)
        return system.extend(
            self._kernel(row_t[:n_base], new_t, row_o[:n_base], new_o),
            self._kernel(row_t[n_base:], new_t, row_o[n_base:], new_o),
            corner,
        )


def integrated_squared_jerk(estimator: KinematicEstimator, inputs: ArrayLike) -> float:
    """``int ||d^3 mu / dt^3||^2 dt`` by the trapezoidal rule over ``inputs (Q,)``."""
    t = np.asarray(inputs, dtype=float).reshape(-1)
    jerk = estimator.predict_derivative(t, 3)
    return float(np.trapezoid(np.sum(jerk * jerk, axis=1), t))
