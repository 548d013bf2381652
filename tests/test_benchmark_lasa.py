"""scripts/benchmark_lasa.py: schema, selection by the protocol, metrics against references."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cvxpy")
pytest.importorskip("dtaidistance")

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def _load():
    sys.path.insert(0, str(SCRIPTS))
    spec = importlib.util.spec_from_file_location("benchmark_lasa", SCRIPTS / "benchmark_lasa.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


bench = _load()


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """One shape, 2 folds and the first 2 (stage 1) / 2 (stage 2) candidates of every grid."""
    out = tmp_path_factory.mktemp("lasa")
    grids = (bench.MEAN_GRID, bench.COV_GRID)
    saved = [dict(g) for g in grids]
    for grid in grids:
        for name in grid:
            grid[name] = grid[name][:2]
    try:
        argv = ["--shapes", "CShape", "--folds", "2", "--repeats", "1"]
        result = bench.main([*argv, "--json", str(out / "b.json"), "--out", str(out)])
    finally:
        for grid, old in zip(grids, saved):
            grid.update(old)
    return result, out


def test_schema_and_files(run):
    result, out = run
    on_disk = json.loads((out / "b.json").read_text())
    assert set(on_disk) == {"format_version", "protocol", "shapes", "summary"}
    assert (out / "benchmark_lasa.png").stat().st_size > 10_000
    rows = on_disk["shapes"]["CShape"]
    assert list(rows) == ["promp", "kmp", "lpvds", "sp_kl", "sp_rkl"]
    for name, row in rows.items():
        assert {"C_m", "C_cov", "fit_s", "predict_s", "params", "rmse", "dtw"} <= set(row)
        assert row["C_m"] > 0 and row["fit_s"] > 0 and row["predict_s"] > 0
        assert (row["C_cov"] is None) == (name == "lpvds")
        np.testing.assert_allclose(row["rmse"], row["C_m"] / np.sqrt(bench.N_REF))
    summary = on_disk["summary"]
    assert set(summary) == set(rows)
    assert sum(s["wins_C_m"] for s in summary.values()) == 1
    assert summary["lpvds"]["median_C_cov"] is None
    for s in summary.values():
        assert {"median_C_m", "wins_C_m", "median_C_cov", "wins_C_cov"} <= set(s)
    assert on_disk["protocol"]["folds"] == 2
    budget = on_disk["protocol"]["budget"]
    assert len({b["stage1"] for b in budget.values()}) == 1  # same budget for every method


def test_selection_is_the_argmin_of_the_held_out_scores(run):
    result, _ = run
    for name, row in result["shapes"]["CShape"].items():
        stage1 = row["selection"]["stage1"]
        assert [c["params"] for c in stage1] == bench.MEAN_GRID[name][:2]
        best = min(stage1, key=lambda c: c["cv_rmse"])["params"]
        assert all(row["params"][k] == v for k, v in best.items())
        stage2 = row["selection"]["stage2"]
        if stage2:
            best2 = min(stage2, key=lambda c: c["cv_nll"])["params"]
            assert all(row["params"][k] == v for k, v in best2.items())


def test_reported_c_m_is_reproduced_from_the_chosen_parameters(run):
    """Refit SP-KL with the reported parameters on the full reference: same C_m."""
    from spil.imitation.data import load_lasa
    from spil.imitation.estimator import StructuredPredictionEstimator
    from spil.imitation.gmr import fit_reference
    from spil.imitation.metrics import mean_error

    result, _ = run
    row = result["shapes"]["CShape"]["sp_kl"]
    demos = load_lasa("CShape", n_points=bench.N_DEMO_POINTS)
    ref = fit_reference(demos, n_components=bench.N_STATES, n_points=bench.N_REF).in_seconds()
    means, _ = StructuredPredictionEstimator(**row["params"]).fit(ref).predict(ref.inputs)
    np.testing.assert_allclose(mean_error(means, ref.means), row["C_m"], rtol=1e-10)


def _dtw_reference(a: np.ndarray, b: np.ndarray) -> float:
    """Plain dynamic programme: sqrt of the least summed squared Euclidean costs."""
    cost = np.sum((a[:, None] - b[None]) ** 2, axis=2)
    acc = np.full((len(a) + 1, len(b) + 1), np.inf)
    acc[0, 0] = 0.0
    for i in range(1, len(a) + 1):
        for j in range(1, len(b) + 1):
            acc[i, j] = cost[i - 1, j - 1] + min(acc[i - 1, j], acc[i, j - 1], acc[i - 1, j - 1])
    return float(np.sqrt(acc[-1, -1]))


def test_dtw_metric_matches_a_plain_dynamic_programme():
    from spil.imitation.data import Demonstrations

    rng = np.random.default_rng(0)
    demos = Demonstrations([np.cumsum(rng.standard_normal((n, 2)), axis=0) for n in (17, 23)])
    path = np.cumsum(rng.standard_normal((20, 2)), axis=0)
    expected = np.mean([_dtw_reference(path, d) for d in demos.positions])
    np.testing.assert_allclose(bench.dtw_to_demos(path, demos), expected, rtol=1e-9)
    # a path identical to every demonstration has distance 0
    same = Demonstrations([path, path])
    assert bench.dtw_to_demos(path, same) == pytest.approx(0.0, abs=1e-12)


def test_summary_counts_wins_and_pairwise():
    def row(c_m, c_cov):
        return {"C_m": c_m, "C_cov": c_cov, "rmse": c_m, "dtw": c_m}

    table = {
        "A": {"x": row(1.0, 2.0), "y": row(2.0, 1.0), "z": row(3.0, None)},
        "B": {"x": row(5.0, 1.0), "y": row(4.0, 3.0), "z": row(0.5, None)},
        "C": {"x": row(1.0, 1.0), "y": row(3.0, 2.0), "z": row(2.0, None)},
    }
    s = bench.summarize(table)
    assert [s[m]["wins_C_m"] for m in "xyz"] == [2, 0, 1]
    assert [s[m]["wins_C_cov"] for m in "xy"] == [2, 1]
    assert s["z"]["wins_C_cov"] is None and s["z"]["median_C_cov"] is None
    assert s["x"]["median_C_m"] == 1.0
    assert s["x"]["beats_C_m"] == {"y": 2, "z": 2}


def test_bad_arguments_are_named():
    with pytest.raises(SystemExit):
        bench.main(["--shapes", "NoSuchShape"])
    with pytest.raises(SystemExit):
        bench.main(["--folds", "9"])


def test_manifold_kappa_selection_is_the_argmin_of_held_out_errors():
    """benchmark_manifolds chooses kappa by the same leave-one-demonstration-out rule."""
    spec = importlib.util.spec_from_file_location(
        "benchmark_manifolds", SCRIPTS / "benchmark_manifolds.py"
    )
    manifolds_bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(manifolds_bench)
    from spil.imitation.manifolds import ManifoldStructuredPredictionEstimator, Sphere
    from spil.imitation.manifolds.demos import sphere_u_demos

    sphere = Sphere(2, radius=1.0)
    t, p = sphere_u_demos(sphere, n_points=30, n_demos=3)
    grid = (25.0, 200.0)
    chosen = manifolds_bench.select_kappa(sphere, t, p, n_ref=40, n_components=3, grid=grid)
    assert chosen["grid"] == list(grid) and chosen["folds"] == 3
    scores = chosen["cv_rmse_rel"]
    assert chosen["kappa"] == grid[int(np.argmin(scores))]
    # the 25.0 candidate's score, recomputed fold by fold
    import warnings

    from spil.imitation.manifolds import fit_manifold_reference

    errors = []
    for h in range(3):
        keep = np.arange(3) != h
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            ref, _ = fit_manifold_reference(
                sphere, t[keep].ravel(), p[keep].reshape(-1, 3), np.linspace(0, 1, 40),
                n_components=3,
            )  # fmt: skip
        est = ManifoldStructuredPredictionEstimator(sphere, kappa=25.0, reg=manifolds_bench.REG)
        err = sphere.dist(est.fit(ref).predict_mean(t[h]), p[h])
        errors.append(np.sqrt(np.mean(err**2)))
    np.testing.assert_allclose(np.mean(errors), scores[0], rtol=1e-9)


def test_table_9_1_under_the_protocol_reads_the_rows_of_the_four_letters():
    rows = {
        "sp_kl": {"C_m": 1.234, "C_cov": 5.0},
        "lpvds": {"C_m": 20.0, "C_cov": None},
    }
    shapes = {s: {m: dict(r, C_m=r["C_m"] * (i + 1)) for m, r in rows.items()}
              for i, s in enumerate(bench.TABLE_9_1_SHAPES)}  # fmt: skip
    shapes["CShape"] = rows  # not a letter of Table 9.1: left out
    lines = bench.table_9_1_markdown(shapes).splitlines()
    assert lines[0] == (
        "| method | NShape C_m / C_cov | Sshape C_m / C_cov | WShape C_m / C_cov | "
        "PShape C_m / C_cov |"
    )
    assert lines[2] == "| SP-KL | 1.23 / 5 | 2.47 / 5 | 3.7 / 5 | 4.94 / 5 |"
    assert lines[3] == "| LPV-DS | 20 / n/a | 40 / n/a | 60 / n/a | 80 / n/a |"
