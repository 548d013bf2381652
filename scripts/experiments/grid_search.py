"""Grid search that widens its grid until the chosen value is interior.

Each hyperparameter is an :class:`Axis`: an ordered *ladder* of values and a starting
window on it. :func:`search` evaluates the product of the windows (a batch at a time, so
a method can share work between candidates), picks a candidate, and whenever that
candidate sits on the window's edge of an axis whose ladder goes on, widens the window by
one rung on that side and evaluates the new cells. It stops when the choice is interior on
every axis or the ladder ends there. A choice at a ladder's end widens the other axes
both ways until an interior candidate ties it or they end too: only then is the choice an
*edge hit* (the axis name is reported), and the ladder is too short.

Scores are per fold (``(candidates, folds)``); candidates compare by their mean. Ties: a
candidate is tied with the best when its mean paired difference to the best over the
folds is at most ``max(tol, standard error of that difference)`` (the one-standard-error
rule on paired differences), i.e. the folds cannot tell them apart. Among ties a choice
at no ladder's end is preferred, then the one closest to the starting window's centre (in
rungs, summed over the axes), then the lower mean. On a score that only flattens out
towards one end of a ladder (a kernel so narrow that it interpolates its input, a
regulariser so large that the mean is the prior) the search thus stops where the plateau
begins instead of walking to the ladder's end.
Categorical axes are evaluated in full and never count as edges.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Axis:
    """One hyperparameter: ``ladder`` (ordered values), the starting window ``start``
    (``(first, last)`` rung indices, inclusive) and whether it is ``categorical``."""

    name: str
    ladder: tuple
    start: tuple[int, int] = (0, -1)
    categorical: bool = False

    def window(self) -> tuple[int, int]:
        n = len(self.ladder)
        if self.categorical:
            return 0, n - 1
        lo, hi = (i % n for i in self.start)
        if not 0 <= lo <= hi < n:
            raise ValueError(f"axis {self.name}: start {self.start} is not a window of {n} rungs")
        return lo, hi

    def at_end(self, i: int) -> bool:
        """Whether rung ``i`` ends the ladder (never for categorical axes)."""
        return not self.categorical and len(self.ladder) > 1 and i in (0, len(self.ladder) - 1)

    def distance(self, i: int) -> float:
        """Rungs from the starting window's centre (0 for categorical axes)."""
        if self.categorical:
            return 0.0
        lo, hi = self.window()
        return abs(i - 0.5 * (lo + hi))


@dataclass
class Selection:
    """The result of :func:`search`: the chosen ``params``, their rung ``index``, the
    ``edge`` axes (empty when the choice is interior), every evaluated cell's per-fold
    ``scores``, the number of widening ``rounds`` and whether the choice was
    ``tie_decided`` (not the lowest mean)."""

    params: dict
    index: tuple[int, ...]
    edge: list[str]
    scores: dict[tuple[int, ...], np.ndarray] = field(default_factory=dict)
    rounds: int = 0
    tie_decided: bool = False  # the tie rule chose another candidate than the best mean

    @property
    def edge_hit(self) -> bool:
        return bool(self.edge)

    def table(self, axes: Sequence[Axis]) -> list[dict]:
        """Every evaluated candidate with its score, JSON-ready."""
        return [
            {"params": _params(axes, idx), "score": _finite_or_none(float(np.mean(s)))}
            for idx, s in sorted(self.scores.items())
        ]


def _params(axes: Sequence[Axis], idx: tuple[int, ...]) -> dict:
    return {a.name: _plain(a.ladder[i]) for a, i in zip(axes, idx)}


def _plain(v):
    return v.item() if isinstance(v, np.generic) else v


def _finite_or_none(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def choose(axes: Sequence[Axis], scores: dict[tuple[int, ...], np.ndarray], tol: float) -> tuple:
    """The tie rule of the module docstring over the evaluated per-fold ``scores``."""
    means = {idx: float(np.mean(s)) for idx, s in scores.items()}
    best = min(means, key=means.__getitem__)
    if not np.isfinite(means[best]):
        raise RuntimeError("every candidate failed (non-finite score)")
    ref = scores[best]
    ties = []
    for idx, s in scores.items():
        if not np.isfinite(means[idx]):
            continue
        diff = s - ref
        se = float(np.std(diff, ddof=1) / np.sqrt(diff.size)) if diff.size > 1 else 0.0
        if float(np.mean(diff)) <= max(tol, se):
            ties.append(idx)
    return min(
        ties,
        key=lambda idx: (
            sum(a.at_end(i) for a, i in zip(axes, idx)),
            sum(a.distance(i) for a, i in zip(axes, idx)),
            means[idx],
        ),
    )


def _widen_the_others(axes: Sequence[Axis], chosen: tuple, windows: list[list[int]]) -> bool:
    """A choice stuck at a ladder's end: widen every axis on which it is not, both ways,
    to look for an interior candidate that ties it (another knob reaching the same limit).
    Returns whether any window grew."""
    grew = False
    for k, (a, i) in enumerate(zip(axes, chosen)):
        if a.categorical or a.at_end(i):
            continue
        if windows[k][0] > 0:
            windows[k][0] -= 1
            grew = True
        if windows[k][1] < len(a.ladder) - 1:
            windows[k][1] += 1
            grew = True
    return grew


def search(
    score: Callable[[list[dict]], np.ndarray],
    axes: Sequence[Axis],
    tol: float,
    max_rounds: int = 50,
) -> Selection:
    """Widening grid search (module docstring); ``score(candidates)`` returns the per-fold
    scores ``(len(candidates), n_folds)`` of the candidate dicts (lower is better; a failed
    fit scores ``inf``)."""
    if not axes:
        return Selection(params={}, index=(), edge=[], scores={(): np.zeros(1)})
    windows = [list(a.window()) for a in axes]
    scores: dict[tuple[int, ...], np.ndarray] = {}
    rounds = 0
    while True:
        cells = [
            idx
            for idx in itertools.product(*(range(lo, hi + 1) for lo, hi in windows))
            if idx not in scores
        ]
        if cells:
            values = np.asarray(score([_params(axes, idx) for idx in cells]), dtype=float)
            for idx, v in zip(cells, values):
                scores[idx] = np.where(np.isfinite(v), v, np.inf)
        chosen = choose(axes, scores, tol)
        widened = False
        for k, (a, i) in enumerate(zip(axes, chosen)):
            if a.categorical:
                continue
            if i == windows[k][0] and i > 0:
                windows[k][0] -= 1
                widened = True
            if i == windows[k][1] and i < len(a.ladder) - 1:
                windows[k][1] += 1
                widened = True
        if not widened and any(a.at_end(i) for a, i in zip(axes, chosen)):
            widened = _widen_the_others(axes, chosen, windows)
        if not widened or rounds == max_rounds:
            break
        rounds += 1
    edge = [a.name for a, i in zip(axes, chosen) if a.at_end(i)]
    if widened:  # max_rounds reached while still widening: not interior
        edge = edge or [a.name for a in axes if not a.categorical]
    means = {idx: float(np.mean(s)) for idx, s in scores.items()}
    tie_decided = means[chosen] > min(means.values())
    return Selection(_params(axes, chosen), chosen, edge, scores, rounds, tie_decided)
