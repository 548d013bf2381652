import numpy as np
import pytest
from numpy.testing import assert_allclose

from spil._util.linalg import is_spd
from spil.imitation.cancellation import scalar_shrink
from spil.imitation.divergences import JEFFREYS
from spil.imitation.estimator import StructuredPredictionEstimator as SP
from spil.imitation.reference import ReferenceTrajectory
from spil.imitation.solvers import ExactKernelWeights, NystromKernelWeights


def smooth_reference(n=300, seed=0, extent=40.0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, n)
    mu = extent * np.c_[np.sin(5 * t), 0.75 * np.cos(7 * t)]
    # smoothly varying SPD covariances
    ang = 2.0 * t
    rot = np.stack([np.c_[np.cos(ang), -np.sin(ang)], np.c_[np.sin(ang), np.cos(ang)]], axis=1)
    lam = np.c_[1.0 + 3 * t**2, 0.5 + np.sin(3 * t) ** 2] * (1.0 + 0.0 * rng.random((n, 1)))
    cov = rot @ (lam[:, :, None] * np.swapaxes(rot, 1, 2))
    return ReferenceTrajectory(t, mu, cov)


@pytest.fixture(scope="module")
def ref():
    return smooth_reference()


@pytest.fixture(scope="module")
def compact_ref():
    # means spread little relative to the covariances: the SPD projection never activates,
    # so closed forms can be compared with their formulas literally
    return smooth_reference(extent=0.5)


def test_exact_weights_match_dense_solve(ref):
    t = ref.inputs
    solver = ExactKernelWeights(6.0, 1e-5).fit(t)
    k = np.exp(-6.0 * (t - t.T) ** 2)
    q = np.array([[0.13], [0.5], [0.97]])
    kq = np.exp(-6.0 * (q - t.T) ** 2)
    dense = np.linalg.solve(k + len(t) * 1e-5 * np.eye(len(t)), kq.T).T
    assert_allclose(solver.weights(q), dense, rtol=1e-7, atol=1e-10)


def test_sample_weights_equal_row_weighted_thesis_system(ref):
    # eq. (6.6): (K' + N' lambda I)^{-1} k'_x with rows of the via-points weighted by w_j
    t = ref.inputs[::10]
    w = np.ones(len(t))
    w[[3, 17]] = [5.0, 20.0]
    lam = 1e-4
    solver = ExactKernelWeights(6.0, lam).fit(t, sample_weight=w)
    k = np.exp(-6.0 * (t - t.T) ** 2)
    q = np.array([[0.31], [0.77]])
    kq = np.exp(-6.0 * (q - t.T) ** 2)
    thesis = np.linalg.solve(w[:, None] * k + w.sum() * lam * np.eye(len(t)), (w[None] * kq).T).T
    assert_allclose(solver.weights(q), thesis, rtol=1e-7, atol=1e-10)


@pytest.mark.parametrize("mode", ["kl", "rkl"])
def test_nystrom_matches_exact(ref, mode):
    q = np.linspace(-0.2, 1.2, 97)
    m1, c1 = SP(mode=mode, solver="exact").fit(ref).predict(q)
    m2, c2 = SP(mode=mode, solver="nystrom").fit(ref).predict(q)
    # agreement to ~1e-6 relative, including the extrapolated ends
    assert_allclose(m2, m1, rtol=1e-5, atol=1e-4)
    assert_allclose(c2, c1, rtol=1e-5, atol=1e-5)


def test_kl_closed_form_is_weighted_average(compact_ref):
    ref = compact_ref
    est = SP(mode="kl", covariance="full", solver="exact").fit(ref)
    q = np.array([0.2, 0.55])
    alpha = est.weights(q)
    w = alpha / alpha.sum(1, keepdims=True)
    mean = w @ ref.means  # eq. (7.4)
    diff = mean[:, None, :] - ref.means[None]
    cov = np.einsum("qn,qnij->qij", w, diff[..., :, None] * diff[..., None, :] + ref.covariances)
    m, c = est.predict(q)
    assert_allclose(m, mean, rtol=1e-9, atol=1e-9)
    assert_allclose(c, cov, rtol=1e-7, atol=1e-8)  # eq. (7.5)
    _, c_approx = SP(mode="kl", covariance="approx", solver="exact").fit(ref).predict(q)
    assert_allclose(c_approx, np.einsum("qn,nij->qij", w, ref.covariances), rtol=1e-9)  # (7.6)


