"""EM-fitted Gaussian mixtures against scikit-learn and closed forms (budget: < 6 s)."""

import warnings

import numpy as np
import pytest
from scipy.stats import multivariate_normal
from sklearn.mixture import GaussianMixture as SklearnMixture

from spil._util.linalg import is_spd
from spil.imitation.data import load_lasa
from spil.imitation.gaussian import log_gaussian
from spil.imitation.gmm import ConvergenceWarning, GaussianMixture, NotFittedError, kmeans_plusplus


def _blobs(n=300, seed=0):
    rng = np.random.default_rng(seed)
    centers = np.array([[0.0, 0.0, 0.0, 0.0], [6.0, 1.0, -2.0, 0.5], [-3.0, 7.0, 1.0, 2.0]])
    a = rng.normal(size=(3, 4, 4)) * 0.6
    X = np.concatenate([c + rng.normal(size=(n // 3, 4)) @ a[i] for i, c in enumerate(centers)])
    return X, centers


def _random_start(X, k, seed):
    rng = np.random.default_rng(seed)
    means = X[rng.choice(X.shape[0], size=k, replace=False)]
    cov = np.cov(X.T) / k
    covs = np.stack([cov + 0.1 * np.diag(rng.uniform(0.5, 1.5, X.shape[1])) for _ in range(k)])
    weights = rng.dirichlet(np.full(k, 5.0))
    return weights, means, covs


@pytest.fixture(scope="module")
def lasa_data():
    return load_lasa("NShape", n_points=100).stack()


@pytest.mark.parametrize("case", ["lasa", "blobs"])
def test_matches_sklearn_from_same_start(case, lasa_data):
    X, k = (lasa_data, 6) if case == "lasa" else (_blobs()[0], 4)
    weights, means, covs = _random_start(X, k, seed=1)
    settings = dict(tol=1e-7, reg_covar=1e-5, max_iter=500)
    ours = GaussianMixture(
        k, weights_init=weights, means_init=means, covariances_init=covs, **settings
    ).fit(X)
    ref = SklearnMixture(
        k,
        covariance_type="full",
        weights_init=weights,
        means_init=means,
        precisions_init=np.linalg.inv(covs),
        **settings,
    ).fit(X)
    assert ours.converged_ and ref.converged_
    assert ours.n_iter_ == ref.n_iter_
    np.testing.assert_allclose(ours.score(X), ref.score(X), rtol=1e-6)
    np.testing.assert_allclose(ours.lower_bound_, ref.lower_bound_, rtol=1e-6)
    np.testing.assert_allclose(ours.means_, ref.means_, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(ours.score_samples(X), ref.score_samples(X), rtol=1e-6)
    np.testing.assert_allclose(ours.predict_proba(X), ref.predict_proba(X), atol=1e-6)
    assert is_spd(ours.covariances_)
    np.testing.assert_allclose(ours.weights_.sum(), 1.0)


def test_log_density_matches_scipy():
    X, _ = _blobs(60, seed=3)
    weights, means, covs = _random_start(X, 3, seed=4)
    gmm = GaussianMixture.from_parameters(weights, means, covs)
    dens = sum(w * multivariate_normal(m, c).pdf(X) for w, m, c in zip(weights, means, covs))
    np.testing.assert_allclose(gmm.score_samples(X), np.log(dens), rtol=1e-10)
    resp = np.stack(
        [w * multivariate_normal(m, c).pdf(X) for w, m, c in zip(weights, means, covs)], axis=1
    )
    np.testing.assert_allclose(gmm.predict_proba(X), resp / dens[:, None], atol=1e-12)
    np.testing.assert_array_equal(gmm.predict(X), np.argmax(resp, axis=1))


def test_single_gaussian_log_density_matches_scipy():
    rng = np.random.default_rng(11)
    a = rng.normal(size=(3, 3))
    cov = a @ a.T + 0.3 * np.eye(3)
    mean = rng.normal(size=3)
    x = rng.normal(size=(8, 3))
    expected = multivariate_normal(mean, cov).logpdf(x)
    np.testing.assert_allclose(log_gaussian(x, mean, cov), expected, rtol=1e-12)
    with pytest.raises(ValueError, match="covariance"):
        log_gaussian(x, mean, -cov)
    with pytest.raises(ValueError, match=r"x must have shape \(\*, 3\)"):
        log_gaussian(x[:, :2], mean, cov)


def test_far_points_stay_finite():
    X, _ = _blobs(90)
    gmm = GaussianMixture(3, random_state=0).fit(X)
    far = np.full((2, 4), 1e4) * np.array([[1.0], [-1.0]])
    log_p = gmm.score_samples(far)
    assert np.all(np.isfinite(log_p)) and np.all(log_p < -1e3)
    proba = gmm.predict_proba(far)
    assert np.all(np.isfinite(proba))
    np.testing.assert_allclose(proba.sum(axis=1), 1.0)


def test_recovers_separated_clusters_with_every_init():
    X, centers = _blobs(600, seed=5)
    for init in ["kmeans", "k-means++", "slices", "random"]:
        gmm = GaussianMixture(3, init_params=init, n_init=2, random_state=0, tol=1e-6).fit(X)
        found = gmm.means_[np.argsort(gmm.means_[:, 0])]
        np.testing.assert_allclose(found, centers[np.argsort(centers[:, 0])], atol=0.35)
        np.testing.assert_allclose(np.sort(gmm.weights_), 1 / 3, atol=0.02)


def test_deterministic_under_seed(lasa_data):
    a = GaussianMixture(5, random_state=7).fit(lasa_data)
    b = GaussianMixture(5, random_state=7).fit(lasa_data)
    np.testing.assert_array_equal(a.means_, b.means_)
    np.testing.assert_array_equal(a.covariances_, b.covariances_)
    c = GaussianMixture(5, init_params="random", max_iter=2, random_state=8)
    d = GaussianMixture(5, init_params="random", max_iter=2, random_state=9)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        assert not np.allclose(c.fit(lasa_data).means_, d.fit(lasa_data).means_)


def test_em_increases_likelihood_monotonically(lasa_data):
    start = _random_start(lasa_data, 5, seed=2)
    scores = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        for it in range(1, 8):
            gmm = GaussianMixture(
                5, weights_init=start[0], means_init=start[1], covariances_init=start[2],
                max_iter=it, tol=0.0,
            ).fit(lasa_data)  # fmt: skip
            scores.append(gmm.score(lasa_data))
    assert np.all(np.diff(scores) > 0)


def test_integer_sample_weights_equal_repeated_rows():
    X, _ = _blobs(90, seed=6)
    rng = np.random.default_rng(0)
    counts = rng.integers(0, 4, size=X.shape[0])
    start = _random_start(X, 3, seed=7)
    kw = dict(weights_init=start[0], means_init=start[1], covariances_init=start[2], tol=1e-9)
    weighted = GaussianMixture(3, **kw).fit(X, sample_weight=counts)
    repeated = GaussianMixture(3, **kw).fit(np.repeat(X, counts, axis=0))
    np.testing.assert_allclose(weighted.means_, repeated.means_, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(weighted.covariances_, repeated.covariances_, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(weighted.weights_, repeated.weights_, rtol=1e-7)
    np.testing.assert_allclose(
        weighted.score(X, sample_weight=counts), repeated.score(np.repeat(X, counts, axis=0))
    )
    # Weighted k-means seeding never starts a component on a zero-weight point.
    init_only = GaussianMixture(3, random_state=1).fit(X, sample_weight=counts)
    assert is_spd(init_only.covariances_)


def test_sample_moments_and_determinism():
    weights = np.array([0.3, 0.7])
    means = np.array([[0.0, 1.0], [4.0, -2.0]])
    covs = np.array([[[1.0, 0.3], [0.3, 0.5]], [[0.4, -0.1], [-0.1, 0.2]]])
    gmm = GaussianMixture.from_parameters(weights, means, covs)
    X, labels = gmm.sample(40_000, random_state=0)
    assert X.shape == (40_000, 2) and labels.shape == (40_000,)
    mean = weights @ means
    cov = sum(w * (c + np.outer(m - mean, m - mean)) for w, m, c in zip(weights, means, covs))
    np.testing.assert_allclose(X.mean(axis=0), mean, atol=0.03)
    np.testing.assert_allclose(np.cov(X.T), cov, atol=0.05)
    np.testing.assert_allclose(np.mean(labels == 1), 0.7, atol=0.01)
    np.testing.assert_allclose(np.cov(X[labels == 0].T), covs[0], atol=0.05)
    np.testing.assert_array_equal(gmm.sample(5, random_state=3)[0], gmm.sample(5, 3)[0])


def test_save_load_roundtrip(tmp_path, lasa_data):
    gmm = GaussianMixture(4, random_state=0, reg_covar=1e-4).fit(lasa_data)
    gmm.save(tmp_path / "gmm.npz")
    back = GaussianMixture.load(tmp_path / "gmm.npz")
    np.testing.assert_array_equal(back.means_, gmm.means_)
    np.testing.assert_array_equal(back.covariances_, gmm.covariances_)
    np.testing.assert_allclose(
        back.score_samples(lasa_data), gmm.score_samples(lasa_data), rtol=1e-14
    )
    assert (back.reg_covar, back.random_state, back.n_iter_) == (1e-4, 0, gmm.n_iter_)
    assert back.converged_ == gmm.converged_ and back.lower_bound_ == gmm.lower_bound_


@pytest.mark.parametrize(
    "key, value, match",
    [
        ("n_components", np.int64(3), "n_components = 3 does not match the 4 components"),
        ("n_components", np.float64(4.0), "n_components must be a scalar"),
        ("tol", np.float64(np.nan), "tol"),
        ("max_iter", np.int64(0), "max_iter"),
        ("init_params", np.str_("bogus"), "init_params"),
        ("n_iter", np.int64(-1), "n_iter"),
        ("lower_bound", np.float64(np.nan), "lower_bound"),
    ],
)
def test_load_refuses_scalars_that_do_not_match_the_arrays(tmp_path, lasa_data, key, value, match):
    from spil.io import FileFormatError, load_npz, save_npz

    GaussianMixture(4, random_state=0).fit(lasa_data).save(tmp_path / "gmm.npz")
    arrays = load_npz(tmp_path / "gmm.npz")
    arrays[key] = value
    save_npz(tmp_path / "bad.npz", **arrays)
    with pytest.raises(FileFormatError, match=match):
        GaussianMixture.load(tmp_path / "bad.npz")


def test_information_criteria_prefer_true_count():
    X, _ = _blobs(600, seed=8)
    bics = [GaussianMixture(k, random_state=0, n_init=2).fit(X).bic(X) for k in (1, 2, 3, 5)]
    assert int(np.argmin(bics)) == 2
    gmm = GaussianMixture(3, random_state=0).fit(X)
    assert gmm.n_parameters() == 3 * 4 + 3 * 10 + 2
    assert gmm.aic(X) == pytest.approx(-2 * gmm.score(X) * 600 + 2 * 44)


def test_kmeans_plusplus_seeds_are_distinct_data_points():
    X, _ = _blobs(90, seed=9)
    centers = kmeans_plusplus(X, 3, np.random.default_rng(0))
    assert all(np.any(np.all(X == c, axis=1)) for c in centers)
    assert len({tuple(c) for c in centers}) == 3


def test_convergence_warning_and_collapse():
    X, _ = _blobs(90)
    with pytest.warns(ConvergenceWarning):
        gmm = GaussianMixture(3, max_iter=1, random_state=0).fit(X)
    assert not gmm.converged_ and gmm.n_iter_ == 1
    # Collinear data without regularisation: the covariance is singular.
    line = np.column_stack([np.linspace(0, 1, 50), 2 * np.linspace(0, 1, 50)])
    with pytest.raises(ValueError, match="reg_covar"):
        GaussianMixture(2, reg_covar=0.0, random_state=0).fit(line)
    assert is_spd(GaussianMixture(2, random_state=0).fit(line).covariances_)


@pytest.mark.parametrize(
    "kwargs, X, error, match",
    [
        ({}, np.full((10, 2), np.nan), ValueError, "X contains NaN"),
        ({}, np.zeros(10), ValueError, "X must have 2"),
        ({"n_components": 20}, np.zeros((10, 2)), ValueError, "at least n_components"),
        ({"n_components": 2.5}, np.zeros((10, 2)), TypeError, "n_components"),
        ({"n_components": 0}, np.zeros((10, 2)), ValueError, "n_components"),
        ({"reg_covar": -1.0}, np.zeros((10, 2)), ValueError, "reg_covar"),
        ({"tol": np.nan}, np.zeros((10, 2)), ValueError, "tol"),
        ({"max_iter": 0}, np.zeros((10, 2)), ValueError, "max_iter"),
        ({"init_params": "kmedoids"}, np.zeros((10, 2)), ValueError, "init_params"),
        ({"n_components": 2, "weights_init": [0.5, 0.6]}, None, ValueError, "weights_init"),
        ({"n_components": 2, "weights_init": [1.0]}, None, ValueError, r"weights_init.*\(2,\)"),
        ({"n_components": 2, "means_init": np.zeros((2, 3))}, None, ValueError, "means_init"),
        (
            {"n_components": 2, "covariances_init": np.stack([np.eye(2), -np.eye(2)])},
            None,
            ValueError,
            r"covariances_init\[1\] is not symmetric positive definite",
        ),
        (
            {"n_components": 2, "covariances_init": np.ones((2, 2, 3))},
            None,
            ValueError,
            "covariances_init must have shape",
        ),
    ],
)
def test_bad_inputs(kwargs, X, error, match):
    if X is None:
        X = np.random.default_rng(0).normal(size=(20, 2))
    with pytest.raises(error, match=match):
        GaussianMixture(**kwargs).fit(X)


def test_bad_sample_weight_and_unfitted_use():
    X = np.random.default_rng(0).normal(size=(20, 2))
    for bad, match in [(-np.ones(20), "non-negative"), (np.zeros(20), "positive sum"),
                       (np.ones(5), r"sample_weight must have shape \(20")]:  # fmt: skip
        with pytest.raises(ValueError, match=match):
            GaussianMixture(2).fit(X, sample_weight=bad)
    with pytest.raises(NotFittedError):
        GaussianMixture(2).score(X)
    gmm = GaussianMixture(2, random_state=0).fit(X)
    with pytest.raises(ValueError, match=r"X must have shape \(\*, 2\)"):
        gmm.score_samples(np.zeros((3, 3)))
