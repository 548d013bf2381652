"""Coupling terms ``P(y, y_dot)`` for Eq. (11.3).

A coupling term is any callable ``P(t, y, y_dot) -> array`` evaluated on the state
of the space the primitive integrates in (tanh space for a CDMP, where any
finite push is still safe).  This module gives a standard example.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array, check_magnitude, check_positive


class GaussianObstacleCoupling:
    """Repulsive potential field around a point obstacle.

    ``U(y) = strength * exp(-|y - c|^2 / (2 width^2))`` and ``P = -dU/dy =
    strength (y - c) / width^2 * exp(-|y - c|^2 / (2 width^2))``: a push away from
    the obstacle centre ``c`` that fades beyond a few ``width``.

    Parameters
    ----------
    center : array_like, shape (D,)
        Obstacle position in the integration space.
    strength : float
        Height of the potential (>= 0).
    width : float
        Length scale of the potential (> 0).
    """

    def __init__(self, center: ArrayLike, strength: float, width: float) -> None:
        self.center = check_magnitude(as_float_array(center, "center", ndim=1), "center")
        if self.center.size == 0:
            raise ValueError("center must have shape (D,) with D >= 1, got (0,)")
        self.strength = check_positive(strength, "strength", allow_zero=True)
        self.width = check_positive(width, "width")

    def __call__(self, t: float, y: ArrayLike, yd: ArrayLike) -> np.ndarray:
        """Coupling acceleration (normalised-time units) at position ``y`` ``(..., D)``."""
        diff = np.asarray(y, dtype=float) - self.center
        sq = np.sum(diff * diff, axis=-1, keepdims=True) / self.width**2
        return self.strength / self.width**2 * diff * np.exp(-0.5 * sq)

    def __repr__(self) -> str:
        return (
            f"GaussianObstacleCoupling(center={self.center.tolist()}, "
            f"strength={self.strength!r}, width={self.width!r})"
        )
