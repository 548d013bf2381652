"""Temporal modulation through a phase variable ``z(t)`` (thesis 6.2.2).

A model learned on inputs ``z`` is replayed at real time ``t`` through any strictly increasing
map ``z(t)``: positions ``mu(z(t))``, velocities by the chain rule ``mu'(z(t)) dz/dt`` and
accelerations ``mu''(z) (dz/dt)^2 + mu'(z) d^2z/dt^2``. Speeding up, slowing down and
time-varying rates need no refit. A constant rate ``r`` replays the motion ``r`` times faster.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array, check_positive, check_real

__all__ = ["LinearPhase", "RatePhase", "FunctionPhase", "PhaseModulated"]


def _times(t) -> np.ndarray:
    return np.atleast_1d(as_float_array(t, "times", ndim=(0, 1)))


class LinearPhase:
    """``z(t) = offset + rate * t`` (rate > 1 speeds the motion up)."""

    def __init__(self, rate: float = 1.0, offset: float = 0.0) -> None:
        self.rate = check_positive(rate, "rate")
        self.offset = check_real(offset, "offset")

    def __call__(self, t: ArrayLike) -> np.ndarray:
        return self.offset + self.rate * _times(t)

    def derivative(self, t: ArrayLike, order: int = 1) -> np.ndarray:
        t = _times(t)
        return np.full_like(t, self.rate) if order == 1 else np.zeros_like(t)


class RatePhase:
    """``z(t) = z_0 + int_{t_0}^t r(s) ds`` for a positive rate ``r`` given on a time grid.

    The rate is linear between grid points and constant beyond them, so ``z`` is the exact
    integral (piecewise quadratic) and ``dz/dt = r(t)`` is continuous.

    Parameters
    ----------
    times : array_like, shape (K,)
        Strictly increasing grid.
    rates : array_like, shape (K,)
        Positive rates at the grid points.
    start : float
        ``z(times[0])``.
    """

    def __init__(self, times: ArrayLike, rates: ArrayLike, start: float = 0.0) -> None:
        t = as_float_array(times, "times", ndim=1)
        r = as_float_array(rates, "rates", shape=t.shape)
        if t.size < 2 or np.any(np.diff(t) <= 0):
            raise ValueError("times must be at least two strictly increasing values")
        if np.any(r <= 0):
            raise ValueError("rates must be strictly positive (z(t) must increase)")
        self.times = t
        self.rates = r
        self.start = check_real(start, "start")
        self._cum = self.start + np.r_[0.0, np.cumsum(0.5 * (r[1:] + r[:-1]) * np.diff(t))]

    def __call__(self, t: ArrayLike) -> np.ndarray:
        t = _times(t)
        g, r = self.times, self.rates
        k = np.clip(np.searchsorted(g, t, side="right") - 1, 0, g.size - 2)
        h = t - g[k]
        slope = (r[k + 1] - r[k]) / (g[k + 1] - g[k])
        inside = self._cum[k] + r[k] * h + 0.5 * slope * h * h
        before = self.start + r[0] * (t - g[0])
        after = self._cum[-1] + r[-1] * (t - g[-1])
        return np.where(t < g[0], before, np.where(t > g[-1], after, inside))

    def derivative(self, t: ArrayLike, order: int = 1) -> np.ndarray:
        t = _times(t)
        if order == 1:
            return np.interp(t, self.times, self.rates)
        g, r = self.times, self.rates
        k = np.clip(np.searchsorted(g, t, side="right") - 1, 0, g.size - 2)
        slope = (r[k + 1] - r[k]) / (g[k + 1] - g[k])
        return np.where((t < g[0]) | (t > g[-1]), 0.0, slope)


class FunctionPhase:
    """A user map ``z(t)`` with its derivatives ``dz/dt`` (and optionally ``d^2z/dt^2``)."""

    def __init__(
        self,
        phase: Callable[[np.ndarray], np.ndarray],
        rate: Callable[[np.ndarray], np.ndarray],
        rate_derivative: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> None:
        if not (callable(phase) and callable(rate)):
            raise TypeError("phase and rate must be callables of time")
        self.phase = phase
        self.rate = rate
        self.rate_derivative = rate_derivative

    def __call__(self, t: ArrayLike) -> np.ndarray:
        return np.asarray(self.phase(_times(t)), dtype=float)

    def derivative(self, t: ArrayLike, order: int = 1) -> np.ndarray:
        t = _times(t)
        if order == 1:
            return np.asarray(self.rate(t), dtype=float)
        if self.rate_derivative is None:
            raise ValueError("this FunctionPhase has no rate_derivative (needed for order 2)")
        return np.asarray(self.rate_derivative(t), dtype=float)


class PhaseModulated:
    """Replay a fitted estimator through a phase map without refitting (6.2.2).

    Parameters
    ----------
    estimator
        Anything with ``predict(z) -> (means, covariances)``; if it also has
        ``predict_derivative(z, order)`` (a
        :class:`~spil.imitation.adaptation.kinematic.KinematicEstimator`),
        velocities and accelerations are available.
    phase : LinearPhase, RatePhase or FunctionPhase
        ``z(t)``, strictly increasing.
    """

    def __init__(self, estimator: Any, phase: LinearPhase | RatePhase | FunctionPhase) -> None:
        if not hasattr(estimator, "predict"):
            raise TypeError("estimator must have a predict(inputs) method")
        if not (callable(phase) and hasattr(phase, "derivative")):
            raise TypeError("phase must be a phase map with __call__ and derivative")
        self.estimator = estimator
        self.phase = phase

    def _phase(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = _times(t)
        z = self.phase(t)
        rate = self.phase.derivative(t, 1)
        if not (np.all(np.isfinite(z)) and np.all(np.isfinite(rate))):
            raise ValueError("the phase map returned non-finite values")
        if np.any(rate <= 0):
            raise ValueError("the phase map must be strictly increasing (dz/dt > 0)")
        return t, z, rate

    def predict(self, times: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Means ``(Q, D)`` and covariances ``(Q, D, D)`` at real times ``(Q,)``."""
        _, z, _ = self._phase(times)
        return self.estimator.predict(z)

    def _derivatives(self) -> Callable:
        if not hasattr(self.estimator, "predict_derivative"):
            raise TypeError(
                "velocities need an estimator with derivative outputs (KinematicEstimator)"
            )
        return self.estimator.predict_derivative

    def predict_velocity(self, times: ArrayLike) -> np.ndarray:
        """``d/dt mu(z(t)) = mu'(z) dz/dt``, shape ``(Q, D)``."""
        deriv = self._derivatives()
        _, z, rate = self._phase(times)
        return deriv(z, 1) * rate[:, None]

    def predict_acceleration(self, times: ArrayLike) -> np.ndarray:
        """``mu''(z) (dz/dt)^2 + mu'(z) d^2z/dt^2``, shape ``(Q, D)``."""
        deriv = self._derivatives()
        t, z, rate = self._phase(times)
        curvature = self.phase.derivative(t, 2)
        return deriv(z, 2) * (rate**2)[:, None] + deriv(z, 1) * curvature[:, None]
