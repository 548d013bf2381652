"""The generic f-divergence decoding (6.10)-(6.11), solved numerically (Algorithm 2).

Given the (normalised, cancellation-bounded) kernel weights ``w (Q, N)`` of every query and
the reference ``{mu_n, Sigma_n, P_n}``, :func:`decode` returns the Gaussian minimising the
``w``-weighted split divergence of a :class:`~spil.imitation.divergences.DivergenceSplit`:

- splits that are ``a KL + b RKL`` (``"jeffreys"`` among them) are decoded from a few
  weighted moments with closed-form block minimisers
  (:mod:`spil.imitation.moment_decoding`);
- any other split by alternating the mean step (6.10) at fixed covariance and the covariance
  step (6.11) at fixed mean, with ``Sigma = L L^T`` (log-diagonal Cholesky parameterisation,
  so every iterate is SPD). The objectives are separable over queries, so each step is a
  damped Newton iteration per query (:func:`minimize_separable`, all queries vectorised
  together), linear in their number.

The closed forms of the KL and reverse-KL modes (7.4)-(7.6), (7.10)-(7.11) stay in
:mod:`spil.imitation.estimator`, which also computes the weights and their cancellation
bounds.
"""

from __future__ import annotations

import numpy as np

from spil._util.linalg import clip_spectrum, spd_inverse, symmetrize
from spil.imitation.cancellation import REL_EIG_FLOOR
from spil.imitation.divergences import DivergenceSplit
from spil.imitation.moment_decoding import decode_from_moments, weighted_moments

__all__ = ["decode", "minimize_separable"]

# Relative forward-difference step of the Hessians.
_FD_STEP = 1e-7
# Rows whose Newton decrement g^T H^{-1} g (twice the predicted decrease) is below this,
# relative to 1 + |f|, are in the quadratic regime: one last full step solves them.
_DECREMENT_TOL = 1e-12
_ARMIJO = 1e-4
_MAX_HALVINGS = 40
# Bound on the log-diagonal of the Cholesky parameterisation (keeps trial steps finite).
_MAX_LOG_DIAG = 300.0


def minimize_separable(fun, x0: np.ndarray, max_iter: int) -> np.ndarray:
    """Minimise ``sum_q f_q(x_q)`` whose terms depend on disjoint rows ``x_q`` of ``x0 (Q, k)``.

    ``fun(x, idx)`` returns the losses ``f_q`` ``(len(idx),)`` and their gradients
    ``(len(idx), k)`` of the rows ``idx`` evaluated at ``x (len(idx), k)``. Every row takes
    its own damped Newton steps, all rows at once: the ``k x k`` Hessian of each row from
    forward differences of its gradient (``k`` batched gradient evaluations), eigenvalues
    replaced by their moduli (floored) so that the step descends, and a backtracking
    (Armijo) line search per row. A row stops when its Newton decrement reaches the
    rounding level or no step along its direction lowers its loss any more, or after
    ``max_iter`` iterations. The number of iterations does not grow with ``Q`` (a single
    quasi-Newton run over all rows would mix their curvature), so the cost is ``O(Q)``
    objective evaluations times a ``Q``-independent count.
    """
    x = np.array(x0, dtype=float)
    n_rows, k = x.shape
    f, g = fun(x, np.arange(n_rows))
    active = np.flatnonzero(np.isfinite(f))
    eps = np.finfo(float).eps
    for _ in range(max_iter):
        if active.size == 0:
            break
        xa, fa, ga = x[active], f[active], g[active]
        h = _FD_STEP * np.maximum(1.0, np.abs(xa))
        hess = np.empty((active.size, k, k))
        for i in range(k):
            shifted = xa.copy()
            shifted[:, i] += h[:, i]
            hess[:, :, i] = (fun(shifted, active)[1] - ga) / h[:, i, None]
        lam, vec = np.linalg.eigh(symmetrize(hess))
        lam = np.abs(lam)
        lam = np.maximum(lam, 1e-10 * lam.max(axis=1, keepdims=True) + 1e-300)
        coords = np.einsum("aji,aj->ai", vec, ga) / lam
        step = -np.einsum("aij,aj->ai", vec, coords)
        decrement = np.einsum("ai,ai->a", coords * lam, coords)  # = -g^T step >= 0
        solved = decrement <= _DECREMENT_TOL * (1.0 + np.abs(fa))
        noise = 8.0 * eps * (1.0 + np.abs(fa))  # rounding level of the losses
        t = np.ones(active.size)
        pending = np.ones(active.size, dtype=bool)
        moved = np.zeros(active.size, dtype=bool)
        for _ in range(_MAX_HALVINGS):
            rows = np.flatnonzero(pending)
            if rows.size == 0:
                break
            with np.errstate(all="ignore"):
                ft, gt = fun(xa[rows] + t[rows, None] * step[rows], active[rows])
            fr = fa[rows]
            armijo = (ft <= fr - _ARMIJO * t[rows] * decrement[rows]) & (ft < fr)
            # A solved row is in the quadratic regime, where the loss may no longer resolve
            # the decrease but the gradient does: its last step is taken if it lowers the
            # gradient or does not raise the loss beyond rounding.
            smaller = np.abs(gt).max(axis=1) < np.abs(ga[rows]).max(axis=1)
            last = smaller | (ft <= fr + noise[rows])
            ok = np.where(solved[rows], last, armijo) & np.isfinite(ft)
            accept = rows[ok]
            idx = active[accept]
            x[idx] = xa[accept] + t[accept, None] * step[accept]
            f[idx], g[idx] = ft[ok], gt[ok]
            moved[accept] = True
            pending[accept] = False
            failed = rows[~ok]
            t[failed] *= 0.5
            # no decrease is resolvable any more: the row is at its rounding floor
            hopeless = solved[failed] | (t[failed] * decrement[failed] < noise[failed])
            pending[failed[hopeless]] = False
        done = solved | ~moved
        active = active[~done]
    return x