def test_rkl_closed_form(compact_ref):
    ref = compact_ref
    est = SP(mode="rkl", solver="exact").fit(ref)
    q = np.array([0.33, 0.8])
    alpha = est.weights(q)
    prec = np.linalg.inv(ref.covariances)
    a_prec = np.einsum("qn,nij->qij", alpha, prec)
    rhs = np.einsum("qn,nij,nj->qi", alpha, prec, ref.means)
    mean = np.linalg.solve(a_prec, rhs[..., None])[..., 0]  # (7.10)
    cov = np.linalg.inv(a_prec / alpha.sum(1)[:, None, None])  # (7.11)
    m, c = est.predict(q)
    assert_allclose(m, mean, rtol=1e-8)
    assert_allclose(c, cov, rtol=1e-8)


@pytest.mark.parametrize("mode", ["kl", "rkl"])
def test_generic_decoding_reproduces_closed_forms(compact_ref, mode):
    from spil.imitation.divergences import BUILTIN

    ref = compact_ref
    q = np.linspace(0.0, 1.0, 7)
    closed = SP(mode=mode, solver="exact").fit(ref)
    generic = SP(mode=BUILTIN[mode], solver="exact").fit(ref)
    m1, c1 = closed.predict(q)
    m2, c2 = generic.predict(q)
    assert_allclose(m2, m1, rtol=1e-6, atol=1e-6 * np.abs(ref.means).max())
    assert_allclose(c2, c1, rtol=1e-6, atol=1e-6 * np.abs(ref.covariances).max())


def test_jeffreys_between_kl_and_rkl_and_stationary(compact_ref):
    ref = compact_ref
    q = np.array([0.1, 0.45, 0.9])
    est = SP(mode="jeffreys", solver="exact").fit(ref)
    m, c = est.predict(q)
    assert is_spd(c)
    # stationarity of the alpha-weighted Jeffreys objective at the returned solution
    w = est._effective_weights(est._queries(q))
    cinv = np.linalg.inv(c)
    prec = np.linalg.inv(ref.covariances)
    _, g_mean = JEFFREYS.mean_loss(m, c, cinv, ref.means, ref.covariances, prec)
    _, g_cov = JEFFREYS.cov_loss(m, c, cinv, ref.means, ref.covariances, prec)
    gm = np.einsum("qn,qni->qi", w, g_mean)
    gc = np.einsum("qn,qnij->qij", w, g_cov)
    assert (
        np.abs(gm).max() < 1e-6 * np.abs(np.einsum("qn,qni->qi", np.abs(w), np.abs(g_mean))).max()
    )
    assert np.abs(gc).max() < 1e-5 * np.abs(cinv).max()
    # a symmetrised divergence lands between the two asymmetric modes here (1-D check per
    # coordinate holds for this reference)
    mk, _ = SP(mode="kl", solver="exact").fit(ref).predict(q)
    mr, _ = SP(mode="rkl", solver="exact").fit(ref).predict(q)
    lo, hi = np.minimum(mk, mr), np.maximum(mk, mr)
    assert np.all(m >= lo - 1e-6) and np.all(m <= hi + 1e-6)


@pytest.mark.parametrize("mode", ["kl", "rkl", "jeffreys"])
@pytest.mark.parametrize("solver", ["exact", "nystrom"])
def test_extrapolation_finite_spd_and_bounded(ref, mode, solver):
    rng = np.random.default_rng(1)
    n_random = 8 if mode == "jeffreys" else 40  # the numerical decoding is the slow one
    q = np.r_[rng.uniform(-3, 4, n_random), [-1e8, -1e3, -50, 50, 1e3, 1e8]]
    est = SP(mode=mode, solver=solver).fit(ref)
    m, c = est.predict(q)
    assert np.all(np.isfinite(m)) and is_spd(c)
    lo, hi = est.eig_bounds_
    assert np.linalg.eigvalsh(c).min() >= lo * (1 - 1e-9)
    # bounded cancellation keeps the mean within rho_max times the reference's spread
    centre = ref.means.mean(0)
    radius = np.abs(ref.means - centre).max()
    assert np.abs(m - centre).max() <= est.max_cancellation * radius * 1.01


def test_prediction_interpolates_reference(ref):
    m, c = SP(mode="kl", solver="nystrom").fit(ref).predict(ref.inputs)
    assert np.abs(m - ref.means).max() < 1e-2 * np.abs(ref.means).max()


def test_multidimensional_inputs():
    rng = np.random.default_rng(3)
    x = rng.uniform(-1, 1, size=(150, 2))
    mu = np.c_[np.sin(2 * x[:, 0]) + x[:, 1], x[:, 0] * x[:, 1]]
    cov = np.broadcast_to(np.eye(2) * 0.1, (150, 2, 2)) * (1 + x[:, :1, None] ** 2)
    ref = ReferenceTrajectory(x, mu, cov)
    est = SP(kappa=2.0, mode="kl", solver="nystrom", n_inducing=100).fit(ref)
    m, c = est.predict(x[:10])
    assert_allclose(m, mu[:10], atol=0.05)
    assert is_spd(c)
    with pytest.raises(ValueError, match=r"\(Q, 2\)"):
        est.predict(np.zeros((3, 3)))


