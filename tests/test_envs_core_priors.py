"""Trajectory-prior adapters: via-point parsing, embeddings, tracks, adaptation.

Budget: about 3 s.
"""

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from spil._util.linalg import is_spd
from spil.envs.core.priors import (
    AffineEmbedding,
    EuclideanEstimatorPrior,
    ManifoldEstimatorPrior,
    ViaPointSpec,
    parse_via_points,
)
from spil.imitation.reference import ReferenceTrajectory

DURATION = 4.0


def _planar_reference(n=120):
    t = np.linspace(0.0, 1.0, n)
    means = np.column_stack([np.cos(np.pi * t), np.sin(np.pi * t)]) * 40.0  # a half circle, mm
    var = (1.0 + 2.0 * t) ** 2
    covs = var[:, None, None] * np.eye(2)
    return ReferenceTrajectory(t, means, covs, duration=DURATION)


def _embedding():
    basis = 1e-3 * np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])  # mm -> m in the xy plane
    return AffineEmbedding(np.array([0.5, 0.0, 0.2]), basis)


@pytest.fixture(scope="module")
def planar():
    return EuclideanEstimatorPrior(_planar_reference(), _embedding(), DURATION)


def test_parse_via_points_formats():
    p = np.array([0.5, 0.0, 0.2])
    one = parse_via_points((1.0, p), DURATION)
    assert len(one) == 1 and one[0].time == 1.0 and one[0].velocity is None
    many = parse_via_points(
        [{"time": 3.0, "position": p}, (1.0, p, np.zeros(3)), ViaPointSpec(2.0, p)], DURATION
    )
    assert [v.time for v in many] == [1.0, 2.0, 3.0]  # sorted by time
    assert parse_via_points(None, DURATION) == ()


@pytest.mark.parametrize(
    "bad, error",
    [
        ((5.0, [0, 0, 0]), ValueError),  # after the end
        ((1.0, [0, 0]), ValueError),  # wrong shape
        ((1.0, [0, np.nan, 0]), ValueError),
        ({"time": 1.0}, ValueError),
        ({"time": 1.0, "position": [0, 0, 0], "speed": 1}, ValueError),
        ("abc", TypeError),
    ],
)
def test_parse_via_points_rejects(bad, error):
    with pytest.raises(error):
        parse_via_points(bad, DURATION)


def test_embedding_round_trip_and_spd():
    emb = _embedding()
    y = np.random.default_rng(0).normal(size=(10, 2))
    world, covs = emb.to_world(y, np.broadcast_to(np.eye(2), (10, 2, 2)))
    np.testing.assert_allclose(emb.from_world(world), y, atol=1e-12)
    np.testing.assert_allclose(world[:, 2], 0.2)
    assert is_spd(covs)
    np.testing.assert_allclose(covs[:, 2, 2], emb.normal_std**2)


def test_track_matches_the_estimator_and_is_spd(planar):
    track = planar.track(200)
    means, covs = planar.predict(track.times / DURATION)
    np.testing.assert_allclose(track.means, means)
    assert is_spd(track.covariances)
    assert np.all(np.linalg.eigvalsh(track.covariances) >= planar.covariance_floor**2 * 0.999)
    chol = track.cholesky
    np.testing.assert_allclose(chol @ np.swapaxes(chol, 1, 2), track.covariances)
    # velocities are time derivatives: compare with the analytic half circle speed
    speed = np.linalg.norm(track.velocities[20:-20], axis=1)
    np.testing.assert_allclose(speed, 40e-3 * np.pi / DURATION, rtol=0.05)


def test_log_likelihood_matches_scipy(planar):
    track = planar.track(50)
    x = track.means[10] + np.array([1e-3, -2e-3, 5e-4])
    ref = multivariate_normal(track.means[10], track.covariances[10]).logpdf(x)
    assert track.log_likelihood(10, x) == pytest.approx(ref, rel=1e-10)


def test_log_likelihood_is_the_cholesky_mahalanobis_at_every_step(planar):
    track = planar.track(50)
    rng = np.random.default_rng(0)
    for k in range(len(track.times)):
        x = track.means[k] + rng.normal(scale=5e-3, size=3)
        d = x - track.means[k]
        maha = d @ np.linalg.solve(track.covariances[k], d)
        logdet = np.linalg.slogdet(track.covariances[k])[1]
        ref = -0.5 * (3 * np.log(2 * np.pi) + logdet + maha)
        assert track.log_likelihood(k, x) == pytest.approx(ref, rel=1e-12)


def test_via_points_are_passed_and_the_prior_is_not_mutated(planar):
    before = planar.track(100).means.copy()
    target = planar.mean(0.5) + np.array([0.01, -0.005, 0.0])
    adapted = planar.with_via_points([(0.5 * DURATION, target)])
    assert adapted is not planar
    np.testing.assert_array_equal(planar.track(100).means, before)
    np.testing.assert_allclose(adapted.mean(0.5), target, atol=1e-5)
    assert adapted.via_points[0].time == 0.5 * DURATION
    # the adaptation fades away from the via-point (kernel width ~0.3 in phase)
    shift_far = np.linalg.norm(adapted.mean(0.0) - planar.mean(0.0))
    assert shift_far < 0.5 * np.linalg.norm(target - planar.mean(0.5))


def test_via_velocity_sets_the_secant_velocity(planar):
    p = planar.mean(0.5)
    adapted = planar.with_via_points([(0.5 * DURATION, p, np.zeros(3))])
    track = adapted.track(400)
    k = 200
    # the two constraints bracket the via-point: its position is met to the secant's sag
    np.testing.assert_allclose(track.means[k], p, atol=3e-4)
    free_speed = np.linalg.norm(planar.track(400).velocities[k])
    assert np.linalg.norm(track.velocities[k]) < 0.1 * free_speed


def test_duration_changes_speed_not_shape(planar):
    slow = planar.with_duration(2 * DURATION)
    np.testing.assert_allclose(slow.track(100).means, planar.track(100).means)
    np.testing.assert_allclose(slow.track(100).velocities, 0.5 * planar.track(100).velocities)


def test_manifold_prior_on_a_sphere():
    from spil.envs.kuka.polishing import BALL_CENTRE, BALL_RADIUS, _default_reference

    prior = ManifoldEstimatorPrior(_default_reference(), 6.0)
    track = prior.track(120)
    radial = np.linalg.norm(track.means - BALL_CENTRE, axis=1) - BALL_RADIUS
    assert np.abs(radial).max() < 1e-9
    normals = (track.means - BALL_CENTRE) / BALL_RADIUS
    assert np.abs(np.einsum("ti,ti->t", normals, track.velocities)).max() < 1e-8  # tangent
    assert is_spd(track.covariances)
    via = prior.mean(0.5) + np.array([0.0, 0.02, 0.0])  # off the sphere: projected
    adapted = prior.with_via_points([(3.0, via)])
    on_sphere = BALL_CENTRE + BALL_RADIUS * (via - BALL_CENTRE) / np.linalg.norm(via - BALL_CENTRE)
    np.testing.assert_allclose(adapted.mean(0.5), on_sphere, atol=1e-5)


def test_bad_constructor_arguments():
    with pytest.raises(TypeError, match="ReferenceTrajectory"):
        EuclideanEstimatorPrior(np.zeros((3, 2)), _embedding(), 1.0)
    with pytest.raises(ValueError, match="duration"):
        EuclideanEstimatorPrior(_planar_reference(), _embedding(), -1.0)
    with pytest.raises(ValueError, match="basis"):
        AffineEmbedding(np.zeros(3), np.zeros((2, 2)))
