"""Transformation system of a DMP (Eq. 11.3) with goal dynamics (Eq. 11.4).

Formulation
-----------
We follow Ijspeert et al. (2013), whose parameters the thesis says it uses:

    tau * dz/dt = alpha * (beta * (g - y) - z) + f + P,     tau * dy/dt = z,
    tau * dg/dt = alpha_g * (g_o - g).

Eq. (11.3) of the thesis writes ``tau * y_ddot = alpha (beta (g - y) - y_dot) + ...``,
which only scales time correctly if its ``y_dot`` is read as the scaled velocity
``z = tau * dy/dt``; we use that reading.  In normalised time ``u = t / tau`` every
``tau`` cancels:

    dy/du = z,   dz/du = alpha * (beta * (g - y) - z) + v,   v = f + P,

so one discretisation, in steps ``du = dt / tau``, serves every temporal scaling,
and real-time derivatives are ``dy/dt = z / tau`` and ``d2y/dt2 = (dz/du) / tau**2``.

Integration scheme
------------------
The homogeneous part is linear and time-invariant, so it is integrated
*exactly*: ``x_{k+1} = Phi x_k + Gamma w_k`` with ``x = (y, z)``,
``Phi = expm(A du)``, ``Gamma = int_0^du expm(A r) dr e_2``, where ``w_k`` is the
drive ``alpha * beta * g + f + P`` held constant over the step (zero-order hold).
Terms known in advance (goal, forcing) are sampled at the step midpoint, which
makes the scheme second-order accurate in ``du``; a state-dependent coupling term
is evaluated at the start of the step (first order).  Without coupling the
recursion is a second-order linear filter and runs inside
:func:`scipy.signal.lfilter`, vectorised over batch and degrees of freedom; with
a coupling term the same recursion runs step by step.  With ``f = P = 0`` and a
constant goal the samples equal the analytic solution up to rounding, for any
step size.

The drive is saturated at ``+-DRIVE_LIMIT`` (1e100): no physical setting comes
near it, and it keeps a stable linear system from overflowing float64 whatever
finite weights or coupling values it is fed.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike
from scipy import linalg

from spil._util.checks import check_positive

DRIVE_LIMIT = 1e100
"""Saturation of the drive ``alpha*beta*g + f + P`` (normalised-time units)."""


@lru_cache(maxsize=64)
def _transition(alpha: float, beta: float, du: float) -> tuple[np.ndarray, np.ndarray]:
    stiffness = alpha * beta
    disc = alpha * alpha - 4.0 * stiffness
    if disc >= 0.0:
        slowest = stiffness / (0.5 * (alpha + np.sqrt(disc)))  # |slow eigenvalue|, stable form
    else:
        slowest = 0.5 * alpha
    # Beyond ~700 time constants exp() underflows: the transition is then exactly
    # the steady state, and a huge step would only hurt expm's accuracy.
    du = min(du, 700.0 / slowest)
    aug = np.array([[0.0, 1.0, 0.0], [-stiffness, -alpha, 1.0], [0.0, 0.0, 0.0]]) * du
    e = linalg.expm(aug)
    phi = e[:2, :2].copy()
    gamma = e[:2, 2].copy()
    phi.setflags(write=False)
    gamma.setflags(write=False)
    return phi, gamma


def goal_trajectory(
    u: np.ndarray, goal: np.ndarray, goal_start: np.ndarray, alpha_g: float
) -> np.ndarray:
    """Closed-form solution of the goal dynamics, Eq. (11.4).

    ``g(u) = g_o + (g(0) - g_o) exp(-alpha_g u)``.

    Parameters
    ----------
    u : ndarray, shape (T,)
        Normalised times.
    goal, goal_start : ndarray, shape (B, D)
        Final goal ``g_o`` and initial goal ``g(0)``.

    Returns
    -------
    ndarray, shape (B, T, D)
    """
    decay = np.exp(-alpha_g * np.asarray(u))[None, :, None]
    return goal[:, None, :] + (goal_start - goal)[:, None, :] * decay


class SpringDamperSystem:
    """Critically damped (by default) spring-damper of Eq. (11.3) in normalised time.

    Parameters
    ----------
    alpha, beta : float
        Gains (> 0); ``beta = alpha / 4`` is critical damping.
    """

    def __init__(self, alpha: float = 25.0, beta: float = 25.0 / 4.0) -> None:
        self.alpha = check_positive(alpha, "alpha")
        self.beta = check_positive(beta, "beta")

    @property
    def stiffness(self) -> float:
        return self.alpha * self.beta

    def transition(self, du: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact one-step transition ``(Phi (2, 2), Gamma (2,))`` for step ``du``."""
        du = check_positive(du, "du")
        return _transition(self.alpha, self.beta, du)

    def acceleration(
        self, y: np.ndarray, z: np.ndarray, goal: np.ndarray, drive_extra: np.ndarray | float
    ) -> np.ndarray:
        """``dz/du = alpha (beta (g - y) - z) + f + P`` (normalised time), broadcasting."""
        return self.alpha * (self.beta * (goal - y) - z) + drive_extra

    def simulate(
        self, drive: np.ndarray, y0: np.ndarray, z0: np.ndarray, du: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Integrate with a drive known in advance.

        Parameters
        ----------
        drive : ndarray, shape (B, T, D)
            ``w_k = alpha*beta*g + f`` held over step ``k`` (the last entry is unused).
        y0, z0 : ndarray, shape (B, D)
            Initial position and scaled velocity.
        du : float
            Normalised time step.

        Returns
        -------
        y, z : ndarray, shape (B, T, D)
            Samples at ``u_k = k du``, ``k = 0..T-1``.
        """
        phi, gamma = self.transition(du)
        drive = np.clip(drive, -DRIVE_LIMIT, DRIVE_LIMIT)
        a = np.array([1.0, -(phi[0, 0] + phi[1, 1]), phi[0, 0] * phi[1, 1] - phi[0, 1] * phi[1, 0]])
        b_y = np.array([0.0, gamma[0], phi[0, 1] * gamma[1] - phi[1, 1] * gamma[0]])
        b_z = np.array([0.0, gamma[1], phi[1, 0] * gamma[0] - phi[0, 0] * gamma[1]])
        # Initial delay states of scipy's transposed direct form II (b[0] = 0):
        # out_0 = zi_0 and out_1 = b_1 w_0 - a_1 out_0 + zi_1 must equal C x_0, C x_1.
        next_y = phi[0, 0] * y0 + phi[0, 1] * z0
        next_z = phi[1, 0] * y0 + phi[1, 1] * z0
        zi_y = np.stack([y0, next_y + a[1] * y0], axis=1)
        zi_z = np.stack([z0, next_z + a[1] * z0], axis=1)
        from scipy import signal  # 1-2 s to import: only when a DMP is integrated

        y, _ = signal.lfilter(b_y, a, drive, axis=1, zi=zi_y)
        z, _ = signal.lfilter(b_z, a, drive, axis=1, zi=zi_z)
        return y, z

    def simulate_coupled(
        self,
        drive: ArrayLike,
        y0: ArrayLike,
        z0: ArrayLike,
        du: float,
        coupling: Callable[[int, np.ndarray, np.ndarray], np.ndarray],
    ) -> tuple[np.ndarray, np.ndarray]:
        """Integrate step by step, adding a state-dependent term to the drive.

        Same scheme as :meth:`simulate`; ``coupling(k, y_k, z_k)`` (arrays of shape
        ``(B, D)``) returns the extra drive for step ``k``, held over the step.
        """
        phi, gamma = self.transition(du)
        drive = np.clip(drive, -DRIVE_LIMIT, DRIVE_LIMIT)
        n_steps = drive.shape[1]
        out = np.empty((n_steps, 2) + drive.shape[::2])  # (T, 2, B, D): one slice per step
        x = np.stack([y0, z0]).astype(float).reshape(2, -1)
        gamma = gamma[:, None]
        shape = drive.shape[::2]
        for k in range(n_steps - 1):
            out[k] = x.reshape(2, *shape)
            # one saturation covers both terms: a finite coupling plus a drive <= 1e100
            # cannot overflow.  (minimum/maximum: np.clip costs several times more per call.)
            w = drive[:, k] + coupling(k, out[k, 0], out[k, 1])
            w = np.minimum(np.maximum(w, -DRIVE_LIMIT), DRIVE_LIMIT).reshape(1, -1)
            x = phi @ x + gamma * w
        out[n_steps - 1] = x.reshape(2, *shape)
        return out[:, 0].transpose(1, 0, 2), out[:, 1].transpose(1, 0, 2)

    def __repr__(self) -> str:
        return f"SpringDamperSystem(alpha={self.alpha!r}, beta={self.beta!r})"
