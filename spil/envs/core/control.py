"""Torque controllers for the arm: the passive DS controller (eqs. 9.1-9.2) and a joint PD.

Translational part (Kronander and Billard, 2015; thesis eqs. 9.1-9.2)::

    xi_dot_d = v_ff + h (xi_d - xi) + v_extra                     (9.2, with feed-forward)
    F_c      = D(xi_dot_d) (xi_dot_d - xi_dot)                     (9.1)
    D        = d_2 I + (d_1 - d_2) s e_1 e_1^T,   e_1 = xi_dot_d / |xi_dot_d|

``D`` is the state-varying damping matrix whose first eigenvector is the desired
velocity. Eq. (9.2) alone (``xi_dot_d = h (xi_d - xi)``) lags a moving target by
``|v| / h``; the prior's own velocity ``v_ff`` is therefore fed forward, which keeps
the tracking error of a time-indexed path at the millimetre level without
raising ``h``. ``s = min(1, |xi_dot_d| / v_eps)`` blends to isotropic damping when
the desired velocity vanishes, where ``e_1`` is undefined.

Rotational part: a reference orientation ``q_r`` is moved towards the target
``q_t`` by spherical linear interpolation at each control tick,
``q_r <- slerp(q_r, q_t, w)``, and a PD law gives the moment
``M = K_o log(q_r q^-1) - D_o omega``. The slerp formula printed in the thesis
uses ``Omega = q_0^T q_1``; the angle is ``Omega = arccos(q_0^T q_1)``, which is
what is implemented.

Joint torques: ``tau = J_v^T F_c + J_w^T M + b(q, q_dot) + N^T tau_0``, with the
bias ``b`` (gravity, Coriolis) from inverse dynamics and ``tau_0`` a damped
posture torque in the null space of the damped pseudo-inverse of ``J``
(``N = I - J^+ J``), which keeps the redundant elbow from drifting.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg import get_lapack_funcs

# LAPACK directly (numpy's solve wrapper costs ~5x the 6x6/7x7 solves themselves): the
# float64 routines dgesv and dposv
_gesv, _posv = get_lapack_funcs(("gesv", "posv"), (np.zeros(1),))

#: A quaternion ``(x, y, z, w)`` or a 3-vector: any sequence of floats, or an array.
Vector = Sequence[float] | np.ndarray

_EYE3 = np.eye(3)


@dataclass(frozen=True)
class PassiveDSGains:
    """Gains of the Cartesian passive DS controller and the orientation PD.

    Attributes
    ----------
    d1 : float
        Damping along the desired velocity (N s/m).
    d2 : float
        Damping orthogonal to it (N s/m).
    h : float
        Position feedback gain of eq. (9.2) (1/s); ``d1 * h`` is the effective stiffness.
    v_eps : float
        Desired speed below which the damping becomes isotropic (m/s).
    k_rot, d_rot : float
        Orientation stiffness (N m/rad) and damping (N m s/rad).
    slerp_rate : float
        Rate of the slerp reference towards the target orientation (1/s):
        ``w = 1 - exp(-slerp_rate * dt)`` per tick.
    k_null, d_null : float
        Null-space posture stiffness (N m/rad) and damping (N m s/rad).
    """

    d1: float = 300.0
    d2: float = 200.0
    h: float = 25.0
    v_eps: float = 1e-3
    k_rot: float = 100.0
    d_rot: float = 5.0
    slerp_rate: float = 10.0
    k_null: float = 20.0
    d_null: float = 8.0


def damping_matrix(desired_velocity: np.ndarray, gains: PassiveDSGains) -> np.ndarray:
    """State-varying damping ``D (3, 3)`` with first eigenvector along the desired velocity."""
    speed = math.sqrt(float(desired_velocity @ desired_velocity))
    if speed <= 0.0 or gains.d1 == gains.d2:
        return gains.d2 * _EYE3
    s = min(1.0, speed / gains.v_eps)
    v = desired_velocity[:, None]
    return gains.d2 * _EYE3 + ((gains.d1 - gains.d2) * s / (speed * speed)) * (v @ v.T)


def quat_multiply(a: Vector, b: Vector) -> np.ndarray:
    """Hamilton product of quaternions ``(x, y, z, w)``."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


