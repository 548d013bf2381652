"""KL(GMM || Gaussian) by the variational approximation (eqs. 10.8-10.15). Budget: < 5 s."""

import numpy as np
import pytest
import torch
from scipy.stats import multivariate_normal

from spil.imitation.gmm_kl import (
    gaussian_entropy,
    gaussian_kl,
    kl_gmm_gaussian,
    kl_objective,
    mixture_self_term,
)


def _random_spd(rng, d, scale):
    a = rng.normal(size=(d, d)) * scale
    return a @ a.T + 0.1 * scale**2 * np.eye(d)


def _random_case(rng, d=3, k=3, spread=1.0):
    weights = rng.dirichlet(np.ones(k))
    means = rng.normal(size=(k, d)) * spread
    covs = np.array([_random_spd(rng, d, 0.7) for _ in range(k)])
    mean = rng.normal(size=d) * 0.5
    cov = _random_spd(rng, d, 1.0)
    return weights, means, covs, mean, cov


def _monte_carlo_kl(rng, weights, means, covs, mean, cov, n=200_000):
    """Plain Monte-Carlo estimate of KL(f || g) = E_f[log f - log g] and its standard error."""
    comp = rng.choice(len(weights), size=n, p=weights)
    chols = np.linalg.cholesky(covs)
    x = means[comp] + np.einsum("nij,nj->ni", chols[comp], rng.normal(size=(n, means.shape[1])))
    log_f = np.log(
        sum(w * multivariate_normal(m, c).pdf(x) for w, m, c in zip(weights, means, covs))
    )
    ratio = log_f - multivariate_normal(mean, cov).logpdf(x)
    return ratio.mean(), ratio.std() / np.sqrt(n)


def test_gaussian_kl_matches_torch():
    rng = np.random.default_rng(0)
    for d in (1, 3, 7):
        mp, mq = rng.normal(size=(2, 4, d))
        cp = np.array([_random_spd(rng, d, 1.0) for _ in range(4)])
        cq = np.array([_random_spd(rng, d, 0.5) for _ in range(4)])
        ours = gaussian_kl(mp, cp, mq, cq)
        ref = torch.distributions.kl_divergence(
            torch.distributions.MultivariateNormal(torch.tensor(mp), torch.tensor(cp)),
            torch.distributions.MultivariateNormal(torch.tensor(mq), torch.tensor(cq)),
        ).numpy()
        np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(gaussian_kl(mp, cp, mp, cp), 0.0, atol=1e-12)


def test_entropy_matches_scipy():
    rng = np.random.default_rng(1)
    cov = _random_spd(rng, 4, 1.0)
    assert gaussian_entropy(cov) == pytest.approx(multivariate_normal(np.zeros(4), cov).entropy())


def test_exact_for_one_component():
    rng = np.random.default_rng(2)
    t, d = 6, 4
    means = rng.normal(size=(t, 1, d))
    covs = np.array([[_random_spd(rng, d, 1.0)] for _ in range(t)])
    mean = rng.normal(size=(t, d))
    cov = np.array([_random_spd(rng, d, 1.0) for _ in range(t)])
    approx = kl_gmm_gaussian(np.ones((t, 1)), means, covs, mean, cov)
    np.testing.assert_allclose(approx, gaussian_kl(means[:, 0], covs[:, 0], mean, cov), rtol=1e-12)
    np.testing.assert_allclose(mixture_self_term(np.ones((t, 1)), means, covs), 0.0, atol=1e-12)


def test_lower_bound_and_close_to_monte_carlo():
    """Stated tolerance: on random 3-D mixtures with 2-3 overlapping components the
    approximation is a lower bound (within 4 MC standard errors) and falls short of the
    Monte-Carlo KL by at most 20 % (relative) or 0.1 nat; with well separated components
    by at most 0.02 nat."""
    rng = np.random.default_rng(3)
    for case in range(6):
        spread = 6.0 if case >= 4 else 1.0
        w, mu, s, m, c = _random_case(rng, k=2 + case % 2, spread=spread)
        mc, se = _monte_carlo_kl(rng, w, mu, s, m, c)
        approx = kl_gmm_gaussian(w[None], mu[None], s[None], m[None], c[None])[0]
        gap = mc - approx
        assert gap > -4 * se, (case, mc, approx)
        tol = 0.02 + 4 * se if spread > 1 else max(0.2 * mc, 0.1)
        assert gap < tol, (case, mc, approx)


