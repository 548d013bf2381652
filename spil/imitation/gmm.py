"""Gaussian mixture model with full covariances fitted by EM (eqs. 2.11-2.15).

The density is ``p(xi) = sum_h eta_h N(xi | mu_h, Sigma_h)`` (eq. 2.11). EM alternates the
E-step (2.14), responsibilities ``pi_ij`` computed in log-space with log-sum-exp so that
points far from every component do not underflow, and the M-step (2.15), extended with
per-sample weights ``w_i``::

    eta_j   <- sum_i w_i pi_ij / sum_i w_i
    mu_j    <- sum_i w_i pi_ij xi_i / N_j,                    N_j = sum_i w_i pi_ij
    Sigma_j <- sum_i w_i pi_ij (xi_i - mu_j)(xi_i - mu_j)^T / N_j + reg_covar * I

``reg_covar`` keeps every covariance positive definite when a component collapses onto
a few (or collinear) points; eq. (2.15) alone can produce singular matrices. Iteration stops
when the weighted mean log-likelihood improves by less than ``tol`` or after ``max_iter``
iterations. The iteration order and stopping rule are those of scikit-learn's
``GaussianMixture``, so both give the same iterates from the same start (tested).

Initialisation (the thesis suggests k-means, Sec. 2.2): ``"kmeans"`` runs Lloyd's algorithm
from a k-means++ seeding, ``"k-means++"`` uses the seeding alone, ``"random"`` draws random
responsibilities, and ``"slices"`` cuts the data into ``n_components`` equally populated
slices along its first column (for time-indexed data ``[t, x]``: consecutive time segments,
deterministic). k-means runs on features scaled to unit variance, so the seeding does not
depend on units (time on ``[0, 1]`` next to positions in mm). Any of ``weights_init``,
``means_init``, ``covariances_init`` given by the user replaces the corresponding estimate.

References
----------
A. P. Dempster, N. M. Laird, D. B. Rubin, "Maximum likelihood from incomplete data via the
EM algorithm", JRSS B 39(1), 1977. D. Arthur, S. Vassilvitskii, "k-means++: the advantages
of careful seeding", SODA 2007.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import KW_ONLY, dataclass
from typing import Literal, overload

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import (
    as_float_array,
    check_choice,
    check_int,
    check_magnitude,
    check_positive,
    check_size,
)
from spil._util.linalg import symmetrize
from spil.imitation.base import BaseEstimator, NotFittedError, check_is_fitted
from spil.imitation.gaussian import cholesky_factors, log_density_from_whitened, whiten
from spil.io import FileFormatError, load_npz, save_npz

__all__ = ["ConvergenceWarning", "GaussianMixture", "NotFittedError", "kmeans_plusplus"]

_INIT_CHOICES = ("kmeans", "k-means++", "random", "slices")
_EPS = 10.0 * np.finfo(float).eps
_LOG_2PI = float(np.log(2.0 * np.pi))


class ConvergenceWarning(UserWarning):
    """EM stopped at ``max_iter`` before the log-likelihood change dropped below ``tol``."""


@dataclass(eq=False, repr=False)
class GaussianMixture(BaseEstimator):
    """Full-covariance Gaussian mixture fitted by expectation-maximisation (eqs. 2.14-2.15).

    Parameters
    ----------
    n_components : int
        Number of components ``H``.
    tol : float
        Stop when the weighted mean log-likelihood changes by less than this.
    reg_covar : float
        Added to the diagonal of every covariance after each M-step (>= 0).
    max_iter : int
        Maximum number of EM iterations per initialisation.
    n_init : int
        Number of initialisations; the one with the highest final lower bound is kept.
    init_params : {"kmeans", "k-means++", "random", "slices"}
        How initial responsibilities are obtained (see module docstring).
    weights_init : array_like, shape (K,), optional
        Initial mixing weights ``eta_h`` (positive, summing to 1).
    means_init : array_like, shape (K, D), optional
        Initial means.
    covariances_init : array_like, shape (K, D, D), optional
        Initial covariances (symmetric positive definite).
    random_state : int, numpy.random.Generator or None
        Seed for the initialisation; an ``int`` gives reproducible fits.

    Attributes
    ----------
    weights_ : ndarray, shape (K,)
    means_ : ndarray, shape (K, D)
    covariances_ : ndarray, shape (K, D, D)
    converged_ : bool
    n_iter_ : int
        EM iterations of the kept initialisation.
    lower_bound_ : float
        Weighted mean log-likelihood evaluated in the last E-step (i.e. at the parameters
        before the last M-step, as in scikit-learn); :meth:`score` evaluates the returned
        parameters.
    """

    n_components: int = 1
    _: KW_ONLY
    tol: float = 1e-3
    reg_covar: float = 1e-6
    max_iter: int = 100
    n_init: int = 1
    init_params: str = "kmeans"
    weights_init: ArrayLike | None = None
    means_init: ArrayLike | None = None
    covariances_init: ArrayLike | None = None
    random_state: int | np.random.Generator | None = None

    _fitted_attribute = "_chols"

    # -- construction from known parameters ---------------------------------------------
    @classmethod
    def from_parameters(
        cls, weights: ArrayLike, means: ArrayLike, covariances: ArrayLike
    ) -> GaussianMixture:
        """A fitted-looking mixture with the given parameters (no EM is run).

        Parameters
        ----------
        weights : array_like, shape (K,)
        means : array_like, shape (K, D)
        covariances : array_like, shape (K, D, D)
        """
        weights, means, covariances = _complete_parameters(weights, means, covariances)
        gmm = cls(n_components=weights.shape[0])
        gmm._set_parameters(weights, means, covariances)
        gmm.converged_ = False
        gmm.n_iter_ = 0
        gmm.lower_bound_ = -np.inf
        return gmm

    # -- fitting ------------------------------------------------------------------------
    def fit(self, X: ArrayLike, sample_weight: ArrayLike | None = None) -> GaussianMixture:
        """Fit the mixture to the rows of ``X`` by EM.

        Parameters
        ----------
        X : array_like, shape (N, D)
            Data points ``xi_i`` (e.g. rows ``[t, x]`` from
            :meth:`spil.imitation.data.Demonstrations.stack`).
        sample_weight : array_like, shape (N,), optional
            Non-negative weights ``w_i``; integer weights are equivalent to repeating rows.

        Returns
        -------
        self
        """
        k = self._check_hyperparameters()
        X = as_float_array(X, "X", ndim=2)
        # covariances are second moments: data beyond 1e150 (after centring) would make
        # them inf and the EM NaN, so it is refused with a message naming X
        check_magnitude(X - X.mean(axis=0) if X.size else X, "X (centred)")
        n, d = X.shape
        if n < k:
            raise ValueError(f"X must have at least n_components = {k} rows, got shape {X.shape}")
        w = _check_sample_weight(sample_weight, n)
        user = _check_parameters(
            self.weights_init,
            self.means_init,
            self.covariances_init,
            k,
            d,
            names=("weights_init", "means_init", "covariances_init"),
        )
        rng = np.random.default_rng(self.random_state)
        n_init = 1 if all(p is not None for p in user) else int(self.n_init)

        best = self._em(X, w, self._initial_parameters(X, w, user, rng))
        for _ in range(n_init - 1):
            result = self._em(X, w, self._initial_parameters(X, w, user, rng))
            if result[1] > best[1]:
                best = result
        (weights, means, covs), lower_bound, n_iter, converged = best
        if not converged:
            warnings.warn(
                f"EM did not converge in max_iter = {self.max_iter} iterations "
                f"(tol = {self.tol}); increase max_iter or tol",
                ConvergenceWarning,
                stacklevel=2,
            )
        self._set_parameters(weights, means, covs)
        self.converged_ = bool(converged)
        self.n_iter_ = int(n_iter)
        self.lower_bound_ = float(lower_bound)
        return self

    def _em(self, X, w, params):
        weights, means, covs = params
        # User covariances were validated already; estimated ones may be singular.
        chols = cholesky_or_explain(covs, self.reg_covar)
        lower_bound = -np.inf
        converged = False
        n_iter = 0
        work = _EMWork(X, means.shape[0])  # reused by every iteration: no page faults
        for iteration in range(1, int(self.max_iter) + 1):
            n_iter = iteration
            previous = lower_bound
            log_norm, resp = _e_step(X, weights, means, chols, work)
            lower_bound = float(np.dot(w, log_norm) / w.sum())
            weights, means, covs = _m_step(X, w, resp, self.reg_covar, work)
            chols = cholesky_or_explain(covs, self.reg_covar)
            if abs(lower_bound - previous) < self.tol:
                converged = True
                break
        return (weights, means, covs), lower_bound, n_iter, converged

    def _initial_parameters(self, X, w, user, rng):
        weights, means, covs = user
        if weights is None or means is None or covs is None:
            resp = _initial_responsibilities(X, w, self.n_components, self.init_params, rng)
            est = _m_step(X, w, resp, self.reg_covar)
            weights = est[0] if weights is None else weights
            means = est[1] if means is None else means
            covs = est[2] if covs is None else covs
        return weights, means, covs

    def _check_hyperparameters(self) -> int:
        k = _check_int(self.n_components, "n_components", 1)
        check_positive(self.tol, "tol", allow_zero=True)
        check_positive(self.reg_covar, "reg_covar", allow_zero=True)
        _check_int(self.max_iter, "max_iter", 1)
        _check_int(self.n_init, "n_init", 1)
        check_choice(self.init_params, "init_params", _INIT_CHOICES)
        return k

    def _set_parameters(self, weights, means, covs) -> None:
        self.weights_ = np.asarray(weights, dtype=float)
        self.means_ = np.asarray(means, dtype=float)
        self.covariances_ = symmetrize(np.asarray(covs, dtype=float))
        self._chols = cholesky_factors(self.covariances_, "covariances_")

    # -- inference ----------------------------------------------------------------------
    def _check_X(self, X) -> np.ndarray:
        check_is_fitted(self)
        # beyond 1e150 the squared Mahalanobis distances overflow (inf / NaN densities)
        return check_magnitude(as_float_array(X, "X", shape=(None, self.means_.shape[1])), "X")

    def _weighted_log_prob(self, X) -> np.ndarray:
        z = whiten(X, self.means_, self._chols)
        return log_density_from_whitened(z, self._chols) + np.log(self.weights_)

    def score_samples(self, X: ArrayLike) -> np.ndarray:
        """Log-density ``log p(x)`` of eq. (2.11) at every row, shape ``(N,)``."""
        return _logsumexp_columns(self._weighted_log_prob(self._check_X(X)).T)

    def score(self, X: ArrayLike, sample_weight: ArrayLike | None = None) -> float:
        """(Weighted) mean log-likelihood of the rows of ``X``."""
        log_p = self.score_samples(X)
        w = _check_sample_weight(sample_weight, log_p.shape[0])
        return float(np.dot(w, log_p) / w.sum())

    def predict_proba(self, X: ArrayLike) -> np.ndarray:
        """Responsibilities ``pi_ij`` of eq. (2.14), shape ``(N, K)``; rows sum to 1."""
        log_prob = self._weighted_log_prob(self._check_X(X))
        return np.exp(log_prob - _logsumexp_columns(log_prob.T)[:, None])

    def predict(self, X: ArrayLike) -> np.ndarray:
        """Most responsible component of every row, shape ``(N,)``."""
        return np.argmax(self._weighted_log_prob(self._check_X(X)), axis=1)

    def sample(
        self, n_samples: int, random_state: int | np.random.Generator | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Draw ``n_samples`` points from the mixture.

        Returns
        -------
        X : ndarray, shape (n_samples, D)
            Samples in random order.
        labels : ndarray, shape (n_samples,)
            Component of each sample.
        """
        check_is_fitted(self)
        n = _check_int(n_samples, "n_samples", 1)
        d = self.means_.shape[1]
        check_size(8.0 * n * (2 * d + 2), f"sampling n_samples={n} points of dimension {d}")
        rng = np.random.default_rng(random_state)
        labels = rng.choice(self.weights_.shape[0], size=n, p=self.weights_ / self.weights_.sum())
        noise = rng.standard_normal((n, self.means_.shape[1]))
        X = self.means_[labels] + np.einsum("nij,nj->ni", self._chols[labels], noise)
        return X, labels

    def n_parameters(self) -> int:
        """Free parameters: ``K D`` means, ``K D (D + 1) / 2`` covariances, ``K - 1`` weights."""
        check_is_fitted(self)
        k, d = self.means_.shape
        return k * d + k * d * (d + 1) // 2 + k - 1

    def bic(self, X: ArrayLike) -> float:
        """Bayesian information criterion on ``X`` (lower is better)."""
        X = self._check_X(X)
        return -2.0 * self.score(X) * X.shape[0] + self.n_parameters() * np.log(X.shape[0])

    def aic(self, X: ArrayLike) -> float:
        """Akaike information criterion on ``X`` (lower is better)."""
        X = self._check_X(X)
        return -2.0 * self.score(X) * X.shape[0] + 2.0 * self.n_parameters()

    # -- persistence --------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> None:
        """Save the fitted parameters and scalar hyperparameters to ``.npz`` (no pickle)."""
        check_is_fitted(self)
        extra = {}
        if isinstance(self.random_state, (int, np.integer)) and not isinstance(
            self.random_state, bool
        ):
            extra["random_state"] = np.int64(self.random_state)
        save_npz(
            path,
            weights=self.weights_,
            means=self.means_,
            covariances=self.covariances_,
            n_components=np.int64(self.n_components),
            tol=np.float64(self.tol),
            reg_covar=np.float64(self.reg_covar),
            max_iter=np.int64(self.max_iter),
            n_init=np.int64(self.n_init),
            init_params=np.str_(self.init_params),
            converged=np.bool_(getattr(self, "converged_", False)),
            n_iter=np.int64(getattr(self, "n_iter_", 0)),
            lower_bound=np.float64(getattr(self, "lower_bound_", -np.inf)),
            **extra,
        )

    @classmethod
    def load(cls, path: str | os.PathLike) -> GaussianMixture:
        """Load a mixture written by :meth:`save`."""
        keys = ("weights", "means", "covariances", "n_components", "tol", "reg_covar")
        keys += ("max_iter", "n_init", "init_params", "converged", "n_iter", "lower_bound")
        data = load_npz(path, required=keys)
        try:
            return cls._from_arrays(data)
        except (TypeError, ValueError, OverflowError) as exc:
            raise FileFormatError(path, f"is not a valid Gaussian mixture ({exc})") from None

    @classmethod
    def _from_arrays(cls, data: dict) -> GaussianMixture:
        """The mixture of ``data``; every scalar is checked as ``fit`` checks it, and
        ``n_components`` must be the number of components the arrays hold."""
        seed = None
        if "random_state" in data:
            seed = check_int(_stored(data, "random_state", "i"), "random_state", 0)
        gmm = cls(
            n_components=_stored(data, "n_components", "i"),
            tol=_stored(data, "tol", "f"),
            reg_covar=_stored(data, "reg_covar", "f"),
            max_iter=_stored(data, "max_iter", "i"),
            n_init=_stored(data, "n_init", "i"),
            init_params=_stored(data, "init_params", "U"),
            random_state=seed,
        )
        k = gmm._check_hyperparameters()
        weights, means, covs = _complete_parameters(
            data["weights"], data["means"], data["covariances"]
        )
        if weights.shape[0] != k:
            raise ValueError(
                f"n_components = {k} does not match the {weights.shape[0]} components of "
                "weights, means and covariances"
            )
        gmm._set_parameters(weights, means, covs)
        gmm.converged_ = _stored(data, "converged", "b")
        gmm.n_iter_ = check_int(_stored(data, "n_iter", "i"), "n_iter", 0)
        gmm.lower_bound_ = _stored(data, "lower_bound", "f")
        if np.isnan(gmm.lower_bound_) or gmm.lower_bound_ == np.inf:
            raise ValueError(f"lower_bound must be a number or -inf, got {gmm.lower_bound_!r}")
        return gmm


