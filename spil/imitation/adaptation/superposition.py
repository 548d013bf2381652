"""Superposition of prioritised reference trajectories (eqs. 6.7-6.8).

With priorities ``w_h >= 0``, ``sum_h w_h = 1``, the estimator (6.8) minimises
``sum_n alpha_n(x) sum_h w_h D_f(y_n^h, y)``. For the closed-form modes the decoding only
involves ``alpha``-weighted sums of per-point features ``F(mu_n, Sigma_n)`` (KL: ``mu`` and the
second moment ``Sigma + mu mu^T``, or ``Sigma`` for (7.6); reverse KL: the precision ``P`` and
``P mu``), so (6.8) equals the single-reference estimator fitted on the *blended* reference
whose features are ``sum_h w_h F(mu_n^h, Sigma_n^h)``:

- KL (7.5): ``mu = sum_h w_h mu^h``, ``Sigma = sum_h w_h (Sigma^h + mu^h mu^h^T) - mu mu^T``
  (the moment-matched mixture); with ``covariance="approx"`` (7.6), ``Sigma = sum_h w_h Sigma^h``.
- reverse KL (7.10)-(7.11): ``P = sum_h w_h P^h``, ``mu = P^{-1} sum_h w_h P^h mu^h`` (the
  product-of-experts blend).

Time-varying priorities ``w_h(x)`` (our extension; the thesis has constants) are taken at the
reference inputs, ``w_h(x_n)``, normalised at every ``n``: (6.8) with ``w_h -> w_h(x_n)``. All
references must share their inputs ``x_n`` (resample them first otherwise).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array
from spil._util.linalg import spd_inverse, symmetrize
from spil.imitation.estimator import StructuredPredictionEstimator
from spil.imitation.reference import ReferenceTrajectory

__all__ = ["normalize_priorities", "blend_references", "superpose"]


Priority = Callable[[np.ndarray], ArrayLike]


def _priority_functions(priorities: object) -> list[Priority] | None:
    """The callables of a non-empty sequence of them, else ``None``."""
    if isinstance(priorities, Sequence) and not isinstance(priorities, (str, bytes)):
        items = list(priorities)
        if items and all(callable(p) for p in items):
            return items
    return None


def normalize_priorities(
    priorities: ArrayLike | Sequence[Priority], inputs: np.ndarray, n_references: int
) -> np.ndarray:
    """Priorities as an ``(H, N)`` array normalised over ``h`` at every input.

    ``priorities`` is ``(H,)`` constants, an ``(H, N)`` array, or a sequence of ``H``
    callables mapping inputs ``(N, D_in)`` to ``(N,)``.
    """
    n = inputs.shape[0]
    functions = _priority_functions(priorities)
    if functions is not None:
        w = np.stack([np.asarray(p(inputs), dtype=float).reshape(n) for p in functions])
    else:
        w = as_float_array(priorities, "priorities", ndim=(1, 2))
        if w.ndim == 1:
            w = np.repeat(w[:, None], n, axis=1)
    if w.shape != (n_references, n):
        raise ValueError(
            f"priorities must have shape ({n_references},) or ({n_references}, {n}), got {w.shape}"
        )
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ValueError("priorities must be finite and non-negative")
    total = w.sum(axis=0)
    if np.any(total <= 0):
        raise ValueError("priorities must not all vanish at any input")
    return w / total


def blend_references(
    references: Sequence[ReferenceTrajectory],
    priorities: ArrayLike | Sequence[Callable],
    mode: str = "kl",
    covariance: str = "full",
) -> ReferenceTrajectory:
    """The single reference whose estimator equals the superposition (6.8).

    Parameters
    ----------
    references : sequence of ReferenceTrajectory
        ``H >= 1`` references with identical inputs and output dimension.
    priorities : array_like or sequence of callables
        See :func:`normalize_priorities`.
    mode : {"kl", "rkl"}
    covariance : {"full", "approx"}
        KL only, as in :class:`~spil.imitation.estimator.StructuredPredictionEstimator`.

    Returns
    -------
    ReferenceTrajectory
    """
    refs = list(references)
    if not refs or not all(isinstance(r, ReferenceTrajectory) for r in refs):
        raise TypeError("references must be a non-empty sequence of ReferenceTrajectory")
    first = refs[0]
    for r in refs[1:]:
        if r.inputs.shape != first.inputs.shape or not np.allclose(r.inputs, first.inputs):
            raise ValueError("all references must share the same inputs (resample them first)")
        if r.output_dim != first.output_dim:
            raise ValueError("all references must have the same output dimension")
    if mode not in ("kl", "rkl"):
        raise ValueError(f"mode must be 'kl' or 'rkl' for superposition, got {mode!r}")
    if covariance not in ("full", "approx"):
        raise ValueError(f"covariance must be 'full' or 'approx', got {covariance!r}")
    w = normalize_priorities(priorities, first.inputs, len(refs))  # (H, N)
    mus = np.stack([r.means for r in refs])  # (H, N, D)
    covs = np.stack([r.covariances for r in refs])  # (H, N, D, D)
    if mode == "kl":
        mean = np.einsum("hn,hni->ni", w, mus)
        cov = np.einsum("hn,hnij->nij", w, covs)
        if covariance == "full":
            second = np.einsum("hn,hni,hnj->nij", w, mus, mus)
            cov = cov + second - mean[:, :, None] * mean[:, None, :]
    else:
        prec = np.einsum("hn,hnij->nij", w, spd_inverse(covs))
        cov = spd_inverse(prec)
        mean = np.einsum("nij,nj->ni", cov, np.einsum("hn,hnij,hnj->ni", w, spd_inverse(covs), mus))
    return ReferenceTrajectory(first.inputs, mean, symmetrize(cov), first.duration)


def _unfitted_copy(estimator: StructuredPredictionEstimator) -> StructuredPredictionEstimator:
    return type(estimator)(**estimator.get_params())


def superpose(
    estimator: StructuredPredictionEstimator,
    references: Sequence[ReferenceTrajectory],
    priorities: np.ndarray | Sequence[Callable] | Sequence[float],
) -> StructuredPredictionEstimator:
    """A NEW estimator with ``estimator``'s hyperparameters following the prioritised bundle
    ``D_s`` (eq. 6.8).

    Parameters
    ----------
    estimator : StructuredPredictionEstimator
        Supplies hyperparameters (fitted or not; it is not modified). Mode ``"kl"`` or ``"rkl"``.
    references : sequence of ReferenceTrajectory
        Shared inputs.
    priorities : (H,) or (H, N) array, or H callables of the inputs
        Priorities ``w_h`` (normalised here).

    Returns
    -------
    StructuredPredictionEstimator
        Fitted on :func:`blend_references`.
    """
    if not isinstance(estimator, StructuredPredictionEstimator):
        raise TypeError(
            f"estimator must be a StructuredPredictionEstimator, got {type(estimator).__name__}"
        )
    mode = estimator.mode
    if not isinstance(mode, str) or mode not in ("kl", "rkl"):
        raise ValueError(
            f"superposition is implemented for the closed-form modes 'kl' and 'rkl', got {mode!r}"
        )
    blended = blend_references(references, priorities, mode, estimator.covariance)
    return _unfitted_copy(estimator).fit(blended)
