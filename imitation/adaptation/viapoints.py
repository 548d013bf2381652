"""Spatial modulation of a fitted structured-prediction estimator by via-points (6.2.1, Alg. 1).

``with_via_points(estimator, via_points)`` returns a NEW estimator fitted on ``D u D_v``: every
via-point is one extra weighted row of the kernel system (eqs. 6.4-6.6), so the system grows to
``(N + J) x (N + J)`` and never to ``N' x N'``. Nothing is refitted from scratch:

- exact solver: the fitted Cholesky factor is bordered by the ``J`` new rows
  (:class:`~spil.imitation.adaptation.bordered.BorderedSystem`), ``O(N^2 J)`` for the one solve
  with the fitted factor; the estimator's precomputed coefficients are updated in
  ``O(N J P)`` from the ones it already has. Adding via-points to an adapted estimator
  borders again.
- Nystrom solver: each via-point input becomes an inducing input (one Gram-Schmidt step of
  the feature map in the RKHS, so the approximation can represent the local deviation) and a
  weighted data row; only the small ``r x r`` feature Gram matrix is updated and refactorised.

See :mod:`spil.imitation.adaptation.via_point` for how a via-point's weight and covariance enter.
Regulariser decision: the via rows get ``c / w_j`` with ``c`` the fitted model's regulariser
(``N lambda`` for an unweighted fit), not ``N' lambda`` with ``N' = N + sum_j w_j`` as (6.6)
reads, which would re-regularise the whole reference (and makes ``w_j = inf`` meaningless).
The adapted estimator equals a full refit with ``sample_weight = [1, ..., 1, w_1, ..., w_J]``
and ``reg = lambda N / N'`` (tested).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import TYPE_CHECKING, NoReturn

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike

from spil.imitation.adaptation.bordered import BorderedSystem
from spil.imitation.adaptation.via_point import ViaPoint, as_via_points
from spil.imitation.estimator import StructuredPredictionEstimator
from spil.imitation.kernels import rbf_kernel_rescaled, squared_distances
from spil.imitation.linalg import spd_inverse
from spil.imitation.reference import ReferenceTrajectory
from spil.imitation.solvers import ExactKernelWeights, NystromKernelWeights

if TYPE_CHECKING:
    from spil.imitation.adaptation.kinematic import KinematicEstimator

__all__ = [
    "with_via_points",
    "ViaPointKernelWeights",
    "extend_nystrom",
    "estimator_features",
    "NYSTROM_HARD_WEIGHT",
]

# The Nystrom solver keeps the thesis's weighted least-squares form, in which a hard
# constraint is a limit; weight=inf is replaced by this multiple of the fitted N'.
NYSTROM_HARD_WEIGHT = 1e8

# Gram-Schmidt residual (squared RKHS norm, kernel has k(x, x) = 1) below which a via-point
# input is already represented by the inducing inputs and gets no feature of its own.
_NEW_FEATURE_TOL = 1e-10

_CACHES = ("_sorted_inputs", "_tree")


def _drop_caches(solver) -> None:
    for name in _CACHES:
        solver.__dict__.pop(name, None)


class ViaPointKernelWeights(ExactKernelWeights):
    """Exact kernel-ridge weights of a fitted system grown by via-point rows (eq. 6.6).

    Built by :meth:`from_solver`; it has the interface of
    :class:`~spil.imitation.solvers.ExactKernelWeights` over the ``N + J`` inputs
    (``coefficients``, ``weights``, ``evaluate``, ``apply``, ``nearest_sq_distance``) but
    solves through the fitted factor and a ``J x J`` Schur complement.

    Attributes
    ----------
    system_ : BorderedSystem
    n_base_ : int
        ``N``, the number of rows of the originally fitted system.
    """

    def fit(  # noqa: D102
        self, inputs: ArrayLike, sample_weight: ArrayLike | None = None
    ) -> NoReturn:
        raise TypeError("ViaPointKernelWeights is built with from_solver(), not fitted")

    @classmethod
    def from_solver(
        cls, solver: ExactKernelWeights, inputs: ArrayLike, row_reg: ArrayLike
    ) -> ViaPointKernelWeights:
        """Grow a fitted exact solver by rows at ``inputs (J, D_in)`` with regularisers
        ``row_reg (J,)``."""
        x_new = np.asarray(inputs, dtype=float)
        if isinstance(solver, ViaPointKernelWeights):
            system, n_base = solver.system_, solver.n_base_
        else:
            system, n_base = BorderedSystem(solver.cho_), solver.n_points_
        x_all = solver.inputs_
        kappa = solver.kappa
        corner = np.exp(-kappa * squared_distances(x_new, x_new)) + np.diag(row_reg)
        border = np.exp(-kappa * squared_distances(x_all, x_new))
        out = cls.__new__(cls)
        out.__dict__.update(solver.__dict__)
        _drop_caches(out)
        out.__dict__.pop("cho_", None)
        out.system_ = system.extend(border[:n_base], border[n_base:], corner)
        out.n_base_ = n_base
        out.inputs_ = np.vstack([x_all, x_new])
        out.row_reg_ = np.concatenate([getattr(solver, "row_reg_", np.zeros(0)), row_reg])
        out.n_points_ = out.inputs_.shape[0]
        return out

    def coefficients(
        self, targets: ArrayLike, base_solution: ArrayLike | None = None
    ) -> np.ndarray:
        """``A'^{-1} F`` for ``F (N + J, P)``; ``base_solution = A^{-1} F[:N]`` makes it
        ``O(N J P)``."""
        f = self._check_targets(targets)
        return self.system_.solve(f, base_solution=base_solution)

    def weights(self, queries: ArrayLike, rescaled: bool = False) -> np.ndarray:
        """The weights ``alpha'(x_q)`` of eq. (6.6), shape ``(Q, N + J)``."""
        q = self._check_queries(queries)
        kq, log_scale = rbf_kernel_rescaled(q, self.inputs_, self.kappa)
        alpha = self.system_.solve(kq.T).T
        return alpha if rescaled else alpha * np.exp(-log_scale)[:, None]


