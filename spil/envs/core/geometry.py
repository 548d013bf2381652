"""Surface geometry as one float64 array, for the compiled ticks and steps.

A task whose surface is a plane or a sphere describes it by :func:`plane` or
:func:`sphere`; :mod:`spil.envs.core._tick_kernels` then computes the surface normal, the
target tool orientation and the signed distance inside the compiled call of a physics tick
(:meth:`spil.envs.core.task.SurfaceTask.compiled_geometry`), with the same arithmetic as
the task's own methods. A translated surface (:mod:`spil.envs.core.variation`) carries its
offset, which is subtracted from the point first, as
:class:`~spil.envs.core.variation.TranslatedTask` does.

Layout (:data:`SIZE` floats)::

    [kind, offset (3), a (3), b (3), radius, orientation (4), x_hint (3)]

``kind`` :data:`PLANE`: ``a`` the unit normal, ``b`` a point of the plane, ``orientation``
the (constant) target tool quaternion ``(x, y, z, w)``; the signed distance of ``x`` is
``a . ((x - offset) - b)``.
``kind`` :data:`SPHERE`: ``a`` the centre, ``radius``, ``x_hint`` the hint of the tool
frame's x axis; with ``d = (x - offset) - a`` the normal is ``d / |d|``, the signed
distance ``|d| - radius`` and the target orientation the frame with z along ``-d / |d|``
(:func:`spil.envs.core.control.frame_quaternion_floats`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array

PLANE, SPHERE = 0.0, 1.0
SIZE = 18
OFFSET, A, B, RADIUS, ORIENTATION, X_HINT = 1, 4, 7, 10, 11, 15


def plane(normal: ArrayLike, point: ArrayLike, orientation: ArrayLike) -> np.ndarray:
    """A plane through ``point`` with unit ``normal`` and target tool ``orientation``."""
    g = np.zeros(SIZE)
    g[0] = PLANE
    g[A : A + 3] = as_float_array(normal, "normal", shape=(3,))
    g[B : B + 3] = as_float_array(point, "point", shape=(3,))
    g[ORIENTATION : ORIENTATION + 4] = as_float_array(orientation, "orientation", shape=(4,))
    return g


def sphere(centre: ArrayLike, radius: float, x_hint: ArrayLike) -> np.ndarray:
    """A sphere of ``radius`` around ``centre``; the tool frame's x axis closest to ``x_hint``."""
    g = np.zeros(SIZE)
    g[0] = SPHERE
    g[A : A + 3] = as_float_array(centre, "centre", shape=(3,))
    g[RADIUS] = float(radius)
    g[X_HINT : X_HINT + 3] = as_float_array(x_hint, "x_hint", shape=(3,))
    return g


def translated(geometry: np.ndarray, offset: ArrayLike) -> np.ndarray:
    """``geometry`` with its surface moved by ``offset`` (3,) (a new array)."""
    g = np.array(geometry, dtype=float)
    g[OFFSET : OFFSET + 3] = as_float_array(offset, "offset", shape=(3,))
    return g
