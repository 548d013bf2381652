"""Activation schedules, Gaussian-product blending and the joint mixture (eqs. 10.1-10.5).
Budget: < 3 s."""

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid
from scipy.stats import multivariate_normal

from spil._util.linalg import is_spd
from spil.imitation.sequencing import (
    ActivationSchedule,
    TimeVaryingMixture,
    blend_gaussians,
    normalized_gaussian_basis,
    null_space_velocities,
    sequence_references,
)


def _spd(rng, d, scale=1.0):
    a = rng.normal(size=(d, d)) * scale
    return a @ a.T + 0.1 * scale**2 * np.eye(d)


def test_default_schedule_matches_figure_10_4():
    sched = ActivationSchedule()
    t = np.linspace(0, 20, 2001)
    pi = sched.weights(t)
    assert pi.shape == (t.size, 2)
    np.testing.assert_allclose(pi.sum(axis=1), 1.0, atol=1e-14)
    assert np.all((pi > 0) & (pi < 1))
    # Cleaning owns the middle, pick-and-place the rest; 5 s versus 15 s of activation.
    assert pi[t == 10.0, 1] > 0.999 and pi[0, 0] > 0.999 and pi[-1, 0] > 0.999
    assert np.trapezoid(pi[:, 1], t) == pytest.approx(5.0, abs=1e-6)
    assert np.trapezoid(pi[:, 0], t) == pytest.approx(15.0, abs=1e-6)
    # Smooth: bounded slope (1 / (2 w) for the tanh edge).
    assert np.max(np.abs(np.diff(pi[:, 1]) / np.diff(t))) <= 1.0 / (2 * sched.transition) + 1e-3


