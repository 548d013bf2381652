"""Edge cases of the manifold layer: sums near the cut locus, bad shapes, huge tangent
vectors, manifold equality, the full covariance (8.8), bounded cancellation and the
iterative GMR mean on curved outputs. Budget: ~5 s."""

import warnings

import numpy as np
import pytest
from scipy.stats import norm

from spil.imitation.manifolds import (
    Euclidean,
    GeneralizedCylinder,
    ProductManifold,
    Sphere,
    UnitQuaternions,
)
from spil.imitation.manifolds.base import Manifold
from spil.imitation.manifolds.demos import sphere_u_demos
from spil.imitation.manifolds.estimator import ManifoldStructuredPredictionEstimator
from spil.imitation.manifolds.frechet import FrechetConvergenceWarning
from spil.imitation.manifolds.gmr import RiemannianGMR, fit_manifold_reference


def _near_antipodal(m, p, gap, rng):
    """A point whose cosine with ``p`` (relative to the centre) is ``-1 + gap``."""
    anti = 2 * m.center - p
    v = m.random_tangent(rng, anti, 1.0)
    v *= np.sqrt(2 * gap) * m.radius / np.linalg.norm(v)
    return m.exp(anti, v)


@pytest.mark.parametrize("manifold", [Sphere(2), Sphere(3, 2.0, [1, 0, 0, 1])], ids=repr)
def test_fast_sphere_sums_match_per_pair_maps_near_the_cut_locus(manifold):
    m = manifold
    rng = np.random.default_rng(0)
    mu = m.random_points(rng, 6)
    pts = m.random_points(rng, 50)
    for i, gap in enumerate([3e-16, 1e-13, 1e-10, 1e-6, 1e-4, 1e-3]):
        pts[i] = _near_antipodal(m, mu[i], gap, rng)
    w = rng.uniform(-0.2, 1.0, (6, 50))
    step, obj = m.weighted_log_sum(mu, pts, w)
    step_ref, obj_ref = Manifold.weighted_log_sum(m, mu, pts, w)
    np.testing.assert_allclose(step, step_ref, atol=1e-12 * m.radius)
    np.testing.assert_allclose(obj, obj_ref, atol=1e-12 * m.radius**2)
    eye = np.eye(m.dim)
    covs = m.covariance_from_intrinsic(pts, 0.1 * eye + 0.02 * rng.random((50, 1, 1)) * eye)
    cov = m.weighted_transported_covariance(mu, pts, covs, w)
    cov_ref = Manifold.weighted_transported_covariance(m, mu, pts, covs, w)
    np.testing.assert_allclose(cov, cov_ref, atol=1e-12)


MANIFOLDS = [
    Sphere(2),
    UnitQuaternions(),
    GeneralizedCylinder(),
    Euclidean(3),
    ProductManifold([Euclidean(3), UnitQuaternions()]),
]


@pytest.mark.parametrize("manifold", MANIFOLDS, ids=repr)
def test_public_maps_reject_wrong_last_axis_and_non_finite_input(manifold):
    m = manifold
    p = m.random_points(np.random.default_rng(1), 2)
    bad = np.ones((2, m.ambient_dim + 1))
    for name, call in {
        "exp": lambda x: m.exp(x, x),
        "log": lambda x: m.log(x, x),
        "dist": lambda x: m.dist(x, x),
        "retract": lambda x: m.retract(x, x),
        "transport": lambda x: m.transport(x, x, x),
        "project_tangent": lambda x: m.project_tangent(x, x),
        "project": m.project,
        "on_manifold_error": m.on_manifold_error,
        "tangent_basis": m.tangent_basis,
    }.items():
        with pytest.raises(ValueError, match=rf"must have shape \(\.\.\., {m.ambient_dim}\)"):
            call(bad)
        nan = p.copy()
        nan[0, 0] = np.nan
        with pytest.raises(ValueError, match="NaN or inf"):
            call(nan)
        assert np.all(np.isfinite(call(p))), name


def test_sphere_exp_and_retract_survive_huge_and_normal_vectors():
    s2 = Sphere(2, radius=0.5, center=[1.0, 2.0, 3.0])
    p = s2.project(np.array([1.0, 2.0, 4.0]))
    huge = [1e308, 1e308, 0.0]
    for v in ([1e300, 0.0, 0.0], [0.0, 1e-300, 0.0], huge):
        outs = [s2.retract(p, v)] + ([] if v is huge else [s2.exp(p, v)])
        for out in outs:
            assert np.all(np.isfinite(out))
            assert s2.on_manifold_error(out) < 1e-15
    # A purely normal vector has no tangent part: the retraction stays put.
    np.testing.assert_allclose(s2.retract(p, -(p - s2.center)), p, atol=1e-15)
    with pytest.raises(ValueError, match="too long"):  # |v| / r overflows
        s2.exp(p, huge)


