"""Action types: how a ``Box(-1, 1)`` action modifies what the prior asks of the arm.

``"cartesian_residual"`` (:class:`CartesianResidualAction`, default)
    ``a (3,)`` is a residual tool velocity ``max_speed * a`` added to the desired
    velocity of the passive DS controller (eq. 9.2). Zero action: the prior alone.

``"joint_tanh"`` (:class:`JointTanhAction`)
    ``a (n,)`` moves the joint target in the tanh space of the CDMPs (eqs. 11.1-11.2):
    ``q_t = q_e tanh(arctanh((q_ref - q_o) / q_e) + scale * a) + q_o`` where ``q_ref``
    is the joint configuration that realises the prior's next point (one resolved-rate
    step from the current configuration). Whatever the action (even 1e6 before
    clipping), ``q_t`` lies strictly inside the URDF limits, inside a band of
    ``margin`` times the half range; the tanh map is
    :class:`spil.imitation.dmp.tanh_space.TanhJointMap`. Zero action: the prior alone.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike

from spil.envs.core.robot import JointLimits

ACTION_TYPES = ("cartesian_residual", "joint_tanh")


def validate_action(action: ArrayLike, space: spaces.Box) -> np.ndarray:
    """The action as float64 clipped to ``[-1, 1]``.

    Parameters
    ----------
    action : array_like
        Of exactly ``space.shape``; no reshaping is done (``(3, 1)`` or ``(1, 3)`` is not a
        ``(3,)`` action).
    space : gymnasium.spaces.Box

    Raises
    ------
    TypeError
        If ``action`` is not numeric.
    ValueError
        If its shape is not ``space.shape`` or it contains NaN or inf.
    """
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"action must be a numeric array of shape {space.shape}: {exc}") from None
    if a.shape != space.shape:
        raise ValueError(f"action must have shape {space.shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action contains NaN or inf: {a}")
    return np.clip(a, -1.0, 1.0)


class CartesianResidualAction:
    """Residual tool velocity ``max_speed * a`` (m/s), ``a in [-1, 1]^3``."""

    name = "cartesian_residual"

    def __init__(self, max_speed: float = 0.05) -> None:
        if not (np.isfinite(max_speed) and max_speed > 0):
            raise ValueError(f"max_speed must be a positive finite number, got {max_speed!r}")
        self.max_speed = float(max_speed)
        self.space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)

    def residual_velocity(self, a: np.ndarray) -> np.ndarray:
        return self.max_speed * a


class JointTanhAction:
    """Tanh-space joint-target offsets ``scale * a``, ``a in [-1, 1]^n`` (eqs. 11.1-11.2).

    Parameters
    ----------
    limits : JointLimits
        URDF joint limits.
    margin : float
        Fraction of the half range kept free at each limit (the band the targets live
        in; the joint controller is critically damped so positions stay in it too).
    scale : float
        Tanh-space offset of a full action.
    """

    name = "joint_tanh"

    def __init__(self, limits: JointLimits, margin: float = 0.05, scale: float = 0.5) -> None:
        from spil.imitation.dmp.tanh_space import TanhJointMap

        self.map = TanhJointMap(limits.lower, limits.upper, margin=margin)
        self.scale = float(scale)
        self.space = spaces.Box(-1.0, 1.0, shape=(limits.lower.shape[0],), dtype=np.float32)

    def targets(self, q_ref: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Joint targets ``(n,)`` strictly inside the limits for any ``q_ref`` and action."""
        return self.map.to_joint(self.map.to_tanh(q_ref) + self.scale * a)