def decode(
    div: DivergenceSplit,
    weights: np.ndarray,
    means: np.ndarray,
    covariances: np.ndarray,
    precisions: np.ndarray,
    center: np.ndarray,
    eig_bounds: tuple[float, float],
    n_alternations: int,
    max_iter: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Solve (6.10)-(6.11) numerically for every query at once.

    Parameters
    ----------
    div : DivergenceSplit
    weights : ndarray, shape (Q, N)
        Normalised kernel weights of every query (rows sum to one).
    means, covariances, precisions : ndarray, shapes (N, D), (N, D, D), (N, D, D)
        The reference (via-points included), ``precisions = covariances^{-1}``.
    center : ndarray, shape (D,)
        Subtracted from the means before decoding (fewer cancellations).
    eig_bounds : (float, float)
        Eigenvalue envelope of the start covariances; the results' smallest eigenvalues are
        floored at its lower end.
    n_alternations, max_iter : int
        Mean/covariance alternations, and Newton iterations per query and step.

    Returns
    -------
    means (Q, D), covariances (Q, D, D)

    Notes
    -----
    The objectives are separable: query ``q``'s terms depend on its own ``mu_q`` and
    ``Sigma_q`` only. Each alternation minimises the mean objective (6.10) at fixed
    covariances, then the covariance objective (6.11) at the new means, with one damped
    Newton iteration per query run for all queries together (:func:`minimize_separable`),
    so the cost is linear in the number of queries.
    """
    scale = float(np.sqrt(np.mean(np.var(means, axis=0)))) or 1.0
    mu_n = (means - center) / scale
    sig_n = covariances / scale**2
    p_n = precisions * scale**2
    w, moments = _screened_weights(np.array(weights, dtype=float), mu_n, sig_n, p_n)
    # start from the convex-combination (KL, eq. 7.6) solution
    mu = w @ mu_n
    sig = np.einsum("qn,nij->qij", w, sig_n)
    lo, hi = eig_bounds
    sig = clip_spectrum(sig, lo / scale**2, hi / scale**2, REL_EIG_FLOOR)
    if div.kl_rkl_weights is not None:
        # a KL + b RKL: closed-form block minimisers from the moments
        mu, sig = decode_from_moments(*div.kl_rkl_weights, moments, mu, sig, n_alternations)
        return _finish(mu, sig, scale, center, lo)
    # Each query alternates until its own iterates stop changing, so a prediction does
    # not depend on which other queries share the batch.
    rows = np.arange(w.shape[0])
    reference = (mu_n, sig_n, p_n)
    for _ in range(n_alternations):
        mu_new = minimize_separable(
            _mean_objective(div, w, rows, sig, reference), mu[rows], max_iter
        )
        sig_new = _covariance_step(div, w, rows, mu_new, sig, reference, max_iter)
        change = np.maximum(
            np.abs(mu_new - mu[rows]).max(axis=1), np.abs(sig_new - sig[rows]).max(axis=(1, 2))
        )
        mu[rows], sig[rows] = mu_new, sig_new
        rows = rows[change >= 1e-12]
        if rows.size == 0:
            break
    return _finish(mu, sig, scale, center, lo)


def _screened_weights(w: np.ndarray, mu_n, sig_n, p_n):
    """``(weights, moments)`` after the well-posedness screen of :func:`decode`.

    For the KL / reverse-KL / Jeffreys family the weighted objectives are bounded below iff
    the weighted second moment ``M = sum_n w_n (Sigma_n + d_n d_n^T)`` and the weighted
    precision ``sum_n w_n P_n`` are positive definite. Signed weights can break that; such
    queries use the convex (positive-part) weights instead, for which both always hold.
    """
    moments = weighted_moments(w, mu_n, sig_n, p_n)
    second = moments.spread(moments.mean)
    ill = (np.linalg.eigvalsh(second)[:, 0] <= 0) | (
        np.linalg.eigvalsh(moments.precision)[:, 0] <= 0
    )
    if np.any(ill):
        convex = np.maximum(w[ill], 0.0)
        w[ill] = convex / convex.sum(axis=1, keepdims=True)
        moments = weighted_moments(w, mu_n, sig_n, p_n)
    return w, moments


def _mean_objective(div: DivergenceSplit, w, rows, sig, reference):
    """The mean objective (6.10) of the queries ``rows`` at their covariances ``sig``, in the
    form :func:`minimize_separable` takes."""
    mu_n, sig_n, p_n = reference
    sig_inv = spd_inverse(sig[rows])

    def f_mean(x, idx):
        r = rows[idx]
        loss, grad = div.mean_loss(x, sig[r], sig_inv[idx], mu_n, sig_n, p_n)
        return np.sum(w[r] * loss, axis=1), np.einsum("qn,qni->qi", w[r], grad)

    return f_mean


def _covariance_step(div: DivergenceSplit, w, rows, mu_new, sig, reference, max_iter):
    """Minimise the covariance objective (6.11) of the queries ``rows`` at the means
    ``mu_new``, over ``Sigma = L L^T`` with ``L``'s diagonal in log-space."""
    mu_n, sig_n, p_n = reference
    chol_param = _CholeskyParameters(sig.shape[-1])

    def f_cov(theta, idx):
        r = rows[idx]
        chol = chol_param.unpack(theta)
        s_ = chol @ np.swapaxes(chol, 1, 2)
        linv = np.linalg.solve(chol, np.broadcast_to(np.eye(chol_param.d), chol.shape))
        s_inv = symmetrize(np.swapaxes(linv, 1, 2) @ linv)
        loss, grad = div.cov_loss(mu_new[idx], s_, s_inv, mu_n, sig_n, p_n)
        g = symmetrize(np.einsum("qn,qnij->qij", w[r], grad))
        return np.sum(w[r] * loss, axis=1), chol_param.gradient(2.0 * g @ chol, chol)

    start = chol_param.pack(np.linalg.cholesky(sig[rows]))
    chol = chol_param.unpack(minimize_separable(f_cov, start, max_iter))
    return symmetrize(chol @ np.swapaxes(chol, 1, 2))


class _CholeskyParameters:
    """Lower-triangular factors ``L (Q, D, D)`` as vectors: the packed lower triangle with
    the diagonal as logarithms (so ``L L^T`` stays SPD for any parameters)."""

    def __init__(self, d: int) -> None:
        self.d = d
        self.tril = np.tril_indices(d)
        self.diag_pos = np.flatnonzero(self.tril[0] == self.tril[1])

    def unpack(self, theta: np.ndarray) -> np.ndarray:
        t = theta.copy()
        diag = self.diag_pos
        t[:, diag] = np.exp(np.clip(t[:, diag], -_MAX_LOG_DIAG, _MAX_LOG_DIAG))
        chol = np.zeros((theta.shape[0], self.d, self.d))
        chol[:, self.tril[0], self.tril[1]] = t
        return chol

    def pack(self, chol: np.ndarray) -> np.ndarray:
        t = chol[:, self.tril[0], self.tril[1]].copy()
        t[:, self.diag_pos] = np.log(t[:, self.diag_pos])
        return t

    def gradient(self, g_chol: np.ndarray, chol: np.ndarray) -> np.ndarray:
        """The gradient in the parameters from the one in ``L`` (chain rule of the log)."""
        gt = g_chol[:, self.tril[0], self.tril[1]]
        pos = self.diag_pos
        gt[:, pos] *= chol[:, self.tril[0][pos], self.tril[1][pos]]
        return gt


def _finish(mu: np.ndarray, sig: np.ndarray, scale: float, center: np.ndarray, lo: float):
    """Undo the scaling of :func:`decode` and floor the covariances' eigenvalues."""
    sig = clip_spectrum(sig, lo / scale**2, np.inf, REL_EIG_FLOOR)
    return mu * scale + center, sig * scale**2
