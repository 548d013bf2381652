"""Atomic ``.npz`` / JSON persistence for spil's own formats (no pickle anywhere).

Files are written to a temporary sibling and moved into place with
``os.replace`` so a crash never leaves a half-written model or checkpoint. The same
writer saves text reports (:func:`save_text`) and matplotlib figures (:func:`save_figure`).
Only regular files are replaced: a target that exists and is a device, a directory or a
FIFO is refused (an atomic replace would swap out, say, ``/dev/full`` itself).

Every saved ``.npz`` carries the key ``__spil_format__`` and every saved JSON object the
key ``"format_version"`` (:data:`FORMAT_VERSION`). Loading checks it: a newer version is
refused; a file without one is read as version 0 (written before versioning).

Loading never passes a raw library error through: a truncated, corrupted, empty, text or
random file, a JSON file given to :func:`load_npz`, an ``.npz`` holding pickled objects, a
missing key -- each raises :class:`FileFormatError` (a ``ValueError``) naming the file and
the problem. Loads are bounded: a file, or the total uncompressed size of an ``.npz``'s
members, beyond ``max_bytes`` (default :data:`MAX_LOAD_BYTES`, 1 GiB) is refused before
anything is decompressed, so a small zip bomb cannot allocate gigabytes.

JSON is strict: NaN and infinities, which the JSON grammar lacks, are written as ``null``
(and read back as ``None``); reading refuses ``NaN`` / ``Infinity`` tokens and numbers beyond
float64's range (``1e999``, which Python's parser would turn into inf).
"""

from __future__ import annotations

import json
import math
import os
import stat
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    from matplotlib.figure import Figure


FORMAT_VERSION = 1
"""Version of spil's saved ``.npz`` and JSON files (bumped on incompatible changes)."""
MAX_LOAD_BYTES = 2**30
"""Default limit on a loaded file's size (and an ``.npz``'s uncompressed members)."""
_NPZ_VERSION_KEY = "__spil_format__"
_JSON_VERSION_KEY = "format_version"


class FileFormatError(ValueError):
    """A file that cannot be read as what was asked for; the message names file and problem."""

    def __init__(self, path: str | os.PathLike, problem: str) -> None:
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


def _check_target(path: Path) -> None:
    try:
        st = path.stat()
    except FileNotFoundError:
        return
    except OSError as exc:
        raise ValueError(f"{path}: cannot write there ({exc.strerror})") from None
    if not stat.S_ISREG(st.st_mode):
        raise ValueError(f"{path}: exists and is not a regular file; refusing to replace it")


