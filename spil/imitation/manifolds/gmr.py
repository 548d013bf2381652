"""Gaussian mixture regression with manifold outputs (thesis 2.3, eqs. 2.16-2.23).

The joint mixture lives on ``R^{D_in} x M_out`` (Euclidean inputs such as time or phase).
For component ``h`` with intrinsic covariance blocks ``Sigma_tt, Sigma_yt, Sigma_yy`` at
its mean ``(mu_t, mu_y)``:

- activation ``w_h(t)`` as (2.17);
- conditional mean (2.18) in ``T_{mu_y} M_out``: ``delta_h = Sigma_yt Sigma_tt^{-1} (t - mu_t)``,
  mapped to the manifold as ``muhat_h(t) = Exp_{mu_y}(delta_h)``;
- conditional covariance (2.19) ``Sigma_yy - Sigma_yt Sigma_tt^{-1} Sigma_ty`` at ``mu_y``,
  parallel-transported to ``muhat_h(t)``;
- the mixture mean by the iterative weighted mean (2.22)-(2.23),
  ``m = sum_h w_h Log_muhat(muhat_h)``, ``muhat <- Exp_muhat(m)``, until ``|m| <= tol L``;
- the mixture covariance, the manifold form of (2.21): every component covariance and the
  spread ``Log_muhat(muhat_h) Log_muhat(muhat_h)^T`` taken in ``T_muhat M``,
  ``Sigma = sum_h w_h (Gamma_{muhat_h -> muhat} Sigma_h Gamma^T + l_h l_h^T)``.
"""

from __future__ import annotations

import warnings

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import logsumexp

from spil._util.checks import as_float_array, check_int, check_positive
from spil._util.linalg import symmetrize
from spil.imitation.base import NotFittedError
from spil.imitation.manifolds.base import Manifold
from spil.imitation.manifolds.euclidean import Euclidean
from spil.imitation.manifolds.frechet import FrechetConvergenceWarning
from spil.imitation.manifolds.gmm import RiemannianGaussianMixture
from spil.imitation.manifolds.product import ProductManifold
from spil.imitation.manifolds.reference import ManifoldReference


def joint_manifold(output: Manifold, n_inputs: int = 1) -> ProductManifold:
    """``R^{n_inputs} x output``, the manifold of ``[x, y]`` samples."""
    return ProductManifold([Euclidean(n_inputs), output])


