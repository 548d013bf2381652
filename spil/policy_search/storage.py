"""Where sweep jobs keep their files: a local or shared folder, or an fsspec URL.

A :class:`~spil.policy_search.sweep.Job`'s ``root`` is either a path — local, or a folder
every node of a cluster mounts (NFS, a cluster file system), used in place — or a URL that
:mod:`fsspec` understands (``s3://bucket/runs``, ``gs://...``, ``file:///shared/runs``,
``memory://runs`` in one process). For a URL the job runs in a node-local scratch
directory (:func:`scratch_dir`): :func:`staged` downloads the job's directory into it
first (so a retried or resumed job continues from the shared copy, whichever node it lands
on), :func:`upload` copies it back after every checkpoint and at the end — the pointer
files (``checkpoint.json``, ``curve.json``) last, so a reader never finds a pointer naming
a file not yet uploaded — and the scratch copy is removed afterwards. Locks and temporary
files stay local; two sweeps must not share one URL at the same time (there is no lock
across nodes). fsspec is an optional dependency (``pip install fsspec`` plus the protocol's
package, e.g. ``s3fs``; the ``ray`` extra brings it); plain paths need nothing.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path, PurePosixPath
from typing import Any

__all__ = ["is_url", "join", "filesystem", "download", "upload", "staged", "scratch_dir"]

#: Files written last on upload: they name the others.
_POINTERS = ("checkpoint.json", "curve.json")


def is_url(root: str | os.PathLike) -> bool:
    """``True`` for ``scheme://...`` (an fsspec URL), ``False`` for a path."""
    return isinstance(root, str) and "://" in root


def join(root: str, *parts: str) -> str:
    """``root`` joined with ``parts`` by ``/`` (for URLs)."""
    return "/".join([root.rstrip("/"), *(str(p).strip("/") for p in parts)])


def filesystem(url: str) -> tuple[Any, str]:
    """``(fs, path)`` of an fsspec URL; ImportError naming fsspec if it is missing."""
    try:
        import fsspec
    except ImportError as exc:
        raise ImportError(
            f"a job root given as a URL ({url!r}) needs fsspec: pip install fsspec "
            "(and the protocol's package, e.g. s3fs)"
        ) from exc
    fs, path = fsspec.core.url_to_fs(url)
    return fs, path


def _local_files(directory: Path) -> list[PurePosixPath]:
    out = []
    for path in directory.rglob("*"):
        rel = PurePosixPath(path.relative_to(directory).as_posix())
        if path.is_file() and not any(part.startswith(".") for part in rel.parts):
            out.append(rel)
    # Pointers last, deepest first among them: they name the other files.
    return sorted(out, key=lambda r: (r.name in _POINTERS, -len(r.parts), str(r)))


def upload(local_dir: str | os.PathLike, url: str) -> int:
    """Copy ``local_dir``'s files (not hidden ones) to ``url``; pointers last. Files count."""
    fs, base = filesystem(url)
    local_dir = Path(local_dir)
    files = _local_files(local_dir)
    for rel in files:
        target = f"{base.rstrip('/')}/{rel}"
        fs.makedirs(target.rsplit("/", 1)[0], exist_ok=True)
        fs.put_file(str(local_dir / rel), target)
    # Files deleted locally (superseded state files) are deleted remotely too.
    keep = {f"{base.rstrip('/')}/{rel}" for rel in files}
    if fs.exists(base):
        for remote in fs.find(base):
            if remote not in keep and PurePosixPath(remote).name.startswith("state_"):
                fs.rm_file(remote)
    return len(files)


def download(url: str, local_dir: str | os.PathLike) -> int:
    """Copy the files under ``url`` (if any) into ``local_dir``. Files count."""
    fs, base = filesystem(url)
    local_dir = Path(local_dir)
    if not fs.exists(base):
        return 0
    count = 0
    base = base.rstrip("/")
    for remote in fs.find(base):
        rel = PurePosixPath(remote[len(base) :].lstrip("/"))
        if not rel.parts or any(part in ("..", "") or part.startswith(".") for part in rel.parts):
            continue
        dest = local_dir / rel
        dest.parent.mkdir(parents=True, exist_ok=True)
        fs.get_file(remote, str(dest))
        count += 1
    return count


@contextlib.contextmanager
def staged(url: str, local_dir: str | os.PathLike) -> Iterator[Path]:
    """``local_dir`` filled from ``url``, uploaded back on exit (error or not) and removed."""
    local = Path(local_dir)
    local.mkdir(parents=True, exist_ok=True)
    try:
        download(url, local)
        try:
            yield local
        finally:
            upload(local, url)
    finally:
        shutil.rmtree(local, ignore_errors=True)


def scratch_dir() -> Path:
    """A fresh node-local directory (under ``$SPIL_SCRATCH`` or the system temp dir)."""
    return Path(tempfile.mkdtemp(prefix="spil-job-", dir=os.environ.get("SPIL_SCRATCH") or None))
