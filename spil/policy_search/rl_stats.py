"""Statistics of the RL benchmark: IQM with stratified-bootstrap CIs, performance profiles
(rliable) and steps to a success threshold with censoring.

Scores are arranged as rliable arranges them: ``(runs, tasks)`` for final scores,
``(runs, tasks, points)`` for learning curves, one run per training seed.

Decisions
---------
* **IQM** is rliable's ``aggregate_iqm``: ``scipy.stats.trim_mean(x, 0.25)`` over all runs
  and tasks, which drops ``floor(n / 4)`` values at each end of the sorted ``n`` scores and
  averages the rest. With fewer than 4 runs nothing is dropped (the IQM of 3 seeds is
  their mean).
* **CIs** are 95% percentile intervals of rliable's stratified bootstrap (runs resampled
  with replacement within each task, tasks kept), :data:`BOOTSTRAP_REPS` replicates, a
  fixed seed (the aggregate is repeatable), computed vectorised
  (:func:`stratified_replicates`; the tests check them against rliable's
  ``get_interval_estimates``).
* **Steps to a threshold** (e.g. 80% success) of a set of runs: the first training step at
  which the IQM over runs of the success curve reaches the threshold, interpolated linearly
  between the evaluation before and the one that reaches it. A curve that never reaches
  it within the budget is **censored**: the time is only known to exceed the budget, and
  is carried as ``+inf``.
* The **ratio** scratch / residual of those times has a bootstrap CI that resamples the
  runs of each mode independently (the two modes' seeds are not paired). A censored
  scratch time makes the ratio a lower bound (``budget / residual``) and the upper end of
  the CI unbounded; a censored residual time (or both) leaves the ratio undefined. These
  cases are stated in the result (``censored``, ``note``), never hidden in a number.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike

#: Bootstrap replicates of every CI of the aggregate.
BOOTSTRAP_REPS = 10_000
#: The success threshold of "steps to threshold".
THRESHOLD = 0.8


def _rliable():
    try:
        from rliable import library, metrics
    except ImportError as exc:  # pragma: no cover - the bench extra installs it
        raise ImportError(
            "the RL benchmark's statistics need rliable: pip install 'spil-robotics[bench]'"
        ) from exc
    return library, metrics


def _scores(scores: ArrayLike, name: str, ndim: int) -> np.ndarray:
    arr = np.asarray(scores, dtype=float)
    if arr.ndim != ndim or arr.size == 0:
        raise ValueError(f"{name} must be a non-empty array of {ndim} dimensions, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr


def iqm(scores: ArrayLike) -> float:
    """Interquartile mean of all ``scores`` (rliable's ``aggregate_iqm``)."""
    _, metrics = _rliable()
    arr = np.asarray(scores, dtype=float)
    if arr.size == 0 or not np.all(np.isfinite(arr)):
        raise ValueError("scores must be a non-empty finite array")
    return float(metrics.aggregate_iqm(arr))


def stratified_replicates(x: np.ndarray, reps: int, seed: int) -> np.ndarray:
    """``(reps, runs, tasks, ...)`` bootstrap replicates of ``(runs, tasks, ...)`` scores:
    in each replicate, each task's runs are drawn with replacement from that task's runs
    (the same draw for all later axes, e.g. every point of a run's curve). This is
    rliable's ``StratifiedBootstrap``, vectorised (its loop over replicates calls Python
    once per replicate; the aggregate needs some thousand bootstraps of 10^4 replicates)."""
    rng = np.random.default_rng(seed)
    runs, tasks = x.shape[:2]
    idx = rng.integers(0, runs, size=(reps, runs, tasks))
    return x[idx, np.arange(tasks)[None, None, :]]


def _trimmed(replicates: np.ndarray) -> np.ndarray:
    """rliable's IQM of each replicate, over its runs and tasks (axes 1 and 2)."""
    from scipy.stats import trim_mean

    flat = replicates.reshape(replicates.shape[0], -1, *replicates.shape[3:])
    return trim_mean(flat, 0.25, axis=1)


def _percentiles(stats: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = np.percentile(stats, [2.5, 97.5], axis=0)
    return lo, hi


def iqm_interval(
    scores: ArrayLike, reps: int = BOOTSTRAP_REPS, seed: int = 0
) -> tuple[float, list[float]]:
    """``(IQM, [lo, hi])`` of ``(runs, tasks)`` scores: rliable's IQM and the 95%
    percentile CI of the stratified bootstrap (:func:`stratified_replicates`)."""
    arr = _scores(scores, "scores", 2)
    lo, hi = _percentiles(_trimmed(stratified_replicates(arr, reps, seed)))
    return iqm(arr), [float(lo), float(hi)]


def iqm_curve(curves: ArrayLike, reps: int = BOOTSTRAP_REPS, seed: int = 0) -> dict:
    """IQM over runs (and tasks) at each point of ``(runs, tasks, points)`` curves, with its
    95% stratified-bootstrap band: ``{"iqm": [...], "lo": [...], "hi": [...]}``."""
    arr = _scores(curves, "curves", 3)
    lo, hi = _percentiles(_trimmed(stratified_replicates(arr, reps, seed)))
    point = [iqm(arr[..., i]) for i in range(arr.shape[-1])]
    return {"iqm": point, "lo": lo.tolist(), "hi": hi.tolist()}


def performance_profile(
    score_dict: Mapping[str, ArrayLike],
    taus: Sequence[float] | None = None,
    reps: int = BOOTSTRAP_REPS,
    seed: int = 0,
) -> dict:
    """rliable's run-score performance profiles: for each key, the fraction of its runs (over
    all tasks) whose score exceeds each ``tau`` (``library.score_distributions``), with a
    95% stratified-bootstrap band.

    Returns ``{"tau": [...], key: {"profile": [...], "lo": [...], "hi": [...]}}``.
    """
    library, _ = _rliable()
    tau = np.linspace(0.0, 1.0, 21) if taus is None else np.asarray(taus, dtype=float)
    out: dict = {"tau": tau.tolist()}
    for key, value in score_dict.items():
        arr = _scores(value, f"score_dict[{key!r}]", 2)
        flat = stratified_replicates(arr, reps, seed).reshape(reps, -1)
        lo, hi = _percentiles((flat[:, :, None] > tau[None, None, :]).mean(axis=1))
        profile = np.asarray(library.score_distributions(arr, tau))
        out[key] = {"profile": profile.tolist(), "lo": lo.tolist(), "hi": hi.tolist()}
    return out


def first_crossing(steps: ArrayLike, values: ArrayLike, threshold: float = THRESHOLD) -> np.ndarray:
    """The first step at which ``values`` (along the last axis, at ``steps``) reaches
    ``threshold``, linearly interpolated from the point before; ``inf`` where it never does.

    ``values`` may have leading dimensions (e.g. bootstrap replicates); the result has them.
    """
    x = np.asarray(steps, dtype=float)
    y = np.asarray(values, dtype=float)
    if x.ndim != 1 or y.shape[-1] != x.size or np.any(np.diff(x) <= 0):
        raise ValueError("steps must be increasing and match the last axis of values")
    shape = y.shape[:-1]
    y = y.reshape(-1, x.size)
    reached = y >= threshold
    hit = np.argmax(reached, axis=-1)
    out = np.full(y.shape[0], np.inf)
    ok = reached.any(axis=-1)
    out[ok & (hit == 0)] = x[0]
    inner = np.flatnonzero(ok & (hit > 0))
    i = hit[inner]
    y_at, y_before = y[inner, i], y[inner, i - 1]
    out[inner] = x[i - 1] + (threshold - y_before) / (y_at - y_before) * (x[i] - x[i - 1])
    out = out.reshape(shape)
    return out


def _iqm_rows(x: np.ndarray) -> np.ndarray:
    """IQM over axis -2 (runs) of ``(..., runs, points)``: the same trim as rliable's."""
    from scipy.stats import trim_mean

    return trim_mean(x, 0.25, axis=-2)


def _time(value: float) -> float | None:
    return None if not np.isfinite(value) else float(value)


def steps_to_threshold(
    steps: ArrayLike,
    residual: ArrayLike,
    scratch: ArrayLike,
    *,
    budget: float,
    threshold: float = THRESHOLD,
    reps: int = BOOTSTRAP_REPS,
    seed: int = 0,
) -> dict:
    """Steps to ``threshold`` success of the IQM curves of two modes, and their ratio.

    Parameters
    ----------
    steps : (points,) array
        Training steps of the evaluations (the same for every run).
    residual, scratch : (runs, points) arrays
        Success rates of each run of the two modes at ``steps``.
    budget : float
        Steps per run (a censored time exceeds it).

    Returns
    -------
    dict
        ``{"residual": {"steps", "censored", "per_seed"}, "scratch": {...}, "ratio",
        "ratio_lower_bound", "ci95": [lo, hi], "censored": None | "residual" | "scratch" |
        "both", "note", "threshold", "budget", "reps"}``; ``None`` stands for an unbounded
        or undefined value (see the module notes).
    """
    x = np.asarray(steps, dtype=float)
    modes = {
        "residual": _scores(residual, "residual", 2),
        "scratch": _scores(scratch, "scratch", 2),
    }
    times = {m: float(first_crossing(x, _iqm_rows(c))) for m, c in modes.items()}
    out: dict = {"threshold": threshold, "budget": float(budget), "reps": reps}
    for m, c in modes.items():
        out[m] = {
            "steps": _time(times[m]),
            "censored": not np.isfinite(times[m]),
            "per_seed": [_time(t) for t in first_crossing(x, c, threshold)],
            "runs": int(c.shape[0]),
        }
    rng = np.random.default_rng(seed)
    boot = {}
    for m, c in modes.items():
        idx = rng.integers(0, c.shape[0], size=(reps, c.shape[0]))
        boot[m] = first_crossing(x, _iqm_rows(c[idx]), threshold)
    ratio, bounds, note = _ratio(times, boot, float(budget))
    out.update(ratio=ratio[0], ratio_lower_bound=ratio[1], ci95=bounds, note=note)
    out["censored"] = {
        (False, False): None,
        (True, False): "residual",
        (False, True): "scratch",
        (True, True): "both",
    }[(out["residual"]["censored"], out["scratch"]["censored"])]
    return out


def _ratio(
    times: dict, boot: dict, budget: float
) -> tuple[tuple[float | None, float | None], list[float | None], str]:
    """``((ratio, lower bound), ci95, note)`` of scratch / residual (see the module notes)."""
    res, scr = times["residual"], times["scratch"]
    with np.errstate(divide="ignore", invalid="ignore"):
        reps = boot["scratch"] / boot["residual"]
    undefined = float(np.mean(~np.isfinite(boot["residual"]) | (boot["residual"] == 0)))
    if not np.isfinite(res):
        return (
            (None, None),
            [None, None],
            ("the residual mode never reaches the threshold within the budget: no ratio"),
        )
    if res == 0:
        return (
            (None, None),
            [None, None],
            ("the residual mode reaches the threshold before training: no ratio"),
        )
    if undefined > 0.025:
        bounds: list[float | None] = [None, None]
        note = (
            f"in {undefined:.0%} of the bootstrap replicates the residual mode does not reach "
            "the threshold (or does before training): no CI"
        )
    else:
        lo, hi = np.quantile(
            np.where(np.isnan(reps), np.inf, reps), [0.025, 0.975], method="inverted_cdf"
        )
        bounds = [_time(lo), _time(hi)]
        note = (
            ""
            if bounds[1] is not None
            else (
                "the upper end of the CI is unbounded: the scratch mode does not reach the "
                "threshold within the budget in more than 2.5% of the bootstrap replicates"
            )
        )
    if not np.isfinite(scr):
        note = (
            f"censored: the scratch mode never reaches the threshold within the budget, so the "
            f"ratio is at least budget / residual = {budget / res:.3g}. " + note
        ).strip()
        return (None, budget / res), bounds, note
    return (scr / res, None), bounds, note