@overload
def _stored(data: dict, key: str, kind: Literal["i"]) -> int: ...
@overload
def _stored(data: dict, key: str, kind: Literal["f"]) -> float: ...
@overload
def _stored(data: dict, key: str, kind: Literal["U"]) -> str: ...
@overload
def _stored(data: dict, key: str, kind: Literal["b"]) -> bool: ...
def _stored(data: dict, key: str, kind: str) -> int | float | str | bool:
    """The 0-d array ``data[key]`` (written by :meth:`GaussianMixture.save`) as a Python
    scalar of ``kind`` -- integer, float (an integer is accepted), string or bool -- or an
    error naming the key (a fractional ``n_components``, a string ``tol``, an array...)."""
    arr = np.asarray(data[key])
    ok = arr.shape == () and (arr.dtype.kind == kind or (kind == "f" and arr.dtype.kind == "i"))
    if not ok:
        raise TypeError(
            f"{key} must be a scalar of kind {kind!r}, got dtype {arr.dtype} shape {arr.shape}"
        )
    converter = {"i": int, "f": float, "U": str, "b": bool}[kind]
    return converter(arr.item())


# -- EM steps ---------------------------------------------------------------------------
# Both steps are written for speed (EM spends its time here): one batched product with the
# inverse Cholesky factors instead of a triangular solve per component, a hand-written
# log-sum-exp (scipy's checks and broadcasting cost three times the arithmetic at these
# sizes) and a component-major layout (K, D, N) so that every reduction and product runs
# over a long contiguous axis. Residuals are formed before the product, not after it, so
# data far from the origin loses no digits to cancellation.
#
# Every array of size N or more lives in an :class:`_EMWork` made once per fit and reused by
# every iteration (``out=`` everywhere): a temporary of that size is beyond the allocator's
# mmap threshold, so allocating it each iteration maps and unmaps fresh pages -- a page
# fault per 4 KiB touched, about 15,000 faults and 45 ms of system time per fit at
# N = 2,800 in a fresh process. The arithmetic is the allocating steps' operation for
# operation, so the iterates are theirs bit for bit (tested); ``exp`` skips the entries whose
# value is exactly zero (:func:`_exp_in_place`), which libm would compute slowly.
class _EMWork:
    """The work buffers of one EM run on ``X (N, D)`` with ``k`` components."""

    def __init__(self, X: np.ndarray, k: int) -> None:
        n, d = X.shape
        self.XT = np.ascontiguousarray(X.T)  # (D, N)
        self.diff = np.empty((k, d, n))  # residuals x - mu_k
        self.z = np.empty((k, d, n))  # whitened residuals; in the M-step, weighted ones
        self.log_prob = np.empty((k, n))  # log eta_k N(x_i), then log pi_ik, then pi_ik
        self.expo = np.empty((k, n))  # exp(log_prob - max) of the log-sum-exp
        self.resp = np.empty((k, n))  # w_i pi_ik
        self.mask = np.empty((k, n), dtype=bool)
        self.top = np.empty(n)
        self.total = np.empty(n)
        self.log_norm = np.empty(n)


