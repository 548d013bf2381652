"""Divergence splits ``D_f = Delta_m + Delta_c + const`` (eq. 6.9) for the generic imitation mode.

A :class:`DivergenceSplit` supplies the mean loss ``Delta_m(mu_n, mu)`` and the
covariance loss ``Delta_c(Sigma_n, Sigma)`` between the expert's Gaussian
``N(mu_n, Sigma_n)`` and the learner's ``N(mu, Sigma)``, together with their
gradients. :class:`spil.imitation.estimator.StructuredPredictionEstimator` then solves the
decoding problems (6.10)-(6.11) numerically (Algorithm 2, "otherwise" branch) with
:func:`spil.imitation.numerical_decoding.decode`.

Shipped splits:

- :data:`KL` -- ``f(u) = u log u`` (eq. 7.1): closed form (7.4)-(7.5).
- :data:`REVERSE_KL` -- ``f(u) = -log u`` (eq. 7.7): closed form (7.10)-(7.11).
- :data:`JEFFREYS` -- ``f(u) = (u - 1) log u``, the symmetrised KL
  ``KL(p||q) + KL(q||p)``. For Gaussians it splits exactly (the log-determinants cancel):

      Delta_m = (mu - mu_n)^T (Sigma^{-1} + Sigma_n^{-1}) (mu - mu_n)
      Delta_c = (mu - mu_n)^T Sigma^{-1} (mu - mu_n)
                + Tr(Sigma^{-1} Sigma_n) + Tr(Sigma_n^{-1} Sigma)

  (both up to the factor 1/2 and the constant ``-2 dim``). Its decoding has no closed
  form: the mean is a precision-weighted average whose weights depend on the learner's
  own covariance, and the covariance solves a matrix Riccati equation.

Decoding from moments: a split that is a non-negative combination ``a KL + b RKL`` (the
three above, or any :func:`kl_rkl_combination`) carries ``kl_rkl_weights = (a, b)``. The
estimator then decodes it from a few ``alpha``-weighted moments with closed-form block
minimisers (:mod:`spil.imitation.moment_decoding`), ``O(N)`` per query; any other split is
minimised numerically through its loss callables.

All functions are batched: ``mu (Q, D)``, ``Sigma (Q, D, D)``, expert statistics
``mu_n (N, D)``, ``Sigma_n (N, D, D)``, ``P_n = Sigma_n^{-1}``; losses are ``(Q, N)``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from spil._util.checks import check_positive

#: ``(mu, Sigma, Sigma^{-1}, mu_n, Sigma_n, P_n) -> (loss (Q, N), gradient)``
LossFunction = Callable[..., tuple[np.ndarray, np.ndarray]]


def _mahalanobis(diff: np.ndarray, prec: np.ndarray) -> np.ndarray:
    # diff (Q, N, D), prec broadcastable to (Q, N, D, D)
    return np.einsum(
        "qni,qnij,qnj->qn", diff, np.broadcast_to(prec, diff.shape + diff.shape[-1:]), diff
    )


@dataclass(frozen=True)
class DivergenceSplit:
    """A divergence between Gaussians written as a mean part and a covariance part (eq. 6.9).

    Each callable receives ``(mu, Sigma, Sigma_inv, mu_n, Sigma_n, P_n)`` (learner first)
    and returns ``(loss (Q, N), grad)`` where ``grad`` is ``(Q, N, D)`` for the mean
    loss (w.r.t. ``mu``) and ``(Q, N, D, D)`` symmetric for the covariance loss
    (w.r.t. ``Sigma``).

    ``kl_rkl_weights = (a, b)`` declares that the two losses are ``a`` times KL's plus
    ``b`` times reverse KL's (``a, b >= 0``, not both zero); the estimator then decodes from
    weighted moments instead of calling the losses. ``None`` (default): numerical decoding.
    """

    name: str
    mean_loss: LossFunction
    cov_loss: LossFunction
    kl_rkl_weights: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.kl_rkl_weights is None:
            return
        if not isinstance(self.kl_rkl_weights, tuple) or len(self.kl_rkl_weights) != 2:
            raise TypeError(
                f"kl_rkl_weights must be a pair (a, b) or None, got {self.kl_rkl_weights!r}"
            )
        a = check_positive(self.kl_rkl_weights[0], "kl_rkl_weights[0]", allow_zero=True)
        b = check_positive(self.kl_rkl_weights[1], "kl_rkl_weights[1]", allow_zero=True)
        if a == 0 and b == 0:
            raise ValueError("kl_rkl_weights must not both be zero, got (0, 0)")
        object.__setattr__(self, "kl_rkl_weights", (a, b))

    def __repr__(self) -> str:
        return f"DivergenceSplit({self.name!r})"


def _kl_mean(mu, sigma, sigma_inv, mu_n, sigma_n, p_n):
    diff = mu[:, None, :] - mu_n[None]
    loss = _mahalanobis(diff, sigma_inv[:, None])
    grad = 2.0 * np.einsum("qij,qnj->qni", sigma_inv, diff)
    return loss, grad


def _kl_cov(mu, sigma, sigma_inv, mu_n, sigma_n, p_n):
    diff = mu[:, None, :] - mu_n[None]
    m = diff[..., :, None] * diff[..., None, :] + sigma_n[None]
    sign, logdet = np.linalg.slogdet(sigma)
    tr = np.einsum("qij,qnji->qn", sigma_inv, m)
    loss = logdet[:, None] + tr
    grad = sigma_inv[:, None] - sigma_inv[:, None] @ m @ sigma_inv[:, None]
    return loss, grad


def _rkl_mean(mu, sigma, sigma_inv, mu_n, sigma_n, p_n):
    diff = mu[:, None, :] - mu_n[None]
    loss = _mahalanobis(diff, p_n[None])
    grad = 2.0 * np.einsum("nij,qnj->qni", p_n, diff)
    return loss, grad


def _rkl_cov(mu, sigma, sigma_inv, mu_n, sigma_n, p_n):
    sign, logdet = np.linalg.slogdet(sigma)
    tr = np.einsum("nij,qji->qn", p_n, sigma)
    loss = -logdet[:, None] + tr
    grad = p_n[None] - sigma_inv[:, None]
    return loss, np.broadcast_to(grad, tr.shape + sigma.shape[-2:])


def _jeffreys_mean(mu, sigma, sigma_inv, mu_n, sigma_n, p_n):
    l1, g1 = _kl_mean(mu, sigma, sigma_inv, mu_n, sigma_n, p_n)
    l2, g2 = _rkl_mean(mu, sigma, sigma_inv, mu_n, sigma_n, p_n)
    return l1 + l2, g1 + g2


def _jeffreys_cov(mu, sigma, sigma_inv, mu_n, sigma_n, p_n):
    l1, g1 = _kl_cov(mu, sigma, sigma_inv, mu_n, sigma_n, p_n)
    l2, g2 = _rkl_cov(mu, sigma, sigma_inv, mu_n, sigma_n, p_n)
    # the log-determinants of KL and reverse KL cancel in the sum (and in its gradient)
    return l1 + l2, g1 + g2


def kl_rkl_combination(
    kl_weight: float, rkl_weight: float, name: str | None = None
) -> DivergenceSplit:
    """The split ``kl_weight KL + rkl_weight RKL`` (eqs. 7.1, 7.7), decoded from moments.

    ``(1, 1)`` is Jeffreys; ``(1 - t, t)`` interpolates between the two modes of chapter 7.
    """
    a = check_positive(kl_weight, "kl_weight", allow_zero=True)
    b = check_positive(rkl_weight, "rkl_weight", allow_zero=True)

    def mean_loss(*args):
        return _combine(a, _kl_mean(*args) if a else None, b, _rkl_mean(*args) if b else None)

    def cov_loss(*args):
        return _combine(a, _kl_cov(*args) if a else None, b, _rkl_cov(*args) if b else None)

    return DivergenceSplit(name or f"{a:g} kl + {b:g} rkl", mean_loss, cov_loss, (a, b))


def _combine(a: float, kl, b: float, rkl) -> tuple[np.ndarray, np.ndarray]:
    """``a kl + b rkl`` of ``(loss, grad)`` pairs, leaving out a ``None`` part (weight 0)."""
    parts = [(c, lg) for c, lg in ((a, kl), (b, rkl)) if lg is not None]
    (c0, (loss, grad)), rest = parts[0], parts[1:]
    loss, grad = c0 * loss, c0 * grad
    for c, (part_loss, part_grad) in rest:
        loss, grad = loss + c * part_loss, grad + c * part_grad
    return loss, grad


KL = DivergenceSplit("kl", _kl_mean, _kl_cov, (1.0, 0.0))
REVERSE_KL = DivergenceSplit("rkl", _rkl_mean, _rkl_cov, (0.0, 1.0))
JEFFREYS = DivergenceSplit("jeffreys", _jeffreys_mean, _jeffreys_cov, (1.0, 1.0))

BUILTIN = {"kl": KL, "rkl": REVERSE_KL, "jeffreys": JEFFREYS}
