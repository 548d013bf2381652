"""Loading the optional numba-compiled twins of numpy code (the ``fast`` extra).

Every compiled module of the package (the sphere's fused sums, the iCub rollouts, the KUKA
physics ticks) has a numpy twin that the tests compare it against. This module decides,
in one place, whether the compiled one can be used: numba must be installed and the
module must import (an ImportError, e.g. a numba release too old for this numpy, warns
and falls back). ``SPIL_DISABLE_NUMBA=1`` in the environment turns every compiled path
off at import.

The kernels are compiled once and kept in numba's on-disk cache (``cache=True``): a later
process loads them instead of compiling (about 0.3 s against tens of seconds). numba keeps
the cache next to the source, in ``__pycache__``, or in its user-wide folder when that is
not writable; when neither is (a read-only installation without a home directory) and
``NUMBA_CACHE_DIR`` is unset, :func:`ensure_cache_dir` points numba at a writable folder of
the temporary directory, and a module that still cannot be cached warns and runs its
numpy twin.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
import tempfile
import warnings
from pathlib import Path
from types import ModuleType

#: Whether the environment allows compiled code (``SPIL_DISABLE_NUMBA`` unset or empty).
NUMBA_ALLOWED: bool = not os.environ.get("SPIL_DISABLE_NUMBA")


def numba_installed() -> bool:
    """Whether numba can be found (without importing it)."""
    return importlib.util.find_spec("numba") is not None


def _writable(folder: Path) -> bool:
    """Whether files can be made in ``folder`` (made if missing)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(folder, os.W_OK | os.X_OK)


def ensure_cache_dir(module: str) -> Path | None:
    """A writable on-disk cache for the numba kernels of ``module``, chosen before numba
    compiles them.

    Nothing changes when ``NUMBA_CACHE_DIR`` is set or numba's own places are writable
    (the module's ``__pycache__``, else numba's user-wide cache folder); otherwise
    ``NUMBA_CACHE_DIR`` is set to ``<tmp>/spil-numba-<uid>``.

    Returns
    -------
    Path or None
        The folder chosen here, or ``None`` when numba's own choice stands.
    """
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    try:
        spec = importlib.util.find_spec(module)
    except ImportError:  # its package is missing: the import reports it
        spec = None
    origin = None if spec is None else spec.origin
    if origin is not None and _writable(Path(origin).parent / "__pycache__"):
        return None
    user_wide = os.environ.get("XDG_CACHE_HOME") or os.path.join("~", ".cache")
    if _writable(Path(user_wide).expanduser() / "numba"):
        return None
    uid = os.getuid() if hasattr(os, "getuid") else 0
    folder = Path(tempfile.gettempdir()) / f"spil-numba-{uid}"
    if not _writable(folder):
        return None
    os.environ["NUMBA_CACHE_DIR"] = str(folder)
    config = sys.modules.get("numba.core.config")
    if config is not None:  # numba read its settings already: tell it too
        config.CACHE_DIR = str(folder)  # type: ignore[attr-defined]
    return folder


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
        ``None`` without numba, or (with a ``RuntimeWarning``) when the import fails or
        numba finds no place for the module's on-disk cache.
    """
    if not numba_installed():
        return None
    try:
        ensure_cache_dir(module)
        return importlib.import_module(module)
    except ImportError as exc:
        problem = f"numba is installed but failed to import ({exc})"
    except RuntimeError as exc:  # numba: "cannot cache function ...: no locator available"
        problem = f"numba cannot cache the kernels of {module} ({exc})"
    warnings.warn(f"{problem}; using {fallback}", RuntimeWarning, stacklevel=4)
    return None
