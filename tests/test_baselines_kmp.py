"""KMP baseline: dense reference computation, interpolation limit, via-points, SPD, bad input.

Budget: about 5 s on one BLAS thread.
"""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from spil._util.linalg import is_spd
from spil.imitation.baselines import KMP
from spil.imitation.data import Demonstrations, load_lasa
from spil.imitation.reference import ReferenceTrajectory


def _random_spd(rng, n, d, scale=1.0):
    a = rng.standard_normal((n, d, d))
    return scale * (a @ np.swapaxes(a, 1, 2) / d + 0.2 * np.eye(d))


def _tiny_reference(rng, n=6, d=2, velocity=False, duration=None):
    t = np.sort(rng.uniform(0.0, 1.0, n))
    o = 2 * d if velocity else d
    means = rng.standard_normal((n, o)) * 3.0
    return ReferenceTrajectory(t, means, _random_spd(rng, n, o, 0.5), duration)


def _sample_reference(demos: Demonstrations, velocity=False) -> ReferenceTrajectory:
    """Per-time sample mean/covariance over equal-length demos: a GMR-free reference."""
    pos = np.array(demos.positions)
    if velocity:
        pos = np.concatenate([pos, np.array(demos.velocities)], axis=2)
    mean = pos.mean(axis=0)
    centered = pos - mean
    covs = np.einsum("mta,mtb->tab", centered, centered) / pos.shape[0]
    covs += 1e-3 * np.eye(pos.shape[2]) * np.trace(covs, axis1=1, axis2=2).mean()
    return ReferenceTrajectory(demos.normalized_times[0], mean, covs, demos.duration)


@pytest.fixture(scope="module")
def cshape_reference():
    return _sample_reference(load_lasa("CShape", n_points=200))


@pytest.fixture(scope="module")
def jshape_2s():
    j = load_lasa("JShape", n_points=200)
    return Demonstrations(list(j.positions), [t * 2.0 / t[-1] for t in j.times])


def _dense_kmp(ref, queries, h, lambda1, lambda2, velocity, duration, time_scale):
    """Direct implementation from the paper's formulas with explicit loops; the derivative
    kernel comes from central finite differences of the scalar kernel."""
    h_in = h * time_scale**2
    eps = 1e-5

    def k(a, b):
        return np.exp(-h_in * (a - b) ** 2)

    def block(a, b):
        kk = k(a, b)
        if not velocity:
            return np.array([[kk]])
        c = 1.0 / duration
        db = (k(a, b + eps) - k(a, b - eps)) / (2 * eps)
        da = (k(a + eps, b) - k(a - eps, b)) / (2 * eps)
        dab = (
            k(a + eps, b + eps) - k(a + eps, b - eps) - k(a - eps, b + eps) + k(a - eps, b - eps)
        ) / (4 * eps**2)
        return np.array([[kk, c * db], [c * da, c * c * dab]])

    t = ref.inputs[:, 0]
    n, o = ref.means.shape
    d = o // 2 if velocity else o
    big_k = np.zeros((n * o, n * o))
    big_s = np.zeros((n * o, n * o))
    for i in range(n):
        big_s[i * o : (i + 1) * o, i * o : (i + 1) * o] = ref.covariances[i]
        for j in range(n):
            big_k[i * o : (i + 1) * o, j * o : (j + 1) * o] = np.kron(block(t[i], t[j]), np.eye(d))
    mu = ref.means.reshape(-1)
    means, covs = [], []
    for q in queries:
        ks = np.concatenate([np.kron(block(q, t[j]), np.eye(d)) for j in range(n)], axis=1)
        kss = np.kron(block(q, q), np.eye(d))
        means.append(ks @ np.linalg.solve(big_k + lambda1 * big_s, mu))
        covs.append(n / lambda2 * (kss - ks @ np.linalg.solve(big_k + lambda2 * big_s, ks.T)))
    return np.array(means), np.array(covs)


@pytest.mark.parametrize("velocity", [False, True])
def test_matches_dense_direct_computation(velocity):
    rng = np.random.default_rng(11)
    ref = _tiny_reference(rng, n=6, d=2, velocity=velocity, duration=2.5)
    params = {"kernel_h": 3.0, "lambda1": 0.7, "lambda2": 20.0, "time_scale": 1.5}
    kmp = KMP(velocity=velocity, **params).fit(ref)
    queries = np.array([-0.4, 0.0, 0.33, 0.9, 1.7])
    means, covs = kmp.predict(queries)
    ref_means, ref_covs = _dense_kmp(
        ref, queries, params["kernel_h"], params["lambda1"], params["lambda2"], velocity, 2.5, 1.5
    )
    assert_allclose(means, ref_means, rtol=1e-6, atol=1e-6)
    assert_allclose(covs, ref_covs, rtol=1e-5, atol=1e-6)


