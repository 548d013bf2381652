"""On-disk cache of fitted arrays (scene references), keyed by their inputs and spil's version.

Fitting a scene's reference (a GMM/GMR on its demonstrations) takes seconds, and every new
process (vector-env workers, sweep jobs, test runs) would pay it again. :func:`cached_arrays`
stores the fitted arrays in one ``.npz`` per key under :func:`cache_dir`:

* the key is a SHA-256 of the entry's name, ``spil.__version__``, the cache format version
  and every input (names, dtypes, shapes and bytes of arrays; ``repr`` of scalars and
  strings), so any change of inputs or release gives a new entry;
* entries are written atomically (:func:`spil.io.save_npz`) and read with
  ``allow_pickle=False``; an entry that cannot be read, has another format version or
  another key (a corrupt or foreign file) is ignored and rebuilt;
* callers rebuild their objects from the returned arrays on a hit *and* on a miss, so a
  process that fits and one that loads get bit-identical objects (resumed runs stay
  bit-identical);
* a cache directory that cannot be written is not an error: the arrays are returned
  without being stored.

The directory is ``$SPIL_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/spil``, else
``~/.cache/spil`` (no cache without a home directory). ``SPIL_CACHE_DIR=off`` disables
the cache. The cache does not track
source edits between releases: while changing a fitting routine, clear the directory
(:func:`clear_cache`) or point ``SPIL_CACHE_DIR`` elsewhere.
"""

from __future__ import annotations

import hashlib
import os
import re
import zipfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from spil.io import load_npz, save_npz

if TYPE_CHECKING:
    from spil.imitation.manifolds.base import Manifold
    from spil.imitation.manifolds.reference import ManifoldReference
    from spil.imitation.reference import ReferenceTrajectory

__all__ = [
    "CACHE_ENV",
    "FORMAT_VERSION",
    "cache_dir",
    "cached_arrays",
    "cached_reference",
    "clear_cache",
]

#: environment variable overriding the cache directory (``off`` disables the cache)
CACHE_ENV = "SPIL_CACHE_DIR"
#: version of the entry layout; part of every key
FORMAT_VERSION = 1
_META = ("__format__", "__key__")
_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


def cache_dir() -> Path | None:
    """The cache directory, or ``None`` when the cache is off (see the module notes)."""
    override = os.environ.get(CACHE_ENV)
    if override is not None and override.strip():
        return None if override.strip().lower() == "off" else Path(override).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME", "").strip()
    if xdg:
        return Path(xdg) / "spil"
    try:
        return Path.home() / ".cache" / "spil"
    except RuntimeError:  # no home directory (some containers): no cache
        return None


def cache_key(name: str, inputs: Mapping[str, object]) -> str:
    """Hex SHA-256 of ``name``, the package and format versions and the ``inputs``."""
    from spil import __version__

    h = hashlib.sha256()
    for part in (name, __version__, str(FORMAT_VERSION)):
        h.update(part.encode() + b"\0")
    for key in sorted(inputs):
        value = inputs[key]
        h.update(key.encode() + b"\0")
        if isinstance(value, np.ndarray):
            arr = np.ascontiguousarray(value)
            if arr.dtype == object:
                raise TypeError(f"cache input {key!r} has dtype object")
            h.update(f"{arr.dtype.str}{arr.shape}".encode() + b"\0" + arr.tobytes())
        elif value is None or isinstance(value, (bool, int, float, str, np.generic)):
            h.update(f"{type(value).__name__}:{value!r}".encode() + b"\0")
        else:
            raise TypeError(
                f"cache input {key!r} must be an ndarray, a scalar, a str or None, "
                f"got {type(value).__name__}"
            )
    return h.hexdigest()


