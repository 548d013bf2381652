"""The circular generalised cylinder ``R^2 x S^1`` of the thesis (Table 8.1, second column).

A point is given in cylindrical coordinates ``(r, z, phi)`` (radial distance from the
axis, height, azimuth); as a Riemannian manifold it is the product of the Euclidean
plane of ``(r, z)`` and the circle of ``phi``. Its ambient representation here is the
4-vector ``[r, z, cos phi, sin phi]``.

Table 8.1 is garbled in the thesis text; derived from the product structure (and
checked numerically in the tests), the operations are, with ``a = (r, z)`` and
``s = (cos phi, sin phi)``:

- ``dist(p, q)^2 = ||a_q - a_p||^2 + angle(s_p, s_q)^2`` with the angle in ``[0, pi]``
  (the thesis's ``arccos(s_p^T s_q)``);
- ``Log_p(q) = [a_q - a_p, dphi * t_p]`` with ``dphi`` the signed wrapped angle
  difference in ``(-pi, pi]`` and ``t_p = (-sin phi_p, cos phi_p)`` the unit tangent;
- ``Exp_p(v) = [a_p + v_a, rotate(s_p, v_s . t_p)]``; the retraction normalises
  ``s_p + v_s`` (Table 8.1);
- ``grad_p dist^2(p, q) = -2 Log_p(q)``;
- parallel transport is the identity on ``(dr, dz)`` and maps ``dphi t_p`` to ``dphi t_q``.

The metric is the product metric ``dr^2 + dz^2 + dphi^2`` that the thesis uses, not the
metric of a surface embedded in ``R^3`` (which would weigh ``dphi`` by ``r``). ``r`` is
not constrained to be positive: the manifold is all of ``R^2 x S^1``.

In the intrinsic coordinates ``(dr, dz, dphi)`` of :meth:`tangent_basis` the manifold is
flat and parallel transport is the identity, which makes transported covariances cheap.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array
from spil._util.linalg import symmetrize
from spil.imitation.manifolds.euclidean import Euclidean
from spil.imitation.manifolds.product import ProductManifold
from spil.imitation.manifolds.sphere import Sphere


class GeneralizedCylinder(ProductManifold):
    """``R^2 x S^1`` in ambient coordinates ``[r, z, cos phi, sin phi]``."""

    def __init__(self) -> None:
        super().__init__([Euclidean(2), Sphere(dim=1)])

    def __repr__(self) -> str:
        return "GeneralizedCylinder()"

    @staticmethod
    def from_cylindrical(rzphi: ArrayLike) -> np.ndarray:
        """Ambient points ``(..., 4)`` from cylindrical coordinates ``(..., 3) = (r, z, phi)``."""
        c = as_float_array(rzphi, "rzphi")
        if c.ndim < 1 or c.shape[-1] != 3:
            raise ValueError(f"rzphi must have shape (..., 3), got {c.shape}")
        return np.concatenate([c[..., :2], np.cos(c[..., 2:]), np.sin(c[..., 2:])], axis=-1)

    @staticmethod
    def to_cylindrical(points: ArrayLike) -> np.ndarray:
        """``(r, z, phi)`` with ``phi`` in ``(-pi, pi]``, shape ``(..., 3)``."""
        p = np.asarray(points, dtype=float)
        return np.concatenate([p[..., :2], np.arctan2(p[..., 3:4], p[..., 2:3])], axis=-1)

    @staticmethod
    def to_cartesian(points: ArrayLike) -> np.ndarray:
        """Cartesian ``(x, y, z) = (r cos phi, r sin phi, z)`` of ambient points, ``(..., 3)``."""
        p = np.asarray(points, dtype=float)
        return np.stack([p[..., 0] * p[..., 2], p[..., 0] * p[..., 3], p[..., 1]], axis=-1)

    def weighted_transported_covariance(
        self,
        mu: np.ndarray,
        points: np.ndarray,
        covs: np.ndarray,
        weights: np.ndarray,
        chunk: int = 0,
    ) -> np.ndarray:
        intrinsic = self.covariance_to_intrinsic(points, covs)
        d = self.dim
        # one (Q, N) x (N, d^2) BLAS product (einsum does not reach BLAS for this pattern)
        summed = (weights @ intrinsic.reshape(len(points), d * d)).reshape(-1, d, d)
        return self.covariance_from_intrinsic(mu, summed)

    def transport_covariance(self, p: np.ndarray, q: np.ndarray, cov: np.ndarray) -> np.ndarray:
        return symmetrize(self.covariance_from_intrinsic(q, self.covariance_to_intrinsic(p, cov)))