def atomic_write(path: str | os.PathLike, write: Callable[[BinaryIO], object]) -> Path:
    """Write ``path`` through ``write(fh)`` (a binary file object) atomically.

    The bytes go to a temporary file in the same folder, are flushed to disk and replace
    ``path`` in one ``os.replace``: a reader sees the old file or the whole new one, never
    part of it; on any error (or interrupt) the temporary file is removed and ``path`` is
    untouched. A ``path`` that exists and is not a regular file is refused (ValueError).
    """
    path = Path(path)
    _check_target(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        # mkstemp creates 0600 files; give the result ordinary permissions (umask applies)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def save_npz(path: str | os.PathLike, **arrays: ArrayLike) -> Path:
    """Write ``arrays`` to ``path`` (an ``.npz``) atomically, with the format version.

    Object arrays are refused (they would need pickle to load).
    """
    if _NPZ_VERSION_KEY in arrays:
        raise ValueError(f"the key {_NPZ_VERSION_KEY!r} is reserved for the format version")
    clean = {}
    for key, value in arrays.items():
        arr = np.asarray(value)
        if arr.dtype == object:
            raise TypeError(f"array {key!r} has dtype object; only plain arrays can be saved")
        clean[key] = arr
    clean[_NPZ_VERSION_KEY] = np.int64(FORMAT_VERSION)
    return atomic_write(path, lambda fh: np.savez(fh, **clean))


def _check_source(path: Path, max_bytes: float) -> int:
    """Size of the regular file ``path``; FileFormatError if missing, special or too big."""
    try:
        st = path.stat()
    except FileNotFoundError:
        raise FileFormatError(path, "no such file") from None
    except OSError as exc:
        raise FileFormatError(path, f"cannot be read ({exc.strerror})") from None
    if not stat.S_ISREG(st.st_mode):
        raise FileFormatError(path, "is not a regular file")
    if st.st_size > max_bytes:
        raise FileFormatError(
            path, f"is {st.st_size} bytes, more than the load limit of {int(max_bytes)} bytes"
        )
    return st.st_size


def _check_version(path: Path, version: Any) -> int:
    try:
        v = int(np.asarray(version).item())
    except (TypeError, ValueError):
        raise FileFormatError(path, f"has an unreadable format version {version!r}") from None
    if not 0 <= v <= FORMAT_VERSION:
        raise FileFormatError(
            path, f"has format version {v}; this spil reads versions up to {FORMAT_VERSION}"
        )
    return v


def load_npz(
    path: str | os.PathLike,
    required: tuple[str, ...] = (),
    max_bytes: float = MAX_LOAD_BYTES,
) -> dict[str, np.ndarray]:
    """Load an ``.npz`` written by :func:`save_npz` (``allow_pickle=False``).

    Parameters
    ----------
    path : path
    required : tuple of str
        Keys that must be present.
    max_bytes : float
        Limit on the file size and on the members' total uncompressed size.

    Returns
    -------
    dict
        The arrays, without the format-version key.

    Raises
    ------
    FileFormatError
        Naming the file: missing, not a regular file, too large, not an ``.npz``
        (truncated, corrupted, text, JSON), pickled contents, a newer format version, or a
        missing required key.
    """
    path = Path(path)
    _check_source(path, max_bytes)
    try:
        with zipfile.ZipFile(path) as zf:
            members = zf.infolist()
        total = sum(m.file_size for m in members)
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:
        raise FileFormatError(path, f"is not an .npz archive ({exc})") from None
    if total > max_bytes:
        raise FileFormatError(
            path,
            f"would decompress to {total} bytes, more than the load limit of {int(max_bytes)} "
            "bytes (max_bytes)",
        )
    try:
        with np.load(path, allow_pickle=False) as data:
            out = {key: data[key] for key in data.files}
    except ValueError as exc:
        if "pickle" in str(exc):
            raise FileFormatError(path, "holds pickled objects, which spil never loads") from None
        raise FileFormatError(path, f"has an unreadable array ({exc})") from None
    except Exception as exc:  # zlib.error, EOFError, BadZipFile, KeyError... from the archive
        raise FileFormatError(path, f"is corrupted ({type(exc).__name__}: {exc})") from None
    version = out.pop(_NPZ_VERSION_KEY, 0)
    _check_version(path, version)
    missing = [key for key in required if key not in out]
    if missing:
        raise FileFormatError(path, f"lacks the array(s) {missing}; found {sorted(out)}")
    return out


def save_json(path: str | os.PathLike, obj: Any) -> Path:
    """Write ``obj`` as indented, strict JSON atomically.

    A ``dict`` gets the ``"format_version"`` key first. NaN and infinities become ``null``
    (strict JSON has no token for them); numpy scalars and arrays are converted.
    """
    if isinstance(obj, dict):
        if _JSON_VERSION_KEY in obj:
            raise ValueError(f"the key {_JSON_VERSION_KEY!r} is reserved for the format version")
        obj = {_JSON_VERSION_KEY: FORMAT_VERSION, **obj}
    text = json.dumps(_json_clean(obj), indent=2, sort_keys=False, allow_nan=False) + "\n"
    return atomic_write(path, lambda fh: fh.write(text.encode()))


def save_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    if not isinstance(text, str):
        raise TypeError(f"text must be a str, got {type(text).__name__}")
    data = text.encode("utf-8")
    return atomic_write(path, lambda fh: fh.write(data))


def save_figure(fig: Figure, path: str | os.PathLike, **savefig_kwargs: Any) -> Path:
    """Save the matplotlib figure ``fig`` to ``path`` atomically.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : path
        The file format is taken from its suffix (``.png``, ``.pdf``, ...) unless
        ``format=`` is given.
    **savefig_kwargs
        Passed to ``fig.savefig`` (``dpi``, ``bbox_inches``, ...).

    Returns
    -------
    Path
    """
    path = Path(path)
    fmt = savefig_kwargs.pop("format", None) or path.suffix.lstrip(".").lower()
    if not fmt:
        raise ValueError(f"cannot tell the figure format of {path}: give a suffix or format=")
    return atomic_write(path, lambda fh: fig.savefig(fh, format=fmt, **savefig_kwargs))


def load_json(path: str | os.PathLike, max_bytes: float = MAX_LOAD_BYTES) -> Any:
    """Load a JSON file written by :func:`save_json` (the format-version key removed).

    Raises
    ------
    FileFormatError
        Naming the file: missing, not a regular file, too large, not UTF-8, not JSON (also
        ``NaN``, ``Infinity`` and numbers beyond float64's range such as ``1e999``), or a
        newer format version.
    """
    path = Path(path)
    _check_source(path, max_bytes)
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise FileFormatError(
            path, f"is not UTF-8 text ({exc.reason} at byte {exc.start})"
        ) from None
    except OSError as exc:
        raise FileFormatError(path, f"cannot be read ({exc.strerror})") from None
    try:
        obj = json.loads(text, parse_constant=_refuse_constant, parse_float=_finite_float)
    except (json.JSONDecodeError, ValueError) as exc:
        raise FileFormatError(path, f"is not valid JSON ({exc})") from None
    except RecursionError:
        raise FileFormatError(path, "is nested too deeply") from None
    if isinstance(obj, dict) and _JSON_VERSION_KEY in obj:
        _check_version(path, obj.pop(_JSON_VERSION_KEY))
    return obj


def _refuse_constant(name: str):
    raise ValueError(f"{name} is not a JSON value")


def _finite_float(text: str) -> float:
    """A JSON number as a float; one beyond float64's range (``1e999``) is refused, not inf."""
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"the number {text} is beyond the range of a float")
    return value


def _json_clean(obj: Any) -> Any:
    """``obj`` with numpy values converted and non-finite floats replaced by ``None``."""
    if isinstance(obj, dict):
        out = {}
        for key, value in obj.items():
            if isinstance(key, np.generic):
                key = key.item()
            if not isinstance(key, (str, int, float, bool)) and key is not None:
                raise TypeError(f"JSON keys must be strings or numbers, got {type(key).__name__}")
            out[key] = _json_clean(value)
        return out
    if isinstance(obj, (list, tuple)):
        return [_json_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        if obj.dtype == object:
            return [_json_clean(v) for v in obj.tolist()]
        return _json_clean(obj.tolist())
    if isinstance(obj, np.generic):
        return _json_clean(obj.item())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, complex):
        raise TypeError("complex numbers are not JSON serialisable")
    if obj is None or isinstance(obj, (str, int, bool)):
        return obj
    raise TypeError(f"object of type {type(obj).__name__} is not JSON serialisable")
