"""One via-point type for every model: ViaPoint objects and the array convenience form give
the same adaptation in ProMP, KMP, the manifold estimator and the env priors; the solvers'
``extended`` updates leave the fitted solver untouched. Budget: < 3 s."""

import subprocess
import sys

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from spil.envs.core.priors import ViaPointSpec, parse_via_points
from spil.imitation import ViaPoint
from spil.imitation.baselines import KMP, ProMP
from spil.imitation.estimator import StructuredPredictionEstimator
from spil.imitation.manifolds import Sphere
from spil.imitation.manifolds.estimator import ManifoldStructuredPredictionEstimator
from spil.imitation.manifolds.reference import ManifoldReference
from spil.imitation.reference import ReferenceTrajectory
from spil.imitation.solvers import ExactKernelWeights, NystromKernelWeights
from spil.imitation.via_points import parse_via_points as parse_model_via_points


def _reference(n=60, velocity=False):
    t = np.linspace(0.0, 1.0, n)
    mu = np.stack([np.sin(3 * t), np.cos(2 * t)], axis=1)
    if velocity:
        mu = np.hstack([mu, np.gradient(mu, t, axis=0)])
    d = mu.shape[1]
    cov = (0.05 + 0.01 * t)[:, None, None] * np.eye(d)
    return ReferenceTrajectory(t, mu, cov)


def _demos(rng, n_demos=6, n=50):
    t = np.linspace(0.0, 1.0, n)
    return [
        (t, np.stack([np.sin(3 * t) + 0.1 * rng.normal(), np.cos(2 * t) + 0.1 * rng.normal()], 1))
        for _ in range(n_demos)
    ]


@pytest.fixture(scope="module")
def models():
    rng = np.random.default_rng(0)
    return {
        "promp": ProMP(n_basis=8).fit(_demos(rng)),
        "kmp": KMP(velocity=True).fit(_reference(velocity=True)),
    }


@pytest.mark.parametrize("name", ["promp", "kmp"])
def test_baselines_give_the_same_adaptation_for_objects_and_arrays(models, name):
    model = models[name]
    pos, vel = np.array([0.3, -0.2]), np.array([1.0, 0.5])
    cov = np.array([[2e-4, 5e-5], [5e-5, 1e-4]])
    arrays = model.with_via_points(
        [0.3, 0.7],
        positions=[pos, [np.nan, np.nan]],
        velocities=[[np.nan, np.nan], vel],
        position_covariances=cov,
        velocity_covariances=cov,
    )
    objects = model.with_via_points(
        [
            ViaPoint(0.3, position=pos, covariance=cov),
            ViaPoint(0.7, velocity=vel, velocity_covariance=cov),
        ]
    )
    q = np.linspace(0.0, 1.0, 7)
    for a, b in zip(arrays.predict(q), objects.predict(q)):
        assert_array_equal(a, b)
    # a mixture of given and default covariances is only possible with objects: the
    # via-point without one gets the model's default, as in an all-default call
    mixed = model.with_via_points(
        [ViaPoint(0.3, position=pos), ViaPoint(0.7, velocity=vel, velocity_covariance=cov)]
    )
    default = model.with_via_points([0.3], positions=[pos])
    assert np.abs(mixed.predict([0.3])[0][0, :2] - pos).max() < 1e-3
    assert np.abs(default.predict([0.3])[0][0, :2] - pos).max() < 1e-3


@pytest.mark.parametrize("name", ["promp", "kmp"])
def test_baselines_refuse_a_weight_and_mixed_forms(models, name):
    model = models[name]
    with pytest.raises(ValueError, match="weight must be inf"):
        model.with_via_points(ViaPoint(0.3, position=[0.0, 0.0], weight=10.0))
    with pytest.raises(TypeError, match="not both"):
        model.with_via_points(ViaPoint(0.3, position=[0.0, 0.0]), positions=[[0.0, 0.0]])
    with pytest.raises(ValueError, match="dimension D = 2"):
        model.with_via_points(ViaPoint(0.3, position=[0.0, 0.0, 0.0]))


def test_via_point_validation():
    with pytest.raises(ValueError, match="position, a velocity or both"):
        ViaPoint(0.1)
    with pytest.raises(ValueError, match="velocity_covariance is given but"):
        ViaPoint(0.1, position=[1.0], velocity_covariance=[[1.0]])
    with pytest.raises(ValueError, match="symmetric positive definite"):
        ViaPoint(0.1, position=[1.0, 2.0], covariance=-np.eye(2))
    with pytest.raises(ValueError, match="weight"):
        ViaPoint(0.1, position=[1.0], weight=0.0)
    with pytest.raises(ValueError, match="one-dimensional input"):
        _ = ViaPoint([0.1, 0.2], position=[1.0]).time
    vps = parse_model_via_points(
        [0.1, 0.2], [[1.0, 2.0], [np.nan, np.nan]], [[np.nan, np.nan], [0.5, 0.5]], output_dim=2
    )
    assert vps[0].velocity is None and vps[1].position is None
    assert_array_equal(vps[1].velocity, [0.5, 0.5])
    with pytest.raises(ValueError, match=r"points must have shape \(J, A\) = \(2, 3\)"):
        parse_model_via_points([0.1, 0.2], [[1.0, 0, 0]], output_dim=3, names=("x", "points"))