def quat_conjugate(q: Vector) -> np.ndarray:
    return np.array([-q[0], -q[1], -q[2], q[3]])


def quat_log(q: Vector) -> np.ndarray:
    """Rotation vector ``(3,)`` of a unit quaternion (shortest way)."""
    x, y, z, w = (float(c) for c in q)
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    n = math.sqrt(x * x + y * y + z * z)
    scale = 2.0 if n < 1e-12 else 2.0 * math.atan2(n, w) / n
    return np.array([scale * x, scale * y, scale * z])


def rotation_error(q_ref: Vector, q: Vector) -> np.ndarray:
    """``log(q_ref q^-1)`` (3,), the world-frame rotation vector from ``q`` to ``q_ref``."""
    ax, ay, az, aw = (float(c) for c in q_ref)
    bx, by, bz, bw = -float(q[0]), -float(q[1]), -float(q[2]), float(q[3])
    return quat_log(
        (
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        )
    )


def slerp(q0: Vector, q1: Vector, w: float) -> np.ndarray:
    """Spherical linear interpolation ``q0 -> q1`` at ``w in [0, 1]`` (shortest arc)."""
    a = [float(c) for c in q0]
    b = [float(c) for c in q1]
    dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]
    if dot < 0.0:
        b = [-c for c in b]
        dot = -dot
    if dot > 0.9995:  # nearly parallel: normalised lerp is exact to ~1e-7
        q = [ai + w * (bi - ai) for ai, bi in zip(a, b)]
    else:
        omega = math.acos(dot)
        s = math.sin(omega)
        c0, c1 = math.sin((1.0 - w) * omega) / s, math.sin(w * omega) / s
        q = [c0 * ai + c1 * bi for ai, bi in zip(a, b)]
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return np.array([c / n for c in q])


def frame_quaternion(z_axis: Vector, x_hint: Vector) -> np.ndarray:
    """Quaternion ``(x, y, z, w)`` of the frame with z along ``z_axis``, x closest to ``x_hint``."""
    return frame_quaternion_floats(*_floats3(z_axis), *_floats3(x_hint))


def frame_quaternion_floats(
    zx: float, zy: float, zz: float, hx: float, hy: float, hz: float
) -> np.ndarray:
    """:func:`frame_quaternion` of ``z_axis = (zx, zy, zz)`` and ``x_hint = (hx, hy, hz)``
    given as Python floats (the per-tick call of a task's contact geometry)."""
    n = math.sqrt(zx * zx + zy * zy + zz * zz)
    zx, zy, zz = zx / n, zy / n, zz / n
    xx = xy = xz = nx = 0.0
    for _ in range(2):
        d = hx * zx + hy * zy + hz * zz
        xx, xy, xz = hx - d * zx, hy - d * zy, hz - d * zz
        nx = math.sqrt(xx * xx + xy * xy + xz * xz)
        if nx > 1e-9:
            break
        hx, hy, hz = (1.0, 0.0, 0.0) if abs(zx) < 0.9 else (0.0, 1.0, 0.0)
    xx, xy, xz = xx / nx, xy / nx, xz / nx
    yx, yy, yz = zy * xz - zz * xy, zz * xx - zx * xz, zx * xy - zy * xx
    return _shepperd(xx, yx, zx, xy, yy, zy, xz, yz, zz)


