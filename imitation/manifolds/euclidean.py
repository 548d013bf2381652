"""Euclidean space ``R^d`` as a (flat) manifold, so it composes in products."""

from __future__ import annotations

import numpy as np

from spil.imitation._checks import check_int
from spil.imitation.manifolds.base import Manifold


class Euclidean(Manifold):
    """``R^d``: ``Exp_p(v) = p + v``, ``Log_p(q) = q - p``, transport is the identity.

    Parameters
    ----------
    dim : int
        Dimension ``d``.
    """

    def __init__(self, dim: int) -> None:
        self.dim = check_int(dim, "dim")
        self.ambient_dim = self.dim

    def __repr__(self) -> str:
        return f"Euclidean({self.dim})"

    def _identity(self) -> tuple:
        return (self.dim,)

    def exp(self, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        p, v = self._ambient(p=p, v=v)
        return p + v

    def log(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        p, q = self._ambient(p=p, q=q)
        return q - p

    def dist(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        return np.linalg.norm(self.log(p, q), axis=-1)

    def retract(self, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        return self.exp(p, v)

    def transport(self, p: np.ndarray, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        p, q, v = self._ambient(p=p, q=q, v=v)
        shape = np.broadcast_shapes(p.shape, q.shape, v.shape)
        return np.broadcast_to(v, shape).copy()

    def transport_covariance(self, p: np.ndarray, q: np.ndarray, cov: np.ndarray) -> np.ndarray:
        p, q = self._ambient(p=p, q=q)
        shape = np.broadcast_shapes(np.shape(p)[:-1], np.shape(q)[:-1], np.shape(cov)[:-2])
        return np.broadcast_to(np.asarray(cov, dtype=float), shape + np.shape(cov)[-2:]).copy()

    def project_tangent(self, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        p, v = self._ambient(p=p, v=v)
        return np.broadcast_to(v, np.broadcast_shapes(p.shape, v.shape)).copy()

    def project(self, x: np.ndarray) -> np.ndarray:
        (x,) = self._ambient(x=x)
        return x.copy()

    def on_manifold_error(self, p: np.ndarray) -> np.ndarray:
        (p,) = self._ambient(p=p)
        return np.zeros(p.shape[:-1])

    def tangent_basis(self, p: np.ndarray) -> np.ndarray:
        (p,) = self._ambient(p=p)
        return np.broadcast_to(np.eye(self.dim), p.shape[:-1] + (self.dim, self.dim)).copy()

    def random_points(self, rng: np.random.Generator, size: int | tuple = ()) -> np.ndarray:
        size = (size,) if isinstance(size, int) else tuple(size)
        return rng.standard_normal(size + (self.dim,))

    def initial_means(self, points: np.ndarray, weights: np.ndarray) -> np.ndarray:
        return (weights @ points) / weights.sum(axis=1, keepdims=True)

    def weighted_log_sum(
        self, mu: np.ndarray, points: np.ndarray, weights: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        total = weights.sum(axis=1, keepdims=True)
        step = weights @ points - total * mu
        # sum_n w_n ||p_n - mu||^2 expanded; exact enough for line-search comparisons.
        sq = (
            weights @ np.sum(points * points, axis=1)
            - 2.0 * np.sum((weights @ points) * mu, axis=1)
            + total[:, 0] * np.sum(mu * mu, axis=1)
        )
        return step, sq

    def weighted_transported_covariance(
        self,
        mu: np.ndarray,
        points: np.ndarray,
        covs: np.ndarray,
        weights: np.ndarray,
        chunk: int = 0,
    ) -> np.ndarray:
        return np.einsum("qn,nab->qab", weights, covs)
