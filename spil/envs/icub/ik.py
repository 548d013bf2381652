"""Jacobian inverse kinematics with a null-space term (eq. 10.3) and covariance propagation
(eq. 10.4), in joint space or in tanh space (chapter 11).

Closed loop. Eq. (10.3) integrates ``J^+ (x_t - x_{t-1})``, which lets first-order errors
accumulate. Here the range-space term is ``J^+ (x*_t - x(q_{t-1}))``, the error to the
target measured by forward kinematics, and a few Newton corrections
``q <- q + J^+ (x*_t - x(q))`` follow each step until the hand is within ``tol`` of the
target; the null-space motion of a step is therefore never paid for in tracking error.

Null-space band. The corrections need every joint: a joint at its tanh cap
(``sech^2 3 ~ 0.01``) or at its limit has lost its Jacobian column. Held +-1 null-space
commands drove joints there and the hand then lost its path (measured: 670 mm of hand
error for 3 of the 128 sign patterns at the default 0.25 rad/s, 270-770 mm at 0.5-1). The
null-space part ``n = (I - J^+ J) v`` of a step is therefore scaled by the largest
``alpha in [0, 1]`` that keeps every joint inside ``|xi| <= null_band`` (default 2,
``sech^2 2 ~ 0.07``) after the step's range-space part; a scalar keeps ``alpha n`` in the
null space, and the task's own motion may still use the whole range up to ``xi_clip``.

Tanh space. With ``q = q_e tanh(xi) + q_o`` the same step is taken on ``xi`` with the
Jacobian ``J_xi = J diag(q_e sech^2 xi)``; whatever the null-space command, ``q`` stays
inside the joint limits (:class:`spil.imitation.dmp.tanh_space.TanhJointMap` caps ``|tanh|`` at
``1 - margin``). Near a limit ``sech^2 xi -> 0`` and that joint stops contributing, which is
the intended behaviour.

Covariance (eq. 10.4 and the regularisation this module adds). ``J^+ Sigma J^+T`` has rank
3 for a 7-joint arm, so ``KL(GMM || N(mu^C, Sigma^C))`` of eq. (10.7) is infinite as
written. The propagated Gaussian is completed with an isotropic null-space part::

    Sigma^C = J^+ Sigma_x J^+T + sigma_n^2 (I - J^+ J).

It is the covariance of ``q = J^+ x + (I - J^+ J) z`` with ``x ~ N(., Sigma_x)`` and an
uninformative ``z ~ N(0, sigma_n^2 I)`` on the redundant directions: the Cartesian task says
nothing about the null space, and ``sigma_n`` states how far from the IK solution a
demonstrated posture is still plausible. The two parts live on orthogonal subspaces, so

* ``J Sigma^C J^T = Sigma_x`` exactly: the Cartesian uncertainty is untouched;
* ``Sigma^C^{-1} = J^T Sigma_x^{-1} J + sigma_n^{-2} (I - J^+ J)`` and
  ``log |Sigma^C| = log |Sigma_x| - log |J J^T| + (d - 3) log sigma_n^2`` in closed form.

Both identities are tested. ``J^+ = J^T (J J^T)^{-1}`` needs ``J`` of full row rank; the hand
never reaches a singular configuration along the sequencing paths (tested through the
conditioning of ``J J^T``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import check_choice, check_positive
from spil.imitation.dmp.tanh_space import TanhJointMap

if TYPE_CHECKING:
    from spil.envs.icub.kinematics import SerialChainKinematics

__all__ = ["NullSpaceIK", "inverse3", "null_space_covariance", "null_space_precision"]


_DAMPING = 1e-6  # m^2 / rad^2: lambda = 1 mm/rad, far below sigma_min(J) ~ 0.05 m/rad


def _pinv_rows(jac: np.ndarray) -> np.ndarray:
    """``J^+ = J^T (J J^T)^{-1}`` for full-row-rank ``J`` (..., m, d) via a solve, not ``inv``."""
    gram = jac @ np.swapaxes(jac, -1, -2)
    return np.swapaxes(np.linalg.solve(gram, jac), -1, -2)


def inverse3(gram: np.ndarray) -> tuple[np.ndarray, float]:
    """Inverse and determinant of one SPD 3 x 3 matrix by the adjugate.

    The hand-position Gram matrices ``J J^T`` are 3 x 3 and well conditioned along the
    sequencing paths; in the per-step loop ``numpy.linalg.solve``'s dispatch costs more than
    the arithmetic, so the closed form is used there. Tested against ``numpy.linalg.inv``.

    Raises
    ------
    FloatingPointError
        If the determinant is not positive (a singular or indefinite ``gram``, e.g. ``J J^T``
        of a rank-deficient Jacobian): the matrix is not SPD and nothing is divided by it.
    """
    (a, b, c), (d, e, f), (g, h, i) = gram.tolist()
    co_a, co_b, co_c = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * co_a + b * co_b + c * co_c
    if not det > 0:  # also catches NaN
        raise FloatingPointError(f"gram must be SPD, its determinant is {det!r}")
    adj = [
        [co_a, c * h - b * i, b * f - c * e],
        [co_b, a * i - c * g, c * d - a * f],
        [co_c, b * g - a * h, a * e - b * d],
    ]
    return np.array(adj) / det, det


def _damped_pinv(jac: np.ndarray) -> np.ndarray:
    """Damped least-squares inverse ``J^T (J J^T + lambda^2 I)^{-1}`` of one ``J`` (3, d).

    Used for the IK steps only: in tanh space a joint at its cap has a zero column, and
    several capped joints can make ``J_xi`` rank deficient; the damping keeps the step
    bounded there, and elsewhere it changes the step by ``~ lambda^2 / sigma_min^2 < 1e-3``
    relative, which the Newton corrections absorb.
    """
    gram = jac @ jac.T
    gram.flat[:: gram.shape[0] + 1] += _DAMPING
    if gram.shape == (3, 3):
        return (inverse3(gram)[0] @ jac).T
    return np.linalg.solve(gram, jac).T


def null_space_covariance(
    jac: np.ndarray, cartesian_covariance: np.ndarray, null_std: float
) -> np.ndarray:
    """``Sigma^C = J^+ Sigma_x J^+T + sigma_n^2 (I - J^+ J)`` (eq. 10.4, regularised).

    Parameters
    ----------
    jac : ndarray, shape (..., m, d)
        Hand Jacobians (``m < d``, full row rank).
    cartesian_covariance : ndarray, shape (..., m, m)
    null_std : float
        ``sigma_n`` (rad).

    Returns
    -------
    ndarray, shape (..., d, d)
        SPD.
    """
    null_std = check_positive(null_std, "null_std")
    pinv = _pinv_rows(jac)
    d = jac.shape[-1]
    proj = pinv @ jac
    cov = pinv @ cartesian_covariance @ np.swapaxes(pinv, -1, -2) + null_std**2 * (np.eye(d) - proj)
    return 0.5 * (cov + np.swapaxes(cov, -1, -2))


def null_space_precision(
    jac: np.ndarray, cartesian_precision: np.ndarray, cartesian_logdet: np.ndarray, null_std: float
) -> tuple[np.ndarray, np.ndarray]:
    """Inverse and log-determinant of :func:`null_space_covariance` in closed form.

    Parameters
    ----------
    jac : ndarray, shape (..., m, d)
    cartesian_precision : ndarray, shape (..., m, m)
        ``Sigma_x^{-1}``.
    cartesian_logdet : ndarray, shape (...)
        ``log |Sigma_x|``.
    null_std : float

    Returns
    -------
    precision : ndarray, shape (..., d, d)
    logdet : ndarray, shape (...)
    """
    m, d = jac.shape[-2:]
    jt = np.swapaxes(jac, -1, -2)
    gram = jac @ jt
    proj = jt @ np.linalg.solve(gram, jac)
    var = null_std**2
    precision = jt @ cartesian_precision @ jac + (np.eye(d) - proj) / var
    logdet = cartesian_logdet - np.linalg.slogdet(gram)[1] + (d - m) * np.log(var)
    return 0.5 * (precision + np.swapaxes(precision, -1, -2)), logdet


class NullSpaceIK:
    """Closed-loop resolved-rate IK with a null-space velocity (eq. 10.3).

    Parameters
    ----------
    kinematics : SerialChainKinematics
        Hand position and Jacobian ``forward(q) -> (x (3,), J (3, d))``.
    joint_space : {"plain", "tanh"}
        Integrate ``q`` directly (clipped to the limits) or ``xi`` with ``q = q_e tanh xi + q_o``.
    tol : float
        Cartesian error (m) below which no Newton correction is made.
    max_corrections : int
        Newton corrections per step at most.
    margin : float
        Tanh-space margin (fraction of the half range kept free at each limit).
    xi_clip : float
        Bound on ``|xi|`` in tanh space (default 3: ``q`` stays at least
        ``q_e (1 - tanh 3) ~ 0.5 %`` of the half range away from each limit).
    null_band : float
        The null-space motion never carries a joint beyond ``|xi| = null_band`` (tanh space;
        in plain space the same fraction ``tanh(null_band)`` of the half range), see the
        module docstring.
    """

    def __init__(
        self,
        kinematics: SerialChainKinematics,
        joint_space: str = "tanh",
        *,
        tol: float = 1e-4,
        max_corrections: int = 8,
        margin: float = 1e-4,
        xi_clip: float = 3.0,
        null_band: float = 2.0,
    ) -> None:
        self.kinematics = kinematics
        self.joint_space = check_choice(joint_space, "joint_space", ("plain", "tanh"))
        self.tol = check_positive(tol, "tol")
        self.max_corrections = int(max_corrections)
        self.lower = kinematics.lower.copy()
        self.upper = kinematics.upper.copy()
        self.tanh_map = TanhJointMap(self.lower, self.upper, margin=margin)
        self.xi_clip = min(float(xi_clip), self.tanh_map.xi_max)
        self._tanh = self.joint_space == "tanh"
        self._q_e, self._q_o = self.tanh_map.q_e, self.tanh_map.q_o
        self.null_band = check_positive(null_band, "null_band")
        if self._tanh:
            self._soft_lo = np.full(self.lower.shape, -min(self.null_band, self.xi_clip))
            self._soft_hi = -self._soft_lo
        else:
            half = 0.5 * (self.upper - self.lower)
            frac = float(np.tanh(min(self.null_band, self.xi_clip)))
            self._soft_lo = self._q_o - frac * half
            self._soft_hi = self._q_o + frac * half

    # internal coordinates z: q itself ("plain") or xi ("tanh")
    def to_internal(self, q: np.ndarray) -> np.ndarray:
        """``xi = arctanh((q - q_o) / q_e)`` (clipped to ``xi_clip``) or ``q`` clipped."""
        if self._tanh:
            return np.clip(self.tanh_map.to_tanh(q), -self.xi_clip, self.xi_clip)
        return np.clip(q, self.lower, self.upper)

    def to_joint(self, z: np.ndarray) -> np.ndarray:
        """Joint positions of internal coordinates (eq. 11.1 in tanh space)."""
        if self._tanh:
            # _update keeps |z| <= xi_clip <= xi_max, so the TanhJointMap cap is not needed.
            return self._q_o + self._q_e * np.tanh(z)
        return z

    def _internal_jacobian(self, q: np.ndarray, jac: np.ndarray) -> np.ndarray:
        if self._tanh:
            # dq/dxi = q_e sech^2 xi = q_e (1 - tanh^2 xi) = q_e - (q - q_o)^2 / q_e
            return jac * (self._q_e - (q - self._q_o) ** 2 / self._q_e)
        return jac

    def _update(self, z: np.ndarray, dz: np.ndarray) -> np.ndarray:
        z = z + dz
        if self._tanh:
            # |xi| <= xi_clip keeps sech^2 xi >= 4 e^{-2 xi_clip}: a joint pushed to its limit
            # by the null-space command still has a (small) Jacobian column, so the Cartesian
            # term can pull it back instead of losing a degree of freedom for good.
            return np.minimum(np.maximum(z, -self.xi_clip), self.xi_clip)
        return np.minimum(np.maximum(z, self.lower), self.upper)

    def null_scale(self, p: np.ndarray, n: np.ndarray) -> np.ndarray:
        """Largest ``alpha in [0, 1]`` keeping ``p + alpha n`` inside the soft band.

        Joints already outside the band only block a null-space motion that pushes them
        farther out; a scalar ``alpha`` keeps ``alpha n`` in the null space. Batched over
        leading axes: ``p, n (..., d) -> alpha (...)``.
        """
        p, n = np.asarray(p, dtype=float), np.asarray(n, dtype=float)
        room = np.where(n > 0.0, self._soft_hi - p, self._soft_lo - p)
        moving = n != 0.0
        ratios = np.where(moving, room / np.where(moving, n, 1.0), np.inf)
        return np.clip(ratios.min(axis=-1), 0.0, 1.0)

    def step(
        self,
        z: np.ndarray,
        x: np.ndarray,
        jac: np.ndarray,
        target: np.ndarray,
        null_velocity: np.ndarray,
        dt: float,
        q: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
        """One control step.

        Parameters
        ----------
        z : ndarray, shape (d,)
            Internal coordinates before the step.
        x, jac : ndarray, shapes (3,), (3, d)
            Hand position and Jacobian at ``to_joint(z)``.
        target : ndarray, shape (3,)
            Hand target ``x*_t``.
        null_velocity : ndarray, shape (d,)
            ``N_t`` in internal coordinates per second.
        dt : float
        q : ndarray, shape (d,), optional
            ``to_joint(z)`` if already known.

        Returns
        -------
        z, q, x, jac, n_corrections
        """
        jz = self._internal_jacobian(self.to_joint(z) if q is None else q, jac)
        jz_pinv = _damped_pinv(jz)
        v = null_velocity * dt
        # J^+ (x* - x) + alpha (I - J^+ J) v
        r = jz_pinv @ (target - x)
        n = v - jz_pinv @ (jz @ v)
        z = self._update(z, r + float(self.null_scale(z + r, n)) * n)
        q = self.to_joint(z)
        x, jac = self.kinematics.forward(q)
        n = 0
        while n < self.max_corrections:
            err = target - x
            if err @ err <= self.tol**2:
                break
            jz = self._internal_jacobian(q, jac)
            z = self._update(z, _damped_pinv(jz) @ err)
            q = self.to_joint(z)
            x, jac = self.kinematics.forward(q)
            n += 1
        return z, q, x, jac, n

    def free_step(
        self, z: np.ndarray, velocity: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One step with the Cartesian target switched off: ``z + velocity dt``, bounded as
        every step is (``|xi| <= xi_clip`` in tanh space, the limits in plain space), so
        the joints stay inside their limits whatever the velocity.

        Returns
        -------
        z, q, x, jac
        """
        z = self._update(z, velocity * dt)
        q = self.to_joint(z)
        x, jac = self.kinematics.forward(q)
        return z, q, x, jac

    def solve(
        self,
        q0: ArrayLike,
        target: ArrayLike,
        posture: ArrayLike | None = None,
        *,
        gain: float = 0.5,
        iterations: int = 200,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Static IK: move from ``q0`` to a configuration reaching ``target``.

        With ``posture`` the null space is pulled towards it (gradient of
        ``||q - posture||^2 / 2`` projected into the null space, step ``gain``).
        Returns ``(q, x)``.
        """
        z = self.to_internal(np.asarray(q0, float))
        q = self.to_joint(z)
        x, jac = self.kinematics.forward(q)
        target = np.asarray(target, float)
        goal = None if posture is None else self.to_internal(np.asarray(posture, float))
        for _ in range(int(iterations)):
            pull = np.zeros_like(z) if goal is None else gain * (goal - z)
            z, q, x, jac, _ = self.step(z, x, jac, target, pull, 1.0)
        return q, x
