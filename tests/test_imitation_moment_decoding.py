"""Generic decoding from weighted moments against the numerical (per-point Newton) path."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from spil._util.linalg import spd_inverse
from spil.imitation.divergences import (
    JEFFREYS,
    KL,
    REVERSE_KL,
    DivergenceSplit,
    kl_rkl_combination,
)
from spil.imitation.estimator import StructuredPredictionEstimator as SP
from spil.imitation.moment_decoding import cov_step, mean_step, weighted_moments
from spil.imitation.reference import ReferenceTrajectory


def _reference(n=120, extent=1.0, d=2, seed=0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, n)
    mu = extent * np.stack([np.sin((3 + k) * t + k) for k in range(d)], axis=1)
    a = rng.normal(size=(d, d))
    base = a @ a.T + 0.3 * np.eye(d)
    cov = base[None] * (1.0 + 2.0 * t[:, None, None] ** 2)
    cov += np.einsum("n,ij->nij", np.sin(4 * t) ** 2, np.eye(d))
    return ReferenceTrajectory(t, mu, cov)


def _numerical(split):
    # the same losses without the moment form: decoded by per-point Newton iterations
    return DivergenceSplit("numerical " + split.name, split.mean_loss, split.cov_loss)


QUERIES = np.r_[np.linspace(0.0, 1.0, 6), -0.3, 1.4, 40.0, -1e6]


@pytest.mark.parametrize("split", [KL, REVERSE_KL, JEFFREYS], ids=lambda s: s.name)
@pytest.mark.parametrize("extent", [1e-3, 1.0, 1e3])
def test_moments_equal_numerical_decoding(split, extent):
    ref = _reference(extent=extent)
    m1, c1 = SP(mode=split).fit(ref).predict(QUERIES)
    m2, c2 = SP(mode=_numerical(split)).fit(ref).predict(QUERIES)
    assert_allclose(m1, m2, rtol=1e-6, atol=1e-6 * np.abs(m2).max())
    assert_allclose(c1, c2, rtol=1e-6, atol=1e-6 * np.abs(c2).max())


@settings(max_examples=6, deadline=None)
@given(
    a=st.floats(0.0, 10.0),
    b=st.floats(1e-3, 10.0),
    extent=st.sampled_from([0.1, 10.0]),
    d=st.sampled_from([1, 3]),
)
def test_any_combination_equals_numerical_decoding(a, b, extent, d):
    split = kl_rkl_combination(a, b)
    ref = _reference(n=60, extent=extent, d=d, seed=3)
    q = QUERIES[[0, 3, 6, 8]]
    m1, c1 = SP(mode=split).fit(ref).predict(q)
    m2, c2 = SP(mode=_numerical(split)).fit(ref).predict(q)
    assert_allclose(m1, m2, rtol=1e-6, atol=1e-6 * np.abs(m2).max())
    assert_allclose(c1, c2, rtol=1e-6, atol=1e-6 * np.abs(c2).max())


def _random_problem(rng, q=5, n=30, d=3):
    mu_n = rng.normal(size=(n, d))
    a = rng.normal(size=(n, d, d))
    sig_n = a @ np.swapaxes(a, 1, 2) + 0.2 * np.eye(d)
    w = rng.random((q, n))
    w /= w.sum(axis=1, keepdims=True)
    return w, mu_n, sig_n, spd_inverse(sig_n)


def test_weighted_moments_are_the_explicit_sums():
    rng = np.random.default_rng(0)
    w, mu_n, sig_n, p_n = _random_problem(rng)
    w[0, :3] -= 0.05  # signed weights are allowed
    mom = weighted_moments(w, mu_n, sig_n, p_n)
    assert_allclose(mom.total, w.sum(1))
    assert_allclose(mom.mean, np.einsum("qn,ni->qi", w, mu_n))
    second = np.einsum("qn,nij->qij", w, sig_n + np.einsum("ni,nj->nij", mu_n, mu_n))
    assert_allclose(mom.second, second)
    assert_allclose(mom.precision, np.einsum("qn,nij->qij", w, p_n))
    assert_allclose(mom.precision_mean, np.einsum("qn,nij,nj->qi", w, p_n, mu_n))
    mu = rng.normal(size=(w.shape[0], 3))
    diff = mu[:, None] - mu_n[None]
    spread = np.einsum("qn,qnij->qij", w, sig_n + diff[..., :, None] * diff[..., None, :])
    assert_allclose(mom.spread(mu), spread, atol=1e-12)


@pytest.mark.parametrize("weights", [(1.0, 0.0), (0.0, 1.0), (1.0, 1.0), (0.2, 7.0), (7.0, 0.2)])
def test_block_minimisers_zero_the_loss_gradients(weights):
    rng = np.random.default_rng(1)
    w, mu_n, sig_n, p_n = _random_problem(rng)
    split = kl_rkl_combination(*weights)
    mom = weighted_moments(w, mu_n, sig_n, p_n)
    a = rng.normal(size=(w.shape[0], 3, 3))
    sig = a @ np.swapaxes(a, 1, 2) + np.eye(3)
    sig_inv = spd_inverse(sig)
    mu = mean_step(*weights, mom, sig_inv)
    _, g = split.mean_loss(mu, sig, sig_inv, mu_n, sig_n, p_n)
    assert np.abs(np.einsum("qn,qni->qi", w, g)).max() < 1e-10
    s = cov_step(*weights, mom, mu)
    s_inv = spd_inverse(s)
    assert np.linalg.eigvalsh(s).min() > 0
    loss, g = split.cov_loss(mu, s, s_inv, mu_n, sig_n, p_n)
    assert np.abs(np.einsum("qn,qnij->qij", w, g)).max() < 1e-10 * np.abs(s_inv).max()
    # a minimum, not a saddle: SPD perturbations of either sign raise the objective
    f0 = np.sum(w * loss, axis=1)
    for sign in (1.0, -1.0):
        b = rng.normal(size=s.shape) * 1e-2
        t = s + sign * (b @ np.swapaxes(b, 1, 2))
        lt, _ = split.cov_loss(mu, t, spd_inverse(t), mu_n, sig_n, p_n)
        assert np.all(np.sum(w * lt, axis=1) > f0)


@pytest.mark.parametrize(
    "weights, error, match",
    [
        ((-1.0, 1.0), ValueError, r"kl_rkl_weights\[0\]"),
        ((1.0, np.nan), ValueError, r"kl_rkl_weights\[1\]"),
        ((0.0, 0.0), ValueError, "both be zero"),
        ([1.0, 1.0], TypeError, "pair"),
        ((1.0,), TypeError, "pair"),
    ],
)
def test_moment_form_is_validated(weights, error, match):
    with pytest.raises(error, match=match):
        DivergenceSplit("bad", JEFFREYS.mean_loss, JEFFREYS.cov_loss, weights)


def test_combination_losses_are_the_weighted_sums():
    rng = np.random.default_rng(2)
    w, mu_n, sig_n, p_n = _random_problem(rng, q=2)
    mu = rng.normal(size=(2, 3))
    sig = np.broadcast_to(np.eye(3) * 2.0, (2, 3, 3))
    args = (mu, sig, spd_inverse(sig), mu_n, sig_n, p_n)
    split = kl_rkl_combination(0.4, 1.5)
    for fn, kl, rkl in (
        (split.mean_loss, KL.mean_loss, REVERSE_KL.mean_loss),
        (split.cov_loss, KL.cov_loss, REVERSE_KL.cov_loss),
    ):
        (l, g), (l1, g1), (l2, g2) = fn(*args), kl(*args), rkl(*args)
        assert_allclose(l, 0.4 * l1 + 1.5 * l2)
        assert_allclose(g, 0.4 * g1 + 1.5 * g2)
    with pytest.raises(ValueError, match="rkl_weight"):
        kl_rkl_combination(1.0, -2.0)
