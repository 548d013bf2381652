"""Canonical (phase) system shared by all degrees of freedom of a DMP, Eq. (11.8).

The canonical system ``tau * ds/dt = -alpha_s * s`` with ``s(0) = 1`` is linear
and autonomous, so it is never integrated numerically: its closed form
``s = exp(-alpha_s * t / tau)`` is evaluated for a whole time grid at once.

Working in *normalised time* ``u = t / tau`` removes ``tau`` from every equation
of the primitive (see :mod:`spil.imitation.dmp.transformation`); the phase is then
``s(u) = exp(-alpha_s * u)`` and a demonstration of duration ``tau`` spans
``u in [0, 1]``.

Note on the thesis: Eq. (11.8) reuses the symbol ``alpha`` of the
transformation system (11.3).  Ijspeert et al. (2013) use a separate constant
``alpha_x = alpha_z / 3``; we follow them (``alpha_s = 25 / 3`` by default).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array, check_positive


class CanonicalSystem:
    """Exponentially decaying phase ``s(u) = exp(-alpha_s u)``, Eq. (11.8).

    Parameters
    ----------
    alpha_s : float
        Decay constant (> 0).  ``s`` reaches ``exp(-alpha_s)`` at the end of the
        demonstrated movement (``u = 1``).

    References
    ----------
    Ijspeert, Nakanishi, Hoffmann, Pastor, Schaal (2013). Dynamical movement
    primitives: learning attractor models for motor behaviors. Neural Computation 25(2).
    """

    def __init__(self, alpha_s: float = 25.0 / 3.0) -> None:
        self.alpha_s = check_positive(alpha_s, "alpha_s")

    def phase(self, u: ArrayLike) -> np.ndarray:
        """Phase at normalised times ``u`` (any shape, ``u >= 0``), same shape."""
        u = as_float_array(u, "u")
        return np.exp(-self.alpha_s * u)

    def normalised_time(self, s: ArrayLike) -> np.ndarray:
        """Inverse map: normalised time at which the phase equals ``s`` in (0, 1]."""
        s = as_float_array(s, "s")
        if np.any(s <= 0) or np.any(s > 1):
            raise ValueError("s must lie in (0, 1]")
        return -np.log(s) / self.alpha_s

    def __repr__(self) -> str:
        return f"CanonicalSystem(alpha_s={self.alpha_s!r})"
