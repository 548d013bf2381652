"""scripts/benchmark_adaptation.py end to end in --quick mode. Budget: < 10 s."""

from pathlib import Path

import numpy as np
import pytest

from spil.io import load_json

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"
CASES = {"cshape_start", "cshape_mid", "cshape_end", "jshape_pos_vel"}


@pytest.fixture(scope="module")
def benchmark_adaptation(import_script):
    return import_script("benchmark_adaptation")


def test_benchmark_adaptation_quick(tmp_path, benchmark_adaptation):
    json_path = tmp_path / "out.json"
    result = benchmark_adaptation.main(
        ["--quick", "--json", str(json_path), "--out", str(tmp_path)]
    )
    assert load_json(json_path) == result
    assert set(result["cases"]) == CASES
    for case, methods in result["cases"].items():
        assert set(methods) == {"promp", "kmp", "sp_kl"}
        for metrics in methods.values():
            keys = {"via_pos_err_rel", "fidelity_outside"}
            if case == "jshape_pos_vel":
                keys.add("via_vel_err_rel")
            assert set(metrics) == keys
            assert all(np.isfinite(v) and v >= 0 for v in metrics.values())
        sp = methods["sp_kl"]
        assert sp["via_pos_err_rel"] < 1e-3 and sp.get("via_vel_err_rel", 0.0) < 1e-3
        assert sp["fidelity_outside"] < min(
            methods["promp"]["fidelity_outside"], methods["kmp"]["fidelity_outside"]
        )
    online = result["online"]
    assert online["n_ref"] == 200
    assert online["add_via_point_s"] > 0 and online["refit_s"] > 0
    assert online["update_vs_refit_max_abs_diff_mm"] < 1e-6
    transfer = result["transfer"]
    assert transfer["covariances_spd"] and transfer["kernel"] == "linear"
    # low-variance end landmarks land on target (thin-plate spline with small smoothing)
    assert max(transfer["landmark_err_rel"]) < 1e-2
    assert transfer["bending_energy"] > 0  # the anchors make the warp non-affine
    for name in (
        "figure_9_2_adaptation",
        "figure_9_2_adaptation_protocol",
        "figure_9_3_adaptation",
        "figure_12_1_transfer",
    ):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000


def _files(root: Path) -> dict:
    return {p: p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()}


def test_protocol_cases_use_the_lasa_selection(tmp_path, monkeypatch, benchmark_adaptation):
    """Figure 9.2 under the LASA protocol: the parameters are the protocol's own selection
    on the CShape (re-run here), every via-point is met by SP; and a run without --json
    and --out writes nothing, neither where it runs nor in the repository's results/."""
    from experiments import lasa as benchmark_lasa

    results = SCRIPTS.parent / "results"
    before = _files(results)
    monkeypatch.chdir(tmp_path)
    result = benchmark_adaptation.main(["--quick"])
    assert list(tmp_path.rglob("*")) == [] and _files(results) == before
    protocol = result["protocol"]["cshape"]
    assert set(protocol["cases"]) == {"cshape_start", "cshape_mid", "cshape_end"}
    demos = benchmark_lasa.load_lasa("CShape", n_points=100)
    assert protocol["folds"] == demos.n_demos
    for name in ("promp", "kmp", "sp_kl"):
        assert protocol["params"][name] == benchmark_lasa.select_params(name, demos)
    for case in protocol["cases"].values():
        assert case["sp_kl"]["via_pos_err_rel"] < 1e-3
        assert all(np.isfinite(m["fidelity_outside"]) for m in case.values())
