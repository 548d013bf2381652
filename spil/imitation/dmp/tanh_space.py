"""Tanh-space joint map: joint positions that cannot leave their limits, Eqs. (11.1)-(11.2).

``q = q_e * tanh(xi) + q_o`` with ``q_e = (q_max - q_min) / 2`` and
``q_o = (q_max + q_min) / 2`` maps the whole of R^d into the open box
``(q_min, q_max)``.  In exact arithmetic; in float64 ``tanh(xi)`` rounds to
exactly +-1 once ``|xi| > ~19.06``, which would put ``q`` *on* the limit.

Margin
------
We therefore cap ``|tanh(xi)|`` at ``t_max = 1 - margin`` (``margin`` is a
fraction of the half range ``q_e``).  The reachable set is the closed band
``[q_o - q_e t_max, q_o + q_e t_max]``, which the constructor checks to lie
*strictly* inside ``(q_min, q_max)`` after float64 rounding (the map is
monotone in floating point, so checking the two end points suffices).  The cap
is the same as clipping ``xi`` to ``+-xi_max = +-arctanh(t_max)``; beyond it the
map is flat and its derivative is zero.  :meth:`TanhJointMap.to_tanh` clips
joint positions into the same band before ``arctanh`` (which diverges at the
limits), so demonstrations that touch or exceed a limit are brought strictly
inside by ``margin * q_e``.

The same object serves Gymnasium environments: :meth:`TanhJointMap.to_joint`
takes an unbounded action in R^d, :meth:`TanhJointMap.action_to_joint` the
``Box(-1, 1)`` action that stable-baselines3 expects.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array, check_positive


def _sech(x: np.ndarray) -> np.ndarray:
    # 2 e^{-|x|} / (1 + e^{-2|x|}) never overflows, unlike 1 / cosh(x).
    e = np.exp(-np.abs(x))
    return 2.0 * e / (1.0 + e * e)


class TanhJointMap:
    """Bijection between tanh-space ``xi`` and joint positions strictly inside the limits.

    Parameters
    ----------
    q_min, q_max : array_like, shape (d,)
        Joint limits, ``q_min < q_max`` elementwise, finite.
    margin : float
        Fraction of the half range ``q_e`` kept free at each limit, in (0, 1).
        Default ``1e-4``: a 170 deg half range keeps 0.017 deg free and
        ``xi_max = arctanh(1 - 1e-4) ~ 4.95``.

    Attributes
    ----------
    q_min, q_max, q_e, q_o : ndarray, shape (d,)
        Limits, half range and centre (Eq. 11.1).
    t_max : float
        Cap on ``|tanh(xi)|``.
    xi_max : float
        ``arctanh(t_max)``.
    lower, upper : ndarray, shape (d,)
        The reachable band ``q_o -+ q_e t_max``, strictly inside the limits.

    Examples
    --------
    >>> m = TanhJointMap([-1.0, -2.0], [1.0, 2.0])
    >>> q = m.to_joint([100.0, -3.0])          # always strictly inside
    >>> xi = m.to_tanh(q)                        # back, e.g. from a demonstration
    """

    def __init__(self, q_min: ArrayLike, q_max: ArrayLike, margin: float = 1e-4) -> None:
        q_min = as_float_array(q_min, "q_min", ndim=1)
        q_max = as_float_array(q_max, "q_max", shape=q_min.shape)
        if q_min.size == 0:
            raise ValueError("q_min must have at least one joint")
        if np.any(q_max <= q_min):
            raise ValueError("q_max must be strictly greater than q_min for every joint")
        margin = check_positive(margin, "margin")
        if margin >= 1:
            raise ValueError(f"margin must lie in (0, 1), got {margin!r}")
        self.q_min = q_min
        self.q_max = q_max
        self.margin = margin
        self.q_e = 0.5 * (q_max - q_min)
        self.q_o = 0.5 * (q_max + q_min)
        if not np.all(np.isfinite(self.q_e)):
            raise ValueError("q_max - q_min overflows float64")
        self.t_max = 1.0 - margin
        self.xi_max = float(np.arctanh(self.t_max))
        self.upper = self.q_o + self.q_e * self.t_max
        self.lower = self.q_o + self.q_e * (-self.t_max)
        if np.any(self.upper >= q_max) or np.any(self.lower <= q_min):
            raise ValueError(
                f"margin={margin!r} is below the float64 resolution of these joint limits; "
                "use a larger margin"
            )

    @property
    def n_dims(self) -> int:
        return self.q_min.size

    def _check(self, value, name: str) -> np.ndarray:
        arr = as_float_array(value, name, ndim=range(1, 64))
        if arr.shape[-1] != self.n_dims:
            raise ValueError(
                f"{name} must have shape (..., {self.n_dims}) (one per joint), got {arr.shape}"
            )
        return arr

    # --- R^d <-> joints -----------------------------------------------------------
    def to_joint(self, xi: ArrayLike) -> np.ndarray:
        """Joint positions ``q = q_e tanh(xi) + q_o``, Eq. (11.1), strictly inside the limits.

        Parameters
        ----------
        xi : array_like, shape (..., d)
            Any finite tanh-space point (NaN/inf raise ``ValueError``).

        Returns
        -------
        ndarray, shape (..., d)
        """
        xi = self._check(xi, "xi")
        return self._to_joint_unchecked(xi)

    def _to_joint_unchecked(self, xi: np.ndarray) -> np.ndarray:
        t = np.clip(np.tanh(xi), -self.t_max, self.t_max)
        return self.q_o + self.q_e * t

    def to_tanh(self, q: ArrayLike) -> np.ndarray:
        """Tanh-space point of ``q``, Eq. (11.2), after clipping ``q`` into the band.

        Parameters
        ----------
        q : array_like, shape (..., d)
            Finite joint positions; values at or beyond a limit are clipped to the
            reachable band first (see the module docstring).

        Returns
        -------
        ndarray, shape (..., d), with ``|xi| <= xi_max``.
        """
        q = np.clip(self._check(q, "q"), self.lower, self.upper)  # first: huge q would overflow
        t = np.clip((q - self.q_o) / self.q_e, -self.t_max, self.t_max)
        return np.arctanh(t)

    def jacobian(self, xi: ArrayLike) -> np.ndarray:
        """Diagonal of ``dq/dxi = q_e sech^2(xi)`` (zero where the cap is active).

        Parameters
        ----------
        xi : array_like, shape (..., d)

        Returns
        -------
        ndarray, shape (..., d)
            The Jacobian is diagonal; this is its diagonal.
        """
        xi = self._check(xi, "xi")
        return self._jacobian_unchecked(xi)

    def _jacobian_unchecked(self, xi: np.ndarray) -> np.ndarray:
        inside = np.abs(np.tanh(xi)) < self.t_max
        return np.where(inside, self.q_e * _sech(xi) ** 2, 0.0)

    # --- Box(-1, 1) actions <-> joints ---------------------------------------------
    def action_to_joint(self, action: ArrayLike) -> np.ndarray:
        """Joint targets from a ``Box(-1, 1)`` action.

        The action is the normalised tanh coordinate ``a = tanh(xi) / t_max``
        (clipped to [-1, 1], as the Box promises), i.e.
        ``q = q_o + q_e t_max a``: the whole Box covers the reachable band with
        uniform resolution and no part of it leaves the limits.

        Parameters
        ----------
        action : array_like, shape (..., d)

        Returns
        -------
        ndarray, shape (..., d)
        """
        a = np.clip(self._check(action, "action"), -1.0, 1.0)
        return self.q_o + self.q_e * (self.t_max * a)

    def joint_to_action(self, q: ArrayLike) -> np.ndarray:
        """Inverse of :meth:`action_to_joint` (positions outside the band are clipped)."""
        q = np.clip(self._check(q, "q"), self.lower, self.upper)
        return np.clip((q - self.q_o) / (self.q_e * self.t_max), -1.0, 1.0)

    def action_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)`` of the Box the actions live in: ``-1`` and ``+1``, shape (d,)."""
        return -np.ones(self.n_dims), np.ones(self.n_dims)

    # --- output-map interface used by the DMP ---------------------------------------
    def to_output(self, y: ArrayLike) -> np.ndarray:
        return self.to_joint(y)

    def to_internal(self, q: ArrayLike) -> np.ndarray:
        return self.to_tanh(q)

    def velocity_to_internal(self, y: ArrayLike, qd: ArrayLike) -> np.ndarray:
        """``dxi/dt = qd / (q_e sech^2(xi))``."""
        y = self._check(y, "y")
        qd = self._check(qd, "qd")
        with np.errstate(over="ignore"):
            return np.clip(qd / (self.q_e * _sech(y) ** 2), -1e300, 1e300)

    def derivatives(
        self, y: ArrayLike, yd: ArrayLike, ydd: ArrayLike
    ) -> tuple[np.ndarray, np.ndarray]:
        """Joint velocity and acceleration by the chain rule, inputs of shape ``(..., d)``.

        ``qd = q_e sech^2(xi) xid`` and ``qdd = q_e sech^2(xi) (xidd - 2 tanh(xi) xid^2)``,
        both zero where the cap is active.
        """
        return self.forward(y, yd, ydd)[1:]

    def forward(
        self, y: ArrayLike, yd: ArrayLike, ydd: ArrayLike
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities and accelerations in joint space from tanh-space ones.

        One ``tanh`` serves all three (``sech^2 = (1 - tanh)(1 + tanh)``, accurate to
        ~1e-12 relative inside the band, where ``|tanh| <= 1 - margin``).
        """
        t = np.tanh(y)
        yd, ydd = np.asarray(yd), np.asarray(ydd)
        inside = np.abs(t) < self.t_max
        t = np.clip(t, -self.t_max, self.t_max)
        q = self.q_o + self.q_e * t
        gain = self.q_e * ((1.0 - t) * (1.0 + t))
        with np.errstate(over="ignore", invalid="ignore"):
            qd = np.where(inside, gain * yd, 0.0)
            qdd = np.where(inside, gain * (ydd - 2.0 * t * yd * yd), 0.0)
        return q, qd, qdd

    def internal_bounds(self, n_dims: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The tanh-space box ``[-xi_max, xi_max]^d`` that start and goal are clipped to."""
        return np.full(self.n_dims, -self.xi_max), np.full(self.n_dims, self.xi_max)

    def __repr__(self) -> str:
        return (
            f"TanhJointMap(q_min={self.q_min.tolist()}, q_max={self.q_max.tolist()}, "
            f"margin={self.margin!r})"
        )