class RiemannianGMR:
    """GMR from a fitted :class:`RiemannianGaussianMixture` on ``R^{D_in} x M_out``.

    Parameters
    ----------
    gmm : RiemannianGaussianMixture
        Fitted on a ``ProductManifold([Euclidean(D_in), M_out])``.
    tol : float
        Tolerance of the iterative mean (2.22)-(2.23), relative to the length scale.
    max_iter : int
    """

    def __init__(
        self, gmm: RiemannianGaussianMixture, tol: float = 1e-12, max_iter: int = 100
    ) -> None:
        joint = gmm.manifold
        if not (
            isinstance(joint, ProductManifold)
            and len(joint.factors) == 2
            and isinstance(joint.factors[0], Euclidean)
        ):
            raise ValueError("gmm must be fitted on ProductManifold([Euclidean(D_in), output])")
        if not hasattr(gmm, "means_"):
            raise NotFittedError("gmm is not fitted; fit it before building the GMR")
        self.gmm = gmm
        self.tol = check_positive(tol, "tol")
        self.max_iter = check_int(max_iter, "max_iter")
        self.n_inputs = joint.factors[0].dim
        self.output_manifold = joint.factors[1]
        di = self.n_inputs
        cov = gmm.covariances_
        self._mu_t = gmm.means_[:, :di]
        self._mu_y = gmm.means_[:, di:]
        stt, syt, syy = cov[:, :di, :di], cov[:, di:, :di], cov[:, di:, di:]
        self._chol_tt = np.linalg.cholesky(stt)
        self._gain = np.swapaxes(np.linalg.solve(stt, np.swapaxes(syt, 1, 2)), 1, 2)  # Syt Stt^-1
        cond = symmetrize(syy - self._gain @ np.swapaxes(syt, 1, 2))
        self._cond_cov = self.output_manifold.covariance_from_intrinsic(self._mu_y, cond)

    def predict(self, inputs: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Means ``(Q, A)`` on ``M_out`` and tangent covariances ``(Q, A, A)``."""
        x = as_float_array(inputs, "inputs", ndim=(1, 2))
        if x.ndim == 1:
            x = x[:, None]
        if x.shape[1] != self.n_inputs:
            raise ValueError(f"inputs must have shape (Q, {self.n_inputs}), got {x.shape}")
        m = self.output_manifold
        diff = x[:, None, :] - self._mu_t[None]  # (Q, H, Di)
        z = np.linalg.solve(self._chol_tt[None], diff[..., None])[..., 0]
        logdet = np.sum(np.log(np.diagonal(self._chol_tt, axis1=-2, axis2=-1)), axis=-1)
        logp = np.log(self.gmm.weights_) - 0.5 * np.sum(z * z, -1) - logdet
        w = np.exp(logp - logsumexp(logp, axis=1, keepdims=True))  # (2.17)
        delta_intr = np.einsum("hdi,qhi->qhd", self._gain, diff)  # (2.18), tangent at mu_y
        delta = np.einsum("had,qhd->qha", m.tangent_basis(self._mu_y), delta_intr)
        mu_h = m.exp(self._mu_y[None], delta)  # (Q, H, A)
        cov_h = m.transport_covariance(self._mu_y[None], mu_h, self._cond_cov[None])
        mean = mu_h[np.arange(len(x)), np.argmax(w, axis=1)]
        for _ in range(self.max_iter):  # (2.22)-(2.23)
            logs = m.log(mean[:, None, :], mu_h)
            step = np.einsum("qh,qha->qa", w, logs)
            mean = m.exp(mean, step)
            step_norm = np.linalg.norm(step, axis=1)
            if np.max(step_norm) <= self.tol * m.length_scale:
                break
        else:
            warnings.warn(
                f"the iterative GMR mean (2.22)-(2.23) did not reach |m| <= "
                f"{self.tol * m.length_scale:.2g} in {self.max_iter} iterations for "
                f"{int(np.sum(step_norm > self.tol * m.length_scale))} of {len(x)} inputs "
                f"(max |m| {step_norm.max():.3g})",
                FrechetConvergenceWarning,
                stacklevel=2,
            )
        logs = m.log(mean[:, None, :], mu_h)
        moved = m.transport_covariance(mu_h, mean[:, None, :], cov_h)
        cov = np.einsum("qh,qhab->qab", w, moved + logs[..., :, None] * logs[..., None, :])
        return mean, m.project_covariance(mean, cov)

    def reference(self, inputs: ArrayLike, duration: float | None = None) -> ManifoldReference:
        """The probabilistic reference ``{x_n, (mu_n, Sigma_n)}`` at ``inputs``."""
        mean, cov = self.predict(inputs)
        return ManifoldReference(self.output_manifold, np.asarray(inputs), mean, cov, duration)


def fit_manifold_reference(
    output: Manifold,
    inputs: ArrayLike,
    points: ArrayLike,
    query_inputs: ArrayLike,
    n_components: int = 8,
    reg_covar: float = 1e-6,
    duration: float | None = None,
) -> tuple[ManifoldReference, RiemannianGMR]:
    """Demonstrations -> Riemannian GMM -> GMR reference, the manifold pipeline of 9.1.3.

    Parameters
    ----------
    output : Manifold
    inputs : (M,) or (M, D_in)
        Stacked inputs (time/phase) of all demonstration samples.
    points : (M, A)
        Stacked samples on ``output``.
    query_inputs : (N,) or (N, D_in)
        Inputs of the reference points.
    """
    x = as_float_array(inputs, "inputs", ndim=(1, 2))
    x = x[:, None] if x.ndim == 1 else x
    y = output.check_points(points, "points")
    if y.shape != (x.shape[0], output.ambient_dim):
        raise ValueError(
            f"points must have shape ({x.shape[0]}, {output.ambient_dim}), got {y.shape}"
        )
    joint = joint_manifold(output, x.shape[1])
    gmm = RiemannianGaussianMixture(joint, n_components=n_components, reg_covar=reg_covar)
    gmm.fit(np.concatenate([x, y], axis=1))
    gmr = RiemannianGMR(gmm)
    return gmr.reference(query_inputs, duration), gmr
