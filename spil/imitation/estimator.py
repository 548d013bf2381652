"""The structured-prediction imitation estimator (thesis ch. 4, 6, 7; Algorithm 2).

Given a probabilistic reference ``D_N = {x_n, (mu_n, Sigma_n)}`` (eq. 2.10), the
estimator predicts a Gaussian ``N(mu(x), Sigma(x))`` at any query ``x`` by

1. *surrogate learning*: kernel-ridge weights ``alpha(x) = (K + N lambda I)^{-1} k_x``
   (eq. 4.9; weighted form 6.6), see :mod:`spil.imitation.solvers`;
2. *decoding*: minimising the ``alpha``-weighted f-divergence between the learner's
   Gaussian and the experts' (eqs. 6.3, 6.9-6.11).

Imitation modes
---------------
``"kl"``   eq. (7.4) mean, eq. (7.5) covariance (``covariance="approx"`` gives (7.6)).
``"rkl"``  eq. (7.10) mean, eq. (7.11) covariance.
a :class:`spil.imitation.divergences.DivergenceSplit` (or ``"jeffreys"``): decoding
           (6.10)-(6.11) solved numerically (:mod:`spil.imitation.numerical_decoding`:
           ``Sigma = L L^T``, alternating mean and covariance steps, damped Newton per query,
           linear in the number of queries). Splits that are ``a KL + b RKL``
           (``"jeffreys"`` among them) are decoded from a few weighted moments in closed
           form instead (:mod:`spil.imitation.moment_decoding`).

Negative kernel weights (a decision; the thesis is silent)
----------------------------------------------------------
Kernel-ridge weights ring: some ``alpha_n(x)`` are negative, and far from the data every
``alpha_n(x)`` decays to zero. Both decoding problems (6.10)-(6.11) are ratios of
``alpha``-weighted sums, so only the *normalised* weights ``alpha / sum(alpha)`` matter.
Their cancellation ratio ``rho(x) = ||alpha(x)||_1 / sum_n alpha_n(x)`` measures how far
the prediction is from a convex combination of the reference: ``rho = 1`` is convex, and
the decoded mean can leave the reference's hull by at most a factor ``rho``. Within the
data ``rho`` stays small (about 1.5-3 for trajectories) but it grows without bound when
extrapolating, and ``sum(alpha)`` may even reach zero or below, where (6.10)-(6.11) have
no minimiser. We therefore make four guarantees:

* *No underflow.* Weighted sums are evaluated with the row-rescaled kernel of
  :meth:`spil.imitation.kernels.GaussianKernel.rescaled` (a positive per-query factor cancels in
  every ratio), so queries arbitrarily far from the data give finite results, not 0/0.
* *Bounded cancellation.* Where ``rho(x)`` would exceed ``max_cancellation`` (default 5),
  the negative part is shrunk: ``alpha^+ - c alpha^-`` with the largest ``c in [0, 1]``
  meeting the bound. This is continuous in ``x`` and leaves the estimator untouched where
  the bound holds. It keeps the weight sum positive, so the decoding is well posed. The
  modes whose mean is *precision* weighted (reverse KL, eq. 7.10, and the numerical
  decodings) also bound the cancellation of the matrix weights ``alpha_n P_n`` in the
  Loewner order: the scalar bound alone does not stop a via-point with a tiny covariance
  (a huge precision) and a negative weight from sending the mean kilometres away
  (derivation in :mod:`spil.imitation.cancellation`). The decoded mean then satisfies,
  for any point ``z``, ``||mu(x) - z|| <= rho max_n ||mu_n - z||`` (KL) and
  ``<= rho sqrt(kappa_Sigma) max_n ||mu_n - z||`` (reverse KL; ``kappa_Sigma`` the largest
  condition number of the reference covariances, 1 if they are isotropic), whatever the
  scales of the covariances. The bound needs the signs of the explicit ``alpha(x)``, which
  the solver accumulates blockwise; the precision-weighted modes apply it at every query
  by default. The KL mode (whose mean never sees a covariance) checks queries farther
  than ``sqrt(gate / kappa)`` from every training input and any query whose weight sum
  is not positive; ``gate=0`` checks every query.
* *SPD covariances.* A convex combination of the reference covariances (KL, eq. 7.6) or
  precisions (RKL, eq. 7.11) has its eigenvalues inside the interval spanned by the
  reference's eigenvalues. Signed weights can leave it (even to indefinite matrices), so
  predictions are projected back onto that interval widened by a factor ``eig_margin``
  (default 2) by eigenvalue clipping (for eq. 7.5 only the lower bound applies, because
  the spread term legitimately inflates the covariance). Inside the data the projection
  is inactive in practice. Every eigenvalue is also kept at least
  ``REL_EIG_FLOOR = 1e-12`` times the largest (condition number at most ``1e12``), the
  least that survives rounding: every returned covariance passes Cholesky, also with
  via covariances of ``1e-16`` beside a reference in metres. The spread term of (7.5) is a
  difference of second moments and resolves variances only down to about
  ``eps * extent^2``; use ``covariance="approx"`` (7.6) for tiny variances on a wide path.
* *Finite outputs.* ``predict`` raises ``FloatingPointError`` rather than return NaN/inf.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import check_choice, check_int, check_positive, check_real
from spil._util.linalg import clip_spectrum, spd_inverse, symmetrize
from spil.imitation.base import BaseEstimator, check_is_fitted
from spil.imitation.cancellation import (
    REL_EIG_FLOOR,
    amplification_weight,
    blend_to_bound,
    cancellation_margin,
    cap_factors,
    precision_cap,
    precision_ratio,
    scalar_ratio,
    scalar_shrink,
)
from spil.imitation.divergences import BUILTIN, DivergenceSplit
from spil.imitation.kernels import DEFAULT_KAPPA, GaussianKernel, as_inputs, as_kernel
from spil.imitation.numerical_decoding import decode
from spil.imitation.reference import ReferenceTrajectory
from spil.imitation.solvers import make_kernel_weights
from spil.imitation.via_points import ViaPoint, as_via_points
from spil.imitation.via_reach import bound_via_covariances, via_shares

_CLOSED_FORM = ("kl", "rkl")

# Two hard via-points closer than this in ``kappa ||x_i - x_j||^2`` sit at numerically the
# same input: their kernel rows agree to ~1e-8, and the exact system is singular to rounding.
HARD_PAIR_TOL = 1e-8


def _check_hard_pairs(
    old: Sequence[ViaPoint], new: Sequence[ViaPoint], kernel: GaussianKernel
) -> None:
    """Refuse two hard via-points at (numerically) the same input, whatever the solver.

    Two hard constraints at one input either contradict each other or repeat each other;
    the exact solve has no solution (a singular system), and the Nystrom solver, whose hard
    rows are only very heavy, would silently average them. Both solvers refuse the same way.
    """
    hard = [v for v in (*old, *new) if v.is_hard]
    n_old = sum(v.is_hard for v in old)
    if len(hard) < 2:
        return
    x = np.array([v.input for v in hard])
    close = kernel.scaled_sq_distances(x, x) < HARD_PAIR_TOL
    close[np.tril_indices(len(hard))] = False
    close[:n_old, :n_old] = False  # pairs already accepted before
    if close.any():
        i, j = map(int, np.argwhere(close)[0])
        raise ValueError(
            f"two hard via-points (weight=inf) at the same input {hard[i].input.tolist()} and "
            f"{hard[j].input.tolist()}: hard constraints there contradict or repeat each other; "
            "merge them or give one a finite weight"
        )


def _share_coefficients(solver, coef: np.ndarray, n_base: int) -> np.ndarray:
    """Coefficients whose evaluation gives ``[sum_n alpha_n(x), alpha_V(x)]`` in the grown
    system: the constant feature's column of ``coef`` and one indicator per via row."""
    n_all = solver.n_points_
    indicator = np.zeros((n_all, n_all - n_base))
    indicator[n_base:] = np.eye(n_all - n_base)
    via = solver.coefficients(indicator, base_solution=np.zeros((n_base, n_all - n_base)))
    return np.hstack([coef[:, :1], via])


