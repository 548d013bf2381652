"""Loading the optional numba-compiled twins of numpy code (the ``fast`` extra).

Every compiled module of the package (the sphere's fused sums, the iCub rollouts, the KUKA
physics ticks) has a numpy twin that the tests compare it against. This module decides,
in one place, whether the compiled one can be used: numba must be installed and the
module must import (an ImportError, e.g. a numba release too old for this numpy, warns
and falls back). ``SPIL_DISABLE_NUMBA=1`` in the environment turns every compiled path
off at import.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import warnings
from types import ModuleType

#: Whether the environment allows compiled code (``SPIL_DISABLE_NUMBA`` unset or empty).
NUMBA_ALLOWED: bool = not os.environ.get("SPIL_DISABLE_NUMBA")


def numba_installed() -> bool:
    """Whether numba can be found (without importing it)."""
    return importlib.util.find_spec("numba") is not None


def load_compiled(module: str, fallback: str) -> ModuleType | None:
    """Import the compiled ``module``, or return ``None`` to run its numpy twin.

    Parameters
    ----------
    module : str
        Dotted name of the numba module.
    fallback : str
        What runs instead, named in the warning (e.g. ``"the numpy rollouts"``).

    Returns
    -------
    module or None
        ``None`` without numba, or (with a ``RuntimeWarning``) when the import fails.
    """
    if not numba_installed():
        return None
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        warnings.warn(
            f"numba is installed but failed to import ({exc}); using {fallback}",
            RuntimeWarning,
            stacklevel=4,
        )
        return None
