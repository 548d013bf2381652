"""scripts/benchmark_lasa.py: the held-out protocol, its selection, statistics and schema."""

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
from experiments import lasa, lasa_methods, stats  # noqa: E402
from experiments.grid_search import Axis, search  # noqa: E402

from spil.imitation.data import load_lasa  # noqa: E402


# -- grid search: interior optima ---------------------------------------------------------
def _per_fold(f, noise=0.0, n_folds=4, seed=0):
    """A score function: ``f(params)`` on every fold, plus fold noise."""
    rng = np.random.default_rng(seed)
    offsets = noise * rng.standard_normal(n_folds)

    def score(cands):
        return np.array([[f(c) + o for o in offsets] for c in cands])

    return score


def test_search_widens_until_the_minimum_is_interior():
    axis = Axis("x", tuple(range(40)), (0, 3))
    sel = search(_per_fold(lambda c: (c["x"] - 17) ** 2), [axis], tol=0.0)
    assert sel.params == {"x": 17} and not sel.edge_hit
    assert max(i for (i,) in sel.scores) == 18  # widened one rung past the minimum, no more


def test_a_monotone_score_is_an_edge_hit_at_the_ladder_end():
    axis = Axis("x", tuple(range(8)), (2, 4))
    sel = search(_per_fold(lambda c: -c["x"]), [axis], tol=0.0)
    assert sel.params == {"x": 7} and sel.edge == ["x"]
    sel = search(_per_fold(lambda c: c["x"]), [axis], tol=0.0)
    assert sel.params == {"x": 0} and sel.edge == ["x"]


def test_a_plateau_stops_where_it_begins():
    """A score that flattens towards the end of the ladder (a kernel that interpolates its
    input) is chosen at the plateau's start: interior, not the ladder's end."""
    axis = Axis("x", tuple(range(50)), (0, 2))
    sel = search(_per_fold(lambda c: max(10 - c["x"], 0)), [axis], tol=1e-9)
    assert sel.params == {"x": 10} and not sel.edge_hit
    assert max(i for (i,) in sel.scores) == 11


def test_ties_follow_the_paired_standard_error():
    """Two candidates the folds cannot tell apart are tied (the one nearer the window's
    centre wins); a small but consistent improvement is not a tie."""
    axis = Axis("x", (0, 1, 2), (0, 2))
    noisy = np.array([[0.0, 0.0, 0.0, 0.0], [-0.3, 0.5, -0.4, 0.3], [5.0, 5.0, 5.0, 5.0]])
    consistent = np.array([[0.0, 0.0, 0.0, 0.0], [0.01, 0.01, 0.011, 0.009], [5.0, 5, 5, 5]])

    def table(values):
        return lambda cands: np.array([values[c["x"]] for c in cands])

    assert search(table(noisy[[0, 1, 2]]), [axis], tol=0.0).params == {"x": 1}
    assert search(table(consistent), [axis], tol=0.0).params == {"x": 0}
    assert search(table(consistent), [axis], tol=0.05).params == {"x": 1}


def test_a_tie_at_a_ladder_end_gives_way_to_an_interior_one():
    """Two smoothness knobs reach the same limit (a basis count of 1, a huge ridge): the
    ladder's end is taken only if no interior candidate ties it."""
    axes = [Axis("n", tuple(range(10)), (4, 6)), Axis("r", tuple(range(30)), (0, 2))]

    def f(c):  # flat once either knob is at its smooth limit
        return 0.0 if c["n"] == 0 or c["r"] >= 12 else 1.0 + 0.01 * c["n"]

    sel = search(_per_fold(f), axes, tol=1e-9)
    assert sel.params == {"n": 5, "r": 12} and not sel.edge_hit


def test_two_axes_and_a_categorical_one():
    axes = [
        Axis("a", tuple(range(20)), (0, 2)),
        Axis("b", tuple(range(20)), (15, 19)),
        Axis("c", ("p", "q"), categorical=True),
    ]
    sel = search(
        _per_fold(lambda c: (c["a"] - 9) ** 2 + (c["b"] - 4) ** 2 + (c["c"] == "p")), axes, 0.0
    )
    assert sel.params == {"a": 9, "b": 4, "c": "q"} and not sel.edge_hit
    # a categorical axis at its last value is no edge
    sel = search(
        _per_fold(lambda c: (c["a"] - 9) ** 2 + (c["b"] - 4) ** 2 + (c["c"] == "q")), axes, 0.0
    )
    assert sel.params["c"] == "p" and not sel.edge_hit