def extend_nystrom(
    solver: NystromKernelWeights, inputs: ArrayLike, weights: ArrayLike
) -> NystromKernelWeights:
    """A new Nystrom solver with via-point rows at ``inputs (J, D_in)`` weighted ``weights (J,)``.

    Each via-point input whose kernel section is not yet in the span of the inducing inputs
    is added as an inducing input: with ``phi`` the current orthonormal features,
    ``e(x) = (k(x, x_j) - phi(x)^T phi(x_j)) / s``, ``s^2 = k(x_j, x_j) - ||phi(x_j)||^2``, is the
    next orthonormal feature, i.e. ``transform_`` gains one column on the new inducing input.
    The feature Gram matrix ``Phi^T W Phi + N' lambda I`` is bordered by that feature and
    updated by the weighted via rows; then the ``r x r`` factor is recomputed (``O(r^3)``,
    ``r`` a few dozen). Cost per via-point: ``O(N r)``.
    """
    x_new = np.asarray(inputs, dtype=float)
    w_new = np.asarray(weights, dtype=float)
    kappa = solver.kappa
    c = solver.reg_scale_ * solver.reg
    z = solver.inducing_
    tr = solver.transform_
    phi = solver.train_features_
    w = solver.sample_weight_
    gram = solver.feature_gram_
    x_rows = solver.inputs_
    for xj in x_new:
        xj = xj[None, :]
        phi_j = np.exp(-kappa * squared_distances(xj, z)) @ tr  # (1, r)
        s2 = 1.0 - float(phi_j[0] @ phi_j[0])
        if s2 <= _NEW_FEATURE_TOL:
            continue
        s = np.sqrt(s2)
        col = np.r_[-(tr @ phi_j[0]) / s, 1.0 / s]
        tr = np.hstack([np.vstack([tr, np.zeros((1, tr.shape[1]))]), col[:, None]])
        z = np.vstack([z, xj])
        e = (np.exp(-kappa * squared_distances(x_rows, xj))[:, 0] - phi @ phi_j[0]) / s
        we = w * e
        g12 = phi.T @ we
        g22 = e @ we + c
        gram = np.block([[gram, g12[:, None]], [g12[None, :], np.array([[g22]])]])
        phi = np.hstack([phi, e[:, None]])
    phi_new = np.exp(-kappa * squared_distances(x_new, z)) @ tr
    gram = gram + (phi_new * w_new[:, None]).T @ phi_new
    out = copy.copy(solver)
    _drop_caches(out)
    out.inducing_ = z
    out.transform_ = tr
    out.train_features_ = np.vstack([phi, phi_new])
    out.inputs_ = np.vstack([x_rows, x_new])
    out.sample_weight_ = np.r_[w, w_new]
    out.n_points_ = out.inputs_.shape[0]
    out.feature_gram_ = gram
    try:
        out.cho_ = sla.cho_factor(gram, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        raise ValueError("the via-point rows make the Nystrom system singular") from None
    return out


def estimator_features(
    estimator: StructuredPredictionEstimator, means: ArrayLike, covariances: ArrayLike
) -> np.ndarray:
    """The decoding features of ``(mu, Sigma)`` rows in the fitted estimator's layout."""
    return estimator.reference_features(means, covariances)


def _append_rows(ref: ReferenceTrajectory, x, mu, cov) -> ReferenceTrajectory:
    """``ref`` with rows appended, without re-validating the rows it already has.

    The reference's own rows were validated when it was built and the via-point rows by
    :class:`ViaPoint` (or come from the estimator's SPD prediction); re-running the full
    SPD check on all ``N + J`` rows would be most of the cost of an online update.
    """
    out = object.__new__(ReferenceTrajectory)
    for name, old, new in (
        ("inputs", ref.inputs, x),
        ("means", ref.means, mu),
        ("covariances", ref.covariances, cov),
    ):
        value = np.concatenate([old, new])
        value.setflags(write=False)
        object.__setattr__(out, name, value)
    object.__setattr__(out, "duration", ref.duration)
    return out


def _validate(estimator, vps: list[ViaPoint]) -> tuple[np.ndarray, np.ndarray]:
    ref = estimator.reference_
    for v in vps:
        if v.velocity is not None:
            raise ValueError(
                "StructuredPredictionEstimator predicts positions only; use "
                "spil.imitation.adaptation.kinematic.KinematicEstimator for via-velocities"
            )
        if v.input.shape != (ref.input_dim,):
            raise ValueError(
                f"via-point inputs must have shape ({ref.input_dim},), got {v.input.shape}"
            )
        if v.output_dim != ref.output_dim:
            raise ValueError(
                f"via-point positions must have dimension D = {ref.output_dim}, got {v.output_dim}"
            )
    # (shapes are checked above: np.array stacks them like np.stack, with less overhead)
    return np.array([v.input for v in vps]), np.array([v.position for v in vps])


# Two hard via-points closer than this in ``kappa ||x_i - x_j||^2`` sit at numerically the
# same input: their kernel rows agree to ~1e-8, and the exact system is singular to rounding.
HARD_PAIR_TOL = 1e-8


def _check_hard_pairs(old: Sequence[ViaPoint], new: Sequence[ViaPoint], kappa: float) -> None:
    """Refuse two hard via-points at (numerically) the same input, whatever the solver.

    Two hard constraints at one input either contradict each other or repeat each other;
    the exact solve has no solution (a singular system), and the Nystrom solver, whose hard
    rows are only very heavy, would silently average them. Both solvers refuse the same way.
    """
    hard = [v for v in (*old, *new) if np.isinf(v.weight)]
    n_old = sum(np.isinf(v.weight) for v in old)
    if len(hard) < 2:
        return
    x = np.array([v.input for v in hard])
    close = kappa * squared_distances(x, x) < HARD_PAIR_TOL
    close[np.tril_indices(len(hard))] = False
    close[:n_old, :n_old] = False  # pairs already accepted before
    if close.any():
        i, j = map(int, np.argwhere(close)[0])
        raise ValueError(
            f"two hard via-points (weight=inf) at the same input {hard[i].input.tolist()} and "
            f"{hard[j].input.tolist()}: hard constraints there contradict or repeat each other; "
            "merge them or give one a finite weight"
        )


def with_via_points(
    estimator: StructuredPredictionEstimator | KinematicEstimator,
    via_points: ViaPoint | Sequence[ViaPoint],
) -> StructuredPredictionEstimator | KinematicEstimator:
    """A new estimator adapted to pass through ``via_points`` (Algorithm 1, eqs. 6.4-6.6).

    Parameters
    ----------
    estimator : StructuredPredictionEstimator or KinematicEstimator
        A fitted estimator (possibly already adapted); it is not modified.
    via_points : ViaPoint or sequence of ViaPoint
        Positions (and, for :class:`KinematicEstimator`, velocities) at inputs ``x_j``.
        A via-point without a covariance gets the estimator's prediction at ``x_j``.
        With the Nystrom solver a hard via-point (``weight = inf``) is a row of weight
        ``NYSTROM_HARD_WEIGHT * N'`` (that solver keeps the weighted least-squares form).

    Returns
    -------
    estimator
        Same class, predicting from ``D u D_v``. Its ``via_points_`` lists all via-points.
    """
    from spil.imitation.adaptation.kinematic import KinematicEstimator

    if isinstance(estimator, KinematicEstimator):
        return estimator.with_via_points(via_points)
    if not isinstance(estimator, StructuredPredictionEstimator):
        raise TypeError(
            "estimator must be a fitted StructuredPredictionEstimator or KinematicEstimator, "
            f"got {type(estimator).__name__}"
        )
    estimator._check_fitted()
    vps = as_via_points(via_points)
    x_new, mu_new = _validate(estimator, vps)
    _check_hard_pairs(tuple(getattr(estimator, "via_points_", ())), vps, estimator.kappa)
    missing = [i for i, v in enumerate(vps) if v.covariance is None]
    # A missing covariance is the estimator's prediction at the via input: one query per
    # such via-point, predicted without re-validating the (already checked) inputs.
    if len(missing) == len(vps):
        cov_new = estimator._predict(x_new)[1]
    else:
        cov_new = np.empty((len(vps), mu_new.shape[1], mu_new.shape[1]))
        if missing:
            cov_new[missing] = estimator._predict(x_new[missing])[1]
        for i, v in enumerate(vps):
            if v.covariance is not None:
                cov_new[i] = v.covariance
    solver = estimator.weights_solver_
    ref = estimator.reference_
    base_coef = getattr(estimator, "via_base_coef_", estimator.coef_)
    feats = np.vstack([estimator.features_, estimator_features(estimator, mu_new, cov_new)])

    if isinstance(solver, ExactKernelWeights):
        c = solver.reg_scale_ * solver.reg
        row_reg = np.array([c * v.regularizer_scale for v in vps])
        new_solver = ViaPointKernelWeights.from_solver(solver, x_new, row_reg)
        coef = new_solver.coefficients(feats, base_solution=base_coef)
    elif isinstance(solver, NystromKernelWeights):
        hard = NYSTROM_HARD_WEIGHT * solver.reg_scale_
        w = np.array([hard if np.isinf(v.weight) else v.weight for v in vps])
        new_solver = extend_nystrom(solver, x_new, w)
        coef = new_solver.coefficients(feats)
    else:
        raise TypeError(f"unsupported kernel-weight solver {type(solver).__name__}")

    out = copy.copy(estimator)
    out.weights_solver_ = new_solver
    out.reference_ = _append_rows(ref, x_new, mu_new, cov_new)
    if getattr(estimator, "precisions_", None) is not None:
        out.precisions_ = np.concatenate([estimator.precisions_, spd_inverse(cov_new)])
    out.features_ = feats
    out.coef_ = coef
    out.via_base_coef_ = base_coef
    eig = np.linalg.eigvalsh(cov_new)
    margin = float(estimator.eig_margin)
    lo, hi = estimator.eig_bounds_
    out.eig_bounds_ = (min(lo, float(eig.min()) / margin), max(hi, float(eig.max()) * margin))
    out.via_points_ = tuple(getattr(estimator, "via_points_", ())) + tuple(vps)
    return out
