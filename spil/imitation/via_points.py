"""The via-point: one type for every estimator, baseline, manifold prior and env prior.

A :class:`ViaPoint` is a desired position and/or velocity at one input (time or phase), with
an optional covariance and a repetition weight ``w_j`` (eqs. 6.4-6.6). Every model that adapts
to via-points takes ``ViaPoint`` objects (one or a sequence), parsed by :func:`as_via_points`:

- :meth:`spil.imitation.estimator.StructuredPredictionEstimator.with_via_points` and
  :class:`~spil.imitation.adaptation.kinematic.KinematicEstimator` (weighted kernel rows);
- :class:`~spil.imitation.baselines.promp.ProMP` and :class:`~spil.imitation.baselines.kmp.KMP`
  (Gaussian conditioning / point insertion: they read the covariances, not the weight);
- :class:`~spil.imitation.manifolds.estimator.ManifoldStructuredPredictionEstimator` (positions
  are points on the manifold);
- the environment priors (:mod:`spil.envs.core.priors`; inputs in episode seconds).

The array forms the baselines and the manifold estimator also accept (``times, positions,
...``) are a convenience converted here by :func:`via_points_from_arrays`, so both spellings
go through the same validation.

How weight and covariance interact (structured-prediction estimators)
--------------------------------------------------------------------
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
covariance (7.6) and does not move the mean; in the reverse-KL mode (and the numerical
decodings) its precision also weights the mean (7.10), so a small covariance pulls harder --
within a decade: there the covariance is bounded by the prediction it corrects,
``Sigma^0(x_j) / 10 <= Sigma_j <= Sigma^0(x_j)``, and the via-point takes a share of the
weight that vanishes three kernel widths from ``x_j`` (deviations from the thesis derived in
:mod:`spil.imitation.via_reach`: without them a tiny covariance moved the mean far from the
via-point and a loose one made it jump). When no covariance is given, the estimator's
current prediction at ``x_j`` is used, so the uncertainty profile is kept.
For ProMP and KMP a missing covariance means each model's default (a tiny fraction of its
own variance there, see their ``with_via_points``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple, TypeGuard, cast

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array, check_magnitude, check_real
from spil._util.linalg import is_spd, symmetrize

__all__ = [
    "DEFAULT_VIA_WEIGHT",
    "ViaPoint",
    "as_via_points",
    "parse_via_points",
    "via_points_from_arrays",
    "with_via_points",
]

# A hard constraint by default: the adapted mean passes through the via-point to rounding.
# A finite weight gives a soft constraint whose residual shrinks like 1/w_j.
DEFAULT_VIA_WEIGHT = np.inf


def _spd(value, name: str, d: int) -> np.ndarray:
    cov = as_float_array(value, name, shape=(d, d))
    if not is_spd(cov):
        raise ValueError(f"{name} must be symmetric positive definite")
    return symmetrize(cov)


_FIELDS = ("input", "position", "velocity", "covariance", "velocity_covariance", "weight")


@dataclass(frozen=True, init=False)
class ViaPoint:
    """A desired position and/or velocity at one input (time or phase).

    Parameters
    ----------
    input : float or array_like, shape (D_in,)
        Where the constraint holds (``x_j``; a time for time-indexed trajectories).
    position : array_like, shape (D,), optional
        Desired mean ``y_j`` (a point of the manifold for the manifold estimator).
    velocity : array_like, shape (D,), optional
        Desired time derivative of the mean (only for models with derivative outputs:
        :class:`spil.imitation.adaptation.kinematic.KinematicEstimator`, ProMP, KMP with
        ``velocity=True``, the environment priors).
    covariance : array_like, shape (D, D), optional
        ``Sigma_j`` of the position, SPD; see the module docstring for how it enters.
    velocity_covariance : array_like, shape (D, D), optional
        Covariance of the velocity constraint (ProMP and KMP only).
    weight : float
        Repetition weight ``w_j > 0`` of eq. (6.5); ``np.inf`` (default) for a hard
        constraint. The kernel estimators read it; ProMP and KMP, which condition on the
        covariances, refuse a finite one.

    Raises
    ------
    TypeError
        If an array is not numeric.
    ValueError
        Without a position and a velocity, on mismatched dimensions, NaN/inf, covariances
        that are not SPD or a weight that is not positive.
    """

    input: np.ndarray
    position: np.ndarray | None = None
    velocity: np.ndarray | None = None
    covariance: np.ndarray | None = None
    velocity_covariance: np.ndarray | None = None
    weight: float = DEFAULT_VIA_WEIGHT

    def __init__(
        self,
        input: float | ArrayLike,
        position: ArrayLike | None = None,
        velocity: ArrayLike | None = None,
        covariance: ArrayLike | None = None,
        velocity_covariance: ArrayLike | None = None,
        weight: float = DEFAULT_VIA_WEIGHT,
    ) -> None:
        # The constructor takes array_like values; the attributes are the validated arrays.
        given = (input, position, velocity, covariance, velocity_covariance, weight)
        for name, value in zip(_FIELDS, given):
            object.__setattr__(self, name, value)
        self.__post_init__()

    def __post_init__(self) -> None:
        # The frozen-dataclass idiom: the validated arrays are stored once.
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
        for name, of in (("covariance", "position"), ("velocity_covariance", "velocity")):
            value = getattr(self, name)
            if value is None:
                continue
            if getattr(self, of) is None:
                raise ValueError(f"{name} is given but the via-point has no {of}")
            object.__setattr__(self, name, _spd(value, name, d))
        w = check_real(self.weight, "weight", minimum=0.0, strict=True, allow_inf=True)
        object.__setattr__(self, "weight", w)

    @property
    def output_dim(self) -> int:
        """``D``, the dimension of the position (or velocity)."""
        given = self.position if self.position is not None else self.velocity
        if given is None:  # the constructor refuses a via-point without both
            raise ValueError("a via-point needs a position, a velocity or both")
        return given.shape[0]

    @property
    def time(self) -> float:
        """The input as a float, for one-dimensional inputs (a time or a phase)."""
        if self.input.shape != (1,):
            raise ValueError(f"time needs a one-dimensional input, got shape {self.input.shape}")
        return float(self.input[0])

    @property
    def is_hard(self) -> bool:
        """Whether the weight is infinite (a hard constraint)."""
        return bool(np.isinf(self.weight))

    @property
    def regularizer_scale(self) -> float:
        """``1 / w_j``: the factor on the fitted regulariser ``c`` for this row (0 if hard)."""
        return 0.0 if self.is_hard else 1.0 / self.weight


def as_via_points(
    via_points: ViaPoint | Sequence[ViaPoint],
    *,
    input_dim: int | None = None,
    output_dim: int | None = None,
) -> list[ViaPoint]:
    """Accept one :class:`ViaPoint` or a non-empty sequence of them.

    Parameters
    ----------
    via_points : ViaPoint or sequence of ViaPoint
    input_dim, output_dim : int, optional
        The model's ``D_in`` and ``D``; every via-point must match them when given.

    Raises
    ------
    TypeError
        If ``via_points`` is not a ViaPoint or a non-empty sequence of them.
    ValueError
        On an input or output dimension different from the model's.
    """
    if isinstance(via_points, ViaPoint):
        items = [via_points]
    else:
        try:
            items = list(via_points)
        except TypeError:
            raise TypeError("via_points must be a ViaPoint or a sequence of ViaPoint") from None
        if not items or not all(isinstance(v, ViaPoint) for v in items):
            raise TypeError("via_points must be a ViaPoint or a non-empty sequence of ViaPoint")
    for v in items:
        if input_dim is not None and v.input.shape != (input_dim,):
            raise ValueError(
                f"via-point inputs must have shape ({input_dim},), got {v.input.shape}"
            )
        if output_dim is not None and v.output_dim != output_dim:
            raise ValueError(
                f"via-point positions/velocities must have dimension D = {output_dim}, "
                f"got {v.output_dim}"
            )
    return items


def is_via_point_input(value: object) -> TypeGuard[ViaPoint | Sequence[ViaPoint]]:
    """Whether ``value`` is a :class:`ViaPoint` or a non-empty sequence of them (not arrays)."""
    if isinstance(value, ViaPoint):
        return True
    if isinstance(value, (list, tuple)) and value:
        return all(isinstance(v, ViaPoint) for v in value)
    return False


def parse_via_points(
    via_points: ViaPoint | Sequence[ViaPoint] | ArrayLike,
    positions: ArrayLike | None = None,
    velocities: ArrayLike | None = None,
    position_covariances: float | ArrayLike | None = None,
    velocity_covariances: float | ArrayLike | None = None,
    *,
    output_dim: int,
    input_dim: int = 1,
    weight: float = DEFAULT_VIA_WEIGHT,
    names: tuple[str, str] = ("times", "positions"),
) -> list[ViaPoint]:
    """The one via-point parser: :class:`ViaPoint` objects, or the array convenience form.

    ``via_points`` is a ViaPoint or a sequence of them (then the other arguments must be
    left out), or the via-point times with ``positions`` etc. as in
    :func:`via_points_from_arrays`. Either way the result is a validated list of ViaPoint
    of the model's dimensions.
    """
    if is_via_point_input(via_points):
        extra = (positions, velocities, position_covariances, velocity_covariances)
        if any(e is not None for e in extra):
            raise TypeError(
                "give ViaPoint objects or arrays (times, positions, ...), not both: with "
                "ViaPoint objects, positions/velocities/covariances belong in each ViaPoint"
            )
        return as_via_points(via_points, input_dim=input_dim, output_dim=output_dim)
    times = cast(ArrayLike, via_points)  # not ViaPoint objects (tested above): the array form
    return via_points_from_arrays(
        times,
        positions,
        velocities,
        position_covariances,
        velocity_covariances,
        output_dim=output_dim,
        input_dim=input_dim,
        weight=weight,
        names=names,
    )


def via_points_from_arrays(
    times: ArrayLike,
    positions: ArrayLike | None = None,
    velocities: ArrayLike | None = None,
    position_covariances: float | ArrayLike | None = None,
    velocity_covariances: float | ArrayLike | None = None,
    *,
    output_dim: int,
    input_dim: int = 1,
    weight: float = DEFAULT_VIA_WEIGHT,
    names: tuple[str, str] = ("times", "positions"),
) -> list[ViaPoint]:
    """Via-points from stacked arrays (the convenience form of ProMP, KMP, manifolds).

    Parameters
    ----------
    times : array_like, shape (J,) or (J, D_in)
    positions, velocities : array_like (J, D) or (D,) when J = 1, or None
        A row that is entirely ``NaN`` leaves that quantity unconstrained at that via-point;
        a partly ``NaN`` row is rejected.
    position_covariances, velocity_covariances : None, float, array_like (D, D) or (J, D, D)
        A float is an isotropic variance, a ``(D, D)`` matrix is shared by all via-points.
    output_dim : int
        Output dimension ``D`` of the model.
    input_dim : int
        Input dimension ``D_in`` of the model.
    weight : float
        The weight of every via-point (see :class:`ViaPoint`).
    names : (str, str)
        What the caller calls ``times`` and ``positions`` (the errors name them).

    Returns
    -------
    list of ViaPoint
    """
    t_name, p_name = names
    t = as_float_array(times, t_name, ndim=(0, 1, 2))
    if t.ndim == 0:
        t = t.reshape(1, 1)
    elif t.ndim == 1:
        t = t[:, None] if input_dim == 1 else t[None, :]
    if t.shape[1] != input_dim:
        raise ValueError(f"{t_name} must have shape (J,) or (J, {input_dim}), got {t.shape}")
    n_via = t.shape[0]
    if n_via < 1:
        raise ValueError(f"{t_name} must contain at least one via-point")
    if positions is None and velocities is None:
        raise ValueError(f"give {p_name}, velocities or both for the via-points")
    pos, has_pos = _parse_values(positions, p_name, n_via, output_dim)
    vel, has_vel = _parse_values(velocities, "velocities", n_via, output_dim)
    empty = ~(has_pos | has_vel)
    if np.any(empty):
        raise ValueError(
            f"via-point {int(np.argmax(empty))} constrains neither position nor velocity "
            "(its rows are NaN in both)"
        )
    pos_cov = _parse_covariances(position_covariances, "position_covariances", n_via, output_dim)
    vel_cov = _parse_covariances(velocity_covariances, "velocity_covariances", n_via, output_dim)
    out = []
    for j in range(n_via):
        out.append(
            ViaPoint(
                t[j],
                position=pos[j] if has_pos[j] else None,
                velocity=vel[j] if has_vel[j] else None,
                covariance=pos_cov[j] if pos_cov is not None and has_pos[j] else None,
                velocity_covariance=vel_cov[j] if vel_cov is not None and has_vel[j] else None,
                weight=weight,
            )
        )
    return out


def _parse_values(value, name: str, n_via: int, dim: int) -> tuple[np.ndarray, np.ndarray]:
    if value is None:
        return np.full((n_via, dim), np.nan), np.zeros(n_via, dtype=bool)
    arr = as_float_array(value, name, ndim=(1, 2), finite=False)
    if arr.ndim == 1 and n_via == 1:
        arr = arr[None, :]
    if arr.shape != (n_via, dim):
        letter = "A" if name == "points" else "D"
        raise ValueError(
            f"{name} must have shape (J, {letter}) = ({n_via}, {dim}), got {arr.shape}"
        )
    if np.any(np.isinf(arr)):
        raise ValueError(f"{name} contains inf")
    nan = np.isnan(arr)
    partial = nan.any(axis=1) & ~nan.all(axis=1)
    if np.any(partial):
        raise ValueError(
            f"{name}[{int(np.argmax(partial))}] is partly NaN; a row must be all finite "
            "(constrained) or all NaN (free)"
        )
    return arr, np.logical_not(np.all(nan, axis=1))


def _parse_covariances(value, name: str, n_via: int, dim: int):
    if value is None:
        return None
    arr = as_float_array(value, name, ndim=(0, 2, 3))
    if arr.ndim == 0:
        if arr <= 0:
            raise ValueError(f"{name} given as a variance must be > 0, got {float(arr)!r}")
        arr = float(arr) * np.eye(dim)
    if arr.ndim == 2:
        arr = np.broadcast_to(arr, (n_via, *arr.shape))
    if arr.shape != (n_via, dim, dim):
        raise ValueError(
            f"{name} must be a variance, (D, D) = ({dim}, {dim}) or (J, D, D) = "
            f"({n_via}, {dim}, {dim}), got {arr.shape}"
        )
    if not is_spd(arr):
        raise ValueError(f"{name} must be symmetric positive definite")
    return symmetrize(np.array(arr, dtype=float))


class StackedViaPoints(NamedTuple):
    """A list of :class:`ViaPoint` as arrays, for models that condition on all at once.

    ``NaN`` rows in ``positions``/``velocities`` are the quantities a via-point leaves free;
    the covariance lists hold each via-point's ``(D, D)`` matrix, ``None`` where not given.
    """

    times: np.ndarray  # (J, D_in)
    positions: np.ndarray  # (J, D)
    velocities: np.ndarray  # (J, D)
    has_position: np.ndarray  # (J,) bool
    has_velocity: np.ndarray  # (J,) bool
    position_covariances: list  # J entries: (D, D) or None
    velocity_covariances: list

    @property
    def n_points(self) -> int:
        return self.times.shape[0]


def stack_via_points(vps: Sequence[ViaPoint], output_dim: int, model: str) -> StackedViaPoints:
    """Stack validated via-points; ``model`` names the caller in the error on a finite weight.

    ProMP and KMP condition on the via-point covariances: a finite ``weight`` would have no
    meaning there and is refused rather than ignored.
    """
    finite = [j for j, v in enumerate(vps) if not v.is_hard]
    if finite:
        raise ValueError(
            f"{model} conditions on via-point covariances and has no row weights: "
            f"via_points[{finite[0]}].weight must be inf (the default); give a covariance instead"
        )
    j, d = len(vps), output_dim
    nan = np.full((j, d), np.nan)
    pos, vel = nan.copy(), nan.copy()
    has_pos = np.array([v.position is not None for v in vps])
    has_vel = np.array([v.velocity is not None for v in vps])
    for i, v in enumerate(vps):
        if v.position is not None:
            pos[i] = v.position
        if v.velocity is not None:
            vel[i] = v.velocity

    times = np.array([v.input for v in vps])
    pos_cov = [v.covariance for v in vps]
    vel_cov = [v.velocity_covariance for v in vps]
    return StackedViaPoints(times, pos, vel, has_pos, has_vel, pos_cov, vel_cov)


def with_via_points(estimator, via_points: ViaPoint | Sequence[ViaPoint]):
    """``estimator.with_via_points(via_points)``: a new, adapted estimator (eqs. 6.4-6.6).

    A function form of the method every adaptable model offers
    (:meth:`spil.imitation.estimator.StructuredPredictionEstimator.with_via_points`,
    :meth:`~spil.imitation.adaptation.kinematic.KinematicEstimator.with_via_points`, ...).
    """
    method = getattr(estimator, "with_via_points", None)
    if not callable(method):
        raise TypeError(
            "estimator must be a fitted model with a with_via_points method (a "
            "StructuredPredictionEstimator, KinematicEstimator, ProMP, KMP, ...), "
            f"got {type(estimator).__name__}"
        )
    return method(via_points)