def test_bad_inputs(ref):
    with pytest.raises(TypeError, match="ReferenceTrajectory"):
        SP().fit({"inputs": 1})
    with pytest.raises(ValueError, match="mode"):
        SP(mode="hellinger-typo").fit(ref)
    with pytest.raises(ValueError, match="kappa"):
        SP(kappa=-1).fit(ref)
    with pytest.raises(ValueError, match="solver"):
        SP(solver="magic").fit(ref)
    with pytest.raises(RuntimeError, match="not fitted"):
        SP().predict([0.1])
    est = SP().fit(ref)
    with pytest.raises(ValueError, match="NaN"):
        est.predict([0.1, np.nan])
    with pytest.raises(ValueError, match="sample_weight"):
        SP().fit(ref, sample_weight=np.ones(3))
    with pytest.raises(ValueError, match="positive"):
        SP().fit(ref, sample_weight=-np.ones(ref.n_points))
    with pytest.raises(ValueError, match="n_inducing"):
        NystromKernelWeights(n_inducing=0).fit(ref.inputs)  # validated in fit


def test_reference_validation_and_roundtrip(tmp_path):
    ref = smooth_reference(20)
    path = tmp_path / "ref.npz"
    ref.save(path)
    back = ReferenceTrajectory.load(path)
    assert_allclose(back.means, ref.means)
    bad = ref.covariances.copy()
    bad[3] = -np.eye(2)
    with pytest.raises(ValueError, match="positive definite"):
        ReferenceTrajectory(ref.inputs, ref.means, bad)
    with pytest.raises(ValueError, match=r"\(20, 2, 2\)"):
        ReferenceTrajectory(ref.inputs, ref.means, bad[:, :1])
    with pytest.raises(ValueError, match="means"):
        ReferenceTrajectory(ref.inputs, ref.means[:5], ref.covariances)


def test_in_seconds_scales_inputs_only():
    ref = ReferenceTrajectory(
        np.linspace(0, 1, 5), np.zeros((5, 2)), np.tile(np.eye(2), (5, 1, 1)), 4.0
    )
    sec = ref.in_seconds()
    assert_allclose(sec.inputs[:, 0], np.linspace(0, 4, 5))
    assert_allclose(sec.means, ref.means)
    with pytest.raises(ValueError, match="duration"):
        ReferenceTrajectory(ref.inputs, ref.means, ref.covariances).in_seconds()


@pytest.fixture(scope="module")
def lasa_references():
    from spil.imitation.data import lasa_names, load_lasa
    from spil.imitation.gmr import fit_reference

    return {
        name: fit_reference(
            load_lasa(name, n_points=100), n_components=6, n_points=300
        ).in_seconds()
        for name in lasa_names()
    }


@pytest.mark.parametrize("mode", ["kl", "rkl"])
def test_all_lasa_shapes_finite_spd_for_random_and_extrapolated_queries(lasa_references, mode):
    rng = np.random.default_rng(7)
    for name, ref in lasa_references.items():
        dur = ref.duration
        q = np.r_[rng.uniform(0, dur, 50), rng.uniform(-2 * dur, 3 * dur, 50), [-1e6, 1e6]]
        est = SP(mode=mode).fit(ref)
        m, c = est.predict(q)
        assert np.all(np.isfinite(m)), name
        assert is_spd(c), name
        assert np.linalg.eigvalsh(c).min() >= est.eig_bounds_[0] * (1 - 1e-9), name


def test_with_via_points_method_passes_the_point(ref):
    from spil.imitation.adaptation import ViaPoint

    est = SP(mode="kl", reg=1e-8).fit(ref)
    target = ref.means[150] + np.array([3.0, -2.0])
    adapted = est.with_via_points(ViaPoint(ref.inputs[150, 0], position=target))
    assert adapted is not est
    assert_allclose(adapted.predict(ref.inputs[150])[0][0], target, atol=1e-4)
    assert_allclose(est.predict(ref.inputs[150])[0][0], ref.means[150], atol=0.5)


# ------------------------------------------------------------- bounded cancellation
@pytest.mark.parametrize("solver", ["exact", "nystrom"])
def test_blocked_cancellation_bound_equals_the_explicit_weights(ref, solver):
    est = SP(mode="kl", solver=solver).fit(ref)
    q = est._queries(np.r_[np.linspace(-3.0, -0.3, 20), np.linspace(1.3, 4.0, 20), 1e4])
    alpha = est.weights_solver_.weights(q, rescaled=True)
    pos = np.maximum(alpha, 0.0)
    c = scalar_shrink(pos.sum(axis=1), (pos - alpha).sum(axis=1), est.max_cancellation)
    explicit = (pos - c[:, None] * (pos - alpha)) @ est.features_
    blocked = est._weighted_sums(q)
    assert_allclose(blocked, explicit, rtol=1e-12, atol=1e-12 * np.abs(explicit).max())


