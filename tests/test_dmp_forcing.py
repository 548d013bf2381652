"""Canonical system and forcing-term approximator, Eqs. (11.5)-(11.8). Budget: < 2 s."""

import numpy as np
import pytest
from numpy.testing import assert_allclose
from sklearn.linear_model import Ridge

from spil.imitation.dmp import CanonicalSystem, NormalizedGaussianBasis, lwr_weights, ridge_weights


def test_phase_solves_canonical_ode_and_inverts():
    cs = CanonicalSystem(alpha_s=5.0)
    u = np.linspace(0.0, 1.5, 3001)
    s = cs.phase(u)
    assert s[0] == 1.0
    ds = np.gradient(s, u, edge_order=2)
    assert_allclose(ds, -5.0 * s, rtol=1e-5, atol=1e-8)
    assert_allclose(cs.normalised_time(s), u, atol=1e-12)
    with pytest.raises(ValueError, match="s must lie"):
        cs.normalised_time([0.0])
    with pytest.raises(ValueError, match="alpha_s"):
        CanonicalSystem(alpha_s=-1.0)


def test_basis_centres_widths_and_overlap():
    basis = NormalizedGaussianBasis(n_basis=8, alpha_s=4.0, overlap=0.3)
    assert basis.centers[0] == 1.0
    assert_allclose(basis.centers[-1], np.exp(-4.0))
    psi = basis.kernels(basis.centers[1:])
    # kernel j evaluated at centre j+1 has the requested height
    assert_allclose(np.diag(psi[:, :-1]), 0.3, rtol=1e-12)


def test_features_rows_sum_to_phase_and_survive_far_phases():
    basis = NormalizedGaussianBasis(n_basis=15, alpha_s=25 / 3)
    s = np.concatenate([np.exp(-np.linspace(0, 30, 500)), [1e-300]])
    a = basis.features(s)
    assert a.shape == (501, 15)
    assert np.all(a >= 0) and np.all(np.isfinite(a))
    assert_allclose(a.sum(axis=1), s, rtol=1e-12)


def test_ridge_weights_match_sklearn():
    rng = np.random.default_rng(1)
    basis = NormalizedGaussianBasis(n_basis=12)
    feats = basis.features(np.exp(-np.linspace(0, 25 / 3, 300)))
    targets = rng.normal(size=(300, 3))
    ours = ridge_weights(feats, targets, reg=1e-3)
    ref = Ridge(alpha=1e-3, fit_intercept=False, solver="cholesky").fit(feats, targets).coef_
    assert ours.shape == (3, 12)
    assert_allclose(ours, ref, rtol=1e-7, atol=1e-9)


def test_lwr_weights_are_per_kernel_weighted_least_squares():
    rng = np.random.default_rng(2)
    basis = NormalizedGaussianBasis(n_basis=6)
    s = np.exp(-np.linspace(0, 25 / 3, 200))
    psi = basis.kernels(s)
    targets = rng.normal(size=(200, 2))
    ours = lwr_weights(psi, s, targets, reg=0.0)
    for j in range(6):
        sw = np.sqrt(psi[:, j])
        for d in range(2):
            ref, *_ = np.linalg.lstsq((sw * s)[:, None], sw * targets[:, d], rcond=None)
            assert_allclose(ours[d, j], ref[0], rtol=1e-9)


def test_forcing_bad_inputs():
    with pytest.raises(ValueError, match="n_basis"):
        NormalizedGaussianBasis(n_basis=0)
    with pytest.raises(ValueError, match="overlap"):
        NormalizedGaussianBasis(overlap=1.0)
    with pytest.raises(ValueError, match="targets must have shape"):
        ridge_weights(np.ones((5, 2)), np.ones((4, 1)))
    with pytest.raises(ValueError, match="NaN"):
        ridge_weights(np.ones((5, 2)), np.full((5, 1), np.nan))
    with pytest.raises(ValueError, match="s must have 1"):
        NormalizedGaussianBasis().features(np.ones((2, 2)))
