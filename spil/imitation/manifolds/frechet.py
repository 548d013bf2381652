"""Weighted Frechet means on a manifold, eq. (8.6), batched over queries.

``argmin_mu F(mu)``, ``F(mu) = sum_n alpha_n dist^2(mu_n, mu)``, solved for all queries of
a trajectory at once by Riemannian gradient descent with a retraction (Algorithm 3).

Step size
---------
Algorithm 3 uses a fixed step ``eta = 0.01`` on the raw gradient, i.e. each iteration
moves by ``2 eta sum_n alpha_n Log_mu(mu_n)``; with ``sum alpha ~ 1`` that is 2% of the way
to the minimiser, so about a thousand iterations are needed for ``1e-10``. Here the step is
the Karcher fixed-point step ``mu <- R_mu(m)``, ``m = sum_n abar_n Log_mu(mu_n)`` with the
normalised weights ``abar = alpha / sum alpha``: it is gradient descent with
``eta = 1 / (2 sum alpha)``, exact in one step on flat factors (eq. 7.4) and linearly
convergent with a rate of the order of the weighted spread times the curvature on spheres,
so a handful of iterations suffice. (The thesis also writes ``R_mu(+eta v)``; descent needs
``-eta v``.)

Negative weights
----------------
Kernel-ridge weights ``alpha(x)`` are routinely negative. ``F`` is then not convex, but
each step is safeguarded by Armijo backtracking (halving the step until ``F`` decreases
sufficiently), so ``F`` is non-increasing at every iteration and the iterates cannot
diverge; they converge to a stationary point (on compact factors ``F`` is bounded; on
flat factors the fixed point is the closed-form weighted mean). A query whose weights sum
to ``<= 0`` has no minimiser on non-compact factors (``F`` is unbounded below) and the
normalisation is undefined: that is a ``ValueError`` naming the queries.
On a sphere ``-dist^2(mu_n, .)`` has a kink at the antipode of ``mu_n``, so with strongly
negative weights on points far from the solution ``F`` can have non-smooth local minima
there; the descent stops at such a point with a non-zero gradient and reports it as not
converged (it never returns NaN or leaves the manifold). Kernel-ridge weights within the
data put their negative mass near the query, far from any antipode, and do not meet this.

Convergence
-----------
Stop when ``||grad Fbar(mu)|| <= 2 tol L`` for every query, with ``Fbar = F / sum alpha`` and
``L`` the manifold's length scale; equivalently the Karcher step is shorter than
``tol L``. Queries that hit ``max_iter`` or whose step underflows are reported in the result
(and a ``ConvergenceWarning`` is raised); nothing is silently NaN.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from spil._util.checks import as_float_array, check_int, check_positive
from spil.imitation.manifolds._fused import signed_row_sums
from spil.imitation.manifolds.base import Manifold


class FrechetConvergenceWarning(UserWarning):
    """Some queries did not reach the gradient tolerance."""


@dataclass(frozen=True)
class FrechetResult:
    """Output of :func:`weighted_frechet_mean`.

    Attributes
    ----------
    means : (Q, A)
    grad_norm : (Q,)  final ``||grad Fbar||``
    n_iter : int      iterations run
    converged : (Q,) bool
    objective_history : (n_iter + 1, Q)  ``Fbar`` per iteration (non-increasing)
    """

    means: np.ndarray
    grad_norm: np.ndarray
    n_iter: int
    converged: np.ndarray
    objective_history: np.ndarray


def _check_finite(abs_row_sums: np.ndarray) -> None:
    """The absolute row sums are finite iff every weight is (one pass fewer than a check of
    the ``(Q, N)`` weights themselves)."""
    if not np.all(np.isfinite(abs_row_sums)):
        raise ValueError("weights must be finite (got NaN or inf)")


def _weight_sums(weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row sums and ``||w||_1`` of ``weights``; a non-positive sum is a ``ValueError``."""
    total, scale = signed_row_sums(weights)
    _check_finite(scale)
    bad = ~(total > 1e-12 * np.maximum(scale, 1e-300))
    if np.any(bad):
        idx = np.flatnonzero(bad)
        raise ValueError(
            f"weights of queries {idx[:10].tolist()} sum to <= 0 ({total[idx[0]]:.3g}); the "
            "weighted Frechet mean (8.6) has no minimiser there"
        )
    return total, scale