def test_non_negative_and_order_invariant():
    rng = np.random.default_rng(4)
    t, k, d = 50, 3, 5
    w = rng.dirichlet(np.ones(k), size=t)
    mu = rng.normal(size=(t, k, d))
    s = np.array([[_random_spd(rng, d, 0.5) for _ in range(k)] for _ in range(t)])
    m = rng.normal(size=(t, d))
    c = np.array([_random_spd(rng, d, 1.0) for _ in range(t)])
    values = kl_gmm_gaussian(w, mu, s, m, c)
    assert values.shape == (t,)
    assert np.all(values >= 0)
    perm = rng.permutation(k)
    np.testing.assert_allclose(
        kl_gmm_gaussian(w[:, perm], mu[:, perm], s[:, perm], m, c), values, rtol=1e-12
    )
    assert kl_objective(w, mu, s, m, c) == pytest.approx(values.sum())
    # Precomputed self term gives the same answer.
    self_term = mixture_self_term(w, mu, s)
    assert np.all(self_term <= 1e-12)
    np.testing.assert_allclose(kl_gmm_gaussian(w, mu, s, m, c, self_term=self_term), values)


def test_zero_weight_component_drops_out():
    rng = np.random.default_rng(5)
    w, mu, s, m, c = _random_case(rng, k=2)
    base = kl_gmm_gaussian(w[None], mu[None], s[None], m[None], c[None])
    far = np.concatenate([mu, [[1e3, -1e3, 1e3]]])
    s3 = np.concatenate([s, [np.eye(3) * 1e-4]])
    w3 = np.concatenate([w, [0.0]])
    extended = kl_gmm_gaussian(w3[None], far[None], s3[None], m[None], c[None])
    np.testing.assert_allclose(extended, base, rtol=1e-12)
    assert np.all(np.isfinite(extended))


def test_bad_inputs():
    w = np.array([[0.5, 0.5]])
    mu = np.zeros((1, 2, 3))
    s = np.broadcast_to(np.eye(3), (1, 2, 3, 3)).copy()
    m = np.zeros((1, 3))
    c = np.eye(3)[None]
    with pytest.raises(ValueError, match="sum to 1"):
        kl_gmm_gaussian(w * 0.5, mu, s, m, c)
    with pytest.raises(ValueError, match="non-negative"):
        kl_gmm_gaussian(np.array([[1.5, -0.5]]), mu, s, m, c)
    with pytest.raises(ValueError, match="weights must have shape"):
        kl_gmm_gaussian(np.ones((1, 3)) / 3, mu, s, m, c)
    with pytest.raises(ValueError, match="covariance must have shape"):
        kl_gmm_gaussian(w, mu, s, m, np.eye(3))
    with pytest.raises(ValueError, match="positive definite"):
        kl_gmm_gaussian(w, mu, s, m, np.zeros((1, 3, 3)))
    with pytest.raises(ValueError, match="NaN"):
        kl_gmm_gaussian(w, mu, s, m * np.nan, c)
    with pytest.raises(ValueError, match="cov_q must end with"):
        gaussian_kl(np.zeros(3), np.eye(3), np.zeros(3), np.eye(2))


def test_asymmetric_covariances_are_rejected():
    # Cholesky reads one triangle only: this matrix factorises but is not a covariance.
    asym = np.array([[1.0, 0.0, 5.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    zero, eye = np.zeros(3), np.eye(3)
    with pytest.raises(ValueError, match=r"cov_p must be symmetric.*relative asymmetry of 1"):
        gaussian_kl(zero, asym, zero, eye)
    with pytest.raises(ValueError, match="cov_q must be symmetric"):
        gaussian_kl(zero, eye, zero, np.stack([eye, asym]))  # one bad matrix in a batch
    with pytest.raises(ValueError, match="cov must be symmetric"):
        gaussian_entropy(asym)
    w, mu = np.array([[0.5, 0.5]]), np.zeros((1, 2, 3))
    with pytest.raises(ValueError, match="covariances must be symmetric"):
        mixture_self_term(w, mu, np.stack([eye, asym])[None])
    with pytest.raises(ValueError, match="covariance must be symmetric"):
        kl_gmm_gaussian(w, mu, np.stack([eye, eye])[None], zero[None], asym[None])
    # round-off asymmetry, relative to the matrix's scale, is accepted
    for scale in (1e-6, 1.0, 1e6):
        cov = scale * (eye + 1e-12 * np.triu(np.ones((3, 3)), 1))
        assert gaussian_kl(zero, cov, zero, scale * eye) == pytest.approx(0.0, abs=1e-9)
