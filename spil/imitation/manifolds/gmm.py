"""Gaussian mixtures on Riemannian manifolds by EM in tangent spaces (Zeestraten et al. 2017b).

Component ``k`` is a Riemannian Gaussian (8.1) with mean ``mu_k`` on the (joint) manifold
and covariance ``Sigma_k`` expressed in intrinsic coordinates of ``T_{mu_k} M`` (the
manifold's :meth:`~spil.imitation.manifolds.base.Manifold.tangent_basis`). EM alternates

- E-step: ``gamma_ik ~ pi_k N(B_k^T Log_{mu_k}(xi_i); 0, Sigma_k)`` (log-sum-exp);
- M-step: ``pi_k = sum_i gamma_ik / N``; ``mu_k`` the ``gamma``-weighted Karcher mean
  (iterated ``mu <- Exp_mu(sum_i gamma_ik Log_mu(xi_i) / sum_i gamma_ik)``, eq. 2.22-2.23
  with the data as points); ``Sigma_k`` the weighted scatter of ``B_k^T Log_{mu_k}(xi_i)``
  plus a ridge ``reg_covar`` (relative to the average data variance) — the manifold version
  of (2.15).

For time-indexed trajectories the joint manifold is ``R^{D_in} x M_out`` and
:class:`RiemannianGaussianMixture` is initialised by splitting the data into equal
input (time) bins, which is deterministic.

References
----------
Zeestraten, Havoutis, Silverio, Calinon & Caldwell (2017), "An approach for imitation
learning on Riemannian manifolds", IEEE RA-L 2(3).
"""

from __future__ import annotations

import warnings

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import logsumexp

from spil._util.checks import check_int, check_positive
from spil._util.linalg import symmetrize
from spil.imitation.gmm import cholesky_or_explain
from spil.imitation.manifolds.base import Manifold
from spil.imitation.manifolds.frechet import weighted_frechet_mean


class RiemannianGaussianMixture:
    """Gaussian mixture model on a manifold, fitted by EM in tangent spaces.

    Parameters
    ----------
    manifold : Manifold
        The manifold of the data (for trajectories, ``ProductManifold([Euclidean(1), M])``).
    n_components : int
    max_iter : int
    tol : float
        Stop when the average log-likelihood improves by less than ``tol``.
    reg_covar : float
        Ridge added to every covariance, relative to the mean intrinsic data variance.
    init : {"input_bins", "random"}
        ``"input_bins"`` splits the data into ``K`` equal bins of the first ambient
        coordinate (time); ``"random"`` picks ``K`` data points as initial means.
    random_state : int
    """

    def __init__(
        self,
        manifold: Manifold,
        n_components: int = 5,
        max_iter: int = 300,
        tol: float = 1e-5,
        reg_covar: float = 1e-6,
        init: str = "input_bins",
        random_state: int = 0,
    ) -> None:
        if not isinstance(manifold, Manifold):
            raise TypeError(f"manifold must be a Manifold, got {type(manifold).__name__}")
        if init not in ("input_bins", "random"):
            raise ValueError(f"init must be 'input_bins' or 'random', got {init!r}")
        self.manifold = manifold
        self.n_components = check_int(n_components, "n_components")
        self.max_iter = check_int(max_iter, "max_iter")
        self.tol = check_positive(tol, "tol")
        self.reg_covar = check_positive(reg_covar, "reg_covar", allow_zero=True)
        self.init = init
        self.random_state = random_state

    # ---------------------------------------------------------------- helpers
    def _tangent_coords(self, data: np.ndarray, means: np.ndarray) -> np.ndarray:
        """``B_k^T Log_{mu_k}(xi_i)``, shape ``(N, K, d)``."""
        m = self.manifold
        logs = m.log(means[None, :, :], data[:, None, :])
        return np.einsum("kad,nka->nkd", m.tangent_basis(means), logs)

    def _log_resp(self, coords, weights, chols):
        d = coords.shape[-1]
        z = np.linalg.solve(chols[None], coords[..., None])[..., 0]
        logdet = 2 * np.sum(np.log(np.diagonal(chols, axis1=-2, axis2=-1)), axis=-1)
        logp = -0.5 * (np.sum(z * z, -1) + logdet + d * np.log(2 * np.pi)) + np.log(weights)
        norm = np.asarray(logsumexp(logp, axis=1))
        return logp - norm[:, None], norm

    def _karcher(self, data, resp_t, init):
        res = weighted_frechet_mean(self.manifold, data, resp_t, init=init, tol=1e-12, warn=False)
        return res.means

    def _covariances(self, data, resp, means, reg):
        coords = self._tangent_coords(data, means)
        nk = resp.sum(axis=0)
        cov = np.einsum("nk,nkd,nke->kde", resp, coords, coords) / nk[:, None, None]
        return symmetrize(cov) + reg * np.eye(self.manifold.dim)

    # ------------------------------------------------------------------- fit
    def fit(self, data: ArrayLike) -> RiemannianGaussianMixture:
        """Fit on manifold points ``data (N, A)``."""
        m = self.manifold
        x = m.check_points(data, "data")
        if x.ndim != 2:
            raise ValueError(f"data must have shape (N, {m.ambient_dim}), got {x.shape}")
        n, k = x.shape[0], self.n_components
        if n < 2 * k:
            raise ValueError(f"need at least 2 * n_components = {2 * k} points, got {n}")
        # Initial responsibilities.
        if self.init == "input_bins":
            order = np.argsort(x[:, 0], kind="stable")
            labels = np.empty(n, dtype=int)
            labels[order] = np.minimum(np.arange(n) * k // n, k - 1)
        else:
            rng = np.random.default_rng(self.random_state)
            centres = x[rng.choice(n, size=k, replace=False)]
            labels = np.argmin(m.dist(x[:, None], centres[None]), axis=1)
        resp = np.eye(k)[labels]
        init_means = x[[np.flatnonzero(labels == j)[0] for j in range(k)]]
        means = self._karcher(x, resp.T / resp.sum(0)[:, None], init_means)
        base = self._tangent_coords(x, means[:1])[:, 0]
        reg = self.reg_covar * max(float(np.mean(np.sum(base**2, -1))) / m.dim, 1e-300)
        weights = resp.mean(axis=0)
        covs = self._covariances(x, resp, means, reg)
        prev = -np.inf
        self.converged_ = False
        for it in range(1, self.max_iter + 1):  # noqa: B007 - reported as n_iter_
            chols = cholesky_or_explain(covs, self.reg_covar)
            log_resp, norm = self._log_resp(self._tangent_coords(x, means), weights, chols)
            ll = float(np.mean(norm))
            resp = np.exp(log_resp)
            nk = resp.sum(axis=0) + 10 * np.finfo(float).tiny
            weights = nk / n
            means = self._karcher(x, (resp / nk).T, means)
            covs = self._covariances(x, resp, means, reg)
            if abs(ll - prev) < self.tol:
                self.converged_ = True
                break
            prev = ll
        if not self.converged_:
            warnings.warn("Riemannian EM did not converge", UserWarning, stacklevel=2)
        self.weights_, self.means_, self.covariances_ = weights, means, covs
        self.n_iter_, self.lower_bound_ = it, ll
        return self

    def score_samples(self, data: ArrayLike) -> np.ndarray:
        """Log-density (8.1 mixture) of points ``(N, A)``, shape ``(N,)``."""
        x = self.manifold.check_points(data, "data")
        chols = np.linalg.cholesky(self.covariances_)
        _, norm = self._log_resp(self._tangent_coords(x, self.means_), self.weights_, chols)
        return norm