def weighted_frechet_mean(
    manifold: Manifold,
    points: np.ndarray,
    weights: np.ndarray,
    *,
    init: np.ndarray | None = None,
    tol: float = 1e-10,
    max_iter: int = 100,
    armijo: float = 1e-4,
    warn: bool = True,
    row_sums: tuple[np.ndarray, np.ndarray] | None = None,
) -> FrechetResult:
    """Batched weighted Frechet mean (8.6) by safeguarded Karcher steps with retraction.

    Parameters
    ----------
    manifold : Manifold
    points : (N, A)
        Reference points ``mu_n`` on the manifold.
    weights : (Q, N)
        Weights ``alpha_n(x_q)``, possibly negative; each row must have a positive sum.
    init : (Q, A), optional
        Starting points; default :meth:`Manifold.initial_means` (e.g. the projected
        extrinsic mean on spheres, the heaviest reference point in general).
    tol : float
        Gradient tolerance relative to the length scale (see the module notes).
    max_iter : int
    armijo : float
        Sufficient-decrease constant of the backtracking line search.
    warn : bool
        Raise a :class:`FrechetConvergenceWarning` for queries that did not converge.
    row_sums : (sum, l1), optional
        The row sums and absolute row sums of ``weights`` if the caller has them (each sum
        must be positive); saves two passes over the ``(Q, N)`` weights.

    Returns
    -------
    FrechetResult
    """
    points, weights, total, scale, mu = _frechet_inputs(manifold, points, weights, init, row_sums)
    # The normalised weights abar = w / sum(w) enter only through sums over n, so the rows
    # are not divided: the (Q, A) steps and (Q,) objectives are scaled instead.
    inv_total = 1.0 / total
    length = manifold.length_scale
    # F is evaluated in floating point with absolute error ~ eps * sum|abar| L^2; the line
    # search tolerates that much so it does not stall on rounding near the optimum.
    noise = 64 * np.finfo(float).eps * scale * inv_total * length**2

    def log_sum(x, rows):
        w = weights if rows is None else weights[rows]
        s, o = manifold.weighted_log_sum(x, points, w)
        scale_rows = inv_total if rows is None else inv_total[rows]
        return s * scale_rows[:, None], o * scale_rows

    mu, step, n_iter, history = _karcher_steps(
        manifold, log_sum, mu, len(weights), noise, tol * length, max_iter, armijo
    )
    grad_norm = 2.0 * np.linalg.norm(step, axis=1)
    converged = grad_norm <= 2 * tol * length
    if warn and not np.all(converged):
        warnings.warn(
            f"{int(np.sum(~converged))} of {len(converged)} Frechet means did not reach "
            f"||grad|| <= {2 * tol * length:.2g} (max {grad_norm.max():.3g}) "
            f"in {n_iter} iterations",
            FrechetConvergenceWarning,
            stacklevel=2,
        )
    return FrechetResult(mu, grad_norm, n_iter, converged, np.array(history))