def test_task_clocks_integrate_activations():
    sched = ActivationSchedule(windows=((1, 5.0, 10.0),), transition=0.8)
    t = np.linspace(0, 20, 4001)
    clocks = sched.task_times(t, [15.0, 5.0])
    pi = sched.weights(t)
    numeric = cumulative_trapezoid(pi, t, axis=0, initial=0)
    numeric = numeric / numeric[-1] * np.array([15.0, 5.0])
    np.testing.assert_allclose(clocks, numeric, atol=1e-5)
    np.testing.assert_allclose(clocks[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(clocks[-1], [15.0, 5.0], rtol=1e-12)
    assert np.all(np.diff(clocks, axis=0) >= 0)


def test_schedule_three_tasks_and_validation():
    sched = ActivationSchedule(n_tasks=3, windows=((1, 2.0, 6.0), (2, 9.0, 14.0)))
    pi = sched.weights(np.linspace(0, 20, 500))
    np.testing.assert_allclose(pi.sum(axis=1), 1.0, atol=1e-14)
    assert np.all(pi >= 0)
    with pytest.raises(ValueError, match="overlap"):
        ActivationSchedule(n_tasks=3, windows=((1, 2.0, 6.0), (2, 5.0, 9.0)))
    with pytest.raises(ValueError, match="on < off"):
        ActivationSchedule(windows=((1, 6.0, 2.0),))
    with pytest.raises(ValueError, match="non-base"):
        ActivationSchedule(windows=((0, 2.0, 6.0),))
    with pytest.raises(ValueError, match="transition"):
        ActivationSchedule(transition=0.0)
    with pytest.raises(ValueError, match="task_durations"):
        sched.task_times([0.0], [1.0, 2.0])


def test_blend_is_the_weighted_product_of_densities():
    rng = np.random.default_rng(0)
    k, d = 3, 3
    w = np.array([[0.2, 0.5, 0.3]])
    mu = rng.normal(size=(1, k, d))
    cov = np.array([[_spd(rng, d) for _ in range(k)]])
    mean, sigma = blend_gaussians(w, mu, cov)
    x = rng.normal(size=(20, d))
    log_prod = sum(w[0, i] * multivariate_normal(mu[0, i], cov[0, i]).logpdf(x) for i in range(k))
    diff = log_prod - multivariate_normal(mean[0], sigma[0]).logpdf(x)
    # prod_k N_k^{pi_k} is proportional to the blended Gaussian: the log-ratio is constant.
    np.testing.assert_allclose(diff, diff[0], atol=1e-9)
    # Same as the thesis's literal form (10.2) with Sigma_k / pi_k.
    prec = sum(np.linalg.inv(cov[0, i] / w[0, i]) for i in range(k))
    lit_cov = np.linalg.inv(prec)
    lit_mean = lit_cov @ sum(np.linalg.solve(cov[0, i] / w[0, i], mu[0, i]) for i in range(k))
    np.testing.assert_allclose(sigma[0], lit_cov, rtol=1e-10)
    np.testing.assert_allclose(mean[0], lit_mean, rtol=1e-10)


def test_blend_handles_vanishing_activations():
    rng = np.random.default_rng(1)
    mu = rng.normal(size=(3, 2, 3))
    cov = np.array([[_spd(rng, 3) for _ in range(2)] for _ in range(3)])
    w = np.array([[1.0, 0.0], [1.0 - 1e-300, 1e-300], [0.0, 1.0]])
    mean, sigma = blend_gaussians(w, mu, cov)
    assert np.all(np.isfinite(mean)) and is_spd(sigma)
    np.testing.assert_allclose(mean[0], mu[0, 0], rtol=1e-12)
    np.testing.assert_allclose(sigma[0], cov[0, 0], rtol=1e-10)
    np.testing.assert_allclose(mean[2], mu[2, 1], rtol=1e-12)
    # Equal covariances: the mean is the activation-weighted mean, the covariance unchanged.
    c = _spd(rng, 3)
    w = np.array([[0.3, 0.7]])
    m2, s2 = blend_gaussians(w, mu[:1], np.broadcast_to(c, (1, 2, 3, 3)))
    np.testing.assert_allclose(m2[0], 0.3 * mu[0, 0] + 0.7 * mu[0, 1], rtol=1e-10)
    np.testing.assert_allclose(s2[0], c, rtol=1e-10)
    with pytest.raises(ValueError, match="positive activation"):
        blend_gaussians(np.zeros((1, 2)), mu[:1], cov[:1])
    with pytest.raises(ValueError, match="non-negative"):
        blend_gaussians(np.array([[1.5, -0.5]]), mu[:1], cov[:1])
    with pytest.raises(ValueError, match="covariances must have shape"):
        blend_gaussians(w, mu[:1], cov[:1, :, :2, :2])


def test_mixture_moments_against_samples():
    rng = np.random.default_rng(2)
    w = np.array([[0.25, 0.75]])
    mu = rng.normal(size=(1, 2, 2))
    cov = np.array([[_spd(rng, 2, 0.5) for _ in range(2)]])
    mix = TimeVaryingMixture(w, mu, cov)
    mean, sigma = mix.moments()
    n = 400_000
    comp = rng.choice(2, size=n, p=w[0])
    x = mu[0, comp] + np.einsum(
        "nij,nj->ni", np.linalg.cholesky(cov[0])[comp], rng.normal(size=(n, 2))
    )
    np.testing.assert_allclose(mean[0], x.mean(0), atol=0.01)
    np.testing.assert_allclose(sigma[0], np.cov(x.T), atol=0.02)
    with pytest.raises(ValueError, match="sum to 1"):
        TimeVaryingMixture(w * 2, mu, cov)


def test_basis_and_null_space_velocities():
    t = np.linspace(0, 20, 201)
    phi = normalized_gaussian_basis(t, 5, 20.0)
    assert phi.shape == (201, 5)
    np.testing.assert_allclose(phi.sum(axis=1), 1.0, atol=1e-14)
    # Each basis peaks at its centre.
    np.testing.assert_array_equal(np.argmax(phi, axis=0), [0, 50, 100, 150, 200])
    theta = np.arange(35.0).reshape(5, 7)
    vel = null_space_velocities(theta, phi)
    np.testing.assert_allclose(vel, null_space_velocities(theta.ravel(), phi))
    # A constant Theta gives a constant velocity (partition of unity).
    np.testing.assert_allclose(null_space_velocities(np.ones((5, 7)), phi), 1.0)
    far = normalized_gaussian_basis(np.array([1e6]), 5, 20.0)
    assert np.all(np.isfinite(far)) and far[0, -1] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="O \\* d"):
        null_space_velocities(np.ones(36), phi)
    with pytest.raises(ValueError, match="n_basis"):
        normalized_gaussian_basis(t, 0, 20.0)


def test_sequence_references_combines_everything():
    rng = np.random.default_rng(3)
    sched = ActivationSchedule()

    def const(mean, cov):
        return lambda s: (np.tile(mean, (len(s), 1)), np.tile(cov, (len(s), 1, 1)))

    cart = [const(rng.normal(size=3), _spd(rng, 3, 0.1)) for _ in range(2)]
    joint = [const(rng.normal(size=7), _spd(rng, 7, 0.1)) for _ in range(2)]
    t = np.linspace(0, 20, 201)
    ref = sequence_references(sched, t, [15.0, 5.0], cart, joint)
    assert ref.cartesian_mean.shape == (201, 3) and is_spd(ref.cartesian_covariance)
    assert ref.joint.means.shape == (201, 2, 7)
    np.testing.assert_allclose(ref.joint.weights, sched.weights(t))
    mid = np.argmin(np.abs(t - 10.0))
    np.testing.assert_allclose(ref.cartesian_mean[mid], ref.task_cartesian_means[mid, 1], atol=1e-3)
