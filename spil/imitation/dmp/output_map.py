"""Output maps: from the space a DMP integrates in to the space it commands.

A DMP integrates its transformation system in an *internal* space ``y`` and
hands out ``q = h(y)``.  The plain DMP uses the identity; the CDMP uses the
tanh joint map of Eq. (11.1) (:class:`spil.imitation.dmp.tanh_space.TanhJointMap`).
Both expose the same four methods, so the primitive never needs to know which
one it has.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array


class IdentityMap:
    """``q = y``: the output map of the plain DMP."""

    n_dims = None  # any number of degrees of freedom

    def to_output(self, y: ArrayLike) -> np.ndarray:
        return as_float_array(y, "y")

    def to_internal(self, q: ArrayLike) -> np.ndarray:
        return as_float_array(q, "q")

    def velocity_to_internal(self, y: ArrayLike, qd: ArrayLike) -> np.ndarray:
        return as_float_array(qd, "qd")

    def derivatives(
        self, y: ArrayLike, yd: ArrayLike, ydd: ArrayLike
    ) -> tuple[np.ndarray, np.ndarray]:
        """Output velocity and acceleration from the internal ones (unchanged here)."""
        return np.asarray(yd), np.asarray(ydd)

    def forward(
        self, y: ArrayLike, yd: ArrayLike, ydd: ArrayLike
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Output positions, velocities and accelerations from the internal ones."""
        return np.asarray(y), np.asarray(yd), np.asarray(ydd)

    def internal_bounds(self, n_dims: int) -> tuple[np.ndarray, np.ndarray]:
        """Box the internal goal and start are clipped to (unbounded here)."""
        return np.full(n_dims, -np.inf), np.full(n_dims, np.inf)

    def __repr__(self) -> str:
        return "IdentityMap()"