def _karcher_steps(manifold: Manifold, log_sum, mu, n_rows, noise, gtol, max_iter, armijo):
    """The safeguarded Karcher iterations of :func:`weighted_frechet_mean` from ``mu``.

    ``log_sum(x, rows)`` gives the normalised step and objective of queries ``rows`` (all
    for ``None``) at points ``x``; each query steps ``mu <- R_mu(t m)`` with a backtracking
    (Armijo) step ``t``, doubled after a success, until ``|m| <= gtol``. Returns
    ``(mu, step, n_iter, objective history)``.
    """
    step, obj = log_sum(mu, None)
    history = [obj.copy()]
    t = np.ones(mu.shape[0])
    active = np.ones(mu.shape[0], dtype=bool)
    n_iter = 0
    for n_iter in range(1, max_iter + 1):  # noqa: B007 - n_iter is reported
        gnorm2 = np.sum(step * step, axis=1)
        active &= np.sqrt(gnorm2) > gtol
        active &= t > 1e-12
        if not np.any(active):
            n_iter -= 1
            break
        idx = np.flatnonzero(active)
        trial = manifold.retract(mu[idx], t[idx, None] * step[idx])
        # Only active queries are evaluated (most converge after one or two steps); a full
        # batch avoids copying the weight matrix.
        t_step, t_obj = log_sum(trial, None if len(idx) == n_rows else idx)
        # Fbar(R(t m)) <= Fbar - 2 armijo t |m|^2: the directional derivative along m is -2|m|^2.
        ok = t_obj <= obj[idx] - 2 * armijo * t[idx] * gnorm2[idx] + noise[idx]
        acc = idx[ok]
        mu[acc], step[acc], obj[acc] = trial[ok], t_step[ok], t_obj[ok]
        t[acc] = np.minimum(1.0, 2.0 * t[acc])
        t[idx[~ok]] *= 0.5
        history.append(obj.copy())
    return mu, step, n_iter, history


def _frechet_inputs(manifold: Manifold, points, weights, init, row_sums):
    """Checked ``points (N, A)``, ``weights (Q, N)``, their row sums and absolute row sums,
    and the starting means ``(Q, A)`` of :func:`weighted_frechet_mean`."""
    points = manifold.check_points(points, "points")
    if points.ndim != 2:
        raise ValueError(f"points must have shape (N, {manifold.ambient_dim}), got {points.shape}")
    weights = as_float_array(weights, "weights", finite=False)
    if weights.ndim != 2 or weights.shape[1] != points.shape[0]:
        raise ValueError(
            f"weights must have shape (Q, N) = (Q, {points.shape[0]}), got {weights.shape}"
        )
    if row_sums is None:
        total, scale = _weight_sums(weights)
    else:
        total, scale = row_sums
        _check_finite(scale)
    if init is None:
        return points, weights, total, scale, manifold.initial_means(points, weights)
    mu = manifold.check_points(init, "init", project=True)
    if mu.shape != (weights.shape[0], manifold.ambient_dim):
        raise ValueError(
            f"init must have shape (Q, A) = ({weights.shape[0]}, {manifold.ambient_dim}), "
            f"got {mu.shape}"
        )
    return points, weights, total, scale, mu


def frechet_mean_fixed_step(
    manifold: Manifold,
    points: np.ndarray,
    weights: np.ndarray,
    *,
    init: np.ndarray | None = None,
    eta: float = 0.01,
    tol: float = 1e-10,
    max_iter: int = 100_000,
) -> tuple[np.ndarray, int]:
    """Algorithm 3 as written: one query, fixed step ``mu <- R_mu(-eta grad F)``.

    The reference loop the batched solver is compared with. ``weights (N,)`` unnormalised;
    stops when ``||grad Fbar|| <= 2 tol L`` (same criterion as :func:`weighted_frechet_mean`).

    Returns
    -------
    mean : (A,)
    n_iter : int
    """
    eta = check_positive(eta, "eta")
    tol = check_positive(tol, "tol", allow_zero=True)
    max_iter = check_int(max_iter, "max_iter")
    points = np.asarray(points, dtype=float)
    w = np.asarray(weights, dtype=float)
    total = w.sum()
    mu = points[np.argmax(w)].copy() if init is None else np.asarray(init, dtype=float)
    length = manifold.length_scale
    for it in range(max_iter):
        # grad F = -2 sum_n alpha_n Log_mu(mu_n)  (Table 8.1)
        grad = -2.0 * np.sum(w[:, None] * manifold.log(mu, points), axis=0)
        if np.linalg.norm(grad) <= 2 * tol * length * abs(total):
            return mu, it
        mu = manifold.retract(mu, -eta * grad)
    return mu, max_iter
