"""Kernel-ridge weight solvers for the structured-prediction estimator.

Both solvers compute the input-dependent weights of eq. (4.9),
``alpha(x) = (K + N lambda I)^{-1} k_x``, generalised to per-point weights
``w_n`` (via-points, eqs. 6.4-6.6) in the symmetric form

    alpha(x) = (K + N' lambda W^{-1})^{-1} k_x,      N' = sum_n w_n,

which is algebraically the thesis's row-weighted system ``(K' + N' lambda I)^{-1} k'_x``
(``(WK + cI)^{-1} W = (K + c W^{-1})^{-1}``) but keeps the matrix symmetric so a
Cholesky factor applies.

The estimator never needs ``alpha(x)`` itself, only ``alpha(x)^T F`` for a fixed
matrix of reference features ``F (N, P)`` (means, covariances, precisions). So the
solvers precompute ``coefficients(F)`` once at fit time and evaluating a batch of
queries costs one kernel matrix against the training (or inducing) inputs and one
matrix product: no linear solve per query.

- :class:`ExactKernelWeights`: dense Cholesky of the ``N x N`` system, ``O(N^3)``.
  The reference option.
- :class:`NystromKernelWeights`: Nystrom approximation with ``m`` inducing inputs
  (Rudi, Carratino & Rosasco 2017, "FALKON"), ``O(N m^2)`` time and ``O(N m)``
  memory (the ``N x r`` feature matrix, ``r <= m`` the numerical rank). The Gaussian
  kernel on a trajectory's inputs has very low numerical rank,
  so a few dozen inducing points reproduce the exact solve to many digits. The rank grows
  with the recording's length in kernel widths, and so does the adaptive inducing set;
  the ``"auto"`` choice of :func:`make_kernel_weights` falls back to the exact solve where
  Nystrom would no longer be cheaper.
"""

from __future__ import annotations

import warnings
from typing import NoReturn

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array, as_sample_weight, check_int, check_positive
from spil.imitation.base import BaseEstimator, check_is_fitted
from spil.imitation.bordered import BorderedSystem
from spil.imitation.kernels import DEFAULT_KAPPA, GaussianKernel, as_inputs, as_kernel

# Default bytes the adaptive Nystrom inducing set may use, and the least it may grow to.
DEFAULT_MEMORY_BUDGET = float(2**30)
MIN_INDUCING_CAP = 1024
# Weights formed at a time by :meth:`signed_sums` (2 MB of float64), and its query chunk.
DEFAULT_BLOCK_ELEMENTS = 2**18
_QUERY_CHUNK = 1024

# The Nystrom solver keeps the thesis's weighted least-squares form, in which a hard
# constraint is a limit; an added row of weight inf gets this multiple of the fitted N'.
NYSTROM_HARD_WEIGHT = 1e8

# Gram-Schmidt residual (squared RKHS norm, kernel has k(x, x) = 1) below which an added
# input is already represented by the inducing inputs and gets no feature of its own.
_NEW_FEATURE_TOL = 1e-10


