"""Frechet means, the manifold structured-prediction estimator (Algorithm 3) and Riemannian
GMM/GMR: closed forms, independent references and the guarantees on every prediction.
Budget: ~15 s."""

import warnings

import numpy as np
import pytest
import scipy.linalg as sla

from spil.imitation.manifolds import Euclidean, GeneralizedCylinder, Sphere, UnitQuaternions
from spil.imitation.manifolds.demos import cylinder_demos, orientation_demos, sphere_u_demos
from spil.imitation.manifolds.estimator import ManifoldStructuredPredictionEstimator
from spil.imitation.manifolds.frechet import frechet_mean_fixed_step, weighted_frechet_mean
from spil.imitation.manifolds.gmm import RiemannianGaussianMixture
from spil.imitation.manifolds.gmr import RiemannianGMR, fit_manifold_reference, joint_manifold
from spil.imitation.manifolds.prior import learn_manifold_prior
from spil.imitation.manifolds.reference import ManifoldReference


# ------------------------------------------------------------------ Frechet means
def test_frechet_two_points_closed_forms_including_negative_weights():
    s2 = Sphere(2, radius=0.3, center=[1.0, 0.0, 0.0])
    rng = np.random.default_rng(0)
    a = s2.random_points(rng, 30)
    b = s2.exp(a, s2.random_tangent(rng, a, 0.05))
    v = s2.log(a, b)
    for lam in (0.25, 0.5, -0.5, -1.5, 1.7):
        # minimiser of (1-lam) d^2(a, .) + lam d^2(b, .) is Exp_a(lam Log_a b) on the geodesic.
        weights = np.zeros((30, 60))
        weights[np.arange(30), np.arange(30)] = 1 - lam
        weights[np.arange(30), 30 + np.arange(30)] = lam
        res = weighted_frechet_mean(s2, np.concatenate([a, b]), weights)
        assert res.converged.all()
        np.testing.assert_allclose(res.means, s2.exp(a, lam * v), atol=1e-10 * s2.radius)


def test_frechet_euclidean_is_weighted_average_in_one_step():
    rng = np.random.default_rng(1)
    pts = rng.standard_normal((40, 3))
    w = rng.standard_normal((5, 40)) + 0.2
    w[:, 0] += 10.0
    res = weighted_frechet_mean(Euclidean(3), pts, w)
    np.testing.assert_allclose(res.means, (w @ pts) / w.sum(1, keepdims=True), atol=1e-12)
    assert res.n_iter <= 2


def test_frechet_matches_fixed_step_algorithm_3_loop():
    s2 = Sphere(2)
    rng = np.random.default_rng(2)
    pts = s2.exp(
        np.array([0.0, 0.0, 1.0]), s2.random_tangent(rng, np.tile([0, 0, 1.0], (50, 1)), 0.4)
    )
    w = rng.random((3, 50)) - 0.1
    w /= w.sum(1, keepdims=True)
    res = weighted_frechet_mean(s2, pts, w)
    for q in range(3):
        loop, n_iter = frechet_mean_fixed_step(s2, pts, w[q], eta=0.01, tol=1e-11)
        assert n_iter < 100_000
        np.testing.assert_allclose(res.means[q], loop, atol=1e-8)


@pytest.mark.parametrize("manifold", [Sphere(2, 0.5), UnitQuaternions()], ids=repr)
def test_frechet_mean_depends_only_on_normalised_weights(manifold):
    # (8.6) uses alpha / sum(alpha): scaling each row by a positive factor, or passing the
    # row sums precomputed, must not change the mean, the gradient norm or the objective.
    rng = np.random.default_rng(7)
    base = np.tile(manifold.random_points(rng), (80, 1))
    pts = manifold.exp(base, manifold.random_tangent(rng, base, 0.3 * manifold.length_scale))
    w = rng.random((70, 80)) - 0.2
    wbar = w / w.sum(1, keepdims=True)
    ref = weighted_frechet_mean(manifold, pts, wbar)
    scaled = w * rng.uniform(0.01, 100.0, (70, 1))
    for kwargs in ({}, {"row_sums": (scaled.sum(1), np.abs(scaled).sum(1))}):
        res = weighted_frechet_mean(manifold, pts, scaled, **kwargs)
        assert res.converged.all()
        np.testing.assert_allclose(res.means, ref.means, atol=1e-12 * manifold.length_scale)
        np.testing.assert_allclose(res.objective_history[0], ref.objective_history[0], rtol=1e-12)