def _e_step(X, weights, means, chols, work: _EMWork | None = None):
    """Eq. (2.14): returns ``log p(x_i)`` (N,) and the responsibilities ``pi_ij`` (N, K).

    In log-space (log-sum-exp over the components), ``pi_ij = exp(log pi_ij)``. With
    ``work`` the results are views of its buffers, valid until the next step.
    """
    work = _EMWork(X, means.shape[0]) if work is None else work
    log_prob = _weighted_log_density(work, weights, means, chols)
    top = np.max(log_prob, axis=0, out=work.top)
    expo = _exp_in_place(np.subtract(log_prob, top, out=work.expo), work.mask)
    total = np.sum(expo, axis=0, out=work.total)
    log_norm = np.add(top, np.log(total, out=work.log_norm), out=work.log_norm)
    resp = _exp_in_place(np.subtract(log_prob, log_norm, out=log_prob), work.mask)
    return log_norm, resp.T


# exp(x) is exactly 0.0 in float64 for x below log(2^-1075) = -745.13 (half the smallest
# subnormal); libm takes its slow path there, and far components put most entries there.
_EXP_ZERO_BELOW = -746.0


def _exp_in_place(a: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``exp(a)`` in place, bit for bit, without evaluating the entries that are exactly 0."""
    np.less(a, _EXP_ZERO_BELOW, out=mask)
    np.copyto(a, 0.0, where=mask)
    return np.exp(a, out=a, where=np.logical_not(mask, out=mask))


def _weighted_log_density(work: _EMWork, weights, means, chols):
    """``log eta_k + log N(x_i | mu_k, L_k L_k^T)``, shape ``(K, N)`` (in ``work.log_prob``)."""
    d = means.shape[1]
    inv = np.tril(np.linalg.solve(chols, np.broadcast_to(np.eye(d), chols.shape)))
    # z_k = L_k^{-1} (x - mu_k) for all components in one batched product, (K, D, N)
    np.subtract(work.XT[None, :, :], means[:, :, None], out=work.diff)
    np.matmul(inv, work.diff, out=work.z)
    maha = np.einsum("kdn,kdn->kn", work.z, work.z, out=work.log_prob)
    half_logdet = np.sum(np.log(np.diagonal(chols, axis1=1, axis2=2)), axis=1)
    np.add(maha, d * _LOG_2PI, out=maha)
    np.multiply(maha, 0.5, out=maha)
    return np.subtract((np.log(weights) - half_logdet)[:, None], maha, out=maha)


def _logsumexp_columns(a):
    """``log sum_k exp(a_ki)`` per column of a finite ``(K, N)`` array, without overflow."""
    top = np.max(a, axis=0)
    return top + np.log(np.sum(np.exp(a - top), axis=0))


def _m_step(X, w, resp, reg_covar, work: _EMWork | None = None):
    """Eq. (2.15) with sample weights and ``reg_covar`` on the diagonal."""
    work = _EMWork(X, resp.shape[1]) if work is None else work
    wr = work.resp
    np.multiply(resp, w[:, None], out=wr.T)  # (K, N), component-major
    # The tiny floor keeps an emptied component's statistics defined (0 / 0 otherwise).
    nk = wr.sum(axis=1) + _EPS
    means = (wr @ X) / nk[:, None]
    k, d = means.shape
    covs = np.empty((k, d, d))
    # a (D, N) x (N, D) BLAS product per component: numpy's stacked matmul of these
    # shapes does not reach BLAS and is several times slower
    for j in range(k):
        diff = np.subtract(work.XT, means[j][:, None], out=work.diff[j])
        covs[j] = np.multiply(diff, wr[j], out=work.z[j]) @ diff.T
    covs = symmetrize(covs / nk[:, None, None])
    covs[:, np.arange(d), np.arange(d)] += reg_covar
    return nk / nk.sum(), means, covs


def cholesky_or_explain(covs, reg_covar):
    try:
        return np.linalg.cholesky(covs)
    except np.linalg.LinAlgError:
        raise ValueError(
            "a component covariance is singular (the component collapsed onto too few or "
            f"collinear points); increase reg_covar (now {reg_covar}) or use fewer components"
        ) from None


# -- initialisation ---------------------------------------------------------------------
def _initial_responsibilities(X, w, k, method, rng):
    n = X.shape[0]
    if method == "random":
        resp = rng.uniform(size=(n, k))
        return resp / resp.sum(axis=1, keepdims=True)
    if method == "slices":
        # Equally populated slices along the first column (time for [t, x] data).
        order = np.argsort(X[:, 0], kind="stable")
        cum = np.cumsum(w[order])
        labels_sorted = np.minimum((k * (cum - 0.5 * w[order]) / cum[-1]).astype(int), k - 1)
        labels = np.empty(n, dtype=int)
        labels[order] = labels_sorted
    else:
        scale = np.sqrt(np.average((X - np.average(X, axis=0, weights=w)) ** 2, axis=0, weights=w))
        Z = X / np.where(scale > 0, scale, 1.0)
        centers = kmeans_plusplus(Z, k, rng, sample_weight=w)
        if method == "kmeans":
            centers = _lloyd(Z, centers, w)
        labels = np.argmin(_sq_distances(Z, centers), axis=1)
    resp = np.zeros((n, k))
    resp[np.arange(n), labels] = 1.0
    return resp


def _sq_distances(X, centers):
    d2 = np.sum(X**2, axis=1)[:, None] - 2.0 * X @ centers.T + np.sum(centers**2, axis=1)[None, :]
    return np.maximum(d2, 0.0)


def kmeans_plusplus(
    X: np.ndarray,
    n_clusters: int,
    rng: np.random.Generator,
    sample_weight: np.ndarray | None = None,
    n_local_trials: int | None = None,
) -> np.ndarray:
    """Greedy k-means++ seeding (Arthur and Vassilvitskii, 2007).

    Each new center is the best (lowest potential) of ``n_local_trials`` candidates drawn
    with probability proportional to ``w_i D(x_i)^2``.

    Parameters
    ----------
    X : ndarray, shape (N, D)
    n_clusters : int
    rng : numpy.random.Generator
    sample_weight : ndarray, shape (N,), optional
    n_local_trials : int, optional
        Default ``2 + int(log(n_clusters))``.

    Returns
    -------
    ndarray, shape (n_clusters, D)
    """
    n = X.shape[0]
    w = np.ones(n) if sample_weight is None else np.asarray(sample_weight, dtype=float)
    trials = 2 + int(np.log(n_clusters)) if n_local_trials is None else int(n_local_trials)
    centers = np.empty((n_clusters, X.shape[1]))
    centers[0] = X[rng.choice(n, p=w / w.sum())]
    closest = _sq_distances(X, centers[:1])[:, 0]
    for c in range(1, n_clusters):
        potential = w * closest
        total = potential.sum()
        if total <= 0:  # fewer distinct points than clusters: repeat a point
            centers[c] = X[rng.choice(n, p=w / w.sum())]
            continue
        candidates = rng.choice(n, size=trials, p=potential / total)
        cand_d2 = np.minimum(closest[None, :], _sq_distances(X, X[candidates]).T)
        best = int(np.argmin(cand_d2 @ w))
        centers[c] = X[candidates[best]]
        closest = cand_d2[best]
    return centers


def _lloyd(X, centers, w, max_iter=100):
    labels = None
    for _ in range(max_iter):
        new_labels = np.argmin(_sq_distances(X, centers), axis=1)
        if labels is not None and np.array_equal(new_labels, labels):
            break
        labels = new_labels
        onehot = np.zeros((X.shape[0], centers.shape[0]))
        onehot[np.arange(X.shape[0]), labels] = w
        mass = onehot.sum(axis=0)
        filled = mass > 0  # an empty cluster keeps its previous center
        centers = centers.copy()
        centers[filled] = (onehot.T @ X)[filled] / mass[filled, None]
    return centers


# -- validation -------------------------------------------------------------------------
def _check_int(value, name, minimum):
    return check_int(value, name, minimum)


def _check_sample_weight(sample_weight, n):
    if sample_weight is None:
        return np.ones(n)
    w = as_float_array(sample_weight, "sample_weight", shape=(n,))
    if np.any(w < 0):
        raise ValueError("sample_weight must be non-negative")
    total = w.sum()
    if not total > 0:
        raise ValueError("sample_weight must have a positive sum")
    # Mean 1 keeps unit weights bit-identical to the unweighted algorithm.
    return w * (n / total)


def _complete_parameters(weights, means, covs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_check_parameters` of a whole mixture (``weights``, ``means``, ``covariances``)."""
    names = ("weights", "means", "covariances")
    w, m, c = _check_parameters(weights, means, covs, None, None, names=names)
    if w is None or m is None or c is None:
        raise TypeError("a Gaussian mixture needs weights, means and covariances, got None")
    return w, m, c


def _check_parameters(weights, means, covs, k, d, *, names):
    wname, mname, cname = names
    if weights is not None:
        weights = as_float_array(weights, wname, ndim=1)
        if k is not None and weights.shape != (k,):
            raise ValueError(
                f"{wname} must have shape (n_components,) = ({k},), got {weights.shape}"
            )
        k = weights.shape[0]
        if np.any(weights <= 0) or abs(weights.sum() - 1.0) > 1e-8:
            raise ValueError(f"{wname} must be positive and sum to 1, got sum {weights.sum()!r}")
        weights = weights / weights.sum()
    if means is not None:
        means = as_float_array(means, mname, ndim=2)
        expected = (k if k is not None else means.shape[0], d if d is not None else means.shape[1])
        if means.shape != expected:
            raise ValueError(f"{mname} must have shape (K, D) = {expected}, got {means.shape}")
        k, d = means.shape
    if covs is not None:
        covs = as_float_array(covs, cname, ndim=3)
        kk = k if k is not None else covs.shape[0]
        dd = d if d is not None else covs.shape[1]
        if covs.shape != (kk, dd, dd):
            raise ValueError(
                f"{cname} must have shape (K, D, D) = ({kk}, {dd}, {dd}), got {covs.shape}"
            )
        if not np.allclose(
            covs, np.swapaxes(covs, 1, 2), rtol=1e-10, atol=1e-12 * np.abs(covs).max()
        ):
            raise ValueError(f"{cname} must be symmetric")
        covs = symmetrize(covs)
        cholesky_factors(covs, cname)
    return weights, means, covs
