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

from spil._util.checks import check_positive
from spil.policy_search._registry import KindRegistry

__all__ = [
    "CostWeighting",
    "ExponentialWeighting",
    "RangeNormalizedWeighting",
    "TargetESSWeighting",
    "RankWeighting",
    "effective_sample_size",
    "make_weighting",
]


def validated_costs(costs: ArrayLike, size: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(costs (L,), finite mask (L,))`` after the checks shared by every weighting
    and by CMA-ES's ``tell``: a 1-d numeric array (of length ``size`` when given, else
    ``L >= 1``), no ``-inf``, at least one finite cost (NaN and ``+inf`` mark a failed
    rollout)."""
    if isinstance(costs, (str, bytes)) or costs is None:
        raise TypeError(f"costs must be a numeric array of shape (L,), got {type(costs).__name__}")
    try:
        arr = np.asarray(costs, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"costs must be a numeric array of shape (L,): {exc}") from None
    if arr.ndim != 1 or arr.size == 0 or (size is not None and arr.shape != (size,)):
        expected = "(L,) with L >= 1" if size is None else f"({size},)"
        raise ValueError(f"costs must have shape {expected}, got {arr.shape}")
    if np.any(arr == -np.inf):
        raise ValueError("costs contains -inf; a cost must be finite, +inf or NaN (failed)")
    finite = np.isfinite(arr)
    if not finite.any():
        raise ValueError("every cost is NaN or +inf: no rollout succeeded, nothing to update")
    return arr, finite


def _unit_range(arr: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """``(arr - lo) / (hi - lo)``, in ``[0, 1]`` on ``[lo, hi]`` even when ``hi - lo``
    overflows (costs near ``+-1.8e308``: the halved form is exact in binary floating point
    except for subnormals, where a last bit is lost)."""
    with np.errstate(over="ignore"):
        span = hi - lo
    if np.isfinite(span):
        return (arr - lo) / span
    return (arr / 2 - lo / 2) / (hi / 2 - lo / 2)


def _normalised_exp(exponents: np.ndarray, finite: np.ndarray) -> np.ndarray:
    weights = np.zeros_like(exponents)
    weights[finite] = np.exp(exponents[finite])
    return weights / weights.sum()


class CostWeighting:
    """Base class: ``weights(costs (L,)) -> (L,)`` non-negative, summing to 1."""

    kind = ""

    def weights(self, costs: ArrayLike) -> np.ndarray:  # pragma: no cover - interface
        """Normalised weights ``P (L,)`` of the costs ``J (L,)``."""
        raise NotImplementedError

    def __call__(self, costs: ArrayLike) -> np.ndarray:
        return self.weights(costs)

    def get_params(self) -> dict:
        """``{"kind": ..., **options}``: what :func:`make_weighting` rebuilds this from."""
        raise NotImplementedError  # pragma: no cover - interface


_WEIGHTINGS: KindRegistry[CostWeighting] = KindRegistry("weighting", CostWeighting)


@_WEIGHTINGS.register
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

    kind = "exponential"

    def __init__(self, temperature: float = 0.3) -> None:
        self.temperature = check_positive(temperature, "temperature")

    def weights(self, costs: ArrayLike) -> np.ndarray:
        arr, finite = validated_costs(costs)
        shift = arr[finite].min()
        with np.errstate(over="ignore"):  # an overflow is a -inf exponent: weight 0, exact
            exponents = np.where(finite, -(arr - shift) / self.temperature, 0.0)
        return _normalised_exp(exponents, finite)

    def get_params(self) -> dict:
        return {"kind": self.kind, "temperature": self.temperature}


@_WEIGHTINGS.register
class RangeNormalizedWeighting(CostWeighting):
    """Scale-invariant weighting of PI^2 (Theodorou et al. 2010; Stulp & Sigaud 2013).

    ``P_l ∝ exp(-h (J_l - J_min) / (J_max - J_min))`` over the finite costs, so the best
    sample weighs ``e^h`` times the worst whatever the units of ``J``.

    Parameters
    ----------
    eliteness : float
        ``h > 0`` (default 10). Larger is greedier.
    """

    kind = "range"

    def __init__(self, eliteness: float = 10.0) -> None:
        self.eliteness = check_positive(eliteness, "eliteness")

    def weights(self, costs: ArrayLike) -> np.ndarray:
        arr, finite = validated_costs(costs)
        lo, hi = arr[finite].min(), arr[finite].max()
        with np.errstate(over="ignore"):
            scaled_span = self.eliteness * (hi - lo)
        if hi == lo:
            exponents = np.zeros_like(arr)
        elif np.isfinite(scaled_span):
            exponents = np.where(finite, -self.eliteness * (arr - lo) / (hi - lo), 0.0)
        else:  # the spread (times h) overflows: scale to [0, 1] first
            exponents = np.where(finite, -self.eliteness * _unit_range(arr, lo, hi), 0.0)
        return _normalised_exp(exponents, finite)

    def get_params(self) -> dict:
        return {"kind": self.kind, "eliteness": self.eliteness}


@_WEIGHTINGS.register
class TargetESSWeighting(CostWeighting):
    """Adaptive temperature: the exponential weighting whose effective sample size is a set
    fraction of the finite samples.

    ``P_l ∝ exp(-h (J_l - J_min) / (J_max - J_min))`` as in :class:`RangeNormalizedWeighting`,
    but with ``h`` solved per update so that Kish's ESS of the weights equals
    ``target * L_finite`` (bisection on ``h``; the ESS decreases monotonically in ``h`` from
    ``L_finite`` at ``h = 0``). The temperature ``lambda = (J_max - J_min) / h`` therefore
    follows the spread of the costs instead of being fixed in cost units, and the update
    always averages over about ``target * L`` samples. When the ESS cannot go that low
    (several samples tie for the minimum) ``h`` stops at ``max_eliteness``.

    Parameters
    ----------
    target : float in (0, 1]
        Target ESS as a fraction of the finite samples (1 gives uniform weights).
    max_eliteness : float
        Upper bound of ``h``.
    """

    kind = "ess"

    def __init__(self, target: float = 0.5, max_eliteness: float = 1e3) -> None:
        self.target = check_positive(target, "target")
        if self.target > 1:
            raise ValueError(f"target must be in (0, 1], got {target!r}")
        self.max_eliteness = check_positive(max_eliteness, "max_eliteness")

    def eliteness(self, costs: ArrayLike) -> float:
        """The ``h`` the weights of ``costs`` use (0 when all finite costs are equal)."""
        arr, finite = validated_costs(costs)
        c = arr[finite]
        lo, hi = c.min(), c.max()
        if hi == lo or self.target == 1:
            return 0.0
        scaled = _unit_range(c, lo, hi)
        goal = self.target * c.size

        def ess(h: float) -> float:
            w = np.exp(-h * scaled)
            return float(w.sum() ** 2 / np.sum(w * w))

        if ess(self.max_eliteness) >= goal:
            return self.max_eliteness
        a, b = 0.0, self.max_eliteness
        for _ in range(60):  # ESS(a) > goal >= ESS(b); 60 halvings reach double precision
            mid = 0.5 * (a + b)
            if ess(mid) > goal:
                a = mid
            else:
                b = mid
        return 0.5 * (a + b)

    def weights(self, costs: ArrayLike) -> np.ndarray:
        arr, finite = validated_costs(costs)
        h = self.eliteness(arr)
        lo, hi = arr[finite].min(), arr[finite].max()
        if hi == lo:
            return _normalised_exp(np.zeros_like(arr), finite)
        # Scale to [0, 1] first, as eliteness() does: h / (hi - lo) overflows when the
        # spread of the costs is subnormal.
        exponents = np.where(finite, -h * _unit_range(arr, lo, hi), 0.0)
        return _normalised_exp(exponents, finite)

    def get_params(self) -> dict:
        return {"kind": self.kind, "target": self.target, "max_eliteness": self.max_eliteness}


@_WEIGHTINGS.register
class RankWeighting(CostWeighting):
    """CMA-ES's rank weights: the best ``mu`` samples get ``ln(mu + 1/2) - ln(rank)``.

    Invariant to any increasing transformation of the costs. ``mu = floor(fraction * L)``
    (at least 1) of the ``L`` finite samples, ranked by cost (ties broken by order);
    failed rollouts get 0. With ``fraction = 0.5`` and even ``L`` these are CMA-ES's default
    recombination weights ``ln((L + 1) / 2) - ln(i)`` (Hansen 2016, eq. 49).

    Parameters
    ----------
    fraction : float in (0, 1]
        ``mu / L`` (CMA-ES default 0.5).
    """

    kind = "rank"

    def __init__(self, fraction: float = 0.5) -> None:
        self.fraction = check_positive(fraction, "fraction")
        if self.fraction > 1:
            raise ValueError(f"fraction must be in (0, 1], got {fraction!r}")

    def weights(self, costs: ArrayLike) -> np.ndarray:
        arr, finite = validated_costs(costs)
        idx = np.flatnonzero(finite)
        order = idx[np.argsort(arr[idx], kind="stable")]
        mu = max(1, int(np.floor(self.fraction * idx.size)))
        raw = np.log(mu + 0.5) - np.log(np.arange(1, mu + 1))
        weights = np.zeros_like(arr)
        weights[order[:mu]] = raw
        return weights / weights.sum()

    def get_params(self) -> dict:
        return {"kind": self.kind, "fraction": self.fraction}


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
    """Build a weighting from an instance, a kind or a dict ``{"kind": ..., **params}``.

    Kinds: ``"exponential"``, ``"range"``, ``"ess"`` (adaptive temperature), ``"rank"``
    (:class:`~spil.policy_search._registry.KindRegistry` says how a spec is read).
    """
    return _WEIGHTINGS.make(spec)
