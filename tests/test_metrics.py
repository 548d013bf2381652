"""Imitation-fidelity metrics C_m and C_cov of thesis 9.1.1 (budget: < 1 s)."""

import numpy as np
import pytest
import scipy.linalg as sla
from numpy.testing import assert_allclose

from spil.imitation.metrics import covariance_error, mean_error, spd_distances


def _random_spd(rng, n, d):
    a = rng.normal(size=(n, d, d))
    return a @ np.swapaxes(a, 1, 2) + 0.1 * np.eye(d)


def _geodesic_scipy(a, b):
    # ||logm(B^{-1/2} A B^{-1/2})||_F with scipy's matrix functions
    root_inv = sla.fractional_matrix_power(b, -0.5)
    inner = root_inv @ a @ root_inv
    return np.linalg.norm(sla.logm(0.5 * (inner + inner.T)), "fro")


def _geodesic_eigh(a, b):
    # the generalised eigenvalues of (A, B) are the spectrum of B^{-1/2} A B^{-1/2}
    return np.sqrt(np.sum(np.log(sla.eigh(a, b, eigvals_only=True)) ** 2))


def test_mean_error_is_the_unnormalised_root_sum_of_squares():
    rng = np.random.default_rng(0)
    ref, pred = rng.normal(size=(40, 3)), rng.normal(size=(40, 3))
    assert mean_error(pred, ref) == pytest.approx(np.linalg.norm((pred - ref).ravel()))
    assert mean_error(ref, ref) == 0.0


@pytest.mark.filterwarnings("ignore:logm result may be inaccurate:RuntimeWarning")
@pytest.mark.parametrize("d", [1, 2, 4])
def test_covariance_error_matches_scipy(d):
    rng = np.random.default_rng(d)
    a, b = _random_spd(rng, 12, d), _random_spd(rng, 12, d)
    dist = spd_distances(a, b)
    assert_allclose(dist, [_geodesic_scipy(x, y) for x, y in zip(a, b)], rtol=1e-8)
    assert_allclose(dist, [_geodesic_eigh(x, y) for x, y in zip(a, b)], rtol=1e-10)
    assert covariance_error(a, b) == pytest.approx(np.sqrt(np.sum(dist**2)), rel=1e-12)


def test_covariance_error_is_an_affine_invariant_distance():
    rng = np.random.default_rng(3)
    a, b = _random_spd(rng, 8, 3), _random_spd(rng, 8, 3)
    g = rng.normal(size=(3, 3)) + 3 * np.eye(3)
    assert_allclose(spd_distances(a, a), 0.0, atol=1e-12)
    assert_allclose(spd_distances(a, b), spd_distances(b, a), rtol=1e-10)
    assert_allclose(spd_distances(g @ a @ g.T, g @ b @ g.T), spd_distances(a, b), rtol=1e-8)
    # scaling by s is a distance |log s| sqrt(D)
    assert_allclose(spd_distances(4.0 * b, b), np.log(4.0) * np.sqrt(3), rtol=1e-12)


def test_rounding_level_asymmetry_is_accepted():
    rng = np.random.default_rng(4)
    a, b = _random_spd(rng, 5, 2), _random_spd(rng, 5, 2)
    noisy = a.copy()
    noisy[:, 0, 1] *= 1 + 1e-14
    assert_allclose(spd_distances(noisy, b), spd_distances(a, b), rtol=1e-12)


def test_covariance_error_bad_inputs():
    rng = np.random.default_rng(5)
    a, b = _random_spd(rng, 5, 2), _random_spd(rng, 5, 2)
    skew = a.copy()
    skew[2, 0, 1] += 0.1  # not a covariance: no longer silently symmetrised
    with pytest.raises(ValueError, match=r"symmetric.*predicted_covariances\[2\]"):
        covariance_error(skew, b)
    with pytest.raises(ValueError, match=r"symmetric.*reference_covariances\[2\]"):
        covariance_error(a, skew)
    with pytest.raises(ValueError, match=r"symmetric.*a\[2\]"):
        spd_distances(skew, b)
    indefinite = a.copy()
    indefinite[1] = np.diag([1.0, -1.0])
    with pytest.raises(ValueError, match="predicted_covariances must contain positive definite"):
        covariance_error(indefinite, b)
    with pytest.raises(ValueError, match="reference_covariances must contain positive definite"):
        covariance_error(a, indefinite)
    with pytest.raises(ValueError, match=r"predicted_covariances must have shape \(5, 2, 2\)"):
        covariance_error(a[:4], b)
    with pytest.raises(ValueError, match="reference_covariances must have 3 dimension"):
        covariance_error(a, b[0])
    with pytest.raises(ValueError, match=r"\(N, D, D\)"):
        covariance_error(np.ones((5, 2, 3)), np.ones((5, 2, 3)))
    nan = a.copy()
    nan[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="predicted_covariances contains NaN"):
        covariance_error(nan, b)
    with pytest.raises(TypeError, match="reference_covariances"):
        covariance_error(a, "b")


def test_mean_error_bad_inputs():
    ref = np.zeros((6, 2))
    with pytest.raises(ValueError, match=r"predicted_means must have shape \(6, 2\)"):
        mean_error(np.zeros((5, 2)), ref)
    with pytest.raises(ValueError, match="reference_means must have 2 dimension"):
        mean_error(np.zeros(6), np.zeros(6))
    with pytest.raises(ValueError, match="predicted_means contains NaN"):
        mean_error(np.full((6, 2), np.nan), ref)
    with pytest.raises(TypeError, match="predicted_means"):
        mean_error(None, ref)