def test_manifold_estimator_takes_via_point_objects():
    sphere = Sphere(2)
    t = np.linspace(0.0, 1.0, 80)
    ang = np.pi * t
    pts = np.stack([np.cos(ang), np.sin(ang), np.zeros_like(t)], axis=1)
    cov = sphere.covariance_from_intrinsic(pts, np.broadcast_to(1e-2 * np.eye(2), (80, 2, 2)))
    est = ManifoldStructuredPredictionEstimator(sphere, kappa=50.0, reg=1e-6)
    est.fit(ManifoldReference(sphere, t, pts, cov))
    via = sphere.project(np.array([[0.0, 0.9, 0.3]]))
    arrays = est.with_via_points([0.5], via, weight=1e6)
    objects = est.with_via_points(ViaPoint(0.5, position=via[0]), weight=1e6)  # hard -> weight
    given = est.with_via_points(ViaPoint(0.5, position=via[0], weight=1e6))
    q = np.linspace(0.0, 1.0, 5)
    for other in (objects, given):
        assert_array_equal(arrays.predict(q)[0], other.predict(q)[0])
    assert np.linalg.norm(arrays.predict([0.5])[0][0] - via[0]) < 1e-3
    with pytest.raises(ValueError, match="positions only"):
        est.with_via_points(ViaPoint(0.5, position=via[0], velocity=[0.0, 0.0, 1.0]))


def test_env_priors_read_the_same_via_point_type():
    assert ViaPointSpec is ViaPoint
    p = np.array([0.5, 0.0, 0.2])
    (vp,) = parse_via_points(ViaPoint(1.0, position=p), 4.0)
    assert isinstance(vp, ViaPoint) and vp.time == 1.0
    (vp,) = parse_via_points((1.0, p), 4.0)
    assert isinstance(vp, ViaPoint) and vp.time == 1.0 and vp.velocity is None
    with pytest.raises(ValueError, match="via_weight"):
        parse_via_points(ViaPoint(1.0, position=p, weight=3.0), 4.0)
    with pytest.raises(ValueError, match="needs a position"):
        parse_via_points(ViaPoint(1.0, velocity=p), 4.0)


@pytest.mark.parametrize("kind", ["exact", "nystrom"])
def test_extended_leaves_the_fitted_solver_untouched(kind):
    x = np.linspace(0.0, 3.0, 120)
    solver = (ExactKernelWeights if kind == "exact" else NystromKernelWeights)(6.0, 1e-6).fit(x)
    before = {k: np.copy(v) for k, v in vars(solver).items() if isinstance(v, np.ndarray)}
    q = np.linspace(0.0, 3.0, 9)
    w0 = solver.weights(q)
    grown = solver.extended([[1.3], [2.2]], [np.inf, 50.0])
    again = grown.extended([[0.4]], 1e3)
    for k, v in before.items():
        assert_array_equal(getattr(solver, k), v)
    assert_array_equal(solver.weights(q), w0)
    assert type(grown) is not type(solver) or kind == "nystrom"
    assert grown.weights(q).shape == (9, 122) and again.weights(q).shape == (9, 123)
    # the same rows added at once or one after the other give the same system (Nystrom: up
    # to the conditioning of its 1e8 N' hard rows)
    at_once = solver.extended([[1.3], [2.2], [0.4]], [np.inf, 50.0, 1e3])
    assert_allclose(again.weights(q), at_once.weights(q), atol=1e-9 if kind == "exact" else 1e-6)
    with pytest.raises(ValueError, match="weights must be > 0"):
        solver.extended([[1.0]], [0.0])
    with pytest.raises(ValueError, match=r"weights must have shape \(J,\) = \(2,\)"):
        solver.extended([[1.0], [2.0]], [1.0, 2.0, 3.0])


def test_reference_with_points_checks_only_the_new_rows():
    ref = _reference(20)
    out = ref.with_points([1.5], [[0.1, 0.2]], [0.3 * np.eye(2)])
    full = ReferenceTrajectory(
        np.r_[ref.inputs[:, 0], 1.5],
        np.vstack([ref.means, [[0.1, 0.2]]]),
        np.concatenate([ref.covariances, [0.3 * np.eye(2)]]),
    )
    for name in ("inputs", "means", "covariances"):
        assert_array_equal(getattr(out, name), getattr(full, name))
        assert not getattr(out, name).flags.writeable
    assert ref.n_points == 20 and out.n_points == 21
    with pytest.raises(ValueError, match="positive definite"):
        ref.with_points([1.5], [[0.1, 0.2]], [-np.eye(2)])
    with pytest.raises(ValueError, match="dimensions"):
        ref.with_points([1.5], [[0.1, 0.2, 0.3]], [np.eye(3)])


def test_adapted_estimator_is_a_new_object_with_the_same_hyperparameters():
    est = StructuredPredictionEstimator(kappa=50.0, reg=1e-5).fit(_reference())
    adapted = est.with_via_points(ViaPoint(0.5, position=[0.0, 0.0]))
    assert adapted is not est and adapted.get_params() == est.get_params()
    assert est.via_points_ == () and len(adapted.via_points_) == 1
    assert est.reference_.n_points == 60 and adapted.reference_.n_points == 61


def test_estimator_module_does_not_import_adaptation():
    code = (
        "import sys, spil.imitation.estimator\n"
        "assert not any(m.startswith('spil.imitation.adaptation') for m in sys.modules)\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
