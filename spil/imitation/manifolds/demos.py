"""Reproducible demonstration sets on manifolds for the experiments of thesis 9.1.3.

- :func:`sphere_u_demos`: four U-shaped demonstrations on ``S^2(r)``: LASA ``CShape``
  demonstrations (a C turned into a U), centred on their bounding box, scaled by
  ``LASA_SCALE`` rad/mm, rotated and offset in the tangent plane so that at ``t = 0.35 s``
  they pass about 0.2 rad from the thesis's via-point direction ``[-0.199, -0.98, 0]``,
  and wrapped onto the sphere by ``Exp`` at the base point ``c + r [0, 0, 1]`` (the
  thesis's base point), 1 s each.
- :func:`cylinder_demos`: four demonstrations along the axis of ``R^2 x S^1``, 1 cm of
  height in 1 s, with smoothly varying radius and azimuth.
- :func:`orientation_demos`: four orientation trajectories of a polishing tool (unit
  quaternions), the tool tilting and turning about its axis during 1 s.
"""

from __future__ import annotations

import numpy as np

from spil._util.checks import check_int
from spil.imitation.manifolds.cylinder import GeneralizedCylinder
from spil.imitation.manifolds.quaternion import (
    align_signs,
    quaternion_from_rotvec,
    quaternion_multiply,
)
from spil.imitation.manifolds.sphere import Sphere

#: radians of geodesic arc per millimetre of LASA handwriting
LASA_SCALE = 0.045
#: offset of the U's centre from the base point (rad), towards the via-point direction
U_OFFSET = 0.6
#: the thesis's via-point direction and time (Figure 9.4a)
VIA_DIRECTION = np.array([-0.199, -0.98])
VIA_TIME = 0.35


def sphere_u_demos(
    sphere: Sphere | None = None, n_points: int = 200, n_demos: int = 4
) -> tuple[np.ndarray, np.ndarray]:
    """U-shaped demonstrations on a 2-sphere.

    Returns
    -------
    times : (n_demos, n_points)  in ``[0, 1]`` s
    points : (n_demos, n_points, 3)
    """
    from spil.imitation.data import load_lasa

    n_points, n_demos = _check_counts(n_points, n_demos, max_demos=7)  # LASA has 7 per shape
    sphere = Sphere(2, radius=1.0) if sphere is None else sphere
    if sphere.dim != 2:
        raise ValueError("sphere_u_demos needs a 2-sphere")
    demos = load_lasa("CShape", n_points=n_points)
    planar = np.stack([np.asarray(p) for p in demos.positions[:n_demos]])  # (M, T, 2) mm
    u_shape = np.stack([-planar[..., 1], planar[..., 0]], axis=-1)  # C rotated into a U
    lo, hi = u_shape.reshape(-1, 2).min(0), u_shape.reshape(-1, 2).max(0)
    centred = u_shape - 0.5 * (lo + hi)
    times = np.stack([np.asarray(t) for t in demos.normalized_times[:n_demos]])
    # Rotate so the demonstrations' mean position at VIA_TIME points along VIA_DIRECTION.
    at_via = centred[np.arange(len(centred)), np.argmin(np.abs(times - VIA_TIME), axis=1)]
    a = np.arctan2(*at_via.mean(0)[::-1])
    b = np.arctan2(*VIA_DIRECTION[::-1])
    rot = np.array([[np.cos(b - a), -np.sin(b - a)], [np.sin(b - a), np.cos(b - a)]])
    offset = U_OFFSET * VIA_DIRECTION / np.linalg.norm(VIA_DIRECTION)
    angles = offset + LASA_SCALE * centred @ rot.T
    base = sphere.center + sphere.radius * np.array([0.0, 0.0, 1.0])
    tangent = np.concatenate([angles, np.zeros(angles.shape[:-1] + (1,))], -1) * sphere.radius
    return times, sphere.exp(base, tangent)


def cylinder_demos(n_points: int = 200, n_demos: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Demonstrations along the axis of the generalised cylinder (ambient ``[r, z, cos, sin]``).

    Returns
    -------
    times : (n_demos, n_points)
    points : (n_demos, n_points, 4)
    """
    n_points, n_demos = _check_counts(n_points, n_demos)
    t = np.linspace(0.0, 1.0, n_points)
    k = np.arange(n_demos)[:, None] - (n_demos - 1) / 2
    r = 1.3 + 0.1 * np.sin(np.pi * t) + 0.03 * k * (1 + t)
    z = t + 0.01 * k * np.sin(np.pi * t)
    phi = 0.2 + 1.0 * t + 0.1 * np.sin(2 * np.pi * t) + 0.04 * k
    rzphi = np.stack(np.broadcast_arrays(r, z, phi), axis=-1)
    return np.broadcast_to(t, (n_demos, n_points)).copy(), GeneralizedCylinder.from_cylindrical(
        rzphi
    )


def orientation_demos(n_points: int = 200, n_demos: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Tool orientations (unit quaternions, ``w`` first) of a polishing stroke.

    The tool starts pointing down (rotated by pi about x), tilts forward and back and
    turns about its axis; demonstrations differ by small smooth perturbations.

    Returns
    -------
    times : (n_demos, n_points)
    quaternions : (n_demos, n_points, 4), sign-continuous in time
    """
    n_points, n_demos = _check_counts(n_points, n_demos)
    t = np.linspace(0.0, 1.0, n_points)
    k = np.arange(n_demos)[:, None] - (n_demos - 1) / 2
    rotvec = np.stack(
        np.broadcast_arrays(
            0.5 * np.sin(np.pi * t) + 0.04 * k,
            0.3 * (t - 0.5) + 0.03 * k * np.cos(np.pi * t),
            1.2 * t + 0.05 * k * t,
        ),
        axis=-1,
    )
    down = quaternion_from_rotvec(np.array([np.pi, 0.0, 0.0]))
    q = quaternion_multiply(down, quaternion_from_rotvec(rotvec))
    return np.broadcast_to(t, (n_demos, n_points)).copy(), align_signs(q, axis=1)


def _check_counts(n_points, n_demos, max_demos: int | None = None) -> tuple[int, int]:
    return check_int(n_points, "n_points", 2), check_int(n_demos, "n_demos", 1, max_demos)
