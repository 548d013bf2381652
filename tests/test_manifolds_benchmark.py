"""scripts/benchmark_manifolds.py end to end in --quick mode. Budget: < 15 s."""

import pytest

from spil.io import load_json

KEYS = {"max_on_manifold_err", "via_geodesic_err_rel", "C_m", "predict_1000_s", "predict_loop_s"}


@pytest.fixture(scope="module")
def benchmark_manifolds(import_script):
    return import_script("benchmark_manifolds")


def test_benchmark_manifolds_quick(tmp_path, benchmark_manifolds):
    json_path = tmp_path / "out.json"
    result = benchmark_manifolds.main(["--quick", "--json", str(json_path), "--out", str(tmp_path)])
    assert load_json(json_path) == result
    assert set(result) == {"sphere", "cylinder", "quaternion", "meta"}
    for name in ("sphere", "cylinder", "quaternion"):
        r = result[name]
        assert KEYS <= set(r)
        assert r["max_on_manifold_err"] < 1e-12
        assert r["via_geodesic_err_rel"] < 1e-6
        assert 0 < r["C_m"] < 0.05
        assert r["predict_1000_s"] > 0 and r["predict_loop_s"] > 0 and r["predict_1000_cpu_s"] > 0
        assert r["loop_vs_batched_max_dist"] < 1e-7  # the loop and the batch agree
        assert r["min_tangent_eigenvalue"] > 0 and r["max_normal_leak"] < 1e-12
    for name in ("figure_9_4_sphere", "figure_9_4_cylinder", "figure_manifold_orientation"):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000