def test_manifold_equality_compares_parameters_exactly():
    assert Sphere(2, 1.0) == Sphere(2, 1.0)
    assert hash(Sphere(2, 1.0, [0, 0, 1])) == hash(Sphere(2, 1.0, [0, 0, 1]))
    assert Sphere(2, 1.0) != Sphere(2, 1.0000004)  # both print as radius=1
    assert Sphere(2, 1.0) != Sphere(2, 1.0, [0, 0, 1e-9])
    assert UnitQuaternions() != Sphere(3)
    assert GeneralizedCylinder() == GeneralizedCylinder()
    assert ProductManifold([Euclidean(3), Sphere(2)]) != ProductManifold([Euclidean(3), Sphere(3)])


def test_estimator_rejects_a_reference_on_a_slightly_different_sphere():
    s2 = Sphere(2, 1.0)
    t, p = sphere_u_demos(s2, n_points=20)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref, _ = fit_manifold_reference(s2, t.ravel(), p.reshape(-1, 3), np.linspace(0, 1, 30))
    est = ManifoldStructuredPredictionEstimator(Sphere(2, 1.0000004))
    with pytest.raises(ValueError, match="reference lives on"):
        est.fit(ref)


def test_cylinder_angle_at_the_cut_locus_is_plus_pi():
    cyl = GeneralizedCylinder()
    for phi in (np.pi / 2, 2.0, np.pi, 0.0, 0.5, -2.0):
        p = cyl.from_cylindrical([1.0, 0.0, phi])
        q = cyl.from_cylindrical([1.0, 0.3, phi + np.pi])
        np.testing.assert_allclose(cyl.to_intrinsic(p, cyl.log(p, q)), [0.0, 0.3, np.pi])


@pytest.fixture(scope="module")
def sphere_fit():
    s2 = Sphere(2, 1.0)
    t, p = sphere_u_demos(s2, n_points=40)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref, gmr = fit_manifold_reference(
            s2, t.ravel(), p.reshape(-1, 3), np.linspace(0, 1, 60), n_components=5
        )
    return s2, ref, gmr


def test_full_covariance_is_eq_8_8(sphere_fit):
    m, ref, _ = sphere_fit
    est = ManifoldStructuredPredictionEstimator(
        m, kappa=100.0, reg=1e-6, covariance="full", eig_margin=1e6
    ).fit(ref)
    q = np.array([0.15, 0.5, 0.85])
    mu, cov = est.predict(q)
    wbar = est.effective_weights(q)
    gam = m.transport_map(ref.means[None], mu[:, None])
    moved = gam @ ref.covariances[None] @ np.swapaxes(gam, -1, -2)
    logs = m.log(mu[:, None], ref.means[None])
    spread = logs[..., :, None] * logs[..., None, :]
    expected = np.einsum("qn,qnab->qab", wbar, moved + spread)
    np.testing.assert_allclose(cov, expected, atol=1e-12 * np.abs(expected).max())


def test_extrapolated_queries_have_bounded_cancellation_and_clipped_spd_covariances(
    sphere_fit,
):
    m, ref, _ = sphere_fit
    est = ManifoldStructuredPredictionEstimator(m, kappa=200.0, reg=1e-10).fit(ref)
    q = np.array([-3.0, -0.5, 1.2, 1.5, 3.0, 10.0, 1e6])
    wbar = est.effective_weights(q)
    np.testing.assert_allclose(wbar.sum(axis=1), 1.0, rtol=1e-12)
    assert np.all(np.abs(wbar).sum(axis=1) <= est.max_cancellation * (1 + 1e-12))
    mu, cov, res = est.predict(q, return_result=True)
    assert res.converged.all()
    assert np.max(m.on_manifold_error(mu)) < 1e-12
    lam = np.linalg.eigvalsh(m.covariance_to_intrinsic(mu, cov))
    lo, hi = est.eig_bounds_
    assert np.all(lam >= lo * (1 - 1e-9)) and np.all(lam <= hi * (1 + 1e-9))


def test_iterative_gmr_mean_is_the_weighted_mean_2_22_on_a_sphere(sphere_fit):
    m, _, gmr = sphere_fit
    gmm = gmr.gmm
    t = np.linspace(0.0, 1.0, 7)
    mean, _ = gmr.predict(t)
    # Activations (2.17) and component means (2.18) recomputed independently.
    mu_t, mu_y = gmm.means_[:, 0], gmm.means_[:, 1:]
    s_tt, s_yt = gmm.covariances_[:, 0, 0], gmm.covariances_[:, 1:, 0]
    act = gmm.weights_ * norm.pdf(t[:, None], mu_t, np.sqrt(s_tt))
    act /= act.sum(axis=1, keepdims=True)
    delta = (s_yt / s_tt[:, None])[None] * (t[:, None, None] - mu_t[None, :, None])
    mu_h = m.exp(mu_y[None], m.from_intrinsic(mu_y[None], delta))
    residual = np.einsum("qh,qha->qa", act, m.log(mean[:, None], mu_h))
    assert np.max(np.linalg.norm(residual, axis=1)) < 1e-11
    # One iteration cannot converge from the heaviest component: that is reported.
    with pytest.warns(FrechetConvergenceWarning, match="did not reach"):
        RiemannianGMR(gmm, max_iter=1).predict(t)
    with pytest.raises(ValueError, match="max_iter"):
        RiemannianGMR(gmm, max_iter=0)