def test_cancellation_bound_for_far_queries_does_not_form_the_weight_matrix():
    import tracemalloc

    big = smooth_reference(20_000)
    est = SP(mode="kl").fit(big)
    assert isinstance(est.weights_solver_, NystromKernelWeights)
    q = np.r_[np.linspace(-3.0, -0.5, 100), np.linspace(1.5, 4.0, 100)]
    est.predict(q[:2])  # caches
    tracemalloc.start()
    try:
        m, c = est.predict(q)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 0.25 * q.size * big.n_points * 8  # the (Q, N) matrix would be 32 MB
    assert np.all(np.isfinite(m)) and is_spd(c)


# ------------------------------------------------------------- numerical decoding
@pytest.mark.parametrize(
    "params, error, match",
    [
        ({"max_iter": 0}, ValueError, "max_iter"),
        ({"max_iter": -1}, ValueError, "max_iter"),
        ({"max_iter": 2.5}, TypeError, "max_iter"),
        ({"max_iter": True}, TypeError, "max_iter"),
        ({"n_alternations": 0}, ValueError, "n_alternations"),
        ({"n_alternations": "5"}, TypeError, "n_alternations"),
    ],
)
def test_decoding_iteration_counts_are_validated(compact_ref, params, error, match):
    with pytest.raises(error, match=match):
        SP(mode="jeffreys", **params).fit(compact_ref)


def test_numerical_decoding_is_separable_over_queries():
    from spil.imitation.divergences import DivergenceSplit

    calls = [0]

    def counted(fn):
        def wrapped(*args):
            calls[0] += 1
            return fn(*args)

        return wrapped

    div = DivergenceSplit("counted", counted(JEFFREYS.mean_loss), counted(JEFFREYS.cov_loss))
    ref = smooth_reference(100)
    est = SP(mode=div).fit(ref)
    q = np.r_[np.linspace(0.05, 0.95, 62), -0.4, 1.3]
    m, c = est.predict(q)
    joint_calls = calls[0]
    calls[0] = 0
    m1, c1 = est.predict(q[7:8])
    # the evaluation count does not grow with the number of queries (each evaluation is
    # vectorised over them), so the cost is linear in Q
    assert joint_calls <= 2 * calls[0]
    # and a query's decoding does not depend on the other queries of the batch
    singles = [est.predict(q[i : i + 1]) for i in (0, 30, 62, 63)]
    for i, (mi, ci) in zip((0, 30, 62, 63), singles):
        assert_allclose(mi[0], m[i], rtol=1e-9, atol=1e-9 * np.abs(ref.means).max())
        assert_allclose(ci[0], c[i], rtol=1e-8, atol=1e-9 * np.abs(c).max())
    assert_allclose(m1[0], m[7], rtol=1e-9, atol=1e-9 * np.abs(ref.means).max())


# ------------------------------------------------------------- validation and solvers
@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"means": np.zeros((5, 0)), "covariances": np.zeros((5, 0, 0))}, ValueError, "D >= 1"),
        ({"inputs": np.zeros((5, 0))}, ValueError, "D_in >= 1"),
        ({"duration": "x"}, TypeError, "duration"),
        ({"duration": True}, TypeError, "duration"),
        ({"duration": 0.0}, ValueError, "duration"),
        ({"duration": np.nan}, ValueError, "duration"),
    ],
)
def test_reference_rejects_empty_dimensions_and_bad_durations(kwargs, error, match):
    base = {
        "inputs": np.linspace(0, 1, 5),
        "means": np.zeros((5, 2)),
        "covariances": np.tile(np.eye(2), (5, 1, 1)),
    }
    with pytest.raises(error, match=match):
        ReferenceTrajectory(**{**base, **kwargs})
    assert ReferenceTrajectory(**base, duration=np.float32(2.5)).duration == 2.5


def test_auto_solver_is_exact_on_long_recordings():
    t = np.linspace(0.0, 110.0, 1100)
    mu = np.c_[np.sin(0.4 * t), np.cos(0.3 * t)]
    long_ref = ReferenceTrajectory(t, mu, np.tile(0.1 * np.eye(2), (t.size, 1, 1)))
    est = SP(mode="kl", reg=1e-8).fit(long_ref)
    assert isinstance(est.weights_solver_, ExactKernelWeights)
    assert_allclose(est.predict(t[::37])[0], mu[::37], atol=1e-3)