@pytest.mark.parametrize("spread", ["local", "global"])
@pytest.mark.parametrize(
    "manifold", [Sphere(2, 2.0), UnitQuaternions(), GeneralizedCylinder()], ids=repr
)
def test_frechet_signed_weights_descend_and_stay_finite(manifold, spread):
    rng = np.random.default_rng(3)
    if spread == "global":  # points over the whole manifold: F has non-smooth local minima
        pts = manifold.random_points(rng, 80)
    else:  # points within ~0.3 L of a base point, as kernel weights see them
        base = manifold.random_points(rng)
        pts = manifold.exp(base, manifold.random_tangent(rng, np.tile(base, (80, 1)), 0.15))
    w = rng.standard_normal((20, 80))
    w[:, 0] += 0.5 * np.abs(w).sum(1)  # positive sums, cancellation ratio ~3
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = weighted_frechet_mean(manifold, pts, w, max_iter=300)
    hist = res.objective_history
    wbar = w / w.sum(1, keepdims=True)
    scale = manifold.length_scale**2 * np.abs(wbar).sum(1)
    assert np.all(np.diff(hist, axis=0) <= 1e-13 * scale)  # monotone (to rounding)
    assert np.all(np.isfinite(res.means)) and np.all(np.isfinite(res.grad_norm))
    assert np.max(manifold.on_manifold_error(res.means)) < 1e-12 * manifold.length_scale
    # Stationarity checked with the generic per-pair Log (independent of the fast sum).
    logs = manifold.log(res.means[:, None], pts[None])
    grad = -2 * np.einsum("qn,qna->qa", wbar, logs)
    ok = res.converged
    if spread == "local":
        assert ok.all()
    np.testing.assert_allclose(grad[ok], 0.0, atol=1e-9 * manifold.length_scale)
    # Non-converged queries sit at a kink (near the antipode of a negative-weight point),
    # where the gradient is discontinuous; they are flagged, never NaN.
    assert np.all(res.grad_norm[~ok] > 2 * 1e-10 * manifold.length_scale)


def test_frechet_rejects_non_positive_weight_sums_and_bad_shapes():
    s2 = Sphere(2)
    pts = s2.random_points(np.random.default_rng(4), 3)
    with pytest.raises(ValueError, match="sum to <= 0"):
        weighted_frechet_mean(s2, pts, np.array([[1.0, -2.0, 0.5]]))
    with pytest.raises(ValueError, match=r"weights must have shape \(Q, N\) = \(Q, 3\)"):
        weighted_frechet_mean(s2, pts, np.ones((2, 4)))
    with pytest.raises(ValueError, match="NaN"):
        weighted_frechet_mean(s2, pts, np.array([[1.0, np.nan, 0.5]]))
    with pytest.raises(ValueError, match="points must lie on"):
        weighted_frechet_mean(s2, 2 * pts, np.ones((1, 3)))
    with pytest.raises(ValueError, match=r"init must have shape \(Q, A\) = \(1, 3\)"):
        weighted_frechet_mean(s2, pts, np.ones((1, 3)), init=pts[:2])


def test_quaternion_frechet_mean_ignores_signs():
    sq = UnitQuaternions()
    rng = np.random.default_rng(5)
    base = sq.random_points(rng)
    pts = sq.exp(base, sq.random_tangent(rng, np.tile(base, (30, 1)), 0.3))
    w = rng.random((4, 30))
    flipped = pts * rng.choice([-1.0, 1.0], size=(30, 1))
    m1 = weighted_frechet_mean(sq, pts, w).means
    m2 = weighted_frechet_mean(sq, flipped, w).means
    np.testing.assert_allclose(sq.dist(m1, m2), 0.0, atol=1e-10)


# -------------------------------------------------------------- fixtures (small)
def _sphere_reference(n_points=40, n_ref=100):
    s2 = Sphere(2, radius=1.0)
    t, p = sphere_u_demos(s2, n_points=n_points)
    ref, gmr = fit_manifold_reference(
        s2, t.ravel(), p.reshape(-1, 3), np.linspace(0, 1, n_ref), n_components=6
    )
    return s2, ref


@pytest.fixture(scope="module")
def references():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s2, ref_s = _sphere_reference()
        cyl = GeneralizedCylinder()
        t, p = cylinder_demos(n_points=40)
        ref_c, _ = fit_manifold_reference(
            cyl, t.ravel(), p.reshape(-1, 4), np.linspace(0, 1, 100), n_components=5
        )
        sq = UnitQuaternions()
        t, q = orientation_demos(n_points=40)
        ref_q, _ = fit_manifold_reference(
            sq, t.ravel(), q.reshape(-1, 4), np.linspace(0, 1, 100), n_components=5
        )
    return {"sphere": ref_s, "cylinder": ref_c, "quaternion": ref_q}


