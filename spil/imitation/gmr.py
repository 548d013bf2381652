"""Gaussian mixture regression (eqs. 2.16-2.21) and the one-call GMR reference of eq. (2.10).

Given a joint mixture ``p(x_I, x_O) = sum_h eta_h N(mu_h, Sigma_h)`` over input dimensions
``I`` (time, or any multi-dimensional input) and output dimensions ``O``, GMR returns the
conditional ``p(x_O | x_I)``:

* activations (2.17) ``w_h(x) = eta_h N(x | mu_I,h, Sigma_II,h) / sum_i eta_i N(...)``,
  computed as a softmax of log-densities so they never underflow to ``0 / 0`` far from the
  data (there the best-matching component simply takes all the weight);
* per-component conditionals (2.18)-(2.19)
  ``mu_h(x) = mu_O,h + Sigma_OI,h Sigma_II,h^{-1} (x - mu_I,h)`` and
  ``S_h = Sigma_OO,h - Sigma_OI,h Sigma_II,h^{-1} Sigma_IO,h``;
* the moment-matched Gaussian (2.20)-(2.21) by the laws of total mean and covariance.

Numerics. All three pieces come from one Cholesky factor ``L_h`` of ``Sigma_h`` with the
input dimensions ordered first: with blocks ``L_II, L_OI, L_OO`` one has
``Sigma_OI Sigma_II^{-1} = L_OI L_II^{-1}`` and ``S_h = L_OO L_OO^T``, so the whitened residual
``z = L_II^{-1}(x - mu_I,h)`` serves both the log-density (2.17) and the mean (2.18), and
``S_h`` is a Gram matrix (never an indefinite difference). Eq. (2.21) is evaluated in the
centred form ``sum_h w_h (S_h + d_h d_h^T)``, ``d_h = mu_h(x) - mu(x)``, which equals (2.21)
exactly but avoids cancelling two large terms when the outputs are far from the origin.

SPD guarantee. Because the weights are non-negative and sum to one, the exact (2.21) is
bounded below by ``lambda_floor I`` with ``lambda_floor = min_h lambda_min(S_h) > 0``. The
result is symmetrised; if round-off still makes a matrix fail a Cholesky test, its
eigenvalues are raised to ``lambda_floor`` (a bound the exact answer satisfies), so every
returned covariance is symmetric positive definite.

Far from the data GMR extrapolates along the regression line of the component whose input
marginal decays slowest; outputs stay finite (a non-finite result raises ``ValueError``)
but carry no information from the demonstrations.

References
----------
S. Calinon, "A tutorial on task-parameterized movement learning and retrieval",
Intelligent Service Robotics 9(1), 2016.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import solve_triangular
from scipy.special import logsumexp

from spil._util.checks import as_float_array, check_int, check_size
from spil._util.linalg import floor_eigenvalues, symmetrize
from spil.imitation.data import Demonstrations
from spil.imitation.gaussian import LOG_2PI
from spil.imitation.gmm import GaussianMixture
from spil.imitation.reference import ReferenceTrajectory

__all__ = ["GaussianMixtureRegression", "fit_gmr", "fit_reference"]


class GaussianMixtureRegression:
    """Conditional distribution of a Gaussian mixture's outputs given its inputs.

    Parameters
    ----------
    gmm : GaussianMixture
        A fitted mixture (any object with ``weights_ (K,)``, ``means_ (K, D)`` and
        ``covariances_ (K, D, D)`` works).
    input_dims : sequence of int
        Dimensions conditioned on, e.g. ``(0,)`` for time-indexed ``[t, x]`` data.
    output_dims : sequence of int, optional
        Dimensions predicted; default all dimensions not in ``input_dims``. Dimensions in
        neither are marginalised out.

    Attributes
    ----------
    regression_matrices_ : ndarray, shape (K, D_out, D_in)
        ``Sigma_OI,h Sigma_II,h^{-1}`` of eq. (2.18).
    conditional_covariances_ : ndarray, shape (K, D_out, D_out)
        ``S_h`` of eq. (2.19).
    covariance_floor_ : float
        ``min_h lambda_min(S_h)``, the lower eigenvalue bound of every predicted covariance.
    """

    def __init__(
        self,
        gmm: GaussianMixture,
        input_dims: Sequence[int] = (0,),
        output_dims: Sequence[int] | None = None,
    ) -> None:
        weights, means, covs = _mixture_parameters(gmm)
        d = means.shape[1]
        self.gmm = gmm
        self.input_dims = _check_dims(input_dims, "input_dims", d)
        if output_dims is None:
            output_dims = [j for j in range(d) if j not in self.input_dims]
        self.output_dims = _check_dims(output_dims, "output_dims", d)
        overlap = sorted(set(self.input_dims) & set(self.output_dims))
        if overlap:
            raise ValueError(f"input_dims and output_dims must be disjoint, both contain {overlap}")
        n_in = len(self.input_dims)
        order = list(self.input_dims) + list(self.output_dims)
        permuted = symmetrize(covs[:, order][:, :, order])
        try:
            chol = np.linalg.cholesky(permuted)
        except np.linalg.LinAlgError:
            raise ValueError("gmm covariances must be symmetric positive definite") from None
        self._log_weights = np.log(weights)
        self._mean_in = means[:, self.input_dims]
        self._mean_out = means[:, self.output_dims]
        self._chol_in = chol[:, :n_in, :n_in]
        self._chol_cross = chol[:, n_in:, :n_in]
        chol_out = chol[:, n_in:, n_in:]
        self._half_logdet_in = np.sum(np.log(np.diagonal(self._chol_in, axis1=1, axis2=2)), 1)
        self.conditional_covariances_ = symmetrize(chol_out @ np.swapaxes(chol_out, 1, 2))
        eye = np.eye(n_in)
        self.regression_matrices_ = np.stack(
            [
                lc @ solve_triangular(li, eye, lower=True)
                for li, lc in zip(self._chol_in, self._chol_cross)
            ]
        )
        self.covariance_floor_ = float(np.min(np.linalg.eigvalsh(self.conditional_covariances_)))
        if not self.covariance_floor_ > 0:
            raise ValueError(
                "a conditional covariance (eq. 2.19) is not positive definite; "
                "refit the mixture with a larger reg_covar"
            )

    # -- sizes --------------------------------------------------------------------------
    @property
    def n_components(self) -> int:
        return self._log_weights.shape[0]

    @property
    def input_dim(self) -> int:
        return len(self.input_dims)

    @property
    def output_dim(self) -> int:
        return len(self.output_dims)

    # -- eqs. 2.16-2.19 -----------------------------------------------------------------
    def _check_inputs(self, X) -> np.ndarray:
        X = as_float_array(X, "X", ndim=(1, 2))
        if X.ndim == 1:
            if self.input_dim != 1:
                raise ValueError(
                    f"X must have shape (Q, {self.input_dim}) for {self.input_dim} input "
                    f"dimensions, got {X.shape}"
                )
            X = X[:, None]
        if X.shape[1] != self.input_dim:
            raise ValueError(f"X must have shape (Q, {self.input_dim}), got {X.shape}")
        return X

    def _whitened(self, X) -> np.ndarray:
        # z_h = L_II,h^{-1} (x - mu_I,h) for all queries at once, (K, Q, D_in).
        return np.stack(
            [
                solve_triangular(li, (X - m).T, lower=True, check_finite=False).T
                for li, m in zip(self._chol_in, self._mean_in)
            ]
        )

    def _log_activations(self, z) -> np.ndarray:
        log_dens = (
            -0.5 * (self.input_dim * LOG_2PI + np.einsum("kqd,kqd->qk", z, z))
            - self._half_logdet_in
        )
        log_joint = log_dens + self._log_weights
        return log_joint - logsumexp(log_joint, axis=1, keepdims=True)

    def _conditional(self, X):
        # Overflow is only possible for absurdly distant queries; it is reported as a
        # ValueError below instead of leaking inf/NaN or floating-point warnings.
        with np.errstate(over="ignore", invalid="ignore"):
            z = self._whitened(X)
            log_w = self._log_activations(z)
            means = self._mean_out[:, None, :] + np.einsum("koi,kqi->kqo", self._chol_cross, z)
        if not (np.all(np.isfinite(log_w)) and np.all(np.isfinite(means))):
            raise _overflow_error()
        return log_w, np.swapaxes(means, 0, 1)

    def log_activations(self, X: ArrayLike) -> np.ndarray:
        """``log w_h(x)`` of eq. (2.17), shape ``(Q, K)``; finite for any finite query."""
        return self._conditional(self._check_inputs(X))[0]

    def activations(self, X: ArrayLike) -> np.ndarray:
        """Activations ``w_h(x)`` of eq. (2.17), shape ``(Q, K)``; rows sum to one."""
        return np.exp(self.log_activations(X))

    def conditional_mixture(self, X: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The full conditional mixture of eq. (2.16) at every query.

        Parameters
        ----------
        X : array_like, shape (Q, D_in) or (Q,) when D_in = 1

        Returns
        -------
        weights : ndarray, shape (Q, K)
            Activations ``w_h(x)`` (2.17).
        means : ndarray, shape (Q, K, D_out)
            Component means ``mu_h(x)`` (2.18).
        covariances : ndarray, shape (K, D_out, D_out)
            Component covariances ``S_h`` (2.19); they do not depend on ``x``.
        """
        log_w, means = self._conditional(self._check_inputs(X))
        return np.exp(log_w), means, self.conditional_covariances_

    def predict(self, X: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Moment-matched conditional Gaussian, eqs. (2.20)-(2.21).

        Parameters
        ----------
        X : array_like, shape (Q, D_in) or (Q,) when D_in = 1
            Queries (e.g. normalised time).

        Returns
        -------
        means : ndarray, shape (Q, D_out)
        covariances : ndarray, shape (Q, D_out, D_out)
            Symmetric positive definite (see module docstring).

        Raises
        ------
        ValueError
            If a query is so far from the data that the result overflows.
        """
        weights, comp_means, comp_covs = self.conditional_mixture(X)
        with np.errstate(over="ignore", invalid="ignore"):
            means = np.einsum("qk,qko->qo", weights, comp_means)
            dev = comp_means - means[:, None, :]
            covs = np.einsum("qk,kij->qij", weights, comp_covs) + np.einsum(
                "qki,qkj->qij", weights[:, :, None] * dev, dev
            )
        if not (np.all(np.isfinite(means)) and np.all(np.isfinite(covs))):
            raise _overflow_error()
        return means, self._ensure_spd(symmetrize(covs))

    def _ensure_spd(self, covs: np.ndarray) -> np.ndarray:
        try:
            np.linalg.cholesky(covs)
            return covs
        except np.linalg.LinAlgError:
            pass
        bad = np.array([not _cholesky_ok(c) for c in covs])
        covs = covs.copy()
        covs[bad] = floor_eigenvalues(covs[bad], self.covariance_floor_)
        return covs

    def reference(self, inputs: ArrayLike, duration: float | None = None) -> ReferenceTrajectory:
        """GMR reference trajectory ``{x_n, (mu_n, Sigma_n)}`` (eq. 2.10) at ``inputs``.

        Parameters
        ----------
        inputs : array_like, shape (N, D_in) or (N,) when D_in = 1
        duration : float, optional
            Real duration when ``inputs`` is normalised time.
        """
        X = self._check_inputs(inputs)
        means, covs = self.predict(X)
        return ReferenceTrajectory(X, means, covs, duration)


def fit_gmr(
    demos: Demonstrations,
    n_components: int = 10,
    *,
    reg_covar: float = 1e-6,
    init_params: str = "slices",
    random_state: int | np.random.Generator | None = 0,
    tol: float = 1e-4,
    max_iter: int = 500,
    n_init: int = 1,
) -> GaussianMixtureRegression:
    """Fit a GMM on ``[t_normalised, x]`` rows of ``demos`` and condition it on time.

    Parameters
    ----------
    demos : Demonstrations
    n_components : int
        GMM states ``H`` (eq. 2.11).
    reg_covar, init_params, random_state, tol, max_iter, n_init
        Passed to :class:`spil.imitation.gmm.GaussianMixture`. The default initialisation
        ``"slices"`` starts from consecutive time segments (deterministic); ``"kmeans"``
        uses ``random_state``.

    Returns
    -------
    GaussianMixtureRegression
        Input dimension 0 (normalised time), outputs the ``D`` position dimensions.
    """
    if not isinstance(demos, Demonstrations):
        raise TypeError(f"demos must be a Demonstrations, got {type(demos).__name__}")
    gmm = GaussianMixture(
        n_components,
        reg_covar=reg_covar,
        init_params=init_params,
        random_state=random_state,
        tol=tol,
        max_iter=max_iter,
        n_init=n_init,
    ).fit(demos.stack())
    return GaussianMixtureRegression(gmm, input_dims=(0,))


def fit_reference(
    demos: Demonstrations,
    n_components: int = 10,
    n_points: int = 1000,
    random_state: int | np.random.Generator | None = 0,
    **gmm_options: Any,
) -> ReferenceTrajectory:
    """GMM on ``[t, x]`` then GMR at ``n_points`` uniform normalised times (eq. 2.10).

    Parameters
    ----------
    demos : Demonstrations
        E.g. ``load_lasa("NShape")``.
    n_components : int
        GMM states.
    n_points : int
        Reference points ``N``; inputs are ``linspace(0, 1, N)`` as an ``(N, 1)`` array.
    random_state : int, Generator or None
        Seed for the GMM initialisation.
    **gmm_options
        ``reg_covar``, ``init_params``, ``tol``, ``max_iter``, ``n_init`` of :func:`fit_gmr`.

    Returns
    -------
    ReferenceTrajectory
        Means ``(N, D)``, SPD covariances ``(N, D, D)``, ``duration`` the demonstrations'
        mean real duration.
    """
    n_points = check_int(n_points, "n_points")
    d = demos.dim if hasattr(demos, "dim") else 2
    check_size(8.0 * n_points * (1 + d + 3 * d * d), f"a reference of n_points={n_points}")
    gmr = fit_gmr(demos, n_components, random_state=random_state, **gmm_options)
    t = np.linspace(0.0, 1.0, int(n_points))[:, None]
    return gmr.reference(t, duration=demos.duration)


# -- helpers ----------------------------------------------------------------------------
def _mixture_parameters(gmm):
    for attr in ("weights_", "means_", "covariances_"):
        if not hasattr(gmm, attr):
            raise TypeError(
                f"gmm must be a fitted GaussianMixture (missing {attr}); call fit(X) first"
            )
    means = as_float_array(gmm.means_, "gmm.means_", ndim=2)
    k, d = means.shape
    weights = as_float_array(gmm.weights_, "gmm.weights_", shape=(k,))
    covs = as_float_array(gmm.covariances_, "gmm.covariances_", shape=(k, d, d))
    if np.any(weights <= 0):
        raise ValueError("gmm.weights_ must be positive")
    return weights / weights.sum(), means, covs


def _check_dims(dims, name, d) -> tuple[int, ...]:
    if isinstance(dims, (int, np.integer)) and not isinstance(dims, bool):
        dims = (dims,)
    if not isinstance(dims, Iterable):
        raise TypeError(f"{name} must be a sequence of ints, got {type(dims).__name__}")
    items = list(dims)
    if not all(isinstance(j, (int, np.integer)) and not isinstance(j, bool) for j in items):
        raise TypeError(f"{name} must be a sequence of ints, got {dims!r}")
    out = tuple(int(j) for j in items)
    if not out:
        raise ValueError(f"{name} must name at least one dimension")
    if any(j < 0 or j >= d for j in out):
        raise ValueError(
            f"{name} must lie in [0, {d - 1}] for a {d}-dimensional mixture, got {out}"
        )
    if len(set(out)) != len(out):
        raise ValueError(f"{name} contains duplicates: {out}")
    return out


def _overflow_error() -> ValueError:
    return ValueError(
        "GMR output overflowed: X holds queries too far from the data the mixture was fitted on"
    )


def _cholesky_ok(a) -> bool:
    try:
        np.linalg.cholesky(a)
        return True
    except np.linalg.LinAlgError:
        return False
