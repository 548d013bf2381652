"""Derivative kernels (Table 7.2), position+velocity estimator, via-velocities, jerk (7.12-7.30),
and the bordered (online) kernel system. Budget: < 6 s."""

import numpy as np
import pytest
import scipy.linalg as sla
from numpy.testing import assert_allclose

from spil._util.linalg import is_spd
from spil.imitation.adaptation.kinematic import KinematicEstimator, integrated_squared_jerk
from spil.imitation.bordered import BorderedSystem
from spil.imitation.derivative_kernels import (
    finite_difference_kernel,
    rbf_derivative_kernel,
)
from spil.imitation.reference import ReferenceTrajectory
from spil.imitation.via_points import ViaPoint


def _reference(n=120, duration=2.0):
    t = np.linspace(0.0, duration, n)
    mu = np.stack([50 * np.sin(2 * t), 30 * np.cos(3 * t)], axis=1)
    var = 1.0 + t
    cov = var[:, None, None] * np.array([[1.0, 0.3], [0.3, 0.5]])
    return ReferenceTrajectory(t, mu, cov)


# ------------------------------------------------------------------ derivative kernels
@pytest.mark.parametrize("a", [0, 1, 2, 3])
@pytest.mark.parametrize("b", [0, 1, 2])
def test_analytic_kernel_derivatives_match_nested_finite_differences(a, b):
    rng = np.random.default_rng(0)
    t, s, kappa = rng.uniform(-1, 1, 7), rng.uniform(-1, 1, 5), 3.0
    # Independent reference: differentiate the analytic order-(a-1) kernel numerically.
    if a > 0:
        h = 1e-6
        fd = (
            rbf_derivative_kernel(t + h, s, kappa, a - 1, b)
            - rbf_derivative_kernel(t - h, s, kappa, a - 1, b)
        ) / (2 * h)
        assert_allclose(rbf_derivative_kernel(t, s, kappa, a, b), fd, atol=1e-5 * kappa**2)
    # Table 7.2's central differences converge to it as O(delta^2).
    exact = rbf_derivative_kernel(t, s, kappa, a, b)
    errs = [
        np.abs(finite_difference_kernel(t, s, kappa, a, b, dl) - exact).max() for dl in (1e-2, 5e-3)
    ]
    if a + b:
        assert errs[1] < errs[0] / 3.0
    else:
        assert errs[0] == 0.0


def test_derivative_kernel_block_matrix_is_symmetric_psd():
    t = np.linspace(0, 1, 30)
    orders = np.r_[np.zeros(30, int), np.ones(30, int), np.full(30, 2)]
    tt = np.tile(t, 3)
    k = rbf_derivative_kernel(tt, tt, 6.0, orders, orders)
    assert_allclose(k, k.T, atol=1e-12)
    assert np.linalg.eigvalsh(k).min() > -1e-8 * np.abs(k).max()
    assert_allclose(k[:30, :30], np.exp(-6.0 * (t[:, None] - t[None, :]) ** 2))


# ------------------------------------------------------------------ bordered system
@pytest.mark.parametrize("lower", [True, False])
@pytest.mark.parametrize("order", ["F", "C"])
def test_bordered_system_solves_the_grown_matrix(lower, order):
    rng = np.random.default_rng(1)
    a = rng.normal(size=(40, 40))
    a = a @ a.T + 40 * np.eye(40)
    factor, low = sla.cho_factor(a, lower=lower)
    sys0 = BorderedSystem((np.asarray(factor, order=order), low))
    v = rng.normal(size=40)
    assert_allclose(sys0.base_solve(v), np.linalg.solve(a, v), rtol=1e-10)
    full = a.copy()
    system = sys0
    for j in (2, 1, 3):
        n = full.shape[0]
        b = rng.normal(size=(n, j))
        c = rng.normal(size=(j, j))
        c = c @ c.T + 40 * np.eye(j)
        system = system.extend(b[:40], b[40:], c)
        full = np.block([[full, b], [b.T, c]])
        f = rng.normal(size=(full.shape[0], 4))
        assert_allclose(system.solve(f), np.linalg.solve(full, f), rtol=1e-10, atol=1e-12)
        assert_allclose(
            system.solve(f, base_solution=np.linalg.solve(a, f[:40])),
            np.linalg.solve(full, f),
            rtol=1e-10,
            atol=1e-12,
        )
    assert system.n_border == 6 and sys0.n_border == 0
    with pytest.raises(ValueError, match="singular"):
        # A row identical to a base row with zero regulariser: S = 0 would be needed... make it
        # exactly singular by duplicating an already added border row.
        last = full[:, -1:]
        system.extend(last[:40], last[40:], full[-1:, -1:])