class _KernelWeightsBase(BaseEstimator):
    """Shared validation and bookkeeping; subclasses implement the linear algebra.

    Hyperparameters are validated in ``fit`` (see :mod:`spil.imitation.base`).
    """

    _fitted_attribute = "inputs_"

    def __init__(self, kernel: GaussianKernel | float = DEFAULT_KAPPA, reg: float = 1e-6) -> None:
        self.kernel = kernel
        self.reg = reg

    def _validate_params(self) -> None:
        if self.kernel is None:  # no kappa= convenience here: None would mean a silent default
            raise TypeError("kernel must be a GaussianKernel or a number (its kappa), got None")
        self.kernel_ = as_kernel(self.kernel)
        check_positive(self.reg, "reg")

    def _prepare(self, inputs, sample_weight) -> None:
        self._validate_params()
        x = as_inputs(inputs, "inputs")
        n = x.shape[0]
        w = as_sample_weight(sample_weight, n)
        self.inputs_ = x
        self.sample_weight_ = w
        # N' of eq. (6.6): the number of points once each is repeated w_n times.
        self.reg_scale_ = float(w.sum())
        self.n_points_ = n

    def _gram(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """The kernel matrix ``k(a_i, b_j)``, shape ``(n, m)``, of validated inputs."""
        return self.kernel_.matrix(a, b)

    def _check_added(self, inputs, weights) -> tuple[np.ndarray, np.ndarray]:
        """Validated rows for :meth:`extended`: inputs ``(J, D_in)`` and weights ``(J,)``."""
        check_is_fitted(self)
        x = as_inputs(inputs, "inputs", dim=self.inputs_.shape[1])
        w = as_float_array(weights, "weights", ndim=(0, 1), finite=False)
        w = np.broadcast_to(w, (x.shape[0],)) if w.ndim == 0 else w
        if w.shape != (x.shape[0],):
            raise ValueError(f"weights must have shape (J,) = ({x.shape[0]},), got {w.shape}")
        if not np.all(w > 0):  # also refuses NaN
            raise ValueError("weights must be > 0 (np.inf for a hard constraint)")
        return x, np.asarray(w, dtype=float)

    def _check_queries(self, queries) -> np.ndarray:
        check_is_fitted(self)
        return as_inputs(queries, "queries", dim=self.inputs_.shape[1])

    # -- what each solver implements ---------------------------------------------------
    def weights(self, queries: ArrayLike, rescaled: bool = False) -> np.ndarray:
        """The weights ``alpha(x_q)``, shape ``(Q, N)`` (row-rescaled if ``rescaled``)."""
        raise NotImplementedError

    def coefficients(
        self, targets: ArrayLike, base_solution: ArrayLike | None = None
    ) -> np.ndarray:
        """Coefficients of ``targets (N, P)`` that :meth:`evaluate` turns into
        ``alpha(x_q)^T F``."""
        raise NotImplementedError

    def _basis_inputs(self) -> np.ndarray:
        """The inputs the kernel is evaluated against (training or inducing inputs)."""
        raise NotImplementedError

    def _features_to_output(self, kq: np.ndarray) -> np.ndarray:
        """The kernel row block ``kq`` in the basis the coefficients are expressed in."""
        raise NotImplementedError

    def _check_targets(self, targets) -> np.ndarray:
        check_is_fitted(self)
        f = as_float_array(targets, "targets", ndim=(1, 2))
        if f.ndim == 1:
            f = f[:, None]
        if f.shape[0] != self.n_points_:
            raise ValueError(
                f"targets must have shape (N, P) = ({self.n_points_}, P), got {f.shape}"
            )
        return f

    def nearest_sq_distance(
        self, queries: ArrayLike, log_scale: np.ndarray | None = None
    ) -> np.ndarray:
        """Squared distance from each query to its nearest training input, shape ``(Q,)``.

        ``log_scale``, the one :meth:`evaluate` returned for the same queries, lets solvers
        whose kernel basis is the training inputs (:class:`ExactKernelWeights`) read the
        distance off it (``log_scale = kappa d_min^2``) instead of searching; others
        ignore it.
        """
        q = self._check_queries(queries)
        x = self.inputs_
        if x.shape[1] == 1:
            if not hasattr(self, "_sorted_inputs"):
                self._sorted_inputs = np.sort(x[:, 0])
            srt = self._sorted_inputs
            pos = np.clip(np.searchsorted(srt, q[:, 0]), 1, len(srt) - 1) if len(srt) > 1 else 0
            d = np.abs(q[:, 0] - srt[np.atleast_1d(pos)])
            if len(srt) > 1:
                d = np.minimum(d, np.abs(q[:, 0] - srt[pos - 1]))
            return d * d
        if not hasattr(self, "_tree"):
            from scipy.spatial import KDTree

            self._tree = KDTree(x)
        d, _ = self._tree.query(q)
        return d * d

    def signed_sums(
        self,
        queries: ArrayLike,
        targets: ArrayLike,
        max_elements: int = DEFAULT_BLOCK_ELEMENTS,
        neg_cap: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Sums over the positive and the negative part of the rescaled weights.

        With ``alpha = weights(queries, rescaled=True)`` split as ``alpha = a^+ - a^-``
        (both parts non-negative), returns ``(sum_n a^+_n, sum_n a^-_n, a^+ F, a^- F)`` of
        shapes ``(Q,), (Q,), (Q, P), (Q, P)`` for ``F = targets (N, P)``. This is what a
        rescaling of the negative part needs (the estimator's bounded cancellation),
        computed without the ``(Q, N)`` weight matrix: queries are processed in chunks of
        about ``max_elements`` weights, so the memory beyond the inputs is
        ``O(max_elements + Q P)``.

        ``neg_cap = (ell (Q,), u (N,))`` multiplies each negative weight by
        ``min(1, ell_q / u_n)`` before summing (the precision cap of
        :mod:`spil.imitation.cancellation`).
        """
        q = self._check_queries(queries)
        f = self._check_targets(targets)
        step = max(1, int(max_elements) // self.n_points_)
        out = _signed_accumulators(q.shape[0], f.shape[1])
        for start in range(0, q.shape[0], step):
            rows = slice(start, start + step)
            _accumulate_signed(self.weights(q[rows], rescaled=True), f, out, rows, neg_cap=neg_cap)
        return out

    def apply(self, queries: ArrayLike, targets: ArrayLike) -> np.ndarray:
        """``alpha(x_q)^T F`` for every query: shape ``(Q, P)``."""
        return self.evaluate(queries, self.coefficients(targets))[0] * 1.0

    def evaluate(
        self, queries: ArrayLike, coef: np.ndarray, rescaled: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """Evaluate precomputed coefficients at queries.

        Returns ``(values, log_scale)``. With ``rescaled=False`` the values are
        ``alpha(x_q)^T F`` and ``log_scale`` is zero. With ``rescaled=True`` every row is
        multiplied by the positive factor ``exp(log_scale_q)`` that makes the largest
        kernel entry of that row equal to one, so ratios of two outputs stay finite
        for queries far outside the training inputs (where the plain kernel underflows).
        """
        return self._evaluate_checked(self._check_queries(queries), coef, rescaled)

    def _evaluate_checked(self, q: np.ndarray, coef: np.ndarray, rescaled: bool):
        """:meth:`evaluate` at already validated queries ``q (Q, D_in)``."""
        kq, log_scale = self.kernel_.rescaled(q, self._basis_inputs())
        values = self._features_to_output(kq) @ coef
        if not rescaled:
            values = values * np.exp(-log_scale)[:, None]
            log_scale = np.zeros_like(log_scale)
        return values, log_scale


class ExactKernelWeights(_KernelWeightsBase):
    """Exact kernel-ridge weights by one dense Cholesky factorisation (eqs. 4.9, 6.6).

    Parameters
    ----------
    kernel : GaussianKernel or float
        The kernel ``k(x, x') = exp(-kappa ||x - x'||^2)`` (a number is its ``kappa``).
    reg : float
        Ridge parameter ``lambda``; the system is ``K + N' lambda W^{-1}``.
    """

    def fit(self, inputs: ArrayLike, sample_weight: ArrayLike | None = None) -> ExactKernelWeights:
        self._prepare(inputs, sample_weight)
        x = self.inputs_
        gram = self._gram(x, x)
        gram[np.diag_indices_from(gram)] += self.reg_scale_ * self.reg / self.sample_weight_
        self.cho_ = sla.cho_factor(gram, lower=True, check_finite=False)
        return self

    def _basis_inputs(self) -> np.ndarray:
        return self.inputs_

    def _features_to_output(self, kq: np.ndarray) -> np.ndarray:
        return kq

    def nearest_sq_distance(
        self, queries: ArrayLike, log_scale: np.ndarray | None = None
    ) -> np.ndarray:
        """Squared distance from each query to its nearest training input, shape ``(Q,)``
        (``log_scale / kappa`` when the ``log_scale`` of :meth:`evaluate` is given)."""
        if log_scale is None:
            return super().nearest_sq_distance(queries)
        return self.kernel_.sq_distance_from_log_scale(log_scale)

    def coefficients(
        self, targets: ArrayLike, base_solution: ArrayLike | None = None
    ) -> np.ndarray:
        """``(K + N' lambda W^{-1})^{-1} F``, shape ``(N, P)``.

        ``base_solution`` is the hint systems grown by :meth:`extended` use (the solution
        for the originally fitted rows); a fitted system has nothing to reuse and ignores it.
        """
        return sla.cho_solve(self.cho_, self._check_targets(targets), check_finite=False)

    def extended(self, inputs: ArrayLike, weights: ArrayLike) -> BorderedKernelWeights:
        """This system grown by rows at ``inputs (J, D_in)`` counted ``weights (J,)`` times.

        The rows enter the weighted system of eq. (6.6) with regularisers ``c / w_j``,
        ``c = N' lambda`` the fitted one (0 for ``w_j = inf``, a hard constraint). The fitted
        Cholesky factor is bordered, never refactorised
        (:class:`~spil.imitation.bordered.BorderedSystem`): ``O(N^2 J)``. ``self`` is not
        modified.

        Raises
        ------
        ValueError
            On bad shapes or weights, or if the grown system is singular (e.g. two hard
            rows at one input).
        """
        x_new, w_new = self._check_added(inputs, weights)
        return BorderedKernelWeights._grow(
            self, BorderedSystem(self.cho_), self.n_points_, np.zeros(0), x_new, w_new
        )

    def weights(self, queries: ArrayLike, rescaled: bool = False) -> np.ndarray:
        """The weights ``alpha(x_q)`` of eq. (4.9)/(6.6), shape ``(Q, N)``."""
        q = self._check_queries(queries)
        kq, log_scale = self.kernel_.rescaled(q, self.inputs_)
        alpha = sla.cho_solve(self.cho_, kq.T, check_finite=False).T
        return alpha if rescaled else alpha * np.exp(-log_scale)[:, None]


class BorderedKernelWeights(ExactKernelWeights):
    """Exact kernel-ridge weights of a fitted system grown by weighted rows (eq. 6.6).

    Built by :meth:`ExactKernelWeights.extended` (and grown again by its own
    :meth:`extended`); it has the interface of :class:`ExactKernelWeights` over the
    ``N + J`` inputs (``coefficients``, ``weights``, ``evaluate``, ``apply``,
    ``nearest_sq_distance``) but solves through the fitted factor and a ``J x J`` Schur
    complement.

    Attributes
    ----------
    system_ : BorderedSystem
    n_base_ : int
        ``N``, the number of rows of the originally fitted system.
    row_reg_ : ndarray, shape (J,)
        The regularisers of the added rows.
    """

    system_: BorderedSystem
    n_base_: int
    row_reg_: np.ndarray

    def fit(  # noqa: D102
        self, inputs: ArrayLike, sample_weight: ArrayLike | None = None
    ) -> NoReturn:
        raise TypeError(
            "BorderedKernelWeights is built with ExactKernelWeights.extended(), not fit"
        )

    @classmethod
    def _grow(cls, solver, system, n_base, old_row_reg, x_new, w_new) -> BorderedKernelWeights:
        c = solver.reg_scale_ * solver.reg
        hard = np.isinf(w_new)
        row_reg = np.where(hard, 0.0, c / np.where(hard, 1.0, w_new))
        x_all = solver.inputs_
        corner = solver._gram(x_new, x_new) + np.diag(row_reg)
        border = solver._gram(x_all, x_new)
        out = cls(solver.kernel, solver.reg)
        out.kernel_ = solver.kernel_
        out.system_ = system.extend(border[:n_base], border[n_base:], corner)
        out.n_base_ = n_base
        out.inputs_ = np.vstack([x_all, x_new])
        out.sample_weight_ = solver.sample_weight_  # of the N fitted rows
        out.reg_scale_ = solver.reg_scale_
        out.row_reg_ = np.concatenate([old_row_reg, row_reg])
        out.n_points_ = out.inputs_.shape[0]
        return out

    def extended(self, inputs: ArrayLike, weights: ArrayLike) -> BorderedKernelWeights:
        """As :meth:`ExactKernelWeights.extended`: the Schur factor is bordered again."""
        x_new, w_new = self._check_added(inputs, weights)
        return self._grow(self, self.system_, self.n_base_, self.row_reg_, x_new, w_new)

    def coefficients(
        self, targets: ArrayLike, base_solution: ArrayLike | None = None
    ) -> np.ndarray:
        """``A'^{-1} F`` for ``F (N + J, P)``; ``base_solution = A^{-1} F[:N]`` (the fitted
        system's solution) makes it ``O(N J P)``."""
        f = self._check_targets(targets)
        base = None if base_solution is None else np.asarray(base_solution, dtype=float)
        return self.system_.solve(f, base_solution=base)

    def weights(self, queries: ArrayLike, rescaled: bool = False) -> np.ndarray:
        """The weights ``alpha'(x_q)`` of eq. (6.6), shape ``(Q, N + J)``."""
        q = self._check_queries(queries)
        kq, log_scale = self.kernel_.rescaled(q, self.inputs_)
        alpha = self.system_.solve(kq.T).T
        return alpha if rescaled else alpha * np.exp(-log_scale)[:, None]


class NystromKernelWeights(_KernelWeightsBase):
    """Nystrom-approximated kernel-ridge weights with ``m`` inducing inputs.

    The regression function is restricted to the span of ``k(., z_j)`` for inducing
    inputs ``z_1..z_m``. With the eigendecomposition ``K_mm = U diag(s) U^T`` (numerically
    null directions dropped) the feature map ``phi(x) = diag(s)^{-1/2} U^T k_m(x)`` turns
    the problem into an ``r``-dimensional ridge regression,

        beta = (Phi^T W Phi + N' lambda I)^{-1} Phi^T W F,   f(x) = phi(x)^T beta,

    which is the Nystrom KRR estimator (Rudi et al. 2015, 2017). The ``N x r`` feature
    matrix ``Phi (N, r)`` is built in blocks and kept, ``O(N r)`` memory.

    Parameters
    ----------
    kernel, reg
        As for :class:`ExactKernelWeights`.
    n_inducing : int or None
        Number of inducing inputs ``m`` (capped at ``N``). ``None`` (default) chooses it
        adaptively: start at 64 and double until the numerical rank of ``K_mm`` is below
        0.8 ``m`` (the inducing set then resolves every direction the kernel can represent
        at this precision). The ``m`` this needs grows with the extent of the inputs in
        kernel widths: about ``4.4 T sqrt(kappa)`` for a recording of duration ``T``
        (``rank_tol = 1e-13``), so a few dozen for a 5-s letter but several thousand for a
        400-s recording. The growth stops at ``N`` (all inputs are inducing, the solve is
        then the exact kernel ridge regression) or at the largest ``m`` allowed by
        ``memory_budget``, whichever is smaller, but never below 1024. If it stops there
        with the kernel still unresolved, a :class:`UserWarning` naming ``n_inducing`` is
        emitted: predictions are then a coarser approximation of the exact solve. An
        explicit ``n_inducing`` is used as given, without the check.
    random_state : int
        Seed for choosing inducing inputs when the input dimension exceeds one (for 1-D
        inputs they are the ``m`` evenly spaced order statistics, endpoints included).
    rank_tol : float
        Relative eigenvalue threshold below which directions of ``K_mm`` are dropped.
    block_size : int
        Rows of the kernel matrix against the inducing inputs formed at a time.
    memory_budget : float
        Bytes the adaptive choice of ``m`` may spend on the ``N x m`` feature matrix and the
        ``m x m`` eigendecomposition, ``8 (N m + 3 m^2)`` (default 1 GiB).

    Attributes
    ----------
    inducing_ : ndarray, shape (m, D_in)
        The inducing inputs.
    saturated_ : bool
        Whether the inducing set resolves the kernel (numerical rank of ``K_mm`` below
        0.8 ``m``, or every training input inducing).

    Notes
    -----
    When the adaptive ``m`` approaches ``N`` (long recordings at a narrow kernel) the
    ``O(m^3)`` eigendecomposition costs more than the exact ``O(N^3)`` Cholesky solve:
    :class:`ExactKernelWeights` is then both exact and faster.
    """

    def __init__(
        self,
        kernel: GaussianKernel | float = DEFAULT_KAPPA,
        reg: float = 1e-6,
        n_inducing: int | None = None,
        random_state: int = 0,
        rank_tol: float = 1e-13,
        block_size: int = 16384,
        memory_budget: float = DEFAULT_MEMORY_BUDGET,
    ) -> None:
        super().__init__(kernel, reg)
        self.n_inducing = n_inducing
        self.random_state = random_state
        self.rank_tol = rank_tol
        self.block_size = block_size
        self.memory_budget = memory_budget

    def _validate_params(self) -> None:
        super()._validate_params()
        if self.n_inducing is not None:
            check_int(self.n_inducing, "n_inducing")
        check_int(self.random_state, "random_state", 0)
        check_positive(self.rank_tol, "rank_tol")
        check_int(self.block_size, "block_size")
        check_positive(self.memory_budget, "memory_budget")

    def max_inducing(self, n: int) -> int:
        """Largest adaptive ``m`` for ``n`` training inputs: ``min(n, max(1024, m_mem))``,
        ``m_mem`` the largest ``m`` with ``8 (n m + 3 m^2) <= memory_budget``."""
        elems = self.memory_budget / 8.0
        m_mem = int((np.sqrt(n * n + 12.0 * elems) - n) / 6.0)
        return min(n, max(MIN_INDUCING_CAP, m_mem))

    def _choose_inducing(self, x: np.ndarray, m: int) -> np.ndarray:
        n = x.shape[0]
        m = min(m, n)
        if x.shape[1] == 1:
            order = np.argsort(x[:, 0], kind="stable")
            idx = order[np.round(np.linspace(0, n - 1, m)).astype(int)]
        else:
            idx = np.random.default_rng(self.random_state).choice(n, size=m, replace=False)
        return x[np.unique(idx)]

    def fit(
        self, inputs: ArrayLike, sample_weight: ArrayLike | None = None
    ) -> NystromKernelWeights:
        self._prepare(inputs, sample_weight)
        n = self.n_points_
        m = 64 if self.n_inducing is None else self.n_inducing
        m_max = self.max_inducing(n)
        while True:
            z = self._choose_inducing(self.inputs_, m)
            kmm = self._gram(z, z)
            s, u = sla.eigh(kmm, check_finite=False)
            keep = s > self.rank_tol * s.max()
            saturated = keep.sum() < 0.8 * z.shape[0]
            if self.n_inducing is not None or saturated or m >= m_max:
                break
            m = min(2 * m, m_max)
        if self.n_inducing is None and not saturated and z.shape[0] < n:
            warnings.warn(
                f"NystromKernelWeights: n_inducing={z.shape[0]} inducing inputs do not resolve "
                f"the kernel (numerical rank {int(keep.sum())} of K_mm is not below 0.8 m; "
                f"kappa={self.kernel_.kappa:g}) and memory_budget={self.memory_budget:.3g} bytes "
                "allows no more: predictions only approximate the exact kernel ridge solve. "
                "Pass a larger memory_budget or n_inducing, or use the exact solver.",
                UserWarning,
                stacklevel=2,
            )
        self.saturated_ = bool(saturated or z.shape[0] >= n)
        # phi(x) = transform_^T k_m(x)
        self.inducing_ = z
        self.transform_ = u[:, keep] / np.sqrt(s[keep])
        # Phi (N, r): stored, O(N r) memory, so coefficients/weights need no recomputation.
        # Filled block by block: no second copy of it is ever held.
        phi = np.empty((n, self.transform_.shape[1]))
        for start, block in self._feature_blocks(self.inputs_):
            phi[start : start + block.shape[0]] = block
        self.train_features_ = phi
        gram = (phi * self.sample_weight_[:, None]).T @ phi
        gram[np.diag_indices_from(gram)] += self.reg_scale_ * self.reg
        self.feature_gram_ = gram  # Phi^T W Phi + N' lambda I  (kept for rank-J updates)
        self.cho_ = sla.cho_factor(gram, lower=True, check_finite=False)
        return self

    def extended(self, inputs: ArrayLike, weights: ArrayLike) -> NystromKernelWeights:
        """A new solver with rows at ``inputs (J, D_in)`` counted ``weights (J,)`` times.

        Each input whose kernel section is not yet in the span of the inducing inputs is
        added as an inducing input: with ``phi`` the current orthonormal features,
        ``e(x) = (k(x, x_j) - phi(x)^T phi(x_j)) / s``, ``s^2 = k(x_j, x_j) - ||phi(x_j)||^2``,
        is the next orthonormal feature, i.e. ``transform_`` gains one column on the new
        inducing input (one Gram-Schmidt step in the RKHS, so the approximation can represent
        a local deviation). The feature Gram matrix ``Phi^T W Phi + N' lambda I`` is bordered
        by that feature and updated by the weighted rows; then the ``r x r`` factor is
        recomputed (``O(r^3)``, ``r`` a few dozen). Cost per row: ``O(N r)``. This solver
        keeps the weighted least-squares form, where a hard row is a limit: ``w_j = inf``
        becomes ``NYSTROM_HARD_WEIGHT * N'``. ``self`` is not modified.

        Raises
        ------
        ValueError
            On bad shapes or weights, or if the rows make the feature system singular.
        """
        x_new, w_new = self._check_added(inputs, weights)
        w_new = np.where(np.isinf(w_new), NYSTROM_HARD_WEIGHT * self.reg_scale_, w_new)
        c = self.reg_scale_ * self.reg
        z, tr, phi, w = self.inducing_, self.transform_, self.train_features_, self.sample_weight_
        gram = self.feature_gram_
        x_rows = self.inputs_
        for xj in x_new:
            xj = xj[None, :]
            phi_j = self._gram(xj, z) @ tr  # (1, r)
            s2 = 1.0 - float(phi_j[0] @ phi_j[0])
            if s2 <= _NEW_FEATURE_TOL:
                continue
            s = np.sqrt(s2)
            col = np.r_[-(tr @ phi_j[0]) / s, 1.0 / s]
            tr = np.hstack([np.vstack([tr, np.zeros((1, tr.shape[1]))]), col[:, None]])
            z = np.vstack([z, xj])
            e = (self._gram(x_rows, xj)[:, 0] - phi @ phi_j[0]) / s
            we = w * e
            g12 = phi.T @ we
            g22 = e @ we + c
            gram = np.block([[gram, g12[:, None]], [g12[None, :], np.array([[g22]])]])
            phi = np.hstack([phi, e[:, None]])
        phi_new = self._gram(x_new, z) @ tr
        gram = gram + (phi_new * w_new[:, None]).T @ phi_new
        try:
            cho = sla.cho_factor(gram, lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            raise ValueError("the added rows make the Nystrom system singular") from None
        out = NystromKernelWeights(**self.get_params())
        out.kernel_ = self.kernel_
        out.inputs_ = np.vstack([x_rows, x_new])
        out.sample_weight_ = np.r_[w, w_new]
        out.reg_scale_ = self.reg_scale_  # the fitted N': the reference keeps its regulariser
        out.n_points_ = out.inputs_.shape[0]
        out.saturated_ = self.saturated_
        out.inducing_ = z
        out.transform_ = tr
        out.train_features_ = np.vstack([phi, phi_new])
        out.feature_gram_ = gram
        out.cho_ = cho
        return out

    def _feature_blocks(self, x):
        for start in range(0, x.shape[0], self.block_size):
            stop = start + self.block_size
            yield start, self._gram(x[start:stop], self.inducing_) @ self.transform_

    def features(self, queries: ArrayLike) -> np.ndarray:
        """Nystrom features ``phi(x_q)``, shape ``(Q, r)``."""
        q = self._check_queries(queries)
        return self._gram(q, self.inducing_) @ self.transform_

    def _basis_inputs(self) -> np.ndarray:
        return self.inducing_

    def _features_to_output(self, kq: np.ndarray) -> np.ndarray:
        return kq @ self.transform_

    def coefficients(
        self, targets: ArrayLike, base_solution: ArrayLike | None = None
    ) -> np.ndarray:
        """``beta = (Phi^T W Phi + N' lambda I)^{-1} Phi^T W F``, shape ``(r, P)``
        (``base_solution`` is ignored: the ``r x r`` solve has nothing to reuse)."""
        f = self._check_targets(targets)
        rhs = (self.train_features_ * self.sample_weight_[:, None]).T @ f
        return sla.cho_solve(self.cho_, rhs, check_finite=False)

    def signed_sums(
        self,
        queries: ArrayLike,
        targets: ArrayLike,
        max_elements: int = DEFAULT_BLOCK_ELEMENTS,
        neg_cap: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """As :meth:`ExactKernelWeights.signed_sums`; the weights ``W Phi G^{-1} phi(x_q)``
        are formed in ``(queries, training inputs)`` blocks of about ``max_elements``."""
        q = self._check_queries(queries)
        f = self._check_targets(targets)
        weighted = not np.all(self.sample_weight_ == 1.0)
        n_rows = max(1, min(q.shape[0], _QUERY_CHUNK))
        width = max(1, int(max_elements) // n_rows)
        out = _signed_accumulators(q.shape[0], f.shape[1])
        for start in range(0, q.shape[0], n_rows):
            rows = slice(start, start + n_rows)
            kq, _ = self.kernel_.rescaled(q[rows], self.inducing_)
            phi_q = kq @ self.transform_
            solved = sla.cho_solve(self.cho_, phi_q.T, check_finite=False).T
            for col in range(0, self.n_points_, width):
                cols = slice(col, col + width)
                alpha = solved @ self.train_features_[cols].T
                if weighted:
                    alpha *= self.sample_weight_[None, cols]
                _accumulate_signed(alpha, f, out, rows, cols, neg_cap)
        return out

    def weights(self, queries: ArrayLike, rescaled: bool = False) -> np.ndarray:
        """The (approximate) weights ``alpha(x_q)``, shape ``(Q, N)``: ``W Phi G^{-1} phi(x_q)``."""
        q = self._check_queries(queries)
        kq, log_scale = self.kernel_.rescaled(q, self.inducing_)
        phi_q = kq @ self.transform_
        # (Q, r) @ (r, N): the result is C-ordered, so row-wise consumers read it contiguously.
        solved = sla.cho_solve(self.cho_, phi_q.T, check_finite=False).T
        alpha = solved @ self.train_features_.T
        if not np.all(self.sample_weight_ == 1.0):
            alpha *= self.sample_weight_[None, :]
        return alpha if rescaled else alpha * np.exp(-log_scale)[:, None]


def _signed_accumulators(n_queries: int, n_targets: int):
    return (
        np.zeros(n_queries),
        np.zeros(n_queries),
        np.zeros((n_queries, n_targets)),
        np.zeros((n_queries, n_targets)),
    )


def _accumulate_signed(
    alpha: np.ndarray, f: np.ndarray, out, rows, cols=slice(None), neg_cap=None
) -> None:
    """Add a block ``alpha (q, b)`` of weights to the sums of :meth:`signed_sums` (in place;
    ``alpha`` is overwritten)."""
    pos_sum, neg_sum, pos_f, neg_f = out
    pos = np.maximum(alpha, 0.0)
    alpha -= pos  # now -a^-
    if neg_cap is not None:
        ell, u = neg_cap
        alpha *= np.minimum(1.0, ell[rows, None] / u[None, cols])
    pos_sum[rows] += pos.sum(axis=1)
    neg_sum[rows] -= alpha.sum(axis=1)
    pos_f[rows] += pos @ f[cols]
    neg_f[rows] -= alpha @ f[cols]


def expected_inducing(inputs: ArrayLike, kernel: GaussianKernel | float) -> float | None:
    """The inducing-set size the adaptive Nystrom solver is expected to need, or ``None``.

    For 1-D inputs (time, phase) the numerical rank of the Gaussian kernel at the default
    ``rank_tol`` is about ``3.5 sqrt(kappa) L`` on an interval of length ``L``, and the
    saturation test (rank below 0.8 ``m``) then needs ``m ~ 4.4 sqrt(kappa) L``. ``L`` is the
    covered length: gaps between consecutive inputs count up to two kernel widths
    ``1 / sqrt(kappa)``, so separated clusters do not count the empty space between them.
    No estimate (``None``) for multi-dimensional inputs.
    """
    x = as_inputs(inputs, "inputs")
    if x.shape[1] != 1:
        return None
    root = np.sqrt(as_kernel(kernel).kappa)
    gaps = np.diff(np.sort(x[:, 0]))
    return float(4.4 * root * np.minimum(gaps, 2.0 / root).sum())


def make_kernel_weights(
    solver: str,
    n_points: int,
    kernel: GaussianKernel,
    reg: float,
    *,
    n_inducing: int | None = None,
    random_state: int = 0,
    inputs: ArrayLike | None = None,
) -> ExactKernelWeights | NystromKernelWeights:
    """Factory used by the estimators: ``"exact"``, ``"nystrom"`` or ``"auto"``.

    ``"auto"`` picks the exact solve up to 200 points and Nystrom beyond, except when
    ``inputs`` are given, 1-D, and the adaptive Nystrom solver would need more than ``N / 4``
    inducing inputs (:func:`expected_inducing`; long recordings at a narrow kernel): there
    its ``O(m^3)`` setup costs more than the exact ``O(N^3)`` solve, so the exact solve is
    used as long as its ``N x N`` matrix fits :data:`DEFAULT_MEMORY_BUDGET`.
    """
    if solver not in ("auto", "exact", "nystrom"):
        raise ValueError(f"solver must be one of ['auto', 'exact', 'nystrom'], got {solver!r}")
    if solver == "auto":
        solver = "exact" if n_points <= 200 else "nystrom"
        if solver == "nystrom" and n_inducing is None and inputs is not None:
            m = expected_inducing(inputs, kernel)
            fits = 8.0 * n_points * n_points <= DEFAULT_MEMORY_BUDGET
            if m is not None and m > n_points / 4 and fits:
                solver = "exact"
    if solver == "exact":
        return ExactKernelWeights(kernel, reg)
    return NystromKernelWeights(kernel, reg, n_inducing=n_inducing, random_state=random_state)
