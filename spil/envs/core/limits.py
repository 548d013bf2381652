"""The joint-limit guard: a braking barrier on every torque sent to a torque-controlled arm.

Why a guard in the torque path
------------------------------
pybullet's URDF joint limits do not hold under ``TORQUE_CONTROL``: the solver's limit rows
stop the joint only after it crossed the limit and never push it back (measured on the
iiwa: a 5 N m push parks joint 5 at 0.053 rad beyond its limit, 300 N m at 0.31 rad;
``changeDynamics(jointLimitForce=...)`` changes nothing). The tanh action band alone is
not enough either: a tracking controller lags its target, and an arm driven into the
board or the ball is pushed back by contact forces the controller never asked for. So
every torque passes :meth:`JointLimitGuard.torques` at every physics tick, whatever the
action type.

The barrier (derivation)
------------------------
pybullet integrates a fixed-base multibody semi-implicitly,
``dq+ = dq + dt M(q)^-1 (tau - b(q, dq) + tau_contact)``, ``q+ = q + dt dq+``. Let
``s = u_g - q`` be the distance to the guard's upper edge ``u_g = upper - margin``
(symmetrically at the lower edge). The guard bounds the end-of-tick velocity,

``dq+ <= v_bar(s) = min(s / (2 dt), sqrt(2 a_b max(s, 0)))``   (``s >= 0``),
``dq+ <= s / (2 dt)``                                           (``s < 0``: back inside),

1. ``dq+ <= s / (2 dt)`` gives ``s+ = s - dt dq+ >= s / 2``: without unpredicted torques
   the distance to the edge at most halves per tick, so the edge is never crossed, and a
   joint found beyond it is driven back with half its excursion per tick.
2. ``sqrt(2 a_b s)`` is the braking curve of a constant deceleration ``a_b``: a joint
   that respects it can always stop before the edge with ``|ddq| <= a_b``, so the
   torque the guard needs stays ``~ M_jj a_b`` instead of an impulse at the edge.

The predicted ``dq+`` (contacts left out: they are unknown before the step) is computed
from the controller's torque; on the joints that would exceed their bound (the active
set ``A``) the torque is changed by ``delta_A`` solving ``(M^-1)_AA delta_A =
(v_bar_A - dq+_A) / dt``, which puts them exactly on their bound; joints pushed over
their own bound by the coupling join ``A`` and the solve is repeated (at most ``n``
times). The result is clipped to the URDF effort limits.

Contacts: a one-tick disturbance observer
-----------------------------------------
Contact forces act within the tick and are not in the prediction. An arm pressed into the
board by a joint action receives a persistent contact torque ``tau_c``; against it the
barrier alone settles *beyond* the edge, at ``s* = -2 dt^2 M^-1 tau_c`` (from
``s+ = s/2 - dt^2 M^-1 tau_c``), measured at up to 0.036 rad on the iiwa's wrist. The
guard therefore estimates what its last prediction missed,
``d = (dq - dq+_predicted) / dt`` (the unmodelled acceleration: contacts, pushes), and
adds it to the next prediction, ``dq+ = dq + dt (M^-1 (tau - b) + d)``: a persistent
contact is compensated after one tick, an impact passes the edge for one tick by at most
``dt^2`` times its acceleration jump. Measured over 40 held box-edge episodes of the
writing env: worst URDF margin 0.019 rad with the observer, -0.002 rad without.

What is guaranteed, and the margin
----------------------------------
Without contact and without saturation the guard edge is never crossed (1). With contacts
the excursion beyond the edge is the observer's one-tick lag; ``margin`` (default 0.03 rad,
30 % of the iiwa's tanh band of 0.105 rad, so that the barrier never acts while a
``joint_tanh`` servo keeps to its band) is that allowance, and the tests drive the arm into
the scene with box-edge, random and huge actions for 10^5 steps per env reading positions
straight from pybullet. When the torque the guard
needs is beyond the effort limits (an external push whose joint torque ``J^T F``
exceeds them, i.e. above about 150 N at the iiwa's elbow), the limit can be exceeded;
:attr:`JointLimitGuard.saturated` then says so, and the environments report it in
``info["joint_limit_guard_saturated"]`` with the true margin in
``info["joint_limit_margin"]``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import get_lapack_funcs

(_gesv,) = get_lapack_funcs(("gesv",), (np.zeros(1),))  # dgesv


class JointLimitGuard:
    """Braking barrier keeping joints inside ``[lower + margin, upper - margin]``.

    Parameters
    ----------
    lower, upper, effort : ndarray (n,)
        The URDF's position limits (rad) and torque limits (N m) (those of
        :class:`~spil.envs.core.robot.JointLimits`); the guarded torque is clipped to the
        torque limits.
    dt : float
        Physics time step (s).
    margin : float
        Distance kept from each URDF limit (rad).
    deceleration : float
        Braking deceleration ``a_b`` of the barrier (rad/s^2).

    Attributes
    ----------
    saturated : bool
        Whether the last call needed more torque than the effort limits allow (the
        guarantee does not hold at that tick).
    active : bool
        Whether the last call changed the torque.
    """

    def __init__(
        self,
        lower: np.ndarray,
        upper: np.ndarray,
        effort: np.ndarray,
        dt: float,
        margin: float = 0.03,
        deceleration: float = 20.0,
    ) -> None:
        lower = np.asarray(lower, dtype=float)
        upper = np.asarray(upper, dtype=float)
        if not (0.0 <= margin < 0.5 * float(np.min(upper - lower))):
            raise ValueError(
                f"margin must lie in [0, half the smallest joint range "
                f"{0.5 * float(np.min(upper - lower)):.4g}) rad, got {margin!r}"
            )
        if not (np.isfinite(deceleration) and deceleration > 0):
            raise ValueError(f"deceleration must be a positive number, got {deceleration!r}")
        self.lower = lower + margin
        self.upper = upper - margin
        self.effort = np.asarray(effort, dtype=float)
        self.dt = float(dt)
        self.margin = float(margin)
        self.deceleration = float(deceleration)
        n = lower.shape[0]
        self.n = n
        # Flat parameters and state shared with the compiled tick (spil.envs.core.backend):
        # params [dt, deceleration, observer, lower (n), upper (n), effort (n)],
        # state [has_predicted, active, saturated, predicted (n), disturbance (n),
        # v_free (n), torque (n)].
        self.params = np.concatenate(
            ([self.dt, self.deceleration, 1.0], self.lower, self.upper, self.effort)
        )
        self.state = np.zeros(3 + 4 * n)
        self.reset()

    # Views into ``state`` taken at each access (a copy of the guard keeps them one array).
    @property
    def _predicted(self) -> np.ndarray:
        return self.state[3 : 3 + self.n]

    @property
    def _disturbance(self) -> np.ndarray:
        return self.state[3 + self.n : 3 + 2 * self.n]

    @property
    def v_free(self) -> np.ndarray:
        """The end-of-tick velocity (n,) the last call predicted before braking."""
        return self.state[3 + 2 * self.n : 3 + 3 * self.n]

    @property
    def torque(self) -> np.ndarray:
        """The torque (n,) the last compiled tick left to send."""
        return self.state[3 + 3 * self.n :]

    @property
    def observer(self) -> bool:
        """Whether the one-tick disturbance observer is on (default ``True``)."""
        return bool(self.params[2])

    @observer.setter
    def observer(self, value: bool) -> None:
        self.params[2] = 1.0 if value else 0.0

    @property
    def saturated(self) -> bool:
        return bool(self.state[2])

    @property
    def active(self) -> bool:
        return bool(self.state[1])

    def reset(self) -> None:
        """Forget the disturbance estimate (at the start of an episode)."""
        self.state[:] = 0.0

    def velocity_bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(v_min, v_max)`` (n,) allowed for the end-of-tick velocity at positions ``q``."""
        return -self._bound(q - self.lower), self._bound(self.upper - q)

    def _bound(self, s: np.ndarray) -> np.ndarray:
        linear = s / (2.0 * self.dt)
        braking = np.sqrt(2.0 * self.deceleration * np.maximum(s, 0.0))
        return np.where(s >= 0.0, np.minimum(linear, braking), linear)

    def torques(
        self,
        tau: np.ndarray,
        q: np.ndarray,
        dq: np.ndarray,
        mass_matrix: np.ndarray,
        bias: np.ndarray,
    ) -> np.ndarray:
        """The torque ``(n,)`` to send instead of ``tau``: barrier applied, effort-clipped.

        Parameters
        ----------
        tau : ndarray (n,)
            The controller's torque.
        q, dq : ndarray (n,)
            Joint positions and velocities now.
        mass_matrix : ndarray (n, n)
            ``M(q)``.
        bias : ndarray (n,)
            ``b(q, dq)`` (gravity and Coriolis).
        """
        tau = np.array(tau, dtype=float)
        dt = self.dt
        _, _, acc, info = _gesv(mass_matrix, tau - bias)
        if info != 0:
            raise FloatingPointError("the mass matrix is singular (NaN state?)")
        if self.observer and self.state[0]:
            # What the last tick's model missed (contacts, pushes), per unit time: assumed
            # to persist for one more tick.
            self._disturbance[:] = (dq - self._predicted) / dt
        v_free = dq + dt * (acc + self._disturbance)
        # Fast path: every joint is farther from its edges than its speed needs.
        s = min(float((self.upper - q).min()), float((q - self.lower).min()))
        speed = float(np.abs(v_free).max())
        if s > 0.0 and min(0.5 * s / dt, math.sqrt(2.0 * self.deceleration * s)) >= speed:
            self.state[1] = 0.0
            return self._finish(tau, dq, mass_matrix, bias, acc)
        # the brake, then effort clip and observer update (the compiled twin:
        # _tick_kernels._brake)
        tau = self._brake(tau, q, v_free, mass_matrix)
        return self._finish(tau, dq, mass_matrix, bias, None)

    def _finish(self, tau, dq, mass_matrix, bias, acc) -> np.ndarray:
        saturated = bool(np.any(np.abs(tau) > self.effort))
        self.state[2] = 1.0 if saturated else 0.0
        if saturated:
            tau = np.clip(tau, -self.effort, self.effort)
        if self.observer:
            if acc is None or self.active or saturated:
                acc = _gesv(mass_matrix, tau - bias)[2]
            self._predicted[:] = dq + self.dt * acc
            self.state[0] = 1.0
        return tau

    def _brake(
        self, tau: np.ndarray, q: np.ndarray, v_free: np.ndarray, mass_matrix: np.ndarray
    ) -> np.ndarray:
        """Put the joints that would beat their bound on it (the active-set solve)."""
        v_min, v_max = self.velocity_bounds(q)
        active = (v_free > v_max) | (v_free < v_min)
        self.state[1] = 1.0 if active.any() else 0.0
        if not self.active:
            return tau
        m_inv = np.linalg.inv(mass_matrix)
        dt = self.dt
        target = np.clip(v_free, v_min, v_max)
        for _ in range(tau.shape[0]):
            idx = np.flatnonzero(active)
            delta = np.linalg.solve(m_inv[np.ix_(idx, idx)], (target[idx] - v_free[idx]) / dt)
            v = v_free + dt * (m_inv[:, idx] @ delta)
            more = ((v > v_max + 1e-12) | (v < v_min - 1e-12)) & ~active
            if not more.any():
                break
            target[more] = np.clip(v[more], v_min[more], v_max[more])
            active |= more
        tau = tau.copy()
        tau[idx] += delta
        return tau
