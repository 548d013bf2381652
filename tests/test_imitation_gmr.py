"""Gaussian mixture regression against closed forms and brute-force quadrature (budget: < 6 s)."""

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from spil._util.linalg import is_spd
from spil.imitation.data import load_lasa
from spil.imitation.gmm import GaussianMixture
from spil.imitation.gmr import GaussianMixtureRegression, fit_gmr, fit_reference
from spil.imitation.reference import ReferenceTrajectory


def _random_spd(d, rng, scale=1.0):
    a = rng.normal(size=(d, d))
    return scale * (a @ a.T + 0.5 * np.eye(d))


def _textbook_conditional(mean, cov, x, ins, outs):
    """mu_a|b and Sigma_a|b of Sec. 2.1 with a plain linear solve."""
    s_oi = cov[np.ix_(outs, ins)]
    s_ii = cov[np.ix_(ins, ins)]
    gain = np.linalg.solve(s_ii, s_oi.T).T
    mu = mean[outs] + (x - mean[ins]) @ gain.T
    return mu, cov[np.ix_(outs, outs)] - gain @ s_oi.T


@pytest.fixture(scope="module")
def two_component_mixture():
    weights = np.array([0.4, 0.6])
    means = np.array([[0.0, 0.0, 1.0], [1.5, -1.0, -0.5]])
    covs = np.array(
        [
            [[1.0, 0.3, 0.6], [0.3, 0.8, -0.2], [0.6, -0.2, 0.9]],
            [[0.5, -0.1, -0.3], [-0.1, 0.7, 0.4], [-0.3, 0.4, 1.2]],
        ]
    )
    return GaussianMixture.from_parameters(weights, means, covs)