def matrix_quaternion(r: Sequence[Vector] | np.ndarray) -> np.ndarray:
    """Unit quaternion ``(x, y, z, w)`` of a rotation matrix (Shepperd's method)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = (_floats3(row) for row in r)
    return _shepperd(r00, r01, r02, r10, r11, r12, r20, r21, r22)


def _shepperd(r00, r01, r02, r10, r11, r12, r20, r21, r22) -> np.ndarray:
    """:func:`matrix_quaternion` of the entries (floats), row by row."""
    tr = r00 + r11 + r22
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = ((r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s, 0.25 * s)
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        q = (0.25 * s, (r01 + r10) / s, (r02 + r20) / s, (r21 - r12) / s)
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        q = ((r01 + r10) / s, 0.25 * s, (r12 + r21) / s, (r02 - r20) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        q = ((r02 + r20) / s, (r12 + r21) / s, 0.25 * s, (r10 - r01) / s)
    q0, q1, q2, q3 = q
    n = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    return np.array((q0 / n, q1 / n, q2 / n, q3 / n))


def _floats3(v: Vector) -> tuple[float, float, float]:
    """The three entries of ``v`` as Python floats."""
    if isinstance(v, np.ndarray):
        x, y, z = v.tolist()
        return float(x), float(y), float(z)
    x, y, z = v
    return float(x), float(y), float(z)


class PassiveDSController:
    """Cartesian passive DS control with slerp-PD orientation and null-space posture.

    Parameters
    ----------
    gains : PassiveDSGains
    posture : ndarray (n,)
        Null-space rest posture (rad).
    dt : float
        Control period (s), used by the slerp reference.
    """

    def __init__(self, gains: PassiveDSGains, posture: np.ndarray, dt: float) -> None:
        self.gains = gains
        posture = np.asarray(posture, dtype=float)
        self.dt = float(dt)
        self.slerp_w = float(1.0 - np.exp(-gains.slerp_rate * dt))
        self._eye = np.eye(posture.shape[0])
        # Block-diagonal velocity gain [D(xi_dot_d), d_rot I]; D is refreshed each tick.
        self._gain = np.zeros((6, 6))
        self._gain[3:, 3:] = gains.d_rot * np.eye(3)
        # Flat parameters and state shared with the compiled tick (spil.envs.core.backend):
        # [d1, d2, h, v_eps, k_rot, d_rot, k_null, d_null, slerp_w, dt, posture (n)] and
        # the slerp reference (4).
        g = gains
        scalars = [g.d1, g.d2, g.h, g.v_eps, g.k_rot, g.d_rot, g.k_null, g.d_null]
        self.params = np.concatenate((scalars, [self.slerp_w, self.dt], posture))
        self.state = np.zeros(4)
        self._has_reference = False

    @property
    def posture(self) -> np.ndarray:
        """Null-space rest posture (n,) (rad)."""
        return self.params[10:]

    @posture.setter
    def posture(self, value: np.ndarray) -> None:
        self.params[10:] = value

    @property
    def reference_orientation(self) -> np.ndarray | None:
        """The slerp reference quaternion (4,), ``None`` before the first tick or reset."""
        return self.state if self._has_reference else None

    @reference_orientation.setter
    def reference_orientation(self, value: np.ndarray) -> None:
        self.state[:] = value
        self._has_reference = True

    def reset(self, orientation: np.ndarray, posture: np.ndarray | None = None) -> None:
        """Start the slerp reference at the tool orientation ``(4,)``; optionally a new posture.

        Environments pass the episode's initial configuration as the null-space
        posture, so that the redundant elbow stays where the episode started.
        """
        self.reference_orientation = np.asarray(orientation, dtype=float)
        if posture is not None:
            self.posture = np.asarray(posture, dtype=float)

    def desired_velocity(
        self, x: np.ndarray, x_d: np.ndarray, v_ff: np.ndarray, v_extra: np.ndarray
    ) -> np.ndarray:
        """Eq. (9.2) with feed-forward: ``v_ff + h (x_d - x) + v_extra`` (3,)."""
        return v_ff + self.gains.h * (x_d - x) + v_extra

    def torques(
        self,
        q: np.ndarray,
        dq: np.ndarray,
        jacobian: np.ndarray,
        mass_matrix: np.ndarray,
        bias: np.ndarray,
        desired_velocity: np.ndarray,
        orientation: np.ndarray,
        target_orientation: np.ndarray,
    ) -> np.ndarray:
        """Joint torques ``(n,)`` for one control tick of length ``dt``.

        Parameters
        ----------
        q, dq : ndarray (n,)
            Joint positions and velocities.
        jacobian : ndarray (6, n)
            Tool Jacobian (linear rows, then angular).
        mass_matrix : ndarray (n, n)
            Joint-space inertia ``M(q)``.
        bias : ndarray (n,)
            Gravity and Coriolis torques ``b(q, dq)``.
        desired_velocity : ndarray (3,)
            ``xi_dot_d`` of eq. (9.2).
        orientation, target_orientation : ndarray (4,)
            Current and target tool quaternions ``(x, y, z, w)``.

        Notes
        -----
        The control law is ``tau = tau_0 - B dq + b`` with every velocity-proportional
        term collected in ``B = J_v^T D J_v + d_rot J_w^T J_w + d_null N^T``. Applied
        explicitly at 240 Hz, ``B`` destabilises the light wrist directions (the
        discrete limit ``d dt / m_eff < 2`` fails for effective masses below ~0.3 kg),
        so the damping is evaluated at the end-of-tick velocity (backward Euler,
        matching pybullet's semi-implicit integrator):
        ``dq+ = (M + dt B)^-1 (M dq + dt tau_0)``, ``tau = tau_0 - B dq+ + b``. It is
        the same continuous-time controller, discretised so that it stays dissipative.
        """
        g = self.gains
        if self.reference_orientation is None:
            self.reference_orientation = orientation
        self.reference_orientation = slerp(self.state, target_orientation, self.slerp_w)
        err = rotation_error(self.state, orientation)
        gain = self._gain
        gain[:3, :3] = damping_matrix(desired_velocity, g)
        wrench = np.concatenate((gain[:3, :3] @ desired_velocity, g.k_rot * err))
        jt = jacobian.T
        # Null-space projector N^T = I - J^T J^+T with J^+ = J^T (J J^T + l^2 I)^-1.
        jjt = jacobian @ jt
        jjt.flat[::7] += 1e-4
        jpinv_t, info = _posv(jjt, jacobian)[1:]
        if info != 0:
            raise FloatingPointError("J J^T + 1e-4 I is not positive definite (NaN state?)")
        null_t = self._eye - jt @ jpinv_t
        tau0 = jt @ wrench - g.k_null * (null_t @ (q - self.posture))
        b_mat = jt @ gain @ jacobian + g.d_null * null_t
        _, _, dq_next, info = _gesv(
            mass_matrix + self.dt * b_mat, mass_matrix @ dq + self.dt * tau0
        )
        if info != 0:
            raise FloatingPointError("M + dt B is singular (NaN state?)")
        return tau0 - b_mat @ dq_next + bias


class JointServoController:
    """Joint-space cascade: a position loop that can never command a way out of a band.

    ``v_cmd = clip(k_v (q_t - q) + q_dot_ff, k_v (lower - q), k_v (upper - q))``, also
    clipped to ``+-v_max``, then a computed-torque velocity servo
    ``tau = M(q) k_d (v_cmd - q_dot) + b(q, q_dot)``.

    The band clip makes the commanded velocity towards a band edge shrink linearly to
    zero at the edge, whatever the target or feed-forward: the position loop alone is
    a first-order system that cannot cross the edge. The velocity servo's lag
    ``1 / k_d`` bounds the excursion past it by about ``v_max / k_d`` (0.025 rad with
    the defaults), smaller than the band's distance to the URDF limits chosen by the
    tanh action map. ``k_d / k_v = 4`` makes the cascade critically damped.

    Parameters
    ----------
    lower, upper : ndarray (n,)
        Band the joints must stay in (rad).
    kv : float
        Position-loop gain (1/s).
    kd : float
        Velocity-servo gain (1/s).
    v_max : float
        Joint speed limit of the command (rad/s).
    """

    def __init__(
        self,
        lower: np.ndarray,
        upper: np.ndarray,
        kv: float = 10.0,
        kd: float = 40.0,
        v_max: float = 1.0,
    ) -> None:
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.kv = float(kv)
        self.kd = float(kd)
        self.v_max = float(v_max)
        # [kv, kd, v_max, lower (n), upper (n)] for the compiled tick (spil.envs.core.backend)
        self.params = np.concatenate(([self.kv, self.kd, self.v_max], self.lower, self.upper))

    def torques(
        self,
        q: np.ndarray,
        dq: np.ndarray,
        q_target: np.ndarray,
        dq_ff: np.ndarray,
        mass_matrix: np.ndarray,
        bias: np.ndarray,
    ) -> np.ndarray:
        """Joint torques ``(n,)``; ``dq_ff`` is the reference velocity fed forward."""
        kv = self.kv
        v_cmd = np.clip(kv * (q_target - q) + dq_ff, kv * (self.lower - q), kv * (self.upper - q))
        v_cmd = np.clip(v_cmd, -self.v_max, self.v_max)
        return mass_matrix @ (self.kd * (v_cmd - dq)) + bias
