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


def test_package_errors_and_unresolved_first_party_imports_fail():
    package_error = _diag("spil/envs/core/env.py")
    script_error = _diag("scripts/experiments/imitation.py")
    first_party = _diag("scripts/benchmark_rl.py", rule="reportMissingImports")
    first_party["message"] = 'Import "spil.envs.core.env" could not be resolved'
    bootstrap = _diag("scripts/benchmark_rl.py", rule="reportMissingImports")
    bootstrap["message"] = 'Import "_bench" could not be resolved'
    optional_peer = _diag("scripts/tune_sb3.py", rule="reportMissingImports")
    optional_peer["message"] = 'Import "optuna" could not be resolved'
    package_warning = _diag("spil/io.py", severity="warning", rule="reportUnsupportedDunderAll")
    diagnostics = [package_error, script_error, first_party, bootstrap, optional_peer]
    got = check_types.failures([*diagnostics, package_warning])
    assert got == [package_error, first_party, bootstrap]


def test_the_package_lists_exactly_its_lazy_subpackages():
    assert spil.__all__ == ["__version__", *spil._SUBPACKAGES]
    for name in spil._SUBPACKAGES:
        assert getattr(spil, name).__name__ == f"spil.{name}"