def test_mean_interpolates_reference_as_lambda1_goes_to_zero():
    rng = np.random.default_rng(5)
    ref = _tiny_reference(rng, n=8, d=2)
    errors = []
    for lam in (1e-2, 1e-4, 1e-7):
        means, _ = KMP(kernel_h=20.0, lambda1=lam).fit(ref).predict(ref.inputs)
        errors.append(np.abs(means - ref.means).max())
    assert errors[-1] <= 1e-4 * np.abs(ref.means).max()
    assert errors[0] > errors[1] > errors[2]


def test_default_hyperparameters_are_huangs():
    kmp = KMP()
    assert (kmp.kernel_h, kmp.lambda1, kmp.lambda2, kmp.time_scale) == (6.0, 1.0, 60.0, 2.0)


def test_covariances_spd_and_finite_for_all_queries(cshape_reference):
    kmp = KMP().fit(cshape_reference)
    queries = np.concatenate([np.linspace(-2.0, 3.0, 501), [-1e4, 1e4]])
    means, covs = kmp.predict(queries)
    assert np.all(np.isfinite(means)) and np.all(np.isfinite(covs))
    assert is_spd(covs)
    # Far from the data the prior takes over: zero mean, (N / lambda2) k(t, t) I.
    assert_allclose(means[-2:], 0.0, atol=1e-12)
    assert_allclose(covs[-1], kmp.n_points_ / kmp.lambda2 * np.eye(2))


def test_velocity_mean_is_time_derivative_of_position_mean(jshape_2s):
    ref = _sample_reference(jshape_2s, velocity=True)
    kmp = KMP(velocity=True).fit(ref)
    assert kmp.duration_ == pytest.approx(2.0)
    t = np.linspace(0.0, 1.0, 2001)
    means, covs = kmp.predict(t)
    fd = np.gradient(means[:, :2], t * kmp.duration_, axis=0)
    assert np.abs(fd - means[:, 2:])[2:-2].max() <= 1e-4 * np.abs(means[:, 2:]).max()
    assert is_spd(covs)


def test_benchmark_cases_pass_via_points(cshape_reference, jshape_2s):
    """The adaptation benchmark's cases (``scripts/benchmark_adaptation.py``): C-shape
    via-points at t = 0, 0.5, 1 (each, and all at once); J-shape of 2 s with position +
    velocity at t = 1 s (normalised 0.5)."""
    ref = cshape_reference
    kmp = KMP().fit(ref)
    extent = np.ptp(ref.means, axis=0).max()
    times = np.array([0.0, 0.5, 1.0])
    targets = np.array([[50.0, 60.0], [-50.0, 0.0], [10.0, -9.0]])
    for j in range(3):
        adapted = kmp.with_via_points(times[j], positions=targets[j])
        assert adapted.n_points_ == kmp.n_points_  # replaced, not appended
        means, covs = adapted.predict(times[j : j + 1])
        assert np.linalg.norm(means[0] - targets[j]) <= 1e-3 * extent
    adapted = kmp.with_via_points(times, positions=targets)
    means, covs = adapted.predict(times)
    assert np.abs(means - targets).max() <= 1e-3 * extent
    assert is_spd(adapted.predict(np.linspace(-0.5, 1.5, 101))[1])

    ref_j = _sample_reference(jshape_2s, velocity=True)
    kmp = KMP(velocity=True).fit(ref_j)
    pos, vel = np.array([50.0, -120.0]), np.array([-250.0, -300.0])
    adapted = kmp.with_via_points([0.5], positions=[pos], velocities=[vel])
    means, covs = adapted.predict([0.5])
    extent = np.ptp(ref_j.means[:, :2], axis=0).max()
    assert np.linalg.norm(means[0, :2] - pos) <= 1e-3 * extent
    assert np.linalg.norm(means[0, 2:] - vel) <= 1e-3 * np.linalg.norm(vel)
    assert is_spd(covs)