def _assert_guarantees(manifold, mu, cov):
    assert np.max(manifold.on_manifold_error(mu)) < 1e-12 * manifold.length_scale
    if isinstance(manifold, Sphere):
        np.testing.assert_array_less(
            np.abs(np.linalg.norm(mu - manifold.center, axis=1) - manifold.radius), 1e-12
        )
    lam_min, leak = manifold.tangent_spd_error(mu, cov)
    assert np.all(lam_min > 0)
    assert np.max(leak) < 1e-12 * np.max(np.abs(cov))
    np.testing.assert_allclose(cov, np.swapaxes(cov, 1, 2), atol=0)


# -------------------------------------------------------------- estimator
@pytest.mark.parametrize("name", ["sphere", "cylinder", "quaternion"])
def test_estimator_guarantees_reproduction_and_via_point(references, name):
    ref = references[name]
    m = ref.manifold
    est = ManifoldStructuredPredictionEstimator(m, kappa=200.0, reg=1e-10).fit(ref)
    queries = np.linspace(-0.1, 1.1, 131)  # includes mild extrapolation
    mu, cov, res = est.predict(queries, return_result=True)
    assert res.converged.all()
    _assert_guarantees(m, mu, cov)
    # Reproduction of the reference (C_m, geodesic) is close.
    mu_ref = est.predict_mean(ref.inputs)
    assert np.sqrt(np.mean(m.dist(mu_ref, ref.means) ** 2)) < 0.02 * m.length_scale
    # Via-point: a point 0.2 L away from the mean at t = 0.35, on the manifold.
    base = est.predict_mean([0.35])[0]
    via = m.exp(base, m.random_tangent(np.random.default_rng(6), base, 1.0) * 0.1)
    adapted = est.with_via_points([0.35], via[None], weight=1e8)
    mu_v, cov_v = adapted.predict(np.r_[0.35, queries])
    assert m.dist(mu_v[0], via) < 1e-6 * m.length_scale
    _assert_guarantees(m, mu_v, cov_v)
    # The original estimator is unchanged (adaptation returns a new object).
    np.testing.assert_allclose(est.predict_mean([0.35])[0], base, atol=1e-15)


def test_sphere_via_point_off_manifold_raises_unless_projected(references):
    ref = references["sphere"]
    est = ManifoldStructuredPredictionEstimator(ref.manifold, kappa=200.0, reg=1e-10).fit(ref)
    off = np.array([[-0.199, -0.98, 0.0]])  # the thesis's via-point: ||p|| = 1.0000005
    with pytest.raises(ValueError, match="lie on"):
        est.with_via_points([0.35], off)
    adapted = est.with_via_points([0.35], off, project=True, weight=1e8)
    mu = adapted.predict_mean([0.35])
    np.testing.assert_allclose(mu[0], off[0] / np.linalg.norm(off), atol=1e-6)


def test_weights_match_direct_kernel_ridge_solve(references):
    ref = references["sphere"]
    est = ManifoldStructuredPredictionEstimator(ref.manifold, kappa=50.0, reg=1e-5).fit(ref)
    x, q = ref.inputs[:, 0], np.array([0.123, 0.5, 0.77])
    gram = np.exp(-50.0 * (x[:, None] - x[None]) ** 2)
    kq = np.exp(-50.0 * (x[:, None] - q[None]) ** 2)
    expected = sla.solve(gram + len(x) * 1e-5 * np.eye(len(x)), kq, assume_a="pos").T
    np.testing.assert_allclose(est.weights(q), expected, atol=1e-8 * np.abs(expected).max())


def test_covariance_is_eq_8_9_with_per_pair_transport(references):
    ref = references["sphere"].subsample(5)
    m = ref.manifold
    est = ManifoldStructuredPredictionEstimator(m, kappa=100.0, reg=1e-6, eig_margin=1e6).fit(ref)
    q = np.array([0.2, 0.6])
    mu, cov = est.predict(q)
    wbar = est.effective_weights(q)
    gam = m.transport_map(ref.means[None], mu[:, None])  # (Q, N, 3, 3)
    moved = gam @ ref.covariances[None] @ np.swapaxes(gam, -1, -2)
    expected = np.einsum("qn,qnab->qab", wbar, moved)
    np.testing.assert_allclose(cov, expected, atol=1e-12)


