"""Run archives: a sweep's run directory as one verifiable file, outside git.

A sweep's ``--runs-dir`` (see :mod:`spil.policy_search.sweep`) holds per-job checkpoints
and learning curves — hundreds of files that do not belong in git. :func:`write_archive`
packs the ones a resume needs into a ``.tar.gz`` whose first member, ``manifest.json``,
lists every file with its size and sha256 under a format version; :func:`extract_archive`
unpacks it into a runs directory after checking that

* the manifest has the expected format (and, optionally, equals a committed manifest),
* every member is a regular file with a plain relative path inside the target (no ``..``,
  no absolute path, no link or device), listed in the manifest exactly once, and
* every file's bytes match its recorded size and sha256 —

and writes nothing at all if any check fails. Only spil's own non-pickle formats are
archived (``.json``, ``.jsonl``, ``.npz``): SB3 ``.zip`` files (a pickled ``data`` member
beside the tensors) stay out, so a finished SB3 job is reused from its curve but an
unfinished one restarts.
:func:`export_curves` writes the learning curves of every finished job to one JSON, the
report that git does keep.
"""

from __future__ import annotations

import io
import json
import os
import tarfile
import tempfile
from pathlib import Path, PurePosixPath
from typing import BinaryIO

from spil.io import atomic_write, load_json, save_text
from spil.policy_search._files import CorruptStateError, sha256_file
from spil.policy_search.runner import CHECKPOINT_FORMAT, checkpoint_format

__all__ = [
    "ARCHIVE_FORMAT",
    "CURVES_FORMAT",
    "ARCHIVED_SUFFIXES",
    "archive_members",
    "write_archive",
    "read_manifest",
    "extract_archive",
    "export_curves",
]

ARCHIVE_FORMAT = "spil.policy_search.archive/1"
CURVES_FORMAT = "spil.policy_search.curves/1"
#: Suffixes of the files an archive carries (spil's own formats, no pickle).
ARCHIVED_SUFFIXES = (".json", ".jsonl", ".npz")
_MANIFEST = "manifest.json"


def _skipped(rel: PurePosixPath) -> bool:
    return any(part.startswith(".") or ".stale-" in part for part in rel.parts) or (
        rel.suffix not in ARCHIVED_SUFFIXES
    )


def archive_members(runs_dir: str | os.PathLike) -> list[str]:
    """Relative POSIX paths of the files :func:`write_archive` would pack, sorted.

    Hidden files (locks, temporaries), runs moved aside (``*.stale-*``) and every file
    that is not ``.json`` / ``.jsonl`` / ``.npz`` (SB3 pickles, TensorBoard logs) are left out.
    """
    root = Path(runs_dir)
    out = []
    for path in root.rglob("*"):
        if path.is_file() and not path.is_symlink():
            rel = PurePosixPath(path.relative_to(root).as_posix())
            if not _skipped(rel):
                out.append(str(rel))
    return sorted(out)


def write_archive(runs_dir: str | os.PathLike, path: str | os.PathLike) -> dict:
    """Pack ``runs_dir`` into the ``.tar.gz`` ``path`` (atomically); return its manifest.

    Raises
    ------
    ValueError
        If a checkpoint in ``runs_dir`` is not in the current format (migrate it first with
        :func:`spil.policy_search.runner.migrate_checkpoint`), or there is nothing to pack.
    """
    root = Path(runs_dir)
    members = archive_members(root)
    if not members:
        raise ValueError(f"{root} holds no run files to archive")
    old = [
        m
        for m in members
        if m.endswith("checkpoint/checkpoint.json")
        and checkpoint_format((root / m).parent) != CHECKPOINT_FORMAT
    ]
    if old:
        raise ValueError(
            f"{len(old)} checkpoint(s) in {root} are not {CHECKPOINT_FORMAT} (e.g. {old[0]}); "
            "migrate them first (spil.policy_search.runner.migrate_checkpoint)"
        )
    manifest = {
        "format": ARCHIVE_FORMAT,
        "files": [
            {"path": m, "bytes": (root / m).stat().st_size, "sha256": sha256_file(root / m)}
            for m in members
        ],
    }

    def write(out: BinaryIO) -> None:
        with tarfile.open(fileobj=out, mode="w:gz") as tar:
            data = (json.dumps(manifest, indent=1) + "\n").encode()
            info = tarfile.TarInfo(_MANIFEST)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
            for entry in manifest["files"]:
                info = tarfile.TarInfo(entry["path"])
                info.size = entry["bytes"]
                with open(root / entry["path"], "rb") as fh:
                    tar.addfile(info, fh)

    atomic_write(path, write)
    return manifest


def _plain_relative(name: str) -> bool:
    rel = PurePosixPath(name)
    return (
        bool(name)
        and not rel.is_absolute()
        and "\\" not in name
        and all(part not in ("", ".", "..") for part in name.split("/"))
    )


def read_manifest(path: str | os.PathLike) -> dict:
    """The verified-format manifest of the archive ``path`` (contents not yet checked)."""
    try:
        with tarfile.open(path, "r:gz") as tar:
            first = tar.next()
            if first is None or first.name != _MANIFEST or not first.isfile():
                raise CorruptStateError(f"{path}: the first member is not {_MANIFEST}")
            handle = tar.extractfile(first)
            if handle is None:
                raise CorruptStateError(f"{path}: {_MANIFEST} cannot be read")
            manifest = json.loads(handle.read())
    except (tarfile.TarError, OSError, json.JSONDecodeError, EOFError) as exc:
        raise CorruptStateError(f"{path} is not a readable run archive: {exc}") from None
    found = manifest.get("format") if isinstance(manifest, dict) else None
    if found != ARCHIVE_FORMAT:
        raise CorruptStateError(f"{path}: manifest format {found!r} is not {ARCHIVE_FORMAT}")
    return manifest


