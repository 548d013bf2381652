"""ProMP baseline: agreement with movement_primitives, Gaussian conditioning, SPD, bad input.

Budget: about 3 s on one BLAS thread.
"""

import numpy as np
import pytest
from movement_primitives.promp import ProMP as PeerProMP
from numpy.testing import assert_allclose

from spil._util.linalg import is_spd
from spil.imitation.baselines import ProMP
from spil.imitation.data import Demonstrations, load_lasa


@pytest.fixture(scope="module")
def cshape():
    return load_lasa("CShape", n_points=200)


@pytest.fixture(scope="module")
def unit_demos(cshape):
    # The same positions on [0, 1] time stamps: duration 1, so velocities are d/dz as in the
    # peer, which only knows normalised time.
    return Demonstrations(list(cshape.positions), list(cshape.normalized_times), name="C01")


def _peer_blocks(cov_full, n_dims, n_steps):
    """Per-time (D, D) blocks of the peer's dims-major (D*T, D*T) trajectory covariance."""
    full = cov_full.reshape(n_dims, n_steps, n_dims, n_steps)
    return np.einsum("aqbq->qab", full)


def _rng_demos(rng, n_demos=5, dim=3):
    pos, times = [], []
    for m in range(n_demos):
        n = 40 + 7 * m
        t = np.sort(rng.uniform(0.0, 3.0, n))
        t[0], t[-1] = 0.2, 2.7 + 0.1 * m
        t = np.unique(t)
        base = np.column_stack([np.sin(2 * t + k) for k in range(dim)])
        pos.append(base + 0.1 * rng.standard_normal((t.size, dim)))
        times.append(t)
    return pos, times


def test_basis_and_derivative_match_peer():
    promp = ProMP(n_basis=30).fit([(np.linspace(0, 1, 20), np.zeros((20, 1)))] * 2)
    peer = PeerProMP(1, 30)
    t = np.linspace(0.0, 1.0, 57)
    assert_allclose(promp.basis(t), peer._rbfs_1d_sequence(t.copy()).T, rtol=1e-12, atol=1e-14)
    assert_allclose(
        promp.basis_derivative(t),
        peer._rbfs_derivative_1d_sequence(t.copy()).T,
        rtol=1e-10,
        atol=1e-10,
    )
    assert_allclose(promp.basis(t).sum(axis=1), 1.0, rtol=1e-14)


def test_weights_mean_and_covariance_match_peer_exactly(unit_demos):
    """Same basis, same ridge: per-demo weights, mean, covariance and velocities agree to
    round-off with movement_primitives given the same weight distribution."""
    promp = ProMP(n_basis=30, ridge=1e-12).fit(unit_demos)
    peer = PeerProMP(2, 30)
    for m, demo in enumerate(unit_demos):
        peer_w = peer.weights(demo.times.copy(), demo.positions)
        assert_allclose(promp.demo_weights_[m], peer_w, rtol=1e-8, atol=1e-8)
    peer.from_weight_distribution(promp.weight_mean_, promp.weight_cov_)
    t = np.linspace(0.0, 1.0, 80)
    means, covs = promp.predict(t)
    assert_allclose(means, peer.mean_trajectory(t.copy()), rtol=1e-10, atol=1e-10)
    peer_covs = _peer_blocks(peer.cov_trajectory(t.copy()), 2, t.size)
    assert_allclose(covs, peer_covs, rtol=1e-9, atol=1e-9 * np.abs(peer_covs).max())
    joint_means, _ = promp.predict(t, velocity=True)
    assert_allclose(joint_means[:, 2:], peer.mean_velocities(t.copy()), rtol=1e-9, atol=1e-8)


