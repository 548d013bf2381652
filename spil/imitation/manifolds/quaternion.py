"""Unit quaternions ``S^3`` as orientations, with ``q`` and ``-q`` identified.

A rotation is represented by either of two antipodal unit quaternions, so the
orientation manifold is the projective space ``S^3 / {+-1} = RP^3``. This class keeps
points as unit 4-vectors ``(w, x, y, z)`` (scalar first) and handles the sign:

- ``log(p, q)``, ``dist`` and ``transport`` use the representative of ``q`` in the
  hemisphere of ``p`` (``p . q >= 0``), so distances are at most ``pi/2`` on ``S^3``
  (a rotation angle of ``pi``); the rotation angle between the orientations is
  ``2 dist``.
- The cut locus of ``p`` is ``{q : p . q = 0}`` (relative rotations by ``pi``): there both
  representatives are equally close and ``q`` is used *as given* (no flip), which is
  deterministic and finite.
- ``transport(p, q, v)`` returns the vector as a tangent vector at the representative
  ``q`` that was passed in: if ``-q`` was the closer representative, the transported
  vector at ``-q`` is mapped to ``q`` by the differential of ``x -> -x`` (a sign flip).
  Covariances (``v v^T``) are unaffected by that sign.
- ``exp`` is the ``S^3`` exponential and returns whichever representative it reaches.

The tangent basis is the left-trivialised frame ``q (0, e_i)``, ``i = 1, 2, 3``: smooth
everywhere and orthonormal, so intrinsic coordinates are half the rotation vector in the
body frame (``Exp_q(q (0, omega/2))`` is ``q`` rotated by ``|omega|`` about ``omega``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from spil.imitation.manifolds.sphere import Sphere


def quaternion_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a b`` of quaternions ``(..., 4)`` in ``(w, x, y, z)`` order."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quaternion_from_rotvec(rotvec: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(..., 4)`` of the rotation vector ``(..., 3)`` (angle times axis)."""
    rv = np.asarray(rotvec, dtype=float)
    angle = np.linalg.norm(rv, axis=-1, keepdims=True)
    return np.concatenate([np.cos(angle / 2), 0.5 * np.sinc(angle / (2 * np.pi)) * rv], axis=-1)


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of unit quaternions ``(..., 4)``."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def align_signs(quaternions: np.ndarray, axis: int = 0) -> np.ndarray:
    """Flip signs along ``axis`` so consecutive quaternions have non-negative dot products
    (a sign-continuous sequence, as recorded orientations should be before fitting)."""
    q = np.moveaxis(np.array(quaternions, dtype=float), axis, 0)
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    flips = np.concatenate([np.ones((1,) + dots.shape[1:]), np.where(dots < 0, -1.0, 1.0)])
    q = q * np.cumprod(flips, axis=0)[..., None]
    return np.moveaxis(q, 0, axis)


class UnitQuaternions(Sphere):
    """Orientations as unit quaternions ``(w, x, y, z)``, ``q ~ -q`` (see the module notes)."""

    _antipodal_identified = True

    def __init__(self) -> None:
        super().__init__(dim=3, radius=1.0)

    def __repr__(self) -> str:
        return "UnitQuaternions()"

    def _signed(self, p, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(p, sign * q, sign)`` with ``sign = +-1`` putting ``q`` in the hemisphere of ``p``."""
        p, q = self._ambient(p=p, q=q)
        sign = np.where(np.sum(p * q, axis=-1, keepdims=True) < 0, -1.0, 1.0)
        return p, sign * q, sign

    def log(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        p, q, _ = self._signed(p, q)
        return super().log(p, q)

    def dist(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        p, q, _ = self._signed(p, q)
        return super().dist(p, q)

    def transport(self, p: np.ndarray, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        p, q, sign = self._signed(p, q)
        return sign * super().transport(p, q, v)

    def transport_map(self, p: ArrayLike, q: ArrayLike) -> np.ndarray:
        p, q, sign = self._signed(p, q)
        return sign[..., None] * super().transport_map(p, q)

    def tangent_basis(self, p: np.ndarray) -> np.ndarray:
        (p,) = self._ambient(p=p)
        eye = np.eye(4)[1:]  # pure unit quaternions (0, e_i)
        cols = quaternion_multiply(p[..., None, :], eye)  # (..., 3, 4)
        return np.swapaxes(cols, -1, -2)

    def initial_means(self, points: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """Starting points for the weighted Frechet mean: the leading eigenvector of the
        weighted scatter ``sum_n w_n p_n p_n^T`` (sign-free, so no hemisphere alignment is
        needed; it is the quaternion mean of Markley et al. 2007 and close to the Frechet
        mean when the weights concentrate). One ``(Q, N) x (N, 10)`` product and a batched
        ``4 x 4`` eigendecomposition, instead of several passes over the ``(Q, N)`` weights."""
        up = self._unit(points)
        iu, il = np.triu_indices(4)
        scatter = np.empty((len(weights), 4, 4))
        packed = weights @ (up[:, iu] * up[:, il])
        scatter[:, iu, il] = packed
        scatter[:, il, iu] = packed
        return self.canonical(np.linalg.eigh(scatter)[1][:, :, -1])

    def canonical(self, q: ArrayLike) -> np.ndarray:
        """The representative with a non-negative scalar part."""
        (q,) = self._ambient(q=q)
        return np.where(q[..., :1] < 0, -q, q)