# ------------------------------------------------------------------ kinematic estimator
def test_velocity_is_the_time_derivative_of_position():
    ref = _reference()
    est = KinematicEstimator(kappa=40.0, reg=1e-4).fit(ref)
    via = ViaPoint(1.0, position=[10.0, -20.0], velocity=[-50.0, -60.0])
    for model in (est, est.with_via_points(via)):
        q = np.linspace(0.05, 1.95, 300)
        h = 1e-5
        fd = (model.predict_derivative(q + h) - model.predict_derivative(q - h)) / (2 * h)
        vel = model.predict_derivative(q, 1)
        assert_allclose(vel, fd, atol=1e-6 * np.abs(vel).max())
        fd2 = (model.predict_derivative(q + h, 1) - model.predict_derivative(q - h, 1)) / (2 * h)
        assert_allclose(model.predict_derivative(q, 2), fd2, atol=1e-5 * np.abs(fd2).max())


def test_reproduces_reference_positions_and_velocities():
    ref = _reference()
    est = KinematicEstimator(kappa=40.0, reg=1e-6).fit(ref)
    q = ref.inputs[:, 0]
    pos, vel, cov = est.predict_kinematics(q)
    assert np.abs(pos - ref.means).max() < 1e-2 * np.ptp(ref.means)
    true_vel = np.stack([100 * np.cos(2 * q), -90 * np.sin(3 * q)], axis=1)
    inner = slice(5, -5)
    assert np.abs(vel - true_vel)[inner].max() < 2e-2 * np.ptp(true_vel)
    assert is_spd(cov)
    assert_allclose(cov[20:-20], ref.covariances[20:-20], rtol=2e-2)


@pytest.mark.parametrize("kind", ["position", "velocity", "both"])
def test_via_points_constrain_position_velocity_or_both(kind):
    ref = _reference()
    est = KinematicEstimator(kappa=40.0, reg=1e-4).fit(ref)
    pos0, vel0 = est.predict_derivative(1.0), est.predict_derivative(1.0, 1)
    p = [10.0, -20.0] if kind in ("position", "both") else None
    v = [-50.0, -60.0] if kind in ("velocity", "both") else None
    adapted = est.with_via_points(ViaPoint(1.0, position=p, velocity=v))
    pos, vel = adapted.predict_derivative(1.0), adapted.predict_derivative(1.0, 1)
    if p is not None:
        assert_allclose(pos[0], p, atol=1e-6)
    else:
        assert np.abs(pos - pos0).max() < np.abs(np.asarray(v) - vel0).max()  # moved, not pinned
    if v is not None:
        assert_allclose(vel[0], v, atol=1e-6)
    assert is_spd(adapted.predict_covariance(np.linspace(0, 2, 50)))
    # The original model is untouched.
    assert_allclose(est.predict_derivative(1.0), pos0)


def test_online_via_points_equal_a_refit_with_the_extra_rows():
    ref = _reference(n=60)
    est = KinematicEstimator(kappa=30.0, reg=1e-4).fit(ref)
    vias = [
        ViaPoint(0.0, position=[5.0, 6.0], weight=1e3, covariance=0.1 * np.eye(2)),
        ViaPoint(1.3, velocity=[1.0, 2.0], weight=50.0),
    ]
    adapted = est.with_via_points(vias[0]).with_via_points(vias[1])
    # Independent: solve the full stacked system directly.
    t = ref.inputs[:, 0]
    n = t.size
    rows_t = np.r_[t, t, 0.0, 1.3]
    rows_o = np.r_[np.zeros(n, int), np.ones(n, int), 0, 1]
    c = n * 1e-4
    reg = np.r_[np.full(2 * n, c), c / 1e3, c / 50.0]
    k = rbf_derivative_kernel(rows_t, rows_t, 30.0, rows_o, rows_o) + np.diag(reg)
    y = np.vstack([ref.means, np.gradient(ref.means, t, axis=0), [5.0, 6.0], [1.0, 2.0]])
    q = np.linspace(0, 2, 40)
    for order in (0, 1):
        kq = rbf_derivative_kernel(q, rows_t, 30.0, order, rows_o)
        assert_allclose(
            adapted.predict_derivative(q, order), kq @ np.linalg.solve(k, y), rtol=1e-7, atol=1e-7
        )
    # The via-point covariance enters the KL decoding (7.6) of the position rows.
    cov_t = np.r_[t, 0.0]
    kp = np.exp(-30.0 * (cov_t[:, None] - cov_t[None, :]) ** 2) + np.diag(
        np.r_[np.full(n, c), c / 1e3]
    )
    feats = np.column_stack(
        [np.ones(n + 1), np.vstack([ref.covariances.reshape(n, 4), [0.1, 0, 0, 0.1]])]
    )
    a = np.exp(-30.0 * (q[:, None] - cov_t[None, :]) ** 2) @ np.linalg.solve(kp, feats)
    assert_allclose(
        adapted.predict_covariance(q), (a[:, 1:] / a[:, :1]).reshape(-1, 2, 2), rtol=1e-6
    )


