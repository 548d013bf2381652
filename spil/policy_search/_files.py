"""File safety of run directories: one writer per directory, confined names, checksums.

* :class:`DirectoryLock` — an exclusive, non-blocking ``flock`` on ``<dir>/.lock``. The
  kernel drops it when the process dies (``kill -9`` included), so a stale lock never
  blocks the next run; a second live run in the same directory fails at once with
  :class:`RunDirectoryBusy` instead of racing the first one.
* :func:`confined_file` — a file name read from a checkpoint may only name a plain file
  *inside* its directory (no ``..``, no separators, no absolute path).
* :func:`sha256_file` / :func:`sha256_json` — checksums recorded next to a state so that a
  modified or corrupted state is refused instead of resumed.
* :func:`remove_orphans` — temporary files of interrupted atomic writes
  (``.<name>.*.tmp``, ``.<stem>.tmp.zip``) and state files no pointer names, left behind by
  a killed run; removed by the next run once it holds the lock.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

__all__ = [
    "RunDirectoryBusy",
    "CorruptStateError",
    "DirectoryLock",
    "confined_file",
    "sha256_file",
    "sha256_json",
    "remove_orphans",
]

LOCK_NAME = ".lock"
#: Directories this process holds the lock of, with their nesting depth.
_HELD: dict[str, int] = {}


class RunDirectoryBusy(RuntimeError):
    """Another live process holds the lock of a run directory."""


class CorruptStateError(ValueError):
    """A stored state does not match its recorded checksum (modified or corrupted)."""


class DirectoryLock:
    """Exclusive lock of ``directory`` for the lifetime of a ``with`` block.

    Parameters
    ----------
    directory : path
        Created if missing. The lock file ``.lock`` holds the owner's pid (informative only:
        the ``flock`` is what excludes).

    Raises
    ------
    RunDirectoryBusy
        On entry, if another process holds the lock.

    Notes
    -----
    Re-entrant within a process: a nested lock of a directory this process already holds
    (a CLI that locks its ``--out`` around a library call locking the same directory)
    succeeds and releases nothing on exit.
    """

    def __init__(self, directory: str | os.PathLike) -> None:
        self.directory = Path(directory)
        self._fd: int | None = None
        self._nested = False

    def __enter__(self) -> DirectoryLock:
        self.directory.mkdir(parents=True, exist_ok=True)
        key = str(self.directory.resolve())
        if key in _HELD:  # this process holds it already (e.g. a CLI around a library call)
            _HELD[key] += 1
            self._nested = True
            return self
        path = self.directory / LOCK_NAME
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            import fcntl

            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            try:
                owner = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            finally:
                os.close(fd)
            raise RunDirectoryBusy(
                f"{self.directory} is in use by another run (pid {owner}); wait for it to "
                "finish or use another output directory"
            ) from None
        except BaseException:
            os.close(fd)
            raise
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        _HELD[key] = 1
        return self

    def __exit__(self, *exc: object) -> None:
        key = str(self.directory.resolve())
        if self._nested:
            _HELD[key] -= 1
            self._nested = False
            return
        if self._fd is not None:
            _HELD.pop(key, None)
            os.close(self._fd)  # closing releases the flock
            self._fd = None


def confined_file(directory: str | os.PathLike, name: object, what: str) -> Path:
    """``directory / name`` after checking ``name`` is a plain file name inside it.

    Raises
    ------
    ValueError
        If ``name`` is not a string, is empty, hidden, contains a path separator or ``..``,
        or resolves outside ``directory`` (e.g. through a symlink).
    """
    directory = Path(directory)
    bad = (
        not isinstance(name, str)
        or not name
        or name.startswith(".")
        or "/" in name
        or "\\" in name
        or "\x00" in name
        or Path(name).is_absolute()
    )
    if not bad:
        path = directory / name
        bad = path.resolve().parent != directory.resolve()
    if bad:
        raise ValueError(
            f"{directory}: {what} {name!r} is not a plain file name inside the directory; "
            "refusing to read or delete outside it"
        )
    return path


def sha256_file(path: str | os.PathLike, n_bytes: int | None = None) -> str:
    """Hex sha256 of a file (of its first ``n_bytes`` bytes if given)."""
    digest = hashlib.sha256()
    left = n_bytes
    with open(path, "rb") as fh:
        while left is None or left > 0:
            chunk = fh.read(1 << 20 if left is None else min(1 << 20, left))
            if not chunk:
                break
            digest.update(chunk)
            if left is not None:
                left -= len(chunk)
    if left:
        raise CorruptStateError(f"{path} is shorter than its recorded {n_bytes} bytes")
    return digest.hexdigest()


def sha256_json(obj: Any) -> str:
    """Hex sha256 of ``obj``'s canonical JSON (sorted keys, no spaces)."""
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def remove_orphans(
    directory: str | os.PathLike, keep: Iterable[str] = (), state_glob: str | None = None
) -> list[str]:
    """Delete leftovers of an interrupted run; call it holding the directory's lock.

    Removes the temporary files of interrupted atomic writes (hidden names ending in
    ``.tmp`` or ``.tmp.zip``) and, if ``state_glob`` is given, every file matching it whose
    name is not in ``keep``.

    Returns
    -------
    list of str
        The names removed.
    """
    directory = Path(directory)
    keep = set(keep)
    removed = []
    if not directory.is_dir():
        return removed
    for path in directory.iterdir():
        name = path.name
        temporary = name.startswith(".") and (name.endswith(".tmp") or name.endswith(".tmp.zip"))
        stale = state_glob is not None and path.match(state_glob) and name not in keep
        if (temporary or stale) and path.is_file() and not path.is_symlink():
            path.unlink()
            removed.append(name)
    return sorted(removed)
