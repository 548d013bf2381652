"""Probabilistic thin-plate-spline transfer (ch. 12). Budget: < 2 s."""

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.interpolate import RBFInterpolator

from spil._util.linalg import is_spd
from spil.imitation.adaptation.tps_transfer import ProbabilisticThinPlateSpline, transfer_reference
from spil.imitation.reference import ReferenceTrajectory


def _landmarks(rng, p, d):
    x = rng.normal(size=(p, d))
    return x, x + 0.3 * rng.normal(size=(p, d))


def _random_spd(rng, p, d, scale=1.0):
    a = rng.normal(size=(p, d, d))
    return scale * (a @ np.swapaxes(a, -1, -2) + 0.2 * np.eye(d))


@pytest.mark.parametrize(
    "d, kernel", [(2, "thin_plate_spline"), (2, "auto"), (3, "linear"), (3, "auto"), (3, "cubic")]
)
@pytest.mark.parametrize("smoothing", [0.0, 0.1, 3.0])
def test_identity_covariances_equal_scipy_smoothing_spline(d, kernel, smoothing):
    rng = np.random.default_rng(0)
    x, y = _landmarks(rng, 15, d)
    warp = ProbabilisticThinPlateSpline(smoothing, kernel).fit(x, y)
    scipy_kernel = {2: "thin_plate_spline", 3: "linear"}[d] if kernel == "auto" else kernel
    ref = RBFInterpolator(x, y, kernel=scipy_kernel, smoothing=smoothing, degree=1)
    q = rng.normal(size=(40, d))
    assert_allclose(warp.transform(q), ref(q), atol=1e-10)


def test_isotropic_covariances_equal_per_point_smoothing():
    rng = np.random.default_rng(1)
    x, y = _landmarks(rng, 12, 2)
    s = rng.uniform(0.1, 4.0, 12)
    warp = ProbabilisticThinPlateSpline(0.5).fit(x, y, s[:, None, None] * np.eye(2))
    ref = RBFInterpolator(x, y, kernel="thin_plate_spline", smoothing=0.5 * s, degree=1)
    q = rng.normal(size=(30, 2))
    assert_allclose(warp.transform(q), ref(q), atol=1e-10)


@pytest.mark.parametrize("d", [2, 3])
def test_solution_minimises_the_weighted_energy_with_full_covariances(d):
    # Independent of the derivation: perturbing the optimum within the feasible set
    # (P^T C = 0) must not lower E = sum r_i^T Sigma_i^{-1} r_i + lambda tr(C^T G C).
    rng = np.random.default_rng(2)
    x, y = _landmarks(rng, 10, d)
    cov = _random_spd(rng, 10, d)
    lam = 0.3
    warp = ProbabilisticThinPlateSpline(lam).fit(x, y, cov)
    poly = np.hstack([x, np.ones((10, 1))])
    null = np.linalg.svd(poly.T)[2][d + 1 :].T  # basis of {C : P^T C = 0}
    from spil.imitation.adaptation.tps_transfer import _pairwise, _radial

    gram = _radial(warp.kernel_, _pairwise(x, x)[1])
    prec = np.linalg.inv(cov)

    def energy(c, a):
        r = y - gram @ c - poly @ a
        return np.einsum("ia,iab,ib->", r, prec, r) + lam * np.einsum("ia,ij,ja->", c, gram, c)

    e0 = energy(warp.coefficients_, warp.affine_)
    assert np.isclose(
        e0 - lam * warp.bending_energy(),
        np.einsum("ia,iab,ib->", warp.residuals_, prec, warp.residuals_),
    )
    for _ in range(20):
        dc = null @ rng.normal(size=(null.shape[1], d))
        da = rng.normal(size=(d + 1, d))
        for eps in (1e-3, 1e-1):
            assert energy(warp.coefficients_ + eps * dc, warp.affine_ + eps * da) > e0


def test_low_variance_landmarks_land_on_targets_as_smoothing_vanishes():
    rng = np.random.default_rng(3)
    x, y = _landmarks(rng, 12, 2)
    var = np.where(np.arange(12) < 6, 1e-3, 1.0)
    cov = var[:, None, None] * np.eye(2)
    errors = []
    for lam in (1.0, 1e-1, 1e-2, 1e-3):
        res = ProbabilisticThinPlateSpline(lam).fit(x, y, cov).residuals_
        errors.append(np.linalg.norm(res[:6], axis=1).max())
    assert np.all(np.diff(errors) < 0)
    assert errors[-1] < 1e-4
    exact = ProbabilisticThinPlateSpline(0.0).fit(x, y, cov)
    assert_allclose(exact.transform(x), y, atol=1e-10)


