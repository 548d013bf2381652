"""scripts/benchmark_gmm.py end to end with few iterations (budget: < 15 s)."""

import importlib
import json
import sys
from pathlib import Path

import pytest

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


@pytest.fixture
def benchmark_gmm():
    sys.path.insert(0, str(SCRIPTS))
    try:
        yield importlib.import_module("benchmark_gmm")
    finally:
        sys.path.remove(str(SCRIPTS))


def test_benchmark_gmm_writes_ratios_and_equal_iterates(tmp_path, benchmark_gmm):
    path = tmp_path / "gmm.json"
    result = benchmark_gmm.main(["--repeats", "1", "--n-iter", "3", "--json", str(path)])
    on_disk = json.loads(path.read_text())
    em = on_disk["em"]
    assert em["n_iter"] == 3 and em["n_points"] == 2800
    assert em["speedup_vs_previous"] == pytest.approx(em["previous_fit_s"] / em["fit_s"])
    # the previous steps are the peer: same iterates up to rounding
    assert em["max_param_diff"] < 1e-10
    assert result["em"]["fit_s"] > 0
    # the peer's steps were restored after timing
    assert benchmark_gmm.gmm_module._e_step is not benchmark_gmm.previous_e_step
