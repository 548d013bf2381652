"""Pieces shared by the ProMP and KMP baselines: via-point parsing and the SPD floor."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from spil.imitation._checks import as_float_array
from spil.imitation.linalg import floor_eigenvalues, is_spd, symmetrize

# Relative eigenvalue floor of every returned covariance: lambda_min >= SPD_FLOOR * trace / d.
# It only engages where round-off (or a degenerate direction, e.g. the velocity block of a
# ProMP far outside [0, 1] where the basis derivatives vanish) would break positive
# definiteness; it caps the condition number of the returned matrices at about 1e10.
SPD_FLOOR = 1e-10

# Default via-point covariance, relative to the model's own variance at the via-point.
DEFAULT_VIA_POINT_RELATIVE_VARIANCE = 1e-6


@dataclass(frozen=True)
class ViaPoints:
    """Validated via-points; ``NaN`` rows in positions/velocities mean "not constrained".

    Attributes
    ----------
    times : ndarray, shape (J, D_in)
    positions, velocities : ndarray, shape (J, D)
        Desired values; a row of ``NaN`` leaves that quantity free at that via-point.
    has_position, has_velocity : ndarray of bool, shape (J,)
    position_covariances, velocity_covariances : ndarray (J, D, D) or None
        ``None`` means "use the model's default" (see each model's ``with_via_points``).
    """

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    has_position: np.ndarray
    has_velocity: np.ndarray
    position_covariances: np.ndarray | None
    velocity_covariances: np.ndarray | None

    @property
    def n_points(self) -> int:
        return self.times.shape[0]


def parse_via_points(
    times: ArrayLike,
    positions: ArrayLike | None,
    velocities: ArrayLike | None,
    position_covariances: float | ArrayLike | None,
    velocity_covariances: float | ArrayLike | None,
    *,
    dim: int,
    input_dim: int = 1,
) -> ViaPoints:
    """Validate the via-point arguments shared by ``ProMP`` and ``KMP``.

    Parameters
    ----------
    times : array_like, shape (J,) or (J, D_in)
    positions, velocities : array_like (J, D) or (D,) when J = 1, or None
        A row that is entirely ``NaN`` leaves that quantity unconstrained at that via-point;
        a partly ``NaN`` row is rejected.
    position_covariances, velocity_covariances : None, float, array_like (D, D) or (J, D, D)
        A float is an isotropic variance, a ``(D, D)`` matrix is shared by all via-points.
    dim : int
        Output dimension ``D`` of the model.
    input_dim : int
        Input dimension ``D_in`` of the model.
    """
    t = as_float_array(times, "times", ndim=(0, 1, 2))
    if t.ndim == 0:
        t = t.reshape(1, 1)
    elif t.ndim == 1:
        t = t[:, None] if input_dim == 1 else t[None, :]
    if t.shape[1] != input_dim:
        raise ValueError(f"times must have shape (J,) or (J, {input_dim}), got {t.shape}")
    n_via = t.shape[0]
    if n_via < 1:
        raise ValueError("times must contain at least one via-point")
    if positions is None and velocities is None:
        raise ValueError("give positions, velocities or both for the via-points")

    pos, has_pos = _parse_values(positions, "positions", n_via, dim)
    vel, has_vel = _parse_values(velocities, "velocities", n_via, dim)
    empty = ~(has_pos | has_vel)
    if np.any(empty):
        raise ValueError(
            f"via-point {int(np.argmax(empty))} constrains neither position nor velocity "
            "(its rows are NaN in both)"
        )
    pos_cov = _parse_covariances(position_covariances, "position_covariances", n_via, dim)
    vel_cov = _parse_covariances(velocity_covariances, "velocity_covariances", n_via, dim)
    return ViaPoints(t, pos, vel, has_pos, has_vel, pos_cov, vel_cov)


def _parse_values(value, name: str, n_via: int, dim: int):
    if value is None:
        return np.full((n_via, dim), np.nan), np.zeros(n_via, dtype=bool)
    arr = as_float_array(value, name, ndim=(1, 2), finite=False)
    if arr.ndim == 1 and n_via == 1:
        arr = arr[None, :]
    if arr.shape != (n_via, dim):
        raise ValueError(f"{name} must have shape (J, D) = ({n_via}, {dim}), got {arr.shape}")
    if np.any(np.isinf(arr)):
        raise ValueError(f"{name} contains inf")
    nan = np.isnan(arr)
    partial = nan.any(axis=1) & ~nan.all(axis=1)
    if np.any(partial):
        raise ValueError(
            f"{name}[{int(np.argmax(partial))}] is partly NaN; a row must be all finite "
            "(constrained) or all NaN (free)"
        )
    return arr, ~nan.all(axis=1)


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


def default_via_covariance(model_covs: np.ndarray) -> np.ndarray:
    """``DEFAULT_VIA_POINT_RELATIVE_VARIANCE * trace(C)/D * I`` for each ``C`` of ``(J, D, D)``."""
    dim = model_covs.shape[-1]
    scale = np.trace(model_covs, axis1=-2, axis2=-1) / dim
    return DEFAULT_VIA_POINT_RELATIVE_VARIANCE * scale[:, None, None] * np.eye(dim)


def floor_covariances(covs: np.ndarray) -> np.ndarray:
    """Symmetrise ``(Q, d, d)`` covariances and floor eigenvalues at ``SPD_FLOOR * trace/d``.

    Matrices whose smallest eigenvalue is already above the floor are returned unchanged
    (up to symmetrisation), so closed-form results are not perturbed.
    """
    covs = symmetrize(covs)
    dim = covs.shape[-1]
    trace = np.trace(covs, axis1=-2, axis2=-1)
    floor = SPD_FLOOR * np.maximum(trace, 0.0) / dim
    floor = np.maximum(floor, np.finfo(float).tiny ** 0.5)
    low = np.linalg.eigvalsh(covs)[..., 0] < floor
    if np.any(low):
        covs = covs.copy()
        covs[low] = floor_eigenvalues(covs[low], floor[low])
    return covs