def extract_archive(
    path: str | os.PathLike,
    runs_dir: str | os.PathLike,
    *,
    expected_manifest: str | os.PathLike | dict | None = None,
) -> dict:
    """Verify the archive ``path`` and unpack it into ``runs_dir``.

    Everything is checked (see the module docstring) in a temporary directory next to
    ``runs_dir`` before a single file is moved into place. A file already present in
    ``runs_dir`` with the same bytes is left alone; one with other bytes is a conflict
    (ValueError: the runs directory holds other results; extract elsewhere).

    Parameters
    ----------
    expected_manifest : path or dict, optional
        A manifest (e.g. the committed ``results/policy_search_runs_manifest.json``) the
        archive's own manifest must equal.

    Returns
    -------
    dict
        ``{"manifest": ..., "written": [...], "unchanged": [...]}``.

    Raises
    ------
    CorruptStateError
        For any failed check of the archive.
    """
    manifest = read_manifest(path)
    if expected_manifest is not None:
        want = (
            expected_manifest
            if isinstance(expected_manifest, dict)
            else load_json(expected_manifest)
        )
        if want != manifest:
            raise CorruptStateError(f"{path}: its manifest differs from the expected one")
    listed = _listed_files(path, manifest)
    root = Path(runs_dir)
    root.mkdir(parents=True, exist_ok=True)
    written, unchanged = [], []
    with tempfile.TemporaryDirectory(prefix=".extract-", dir=root) as staging:
        staging = Path(staging)
        _stage_members(path, listed, staging)
        conflicts = [
            n
            for n in listed
            if (root / n).exists() and sha256_file(root / n) != listed[n]["sha256"]
        ]
        if conflicts:
            raise ValueError(
                f"{root} already holds {len(conflicts)} file(s) that differ from the archive "
                f"(e.g. {conflicts[0]}); extract into another --runs-dir"
            )
        for name in sorted(listed):
            if (root / name).exists():
                unchanged.append(name)
                continue
            (root / name).parent.mkdir(parents=True, exist_ok=True)
            os.replace(staging / name, root / name)
            written.append(name)
    return {"manifest": manifest, "written": written, "unchanged": unchanged}


def _listed_files(path: str | os.PathLike, manifest: dict) -> dict[str, dict]:
    """The manifest's entries by path, after checking each is a plain path of a carried type."""
    files = manifest.get("files")
    if not isinstance(files, list):
        raise CorruptStateError(f"{path}: manifest has no file list")
    listed: dict[str, dict] = {}
    for entry in files:
        name = entry.get("path") if isinstance(entry, dict) else None
        if not isinstance(name, str) or not _plain_relative(name) or name in listed:
            raise CorruptStateError(f"{path}: manifest entry {entry!r} is not a plain path")
        if _skipped(PurePosixPath(name)):
            raise CorruptStateError(f"{path}: {name!r} is not a file type an archive carries")
        listed[name] = entry
    return listed


def _stage_members(path: str | os.PathLike, listed: dict[str, dict], staging: Path) -> None:
    """Unpack every member into ``staging``, checking it is a listed regular file (once) of
    the recorded size and sha256, and that no listed file is missing."""
    seen = set()
    with tarfile.open(path, "r:gz") as tar:
        for index, member in enumerate(tar):
            name = member.name
            if index == 0:  # the manifest, read and checked by read_manifest
                continue
            if not member.isfile() or name not in listed or name in seen:
                raise CorruptStateError(
                    f"{path}: member {name!r} is not a regular file listed once in the manifest"
                )
            seen.add(name)
            entry = listed[name]
            source = tar.extractfile(member)
            if member.size != entry["bytes"] or source is None:
                raise CorruptStateError(f"{path}: {name} has the wrong size")
            dest = staging / name
            dest.parent.mkdir(parents=True, exist_ok=True)
            with source as src, open(dest, "wb") as dst:
                while chunk := src.read(1 << 20):
                    dst.write(chunk)
            if sha256_file(dest) != entry["sha256"]:
                raise CorruptStateError(f"{path}: {name} does not match its sha256")
    missing = sorted(set(listed) - seen)
    if missing:
        raise CorruptStateError(f"{path}: {len(missing)} listed file(s) missing: {missing[0]}")


def export_curves(runs_dir: str | os.PathLike, path: str | os.PathLike) -> dict:
    """Write the learning curves of every finished job in ``runs_dir`` to one JSON.

    Layout: ``{"format", "runs": {"<problem>/<method>/seed_<s>": {"rollouts", "cost",
    "wall_s"}}}`` (variant-study jobs under ``variant_study/<problem>/<label>/...``).
    """
    root = Path(runs_dir)
    runs = {}
    for curve_path in sorted(root.rglob("curve.json")):
        rel = curve_path.parent.relative_to(root).as_posix()
        if _skipped(PurePosixPath(rel + "/curve.json")) or rel.endswith("/sb3"):
            continue
        curve = load_json(curve_path)
        if not curve.get("complete"):
            continue
        runs[rel] = {k: curve[k] for k in ("rollouts", "cost", "wall_s") if k in curve}
    out = {"format": CURVES_FORMAT, "runs": runs}
    # One run per line: compact, yet diffs stay per run.
    lines = ",\n".join(
        f"{json.dumps(k)}: {json.dumps(v, separators=(',', ':'), allow_nan=False)}"
        for k, v in runs.items()
    )
    save_text(path, f'{{"format": {json.dumps(CURVES_FORMAT)}, "runs": {{\n{lines}\n}}}}\n')
    return out
