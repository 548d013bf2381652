"""Paired statistics of a benchmark over units (shapes) and folds: bootstrap intervals,
per-unit win / loss / tie, and the across-unit median ratio with a signed-rank test.

Every comparison is of a method against one reference method on the same folds, as a
*ratio* ``r`` (above 1: the method scores higher, i.e. worse, than the reference), computed
as ``log r``:

* a positive score (an error in mm) compares by the ratio of the fold means,
  ``r = mean_f s_f / mean_f s_ref,f``;
* a log score (a negative log-likelihood in nats) by ``r = exp(mean_f (s_f - s_ref,f))``:
  the per-step likelihood ratio of the reference to the method (a ratio of NLLs would
  mean nothing, they can be negative).

Within a unit the interval of ``r`` is a paired percentile bootstrap over the folds; the
method *wins* the unit where the whole interval lies below 1, *loses* where it lies above
1, and *ties* otherwise. Across units: the median of ``r`` with a percentile bootstrap
interval over the units, and the two-sided Wilcoxon signed-rank test of ``log r`` against
0 (``scipy.stats.wilcoxon``). Ratios saturate at ``exp(MAX_LOG)`` (a catastrophic NLL).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

N_BOOT = 4000
LEVEL = 0.95
KINDS = ("ratio", "log")
MAX_LOG = 700.0  # ratios saturate at exp(700)


def bootstrap_ci(
    data: ArrayLike | tuple[ArrayLike, ...],
    statistic: Callable[..., np.ndarray],
    *,
    n_boot: int = N_BOOT,
    level: float = LEVEL,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile bootstrap interval of ``statistic`` (vectorised, paired, seeded).

    ``data`` is one array ``(n,)`` or a tuple of paired arrays ``(n,)`` resampled with the
    same indices; ``statistic(*samples)`` maps arrays ``(n_boot, n)`` to ``(n_boot,)``.
    """
    arrays = tuple(
        np.asarray(a, dtype=float) for a in (data if isinstance(data, tuple) else (data,))
    )
    n = arrays[0].shape[0]
    if n < 1 or any(a.shape != (n,) for a in arrays):
        raise ValueError(
            f"data must be paired 1-D arrays of one length >= 1, got {[a.shape for a in arrays]}"
        )
    idx = np.random.default_rng(seed).integers(0, n, size=(n_boot, n))
    stats = np.asarray(statistic(*(a[idx] for a in arrays)), dtype=float)
    alpha = 0.5 * (1.0 - level)
    lo, hi = np.quantile(stats, [alpha, 1.0 - alpha])
    return float(lo), float(hi)


def log_ratio(scores: ArrayLike, reference: ArrayLike, kind: str, axis: int = -1) -> np.ndarray:
    """``log r`` of the module docstring over the folds on ``axis``."""
    s, ref = np.asarray(scores, dtype=float), np.asarray(reference, dtype=float)
    if kind == "log":
        return np.mean(s - ref, axis=axis)
    if kind == "ratio":
        return np.log(np.mean(s, axis=axis)) - np.log(np.mean(ref, axis=axis))
    raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")


def _exp(x) -> float:
    """``exp(x)`` saturating at ``exp(MAX_LOG)`` (a catastrophic NLL stays finite in JSON)."""
    return float(np.exp(min(float(x), MAX_LOG)))


def outcome(ci: tuple[float, float]) -> str:
    """``"win"`` if the interval of ``log r`` lies below 0, ``"loss"`` above, else ``"tie"``."""
    if ci[1] < 0.0:
        return "win"
    if ci[0] > 0.0:
        return "loss"
    return "tie"


def compare_folds(scores: ArrayLike, reference: ArrayLike, kind: str, *, seed: int = 0) -> dict:
    """One unit: ``{"ratio", "ci95", "outcome"}`` of paired fold scores against the reference."""
    s, ref = np.asarray(scores, dtype=float), np.asarray(reference, dtype=float)
    ci = bootstrap_ci((s, ref), lambda a, b: log_ratio(a, b, kind, axis=1), seed=seed)
    lr = float(log_ratio(s, ref, kind))
    return {
        "ratio": _exp(lr),
        "log_ratio": lr,
        "ci95": [_exp(ci[0]), _exp(ci[1])],
        "outcome": outcome(ci),
    }


def fold_mean_ci(scores: ArrayLike, *, seed: int = 0) -> list[float]:
    """Bootstrap interval of the mean of one method's fold scores."""
    return list(bootstrap_ci(np.asarray(scores, dtype=float), lambda a: a.mean(axis=1), seed=seed))


def across_units(log_ratios: ArrayLike, outcomes: list[str], *, seed: int = 0) -> dict:
    """``{"median_ratio", "ci95", "wilcoxon_p", "wins", "losses", "ties", "n"}`` over units,
    from each unit's ``log r`` (the median commutes with ``exp``)."""
    from scipy.stats import wilcoxon

    lr = np.asarray(log_ratios, dtype=float)
    p = None
    if np.any(lr != 0):
        p = float(wilcoxon(lr).pvalue)  # pyright: ignore[reportAttributeAccessIssue]
    lo, hi = bootstrap_ci(lr, lambda a: np.median(a, axis=1), seed=seed)
    return {
        "median_ratio": _exp(np.median(lr)),
        "ci95": [_exp(lo), _exp(hi)],
        "wilcoxon_p": p,
        "wins": outcomes.count("win"),
        "losses": outcomes.count("loss"),
        "ties": outcomes.count("tie"),
        "n": int(lr.size),
    }
