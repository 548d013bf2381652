"""scripts/benchmark_gmm.py end to end with few iterations (budget: < 20 s)."""

import json

import pytest


@pytest.fixture(scope="module")
def benchmark_gmm(import_script):
    return import_script("benchmark_gmm")


def test_benchmark_gmm_interleaves_and_counts_faults(tmp_path, benchmark_gmm):
    path = tmp_path / "gmm.json"
    argv = ["--repeats", "2", "--n-iter", "3", "--sizes", "2800", "--json", str(path)]
    result = benchmark_gmm.main(argv)
    row = json.loads(path.read_text())["sizes"]["2800"]
    assert row["n_iter"] == 3 and row["n_points"] == 2800 and row["n_components"] == 10
    for name in ("spil", "allocating", "sklearn"):
        assert row[name]["fit_s"] > 0 and row[name]["page_faults_per_fit"] >= 0
    ratio = row["sklearn_over_spil"]
    assert ratio["min"] <= ratio["median"] <= ratio["max"]
    # the work buffers change no iterate; scikit-learn's EM agrees to rounding
    assert row["max_param_diff_allocating"] == 0.0
    assert row["max_param_diff_sklearn"] < 1e-10
    fresh = row["fresh_process"]
    assert fresh["sklearn_imported"] is False
    assert set(fresh) == {"spil", "allocating", "sklearn_imported"}
    assert result["sizes"]["2800"]["spil"]["fit_s"] > 0


def test_benchmark_gmm_refuses_bad_settings(benchmark_gmm, capsys):
    for argv in (["--sizes", "100"], ["--repeats", "0"]):
        with pytest.raises(SystemExit) as info:
            benchmark_gmm.main(argv)
        assert info.value.code == 2
    assert "sizes must be among" in capsys.readouterr().err
