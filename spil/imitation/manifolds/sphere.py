"""The sphere ``S^n(r)`` of any dimension, radius and centre (Table 8.1, first column).

Table 8.1 of the thesis lists the operations for ``S^2(r)`` centred at the origin; its
parallel-transport row is the Lie-free closed form
``u - (Log_p(q)^T u / dist^2) (Log_p q + Log_q p)``. This module implements the same
maps for any ``n``, radius and centre, in a numerically careful form:

- the angle is ``theta = atan2(||w||, c)`` with ``w`` the tangent part of ``q`` at ``p``
  (accurate for small and near-pi angles, unlike ``arccos``);
- the Riemannian gradient in Table 8.1 equals ``-2 Log_mu(mu_n)`` (checked numerically),
  and Algorithm 3 / eq. (8.7) must *subtract* it: the thesis writes ``R_mu(eta v)`` with a
  plus sign, a typo for descent.

Cut locus
---------
The only cut point of ``p`` is its antipode ``-p`` (relative to the centre), reached by
infinitely many geodesics of length ``pi r``. There ``Log_p`` returns a vector of length
``pi r`` along a deterministic unit direction (:meth:`Sphere.cut_direction`): on ``S^1``
the counter-clockwise tangent, otherwise the tangent projection of the coordinate axis
least aligned with ``p``. Transport to the antipode uses the same geodesic. The batched
sums of the Frechet solver and of the transported covariance compute pairs near the
antipode from the vectors (``_NEAR_CUT``), where the cosine alone is not accurate enough.
Nothing returns NaN; non-finite or wrongly shaped input is a ``ValueError``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array, check_int, check_magnitude, check_positive
from spil.imitation.manifolds import _fused
from spil.imitation.manifolds.base import Manifold

# Tangent parts shorter than this (relative to the radius) at a negative cosine are
# treated as exactly antipodal: their direction is pure rounding noise.
_CUT_TOL = 1e-15
# The batched sums work from the cosines ``c = u . p`` alone. ``1 + c`` then carries an
# absolute rounding error of a few eps, i.e. a relative error ``~eps / (1 + c)`` that enters
# ``theta / sin(theta)`` and the transport factor ``1 / (1 + c)``. Pairs with
# ``1 + c < _NEAR_CUT`` (within about 0.014 rad of the antipode) are therefore computed
# from the vectors by the per-pair maps instead, which keeps the sums within ~1e-12 of them.
_NEAR_CUT = 1e-4
# The fused kernel flags a row when one of its cosines is below this; it is then summed by
# the blocked path, which treats the pairs below ``-1 + _NEAR_CUT`` exactly.
_FUSED_CUT = -1.0 + _NEAR_CUT


def _normalize(x: np.ndarray) -> np.ndarray:
    """``x / ||x||`` along the last axis without overflow or underflow. Zero rows stay zero.

    The plain quotient is used when every norm is a normal positive float (the usual case,
    one pass); otherwise rows are first scaled by their largest entry."""
    with np.errstate(over="ignore", under="ignore"):
        n = np.linalg.norm(x, axis=-1, keepdims=True)
    if n.size and n.min() > 1e-150 and n.max() < 1e150:
        return x / n
    scale = np.max(np.abs(x), axis=-1, keepdims=True)
    y = x / np.where(scale > 0, scale, 1.0)
    n = np.linalg.norm(y, axis=-1, keepdims=True)
    return y / np.where(n > 0, n, 1.0)


def _unpack_symmetric(packed: np.ndarray, a_dim: int, iu: np.ndarray, il: np.ndarray):
    """``(..., A, A)`` symmetric matrices from their upper triangles ``(..., len(iu))``."""
    out = np.empty(packed.shape[:-1] + (a_dim, a_dim))
    out[..., iu, il] = packed
    out[..., il, iu] = packed
    return out


class Sphere(Manifold):
    """``S^n(r) = {x in R^{n+1} : ||x - c|| = r}`` with the metric induced from ``R^{n+1}``.

    Parameters
    ----------
    dim : int
        Intrinsic dimension ``n`` (``S^2`` for positions on a ball, ``S^3`` for quaternions).
    radius : float
        ``r > 0``.
    center : array_like, shape (n + 1,), optional
        Centre ``c`` (default the origin).
    """

    def __init__(self, dim: int = 2, radius: float = 1.0, center: ArrayLike | None = None) -> None:
        self.dim = check_int(dim, "dim")
        self.ambient_dim = self.dim + 1
        self.radius = check_positive(radius, "radius")
        if center is None:
            center = np.zeros(self.ambient_dim)
        center = as_float_array(center, "center", shape=(self.ambient_dim,))
        self.center = check_magnitude(center, "center")

    def __repr__(self) -> str:
        c = "" if not np.any(self.center) else f", center={self.center.tolist()}"
        return f"Sphere(dim={self.dim}, radius={self.radius:g}{c})"

    def _identity(self) -> tuple:
        return (self.dim, self.radius, tuple(self.center.tolist()))

    @property
    def length_scale(self) -> float:
        return self.radius

    # ------------------------------------------------------------ helpers
    def _unit(self, p: np.ndarray) -> np.ndarray:
        return (np.asarray(p, dtype=float) - self.center) / self.radius

    def cut_direction(self, u: np.ndarray) -> np.ndarray:
        """Deterministic unit tangent at the unit vector ``u`` used at the cut locus: on
        ``S^1`` the counter-clockwise tangent ``(-u_2, u_1)`` (so the signed angle to the
        antipode is ``+pi``), otherwise the tangent projection of the coordinate axis least
        aligned with ``u``."""
        u = np.asarray(u, dtype=float)
        if self.dim == 1:
            return np.stack([-u[..., 1], u[..., 0]], axis=-1)
        k = np.argmin(np.abs(u), axis=-1)
        e = np.zeros_like(u)
        np.put_along_axis(e, k[..., None], 1.0, axis=-1)
        d = e - np.take_along_axis(u, k[..., None], axis=-1) * u
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def _direction_angle(self, u: np.ndarray, s: np.ndarray):
        """Unit initial direction ``e`` (tangent at ``u``) and angle of the geodesic u -> s."""
        u, s = np.broadcast_arrays(u, s)
        c = np.sum(u * s, axis=-1, keepdims=True)
        w = s - c * u
        w = w - np.sum(w * u, axis=-1, keepdims=True) * u  # re-orthogonalise (rounding)
        nw = np.linalg.norm(w, axis=-1, keepdims=True)
        theta = np.arctan2(nw, c)
        cut = (nw <= _CUT_TOL) & (c < 0)
        safe = np.where(nw > 0, nw, 1.0)
        e = np.where(nw > 0, w / safe, 0.0)
        if np.any(cut):
            e = np.where(cut, self.cut_direction(u), e)
            theta = np.where(cut, np.pi, theta)
        return e, theta

    # ------------------------------------------------------------ interface
    def exp(self, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        p, v = self._ambient(p=p, v=v)
        u = self._unit(p)
        # theta = ||v|| / r, with the norm taken after scaling by the largest entry so huge
        # vectors do not overflow; an angle beyond the float range has no meaningful point.
        with np.errstate(over="ignore"):
            theta = np.linalg.norm(v, axis=-1, keepdims=True) / self.radius
        if not np.all(theta < 1e150):
            scale = np.max(np.abs(v), axis=-1, keepdims=True)
            unit_scale = np.where(scale > 0, scale, 1.0)
            with np.errstate(over="ignore"):
                theta = (scale / self.radius) * np.linalg.norm(
                    v / unit_scale, axis=-1, keepdims=True
                )
            if not np.all(np.isfinite(theta)):
                raise ValueError("v is too long: its geodesic angle overflows float64")
        x = np.cos(theta) * u + np.sin(theta) * _normalize(v)
        # Normalise away the O(eps) drift so results satisfy the constraint to rounding.
        return self.center + self.radius * _normalize(x)

    def log(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        p, q = self._ambient(p=p, q=q)
        e, theta = self._direction_angle(self._unit(p), self._unit(q))
        return self.radius * theta * e

    def dist(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        p, q = self._ambient(p=p, q=q)
        u, s = np.broadcast_arrays(self._unit(p), self._unit(q))
        # ||u - s|| = 2 sin(theta/2), ||u + s|| = 2 cos(theta/2): accurate at every angle.
        chord_minus = np.linalg.norm(u - s, axis=-1)
        chord_plus = np.linalg.norm(u + s, axis=-1)
        return self.radius * 2.0 * np.arctan2(chord_minus, chord_plus)

    def retract(self, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Table 8.1: ``R_p(v) = c + r (u + v/r) / ||u + v/r||`` (the metric projection).

        ``v`` is first projected onto ``T_p``, so ``||u + v/r|| >= 1`` and any finite ``v``
        (even a normal one) gives a point on the sphere."""
        p, v = self._ambient(p=p, v=v)
        u = self._unit(p)
        v = v - np.sum(u * v, axis=-1, keepdims=True) * u
        return self.center + self.radius * _normalize(self.radius * u + v)

    def transport(self, p: np.ndarray, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        p, q, v = self._ambient(p=p, q=q, v=v)
        u = self._unit(p)
        v = self.project_tangent(p, v)
        e, theta = self._direction_angle(u, self._unit(q))
        a = np.sum(e * v, axis=-1, keepdims=True)
        return v + a * ((np.cos(theta) - 1.0) * e - np.sin(theta) * u)

    def transport_map(self, p: ArrayLike, q: ArrayLike) -> np.ndarray:
        """The linear map ``Gamma_{p->q}`` as an ``(..., A, A)`` matrix acting on ``T_p M``:
        ``I + w e^T`` with ``w = (cos theta - 1) e - sin theta u``."""
        p, q = self._ambient(p=p, q=q)
        u = self._unit(p)
        e, theta = self._direction_angle(u, self._unit(q))
        w = (np.cos(theta) - 1.0) * e - np.sin(theta) * u
        eye = np.eye(self.ambient_dim)
        return eye + w[..., :, None] * e[..., None, :]

    def project_tangent(self, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        p, v = self._ambient(p=p, v=v)
        u = self._unit(p)
        return v - np.sum(u * v, axis=-1, keepdims=True) * u

    def project(self, x: np.ndarray) -> np.ndarray:
        (x,) = self._ambient(x=x)
        d = x - self.center
        if np.any(np.all(d == 0, axis=-1)):
            raise ValueError("cannot project the centre of the sphere onto it")
        return self.center + self.radius * _normalize(d)

    def on_manifold_error(self, p: np.ndarray) -> np.ndarray:
        (p,) = self._ambient(p=p)
        return np.abs(np.linalg.norm(p - self.center, axis=-1) - self.radius)

    def tangent_basis(self, p: np.ndarray) -> np.ndarray:
        """Orthonormal tangent basis from a Householder reflection of ``u``.

        For ``n = 1`` it is the counter-clockwise unit tangent ``(-u_2, u_1)`` (so the
        intrinsic coordinate of ``S^1`` is the angle increment). For ``n > 1`` the reflection
        ``H = I - 2 w w^T / ||w||^2`` with ``w = u +- e_A`` (sign chosen so ``||w|| >= sqrt 2``)
        maps ``e_A`` to ``-+u``; its first ``n`` columns span ``u^perp``."""
        (p,) = self._ambient(p=p)
        u = self._unit(p)
        if self.dim == 1:
            return np.stack([-u[..., 1], u[..., 0]], axis=-1)[..., :, None]
        sign = np.where(u[..., -1:] >= 0, 1.0, -1.0)
        w = u.copy()
        w[..., -1:] += sign
        h = (
            np.eye(self.ambient_dim)
            - 2.0 * w[..., :, None] * w[..., None, :] / np.sum(w * w, axis=-1)[..., None, None]
        )
        return h[..., :, : self.dim]

    # ----------------------------------------------------- fast batched sums
    def initial_means(self, points: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """Starting points for the weighted Frechet mean: the projected extrinsic weighted
        mean (one matrix product; close to the Frechet mean when the weights concentrate),
        or the heaviest point where the extrinsic mean nearly vanishes."""
        up = self._unit(points)
        if self._antipodal_identified:
            heavy = up[np.argmax(weights, axis=1)]
            signs = np.where(heavy @ up.T < 0, -1.0, 1.0)
            ext = (weights * signs) @ up
        else:
            ext = weights @ up
            heavy = None
        n = np.linalg.norm(ext, axis=1, keepdims=True)
        x = ext / np.where(n > 0, n, 1.0)
        weak = n[:, 0] <= 0.1
        if np.any(weak):
            x[weak] = up[np.argmax(weights[weak], axis=1)] if heavy is None else heavy[weak]
        return self.center + self.radius * x

    def weighted_log_sum(
        self, mu: np.ndarray, points: np.ndarray, weights: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Closed form of ``sum_n w_n Log_mu(p_n)`` through one ``(Q, N)`` cosine matrix:
        ``Log_u(s) = r theta/sin(theta) (s - c u)``, so the sum is
        ``r [(W f) S - (sum_n W f c) u]`` with ``f = theta / sin theta`` -- two matrix products
        instead of a ``(Q, N, A)`` tensor. With numba the cosines, the factors and both sums
        run as one compiled loop per query (:mod:`spil.imitation.manifolds._fused`)."""
        mu, points, weights = self._check_sum_args(mu, points, weights)
        um, up = self._unit(mu), self._unit(points)
        if len(um) and _fused.enabled(len(um) * len(up)):
            steps, objs, flagged = _fused.sphere_log_sum(
                um, np.ascontiguousarray(up.T), weights, self._antipodal_identified, _FUSED_CUT
            )
            steps -= np.sum(steps * um, axis=1, keepdims=True) * um
            steps *= self.radius
            objs *= self.radius**2
            if np.any(flagged):  # pairs near the cut locus: the exact blocked path
                idx = np.flatnonzero(flagged)
                steps[idx], objs[idx] = self._blocked_log_sum(um[idx], up, weights[idx])
            return steps, objs
        return self._blocked_log_sum(um, up, weights)

    def _blocked_log_sum(self, um, up, weights):
        steps = np.empty((len(um), self.ambient_dim))
        objs = np.empty(len(um))
        for sl, c, signs, scratch in self._cosine_blocks(um, up, n_scratch=2):
            steps[sl], objs[sl] = self._log_sum_from_cosines(
                um[sl], up, c, weights[sl], signs=signs, work=scratch
            )
        return steps, objs

    #: queries per block of the numpy (Q, N) loops: the temporaries (three ``block_rows x N``
    #: buffers, allocated once per call and reused) stay in cache (128 measured fastest for
    #: the transported covariance at N = 1000).
    block_rows = 128
    #: ``q`` and ``-q`` are the same point (unit quaternions): pairs are compared after
    #: flipping each reference point into its query's hemisphere.
    _antipodal_identified = False

    def _cosine_blocks(self, um, up, n_scratch: int, fold_signs: bool = True):
        """Yield ``(rows, c, signs, scratch)`` per block of queries: the cosines
        ``c = um[rows] @ up^T`` (made non-negative by ``signs`` on antipodally identified
        spheres when ``fold_signs``, else ``signs`` is None) and ``n_scratch`` buffers shaped
        like ``c``. All arrays are reused from block to block."""
        n_query = len(um)
        if n_query == 0:
            return
        rows = min(self.block_rows, n_query)
        up_t = np.ascontiguousarray(up.T)
        work = np.empty((1 + n_scratch, rows, len(up)))
        for start in range(0, n_query, rows):
            sl = slice(start, start + rows)
            k = min(rows, n_query - start)
            c = np.matmul(um[sl], up_t, out=work[0, :k])
            signs = None
            if self._antipodal_identified and fold_signs:
                signs = np.where(c < 0, -1.0, 1.0)
                np.abs(c, out=c)
            yield sl, c, signs, work[1:, :k]

    def _split_near_cut(self, c, weights):
        """Pairs of a block within ``_NEAR_CUT`` of the antipode: returns ``None`` (the
        usual case, one reduction) or ``(rows, cols, their weights, weights with those
        zeroed)``; their cosines are clamped in place so the fast formulas stay finite."""
        if c.min() >= -1.0 + _NEAR_CUT:
            return None
        rows, cols = np.nonzero(c < -1.0 + _NEAR_CUT)
        np.maximum(c, -1.0 + _NEAR_CUT, out=c)
        fast = weights.copy()
        fast[rows, cols] = 0.0
        return rows, cols, weights[rows, cols], fast

    def _log_sum_from_cosines(self, um, up, c, weights, signs=None, work=None):
        """``(sum_n w_n Log_u(p_n), sum_n w_n dist^2(u, p_n))`` for a block of queries from
        their cosines ``c`` (overwritten). ``work``: two scratch arrays shaped like ``c``.
        Pairs near the cut locus are summed from the vectors (see ``_NEAR_CUT``)."""
        near = self._split_near_cut(c, weights)
        if near is not None:
            weights = near[3]
        t, half = (np.empty_like(c), np.empty_like(c)) if work is None else work
        # With t = tan(theta/2) = sqrt((1-c)/(1+c)) (no cancellation for the given c):
        # theta = 2 atan(t) and sin(theta) = (1+c) t, so f/2 = atan(t) / ((1+c) t) with
        # f = theta/sin(theta). t is floored at 1e-150 so that coincident points give f = 1
        # exactly. atan is about twice as fast as arccos in numpy, and this is the (Q, N)
        # hot loop, so every operation is done in place.
        np.subtract(1.0, c, out=t)
        np.add(c, 1.0, out=c)
        np.divide(t, c, out=t)
        np.maximum(t, 1e-300, out=t)
        np.sqrt(t, out=t)
        np.arctan(t, out=half)
        np.multiply(c, t, out=c)  # sin(theta)
        np.divide(half, c, out=c)  # f / 2
        np.multiply(c, weights, out=c)
        if signs is not None:
            np.multiply(c, signs, out=c)
        # sum_n w f (p_n - c_n u) is the tangent projection of sum_n w f p_n.
        step = c @ up
        step *= 2.0
        np.multiply(half, half, out=half)
        objective = 4.0 * np.einsum("qn,qn->q", half, weights)
        if near is not None:
            rows, cols, w, _ = near
            s = up[cols] if signs is None else up[cols] * signs[rows, cols, None]
            e, theta = self._direction_angle(um[rows], s)
            np.add.at(step, rows, (w * theta[:, 0])[:, None] * e)
            objective += np.bincount(rows, w * theta[:, 0] ** 2, minlength=len(um))
        step -= np.sum(step * um, axis=1, keepdims=True) * um
        return self.radius * step, self.radius**2 * objective

    def weighted_transported_covariance(
        self, mu: np.ndarray, points: np.ndarray, covs: np.ndarray, weights: np.ndarray
    ) -> np.ndarray:
        """``sum_n w_qn Gamma_n S_n Gamma_n^T`` (eq. 8.9 numerator) by matrix products only.

        On ``T_p`` the transport along the great circle from ``p`` to ``u`` (unit vectors,
        ``c = p . u``) is ``Gamma = I - a u^T`` with ``a = (p + u) / (1 + c)``: it fixes vectors
        orthogonal to both and rotates the geodesic direction. Hence
        ``Gamma S Gamma^T = S - a (S u)^T - (S u) a^T + (u^T S u) a a^T``, which lies in
        ``T_u``, so it equals its projection ``P (.) P`` with ``P = I - u u^T``; as ``P u = 0``
        the ``u`` part of ``a`` drops out and, with ``g = 1 / (1 + c)``,

            sum_n w Gamma S_n Gamma^T
              = P [sum_n w S_n - X - X^T + sum_n w g^2 (u^T S_n u) p_n p_n^T] P,
            X = sum_n w g p_n (S_n u)^T,

        three ``(Q, N) @ (N, k)`` products of total width ``k = A (A + 1) (A + 2) / 2``
        (symmetric matrices packed as upper triangles; 30 on ``S^2``). The ``S_n`` are
        tangent at ``p_n`` (as reference covariances are). Pairs within ``_NEAR_CUT`` of the
        cut locus ``c = -1``, where ``1 / (1 + c)`` from the cosine alone loses accuracy, use
        the per-pair transport instead.
        On antipodally identified spheres (unit quaternions) each reference point is first
        flipped into its query's hemisphere; ``Gamma S Gamma^T`` does not depend on the sign.
        """
        mu, points, weights = self._check_sum_args(mu, points, weights)
        covs = self._check_sum_covs(covs, len(points))
        a_dim, n = self.ambient_dim, len(points)
        um, up = self._unit(mu), self._unit(points)
        n_query = len(um)
        out = np.empty((n_query, a_dim, a_dim))
        if n_query == 0:
            return out
        iu, il = np.triu_indices(a_dim)
        k2 = len(iu)
        flat = covs[:, iu, il]  # S_n packed
        ps = (up[:, :, None] * flat[:, None, :]).reshape(n, -1)  # p_n (x) S_n packed
        pp = up[:, iu] * up[:, il]  # p_n p_n^T packed
        flat_t = np.ascontiguousarray(flat.T)
        # u^T S u = sum over the packed entries, off-diagonal ones counted twice
        uu = um[:, iu] * um[:, il] * np.where(iu == il, 1.0, 2.0)
        sum_s = _unpack_symmetric(weights @ flat, a_dim, iu, il)  # sum_n w S_n
        compiled = _fused.enabled(n_query * n)
        # the compiled loop folds the antipodal signs itself (flipped cosines are >= 0, so
        # such spheres have no near-cut pairs)
        fused_signs = compiled and self._antipodal_identified
        blocks = self._cosine_blocks(um, up, n_scratch=2, fold_signs=not fused_signs)
        for sl, c, sg, (wg_buf, h_buf) in blocks:
            u, w = um[sl], weights[sl]
            k = len(u)
            near = None if fused_signs else self._split_near_cut(c, w)
            if near is not None:
                w = near[3]
            mode = "signed" if fused_signs else "compiled" if compiled else "numpy"
            wg, h = _transport_factors(mode, c, w, uu[sl], flat_t, wg_buf, h_buf)
            if sg is not None:
                np.multiply(wg, sg, out=wg)  # the sign of p_n; p_n p_n^T has none
            x = np.einsum(
                "qabc,qc->qab", _unpack_symmetric((wg @ ps).reshape(k, a_dim, k2), a_dim, iu, il), u
            )
            block = sum_s[sl] - x - np.swapaxes(x, 1, 2) + _unpack_symmetric(h @ pp, a_dim, iu, il)
            if near is not None:
                # sum_s keeps every pair's S_n; near-cut pairs swap it for Gamma S_n Gamma^T.
                rows, cols, w_near, _ = near
                moved = Manifold.transport_covariance(self, points[cols], mu[sl][rows], covs[cols])
                np.add.at(block, rows, w_near[:, None, None] * (moved - covs[cols]))
            out[sl] = _project_tangent_symmetric(block, u)
        return out


def _transport_factors(mode: str, c, w, uu, flat_t, wg_buf, h_buf):
    """The per-pair factors ``(w / (1 + c), w (u^T S_n u) / (1 + c)^2)`` of
    :meth:`Sphere.weighted_transported_covariance` for a block of cosines ``c`` (overwritten):
    by the compiled loops (``"signed"`` also folds antipodal signs) or with numpy."""
    if mode == "signed":
        _fused.transport_terms_signed(c, w, uu, flat_t, h_buf)
        return c, h_buf
    if mode == "compiled":
        _fused.transport_terms(c, w, uu, flat_t, h_buf)
        return c, h_buf
    np.add(c, 1.0, out=c)
    g = np.reciprocal(c, out=c)  # 1 / (1 + c)
    wg = np.multiply(w, g, out=wg_buf)
    h = np.matmul(uu, flat_t, out=h_buf)  # u^T S_n u
    np.multiply(h, g, out=h)
    return wg, np.multiply(h, wg, out=h)  # w (u^T S u) / (1 + c)^2


def _project_tangent_symmetric(block: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``P B P`` with ``P = I - u u^T`` for unit ``u (Q, A)``, symmetrised (``block`` is
    overwritten)."""
    bu = np.einsum("qab,qb->qa", block, u)
    ubu = np.einsum("qa,qa->q", bu, u)
    block -= u[:, :, None] * bu[:, None, :] + bu[:, :, None] * u[:, None, :]
    block += ubu[:, None, None] * u[:, :, None] * u[:, None, :]
    return 0.5 * (block + np.swapaxes(block, 1, 2))
