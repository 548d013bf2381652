"""Via-points that stay local and continuous in the precision-weighted decodings.

The KL mode decodes an adapted estimator exactly as the thesis does (6.6 with (7.4)-(7.5)),
and nothing here applies to it. The modes whose mean is *precision weighted* -- reverse KL
(7.10) and the numerical decodings -- deviate from the thesis in how a via-point enters; this
module holds the pieces, :class:`~spil.imitation.estimator.StructuredPredictionEstimator`
uses them.

What went wrong: the thesis's adapted weights, precision weighted
-----------------------------------------------------------------
Growing the fitted system ``(K_RR + C_R) alpha^0(x) = k_R(x)`` by via rows ``V`` and
eliminating the reference block (Schur complement) gives the adapted weights

    alpha(x) = [alpha^0(x) - sum_j alpha_j(x) alpha^0(x_j);  alpha_V(x)]

exactly (to ~1e-8 for the Nystrom solver's heavy "hard" rows): via-point ``j`` takes the weight
``alpha_j(x)`` and removes as much of the fitted weights *at its input* from the reference.
With ``A^0(x) = sum_n alpha^0_n(x) P_n`` (precision mass of the fit) the sums in (7.10) are

    A(x) = A^0(x) + sum_j alpha_j(x) (P_j - A^0(x_j)),
    p(x) = p^0(x) + sum_j alpha_j(x) (P_j y_j - p^0(x_j)),      mu(x) = A(x)^{-1} p(x).

Three defects follow, the three the LASA NShape via-point at 2.5 s showed:

* *Far effects.* ``alpha_j(x)`` of a hard row on a dense reference rings and decays slowly
  (about 3 % of the weight sum one second from the via input at ``kappa = 6``). Multiplied by
  a precision ratio ``P_j / P^0`` of ``1e16`` it still dominates ``A^0(x)`` everywhere: with a
  via covariance of ``1e-16 mm^2`` the mean at ``t = 0``, 2.5 s away, moved onto the target.
* *Overshoot.* Where ``alpha_j(x) < 0`` the via row pushes the mean *away* from its target
  with the same amplification; the cancellation bounds keep it finite, not on the letter
  (peak ``|mean|`` 114 mm for a letter within 46 mm at ``1e-2 ... 1 mm^2``).
* *Jumps.* Near a hard via-point ``alpha(x_j + h) = e_j + O(h)``: the reference part of
  ``alpha`` is ``h (alpha^0)'(x_j)``, a signed derivative functional, and (7.10) gives

      mu(x_j + h) - y_j = h P_j^{-1} sum_n (alpha^0_n)'(x_j) P_n (mu_n - y_j) + O(h^2)
                        ~ h P_j^{-1} (P^0 (mu^0)' + (P^0)' (mu^0 - y_j)),

  the reference's speed *and the derivative of its precision field times the via offset*,
  both multiplied by ``P_j^{-1}``. A via-point looser than the reference (``1e2 mm^2``) made
  the mean 9.6 mm away 1 ms after meeting it; even with ``P_j = P^0`` the second term reaches
  several times the letter's speed for an offset of half the letter.

The decision: a via-point takes a share of the weight at the query
------------------------------------------------------------------
Let ``beta^0(x)`` be the fitted estimator's normalised (cancellation-bounded) weights, and

    omega_j(x) = tau(u_j(x)) clip(alpha_j(x) / sum_n alpha_n(x), 0, 1),

the via row's weight in the grown system (6.6), normalised, kept non-negative, and truncated
(:func:`reach_taper`) by its distance ``u_j = sqrt(kappa) ||x - x_j||`` in kernel widths
``1 / sqrt(kappa)``: ``tau = 1`` up to :data:`REACH_FULL` = 2 widths (``k(x, x_j) >= e^{-4}``),
``0`` from :data:`REACH_END` = 3 (``k(x, x_j) <= e^{-9} ~ 1.2e-4``, the documented floor), a
C^1 smoothstep between. (If the shares of overlapping via-points sum above one they are
divided by their sum.) The decoding -- (7.10)-(7.11), or any split -- then runs on the weights

    [(1 - sum_j omega_j(x)) beta^0(x);  omega_1(x), ..., omega_J(x)]:

the via-points take a share of the weight *at the query* and the reference keeps its own
weights there, scaled, instead of losing its weights at the via inputs. For the reverse-KL
mean this is ``mu = ((1 - omega) A^0 + omega P~_j)^{-1} ((1 - omega) A^0 mu^0 + omega P~_j y_j)``
(``A^0`` normalised), a matrix-convex combination of the fitted prediction and the targets:

* beyond three kernel widths of every via input the prediction is the fitted one;
* the mean never leaves the precision-weighted segment between the fitted mean and the
  targets (``||mu - mu^0||_W <= ||y_j - mu^0||_W``, ``W`` the blended precision): no overshoot;
* the weights are continuous in ``x``, and at a hard via-point ``omega_j = 1 - O(h^2)``, so the
  mean's slope there is zero (the slope of the fitted mean enters at order ``h^2``);
* a hard via-point is met: ``omega_j(x_j) = 1`` (exact solver; ``1 - ~1e-9`` for Nystrom).

The precision ratio is bounded
------------------------------
A share does not stop a precision ratio from amplifying it: the effective share of the
target is ``omega r / (1 - omega + omega r)`` for ``P~_j = r P^0``. With ``r = 1e16`` a share
of ``1e-10`` still moves the mean onto the target (a plateau with steep edges where ``omega``
crosses zero); with ``r = 1e-4`` the target wins only where ``1 - omega < 1e-4``, a spike at
``x_j``. So the via row enters with its precision bounded in the Loewner order by the
prediction it corrects (:func:`bound_via_covariances`),

    P^0(x_j) <= P~_j <= VIA_PRECISION_RATIO P^0(x_j),   i.e.
    Sigma^0(x_j) / VIA_PRECISION_RATIO <= Sigma~_j <= Sigma^0(x_j),

clipping the generalised eigenvalues of ``(Sigma_j, Sigma^0(x_j))``; a covariance already
inside is kept bit for bit. A tighter covariance pulls harder, up to
``VIA_PRECISION_RATIO = 10`` (enough for a hard via-point of ``1e-16 mm^2`` to be met within
its standard deviation by the Nystrom solver, whose share at ``x_j`` is ``1 - ~1e-9``); a
looser one pulls like the prediction (the weight, not the covariance, makes a via-point
soft). The covariance predicted at a hard via-point's input is ``Sigma~_j``.

What is given up: the adapted precision-weighted estimator is no longer a weighted refit
(6.6) decoded by (7.10); it is the fitted estimator's prediction combined with the via-points
by (7.10) itself, with the grown system's via weights as shares.
"""