@pytest.mark.parametrize("shape", ["CShape", "NShape"])
def test_agrees_with_peer_em_imitation(shape):
    """Stated tolerance against the peer's own learner (EM of Lazaric & Ghavamzadeh, which
    weights residuals by a differencing filter): means within 5e-3 of the trajectory extent,
    per-time covariances within 2e-2 of the largest covariance norm."""
    demos = load_lasa(shape, n_points=200)
    promp = ProMP(n_basis=30).fit(demos)
    peer = PeerProMP(2, 30)
    peer.imitate(np.array(demos.normalized_times), np.array(demos.positions))
    t = np.linspace(0.0, 1.0, 150)
    means, covs = promp.predict(t)
    peer_means = peer.mean_trajectory(t.copy())
    peer_covs = _peer_blocks(peer.cov_trajectory(t.copy()), 2, t.size)
    extent = np.ptp(np.concatenate(demos.positions), axis=0).max()
    assert np.abs(means - peer_means).max() <= 5e-3 * extent
    scale = np.linalg.norm(peer_covs, axis=(1, 2)).max()
    assert np.linalg.norm(covs - peer_covs, axis=(1, 2)).max() <= 2e-2 * scale


def test_single_conditioning_matches_peer(unit_demos):
    promp = ProMP(ridge=1e-12).fit(unit_demos)
    peer = PeerProMP(2, 30).from_weight_distribution(promp.weight_mean_, promp.weight_cov_)
    target, cov = np.array([-20.0, 5.0]), np.array([[0.3, 0.1], [0.1, 0.2]])
    ours = promp.with_via_points([0.37], positions=[target], position_covariances=cov)
    theirs = peer.condition_position(target, y_cov=cov, t=0.37, t_max=1.0)
    assert_allclose(ours.weight_mean_, theirs.weight_mean, rtol=1e-8, atol=1e-8)
    assert_allclose(ours.weight_cov_, theirs.weight_cov, rtol=1e-7, atol=1e-9)


def test_conditioning_equals_closed_form_gaussian_conditional(cshape):
    """Several mixed via-points (position only, velocity only, both) at once equal the
    Gaussian conditional of the joint trajectory-space Gaussian, computed independently."""
    promp = ProMP().fit(cshape)
    times = np.array([0.1, 0.45, 0.8])
    positions = np.array([[30.0, 10.0], [np.nan, np.nan], [-5.0, -20.0]])
    velocities = np.array([[np.nan, np.nan], [-15.0, 4.0], [3.0, -7.0]])
    pos_cov = np.array([[0.5, 0.1], [0.1, 0.4]])
    vel_cov = 2.0
    adapted = promp.with_via_points(
        times,
        positions=positions,
        velocities=velocities,
        position_covariances=pos_cov,
        velocity_covariances=vel_cov,
    )
    tq = np.array([0.0, 0.3, 0.62, 1.0])
    # Joint Gaussian of [y(tq) (Q*D), observations] from the prior weight distribution.
    d, k = 2, promp.n_basis

    def rows(feats):
        return np.concatenate([np.kron(np.eye(d), f[None, :]) for f in feats], axis=0)

    phi_v = promp.basis(times)
    dphi_v = promp.basis_derivative(times)
    h = np.concatenate([rows(phi_v[[0, 2]]), rows(dphi_v[[1, 2]])], axis=0)
    y = np.concatenate([positions[0], positions[2], velocities[1], velocities[2]])
    r = np.zeros((8, 8))
    r[0:2, 0:2] = r[2:4, 2:4] = pos_cov
    r[4:8, 4:8] = 2.0 * np.eye(4)
    a = rows(promp.basis(tq))
    s, mu = promp.weight_cov_, promp.weight_mean_
    s_qo = a @ s @ h.T
    s_oo = h @ s @ h.T + r
    cond_mean = a @ mu + s_qo @ np.linalg.solve(s_oo, y - h @ mu)
    cond_cov = a @ s @ a.T - s_qo @ np.linalg.solve(s_oo, s_qo.T)
    means, covs = adapted.predict(tq)
    assert_allclose(means.reshape(-1), cond_mean, rtol=1e-8, atol=1e-8)
    for q in range(tq.size):
        block = cond_cov[q * d : (q + 1) * d, q * d : (q + 1) * d]
        assert_allclose(covs[q], block, rtol=1e-6, atol=1e-9)
    assert k == 30


