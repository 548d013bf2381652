"""Synthetic rollout costs with known optima, for testing optimisers without a simulator.

All are pure ``cost(theta (n,), seed) -> float`` callables and picklable (module-level
classes), so they also run in process pools and on Ray.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array, check_positive

__all__ = ["Quadratic", "Rosenbrock", "ToySequencingCost"]


class Quadratic:
    """``J = offset + sum_i scales_i (theta_i - center_i)^2`` (+ optional seeded noise).

    Parameters
    ----------
    center : array_like (n,)
    scales : array_like (n,) or float
        Positive curvatures (an ill-conditioned bowl when they spread).
    offset : float
    noise_std : float
        Standard deviation of additive Gaussian noise drawn from ``seed`` (0: deterministic).
    """

    def __init__(
        self,
        center: ArrayLike,
        scales: ArrayLike = 1.0,
        offset: float = 0.0,
        noise_std: float = 0.0,
    ) -> None:
        self.center = as_float_array(center, "center", ndim=1)
        self.scales = np.broadcast_to(
            as_float_array(scales, "scales", ndim=(0, 1)), self.center.shape
        ).copy()
        if np.any(self.scales <= 0):
            raise ValueError("scales must be positive")
        self.offset = float(offset)
        self.noise_std = check_positive(noise_std, "noise_std", allow_zero=True)

    def __call__(self, theta: ArrayLike, seed: int = 0) -> float:
        theta = np.asarray(theta, dtype=np.float64)
        cost = self.offset + float(np.sum(self.scales * (theta - self.center) ** 2))
        if self.noise_std:
            cost += self.noise_std * float(np.random.default_rng(seed).standard_normal())
        return cost


class Rosenbrock:
    """The n-dimensional Rosenbrock function (minimum 0 at ``theta = 1``); ignores ``seed``."""

    def __call__(self, theta: ArrayLike, seed: int = 0) -> float:
        x = np.asarray(theta, dtype=np.float64)
        return float(np.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (1.0 - x[:-1]) ** 2))


class ToySequencingCost:
    """A cheap linear-Gaussian stand-in for the iCub null-space problem.

    Joint trajectory ``q_t(Theta) = q0_t + dt * sum_{s<=t} P (Theta^T phi(s))`` where
    ``phi`` are ``O`` normalised Gaussian bases over the episode (as in Eq. 10.3), ``P`` a
    fixed rank-``(d - 3)`` projector (the "null space") and ``q0`` the trajectory for
    ``Theta = 0`` ("plain IK"). The reference at each step is ``N(m_t, S)`` and the
    predicted ``N(q_t, C)``; the cost ``sum_t KL(N(m_t, S) || N(q_t, C))`` is then a convex
    quadratic in ``Theta``, in the hundreds at ``Theta = 0``, with a closed-form optimum
    (:meth:`optimum`), so tests can check how close an optimiser gets.

    Parameters
    ----------
    n_basis, n_joints, T : int
        ``O``, ``d`` and the number of steps; ``theta`` has ``O * d`` entries (C order of
        ``Theta (O, d)``).
    dt : float
        Step length in seconds.
    seed : int
        Seeds the fixed problem data (not the rollouts: the cost is deterministic).
    """

    def __init__(
        self, n_basis: int = 5, n_joints: int = 7, T: int = 200, dt: float = 0.01, seed: int = 0
    ) -> None:
        if n_joints < 4:
            raise ValueError("n_joints must be >= 4 (3 task dimensions + a null space)")
        self.n_basis, self.n_joints, self.T, self.dt = int(n_basis), int(n_joints), int(T), dt
        rng = np.random.default_rng(seed)
        t = np.linspace(0.0, 1.0, self.T)
        centers = np.linspace(0.0, 1.0, self.n_basis)
        width = 0.5 * self.n_basis**2
        act = np.exp(-width * (t[:, None] - centers[None]) ** 2)
        self.phi = act / act.sum(axis=1, keepdims=True)  # (T, O)
        jac = rng.standard_normal((3, self.n_joints))
        _, _, vt = np.linalg.svd(jac)
        null = vt[3:].T  # (d, d-3) orthonormal null-space basis
        self.projector = null @ null.T
        self.q0 = (
            0.3 * np.cumsum(rng.standard_normal((self.T, self.n_joints)), axis=0) / np.sqrt(self.T)
        )
        # The reference differs from plain IK mostly inside the null space, so the
        # optimum is far below the Theta = 0 cost but not zero.
        drift = np.sin(np.pi * t)[:, None] * rng.uniform(0.1, 0.3, self.n_joints)
        self.ref_mean = (
            self.q0 + drift @ self.projector + 0.02 * rng.standard_normal((self.T, self.n_joints))
        )
        self.pred_var = 0.1**2
        # Linear map theta -> q (T*d, O*d): q_t = q0_t + dt * P sum_{s<=t} Theta^T phi_s.
        cum_phi = self.dt * np.cumsum(self.phi, axis=0)  # (T, O)
        # d q_t[j] / d Theta[o, k] = cum_phi[t, o] * P[j, k]
        self._design = np.einsum("to,jk->tjok", cum_phi, self.projector).reshape(
            self.T * self.n_joints, self.n_basis * self.n_joints
        )

    @property
    def n_params(self) -> int:
        return self.n_basis * self.n_joints

    def trajectory(self, theta: ArrayLike) -> np.ndarray:
        """``q (T, d)`` for parameters ``theta (O*d,)``."""
        theta = as_float_array(theta, "theta", shape=(self.n_params,))
        return self.q0 + (self._design @ theta).reshape(self.T, self.n_joints)

    def __call__(self, theta: ArrayLike, seed: int = 0) -> float:
        q = self.trajectory(theta)
        # KL(N(m, S) || N(q, C)) with S = C = s^2 I reduces to the Mahalanobis term.
        return float(0.5 * np.sum((q - self.ref_mean) ** 2) / self.pred_var)

    def optimum(self) -> tuple[np.ndarray, float]:
        """The exact minimiser ``theta*`` (least squares) and its cost."""
        target = (self.ref_mean - self.q0).ravel()
        theta, *_ = np.linalg.lstsq(self._design, target, rcond=None)
        return theta, self(theta)
