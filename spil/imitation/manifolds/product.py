"""Cartesian products of manifolds (e.g. position x orientation, ``R^2 x S^1``).

As the thesis notes in chapter 8, every operation of ``M_1 x M_2`` is the concatenation of
the factors' operations; the product metric makes ``dist^2 = sum_i dist_i^2``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from spil.imitation.manifolds.base import Manifold


class ProductManifold(Manifold):
    """``M_1 x ... x M_k`` with points stored as the concatenation of the factors' ambient vectors.

    Parameters
    ----------
    factors : sequence of Manifold
    """

    def __init__(self, factors: Sequence[Manifold]) -> None:
        factors = list(factors)
        if not factors or not all(isinstance(f, Manifold) for f in factors):
            raise TypeError("factors must be a non-empty sequence of Manifold instances")
        self.factors = factors
        self.ambient_dim = sum(f.ambient_dim for f in factors)
        self.dim = sum(f.dim for f in factors)
        self._splits = np.cumsum([f.ambient_dim for f in factors])[:-1]
        self._tangent_splits = np.cumsum([f.dim for f in factors])[:-1]

    def __repr__(self) -> str:
        return "ProductManifold([" + ", ".join(map(repr, self.factors)) + "])"

    def _identity(self) -> tuple:
        return tuple(self.factors)

    @property
    def length_scale(self) -> float:
        return max(f.length_scale for f in self.factors)

    def split(self, x: np.ndarray, name: str = "x") -> list[np.ndarray]:
        """Factor components of ambient arrays ``(..., A)`` (``name`` is used in errors)."""
        (x,) = self._ambient(**{name: x})
        return np.split(x, self._splits, axis=-1)

    def _map(self, name: str, **arrays) -> np.ndarray:
        parts = [self.split(a, key) for key, a in arrays.items()]
        out = [getattr(f, name)(*(p[i] for p in parts)) for i, f in enumerate(self.factors)]
        shape = np.broadcast_shapes(*(o.shape[:-1] for o in out))
        return np.concatenate([np.broadcast_to(o, shape + o.shape[-1:]) for o in out], axis=-1)

    def exp(self, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        return self._map("exp", p=p, v=v)

    def log(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        return self._map("log", p=p, q=q)

    def retract(self, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        return self._map("retract", p=p, v=v)

    def transport(self, p: np.ndarray, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        return self._map("transport", p=p, q=q, v=v)

    def project_tangent(self, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        return self._map("project_tangent", p=p, v=v)

    def project(self, x: np.ndarray) -> np.ndarray:
        return np.concatenate([f.project(c) for f, c in zip(self.factors, self.split(x))], -1)

    def dist(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        pairs = zip(self.factors, self.split(p, "p"), self.split(q, "q"))
        d2 = sum(f.dist(a, b) ** 2 for f, a, b in pairs)
        return np.sqrt(d2)

    def on_manifold_error(self, p: np.ndarray) -> np.ndarray:
        errs = [f.on_manifold_error(c) for f, c in zip(self.factors, self.split(p, "p"))]
        return np.max(np.stack(np.broadcast_arrays(*errs), axis=0), axis=0)

    def tangent_basis(self, p: np.ndarray) -> np.ndarray:
        """Block-diagonal basis ``(..., A, d)`` of the factors' bases."""
        parts = self.split(p, "p")
        batch = parts[0].shape[:-1]
        out = np.zeros(batch + (self.ambient_dim, self.dim))
        a0 = d0 = 0
        for f, c in zip(self.factors, parts):
            out[..., a0 : a0 + f.ambient_dim, d0 : d0 + f.dim] = f.tangent_basis(c)
            a0 += f.ambient_dim
            d0 += f.dim
        return out

    def random_points(self, rng: np.random.Generator, size: int | tuple = ()) -> np.ndarray:
        return np.concatenate([f.random_points(rng, size) for f in self.factors], axis=-1)

    def weighted_log_sum(
        self, mu: np.ndarray, points: np.ndarray, weights: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        steps, objective = [], np.zeros(len(mu))
        for f, m, p in zip(self.factors, self.split(mu), self.split(points)):
            s, o = f.weighted_log_sum(m, p, weights)
            steps.append(s)
            objective = objective + o
        return np.concatenate(steps, axis=-1), objective

    def initial_means(self, points: np.ndarray, weights: np.ndarray) -> np.ndarray:
        return np.concatenate(
            [f.initial_means(p, weights) for f, p in zip(self.factors, self.split(points))], -1
        )
