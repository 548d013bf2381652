"""The fast E/M steps against straightforward per-component implementations (same iterates)."""

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.linalg import solve_triangular
from scipy.special import logsumexp

from spil.imitation import gmm as gmm_module
from spil.imitation.gmm import ConvergenceWarning, GaussianMixture


def reference_e_step(X, weights, means, chols, work=None):
    # one triangular solve per component, scipy's logsumexp (``work``: the fast step's buffers)
    k, d = means.shape
    log_prob = np.empty((X.shape[0], k))
    for j in range(k):
        z = solve_triangular(chols[j], (X - means[j]).T, lower=True)
        log_prob[:, j] = (
            np.log(weights[j])
            - np.sum(np.log(np.diag(chols[j])))
            - 0.5 * (d * np.log(2 * np.pi) + np.sum(z * z, axis=0))
        )
    log_norm = logsumexp(log_prob, axis=1)
    return log_norm, np.exp(log_prob - log_norm[:, None])  # (N,), responsibilities (N, K)


def reference_m_step(X, w, resp, reg_covar, work=None):
    wr = resp * w[:, None]
    nk = wr.sum(axis=0) + gmm_module._EPS
    means = (wr.T @ X) / nk[:, None]
    covs = np.stack(
        [
            np.cov(X.T, aweights=wr[:, j], bias=True) * wr[:, j].sum() / nk[j]
            + reg_covar * np.eye(X.shape[1])
            for j in range(means.shape[0])
        ]
    ).reshape(-1, X.shape[1], X.shape[1])
    return nk / nk.sum(), means, covs


def _problem(seed, n, d, k, scale, offset):
    rng = np.random.default_rng(seed)
    X = offset + scale * rng.normal(size=(n, d)) * rng.uniform(0.1, 3.0, size=d)
    means = X[rng.choice(n, size=k, replace=False)]
    a = rng.normal(size=(k, d, d)) * scale
    covs = a @ np.swapaxes(a, 1, 2) + 0.1 * scale**2 * np.eye(d)
    weights = rng.dirichlet(np.ones(k))
    return X, weights, means, covs


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    d=st.integers(1, 4),
    k=st.integers(1, 6),
    log_scale=st.floats(-4.0, 4.0),
    offset=st.sampled_from([0.0, 30.0, -1e3]),
)
def test_steps_equal_per_component_reference(seed, d, k, log_scale, offset):
    scale = 10.0**log_scale
    X, weights, means, covs = _problem(seed, 80, d, k, scale, offset * scale)
    chols = np.linalg.cholesky(covs)
    log_norm, resp = gmm_module._e_step(X, weights, means, chols)
    ref_norm, ref_resp = reference_e_step(X, weights, means, chols)
    assert resp.shape == (80, k)
    assert_allclose(log_norm, ref_norm, rtol=1e-10, atol=1e-10)
    assert_allclose(resp, ref_resp, atol=1e-10)
    w = np.random.default_rng(seed).uniform(0.0, 2.0, 80)
    for ours, ref in zip(
        gmm_module._m_step(X, w, ref_resp, 1e-6 * scale**2),
        reference_m_step(X, w, ref_resp, 1e-6 * scale**2),
    ):
        assert_allclose(ours, ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())


def test_extreme_log_densities_stay_finite():
    # points millions of standard deviations from every component: no over/underflow
    X, weights, means, covs = _problem(0, 20, 2, 3, 1.0, 0.0)
    X[:5] += 1e7
    log_norm, resp = gmm_module._e_step(X, weights, means, np.linalg.cholesky(covs))
    ref_norm, ref_resp = reference_e_step(X, weights, means, np.linalg.cholesky(covs))
    assert np.all(np.isfinite(log_norm)) and np.all(np.isfinite(resp))
    assert_allclose(log_norm, ref_norm, rtol=1e-12)
    assert_allclose(resp.sum(axis=1), 1.0)
    assert_allclose(resp, ref_resp, atol=1e-14)


@pytest.mark.parametrize("k", [1, 5])
def test_em_iterates_equal_the_reference_steps(k, monkeypatch):
    X, weights, means, covs = _problem(3, 400, 3, k, 2.0, 50.0)
    init = dict(weights_init=weights, means_init=means, covariances_init=covs)

    def fit():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            return GaussianMixture(k, tol=0.0, max_iter=40, **init).fit(X)

    ours = fit()
    monkeypatch.setattr(gmm_module, "_e_step", reference_e_step)
    monkeypatch.setattr(gmm_module, "_m_step", reference_m_step)
    ref = fit()
    assert_allclose(ours.lower_bound_, ref.lower_bound_, rtol=1e-10)
    assert_allclose(ours.weights_, ref.weights_, rtol=1e-8, atol=1e-12)
    assert_allclose(ours.means_, ref.means_, rtol=1e-8)
    assert_allclose(ours.covariances_, ref.covariances_, rtol=1e-8, atol=1e-10)


def test_steps_with_and_without_work_buffers_are_bit_identical():
    X, weights, means, covs = _problem(5, 300, 3, 4, 3.0, 20.0)
    chols = np.linalg.cholesky(covs)
    work = gmm_module._EMWork(X, 4)
    w = np.random.default_rng(5).uniform(0.5, 1.5, 300)
    for _ in range(2):  # the second pass reuses buffers that hold the first pass's values
        norm_a, resp_a = gmm_module._e_step(X, weights, means, chols)
        norm_b, resp_b = gmm_module._e_step(X, weights, means, chols, work)
        np.testing.assert_array_equal(norm_a, norm_b)
        np.testing.assert_array_equal(resp_a, resp_b)
        resp = resp_a.copy()
        for a, b in zip(
            gmm_module._m_step(X, w, resp, 1e-6), gmm_module._m_step(X, w, resp, 1e-6, work)
        ):
            np.testing.assert_array_equal(a, b)