from __future__ import annotations

import numpy as np

from spil._util.linalg import symmetrize
from spil.imitation.kernels import GaussianKernel

__all__ = [
    "REACH_END",
    "REACH_FULL",
    "VIA_PRECISION_RATIO",
    "bound_via_covariances",
    "reach_taper",
    "via_shares",
]

VIA_PRECISION_RATIO = 10.0
"""How much more precise than the prediction it corrects a via-point may be."""
REACH_FULL = 2.0
"""Kernel widths ``1 / sqrt(kappa)`` from its input within which a via-point acts fully."""
REACH_END = 3.0
"""Kernel widths from its input beyond which a via-point has no effect."""

# relative slack of the bound test: covariances within it are kept bit for bit
_INSIDE_TOL = 1e-12


def bound_via_covariances(
    covariances: np.ndarray, predicted: np.ndarray, ratio: float = VIA_PRECISION_RATIO
) -> np.ndarray:
    """``Sigma~_j`` with ``Sigma^0_j / ratio <= Sigma~_j <= Sigma^0_j`` in the Loewner order.

    Parameters
    ----------
    covariances : ndarray, shape (J, D, D)
        The via-points' covariances ``Sigma_j`` (SPD).
    predicted : ndarray, shape (J, D, D)
        The estimator's predicted covariances ``Sigma^0(x_j)`` at the via inputs (SPD).
    ratio : float
        The largest precision ratio, :data:`VIA_PRECISION_RATIO` by default.

    Returns
    -------
    ndarray, shape (J, D, D)
        ``L clip(L^{-1} Sigma_j L^{-T}, [1 / ratio, 1]) L^T`` with ``L L^T = Sigma^0_j`` (the
        result does not depend on the choice of square root); a covariance whose generalised
        eigenvalues are already inside is returned unchanged.
    """
    cov = np.asarray(covariances, dtype=float)
    chol = np.linalg.cholesky(np.asarray(predicted, dtype=float))
    half = np.linalg.solve(chol, cov)  # L^{-1} Sigma_j
    white = symmetrize(np.linalg.solve(chol, np.swapaxes(half, 1, 2)))  # L^{-1} Sigma_j L^{-T}
    eig, vec = np.linalg.eigh(white)
    lo = 1.0 / float(ratio)
    inside = np.logical_and(eig >= lo * (1.0 - _INSIDE_TOL), eig <= 1.0 + _INSIDE_TOL)
    clipped = (vec * np.clip(eig, lo, 1.0)[:, None, :]) @ np.swapaxes(vec, 1, 2)
    bounded = symmetrize(chol @ clipped @ np.swapaxes(chol, 1, 2))
    return np.where(np.all(inside, axis=1)[:, None, None], cov, bounded)


def reach_taper(scaled_sq_distance: np.ndarray) -> np.ndarray:
    """``tau(u)`` of the module docstring at ``u^2 = kappa ||x - x_j||^2`` (any shape)."""
    u = np.sqrt(np.asarray(scaled_sq_distance, dtype=float))
    s = np.clip((REACH_END - u) / (REACH_END - REACH_FULL), 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def via_shares(
    kernel: GaussianKernel,
    via_inputs: np.ndarray,
    queries: np.ndarray,
    via_weights: np.ndarray,
    total: np.ndarray,
) -> np.ndarray:
    """The shares ``omega (Q, J)`` of the module docstring.

    Parameters
    ----------
    kernel : GaussianKernel
    via_inputs : ndarray, shape (J, D_in)
    queries : ndarray, shape (Q, D_in)
    via_weights : ndarray, shape (Q, J)
        The via rows' weights ``alpha_V(x)`` in the grown system.
    total : ndarray, shape (Q,)
        ``sum_n alpha_n(x)`` over all rows of the grown system (with the same scaling as
        ``via_weights``); where it is not positive the shares are zero.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(total[:, None] > 0, via_weights / total[:, None], 0.0)
    tau = reach_taper(kernel.scaled_sq_distances(queries, via_inputs))
    ratio = np.clip(np.nan_to_num(ratio, nan=0.0, posinf=1.0, neginf=0.0), 0.0, 1.0)
    shares = np.asarray(tau * ratio, dtype=float)
    over = np.maximum(shares.sum(axis=1, keepdims=True), 1.0)
    return shares / over