def test_benchmark_cases_pass_via_points(cshape):
    """The adaptation benchmark's cases (``scripts/benchmark_adaptation.py``): C-shape
    via-points at t = 0, 0.5, 1 (each and all at once); J-shape of duration 2 s with
    position + velocity at t = 1 s (normalised 0.5)."""
    promp = ProMP().fit(cshape)
    extent = np.ptp(np.concatenate(cshape.positions), axis=0).max()
    times = np.array([0.0, 0.5, 1.0])
    targets = np.array([[50.0, 60.0], [-50.0, 0.0], [10.0, -9.0]])
    for j in range(3):
        adapted = promp.with_via_points(times[j], positions=targets[j])
        means, covs = adapted.predict(times[j : j + 1])
        assert np.linalg.norm(means[0] - targets[j]) <= 1e-3 * extent
    adapted = promp.with_via_points(times, positions=targets)
    means, _ = adapted.predict(times)
    assert np.abs(means - targets).max() <= 1e-3 * extent

    j = load_lasa("JShape", n_points=200)
    j2 = Demonstrations(list(j.positions), [t * 2.0 / t[-1] for t in j.times])
    promp = ProMP().fit(j2)
    assert promp.duration_ == pytest.approx(2.0)
    pos, vel = np.array([50.0, -120.0]), np.array([-250.0, -300.0])
    adapted = promp.with_via_points([0.5], positions=[pos], velocities=[vel])
    joint, covs = adapted.predict([0.5], velocity=True)
    extent = np.ptp(np.concatenate(j2.positions), axis=0).max()
    assert np.linalg.norm(joint[0, :2] - pos) <= 1e-3 * extent
    assert np.linalg.norm(joint[0, 2:] - vel) <= 1e-3 * np.linalg.norm(vel)
    assert is_spd(covs)


def test_velocity_is_time_derivative_of_mean(cshape):
    promp = ProMP().fit(cshape)
    t = np.linspace(0.0, 1.0, 2001)
    joint, _ = promp.predict(t, velocity=True)
    fd = np.gradient(joint[:, :2], t * promp.duration_, axis=0)
    scale = np.abs(joint[:, 2:]).max()
    assert np.abs(fd - joint[:, 2:])[2:-2].max() <= 1e-4 * scale
    assert promp.duration_ == pytest.approx(np.mean(cshape.durations))


def test_outputs_finite_and_spd_everywhere(cshape):
    promp = ProMP().fit(cshape)
    adapted = promp.with_via_points([0.0, 1.0], positions=[[50.0, 60.0], [10.0, -9.0]])
    t = np.concatenate([np.linspace(-3.0, 4.0, 301), [-1e6, 1e6]])
    for model in (promp, adapted):
        for velocity in (False, True):
            means, covs = model.predict(t, velocity=velocity)
            assert np.all(np.isfinite(means)) and np.all(np.isfinite(covs))
            assert is_spd(covs)
    # Far outside, the normalised features saturate on the end basis functions.
    means, _ = promp.predict([-1e6, 1e6])
    assert_allclose(means[0], promp.weight_mean_.reshape(2, 30)[:, 0])
    assert_allclose(means[1], promp.weight_mean_.reshape(2, 30)[:, -1])


def test_pairs_with_own_time_stamps_equal_demonstrations_path():
    rng = np.random.default_rng(3)
    pos, times = _rng_demos(rng)
    a = ProMP(n_basis=12).fit(list(zip(times, pos)))
    b = ProMP(n_basis=12).fit(Demonstrations(pos, times))
    assert_allclose(a.weight_mean_, b.weight_mean_)
    assert_allclose(a.weight_cov_, b.weight_cov_)
    assert a.duration_ == pytest.approx(np.mean([t[-1] - t[0] for t in times]))
    means, covs = a.predict(np.linspace(0, 1, 11))
    assert means.shape == (11, 3) and covs.shape == (11, 3, 3) and is_spd(covs)