# -- statistics against scipy -------------------------------------------------------------
def test_bootstrap_interval_matches_scipy():
    from scipy.stats import bootstrap

    rng = np.random.default_rng(3)
    data = rng.lognormal(size=40)
    ours = stats.bootstrap_ci(data, lambda a: np.median(a, axis=1), n_boot=20_000, seed=1)
    theirs = bootstrap(
        (data,), np.median, n_resamples=20_000, method="percentile", random_state=2
    ).confidence_interval
    np.testing.assert_allclose(ours, [theirs.low, theirs.high], rtol=0.03)


def test_across_units_is_the_median_ratio_and_scipys_wilcoxon():
    from scipy.stats import wilcoxon

    rng = np.random.default_rng(0)
    log_r = rng.normal(0.1, 0.2, size=30)
    out = stats.across_units(log_r, ["win"] * 4 + ["loss"] * 10 + ["tie"] * 16)
    assert out["median_ratio"] == pytest.approx(np.exp(np.median(log_r)))
    assert out["wilcoxon_p"] == pytest.approx(wilcoxon(log_r).pvalue)
    assert (out["wins"], out["losses"], out["ties"], out["n"]) == (4, 10, 16, 30)
    assert out["ci95"][0] <= out["median_ratio"] <= out["ci95"][1]


def test_paired_fold_comparison():
    ref = np.array([5.0, 6.0, 7.0, 5.5, 6.5, 6.0, 7.5])
    # NLL is compared by the mean difference: exp(mean(s - ref)) is the likelihood ratio
    better = stats.compare_folds(ref - 0.2, ref, "log")
    assert better["ratio"] == pytest.approx(np.exp(-0.2)) and better["outcome"] == "win"
    assert stats.compare_folds(ref + 0.3, ref, "log")["outcome"] == "loss"
    noise = np.array([0.3, -0.2, 0.1, -0.3, 0.2, -0.1, 0.0])
    assert stats.compare_folds(ref + noise, ref, "log")["outcome"] == "tie"
    # errors compare by the ratio of the fold means
    r = stats.compare_folds(2 * ref, ref, "ratio")
    assert r["ratio"] == pytest.approx(2.0) and r["outcome"] == "loss"


# -- the fast candidate scores equal the estimators ------------------------------------------
@pytest.fixture(scope="module")
def fold():
    demos = load_lasa("CShape", n_points=80)
    return lasa_methods.make_fold(demos.select(range(1, 7)), demos[0])