def test_finite_difference_variant_approaches_the_analytic_one():
    ref = _reference(n=60)
    q = np.linspace(0, 2, 30)
    exact = KinematicEstimator(kappa=30.0, reg=1e-3).fit(ref)
    fd = KinematicEstimator(kappa=30.0, reg=1e-3, derivatives="finite_difference", delta=1e-4)
    fd.fit(ref)
    for order in (0, 1):
        e = exact.predict_derivative(q, order)
        assert_allclose(fd.predict_derivative(q, order), e, atol=1e-4 * np.abs(e).max())


def test_jerk_minimisation_lowers_jerk_and_keeps_via_points():
    t = np.linspace(0, 1, 100)
    rng = np.random.default_rng(2)
    wiggle = 0.3 * np.sin(25 * t)[:, None] + 0.05 * rng.normal(size=(100, 2))
    mu = np.stack([t, t**2], axis=1) + wiggle
    ref = ReferenceTrajectory(t, mu, np.tile(0.01 * np.eye(2), (100, 1, 1)))
    via = [ViaPoint(0.0, position=[0.0, 0.0]), ViaPoint(0.6, position=[1.0, 0.2], velocity=[0, 1])]
    q = np.linspace(0, 1, 400)
    plain = KinematicEstimator(kappa=200.0, reg=1e-5).fit(ref).with_via_points(via)
    smooth = (
        KinematicEstimator(kappa=200.0, reg=1e-5, minimize_jerk=True, acceleration_weight=1e-2)
        .fit(ref)
        .with_via_points(via)
    )
    assert integrated_squared_jerk(smooth, q) < 0.5 * integrated_squared_jerk(plain, q)
    for model in (plain, smooth):
        assert_allclose(model.predict_derivative([0.0, 0.6]), [[0, 0], [1.0, 0.2]], atol=1e-6)
        assert_allclose(model.predict_derivative(0.6, 1), [[0, 1]], atol=1e-6)


def test_bad_inputs():
    ref = _reference(n=30)
    with pytest.raises(RuntimeError, match="not fitted"):
        KinematicEstimator().predict(np.zeros(3))
    with pytest.raises(ValueError, match="reg"):
        KinematicEstimator(reg=0.0).fit(ref)
    with pytest.raises(ValueError, match="derivatives"):
        KinematicEstimator(derivatives="spline").fit(ref)
    with pytest.raises(TypeError, match="reference"):
        KinematicEstimator().fit(np.zeros((3, 2)))
    two_d = ReferenceTrajectory(
        np.zeros((30, 2)) + np.arange(30)[:, None], ref.means, ref.covariances
    )
    with pytest.raises(ValueError, match="scalar"):
        KinematicEstimator().fit(two_d)
    with pytest.raises(ValueError, match="velocities"):
        KinematicEstimator().fit(ref, velocities=np.zeros((29, 2)))
    est = KinematicEstimator(kappa=30.0, reg=1e-4).fit(ref)
    with pytest.raises(ValueError, match="dimension"):
        est.with_via_points(ViaPoint(0.5, position=[1.0, 2.0, 3.0]))
    with pytest.raises(TypeError, match="ViaPoint"):
        est.with_via_points([(0.5, [1.0, 2.0])])
    with pytest.raises(ValueError, match="order"):
        est.predict_derivative(0.5, -1)
    with pytest.raises(ValueError, match="inputs"):
        est.predict(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="position, a velocity"):
        ViaPoint(0.5)
    with pytest.raises(ValueError, match="weight"):
        ViaPoint(0.5, position=[1.0, 2.0], weight=0.0)
    with pytest.raises(ValueError, match="covariance"):
        ViaPoint(0.5, position=[1.0, 2.0], covariance=-np.eye(2))
