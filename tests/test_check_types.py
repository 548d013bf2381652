"""What fails the type check of .ci/run (scripts/check_types.py)."""

from pathlib import Path

import check_types

import spil

ROOT = Path(__file__).resolve().parents[1]


def _diag(path: str, severity: str = "error", rule: str = "reportArgumentType") -> dict:
    start = {"line": 0, "character": 0}
    return {
        "file": str(ROOT / path),
        "severity": severity,
        "message": "m",
        "rule": rule,
        "range": {"start": start, "end": start},
    }


def test_errors_in_the_package_and_unresolved_imports_anywhere_fail():
    package_error = _diag("spil/envs/core/env.py")
    script_error = _diag("scripts/experiments/imitation.py")
    script_import = _diag("scripts/benchmark_rl.py", rule="reportMissingImports")
    package_warning = _diag("spil/io.py", severity="warning", rule="reportUnsupportedDunderAll")
    got = check_types.failures([package_error, script_error, script_import, package_warning])
    assert got == [package_error, script_import]


def test_the_package_lists_exactly_its_lazy_subpackages():
    assert spil.__all__ == ["__version__", *spil._SUBPACKAGES]
    for name in spil._SUBPACKAGES:
        assert getattr(spil, name).__name__ == f"spil.{name}"
