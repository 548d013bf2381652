"""File safety of run directories: one writer per directory, confined names, checksums.

* :class:`DirectoryLock` — an exclusive, non-blocking ``flock`` on ``<dir>/.lock``, opened
  with ``O_NOFOLLOW`` (created with ``O_EXCL``), so a planted symlink or a file that is not
  a lock is refused, never written through. The kernel drops the ``flock`` when the process
  dies (``kill -9`` included), so a stale lock never blocks the next run; a second live run
  in the same directory — another process or another thread of this one — fails at once
  with :class:`RunDirectoryBusy` instead of racing the first one.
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
import re
import stat
import threading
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
#: Largest lock file read (a pid and a newline); anything longer is not a lock file.
_LOCK_BYTES = 32
#: Directories this process holds the lock of: ``key -> [owning thread id, nesting depth]``.
_HELD: dict[str, list[int]] = {}
_HELD_GUARD = threading.Lock()


class RunDirectoryBusy(RuntimeError):
    """Another live process, or another thread of this one, holds a run directory's lock."""


class CorruptStateError(ValueError):
    """A stored state does not match its recorded checksum (modified or corrupted)."""


def _open_lock_file(path: Path) -> int:
    """A descriptor of the lock file ``path``, created if missing, never through a link.

    ``O_CREAT | O_EXCL | O_NOFOLLOW`` creates it only where nothing stands; an existing one
    (a finished or killed run's) is reopened with ``O_NOFOLLOW`` and accepted only if it is
    a regular file with one link holding at most a pid. A symlink, a hard link to another
    file, a directory or a file with other content is refused before a byte is written.
    """
    flags = os.O_RDWR | os.O_NOFOLLOW | os.O_CLOEXEC
    try:
        return os.open(path, flags | os.O_CREAT | os.O_EXCL, 0o644)
    except FileExistsError:
        pass
    try:
        fd = os.open(path, flags | os.O_NONBLOCK)
    except OSError as exc:  # ELOOP: a symlink; EISDIR, ENXIO (a fifo, socket), ...
        raise RunDirectoryBusy(
            f"{path} is not a lock file ({os.strerror(exc.errno or 0)}): refusing to "
            "open or write it; remove it if it is yours"
        ) from None
    try:
        info = os.fstat(fd)
        text = os.pread(fd, _LOCK_BYTES + 1, 0)
        if (
            not stat.S_ISREG(info.st_mode)
            or info.st_nlink != 1
            or len(text) > _LOCK_BYTES
            or not re.fullmatch(rb"(\d+\n?)?", text)
        ):
            raise RunDirectoryBusy(
                f"{path} exists and is not a lock file (a link, or other content): "
                "refusing to write it; remove it if it is yours"
            )
    except BaseException:
        os.close(fd)
        raise
    return fd


class DirectoryLock:
    """Exclusive lock of ``directory`` for the lifetime of a ``with`` block.

    Parameters
    ----------
    directory : path
        Created if missing. The lock file ``.lock`` holds the owner's pid (informative only:
        the ``flock`` is what excludes; the kernel drops it when its holder dies, so a lock
        left by a ``kill -9`` never blocks the next run).

    Raises
    ------
    RunDirectoryBusy
        On entry, if another process or another thread of this process holds the lock, or
        if ``.lock`` is a symlink or an existing file that is not a lock file.

    Notes
    -----
    Re-entrant within a thread: a nested lock of a directory the same thread holds (a CLI
    that locks its ``--out`` around a library call locking the same directory) succeeds and
    releases nothing on exit. Every other thread is refused as another process is.
    """

    def __init__(self, directory: str | os.PathLike) -> None:
        self.directory = Path(directory)
        self._fd: int | None = None
        self._key: str | None = None
        self._nested = False

    def __enter__(self) -> DirectoryLock:
        self.directory.mkdir(parents=True, exist_ok=True)
        key = str(self.directory.resolve())
        me = threading.get_ident()
        with _HELD_GUARD:
            held = _HELD.get(key)
            if held is not None:
                if held[0] != me:
                    raise RunDirectoryBusy(
                        f"{self.directory} is in use by another thread of this process "
                        f"(pid {os.getpid()}); use another output directory"
                    )
                held[1] += 1
                self._key, self._nested = key, True
                return self
            self._fd = self._acquire()
            _HELD[key] = [me, 1]
            self._key = key
        return self

    def _acquire(self) -> int:
        import fcntl

        fd = _open_lock_file(self.directory / LOCK_NAME)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            try:
                owner = os.pread(fd, _LOCK_BYTES, 0).decode(errors="replace").strip() or "?"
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
        return fd

    def __exit__(self, *exc: object) -> None:
        if self._key is None:
            return
        with _HELD_GUARD:
            if self._nested:
                _HELD[self._key][1] -= 1
                self._nested = False
            else:
                _HELD.pop(self._key, None)
                if self._fd is not None:
                    os.close(self._fd)  # closing releases the flock
                    self._fd = None
            self._key = None


def confined_file(directory: str | os.PathLike, name: object, what: str) -> Path:
    """``directory / name`` after checking ``name`` is a plain file name inside it.

    Raises
    ------
    ValueError
        If ``name`` is not a string, is empty, hidden, contains a path separator or ``..``,
        or resolves outside ``directory`` (e.g. through a symlink).
    """
    directory = Path(directory)
    if not isinstance(name, str):
        name = repr(name)  # refused below: a file name from a pointer must be a string
        bad = True
    else:
        bad = False
    bad = (
        bad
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