def test_promp_grid_covariances_equal_promp(fold):
    from spil.imitation.baselines import ProMP

    z = fold.held.normalized_times
    model0 = ProMP(n_basis=12, cov_reg=0.0).fit(fold.train)
    means, covs = lasa_methods.promp_covariances(model0, z, [1e-3, 0.3])
    for c, reg in zip(covs, (1e-3, 0.3)):
        m2, c2 = ProMP(n_basis=12, cov_reg=reg).fit(fold.train).predict(z)
        np.testing.assert_allclose(means, m2, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(c, c2, rtol=1e-10)


def test_kmp_spectral_equals_kmp(fold):
    from spil.imitation.baselines import KMP

    t = fold.held.normalized_times * fold.duration
    spectrum = lasa_methods.kmp_spectrum(fold.ref, 3.0, t)
    means, covs = lasa_methods.kmp_spectral(spectrum, [1e-3, 10.0], [0.5, 60.0])
    for a, l1 in enumerate((1e-3, 10.0)):
        for b, l2 in enumerate((0.5, 60.0)):
            kmp = KMP(kernel_h=3.0, time_scale=1.0, lambda1=l1, lambda2=l2).fit(fold.ref)
            m2, c2 = kmp.predict(t[:, None])
            np.testing.assert_allclose(means[a], m2, rtol=1e-8, atol=1e-8)
            np.testing.assert_allclose(covs[b], c2, rtol=1e-8)


# -- the protocol: disjoint folds, selection blind to the held-out demonstration -------------
def test_outer_folds_are_disjoint_and_cover_every_demonstration():
    demos = load_lasa("Line", n_points=30)
    seen = []
    for _, train, held in lasa.outer_folds(demos, 7):
        assert train.n_demos == 6
        assert not any(np.array_equal(held.positions, p) for p in train.positions)
        seen.append(held.positions)
    assert all(np.array_equal(s, d) for s, d in zip(seen, demos.positions))


class _Cheat(lasa_methods.Method):
    """Predicts the held-out demonstration exactly whenever a fold hands it over, and the
    training mean otherwise; records every demonstration its fits and scores received."""

    name, label = "cheat", "cheat"
    axes = (Axis("a", (0, 1, 2), (0, 2)),)

    def __init__(self):
        self.seen: list[tuple[str, bytes]] = []

    def fit(self, params, fold):
        for p in fold.train.positions:
            self.seen.append(("train", p.tobytes()))
        if fold.held is not None:
            self.seen.append(("held", fold.held.positions.tobytes()))
            return fold.held.normalized_times, np.asarray(fold.held.positions)
        return fold.train.normalized_times[0], np.mean(fold.train.positions, axis=0)

    def predict(self, model, fold, z):
        grid, pos = model
        means = np.column_stack([np.interp(z, grid, pos[:, j]) for j in range(2)])
        return means, np.tile(np.eye(2), (len(z), 1, 1))


def test_selection_and_fit_never_see_the_held_out_demonstration(monkeypatch):
    """By construction: the cheat would score ~0 error if the held-out demonstration reached
    its fit; it scores exactly the training mean's error, and the held-out positions are
    never among the demonstrations it was handed while its fold was selected and fitted."""
    cheat = _Cheat()
    monkeypatch.setitem(lasa.METHODS, "cheat", cheat)
    demos = load_lasa("Line", n_points=30)
    marks = []
    real_select = lasa.select_all

    def select_spy(methods, train):
        marks.append(len(cheat.seen))
        return real_select(methods, train)

    real_in_sample = lasa._in_sample

    def in_sample_spy(*args):
        marks.append(len(cheat.seen))  # the in-sample fit on all 7 comes after the folds
        return real_in_sample(*args)

    monkeypatch.setattr(lasa, "select_all", select_spy)
    monkeypatch.setattr(lasa, "_in_sample", in_sample_spy)
    monkeypatch.setattr(lasa, "load_lasa", lambda shape, n_points: demos)
    out = lasa.run_shape("Line", 3, ("cheat",))
    rows = out["rows"]["cheat"]
    for h in range(3):
        held = demos[h].positions.tobytes()
        during = cheat.seen[marks[h] : marks[h + 1]]
        assert during and all(b != held for _, b in during)
        # the outer fit is the training mean: its RMSE, not the cheat's zero
        mean = np.mean([demos[i].positions for i in range(7) if i != h], axis=0)
        rmse = np.sqrt(np.mean(np.sum((mean - demos[h].positions) ** 2, axis=1)))
        assert rows["ci95"]["folds"]["rmse"][h] == pytest.approx(rmse, rel=1e-12)


# -- a tiny end-to-end run ------------------------------------------------------------------
@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """One shape, one outer fold, demonstrations and references of 60 points."""
    out = tmp_path_factory.mktemp("lasa")
    argv = ["--shapes", "Line", "--folds", "1", "--jobs", "1"]
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(lasa, "N_DEMO_POINTS", 60)
        mp.setattr(lasa_methods, "N_REF", 60)
        result = bench.main([*argv, "--json", str(out / "b.json"), "--out", str(out)])
        yield result, out


METHOD_KEYS = {
    "nll",
    "rmse",
    "dtw",
    "frechet",
    "cond_nll",
    "cond_rmse",
    "ci95",
    "selected",
    "edge_hit",
}


def test_schema_and_files(run):
    result, out = run
    on_disk = json.loads((out / "b.json").read_text())
    assert set(on_disk) == {
        "format_version",
        "format",
        "protocol",
        "shapes",
        "aggregate",
        "in_sample",
    }
    assert on_disk["format"] == 2
    rows = on_disk["shapes"]["Line"]
    assert list(rows) == list(lasa.METHODS)
    for name, row in rows.items():
        assert set(row) == METHOD_KEYS
        method = lasa.METHODS[name]
        assert (row["nll"] is None) == (not method.has_cov)
        assert (row["rmse"] is None) == (not method.clock)
        assert row["dtw"] > 0 and row["frechet"] > 0 and isinstance(row["edge_hit"], bool)
        assert len(row["selected"]["folds"]) == 1
    assert rows["lpvds"]["selected"]["lpvds_stability"][0]["stable_on_grid"]
    agg = on_disk["aggregate"]
    assert set(agg) == set(rows) - {"sp_kl"}
    for a in agg.values():
        assert {"median_ratio_nll", "ci95", "wilcoxon_p", "wins", "losses", "ties"} <= set(a)
    assert agg["lpvds"]["median_ratio_nll"] is None and "dtw" in agg["lpvds"]["scores"]
    assert set(on_disk["in_sample"]["shapes"]["Line"]) == set(rows) - {"gmr"}
    for name in ("nll", "rmse", "dtw", "frechet", "cond_nll", "cond_rmse", "grid", "conditional"):
        assert (out / f"benchmark_lasa_{name}.png").stat().st_size > 10_000


def test_scores_are_reproduced_from_the_selected_parameters(run):
    """Refit SP-KL on the training demonstrations with the reported choice: same NLL."""
    from spil.imitation.scores import gaussian_nll

    result, _ = run
    row = result["shapes"]["Line"]["sp_kl"]
    demos = load_lasa("Line", n_points=60)
    held = demos[0]
    model = bench.fit_method("sp_kl", row["selected"]["folds"][0], demos.select(range(1, 7)))
    fold = lasa_methods.make_fold(demos.select(range(1, 7)))
    means, covs = lasa.METHODS["sp_kl"].predict(model, fold, held.normalized_times)
    nll = np.mean(gaussian_nll(held.positions, means, covs))
    assert nll == pytest.approx(row["nll"], rel=1e-10)


def test_the_docs_tables_read_a_run(run, tmp_path):
    """Every LASA table and sentence of the docs is built from a run's JSON alone."""
    import build_docs_tables as tables

    _, out = run
    (tmp_path / "benchmark_lasa.json").write_text((out / "b.json").read_text())
    results = tables.Results(tmp_path)
    for name in [n for n in tables.FRAGMENTS if n.startswith("lasa_")]:
        text = tables.FRAGMENTS[name](results)
        assert text.strip() and "nan" not in text, name
    rows = [r.split(" | ") for r in tables.lasa_selection(results).splitlines()[2:]]
    line = json.loads((out / "b.json").read_text())["shapes"]["Line"]
    assert [r[2] for r in rows] == [str(int(row["edge_hit"])) for row in line.values()]


RESULTS = SCRIPTS.parent / "results" / "benchmark_lasa.json"


def test_the_committed_run_has_every_shape_method_and_key_and_no_edge_hit():
    d = json.loads(RESULTS.read_text())
    assert d["format"] == 2 and len(d["shapes"]) == 30 and d["protocol"]["folds"] == 7
    for rows in d["shapes"].values():
        assert list(rows) == list(lasa.METHODS)
        for row in rows.values():
            assert set(row) == METHOD_KEYS and row["edge_hit"] is False
            assert len(row["selected"]["folds"]) == 7
    rt = d["protocol"]["runtime"]
    assert rt["wall_s"] > 0 and rt["cpu_s"] > 0 and len(rt["load_average_1min"]) == 2
    assert set(d["in_sample"]["shapes"]) == set(d["shapes"])


def test_bad_arguments_are_named(capsys):
    for argv in (
        ["--shapes", "NoSuchShape"],
        ["--folds", "9"],
        ["--jobs", "0"],
        ["--methods", "promp"],
    ):
        with pytest.raises(SystemExit):
            bench.main(argv)
        assert "error" in capsys.readouterr().err


def test_manifold_kappa_selection_is_the_argmin_of_held_out_errors():
    """benchmark_manifolds chooses kappa by leave-one-demonstration-out."""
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