@pytest.mark.parametrize(
    "ins, outs", [((0,), (1, 2, 3, 4)), ((1, 3), (0, 4, 2)), ((4, 0, 2), (3,))]
)
def test_one_component_equals_gaussian_conditioning(ins, outs):
    rng = np.random.default_rng(len(ins))
    mean, cov = rng.normal(size=5), _random_spd(5, rng)
    gmm = GaussianMixture.from_parameters([1.0], mean[None], cov[None])
    gmr = GaussianMixtureRegression(gmm, input_dims=ins, output_dims=outs)
    X = rng.normal(size=(7, len(ins)))
    means, covs = gmr.predict(X)
    mu_ref, cov_ref = _textbook_conditional(mean, cov, X, list(ins), list(outs))
    np.testing.assert_allclose(means, mu_ref, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(covs, np.broadcast_to(cov_ref, covs.shape), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(gmr.activations(X), 1.0)
    gain = np.linalg.solve(cov[np.ix_(ins, ins)], cov[np.ix_(outs, ins)].T).T
    np.testing.assert_allclose(gmr.regression_matrices_[0], gain, rtol=1e-10, atol=1e-12)


def test_activations_match_eq_2_17_and_survive_far_queries(two_component_mixture):
    gmm = two_component_mixture
    gmr = GaussianMixtureRegression(gmm, input_dims=(0, 1))
    X = np.array([[0.1, 0.2], [1.0, -0.5], [3.0, 1.0]])
    dens = np.stack(
        [
            w * multivariate_normal(m[:2], c[:2, :2]).pdf(X)
            for w, m, c in zip(gmm.weights_, gmm.means_, gmm.covariances_)
        ],
        axis=1,
    )
    np.testing.assert_allclose(gmr.activations(X), dens / dens.sum(1, keepdims=True), rtol=1e-10)
    # Far away every density underflows to 0 (the naive ratio is 0/0), log-space is fine.
    far = np.array([[300.0, -250.0], [-1e4, 1e4]])
    with np.errstate(all="ignore"):
        naive = np.stack(
            [
                w * multivariate_normal(m[:2], c[:2, :2]).pdf(far)
                for w, m, c in zip(gmm.weights_, gmm.means_, gmm.covariances_)
            ],
            axis=1,
        )
    assert np.all(naive == 0.0)
    act = gmr.activations(far)
    assert np.all(np.isfinite(act))
    np.testing.assert_allclose(act.sum(axis=1), 1.0)
    means, covs = gmr.predict(far)
    assert np.all(np.isfinite(means)) and is_spd(covs)


def test_two_components_match_quadrature_multi_dim_input(two_component_mixture):
    """p(x_2 | x_0, x_1) by brute-force integration of the joint density on a grid."""
    gmm = two_component_mixture
    gmr = GaussianMixtureRegression(gmm, input_dims=(0, 1), output_dims=(2,))
    queries = np.array([[0.0, 0.0], [0.8, -0.6], [1.5, -1.2], [-1.0, 1.0]])
    means, covs = gmr.predict(queries)
    y = np.linspace(-12.0, 12.0, 20001)
    for q, mu, cov in zip(queries, means, covs):
        pts = np.column_stack([np.full_like(y, q[0]), np.full_like(y, q[1]), y])
        dens = np.exp(gmm.score_samples(pts))
        z = np.trapezoid(dens, y)
        m = np.trapezoid(y * dens, y) / z
        v = np.trapezoid((y - m) ** 2 * dens, y) / z
        np.testing.assert_allclose(mu[0], m, rtol=1e-7, atol=1e-8)
        np.testing.assert_allclose(cov[0, 0], v, rtol=1e-7)


def test_two_components_match_quadrature_two_dim_output(two_component_mixture):
    gmm = two_component_mixture
    gmr = GaussianMixtureRegression(gmm, input_dims=(1,))
    queries = np.array([-1.3, 0.0, 0.7])
    means, covs = gmr.predict(queries)
    g = np.linspace(-9.0, 9.0, 601)
    a, b = np.meshgrid(g, g, indexing="ij")
    for q, mu, cov in zip(queries, means, covs):
        pts = np.column_stack([a.ravel(), np.full(a.size, q), b.ravel()])
        dens = np.exp(gmm.score_samples(pts)).reshape(a.shape)
        mass = np.trapezoid(np.trapezoid(dens, g, axis=1), g)

        def expect(f, dens=dens, mass=mass):
            return np.trapezoid(np.trapezoid(f * dens, g, axis=1), g) / mass

        m = np.array([expect(a), expect(b)])
        c = np.array(
            [
                [expect((a - m[0]) ** 2), expect((a - m[0]) * (b - m[1]))],
                [expect((a - m[0]) * (b - m[1])), expect((b - m[1]) ** 2)],
            ]
        )
        np.testing.assert_allclose(mu, m, rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(cov, c, rtol=1e-5, atol=1e-7)


def test_centred_covariance_equals_eq_2_21_and_mixture_moments(two_component_mixture):
    gmr = GaussianMixtureRegression(two_component_mixture, input_dims=(0,))
    X = np.linspace(-2.0, 3.0, 11)
    weights, comp_means, comp_covs = gmr.conditional_mixture(X)
    assert weights.shape == (11, 2) and comp_means.shape == (11, 2, 2)
    means, covs = gmr.predict(X)
    np.testing.assert_allclose(means, np.einsum("qk,qko->qo", weights, comp_means))
    literal = np.einsum(
        "qk,qkij->qij",
        weights,
        comp_covs[None] + comp_means[..., :, None] * comp_means[..., None, :],
    ) - np.einsum("qi,qj->qij", means, means)
    np.testing.assert_allclose(covs, literal, rtol=1e-10, atol=1e-12)


def test_marginalised_output_is_a_sub_block(two_component_mixture):
    full = GaussianMixtureRegression(two_component_mixture, input_dims=(0,))
    part = GaussianMixtureRegression(two_component_mixture, input_dims=(0,), output_dims=(2,))
    X = np.linspace(-1.0, 2.0, 5)[:, None]
    m_full, c_full = full.predict(X)
    m_part, c_part = part.predict(X)
    np.testing.assert_allclose(m_part[:, 0], m_full[:, 1], rtol=1e-12)
    np.testing.assert_allclose(c_part[:, 0, 0], c_full[:, 1, 1], rtol=1e-12)


def test_monte_carlo_conditional_on_time_slice():
    """Samples of the joint with t in a thin slice have GMR's conditional moments."""
    weights = np.array([0.5, 0.5])
    means = np.array([[0.3, 0.0, 1.0], [0.7, 2.0, -1.0]])
    covs = np.array(
        [
            [[0.04, 0.05, 0.0], [0.05, 0.5, 0.1], [0.0, 0.1, 0.3]],
            [[0.04, -0.03, 0.02], [-0.03, 0.4, 0.0], [0.02, 0.0, 0.2]],
        ]
    )
    gmm = GaussianMixture.from_parameters(weights, means, covs)
    X, _ = gmm.sample(400_000, random_state=0)
    keep = np.abs(X[:, 0] - 0.5) < 0.005
    mu, cov = GaussianMixtureRegression(gmm).predict([0.5])
    assert keep.sum() > 3000
    np.testing.assert_allclose(X[keep, 1:].mean(axis=0), mu[0], atol=0.05)
    np.testing.assert_allclose(np.cov(X[keep, 1:].T), cov[0], atol=0.05)


def test_lasa_reference_spd_and_follows_demonstrations():
    for name in ["NShape", "Sshape", "WShape", "PShape"]:
        demos = load_lasa(name, n_points=100)
        ref = fit_reference(demos, n_components=8, n_points=300)
        assert isinstance(ref, ReferenceTrajectory)
        assert ref.inputs.shape == (300, 1) and ref.means.shape == (300, 2)
        np.testing.assert_allclose(ref.inputs[:, 0], np.linspace(0, 1, 300))
        assert ref.duration == pytest.approx(demos.duration)
        assert is_spd(ref.covariances)
        # The reference mean tracks the demonstrations' average (mm), and its spread
        # is of the order of the demonstrations' spread.
        gmr = fit_gmr(demos, 8)
        mu, cov = gmr.predict(demos.normalized_times[0])
        avg = np.mean(np.stack(demos.positions), axis=0)
        assert np.mean(np.linalg.norm(mu - avg, axis=1)) < 2.0
        spread = np.mean(np.var(np.stack(demos.positions), axis=0).sum(axis=1))
        assert 0.2 * spread < np.mean(np.trace(cov, axis1=1, axis2=2)) < 5.0 * spread
        # Random and extrapolated queries keep SPD covariances and finite means.
        t = np.r_[np.random.default_rng(0).uniform(-1.0, 2.0, 50), -100.0, 100.0, 1e4]
        m, c = gmr.predict(t)
        assert np.all(np.isfinite(m)) and is_spd(c)
        assert np.all(np.linalg.eigvalsh(c) >= gmr.covariance_floor_ * (1 - 1e-9))


def test_fit_reference_deterministic_and_seeded():
    demos = load_lasa("Sshape", n_points=60)
    a = fit_reference(demos, n_components=5, n_points=50, init_params="kmeans", random_state=3)
    b = fit_reference(demos, n_components=5, n_points=50, init_params="kmeans", random_state=3)
    np.testing.assert_array_equal(a.means, b.means)
    np.testing.assert_array_equal(a.covariances, b.covariances)


def test_round_off_fallback_restores_floor(two_component_mixture):
    gmr = GaussianMixtureRegression(two_component_mixture)
    broken = np.array([[[1.0, 0.0], [0.0, -1e-18]], [[2.0, 0.5], [0.5, 1.0]]])
    fixed = gmr._ensure_spd(broken)
    assert is_spd(fixed)
    assert np.linalg.eigvalsh(fixed[0])[0] == pytest.approx(gmr.covariance_floor_)
    np.testing.assert_array_equal(fixed[1], broken[1])


def test_overflowing_queries_raise(two_component_mixture):
    gmr = GaussianMixtureRegression(two_component_mixture)
    with pytest.raises(ValueError, match="too far"):
        gmr.predict([1e300])


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"input_dims": (0,), "output_dims": (0, 1)}, ValueError, "disjoint"),
        ({"input_dims": (3,)}, ValueError, r"input_dims must lie in \[0, 2\]"),
        ({"input_dims": (0, 0)}, ValueError, "duplicates"),
        ({"input_dims": ()}, ValueError, "at least one"),
        ({"input_dims": (0.5,)}, TypeError, "input_dims"),
        ({"input_dims": (0,), "output_dims": (-1,)}, ValueError, "output_dims"),
    ],
)
def test_bad_dims(two_component_mixture, kwargs, error, match):
    with pytest.raises(error, match=match):
        GaussianMixtureRegression(two_component_mixture, **kwargs)


def test_bad_queries_and_models(two_component_mixture):
    gmr = GaussianMixtureRegression(two_component_mixture, input_dims=(0, 1))
    with pytest.raises(ValueError, match=r"X must have shape \(Q, 2\)"):
        gmr.predict(np.zeros(4))
    with pytest.raises(ValueError, match=r"X must have shape \(Q, 2\)"):
        gmr.predict(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="NaN"):
        gmr.predict([[np.nan, 0.0]])
    with pytest.raises(TypeError, match="fitted"):
        GaussianMixtureRegression(GaussianMixture(2))
    with pytest.raises(TypeError, match="Demonstrations"):
        fit_reference([np.zeros((5, 2)), np.zeros((5, 2))])
    with pytest.raises(ValueError, match="n_points"):
        fit_reference(load_lasa("NShape", n_points=30), n_components=2, n_points=0)
