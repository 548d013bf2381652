"""The small Riemannian-manifold interface used by the manifold estimators (chapter 8).

Points are stored in an *ambient* (embedding) coordinate vector of length ``A``
(``ambient_dim``); tangent vectors are ambient vectors of the same length that lie in
the ``d``-dimensional tangent space (``dim``). Every manifold here carries the metric
induced by the ambient dot product, so ``inner(p, u, v) = u . v`` and a tangent
covariance is an ``(A, A)`` symmetric matrix whose range is the tangent space (it is
singular along the normal directions). :meth:`Manifold.tangent_basis` gives an
orthonormal basis ``B (A, d)`` to express vectors and covariances in intrinsic
coordinates (``B^T v``, ``B^T S B``).

All operations broadcast over leading batch dimensions: ``p (..., A)`` with
``v (..., A)`` returns ``(..., A)``; scalars such as distances are ``(...)``.

References
----------
Absil, Mahony & Sepulchre (2008), *Optimization Algorithms on Matrix Manifolds*.
Zeestraten et al. (2017), "An approach for imitation learning on Riemannian manifolds",
IEEE RA-L.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array
from spil._util.linalg import symmetrize


class Manifold(ABC):
    """Abstract Riemannian manifold embedded in ``R^A`` with the induced metric.

    Subclasses implement the exponential and logarithmic maps, parallel transport,
    the tangent projection, the projection of ambient points onto the manifold and a
    tangent basis. Everything else (distance, retraction, gradient of the squared
    distance, covariance helpers, validation) is derived here and may be overridden
    with a faster closed form.
    """

    #: length of the ambient coordinate vector
    ambient_dim: int
    #: intrinsic dimension
    dim: int

    # ------------------------------------------------------------------ core maps
    @abstractmethod
    def exp(self, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Exponential map ``Exp_p(v)``: the point reached along the geodesic from ``p``
        with initial velocity ``v`` after unit time. ``(..., A), (..., A) -> (..., A)``."""

    @abstractmethod
    def log(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Logarithmic map ``Log_p(q)`` in ``T_p M``; defined everywhere, including the cut
        locus (see the subclass for the deterministic choice made there)."""

    @abstractmethod
    def transport(self, p: np.ndarray, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Parallel transport ``Gamma_{p->q}(v)`` along the geodesic ``t -> Exp_p(t Log_p q)``.
        Normal components of ``v`` are removed first (``v`` is projected onto ``T_p M``)."""

    @abstractmethod
    def project_tangent(self, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Orthogonal projection of an ambient vector ``v`` onto ``T_p M``."""

    @abstractmethod
    def project(self, x: np.ndarray) -> np.ndarray:
        """The closest manifold point to an ambient point ``x``."""

    @abstractmethod
    def on_manifold_error(self, p: np.ndarray) -> np.ndarray:
        """Distance-like violation of the manifold constraint, shape ``(...)``; zero on ``M``."""

    @abstractmethod
    def tangent_basis(self, p: np.ndarray) -> np.ndarray:
        """Orthonormal basis of ``T_p M`` as columns, shape ``(..., A, d)``."""

    # ------------------------------------------------------------------ identity
    def _identity(self) -> tuple:
        """The parameters that define the manifold; ``==`` compares them exactly."""
        return ()

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, Manifold)
            and type(self) is type(other)
            and (self._identity() == other._identity())
        )

    def __hash__(self) -> int:
        return hash((type(self).__name__, self._identity()))

    def _ambient(self, **arrays) -> tuple[np.ndarray, ...]:
        """The keyword arrays as float64, each checked to be finite with a last axis of
        length ``ambient_dim``; a ``ValueError`` names the offending argument."""
        out = []
        for name, value in arrays.items():
            if type(value) is np.ndarray and value.dtype == np.float64:
                arr = value  # the common case on hot paths: skip the conversion
                if not np.isfinite(arr).all():
                    raise ValueError(f"{name} contains NaN or inf")
            else:
                arr = as_float_array(value, name)
            if arr.ndim < 1 or arr.shape[-1] != self.ambient_dim:
                raise ValueError(
                    f"{name} must have shape (..., {self.ambient_dim}) on {self!r}, got {arr.shape}"
                )
            out.append(arr)
        return tuple(out)

    @property
    def length_scale(self) -> float:
        """Characteristic length used to make tolerances relative (sphere: its radius)."""
        return 1.0

    # ------------------------------------------------------------ derived maps
    def retract(self, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Retraction ``R_p(v)``: a first-order approximation of ``Exp_p`` (default: Exp)."""
        return self.exp(p, v)

    def dist(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Geodesic distance ``dist(p, q) = ||Log_p(q)||``, shape ``(...)``."""
        return np.linalg.norm(self.log(p, q), axis=-1)

    def grad_sq_dist(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Riemannian gradient with respect to ``p`` of ``dist^2(p, q)``: ``-2 Log_p(q)``.

        This is the summand of line 9 of Algorithm 3 (Table 8.1 writes it out for the
        sphere and the cylinder)."""
        return -2.0 * self.log(p, q)

    def inner(self, p: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Riemannian inner product at ``p`` (the ambient dot product)."""
        return np.sum(np.asarray(u) * np.asarray(v), axis=-1)

    def norm(self, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        return np.sqrt(self.inner(p, v, v))

    def geodesic(self, p: np.ndarray, q: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Points ``Exp_p(t Log_p q)`` for times ``t (T,)``: shape ``(T, ..., A)``."""
        t = np.asarray(t, dtype=float)
        v = self.log(p, q)
        return self.exp(p, t.reshape(t.shape + (1,) * np.ndim(v)) * v)

    # ----------------------------------------------------- intrinsic coordinates
    def to_intrinsic(self, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Coordinates ``B^T v`` of a tangent vector in :meth:`tangent_basis`, ``(..., d)``."""
        return np.einsum("...ad,...a->...d", self.tangent_basis(p), v)

    def from_intrinsic(self, p: np.ndarray, c: np.ndarray) -> np.ndarray:
        """Ambient tangent vector ``B c`` from intrinsic coordinates ``c (..., d)``."""
        return np.einsum("...ad,...d->...a", self.tangent_basis(p), c)

    def covariance_to_intrinsic(self, p: np.ndarray, cov: np.ndarray) -> np.ndarray:
        """``B^T S B``: an ambient tangent covariance ``(..., A, A)`` as ``(..., d, d)``."""
        b = self.tangent_basis(p)
        return symmetrize(np.swapaxes(b, -1, -2) @ cov @ b)

    def covariance_from_intrinsic(self, p: np.ndarray, cov: np.ndarray) -> np.ndarray:
        """``B S B^T``: an intrinsic covariance ``(..., d, d)`` as ambient ``(..., A, A)``."""
        b = self.tangent_basis(p)
        return symmetrize(b @ cov @ np.swapaxes(b, -1, -2))

    def project_covariance(self, p: np.ndarray, cov: np.ndarray) -> np.ndarray:
        """``P S P`` with ``P = B B^T`` the tangent projector: removes normal components."""
        b = self.tangent_basis(p)
        proj = b @ np.swapaxes(b, -1, -2)
        return symmetrize(proj @ cov @ proj)

    def transport_covariance(self, p: np.ndarray, q: np.ndarray, cov: np.ndarray) -> np.ndarray:
        """``Gamma S Gamma^T`` for a tangent covariance at ``p`` moved to ``q`` (eq. 8.10).

        Eq. (8.10)-(8.11) transport the scaled eigenvectors ``u_j`` of ``Sigma_n``; since
        ``Gamma`` is linear, ``sum_j Gamma u_j (Gamma u_j)^T = Gamma Sigma_n Gamma^T``,
        which is what is computed here (columns, then rows)."""
        p = np.asarray(p, dtype=float)
        q = np.asarray(q, dtype=float)
        half = self.transport(p[..., None, :], q[..., None, :], cov)  # rows: Gamma S[i]
        full = self.transport(p[..., None, :], q[..., None, :], np.swapaxes(half, -1, -2))
        return symmetrize(full)

    # ------------------------------------------------------------ batched sums
    def _check_sum_args(self, mu, points, weights) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Float arrays ``mu (Q, A)``, ``points (N, A)``, ``weights (Q, N)`` for the batched
        sums, or a ``ValueError`` naming the wrong shape (the compiled loops do not check
        bounds)."""
        a = self.ambient_dim
        mu = np.asarray(mu, dtype=float)
        points = np.asarray(points, dtype=float)
        weights = np.asarray(weights, dtype=float)
        if mu.ndim != 2 or mu.shape[1] != a:
            raise ValueError(f"mu must have shape (Q, {a}), got {mu.shape}")
        if points.ndim != 2 or points.shape[1] != a:
            raise ValueError(f"points must have shape (N, {a}), got {points.shape}")
        if weights.shape != (len(mu), len(points)):
            raise ValueError(
                f"weights must have shape (Q, N) = ({len(mu)}, {len(points)}), got {weights.shape}"
            )
        return mu, points, weights

    def _check_sum_covs(self, covs, n_points: int) -> np.ndarray:
        """Float ``covs (N, A, A)`` beside :meth:`_check_sum_args`'s points."""
        a = self.ambient_dim
        covs = np.asarray(covs, dtype=float)
        if covs.shape != (n_points, a, a):
            raise ValueError(
                f"covs must have shape (N, A, A) = ({n_points}, {a}, {a}), got {covs.shape}"
            )
        return covs

    def initial_means(self, points: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """Starting points ``(Q, A)`` for weighted Frechet means: the heaviest point."""
        return np.asarray(points, dtype=float)[np.argmax(weights, axis=1)]

    def weighted_log_sum(
        self, mu: np.ndarray, points: np.ndarray, weights: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``sum_n w_qn Log_{mu_q}(p_n)`` and ``sum_n w_qn dist^2(mu_q, p_n)``.

        Parameters
        ----------
        mu : (Q, A)
        points : (N, A)
        weights : (Q, N)

        Returns
        -------
        step : (Q, A)
        objective : (Q,)
        """
        mu, points, weights = self._check_sum_args(mu, points, weights)
        logs = self.log(mu[:, None, :], points[None, :, :])
        step = np.einsum("qn,qna->qa", weights, logs)
        objective = np.einsum("qn,qn->q", weights, np.sum(logs * logs, axis=-1))
        return step, objective

    def weighted_transported_covariance(
        self,
        mu: np.ndarray,
        points: np.ndarray,
        covs: np.ndarray,
        weights: np.ndarray,
        chunk: int = 64,
    ) -> np.ndarray:
        """``sum_n w_qn Gamma_{p_n -> mu_q} S_n Gamma^T``, ``(Q, A, A)`` (eq. 8.9 numerator)."""
        mu, points, weights = self._check_sum_args(mu, points, weights)
        covs = self._check_sum_covs(covs, len(points))
        out = np.empty((mu.shape[0], self.ambient_dim, self.ambient_dim))
        for start in range(0, mu.shape[0], chunk):
            sl = slice(start, start + chunk)
            moved = self.transport_covariance(points[None], mu[sl, None, :], covs[None])
            out[sl] = np.einsum("qn,qnab->qab", weights[sl], moved)
        return out

    # ---------------------------------------------------------------- validation
    def check_points(
        self, p: ArrayLike, name: str = "points", *, project: bool = False, tol: float | None = None
    ) -> np.ndarray:
        """Validate an array of manifold points ``(..., A)``.

        Raises ``ValueError`` naming ``name`` when the last axis is not ``A`` or a point is
        farther than ``tol`` (default ``1e-8 * length_scale``) from the manifold, unless
        ``project=True``, in which case points are projected onto the manifold.
        """
        arr = as_float_array(p, name)
        if arr.ndim < 1 or arr.shape[-1] != self.ambient_dim:
            raise ValueError(f"{name} must have shape (..., {self.ambient_dim}), got {arr.shape}")
        if project:
            return self.project(arr)
        tol = 1e-8 * self.length_scale if tol is None else tol
        err = self.on_manifold_error(arr)
        if np.any(err > tol):
            worst = float(np.max(err))
            raise ValueError(
                f"{name} must lie on {self!r} (max violation {worst:.3g} > {tol:.3g}); "
                "pass project=True to project them onto the manifold"
            )
        # Re-project to remove the tolerated drift so outputs satisfy the constraint exactly.
        return self.project(arr)

    def random_points(self, rng: np.random.Generator, size: int | tuple = ()) -> np.ndarray:
        """Random points ``(*size, A)`` (projected Gaussian ambient samples)."""
        size = (size,) if isinstance(size, int) else tuple(size)
        return self.project(rng.standard_normal(size + (self.ambient_dim,)) * self.length_scale)

    def random_tangent(
        self, rng: np.random.Generator, p: np.ndarray, scale: float = 1.0
    ) -> np.ndarray:
        """Random tangent vectors at ``p`` with isotropic Gaussian intrinsic coordinates."""
        c = rng.standard_normal(np.shape(p)[:-1] + (self.dim,)) * scale
        return self.from_intrinsic(p, c)

    def tangent_spd_error(self, p: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Diagnostics of a tangent covariance: ``(min intrinsic eigenvalue, normal leakage)``.

        The covariance is SPD in the tangent space when the first is positive; the second,
        ``||S - P S P||_F``, is zero when ``S`` has no normal component."""
        intrinsic = self.covariance_to_intrinsic(p, cov)
        lam_min = np.linalg.eigvalsh(intrinsic)[..., 0]
        leak = np.linalg.norm(cov - self.project_covariance(p, cov), axis=(-2, -1))
        return lam_min, leak


def safe_divide(num: np.ndarray, den: np.ndarray, fallback: float) -> np.ndarray:
    """``num / den`` with ``fallback`` where ``den == 0`` (no warnings, no NaN)."""
    den = np.asarray(den, dtype=float)
    zero = den == 0
    return np.where(zero, fallback, np.asarray(num, dtype=float) / np.where(zero, 1.0, den))