# Default gate of the KL mode (see the ``gate`` parameter).
_KL_GATE = 1e-2


@dataclass(eq=False, repr=False)
class StructuredPredictionEstimator(BaseEstimator):
    """Kernel structured-prediction estimator with f-divergence decoding (Algorithm 2).

    Parameters
    ----------
    kernel : GaussianKernel or float, optional
        The kernel ``k(x, x') = exp(-kappa ||x - x'||^2)``, e.g. ``GaussianKernel(6.0)``
        (thesis 9.1.1: ``kappa = 6``, the default); a number is taken as its ``kappa``.
    reg : float
        Ridge parameter ``lambda`` of eq. (4.9).
    mode : {"kl", "rkl", "jeffreys"} or DivergenceSplit
        Imitation mode (chapter 7). Closed forms for ``"kl"`` and ``"rkl"``; anything else
        is decoded numerically.
    covariance : {"full", "approx"}
        KL mode only: eq. (7.5) (default) or its approximation (7.6).
    solver : {"auto", "exact", "nystrom"}
        Kernel-ridge solver, see :mod:`spil.imitation.solvers` (``"auto"``: exact up to 200
        reference points, Nystrom beyond unless the recording spans so many kernel widths
        that Nystrom would need more than ``N / 4`` inducing points, see
        :func:`spil.imitation.solvers.make_kernel_weights`).
    n_inducing : int, optional
        Nystrom inducing points (default: chosen adaptively until they resolve the kernel,
        see :class:`spil.imitation.solvers.NystromKernelWeights`).
    max_cancellation : float
        Bound ``rho_max >= 1`` on ``||alpha||_1 / sum(alpha)`` (see the module docstring).
    eig_margin : float
        Predicted covariances are kept within ``[l / eig_margin, u * eig_margin]`` where
        ``l, u`` are the extreme eigenvalues of the reference covariances (module docstring).
    gate : float, optional
        Queries with ``kappa * d_min^2 >= gate`` (``d_min``: distance to the nearest
        training input) get the explicit cancellation check. Default (``None``): 0 for the
        precision-weighted modes (every query is checked: the bound of the module
        docstring holds everywhere), ``1e-2`` for ``"kl"`` (whose mean does not depend on
        the covariances; inside the data its scalar ratio is about 1.5-3, and checking
        every query would cost a ``(Q, N)`` weight pass instead of ``(Q, m)``).
    random_state : int
        Seed for inducing-point selection with multi-dimensional inputs.
    max_iter : int
        Numerical decoding only: at most this many Newton iterations per query for each
        mean and each covariance step (>= 1; convergence usually takes under ten). Splits
        decoded from moments solve each step exactly and ignore it.
    n_alternations : int
        Numerical decoding only: number of alternations between the mean step (6.10) at
        fixed covariance and the covariance step (6.11) at fixed mean (>= 1; fewer when the
        iterates stop changing).
    kappa : float
        Convenience for ``kernel=GaussianKernel(kappa)``, the same object, used when
        ``kernel`` is ``None`` (default 6); a non-default ``kappa`` beside a ``kernel`` is an
        error.

    Attributes
    ----------
    kernel_ : GaussianKernel
        The kernel in use (from ``kernel`` or ``kappa``).
    reference_ : ReferenceTrajectory
        The reference, with the via-point rows appended after :meth:`with_via_points`.
    weights_solver_ : ExactKernelWeights, BorderedKernelWeights or NystromKernelWeights
    coef_ : ndarray
        Precomputed solver coefficients of the reference features.
    eig_bounds_ : tuple of float
        Smallest and largest eigenvalue over the reference covariances.
    via_points_ : tuple of ViaPoint
        The via-points added by :meth:`with_via_points` (empty after ``fit``).
    fitted_ : StructuredPredictionEstimator or None
        Precision-weighted modes after :meth:`with_via_points`: the fitted estimator whose
        weights the via-points share (:mod:`spil.imitation.via_reach`); ``None`` otherwise.

    Examples
    --------
    >>> est = StructuredPredictionEstimator(mode="kl").fit(reference)   # doctest: +SKIP
    >>> means, covs = est.predict(np.linspace(0, 1, 200))                 # doctest: +SKIP
    """

    kernel: GaussianKernel | float | None = None
    reg: float = 1e-6
    mode: str | DivergenceSplit = "kl"
    covariance: str = "full"
    solver: str = "auto"
    n_inducing: int | None = None
    max_cancellation: float = 5.0
    gate: float | None = None
    eig_margin: float = 2.0
    random_state: int = 0
    max_iter: int = 500
    n_alternations: int = 5
    kappa: float = DEFAULT_KAPPA

    _fitted_attribute = "coef_"

    # ------------------------------------------------------------------ fitting
    def _resolve_mode(self) -> str | DivergenceSplit:
        mode = self.mode
        if isinstance(mode, DivergenceSplit):
            return mode
        if isinstance(mode, str):
            check_choice(mode, "mode", tuple(BUILTIN))
            return mode if mode in _CLOSED_FORM else BUILTIN[mode]
        raise TypeError(f"mode must be a string or a DivergenceSplit, got {type(mode).__name__}")

    def fit(
        self, reference: ReferenceTrajectory, sample_weight: ArrayLike | None = None
    ) -> StructuredPredictionEstimator:
        """Fit on a reference trajectory; ``sample_weight (N,)`` weighs points as in eq. (6.4)."""
        if not isinstance(reference, ReferenceTrajectory):
            raise TypeError(
                f"reference must be a ReferenceTrajectory, got {type(reference).__name__}"
            )
        self._validate_params()
        solver = make_kernel_weights(
            self.solver,
            reference.n_points,
            self.kernel_,
            self.reg,
            n_inducing=self.n_inducing,
            random_state=self.random_state,
            inputs=reference.inputs,
        ).fit(reference.inputs, sample_weight)
        mu, cov = reference.means, reference.covariances
        eig = np.linalg.eigvalsh(cov)
        # the envelope: a factor ``eig_margin`` beyond the reference's eigenvalue range, so
        # harmless ringing at the ends of the data (where the extremes usually sit) is kept
        eig_bounds = (float(eig.min()) / self.eig_margin, float(eig.max()) * self.eig_margin)
        # Centre the means: the second moments of eq. (7.5) then cancel far less.
        self.center_ = mu.mean(axis=0)
        # precisions are needed by the reverse-KL and the numerical decodings only
        precisions = None if self.mode_ == "kl" else spd_inverse(cov)
        features = self.reference_features(mu, cov, precisions)
        coef = solver.coefficients(features)
        self.fitted_ = None  # an adapted estimator's fitted one (precision-weighted modes)
        return self._set_state(
            reference, solver, self.center_, eig_bounds, precisions, features, coef, coef, ()
        )

    def _set_state(
        self,
        reference,
        solver,
        center,
        eig_bounds,
        precisions,
        features,
        coef,
        base_coef,
        via_points,
    ) -> StructuredPredictionEstimator:
        """Store the learned state (``fit`` and :meth:`with_via_points` build it)."""
        self.reference_ = reference
        self.center_ = center
        self.weights_solver_ = solver
        self.eig_bounds_ = eig_bounds
        self.precisions_ = precisions
        self.features_ = features
        self.via_base_coef_ = base_coef  # the fitted system's coef_ (a via-point update reuses it)
        self.via_points_ = tuple(via_points)
        self.coef_ = coef
        return self

    def _validate_params(self) -> None:
        """Check every hyperparameter (naming it) and derive ``kernel_``, ``mode_``, ``gate_``."""
        self.kernel_ = as_kernel(self.kernel, self.kappa)
        check_positive(self.reg, "reg")
        check_choice(self.covariance, "covariance", ("full", "approx"))
        check_real(self.max_cancellation, "max_cancellation", minimum=1.0)
        self.gate_ = (
            (_KL_GATE if self.mode == "kl" else 0.0)
            if self.gate is None
            else check_positive(self.gate, "gate", allow_zero=True)
        )
        check_real(self.eig_margin, "eig_margin", minimum=1.0)
        check_int(self.max_iter, "max_iter")
        check_int(self.n_alternations, "n_alternations")
        check_int(self.random_state, "random_state", minimum=0)
        if self.n_inducing is not None:
            check_int(self.n_inducing, "n_inducing")
        self.mode_ = self._resolve_mode()

    def reference_features(
        self, means: ArrayLike, covariances: ArrayLike, precisions: ArrayLike | None = None
    ) -> np.ndarray:
        """The per-point features ``F (N, P)`` whose ``alpha``-weighted sums decode a prediction.

        KL: ``[1, mu_c, Sigma (+ mu_c mu_c^T for eq. 7.5)]``; RKL: ``[1, P, P mu_c]`` with
        ``mu_c = mu - center_`` and ``P = Sigma^{-1}`` (``precisions`` if already known).
        Via-point updates append rows built here to ``features_``.
        """
        mu_c = np.asarray(means, dtype=float) - self.center_
        cov = np.asarray(covariances, dtype=float)
        n, d = mu_c.shape
        if self.mode_ == "rkl":
            prec = spd_inverse(cov) if precisions is None else np.asarray(precisions, dtype=float)
            pm = np.einsum("nij,nj->ni", prec, mu_c)
            feats = [np.ones((n, 1)), prec.reshape(n, d * d), pm]
        elif self.mode_ == "kl" and self.covariance == "full":
            second = cov + mu_c[:, :, None] * mu_c[:, None, :]
            feats = [np.ones((n, 1)), mu_c, second.reshape(n, d * d)]
        else:
            feats = [np.ones((n, 1)), mu_c, cov.reshape(n, d * d)]
        return np.concatenate(feats, axis=1)

    def with_via_points(
        self, via_points: ViaPoint | Sequence[ViaPoint]
    ) -> StructuredPredictionEstimator:
        """A new estimator that also passes ``via_points`` (Algorithm 1, eqs. 6.4-6.6).

        Every via-point is one extra weighted row of the kernel system, so it grows to
        ``(N + J) x (N + J)``, never to ``N' x N'``, and nothing is refitted
        (``solver.extended``): the exact solver borders its fitted Cholesky factor (``O(N^2
        J)``; coefficients in ``O(N J P)``), the Nystrom solver adds each via input as an
        inducing input. Adding via-points to an adapted estimator borders again.

        Regulariser decision: the via rows get ``c / w_j`` with ``c`` the fitted model's
        regulariser (``N lambda`` for an unweighted fit), not ``N' lambda`` with
        ``N' = N + sum_j w_j`` as (6.6) reads, which would re-regularise the whole reference
        (and makes ``w_j = inf`` meaningless). The adapted KL estimator equals a full refit
        with ``sample_weight = [1, ..., 1, w_1, ..., w_J]`` and ``reg = lambda N / N'``
        (tested). The precision-weighted modes (reverse KL, the numerical decodings) deviate
        (:mod:`spil.imitation.via_reach`): each via-point's precision is bounded by the
        prediction it corrects, and the via-points take a share of the weight at the query
        (their weights in the grown system, normalised, non-negative, truncated beyond three
        kernel widths) beside the fitted estimator's own weights, scaled. See
        :mod:`spil.imitation.via_points` for how a weight and a covariance enter.

        Parameters
        ----------
        via_points : ViaPoint or sequence of ViaPoint
            Positions at inputs ``x_j`` (velocities need
            :class:`spil.imitation.adaptation.kinematic.KinematicEstimator`). A via-point
            without a covariance gets this estimator's prediction at ``x_j``. With the
            Nystrom solver a hard via-point (``weight = inf``) is a row of weight
            ``NYSTROM_HARD_WEIGHT * N'`` (that solver keeps the weighted least-squares form).

        Returns
        -------
        StructuredPredictionEstimator
            A new estimator predicting from ``D u D_v``; ``self`` is not modified. Its
            ``via_points_`` lists all via-points so far (as given); its ``reference_`` has
            the via rows as decoded (in the precision-weighted modes, with the bounded
            covariances).

        Raises
        ------
        NotFittedError
            Before ``fit``.
        ValueError
            On a velocity, mismatched dimensions, or two hard via-points at one input.
        """
        check_is_fitted(self)
        vps = self._checked_via_points(via_points)
        # (shapes are checked: np.array stacks them like np.stack, with less overhead)
        x_new = np.array([v.input for v in vps])
        mu_new = np.array([v.position for v in vps])
        cov_new = self._via_covariances(vps, x_new)
        solver = self.weights_solver_.extended(x_new, np.array([v.weight for v in vps]))
        features = np.vstack([self.features_, self.reference_features(mu_new, cov_new)])
        coef = solver.coefficients(features, base_solution=self.via_base_coef_)
        precisions = self.precisions_
        if precisions is not None:
            precisions = np.concatenate([precisions, spd_inverse(cov_new)])
        eig = np.linalg.eigvalsh(cov_new)
        margin = float(self.eig_margin)
        lo, hi = self.eig_bounds_
        eig_bounds = (min(lo, float(eig.min()) / margin), max(hi, float(eig.max()) * margin))
        out = type(self)(**self.get_params())
        out._validate_params()
        out.kernel_ = self.kernel_  # the one object its solver holds too
        out.fitted_ = None
        if precisions is not None:  # the shares of spil.imitation.via_reach
            out._share_with(self if self.fitted_ is None else self.fitted_, solver, coef)
        return out._set_state(
            self.reference_.with_points(x_new, mu_new, cov_new),
            solver,
            self.center_,
            eig_bounds,
            precisions,
            features,
            coef,
            self.via_base_coef_,
            self.via_points_ + tuple(vps),
        )

    def _share_with(self, fitted: StructuredPredictionEstimator, solver, coef) -> None:
        """Decode from the fitted estimator's weights shared with the via rows of ``solver``."""
        self.fitted_ = fitted
        self.share_coef_ = _share_coefficients(solver, coef, fitted.reference_.n_points)

    def _fitted(self) -> StructuredPredictionEstimator:
        if self.fitted_ is None:
            raise RuntimeError("only adapted precision-weighted estimators share weights")
        return self.fitted_

    def _checked_via_points(self, via_points) -> list[ViaPoint]:
        """Position-only via-points of this estimator's dimensions, no two hard at one input."""
        ref = self.reference_
        vps = as_via_points(via_points)
        if any(v.velocity is not None for v in vps):
            raise ValueError(
                "StructuredPredictionEstimator predicts positions only; use "
                "spil.imitation.adaptation.kinematic.KinematicEstimator for via-velocities"
            )
        as_via_points(vps, input_dim=ref.input_dim, output_dim=ref.output_dim)
        _check_hard_pairs(self.via_points_, vps, self.kernel_)
        return vps

    def _via_covariances(self, vps: list[ViaPoint], x_new: np.ndarray) -> np.ndarray:
        """The via-points' covariances ``(J, D, D)`` as decoded.

        Given, else the current prediction at ``x_j``; in the precision-weighted modes then
        bounded by that prediction (:func:`~spil.imitation.via_reach.bound_via_covariances`).
        """
        missing = [i for i, v in enumerate(vps) if v.covariance is None]
        bound = self.mode_ != "kl"
        # one query per via-point that needs the prediction, at already validated inputs
        if len(missing) == len(vps):
            return self._predict(x_new)[1]
        d = self.reference_.output_dim
        cov = np.empty((len(vps), d, d))
        predicted = None
        if bound:
            predicted = self._predict(x_new)[1]
            cov[missing] = predicted[missing]
        elif missing:
            cov[missing] = self._predict(x_new[missing])[1]
        for i, v in enumerate(vps):
            if v.covariance is not None:
                cov[i] = v.covariance
        return cov if predicted is None else bound_via_covariances(cov, predicted)

    # --------------------------------------------------------------- prediction
    def weights(self, inputs: ArrayLike) -> np.ndarray:
        """Kernel-ridge weights ``alpha(x)`` of eq. (4.9)/(6.6), shape ``(Q, N)``."""
        check_is_fitted(self)
        return self.weights_solver_.weights(self._queries(inputs))

    def _queries(self, inputs) -> np.ndarray:
        return as_inputs(inputs, "inputs", dim=self.reference_.input_dim)

    def _precision_block(self, f: np.ndarray) -> np.ndarray:
        """The ``sum alpha_n P_n`` block ``(Q, D, D)`` of reverse-KL feature sums ``(Q, P)``."""
        d = self.reference_.output_dim
        return f[:, 1 : 1 + d * d].reshape(-1, d, d)

    def _precision_tops(self) -> np.ndarray:
        """``u_n = lambda_max(P_n)`` of every reference row (via-points included), ``(N,)``."""
        return np.linalg.eigvalsh(self.precisions_)[:, -1]

    def _cap_schedule(self, a_pos, a_neg, pos_sum, neg_sum, c):
        """``(theta_a, needs_cap)`` per query: the amplification weight of the precision cap
        and where a cap is needed at all (amplified, or beyond the bound ``rho``)."""
        lam = precision_ratio(a_pos, a_neg)
        theta0 = amplification_weight(lam, scalar_ratio(pos_sum, neg_sum, c))
        r = cancellation_margin(self.max_cancellation)
        return theta0, (theta0 > 0) | (lam > r * (1.0 + 1e-12))

    def _blend(self, a_pos, neg0, neg1, theta0) -> np.ndarray:
        """``max(theta_a, theta_rho)`` of :mod:`~spil.imitation.cancellation`."""
        r = cancellation_margin(self.max_cancellation)
        return blend_to_bound(a_pos, neg0, neg1, r, theta0)

    def _weighted_sums(self, q: np.ndarray) -> np.ndarray:
        """Rescaled ``alpha(x)^T F`` for every query, with the cancellation bounds applied.

        The bounded sums ``(a^+ - c a^-)^T F = a^+ F - c a^- F`` only need the sums over the
        positive and negative parts of ``alpha``, which the solver accumulates in blocks
        (:meth:`~spil.imitation.solvers.ExactKernelWeights.signed_sums`): memory stays bounded
        however many queries and reference points there are. Summing the parts separately
        is also the accurate way: no large positive and negative terms cancel inside the
        precomputed coefficients when the features span many decades (a via-point
        precision next to the reference's). In the reverse-KL mode, queries where the
        precisions amplify the cancellation get a second pass with the precision cap of
        :mod:`spil.imitation.cancellation`.
        """
        # q is validated by the caller (predict)
        solver = self.weights_solver_
        vals, log_scale = solver._evaluate_checked(q, self.coef_, rescaled=True)
        check = ~(vals[:, 0] > 0)
        check |= self.kernel_.kappa * solver.nearest_sq_distance(q, log_scale) >= self.gate_
        if not check.any():
            return vals
        qc = q[check]
        pos_sum, neg_sum, pos_f, neg_f = solver.signed_sums(qc, self.features_)
        c = scalar_shrink(pos_sum, neg_sum, float(self.max_cancellation))
        if self.mode_ == "rkl":
            a_pos = self._precision_block(pos_f)
            a_neg = c[:, None, None] * self._precision_block(neg_f)
            theta0, bad = self._cap_schedule(a_pos, a_neg, pos_sum, neg_sum, c)
            if bad.any():
                cap = (precision_cap(a_pos[bad], pos_sum[bad]), self._precision_tops())
                capped = solver.signed_sums(qc[bad], self.features_, neg_cap=cap)[3]
                theta = self._blend(
                    a_pos[bad],
                    a_neg[bad],
                    c[bad, None, None] * self._precision_block(capped),
                    theta0[bad],
                )[:, None]
                neg_f[bad] = (1.0 - theta) * neg_f[bad] + theta * capped
        vals[check] = pos_f - c[:, None] * neg_f
        return vals

    def _shares(self, q: np.ndarray) -> np.ndarray:
        """The via-points' shares ``omega (Q, J)`` of the weight at ``q``
        (:func:`~spil.imitation.via_reach.via_shares`; precision-weighted modes only)."""
        both, _ = self.weights_solver_._evaluate_checked(q, self.share_coef_, rescaled=True)
        n_base = self._fitted().reference_.n_points
        return via_shares(self.kernel_, self.reference_.inputs[n_base:], q, both[:, 1:], both[:, 0])

    def _shared_sums(self, q: np.ndarray) -> np.ndarray:
        """Feature sums of the weights ``[(1 - sum omega) beta^0; omega]`` of
        :mod:`spil.imitation.via_reach` (the first column, their total, is one)."""
        fitted = self._fitted()
        ref = fitted._weighted_sums(q)
        omega = self._shares(q)
        rest = 1.0 - omega.sum(axis=1, keepdims=True)
        return rest * (ref / ref[:, :1]) + omega @ self.features_[fitted.reference_.n_points :]

    def _effective_weights(self, q: np.ndarray) -> np.ndarray:
        """Normalised, cancellation-bounded weights, shape ``(Q, N)`` (scalar bound and
        precision cap of :mod:`spil.imitation.cancellation`; with via-points in the
        precision-weighted modes, the shared weights of :mod:`spil.imitation.via_reach`)."""
        if self.fitted_ is not None:
            omega = self._shares(q)
            rest = 1.0 - omega.sum(axis=1, keepdims=True)
            return np.hstack([rest * self._fitted()._effective_weights(q), omega])
        alpha = self.weights_solver_.weights(q, rescaled=True)
        pos = np.maximum(alpha, 0.0)
        neg = pos - alpha
        pos_sum, neg_sum = pos.sum(axis=1), neg.sum(axis=1)
        c = scalar_shrink(pos_sum, neg_sum, float(self.max_cancellation))
        p_n = self.precisions_
        a_pos = np.einsum("qn,nij->qij", pos, p_n)
        a_neg = c[:, None, None] * np.einsum("qn,nij->qij", neg, p_n)
        theta0, bad = self._cap_schedule(a_pos, a_neg, pos_sum, neg_sum, c)
        if bad.any():
            capped = neg[bad] * cap_factors(
                precision_cap(a_pos[bad], pos_sum[bad]), self._precision_tops()
            )
            theta = self._blend(
                a_pos[bad],
                a_neg[bad],
                c[bad, None, None] * np.einsum("qn,nij->qij", capped, p_n),
                theta0[bad],
            )[:, None]
            neg[bad] = (1.0 - theta) * neg[bad] + theta * capped
        alpha = pos - c[:, None] * neg
        return alpha / alpha.sum(axis=1, keepdims=True)

    def predict(
        self, inputs: ArrayLike, return_cov: bool = True
    ) -> tuple[np.ndarray, np.ndarray] | np.ndarray:
        """Predict means ``(Q, D)`` and SPD covariances ``(Q, D, D)`` at ``(Q,)``/``(Q, D_in)``."""
        check_is_fitted(self)
        mean, cov = self._predict(self._queries(inputs))
        return (mean, cov) if return_cov else mean

    def _predict(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`predict` at already validated queries ``q (Q, D_in)``."""
        if isinstance(self.mode_, DivergenceSplit):
            mean, cov = self._predict_generic(q, self.mode_)
        else:
            mean, cov = self._predict_closed_form(q)
        if not (np.isfinite(mean).all() and np.isfinite(cov).all()):
            raise FloatingPointError("prediction produced non-finite values")
        return mean, cov

    def _predict_closed_form(self, q: np.ndarray):
        d = self.reference_.output_dim
        vals = self._weighted_sums(q) if self.fitted_ is None else self._shared_sums(q)
        s = vals[:, :1]
        lo, hi = self.eig_bounds_
        if self.mode_ == "kl":
            ratios = vals[:, 1:] / s
            mean_c = ratios[:, :d]
            mats = ratios[:, d:].reshape(-1, d, d)
            if self.covariance == "full":
                mats = mats - mean_c[:, :, None] * mean_c[:, None, :]  # eq. (7.5)
                hi = np.inf
            return mean_c + self.center_, clip_spectrum(mats, lo, hi, REL_EIG_FLOOR)
        # eq. (7.10)-(7.11) with the precision-weighted cancellation bounded, so the averaged
        # precision S / s is positive definite: the mean is exactly S^{-1} sum alpha_n P_n mu_n,
        # the covariance its inverse projected onto the reference's eigenvalue range.
        prec = self._precision_block(vals) / s[:, :, None]
        pw, v = np.linalg.eigh(symmetrize(prec))
        pm = vals[:, 1 + d * d :] / s
        pw_mean = np.maximum(pw, np.finfo(float).tiny + 1e-300 * pw[:, -1:])
        inv_mean = (v / pw_mean[:, None, :]) @ np.swapaxes(v, 1, 2)
        mean_c = np.einsum("qij,qj->qi", inv_mean, pm)
        with np.errstate(divide="ignore"):
            w = 1.0 / np.clip(pw, 1.0 / hi, 1.0 / lo)
        w = np.maximum(w, REL_EIG_FLOOR * w.max(axis=1, keepdims=True))
        cov = symmetrize((v * w[:, None, :]) @ np.swapaxes(v, 1, 2))
        return mean_c + self.center_, cov

    def _predict_generic(self, q: np.ndarray, split: DivergenceSplit):
        """The numerical decoding (6.10)-(6.11) of :mod:`spil.imitation.numerical_decoding`."""
        ref = self.reference_
        return decode(
            split,
            self._effective_weights(q),
            ref.means,
            ref.covariances,
            self.precisions_,
            self.center_,
            self.eig_bounds_,
            self.n_alternations,
            self.max_iter,
        )
