"""Pieces shared by the ProMP and KMP baselines: the default via covariance and the SPD floor.

Via-points are :class:`spil.imitation.via_points.ViaPoint` objects, parsed (also from the
array form) by :func:`spil.imitation.via_points.parse_via_points`.
"""

from __future__ import annotations

import numpy as np

from spil._util.linalg import floor_eigenvalues, symmetrize

# Relative eigenvalue floor of every returned covariance: lambda_min >= SPD_FLOOR * trace / d.
# It only engages where round-off (or a degenerate direction, e.g. the velocity block of a
# ProMP far outside [0, 1] where the basis derivatives vanish) would break positive
# definiteness; it caps the condition number of the returned matrices at about 1e10.
SPD_FLOOR = 1e-10

# Default via-point covariance, relative to the model's own variance at the via-point.
DEFAULT_VIA_POINT_RELATIVE_VARIANCE = 1e-6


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