def test_via_point_insertion_replaces_inside_appends_outside(cshape_reference):
    kmp = KMP().fit(cshape_reference)
    inside = kmp.with_via_points([0.5021], positions=[[0.0, 0.0]])
    assert inside.n_points_ == kmp.n_points_
    idx = np.argmin(np.abs(kmp.inputs_[:, 0] - 0.5021))
    assert inside.inputs_[idx, 0] == 0.5021
    assert_allclose(inside.means_[idx], 0.0)
    outside = kmp.with_via_points([1.3], positions=[[5.0, 5.0]])
    assert outside.n_points_ == kmp.n_points_ + 1
    means, _ = outside.predict([1.3])
    assert_allclose(means[0], [5.0, 5.0], atol=0.05)
    # A velocity-only via-point keeps the KMP's own position estimate as the free part.
    kv = KMP(velocity=True).fit(_sample_reference(load_lasa("CShape", 100), velocity=True))
    before, _ = kv.predict([0.3])
    after = kv.with_via_points([0.3], velocities=[[1.0, -2.0]])
    idx = np.argmin(np.abs(after.inputs_[:, 0] - 0.3))
    assert_allclose(after.means_[idx, :2], before[0, :2])
    assert_allclose(after.means_[idx, 2:], [1.0, -2.0])


def test_fit_returns_self_adaptation_returns_new(cshape_reference):
    kmp = KMP()
    assert kmp.fit(cshape_reference) is kmp
    means0 = kmp.means_.copy()
    adapted = kmp.with_via_points([0.5], positions=[[0.0, 0.0]], position_covariances=1e-4)
    assert adapted is not kmp
    assert_allclose(kmp.means_, means0)
    assert adapted.get_params() == kmp.get_params()


def test_large_reference_is_subsampled_keeping_the_ends():
    t = np.linspace(0.0, 1.0, 3001)
    means = np.column_stack([np.sin(3 * t), np.cos(2 * t)])
    covs = np.broadcast_to(0.01 * np.eye(2), (t.size, 2, 2))
    kmp = KMP(max_system_size=500).fit(ReferenceTrajectory(t, means, covs))
    assert kmp.n_points_ * 2 <= 500 + 2
    assert kmp.inputs_[0, 0] == 0.0 and kmp.inputs_[-1, 0] == 1.0
    pred, covs_pred = kmp.predict(t[::100])
    assert np.abs(pred - means[::100]).max() < 0.05
    assert is_spd(covs_pred)


def test_multidimensional_inputs():
    rng = np.random.default_rng(2)
    x = rng.uniform(-1, 1, (30, 2))
    means = np.column_stack([x[:, 0] * x[:, 1], np.sin(x[:, 0])])
    ref = ReferenceTrajectory(x, means, _random_spd(rng, 30, 2, 0.01))
    kmp = KMP(time_scale=1.0).fit(ref)
    pred, covs = kmp.predict(rng.uniform(-2, 2, (7, 2)))
    assert pred.shape == (7, 2) and is_spd(covs)
    adapted = kmp.with_via_points(np.array([[0.1, 0.2]]), positions=[[1.0, -1.0]])
    assert_allclose(adapted.predict(np.array([[0.1, 0.2]]))[0][0], [1.0, -1.0], atol=1e-3)


@pytest.mark.parametrize(
    ("kwargs", "error"),
    [
        ({"kernel_h": 0.0}, ValueError),
        ({"lambda1": -1.0}, ValueError),
        ({"lambda2": 0.0}, ValueError),
        ({"time_scale": -2.0}, ValueError),
        ({"velocity": "yes"}, TypeError),
        ({"max_system_size": 1}, ValueError),
        ({"duration": 0.0}, ValueError),
    ],
)
def test_bad_hyperparameters(kwargs, error, cshape_reference):
    with pytest.raises(error):
        KMP(**kwargs).fit(cshape_reference)


def test_bad_inputs(cshape_reference):
    with pytest.raises(TypeError, match="ReferenceTrajectory"):
        KMP().fit(np.zeros((10, 2)))
    odd = ReferenceTrajectory(np.linspace(0, 1, 5), np.zeros((5, 3)), np.tile(np.eye(3), (5, 1, 1)))
    with pytest.raises(ValueError, match=r"\(N, 2 D\)"):
        KMP(velocity=True).fit(odd)
    with pytest.raises(RuntimeError, match="not fitted"):
        KMP().predict([0.5])
    kmp = KMP().fit(cshape_reference)
    with pytest.raises(ValueError, match="NaN"):
        kmp.predict([0.2, np.nan])
    with pytest.raises(ValueError, match=r"\(Q,\) or \(Q, 1\)"):
        kmp.predict(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="velocity=True"):
        kmp.with_via_points([0.5], velocities=[[1.0, 1.0]])
    with pytest.raises(ValueError, match=r"\(J, D\)"):
        kmp.with_via_points([0.5, 0.6], positions=[[1.0, 1.0]])
    with pytest.raises(ValueError, match="positive definite"):
        kmp.with_via_points([0.5], positions=[[1.0, 1.0]], position_covariances=np.zeros((2, 2)))
