"""The desired point ``(x_j, y_j)`` with repetition weight ``w_j`` of eqs. (6.4)-(6.6).

How weight and covariance interact
----------------------------------
A via-point enters the weighted kernel ridge problem (6.4) as one extra row whose loss is
counted ``w_j`` times. In the symmetric form used throughout (``alpha(x) = (K + c W^{-1})^{-1}
k_x``) that is a row with its own regulariser ``c / w_j``, where ``c = N lambda`` is the fitted
model's regulariser (we keep ``N``, the number of reference points, and do not use the
thesis's ``N' = N + sum_j w_j``: that would raise the regulariser of every reference row, so
adapting would also over-smooth the rest of the trajectory, and it would force a refit).
``weight = inf`` makes the row a hard constraint (zero regulariser). So the *weight* decides
how strongly the weights ``alpha(x_j)`` concentrate on the via-point, i.e. how exactly the
adapted mean passes through it. The *covariance* ``Sigma_j`` is the Gaussian the via-point
contributes to the decoding (6.10)-(6.11): in the KL mode it is averaged into the predicted
covariance (7.6) and does not move the mean; in the reverse-KL mode its precision also weights
the mean (7.10), so a small covariance pulls harder. When no covariance is given, the
estimator's current prediction at ``x_j`` is used, so the uncertainty profile is kept.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from spil.imitation._checks import as_float_array, check_magnitude, check_real
from spil.imitation.linalg import is_spd, symmetrize

__all__ = ["ViaPoint", "DEFAULT_VIA_WEIGHT"]

# A hard constraint by default: the adapted mean passes through the via-point to rounding.
# A finite weight gives a soft constraint whose residual shrinks like 1/w_j.
DEFAULT_VIA_WEIGHT = np.inf


@dataclass(frozen=True)
class ViaPoint:
    """A desired position and/or velocity at one input (time or phase).

    Parameters
    ----------
    input : float or array_like, shape (D_in,)
        Where the constraint holds (``x_j``; a time for time-indexed trajectories).
    position : array_like, shape (D,), optional
        Desired mean ``y_j``.
    velocity : array_like, shape (D,), optional
        Desired time derivative of the mean (only for estimators with derivative outputs,
        :class:`spil.imitation.adaptation.kinematic.KinematicEstimator`).
    covariance : array_like, shape (D, D), optional
        ``Sigma_j``, SPD; see the module docstring for how it enters.
    weight : float
        Repetition weight ``w_j > 0`` of eq. (6.5); ``np.inf`` (default) for a hard
        constraint.
    """

    input: np.ndarray
    position: np.ndarray | None = None
    velocity: np.ndarray | None = None
    covariance: np.ndarray | None = None
    weight: float = DEFAULT_VIA_WEIGHT

    def __post_init__(self) -> None:
        x = np.atleast_1d(as_float_array(self.input, "input", ndim=(0, 1)))
        if x.size == 0:
            raise ValueError("input must hold at least one value (a time or a phase)")
        object.__setattr__(self, "input", check_magnitude(x, "input"))
        if self.position is None and self.velocity is None:
            raise ValueError("a via-point needs a position, a velocity or both")
        dims = set()
        for name in ("position", "velocity"):
            value = getattr(self, name)
            if value is not None:
                arr = check_magnitude(as_float_array(value, name, ndim=1), name)
                if arr.size == 0:
                    raise ValueError(f"{name} must have shape (D,) with D >= 1, got (0,)")
                dims.add(arr.shape[0])
                object.__setattr__(self, name, arr)
        if len(dims) != 1:
            raise ValueError("position and velocity must have the same dimension D")
        (d,) = dims
        if self.covariance is not None:
            cov = as_float_array(self.covariance, "covariance", shape=(d, d))
            if not is_spd(cov):
                raise ValueError("covariance must be symmetric positive definite")
            object.__setattr__(self, "covariance", symmetrize(cov))
        w = check_real(self.weight, "weight", minimum=0.0, strict=True, allow_inf=True)
        object.__setattr__(self, "weight", w)

    @property
    def output_dim(self) -> int:
        return (self.position if self.position is not None else self.velocity).shape[0]

    @property
    def regularizer_scale(self) -> float:
        """``1 / w_j``: the factor on the fitted regulariser ``c`` for this row (0 if hard)."""
        return 0.0 if np.isinf(self.weight) else 1.0 / self.weight


def as_via_points(via_points: ViaPoint | Sequence[ViaPoint]) -> list[ViaPoint]:
    """Accept one :class:`ViaPoint` or a non-empty sequence of them."""
    if isinstance(via_points, ViaPoint):
        return [via_points]
    try:
        items = list(via_points)
    except TypeError:
        raise TypeError("via_points must be a ViaPoint or a sequence of ViaPoint") from None
    if not items or not all(isinstance(v, ViaPoint) for v in items):
        raise TypeError("via_points must be a ViaPoint or a non-empty sequence of ViaPoint")
    return items
