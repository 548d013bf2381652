"""Via-points on the structured-prediction estimator (6.4-6.6), superposition (6.7-6.8) and
phase modulation (6.2.2). Budget: < 8 s."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from spil._util.linalg import is_spd
from spil.imitation.adaptation.kinematic import KinematicEstimator
from spil.imitation.adaptation.phase import FunctionPhase, LinearPhase, PhaseModulated, RatePhase
from spil.imitation.adaptation.superposition import blend_references, superpose
from spil.imitation.estimator import StructuredPredictionEstimator
from spil.imitation.reference import ReferenceTrajectory
from spil.imitation.via_points import ViaPoint, with_via_points

N = 200


def _reference(n=N, phase=0.0, scale=1.0):
    t = np.linspace(0.0, 1.0, n)
    mu = scale * np.stack([50 * np.sin(4 * t + phase), 30 * np.cos(3 * t)], axis=1)
    var = 1.0 + t
    cov = var[:, None, None] * np.array([[1.0, 0.3], [0.3, 0.5]]) * scale
    return ReferenceTrajectory(t, mu, cov)


def _est(mode="kl", solver="exact", covariance="full", ref=None):
    est = StructuredPredictionEstimator(
        kappa=100.0, reg=1e-4, mode=mode, solver=solver, covariance=covariance
    )
    return est.fit(_reference() if ref is None else ref)


@pytest.mark.parametrize("mode, covariance", [("kl", "full"), ("kl", "approx"), ("rkl", "full")])
def test_feature_layout_matches_the_estimator(mode, covariance):
    est = _est(mode, covariance=covariance)
    ref = est.reference_
    assert_allclose(est.reference_features(ref.means, ref.covariances), est.features_)


def test_online_update_equals_a_weighted_refit():
    """The KL mode is the thesis's (6.6): the update is a refit with the via rows weighted
    (the precision-weighted modes share the weight instead, see the next test)."""
    mode = "kl"
    est = _est(mode)
    # Offsets of a few units and covariances inside the reference's range: otherwise the
    # estimator's cancellation and eigenvalue safeguards can engage near the via-points, and
    # those depend on the centring of the means, which a refit recomputes (the update keeps
    # the fitted one).
    base = est.predict(np.array([0.0, 0.5, 1.0]))[0] + np.array([[5.0, 6.0], [-5.0, 0.0], [3, -2]])
    vias = [
        ViaPoint(0.0, position=base[0], weight=1e4, covariance=0.8 * np.eye(2)),
        ViaPoint(0.5, position=base[1], weight=1e6, covariance=1.0 * np.eye(2)),
        ViaPoint(1.0, position=base[2], weight=50.0, covariance=np.diag([0.6, 1.2])),
    ]
    chained = with_via_points(with_via_points(est, vias[0]), vias[1:])
    at_once = with_via_points(est, vias)
    ref = est.reference_
    w = np.r_[np.ones(N), [v.weight for v in vias]]
    ref2 = ReferenceTrajectory(
        np.r_[ref.inputs[:, 0], 0.0, 0.5, 1.0],
        np.vstack([ref.means, [v.position for v in vias]]),
        np.concatenate([ref.covariances, [v.covariance for v in vias]]),
    )
    # The same model in the solver's N' form: reg' = lambda N / N' gives N' lambda' / w_j = c / w_j.
    refit = StructuredPredictionEstimator(kappa=100.0, reg=1e-4 * N / w.sum(), mode=mode)
    refit.fit(ref2, sample_weight=w)
    q = np.linspace(0, 1, 157)
    m_ref, c_ref = refit.predict(q)
    for model in (chained, at_once):
        m, c = model.predict(q)
        assert_allclose(m, m_ref, rtol=1e-8, atol=1e-8)
        assert_allclose(c, c_ref, rtol=1e-7, atol=1e-8)
        assert_allclose(model.weights(q), refit.weights(q), atol=1e-8)


def _bounded(cov, predicted, ratio=10.0):
    """The generalised-eigenvalue clip of spil.imitation.via_reach, written out for one pair."""
    w, v = np.linalg.eigh(predicted)
    half = (v * np.sqrt(w)) @ v.T
    inv_half = (v / np.sqrt(w)) @ v.T
    mw, mv = np.linalg.eigh(inv_half @ cov @ inv_half)
    return half @ (mv * np.clip(mw, 1.0 / ratio, 1.0)) @ mv.T @ half


def _taper(u):
    s = np.clip(3.0 - u, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


@pytest.mark.parametrize("chained", [False, True])
def test_rkl_update_is_the_shared_weight_decoding(chained):
    """Eq. (7.10)-(7.11) on the weights ``[(1 - sum omega) beta^0; omega]`` with the bounded
    via precisions (spil.imitation.via_reach), written out with explicit weights."""
    est = _est("rkl")
    vias = [
        ViaPoint(0.3, position=[20.0, 10.0], covariance=1e-6 * np.eye(2)),  # bounded above
        ViaPoint(0.45, position=[0.0, 0.0], weight=30.0, covariance=np.diag([0.6, 0.9])),
        ViaPoint(0.8, position=[-30.0, 5.0], covariance=1e3 * np.eye(2)),  # bounded below
    ]
    model = with_via_points(with_via_points(est, vias[:1]), vias[1:]) if chained else None
    model = model if chained else with_via_points(est, vias)
    # (inside the data, where the fitted estimator's cancellation bounds are inactive and it
    # is eq. 7.10 with the plain weights; beyond, they engage in both the same way)
    q = np.linspace(-0.02, 1.02, 105)
    x_v = np.array([v.time for v in vias])
    predicted = est.predict(x_v)[1]
    if chained:  # the later via-points are bounded by the once-adapted prediction
        predicted[1:] = with_via_points(est, vias[:1]).predict(x_v[1:])[1]
    cov_v = np.array([_bounded(v.covariance, p) for v, p in zip(vias, predicted)])
    alpha = model.weights(q)
    omega = alpha[:, N:] / alpha.sum(axis=1, keepdims=True)
    omega = np.clip(omega, 0.0, 1.0) * _taper(np.sqrt(100.0) * np.abs(q[:, None] - x_v))
    beta0 = est.weights(q)
    beta0 /= beta0.sum(axis=1, keepdims=True)
    w = np.hstack([(1.0 - omega.sum(axis=1, keepdims=True)) * beta0, omega])
    prec = np.linalg.inv(np.concatenate([est.reference_.covariances, cov_v]))
    mus = np.vstack([est.reference_.means, [v.position for v in vias]])
    psum = np.einsum("qn,nij->qij", w, prec)
    expect = np.linalg.solve(psum, np.einsum("qn,nij,nj->qi", w, prec, mus)[..., None])[..., 0]
    mean, cov = model.predict(q)
    assert_allclose(mean, expect, rtol=1e-9, atol=1e-9)
    assert_allclose(cov, np.linalg.inv(psum), rtol=1e-8, atol=1e-10)
    assert_allclose(model.reference_.covariances[N:], cov_v, rtol=1e-10, atol=1e-14)
    far = np.min(np.abs(q[:, None] - x_v), axis=1) >= 0.3  # three kernel widths
    assert far.any()
    assert_allclose(mean[far], est.predict(q[far])[0], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("solver", ["exact", "nystrom"])
@pytest.mark.parametrize(
    "inputs", [[0.0], [0.5], [1.0], [0.0, 0.37, 0.5, 1.0]], ids=["start", "mid", "end", "several"]
)
def test_hard_via_points_are_met(solver, inputs):
    est = _est("kl", solver)
    mean0 = est.predict(np.linspace(0, 1, 50))[0]
    extent = np.ptp(est.reference_.means, axis=0).max()
    rng = np.random.default_rng(0)
    targets = est.predict(np.asarray(inputs))[0] + rng.normal(scale=10.0, size=(len(inputs), 2))
    cov = 0.2 * np.eye(2)
    vias = [ViaPoint(x, position=p, covariance=cov) for x, p in zip(inputs, targets)]
    adapted = with_via_points(est, vias)
    m, c = adapted.predict(np.asarray(inputs))
    assert np.abs(m - targets).max() < 1e-6 * extent
    assert_allclose(c, np.broadcast_to(cov, c.shape), atol=1e-5)
    assert is_spd(adapted.predict(np.linspace(0, 1, 300))[1])
    assert_allclose(est.predict(np.linspace(0, 1, 50))[0], mean0)  # original untouched
    assert len(adapted.via_points_) == len(inputs)


def test_numerically_decoded_modes_use_the_grown_system():
    est = _est("jeffreys", ref=_reference(n=100))
    # a covariance within the bound of spil.imitation.via_reach is predicted at the input
    inside = 0.5 * est.predict([0.5])[1][0]
    adapted = with_via_points(est, ViaPoint(0.5, position=[0.0, 0.0], covariance=inside))
    mean, cov = adapted.predict([0.5])
    assert_allclose(mean, [[0.0, 0.0]], atol=1e-8)
    assert_allclose(cov[0], inside, atol=1e-6)
    # one beyond it (the identity is looser than the prediction) is predicted bounded
    loose = with_via_points(est, ViaPoint(0.5, position=[0.0, 0.0], covariance=np.eye(2)))
    assert_allclose(loose.predict([0.5])[1][0], loose.reference_.covariances[-1], atol=1e-6)
    gap = est.predict([0.5])[1][0] - loose.reference_.covariances[-1]
    assert np.linalg.eigvalsh(gap).min() > -1e-12


def test_finite_weights_are_soft_constraints():
    est = _est()
    target = np.array([-5.0, 0.0])
    errors = []
    for w in (1e2, 1e4, 1e6):
        adapted = with_via_points(est, ViaPoint(0.5, position=target, weight=w))
        errors.append(np.abs(adapted.predict([0.5])[0][0] - target).max())
    assert errors[0] > errors[1] > errors[2]
    assert errors[1] / errors[2] > 50  # residual ~ 1 / w


def test_nystrom_update_meets_via_points_and_tracks_the_exact_update():
    ref = _reference(n=600)
    vias = [ViaPoint(0.31, position=[5.0, 6.0], weight=1e6), ViaPoint(0.8, position=[0.0, 0.0])]
    exact = with_via_points(_est("kl", "exact", ref=ref), vias)
    q = np.linspace(0, 1, 200)
    extent = np.ptp(ref.means)
    for m, tol in ((16, None), (24, 1e-3), (64, 1e-6)):
        nys = StructuredPredictionEstimator(kappa=100.0, reg=1e-4, solver="nystrom", n_inducing=m)
        nys.fit(ref)
        approx = with_via_points(nys, vias)
        assert_allclose(approx.predict([0.8])[0], [[0.0, 0.0]], atol=1e-6 * extent)
        assert np.abs(approx.predict([0.31])[0] - [5.0, 6.0]).max() < 1e-4 * extent
        if tol is not None:
            assert np.abs(approx.predict(q)[0] - exact.predict(q)[0]).max() < tol * extent
        if m == 16:
            # off-grid via inputs became inducing inputs
            grown = approx.weights_solver_.inducing_.shape[0]
            assert grown == nys.weights_solver_.inducing_.shape[0] + 2


def test_default_covariance_keeps_the_predicted_uncertainty():
    est = _est("kl", covariance="approx")
    adapted = with_via_points(est, ViaPoint(0.42, position=est.predict([0.42])[0][0]))
    q = np.linspace(0, 1, 80)
    # Not exactly a no-op: the KL mean is a ratio of two kernel-ridge fits, and the new row
    # matches the ratio, not each fit; but the change is tiny.
    assert_allclose(adapted.predict(q)[1], est.predict(q)[1], rtol=1e-4)
    assert_allclose(
        adapted.predict(q)[0], est.predict(q)[0], atol=2e-5 * np.ptp(est.reference_.means)
    )


@pytest.mark.parametrize(
    "mode, solver", [("kl", "exact"), ("rkl", "exact"), ("kl", "nystrom"), ("jeffreys", "exact")]
)
def test_default_covariance_equals_passing_the_prediction(mode, solver):
    est = _est(mode, solver=solver)
    t = np.array([0.31, 0.77, 1.3])  # the last one outside the data
    mean, cov = est.predict(t)
    pos = mean + np.array([[4.0, -3.0], [-2.0, 5.0], [1.0, 1.0]])
    default = [ViaPoint(ti, position=p) for ti, p in zip(t, pos)]
    given = [ViaPoint(ti, position=p, covariance=c) for ti, p, c in zip(t, pos, cov)]
    mixed = [given[0], default[1], default[2]]
    q = np.linspace(-0.1, 1.4, 16)
    m_given, c_given = with_via_points(est, given).predict(q)
    for vias in (default, mixed):
        m, c = with_via_points(est, vias).predict(q)
        assert_allclose(m, m_given, rtol=1e-13, atol=1e-13 * np.abs(m_given).max())
        assert_allclose(c, c_given, rtol=1e-13, atol=1e-13 * np.abs(c_given).max())


def test_default_covariance_predicts_only_at_the_via_inputs(monkeypatch):
    est = _est()
    expected = est.predict([0.4])[1]
    seen = []
    original = est._predict

    def spy(q):
        seen.append(q.shape)
        return original(q)

    def no_full_predict(*args, **kwargs):
        raise AssertionError("the public predict (with its input validation) was called")

    monkeypatch.setattr(est, "_predict", spy)
    monkeypatch.setattr(est, "predict", no_full_predict)
    adapted = with_via_points(est, ViaPoint(0.4, position=[1.0, 2.0]))
    assert seen == [(1, 1)]
    assert_allclose(adapted.reference_.covariances[-1], expected[0], rtol=1e-15)


def test_via_points_on_multidimensional_inputs():
    rng = np.random.default_rng(5)
    x = rng.uniform(-1, 1, size=(150, 2))
    mu = np.stack([np.sin(2 * x[:, 0]) + x[:, 1], np.cos(x[:, 1])], axis=1)
    ref = ReferenceTrajectory(x, mu, np.tile(0.1 * np.eye(2), (150, 1, 1)))
    est = StructuredPredictionEstimator(kappa=3.0, reg=1e-4, solver="exact").fit(ref)
    via = ViaPoint([0.2, -0.3], position=[2.0, -1.0], covariance=0.05 * np.eye(2))
    adapted = with_via_points(est, via)
    assert_allclose(adapted.predict([[0.2, -0.3]])[0], [[2.0, -1.0]], atol=1e-8)
    far = np.array([[-0.9, 0.9], [0.9, 0.9]])
    # ~2.9 moved at the via-point, far away almost nothing
    assert np.abs(adapted.predict(far)[0] - est.predict(far)[0]).max() < 0.05


def test_via_point_bad_inputs():
    est = _est()
    with pytest.raises(ValueError, match="KinematicEstimator"):
        with_via_points(est, ViaPoint(0.5, velocity=[1.0, 1.0]))
    with pytest.raises(ValueError, match="dimension D = 2"):
        with_via_points(est, ViaPoint(0.5, position=[1.0, 2.0, 3.0]))
    with pytest.raises(ValueError, match="shape \\(1,\\)"):
        with_via_points(est, ViaPoint([0.5, 0.1], position=[1.0, 2.0]))
    with pytest.raises(TypeError, match="StructuredPredictionEstimator"):
        with_via_points("model", ViaPoint(0.5, position=[1.0, 2.0]))
    with pytest.raises(RuntimeError, match="not fitted"):
        with_via_points(StructuredPredictionEstimator(), ViaPoint(0.5, position=[1.0, 2.0]))
    with pytest.raises(TypeError, match="ViaPoint"):
        with_via_points(est, [])


# ------------------------------------------------------------------- superposition
@pytest.mark.parametrize("mode", ["kl", "rkl"])
def test_superposition_equals_the_stacked_decoding_of_6_8(mode):
    refs = [_reference(phase=0.0), _reference(phase=1.0, scale=0.7)]
    t = refs[0].inputs[:, 0]
    prio = np.stack([1.0 + t, 3.0 - t])  # time-varying, unnormalised
    est = superpose(StructuredPredictionEstimator(kappa=100.0, reg=1e-4, mode=mode), refs, prio)
    q = np.linspace(0.05, 0.95, 60)
    alpha = est.weights(q)  # depends on the shared inputs only
    w = prio / prio.sum(axis=0)
    mus = np.stack([r.means for r in refs])
    covs = np.stack([r.covariances for r in refs])
    aw = alpha[None] * w[:, None, :]  # (H, Q, N)
    s = aw.sum(axis=(0, 2))
    mean, cov = est.predict(q)
    if mode == "kl":
        expect = np.einsum("hqn,hni->qi", aw, mus) / s[:, None]
        diff = mus[:, None] - expect[None, :, None]  # (H, Q, N, D)
        spread = np.einsum("hqn,hqni,hqnj->qij", aw, diff, diff)
        expect_cov = (np.einsum("hqn,hnij->qij", aw, covs) + spread) / s[:, None, None]
    else:
        prec = np.linalg.inv(covs)
        psum = np.einsum("hqn,hnij->qij", aw, prec)
        expect = np.linalg.solve(psum, np.einsum("hqn,hnij,hnj->qi", aw, prec, mus)[..., None])
        expect = expect[..., 0]
        expect_cov = np.linalg.inv(psum / s[:, None, None])
    assert_allclose(mean, expect, rtol=1e-8, atol=1e-8)
    assert_allclose(cov, expect_cov, rtol=1e-6, atol=1e-8)


def test_superposition_priorities():
    refs = [_reference(phase=0.0), _reference(phase=1.0)]
    only_first = blend_references(refs, [1.0, 0.0])
    assert_allclose(only_first.means, refs[0].means)
    assert_allclose(only_first.covariances, refs[0].covariances, atol=1e-12)
    switch = [lambda x: (x[:, 0] < 0.5).astype(float), lambda x: (x[:, 0] >= 0.5).astype(float)]
    blended = blend_references(refs, switch)
    t = refs[0].inputs[:, 0]
    assert_allclose(blended.means[t < 0.5], refs[0].means[t < 0.5])
    assert_allclose(blended.means[t >= 0.5], refs[1].means[t >= 0.5])
    assert_allclose(blend_references(refs, [2.0, 2.0]).means, blend_references(refs, [1, 1]).means)
    with pytest.raises(ValueError, match="non-negative"):
        blend_references(refs, [1.0, -1.0])
    with pytest.raises(ValueError, match="vanish"):
        blend_references(refs, [0.0, 0.0])
    with pytest.raises(ValueError, match="shape"):
        blend_references(refs, [1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="same inputs"):
        blend_references([refs[0], _reference(n=N + 1)], [1.0, 1.0])
    with pytest.raises(ValueError, match="mode"):
        blend_references(refs, [1.0, 1.0], mode="jeffreys")


# ------------------------------------------------------------------- phase modulation
def test_linear_phase_replays_faster_without_refitting():
    ref = ReferenceTrajectory(
        np.linspace(0, 2, 100),
        np.stack([np.sin(np.linspace(0, 2, 100)), np.linspace(0, 2, 100) ** 2], axis=1),
        np.tile(np.eye(2), (100, 1, 1)),
    )
    est = KinematicEstimator(kappa=20.0, reg=1e-6).fit(ref)
    fast = PhaseModulated(est, LinearPhase(rate=2.0))
    t = np.linspace(0, 1, 50)
    assert_allclose(fast.predict(t)[0], est.predict(2 * t)[0])
    assert_allclose(fast.predict_velocity(t), 2.0 * est.predict_derivative(2 * t, 1))
    assert_allclose(fast.predict_acceleration(t), 4.0 * est.predict_derivative(2 * t, 2))


def test_time_varying_rate_velocity_is_the_derivative_of_replayed_position():
    ref = ReferenceTrajectory(
        np.linspace(0, 1, 80),
        np.stack([np.sin(3 * np.linspace(0, 1, 80)), np.cos(2 * np.linspace(0, 1, 80))], axis=1),
        np.tile(np.eye(2), (80, 1, 1)),
    )
    est = KinematicEstimator(kappa=30.0, reg=1e-5).fit(ref)
    grid = np.linspace(0, 2, 9)
    phase = RatePhase(grid, 0.3 + 0.4 * np.sin(grid) ** 2)
    replay = PhaseModulated(est, phase)
    t = np.linspace(0.1, 1.9, 40)
    h = 1e-5
    fd = (replay.predict(t + h)[0] - replay.predict(t - h)[0]) / (2 * h)
    assert_allclose(replay.predict_velocity(t), fd, rtol=1e-5, atol=1e-6)
    fd2 = (replay.predict_velocity(t + h) - replay.predict_velocity(t - h)) / (2 * h)
    assert_allclose(replay.predict_acceleration(t), fd2, rtol=1e-4, atol=1e-4)
    # z is the integral of the rate (compare with a fine trapezoid).
    fine = np.linspace(0, 2, 20001)
    z_fine = np.r_[
        0.0,
        np.cumsum(
            0.5
            * np.diff(fine)
            * (lambda r: r[1:] + r[:-1])(np.interp(fine, grid, 0.3 + 0.4 * np.sin(grid) ** 2))
        ),
    ]
    assert_allclose(phase(fine[::1000]), z_fine[::1000], atol=1e-7)


def test_phase_on_the_position_only_estimator_and_bad_phases():
    est = _est()
    slow = PhaseModulated(est, FunctionPhase(lambda t: t**2, lambda t: 2 * t))
    t = np.linspace(0.1, 1.0, 20)
    assert_allclose(slow.predict(t)[0], est.predict(t**2)[0])
    with pytest.raises(TypeError, match="derivative outputs"):
        slow.predict_velocity(t)
    with pytest.raises(ValueError, match="strictly increasing"):
        PhaseModulated(est, FunctionPhase(lambda t: -t, lambda t: -np.ones_like(t))).predict(t)
    with pytest.raises(ValueError, match="rates"):
        RatePhase([0.0, 1.0], [1.0, -1.0])
    with pytest.raises(ValueError, match="rate"):
        LinearPhase(rate=0.0)
    with pytest.raises(TypeError, match="phase"):
        PhaseModulated(est, 2.0)


@pytest.mark.parametrize("solver", ["exact", "nystrom", "auto"])
@pytest.mark.parametrize("second", [[1.0, 1.0], [0.0, 0.0]])
def test_both_solvers_refuse_two_hard_via_points_at_one_input(solver, second):
    t = np.linspace(0, 2, 300)
    ref = ReferenceTrajectory(
        t, np.c_[np.sin(t), np.cos(t)], np.tile(0.01 * np.eye(2), (300, 1, 1))
    )
    est = StructuredPredictionEstimator(solver=solver).fit(ref)
    first = ViaPoint(1.0, position=[0.0, 0.0])
    for x in (1.0, 1.0 + 1e-9):
        with pytest.raises(ValueError, match="two hard via-points"):
            est.with_via_points([first, ViaPoint(x, position=second)])
    with pytest.raises(ValueError, match="two hard via-points"):
        est.with_via_points(first).with_via_points(ViaPoint(1.0, position=second))
    # apart by a resolvable distance, both pass through both points
    m = est.with_via_points([first, ViaPoint(1.01, position=second)]).predict([1.0, 1.01])[0]
    np.testing.assert_allclose(m, [[0.0, 0.0], second], atol=1e-3)
