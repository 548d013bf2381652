"""The type check of ``.ci/run``: pyright (basic mode, the ``[tool.pyright]`` table of
pyproject.toml) over the package and the scripts, in one run.

It fails on

* any pyright error in ``spil/`` (the public API and everything behind it, its optional
  imports included: the test extra installs them), and
* any first-party import pyright cannot resolve, anywhere it looked (``spil.*``, the
  scripts' ``_bench`` and ``experiments.*``).

The scripts' other diagnostics (loose types in experiment code, and imports of peers that
only the ``bench`` extra installs, such as ``panda_gym`` or ``optuna``) are counted and
printed but do not fail the check. Usage::

    python scripts/check_types.py            # what CI runs
    python scripts/check_types.py --verbose  # also list the scripts' diagnostics
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import _bench  # noqa: F401  (the scripts' bootstrap: BLAS threads, sys.path)

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "spil"
UNRESOLVED = {"reportMissingImports", "reportMissingModuleSource"}
FIRST_PARTY = ("spil", "_bench", "_runs", "experiments")
_IMPORT = re.compile(r'Import "([\w.]+)"')


def _first_party(d: dict) -> bool:
    found = _IMPORT.search(d["message"])
    return found is not None and found.group(1).split(".")[0] in FIRST_PARTY


def failures(diagnostics: list[dict]) -> list[dict]:
    """The diagnostics that fail the check: errors in the package, unresolved imports."""
    out = []
    for d in diagnostics:
        in_package = Path(d["file"]).resolve().is_relative_to(PACKAGE)
        unresolved = d.get("rule") in UNRESOLVED and _first_party(d)
        if unresolved or (in_package and d["severity"] == "error"):
            out.append(d)
    return out


def _line(d: dict) -> str:
    start = d["range"]["start"]
    where = f"{Path(d['file']).resolve().relative_to(ROOT)}:{start['line'] + 1}"
    return f"{where}: {d['severity']}: {d['message']} ({d.get('rule', '')})"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--verbose", action="store_true", help="list the scripts' diagnostics")
    args = parser.parse_args(argv)
    pyright = shutil.which("pyright")
    if pyright is None:
        parser.error("pyright is not installed (pip install -e '.[test]')")
    run = subprocess.run(
        [pyright, "--outputjson", "spil", "scripts"], cwd=ROOT, capture_output=True, text=True
    )
    try:
        report = json.loads(run.stdout)
    except json.JSONDecodeError:
        print(run.stdout, run.stderr, sep="\n", file=sys.stderr)
        return 2
    diagnostics = report.get("generalDiagnostics", [])
    failed = failures(diagnostics)
    others = [d for d in diagnostics if d not in failed and d["severity"] == "error"]
    for d in failed + (others if args.verbose else []):
        print(_line(d))
    rules = Counter(d.get("rule", "") for d in others)
    print(
        f"pyright: {len(failed)} failing (errors in spil/, unresolved first-party imports); "
        f"{len(others)} other script errors {dict(rules.most_common(4))}; "
        f"{report['summary']['filesAnalyzed']} files"
    )
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