def test_euclidean_outputs_reduce_to_eq_7_4_and_7_6():
    rng = np.random.default_rng(7)
    x = np.linspace(0, 1, 60)
    means = np.column_stack([np.sin(3 * x), np.cos(2 * x)])
    a = rng.standard_normal((60, 2, 2)) * 0.1
    covs = a @ np.swapaxes(a, 1, 2) + 0.01 * np.eye(2)
    e2 = Euclidean(2)
    ref = ManifoldReference(e2, x, means, covs)
    est = ManifoldStructuredPredictionEstimator(e2, kappa=30.0, reg=1e-6, eig_margin=1e6).fit(ref)
    q = np.linspace(0, 1, 17)
    mu, cov = est.predict(q)
    wbar = est.effective_weights(q)
    np.testing.assert_allclose(mu, wbar @ means, atol=1e-12)
    np.testing.assert_allclose(cov, np.einsum("qn,nab->qab", wbar, covs), atol=1e-12)


def test_trajectory_velocities_are_tangent_and_match_geodesic_speed(references):
    ref = references["sphere"]
    m = ref.manifold
    est = ManifoldStructuredPredictionEstimator(m, kappa=200.0, reg=1e-8).fit(ref)
    phase = np.linspace(0.05, 0.95, 91)
    traj = est.trajectory(phase)
    np.testing.assert_allclose(
        m.project_tangent(traj.means, traj.velocities), traj.velocities, atol=1e-12
    )
    # Integrating the speed along the phase gives the arc length of the mean path.
    arc = np.sum(m.dist(traj.means[1:], traj.means[:-1]))
    speed = np.linalg.norm(traj.velocities, axis=1)
    np.testing.assert_allclose(np.trapezoid(speed, phase), arc, rtol=2e-3)


def test_estimator_bad_inputs(references):
    ref = references["sphere"]
    with pytest.raises(TypeError, match="manifold"):
        ManifoldStructuredPredictionEstimator("sphere").fit(ref)  # validated in fit
    with pytest.raises(ValueError, match="covariance"):
        ManifoldStructuredPredictionEstimator(ref.manifold, covariance="exact").fit(ref)
    est = ManifoldStructuredPredictionEstimator(ref.manifold)
    with pytest.raises(RuntimeError, match="not fitted"):
        est.predict([0.1])
    with pytest.raises(TypeError, match="ManifoldReference"):
        est.fit(ref.means)
    with pytest.raises(ValueError, match="reference lives on"):
        ManifoldStructuredPredictionEstimator(UnitQuaternions()).fit(ref)
    with pytest.raises(ValueError, match="reference lives on"):
        ManifoldStructuredPredictionEstimator(Sphere(2, radius=2.0)).fit(ref)
    est.fit(ref)
    with pytest.raises(ValueError, match=r"inputs must have shape \(Q,\) or \(Q, 1\)"):
        est.predict(np.zeros((3, 2)))
    with pytest.raises(ValueError, match=r"points must have shape \(J, A\) = \(2, 3\)"):
        est.with_via_points([0.1, 0.2], ref.means[:1])
    with pytest.raises(ValueError, match="sample_weight"):
        est.fit(ref, sample_weight=-np.ones(ref.n_points))
    bad_cov = ref.covariances.copy()
    bad_cov[0] += np.outer(ref.means[0], ref.means[0])  # normal component
    with pytest.raises(ValueError, match="tangent"):
        ManifoldReference(ref.manifold, ref.inputs, ref.means, bad_cov)


