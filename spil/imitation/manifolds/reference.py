"""Reference trajectories with manifold-valued means: ``{x_n, (mu_n, Sigma_n)}`` (Algorithm 3,
line 2), the manifold counterpart of :class:`spil.imitation.reference.ReferenceTrajectory`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spil._util.checks import as_float_array
from spil._util.linalg import symmetrize
from spil.imitation.manifolds.base import Manifold
from spil.imitation.reference import InputPoints, check_duration, set_read_only


@dataclass(frozen=True)
class ManifoldReference(InputPoints):
    """A Riemannian Gaussian ``N_M(mu_n, Sigma_n)`` (eq. 8.1) per input point.

    Parameters
    ----------
    manifold : Manifold
    inputs : array_like, shape (N,) or (N, D_in)
        Euclidean inputs ``x_n`` (time, phase).
    means : array_like, shape (N, A)
        ``mu_n`` on the manifold (ambient coordinates; off by more than ``1e-8 L`` raises).
    covariances : array_like, shape (N, A, A)
        Tangent covariances at ``mu_n`` in ambient coordinates: symmetric, no normal
        component (it is projected away if below ``1e-10`` relative), SPD on the tangent space.
    duration : float, optional
        Real duration when ``inputs`` is a normalised phase.
    """

    manifold: Manifold
    inputs: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    duration: float | None = None

    def __post_init__(self) -> None:
        m = self.manifold
        if not isinstance(m, Manifold):
            raise TypeError(f"manifold must be a Manifold, got {type(m).__name__}")
        x = as_float_array(self.inputs, "inputs", ndim=(1, 2))
        if x.ndim == 1:
            x = x[:, None]
        n = x.shape[0]
        if n < 1:
            raise ValueError("inputs must contain at least one point")
        mu = m.check_points(self.means, "means")
        if mu.shape != (n, m.ambient_dim):
            raise ValueError(
                f"means must have shape (N, A) = ({n}, {m.ambient_dim}), got {mu.shape}"
            )
        a = m.ambient_dim
        cov = as_float_array(self.covariances, "covariances", shape=(n, a, a))
        cov = symmetrize(cov)
        scale = np.max(np.abs(cov), axis=(1, 2))
        projected = m.project_covariance(mu, cov)
        leak = np.max(np.abs(cov - projected), axis=(1, 2))
        if np.any(leak > 1e-10 * np.maximum(scale, 1e-300)):
            raise ValueError("covariances must be tangent (no component along the normal of means)")
        lam_min, _ = m.tangent_spd_error(mu, projected)
        if np.any(lam_min <= 0):
            raise ValueError("covariances must be positive definite on the tangent space")
        if self.duration is not None:
            object.__setattr__(self, "duration", check_duration(self.duration))
        set_read_only(self, inputs=x, means=mu, covariances=projected)

    def intrinsic_covariances(self) -> np.ndarray:
        """``(N, d, d)`` covariances in the manifold's tangent basis."""
        return self.manifold.covariance_to_intrinsic(self.means, self.covariances)

    def subsample(self, step: int) -> ManifoldReference:
        """Every ``step``-th point (always keeping the last one)."""
        idx = np.unique(np.r_[np.arange(0, self.n_points, int(step)), self.n_points - 1])
        return ManifoldReference(
            self.manifold, self.inputs[idx], self.means[idx], self.covariances[idx], self.duration
        )