def cached_arrays(
    name: str,
    inputs: Mapping[str, object],
    build: Callable[[], Mapping[str, np.ndarray]],
) -> dict[str, np.ndarray]:
    """The arrays ``build()`` returns for ``inputs``, from the disk cache when present.

    Parameters
    ----------
    name : str
        Entry family (letters, digits, ``_ . -``; at most 64 characters), e.g.
        ``"kuka-polishing-reference"``.
    inputs : mapping
        Everything the result depends on besides spil's version: ndarrays, scalars,
        strings or ``None``.
    build : callable
        Computes the arrays (a mapping of names to plain, non-object arrays; names must not
        start with ``__``) on a miss.

    Returns
    -------
    dict of str to ndarray
    """
    if not isinstance(name, str) or not _NAME.match(name):
        raise ValueError(f"name must be 1-64 letters, digits, '_', '.' or '-', got {name!r}")
    key = cache_key(name, inputs)
    directory = cache_dir()
    path = None if directory is None else directory / f"{name}-{key[:32]}.npz"
    if path is not None:
        hit = _read(path, key)
        if hit is not None:
            return hit
    arrays = {k: np.asarray(v) for k, v in build().items()}
    if any(k.startswith("__") for k in arrays):
        raise ValueError(f"array names must not start with '__', got {sorted(arrays)}")
    if path is not None:
        try:
            save_npz(path, **arrays, __format__=np.int64(FORMAT_VERSION), __key__=np.str_(key))
        except (OSError, ValueError):
            # read-only or full disk, or a path that is not a writable regular file (which
            # the atomic writer refuses with a ValueError): the cache is an optimisation only
            pass
    return arrays


def cached_reference(
    name: str,
    inputs: Mapping[str, object],
    build: Callable[[], ReferenceTrajectory | ManifoldReference],
    manifold: Manifold | None = None,
) -> ReferenceTrajectory | ManifoldReference:
    """A fitted reference from the cache, or ``build()`` stored in it (see :func:`cached_arrays`).

    ``build`` returns a :class:`~spil.imitation.reference.ReferenceTrajectory`, or a
    :class:`~spil.imitation.manifolds.reference.ManifoldReference` on ``manifold`` (which
    must then be given; it is part of the key). The result is rebuilt from the stored
    arrays on a hit and on a miss alike, so both give bit-identical references.
    """

    def arrays():
        ref = build()
        out = {"inputs": ref.inputs, "means": ref.means, "covariances": ref.covariances}
        if ref.duration is not None:
            out["duration"] = np.asarray(ref.duration, dtype=np.float64)
        return out

    keyed = dict(inputs)
    # a manifold's identity tuple holds its defining parameters (repr of floats is exact)
    keyed["__manifold__"] = (
        None if manifold is None else f"{type(manifold).__name__}{manifold._identity()!r}"
    )
    data = cached_arrays(name, keyed, arrays)
    duration = float(data["duration"]) if "duration" in data else None
    if manifold is None:
        from spil.imitation.reference import ReferenceTrajectory

        return ReferenceTrajectory(data["inputs"], data["means"], data["covariances"], duration)
    from spil.imitation.manifolds.reference import ManifoldReference

    return ManifoldReference(manifold, data["inputs"], data["means"], data["covariances"], duration)


def clear_cache(name: str | None = None) -> int:
    """Delete the cache's entries (of family ``name`` only if given); returns how many."""
    directory = cache_dir()
    if directory is None or not directory.is_dir():
        return 0
    pattern = "*.npz" if name is None else f"{name}-*.npz"
    removed = 0
    for entry in directory.glob(pattern):
        entry.unlink(missing_ok=True)
        removed += 1
    return removed


def _read(path: Path, key: str) -> dict[str, np.ndarray] | None:
    """The entry's arrays, or ``None`` if it is missing, unreadable or not this key's."""
    try:
        data = load_npz(path)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError):
        return None
    try:
        ok = int(data["__format__"]) == FORMAT_VERSION and str(data["__key__"]) == key
    except (KeyError, TypeError, ValueError):
        return None
    if not ok:
        return None
    return {k: v for k, v in data.items() if k not in _META}
