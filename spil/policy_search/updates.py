"""Mean and covariance updates of reward-weighted averaging (pieces two and three of PI^BB).

Given the current mean ``theta (n,)``, the sampled parameters ``samples (L, n)`` and the
weights ``P (L,)`` of :mod:`spil.policy_search.weighting`:

* :func:`weighted_mean_update` is Eq. (10.16): ``theta + sum_l P_l eps_l`` with
  ``eps_l = samples_l - theta``, i.e. ``sum_l P_l samples_l``.
* the exploration updaters return the next exploration covariance ``Sigma_eps``.
  :class:`FixedExploration` is the thesis; the adaptive ones use the PI^2-CMA estimate
  ``sum_l P_l eps_l eps_l^T`` (Stulp & Sigaud 2012), restricted to a diagonal or to
  per-joint blocks, blended with the old covariance by a learning rate and floored so the
  search can never stop exploring.

A full ``(n, n)`` adaptation is offered (:class:`FullAdaptation`) but never the default:
with ``L = 5`` samples the weighted scatter has rank <= 5 and, for the 35-parameter iCub
problem, collapses onto the span of a handful of samples after a few updates.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array, check_positive
from spil._util.linalg import floor_eigenvalues, symmetrize
from spil.policy_search._registry import KindRegistry

Array = np.ndarray

__all__ = [
    "weighted_mean_update",
    "ExplorationUpdate",
    "FixedExploration",
    "DecayingExploration",
    "DiagonalAdaptation",
    "BlockDiagonalAdaptation",
    "FullAdaptation",
    "joint_block_labels",
    "make_exploration",
]


def weighted_mean_update(mean: ArrayLike, samples: ArrayLike, weights: ArrayLike) -> np.ndarray:
    """Eq. (10.16): ``theta_new = theta + sum_l P_l (samples_l - theta)``.

    Parameters
    ----------
    mean : array_like, shape (n,)
    samples : array_like, shape (L, n)
    weights : array_like, shape (L,)
        Normalised weights (sum to 1).

    Returns
    -------
    ndarray, shape (n,)
    """
    mean = as_float_array(mean, "mean", ndim=1)
    samples = as_float_array(samples, "samples", shape=(None, mean.size))
    weights = as_float_array(weights, "weights", shape=(samples.shape[0],))
    # Written as mean + weighted perturbation (not sum P_l samples_l) so that all-zero
    # perturbations leave the mean bit-exactly unchanged.
    return mean + weights @ (samples - mean)


def _weighted_scatter(mean: np.ndarray, samples: np.ndarray, weights: np.ndarray) -> np.ndarray:
    eps = samples - mean
    return symmetrize((eps * weights[:, None]).T @ eps)


class ExplorationUpdate:
    """Base class: ``update(covariance (n,n), mean (n,), samples (L,n), weights (L,), iteration)``.

    A subclass implements ``_next(cov, mean, samples, weights)`` on float arrays
    (:meth:`update` converts them). Implementations are stateless (everything they need is
    in the arguments), so the optimiser's checkpoint does not have to store them beyond
    their parameters (:meth:`get_params`, from which :func:`make_exploration` rebuilds them).
    """

    kind = ""

    def update(
        self,
        covariance: ArrayLike,
        mean: ArrayLike,
        samples: ArrayLike,
        weights: ArrayLike,
        iteration: int,
    ) -> np.ndarray:
        """The next exploration covariance ``Sigma_{i+1}``.

        Parameters
        ----------
        covariance : array_like, shape (n, n)
            The current ``Sigma_i``.
        mean : array_like, shape (n,)
            The mean ``Theta_i`` the samples were drawn around (the *old* mean, before this
            update's mean step).
        samples : array_like, shape (L, n)
        weights : array_like, shape (L,)
            Normalised weights of the samples.
        iteration : int
            Number of updates done before this one.

        Returns
        -------
        ndarray, shape (n, n)
        """
        return self._next(
            np.asarray(covariance, dtype=float),
            np.asarray(mean, dtype=float),
            np.asarray(samples, dtype=float),
            np.asarray(weights, dtype=float),
        )

    def _next(self, cov: Array, mean: Array, samples: Array, weights: Array) -> Array:
        """:meth:`update` on float arrays: what a subclass implements."""
        raise NotImplementedError  # pragma: no cover - interface

    def get_params(self) -> dict:
        """``{"kind": ..., **options}``: what :func:`make_exploration` rebuilds this from."""
        return {"kind": self.kind}


_EXPLORATIONS: KindRegistry[ExplorationUpdate] = KindRegistry("exploration", ExplorationUpdate)


@_EXPLORATIONS.register
class FixedExploration(ExplorationUpdate):
    """Keep ``Sigma_eps`` constant (the thesis: ``Sigma_eps = 1e-2 I`` throughout)."""

    kind = "fixed"

    def _next(self, cov: Array, mean: Array, samples: Array, weights: Array) -> Array:
        return cov.copy()


@_EXPLORATIONS.register
class DecayingExploration(ExplorationUpdate):
    """``Sigma_{i+1} = max(decay * Sigma_i, floor)`` in eigenvalues.

    Parameters
    ----------
    decay : float in (0, 1]
        Multiplicative factor per update.
    floor : float
        Smallest eigenvalue (a variance) allowed, > 0.
    """

    kind = "decay"

    def __init__(self, decay: float = 0.95, floor: float = 1e-4) -> None:
        self.decay = check_positive(decay, "decay")
        if self.decay > 1:
            raise ValueError(f"decay must be in (0, 1], got {decay!r}")
        self.floor = check_positive(floor, "floor")

    def _next(self, cov: Array, mean: Array, samples: Array, weights: Array) -> Array:
        return floor_eigenvalues(self.decay * cov, self.floor)

    def get_params(self) -> dict:
        return {"kind": self.kind, "decay": self.decay, "floor": self.floor}


class _Adaptation(ExplorationUpdate):
    """PI^2-CMA: ``Sigma = (1 - a) P(Sigma) + a E``, floored, one implementation for all.

    ``E`` is the weighted scatter ``sum_l P_l eps_l eps_l^T`` restricted to a pattern
    (:meth:`_estimate`: its diagonal, all of it, or per-parameter blocks). ``P`` keeps the
    old covariance as it is, or — with block ``labels`` — projects it onto the same block
    pattern, so the result is block diagonal even from a full start. The floor bounds every
    eigenvalue (of every block, with labels).
    """

    def __init__(
        self, learning_rate: float = 1.0, floor: float = 1e-4, labels: ArrayLike | None = None
    ) -> None:
        self.learning_rate = check_positive(learning_rate, "learning_rate")
        if self.learning_rate > 1:
            raise ValueError(f"learning_rate must be in (0, 1], got {learning_rate!r}")
        self.floor = check_positive(floor, "floor")
        self.labels: np.ndarray | None = None
        if labels is not None:
            lab = np.asarray(labels)
            if lab.ndim != 1 or lab.size == 0 or not np.issubdtype(lab.dtype, np.integer):
                raise ValueError(
                    f"labels must be a non-empty integer array of shape (n,), got {lab!r}"
                )
            self.labels = lab.astype(np.int64)

    def _estimate(self, mean: np.ndarray, samples: np.ndarray, weights: np.ndarray) -> np.ndarray:
        raise NotImplementedError  # pragma: no cover - interface

    def _mask(self, n: int) -> np.ndarray | None:
        """The block pattern ``(n, n)`` of ``labels`` (``None`` without labels)."""
        if self.labels is None:
            return None
        if self.labels.size != n:
            raise ValueError(f"labels has {self.labels.size} entries but theta has {n}")
        return self.labels[:, None] == self.labels[None, :]

    def _next(self, cov: Array, mean: Array, samples: Array, weights: Array) -> Array:
        mask = self._mask(cov.shape[0])
        estimate = self._estimate(mean, samples, weights)
        kept = (1.0 - self.learning_rate) * cov
        if mask is not None:
            kept = np.where(mask, kept, 0.0)
        return self._floor(kept + self.learning_rate * estimate)

    def _floor(self, cov: np.ndarray) -> np.ndarray:
        if self.labels is not None:
            out = np.zeros_like(cov)
            for block in np.unique(self.labels):
                idx = np.flatnonzero(self.labels == block)
                out[np.ix_(idx, idx)] = floor_eigenvalues(cov[np.ix_(idx, idx)], self.floor)
            return out
        if not np.any(cov[~np.eye(len(cov), dtype=bool)]):
            # A diagonal matrix's eigenvalues are its diagonal: floor it directly (the
            # eigendecomposition's O(n^3) per update dominates 140-parameter runs otherwise).
            return np.diag(np.maximum(np.diag(cov), self.floor))
        return floor_eigenvalues(cov, self.floor)

    def get_params(self) -> dict:
        params = {"kind": self.kind, "learning_rate": self.learning_rate, "floor": self.floor}
        if self.labels is not None:
            params["labels"] = self.labels.tolist()
        return params


@_EXPLORATIONS.register
class DiagonalAdaptation(_Adaptation):
    """Diagonal PI^2-CMA: ``Sigma = (1-a) Sigma + a diag(sum_l P_l eps_l^2)``, floored.

    Off-diagonal entries of the old covariance decay by ``(1 - a)`` (they are 0 when the
    search starts isotropic, as in the thesis).

    Parameters
    ----------
    learning_rate : float in (0, 1]
        ``a``; 1 replaces the covariance by the estimate each update.
    floor : float
        Smallest variance allowed, > 0.
    """

    kind = "diagonal"

    def __init__(self, learning_rate: float = 1.0, floor: float = 1e-4) -> None:
        super().__init__(learning_rate, floor)

    def _estimate(self, mean: np.ndarray, samples: np.ndarray, weights: np.ndarray) -> np.ndarray:
        eps = samples - mean
        return np.diag(weights @ (eps**2))


@_EXPLORATIONS.register
class FullAdaptation(_Adaptation):
    """Full PI^2-CMA ``sum_l P_l eps_l eps_l^T`` (rank <= L; not recommended for L << n)."""

    kind = "full"

    def __init__(self, learning_rate: float = 1.0, floor: float = 1e-4) -> None:
        super().__init__(learning_rate, floor)

    def _estimate(self, mean: np.ndarray, samples: np.ndarray, weights: np.ndarray) -> np.ndarray:
        return _weighted_scatter(mean, samples, weights)


@_EXPLORATIONS.register
class BlockDiagonalAdaptation(_Adaptation):
    """PI^2-CMA restricted to blocks of parameters (e.g. the basis weights of one joint).

    Parameters
    ----------
    labels : array_like of int, shape (n,)
        Block id of every parameter; parameters with different ids are uncorrelated.
        :func:`joint_block_labels` builds the per-joint labels for ``Theta (O, d)``.
    learning_rate, floor : float
        As in :class:`DiagonalAdaptation`; the floor bounds every eigenvalue of every block.
    """

    kind = "block"

    def __init__(self, labels: ArrayLike, learning_rate: float = 1.0, floor: float = 1e-4) -> None:
        super().__init__(learning_rate, floor, labels=labels)

    def _estimate(self, mean: np.ndarray, samples: np.ndarray, weights: np.ndarray) -> np.ndarray:
        mask = self._mask(mean.size)
        assert mask is not None  # a block adaptation always has labels
        return np.where(mask, _weighted_scatter(mean, samples, weights), 0.0)


def joint_block_labels(n_basis: int, n_joints: int) -> np.ndarray:
    """Per-joint block labels for ``Theta (O, d)`` flattened in C order (``theta[o*d + j]``).

    Returns
    -------
    ndarray of int, shape (O * d,)
        ``labels[o*d + j] = j``: the ``O`` basis weights of joint ``j`` form one block.
    """
    if int(n_basis) < 1 or int(n_joints) < 1:
        raise ValueError(f"n_basis and n_joints must be >= 1, got {n_basis}, {n_joints}")
    return np.tile(np.arange(int(n_joints)), int(n_basis))


def make_exploration(spec: ExplorationUpdate | str | dict) -> ExplorationUpdate:
    """Build an exploration update from an instance, a kind string or a ``{"kind": ...}`` dict.

    Kinds: ``"fixed"``, ``"decay"``, ``"diagonal"``, ``"block"`` (needs ``labels``), ``"full"``
    (:class:`~spil.policy_search._registry.KindRegistry` says how a spec is read).
    """
    return _EXPLORATIONS.make(spec)