def test_fit_returns_self_adaptation_returns_new_and_inputs_untouched(cshape):
    t0 = [t.copy() for t in cshape.normalized_times]
    promp = ProMP()
    assert promp.fit(cshape) is promp
    mean0, cov0 = promp.weight_mean_.copy(), promp.weight_cov_.copy()
    times = np.array([0.5])
    adapted = promp.with_via_points(times, positions=[[0.0, 0.0]])
    assert adapted is not promp
    assert_allclose(promp.weight_mean_, mean0)
    assert_allclose(promp.weight_cov_, cov0)
    assert times[0] == 0.5
    for before, after in zip(t0, cshape.normalized_times):
        assert_allclose(before, after)
    assert not np.allclose(adapted.weight_mean_, mean0)


def test_weight_covariance_regulariser_makes_it_spd(cshape):
    assert is_spd(ProMP().fit(cshape).weight_cov_)
    # Without it, 7 demonstrations cannot span 60 weight dimensions.
    raw = ProMP(cov_reg=0.0).fit(cshape).weight_cov_
    assert np.linalg.matrix_rank(raw) <= 6


@pytest.mark.parametrize(
    ("kwargs", "error"),
    [
        ({"n_basis": 0}, ValueError),
        ({"n_basis": 2.5}, TypeError),
        ({"width": -1.0}, ValueError),
        ({"ridge": 0.0}, ValueError),
        ({"cov_reg": -1e-3}, ValueError),
    ],
)
def test_bad_hyperparameters(kwargs, error, cshape):
    with pytest.raises(error):
        ProMP(**kwargs).fit(cshape)


def test_bad_demonstrations_and_queries(cshape):
    t = np.linspace(0, 1, 10)
    y = np.zeros((10, 2))
    with pytest.raises(ValueError, match="at least 2"):
        ProMP().fit([(t, y)])
    with pytest.raises(ValueError, match="dimension"):
        ProMP().fit([(t, y), (t, np.zeros((10, 3)))])
    with pytest.raises(ValueError, match="NaN"):
        ProMP().fit([(t, y), (t, np.full((10, 2), np.nan))])
    with pytest.raises(ValueError, match="increasing"):
        ProMP().fit([(t, y), (t[::-1], y)])
    with pytest.raises(ValueError, match="shape"):
        ProMP().fit([(t, y), (t[:5], y)])
    with pytest.raises(TypeError):
        ProMP().fit("CShape")
    with pytest.raises(RuntimeError, match="not fitted"):
        ProMP().predict(t)
    promp = ProMP().fit(cshape)
    with pytest.raises(ValueError, match="NaN"):
        promp.predict([0.1, np.nan])
    with pytest.raises(ValueError):
        promp.predict(np.zeros((3, 2)))


def test_bad_via_points(cshape):
    promp = ProMP().fit(cshape)
    with pytest.raises(ValueError, match="positions, velocities or both"):
        promp.with_via_points([0.5])
    with pytest.raises(ValueError, match=r"\(J, D\) = \(2, 2\)"):
        promp.with_via_points([0.2, 0.5], positions=[[1.0, 2.0]])
    with pytest.raises(ValueError, match="partly NaN"):
        promp.with_via_points([0.5], positions=[[1.0, np.nan]])
    with pytest.raises(ValueError, match="neither"):
        promp.with_via_points([0.5], positions=[[np.nan, np.nan]])
    with pytest.raises(ValueError, match="positive definite"):
        promp.with_via_points([0.5], positions=[[1.0, 2.0]], position_covariances=-np.eye(2))
    with pytest.raises(ValueError, match="> 0"):
        promp.with_via_points([0.5], positions=[[1.0, 2.0]], position_covariances=0.0)
    with pytest.raises(ValueError, match="NaN or inf"):
        promp.with_via_points([np.inf], positions=[[1.0, 2.0]])
