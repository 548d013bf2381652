"""Refresh ``constraints.txt``: resolve the newest releases the declared ranges admit, run the
checks and the suite on them, and pin what passed.

The maintainer command (not part of the main job; it takes about as long as CI)::

    python scripts/refresh_constraints.py            # new venv, newest versions, suite, write
    python scripts/refresh_constraints.py --no-tests # pin without running the suite

Steps, in a new virtual environment under a temporary folder:

1. ``pip install torch==2.13.0`` (the CPU build CI installs first), then
   ``pip install -e ".[<every extra>]"`` *without* the constraints file, so pip picks the
   newest versions that ``pyproject.toml``'s ranges allow;
2. unless ``--no-tests``: ``ruff check``, ``ruff format --check`` and ``pytest -q`` in that
   environment (the same commands as ``.ci/run``); a failure leaves the file unchanged;
3. ``pip freeze --exclude-editable`` becomes the new ``constraints.txt`` (written atomically),
   with a header naming the Python version and platform it was resolved on.

A release that breaks the suite gets an upper bound in ``pyproject.toml`` with a comment
naming it; ``tests/test_constraints.py`` checks that every pin lies in the declared range
and that every declared dependency is pinned.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

import _bench  # noqa: F401  (the scripts' bootstrap)

ROOT = Path(__file__).resolve().parents[1]
CONSTRAINTS = ROOT / "constraints.txt"
TORCH = "torch==2.13.0"
HEADER = """\
# Exact versions of the last green CI run: every dependency of spil-robotics and of all its
# extras. Used by both README commands and by .ci/run (pip install -c constraints.txt ...),
# so a fresh machine installs what CI tested. Refresh: python scripts/refresh_constraints.py
# Resolved on CPython {python} ({machine}).
"""


def extras() -> list[str]:
    """Every optional-dependency group declared in ``pyproject.toml``."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    return sorted(project.get("optional-dependencies", {}))


def _run(cmd: list[str], **kwargs) -> None:
    print("+", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, cwd=ROOT, **kwargs)


def frozen_lines(freeze_output: str) -> list[str]:
    """``pip freeze`` lines as ``name==version`` pins: local version labels dropped (the
    CPU wheel's ``+cpu``: ``==2.13.0`` admits it), comments, editables and URLs skipped."""
    pins = []
    for line in freeze_output.splitlines():
        line = line.strip()
        if not line or line.startswith(("#", "-e")) or " @ " in line or "==" not in line:
            continue
        name, version = line.split("==", 1)
        pins.append(f"{name}=={version.split('+', 1)[0]}")
    return sorted(pins, key=str.lower)


def write_constraints(pins: list[str], path: Path = CONSTRAINTS) -> None:
    text = HEADER.format(python=platform.python_version(), machine=platform.machine())
    text += "".join(f"{pin}\n" for pin in pins)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--no-tests", action="store_true", help="pin without running the suite")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="spil-constraints-") as tmp:
        venv = Path(tmp) / "venv"
        _run([sys.executable, "-m", "venv", str(venv)])
        python = str(venv / "bin" / "python")
        _run([python, "-m", "pip", "install", "-q", "--upgrade", "pip"])
        _run([python, "-m", "pip", "install", "-q", TORCH])
        _run([python, "-m", "pip", "install", "-q", "-e", f".[{','.join(extras())}]"])
        if not args.no_tests:
            _run([python, "-m", "ruff", "check", "."])
            _run([python, "-m", "ruff", "format", "--check", "."])
            _run([python, "-m", "pytest", "-q"])
        freeze = subprocess.run(
            [python, "-m", "pip", "freeze", "--exclude-editable"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
    write_constraints(frozen_lines(freeze))
    print(f"wrote {CONSTRAINTS.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
