"""Cost-to-weight mappings of reward-weighted averaging (the first piece of a PI^BB update).

Each weighting turns the costs ``J_l`` of ``L`` perturbed rollouts into normalised,
non-negative weights ``P_l`` (summing to one) that :mod:`spil.policy_search.updates` then
uses for the mean and covariance updates.

Numerical decisions (documented once here, relied on everywhere):

* **Underflow.** Eq. (10.16) weights by ``exp(-J_l / lambda)``; with ``J`` in the hundreds
  and ``lambda = 0.3`` every term underflows to 0 and the literal ratio is 0/0 = NaN.
  The ratio is unchanged when a common factor ``exp(J_min / lambda)`` multiplies numerator
  and denominator, so we compute ``exp(-(J_l - J_min) / lambda)`` (the log-sum-exp shift):
  the best sample gets exactly 1 before normalisation and nothing overflows.
* **Equal costs.** When all finite costs are equal every shifted exponent is 0 and the
  weights are uniform (``1 / L``); the range-normalised weighting, whose denominator
  ``J_max - J_min`` would be 0, returns the same uniform weights explicitly.
* **Failed rollouts.** A NaN or ``+inf`` cost (a diverged or crashed rollout) is treated
  as worse than every finite cost and gets weight exactly 0, so one broken rollout cannot
  poison the update. If *no* cost is finite there is nothing to learn from: ``ValueError``.
  ``-inf`` is refused (it would claim infinite improvement).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from spil.imitation._checks import check_positive

__all__ = [
    "CostWeighting",
    "ExponentialWeighting",
    "RangeNormalizedWeighting",
    "effective_sample_size",
    "make_weighting",
]


def _validated_costs(costs: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(costs (L,), finite mask (L,))`` after the checks shared by every weighting."""
    if isinstance(costs, (str, bytes)) or costs is None:
        raise TypeError(f"costs must be a numeric array of shape (L,), got {type(costs).__name__}")
    try:
        arr = np.asarray(costs, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"costs must be a numeric array of shape (L,): {exc}") from None
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"costs must have shape (L,) with L >= 1, got {arr.shape}")
    if np.any(arr == -np.inf):
        raise ValueError("costs contains -inf; a cost must be finite, +inf or NaN (failed)")
    finite = np.isfinite(arr)
    if not finite.any():
        raise ValueError("every cost is NaN or +inf: no rollout succeeded, nothing to update")
    return arr, finite


def _normalised_exp(exponents: np.ndarray, finite: np.ndarray) -> np.ndarray:
    weights = np.zeros_like(exponents)
    weights[finite] = np.exp(exponents[finite])
    return weights / weights.sum()


class CostWeighting:
    """Base class: ``weights(costs (L,)) -> (L,)`` non-negative, summing to 1."""

    def weights(self, costs: ArrayLike) -> np.ndarray:  # pragma: no cover - interface
        """Normalised weights ``P (L,)`` of the costs ``J (L,)``."""
        raise NotImplementedError

    def __call__(self, costs: ArrayLike) -> np.ndarray:
        return self.weights(costs)

    def get_params(self) -> dict:
        raise NotImplementedError


class ExponentialWeighting(CostWeighting):
    """The thesis's weighting, Eq. (10.16): ``P_l ∝ exp(-J_l / lambda)``.

    Parameters
    ----------
    temperature : float
        ``lambda > 0`` of Eq. (10.16), in cost units (thesis: 0.3). Because it is in cost
        units the weighting is not invariant to the scale of the cost: with costs in the
        hundreds and ``lambda = 0.3`` it is almost always greedy (one sample gets ~all the
        weight). See :class:`RangeNormalizedWeighting` for the scale-free variant.
    """

    def __init__(self, temperature: float = 0.3) -> None:
        self.temperature = check_positive(temperature, "temperature")

    def weights(self, costs: ArrayLike) -> np.ndarray:
        arr, finite = _validated_costs(costs)
        shift = arr[finite].min()
        exponents = np.where(finite, -(arr - shift) / self.temperature, 0.0)
        return _normalised_exp(exponents, finite)

    def get_params(self) -> dict:
        return {"kind": "exponential", "temperature": self.temperature}


class RangeNormalizedWeighting(CostWeighting):
    """Scale-invariant weighting of PI^2 (Theodorou et al. 2010; Stulp & Sigaud 2013).

    ``P_l ∝ exp(-h (J_l - J_min) / (J_max - J_min))`` over the finite costs, so the best
    sample weighs ``e^h`` times the worst whatever the units of ``J``.

    Parameters
    ----------
    eliteness : float
        ``h > 0`` (default 10). Larger is greedier.
    """

    def __init__(self, eliteness: float = 10.0) -> None:
        self.eliteness = check_positive(eliteness, "eliteness")

    def weights(self, costs: ArrayLike) -> np.ndarray:
        arr, finite = _validated_costs(costs)
        lo, hi = arr[finite].min(), arr[finite].max()
        if hi == lo:
            exponents = np.zeros_like(arr)
        else:
            exponents = np.where(finite, -self.eliteness * (arr - lo) / (hi - lo), 0.0)
        return _normalised_exp(exponents, finite)

    def get_params(self) -> dict:
        return {"kind": "range", "eliteness": self.eliteness}


def effective_sample_size(weights: ArrayLike) -> float:
    """Kish's effective sample size ``(sum w)^2 / sum w^2`` of weights ``(L,)``.

    1 when one sample carries all the weight, ``L`` for uniform weights.
    """
    w = np.asarray(weights, dtype=np.float64)
    if w.ndim != 1 or w.size == 0 or np.any(w < 0) or not np.all(np.isfinite(w)):
        raise ValueError(f"weights must be finite, non-negative, shape (L,), got {w.shape}")
    total = w.sum()
    if total <= 0:
        raise ValueError("weights must not all be zero")
    return float(total**2 / np.sum(w**2))


def make_weighting(spec: CostWeighting | str | dict) -> CostWeighting:
    """Build a weighting from an instance, or a dict ``{"kind": "exponential"|"range", ...}``."""
    if isinstance(spec, CostWeighting):
        return spec
    if isinstance(spec, str):
        spec = {"kind": spec}
    if not isinstance(spec, dict) or "kind" not in spec:
        raise TypeError(
            "weighting must be a CostWeighting, 'exponential', 'range' or a dict with a 'kind'"
            f" key, got {spec!r}"
        )
    params = dict(spec)
    kind = params.pop("kind")
    classes = {"exponential": ExponentialWeighting, "range": RangeNormalizedWeighting}
    if kind not in classes:
        raise ValueError(f"weighting kind must be one of {sorted(classes)}, got {kind!r}")
    try:
        return classes[kind](**params)
    except TypeError as exc:
        raise TypeError(f"bad options for weighting {kind!r}: {exc}") from None
