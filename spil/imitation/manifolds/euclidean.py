"""Euclidean space ``R^d`` as a (flat) manifold, so it composes in products."""

from __future__ import annotations

import numpy as np

from spil._util.checks import check_int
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
        sums = weights @ _augmented(points)
        return sums[:, :-2] / sums[:, -1:]

    def weighted_log_sum(
        self, mu: np.ndarray, points: np.ndarray, weights: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        # sum_n w_n p_n, sum_n w_n ||p_n||^2 and sum_n w_n in one pass over the weights
        sums = weights @ _augmented(points)
        first, second, total = sums[:, :-2], sums[:, -2], sums[:, -1]
        step = first - total[:, None] * mu
        # sum_n w_n ||p_n - mu||^2 expanded; exact enough for line-search comparisons.
        sq = second - 2.0 * np.sum(first * mu, axis=1) + total * np.sum(mu * mu, axis=1)
        return step, sq

    def weighted_transported_covariance(
        self,
        mu: np.ndarray,
        points: np.ndarray,
        covs: np.ndarray,
        weights: np.ndarray,
        chunk: int = 0,
    ) -> np.ndarray:
        n, d = len(points), self.dim
        return (weights @ np.asarray(covs, dtype=float).reshape(n, d * d)).reshape(-1, d, d)


def _augmented(points: np.ndarray) -> np.ndarray:
    """``[p_n, ||p_n||^2, 1]`` rows, ``(N, d + 2)``: the weighted sums of a flat factor are
    one ``(Q, N) x (N, d + 2)`` product."""
    points = np.asarray(points, dtype=float)
    return np.column_stack([points, np.sum(points * points, axis=1), np.ones(len(points))])