# -------------------------------------------------------------- Riemannian GMM/GMR
def test_riemannian_gmm_on_euclidean_space_matches_sklearn():
    from sklearn.mixture import GaussianMixture

    rng = np.random.default_rng(8)
    t = np.repeat(np.linspace(0, 1, 100)[None], 3, 0).ravel()
    y = np.column_stack([np.sin(4 * t), t**2]) + 0.05 * rng.standard_normal((300, 2))
    data = np.column_stack([t, y])
    ours = RiemannianGaussianMixture(Euclidean(3), 4, tol=1e-12, max_iter=500, reg_covar=0).fit(
        data
    )
    # Same initial responsibilities (equal time bins), same EM: same fixed point.
    labels = np.minimum(np.arange(300) * 4 // 300, 3)[np.argsort(np.argsort(t, kind="stable"))]
    means0 = np.stack([data[labels == k].mean(0) for k in range(4)])
    sk = GaussianMixture(
        4,
        covariance_type="full",
        tol=1e-12,
        max_iter=500,
        reg_covar=0,
        means_init=means0,
        weights_init=np.full(4, 0.25),
        precisions_init=np.linalg.inv(
            np.stack([np.cov(data[labels == k].T, bias=True) for k in range(4)])
        ),
    )
    sk.fit(data)
    order = np.argsort(ours.means_[:, 0])
    sk_order = np.argsort(sk.means_[:, 0])
    np.testing.assert_allclose(ours.means_[order], sk.means_[sk_order], atol=1e-6)
    np.testing.assert_allclose(ours.covariances_[order], sk.covariances_[sk_order], atol=1e-6)
    np.testing.assert_allclose(ours.score_samples(data), sk.score_samples(data), atol=1e-6)


def test_riemannian_gmr_on_euclidean_outputs_is_gmr_2_20_2_21():
    rng = np.random.default_rng(9)
    t = np.repeat(np.linspace(0, 1, 80)[None], 3, 0).ravel()
    y = np.column_stack([np.sin(4 * t), t**2]) + 0.05 * rng.standard_normal((240, 2))
    joint = joint_manifold(Euclidean(2))
    gmm = RiemannianGaussianMixture(joint, 4).fit(np.column_stack([t, y]))
    mean, cov = RiemannianGMR(gmm).predict(np.linspace(0, 1, 11))
    q = np.linspace(0, 1, 11)[:, None]
    mu, s = gmm.means_, gmm.covariances_
    resp = gmm.weights_ * np.exp(-0.5 * (q - mu[:, 0]) ** 2 / s[:, 0, 0]) / np.sqrt(s[:, 0, 0])
    resp /= resp.sum(1, keepdims=True)
    mh = mu[None, :, 1:] + (s[None, :, 1:, 0] / s[None, :, 0, 0, None]) * (
        q[:, :, None] - mu[None, :, :1]
    )
    sh = s[:, 1:, 1:] - s[:, 1:, :1] @ s[:, :1, 1:] / s[:, :1, :1]
    m_ref = np.einsum("qh,qha->qa", resp, mh)
    c_ref = np.einsum("qh,qhab->qab", resp, sh[None] + mh[..., :, None] * mh[..., None, :])
    c_ref -= m_ref[:, :, None] * m_ref[:, None, :]
    np.testing.assert_allclose(mean, m_ref, atol=1e-10)
    np.testing.assert_allclose(cov, c_ref, atol=1e-10)


def test_single_component_sphere_gmm_is_karcher_mean_and_tangent_scatter():
    s2 = Sphere(2, radius=2.0)
    rng = np.random.default_rng(10)
    base = s2.project(np.array([0.3, -0.2, 1.0]))
    pts = s2.exp(base, s2.random_tangent(rng, np.tile(base, (200, 1)), 0.3))
    g = RiemannianGaussianMixture(s2, 1, reg_covar=0).fit(pts)
    logs = s2.log(g.means_, pts)
    np.testing.assert_allclose(logs.mean(0), 0.0, atol=1e-10)  # Karcher mean condition
    scatter = s2.covariance_to_intrinsic(g.means_[0], logs.T @ logs / 200)
    np.testing.assert_allclose(g.covariances_[0], scatter, atol=1e-12)


def test_learn_manifold_prior_on_a_polishing_ball():
    """The KUKA polishing use: positions on a 0.3 m ball, tangent covariances, velocities."""
    ball = Sphere(2, radius=0.3, center=[0.6, 0.0, 0.3])
    t, p = sphere_u_demos(ball, n_points=40)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        prior = learn_manifold_prior(ball, t, p, n_components=6, n_reference=100)
    via = ball.exp(p[0, 20], ball.random_tangent(np.random.default_rng(11), p[0, 20], 0.02))
    adapted = prior.with_via_points([0.4], via[None], weight=1e8)
    traj = adapted.trajectory(np.linspace(0, 1, 101))
    assert traj.means.shape == (101, 3) and traj.covariances.shape == (101, 3, 3)
    radial = np.linalg.norm(traj.means - ball.center, axis=1) - 0.3
    assert np.max(np.abs(radial)) < 1e-12
    _assert_guarantees(ball, traj.means, traj.covariances)
    normals = (traj.means - ball.center) / 0.3
    assert np.max(np.abs(np.sum(traj.velocities * normals, axis=1))) < 1e-10
    assert ball.dist(adapted.predict_mean([0.4])[0], via) < 1e-6 * 0.3
