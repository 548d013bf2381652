"""Fast batched sums and starting points of the flat, cylinder and quaternion manifolds
against the generic per-pair definitions of the base class."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from spil.imitation.manifolds import GeneralizedCylinder, UnitQuaternions
from spil.imitation.manifolds.base import Manifold
from spil.imitation.manifolds.euclidean import Euclidean
from spil.imitation.manifolds.frechet import weighted_frechet_mean
from spil.imitation.manifolds.sphere import Sphere


def _signed_weights(rng, q, n):
    w = rng.random((q, n)) - 0.15  # some negative entries, positive row sums
    return w


def _tangent_covs(m, rng, points):
    c = rng.normal(size=(len(points), m.dim, m.dim))
    return m.covariance_from_intrinsic(points, c @ np.swapaxes(c, 1, 2) + 0.1 * np.eye(m.dim))


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e4])
def test_euclidean_sums_equal_the_generic_per_pair_sums(scale):
    rng = np.random.default_rng(0)
    m = Euclidean(3)
    points = scale * (rng.normal(size=(40, 3)) + 5.0)
    mu = scale * rng.normal(size=(7, 3))
    w = _signed_weights(rng, 7, 40)
    step, obj = m.weighted_log_sum(mu, points, w)
    ref_step, ref_obj = Manifold.weighted_log_sum(m, mu, points, w)
    assert_allclose(step, ref_step, rtol=1e-10, atol=1e-12 * scale)
    assert_allclose(obj, ref_obj, rtol=1e-9, atol=1e-9 * scale**2 * np.abs(ref_obj).max())
    assert_allclose(m.initial_means(points, w), (w @ points) / w.sum(1, keepdims=True))
    covs = _tangent_covs(m, rng, points)
    assert_allclose(
        m.weighted_transported_covariance(mu, points, covs, w),
        np.einsum("qn,nab->qab", w, covs),
        rtol=1e-12,
    )


def test_cylinder_covariance_sum_equals_per_pair_transport():
    rng = np.random.default_rng(1)
    m = GeneralizedCylinder()
    points, mu = m.random_points(rng, 30), m.random_points(rng, 6)
    covs = _tangent_covs(m, rng, points)
    w = _signed_weights(rng, 6, 30)
    assert_allclose(
        m.weighted_transported_covariance(mu, points, covs, w),
        Manifold.weighted_transported_covariance(m, mu, points, covs, w),
        atol=1e-12,
    )


def test_quaternion_start_is_sign_free_and_exact_for_one_point():
    rng = np.random.default_rng(2)
    m = UnitQuaternions()
    points = m.random_points(rng, 25)
    w = _signed_weights(rng, 5, 25)
    flips = np.where(rng.random(25) < 0.5, -1.0, 1.0)[:, None]
    start = m.initial_means(points, w)
    assert_allclose(np.linalg.norm(start, axis=1), 1.0)
    assert np.all(start[:, 0] >= 0)  # canonical representative
    assert_allclose(m.initial_means(points * flips, w), start, atol=1e-12)
    one = np.zeros((1, 25))
    one[0, 3] = 1.0
    assert m.dist(m.initial_means(points, one)[0], points[3]) < 1e-7


def test_quaternion_start_reaches_the_same_frechet_means():
    rng = np.random.default_rng(3)
    m = UnitQuaternions()
    centre = m.random_points(rng, 1)
    spread = m.from_intrinsic(np.repeat(centre, 60, 0), 0.4 * rng.normal(size=(60, 3)))
    points = m.exp(np.repeat(centre, 60, 0), spread)
    points *= np.where(rng.random(60) < 0.5, -1.0, 1.0)[:, None]  # arbitrary signs
    w = _signed_weights(rng, 8, 60)
    ours = weighted_frechet_mean(m, points, w)
    # the previous start: the heaviest point's hemisphere, projected extrinsic mean
    other = weighted_frechet_mean(m, points, w, init=Sphere.initial_means(m, points, w))
    assert ours.converged.all() and other.converged.all()
    assert np.max(m.dist(ours.means, other.means)) < 1e-9
