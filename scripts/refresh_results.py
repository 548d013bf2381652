"""Refresh the committed results from a run folder: the maintainer's explicit step.

The main job (``scripts/reproduce.py``) writes only into its run folder. To make a run the
new reference, this copies from it every file whose path ``results/`` already holds (JSON,
figures, tables; the main job's reduced steps write under other names, so their smoke
results are never copied over the full runs), then regenerates the README's tables
(``build_docs_tables.py --readme``). Review with ``git diff results/ README.md`` and commit.

Usage::

    python scripts/reproduce.py --out runs/refresh
    python scripts/refresh_results.py runs/refresh            # --dry-run lists the copies
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

import _bench  # noqa: F401  (the scripts' bootstrap)
import build_docs_tables

from spil.io import save_text

ROOT = Path(__file__).resolve().parents[1]


def refreshable(run: Path, results: Path) -> list[Path]:
    """The paths (relative) that ``results`` holds and ``run`` has a new version of."""
    return sorted(
        path.relative_to(results)
        for path in results.rglob("*")
        if path.is_file() and (run / path.relative_to(results)).is_file()
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("run", type=Path, help="a run folder written by reproduce.py")
    parser.add_argument("--results", type=Path, default=ROOT / "results", help=argparse.SUPPRESS)
    parser.add_argument("--readme", type=Path, default=ROOT / "README.md", help=argparse.SUPPRESS)
    parser.add_argument("--dry-run", action="store_true", help="list the copies, change nothing")
    args = parser.parse_args(argv)
    if not args.run.is_dir():
        parser.error(f"run: {args.run} is not a folder")
    if args.run.resolve() == args.results.resolve():
        parser.error("run: that is the results folder itself")
    paths = refreshable(args.run, args.results)
    if not paths:
        parser.error(f"run: {args.run} holds none of the files of {args.results}")
    for rel in paths:
        print(f"{args.run / rel} -> {args.results / rel}")
        if not args.dry_run:
            tmp = (args.results / rel).with_name(f".{rel.name}.refresh")
            shutil.copyfile(args.run / rel, tmp)
            tmp.replace(args.results / rel)
    if args.dry_run:
        return 0
    text = args.readme.read_text()
    fresh = build_docs_tables.fill_readme(text, build_docs_tables.Results(args.results))
    if fresh != text:
        save_text(args.readme, fresh)
        print(f"{args.readme}: generated tables updated")
    return 0


if __name__ == "__main__":
    sys.exit(main())