def test_high_variance_landmarks_deviate_more():
    rng = np.random.default_rng(4)
    x, y = _landmarks(rng, 16, 3)
    var = np.where(np.arange(16) % 2 == 0, 0.01, 10.0)
    warp = ProbabilisticThinPlateSpline(0.5).fit(x, y, var[:, None, None] * np.eye(3))
    dev = np.linalg.norm(warp.residuals_, axis=1)
    assert dev[1::2].mean() > 10 * dev[::2].mean()
    # Direction matters too: a landmark uncertain along one axis only deviates along it.
    cov = np.tile(np.diag([1e-4, 1e-4, 10.0]), (16, 1, 1))
    res = ProbabilisticThinPlateSpline(0.5).fit(x, y, cov).residuals_
    assert np.abs(res[:, :2]).max() < 1e-2 * np.abs(res[:, 2]).max()


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(5)
    for d in (2, 3):
        x, y = _landmarks(rng, 10, d)
        warp = ProbabilisticThinPlateSpline(0.1).fit(x, y, _random_spd(rng, 10, d))
        q = rng.normal(size=(25, d))
        h = 1e-6
        fd = np.stack(
            [(warp.transform(q + h * e) - warp.transform(q - h * e)) / (2 * h) for e in np.eye(d)],
            axis=-1,
        )
        assert_allclose(warp.jacobian(q), fd, atol=1e-6)


def test_affine_targets_are_reproduced_exactly_with_affine_covariances():
    # An affine map has zero bending energy: the warp is that map, and covariances transform
    # as A Sigma A^T everywhere.
    rng = np.random.default_rng(6)
    x = rng.normal(size=(9, 3))
    a = rng.normal(size=(3, 3)) + 2 * np.eye(3)
    b = rng.normal(size=3)
    warp = ProbabilisticThinPlateSpline(0.7).fit(x, x @ a.T + b, _random_spd(rng, 9, 3))
    q = rng.normal(size=(20, 3))
    cov = _random_spd(rng, 20, 3)
    mu, sig = warp.transform_gaussians(q, cov)
    assert_allclose(mu, q @ a.T + b, atol=1e-9)
    assert_allclose(sig, a @ cov @ a.T, rtol=1e-8, atol=1e-9)


def test_transfer_reference_keeps_covariances_spd_and_moves_landmarks():
    t = np.linspace(0, 1, 200)
    means = np.stack([np.cos(3 * t), np.sin(3 * t), t], axis=1)
    var = 1e-3 + 0.05 * np.sin(np.pi * t) ** 2
    covs = var[:, None, None] * np.eye(3) + 1e-4
    ref = ReferenceTrajectory(t, means, covs)
    idx = np.array([0, 60, 130, 199])
    targets = means[idx] + np.array([[0, 0, 0], [0.3, 0, 0.1], [0, -0.2, 0.2], [0.1, 0.1, 0]])
    out, warp = transfer_reference(ref, idx, targets, smoothing=1e-3)
    assert is_spd(out.covariances)
    # The end landmarks have low variance: they land on target.
    assert_allclose(out.means[[0, 199]], targets[[0, 3]], atol=1e-3)
    assert out.means.shape == (200, 3) and np.all(np.isfinite(out.means))


def test_bad_inputs():
    rng = np.random.default_rng(7)
    x, y = _landmarks(rng, 6, 2)
    with pytest.raises(ValueError, match="targets"):
        ProbabilisticThinPlateSpline().fit(x, y[:5])
    with pytest.raises(ValueError, match="smoothing"):
        ProbabilisticThinPlateSpline(-1.0).fit(x, y)
    with pytest.raises(ValueError, match="kernel"):
        ProbabilisticThinPlateSpline(kernel="gauss").fit(x, y)
    with pytest.raises(ValueError, match="symmetric positive definite"):
        ProbabilisticThinPlateSpline().fit(x, y, -np.tile(np.eye(2), (6, 1, 1)))
    with pytest.raises(ValueError, match="distinct"):
        ProbabilisticThinPlateSpline().fit(np.vstack([x, x[:1]]), np.vstack([y, y[:1]]))
    with pytest.raises(ValueError, match="hyperplane"):
        line = np.stack([np.arange(5.0), 2 * np.arange(5.0)], axis=1)
        ProbabilisticThinPlateSpline().fit(line, line)
    with pytest.raises(ValueError, match="D <= 3"):
        ProbabilisticThinPlateSpline().fit(rng.normal(size=(8, 4)), rng.normal(size=(8, 4)))
    with pytest.raises(RuntimeError, match="not fitted"):
        ProbabilisticThinPlateSpline().transform(x)
    warp = ProbabilisticThinPlateSpline().fit(x, y)
    with pytest.raises(ValueError, match="points"):
        warp.transform(np.zeros((3, 3)))
    ref = ReferenceTrajectory(np.linspace(0, 1, 6), x, np.tile(np.eye(2), (6, 1, 1)))
    with pytest.raises(ValueError, match="landmark_indices"):
        transfer_reference(ref, np.array([0, 1, 9]), y[:3])
    with pytest.raises(TypeError, match="reference"):
        transfer_reference(x, np.array([0, 1, 2]), y[:3])
