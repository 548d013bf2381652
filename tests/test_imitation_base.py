"""The estimator base: parameters from the signature, repr, NotFittedError, validation in fit.
Budget: < 1 s."""

import inspect

import numpy as np
import pytest

from spil.imitation import NotFittedError
from spil.imitation.adaptation import KinematicEstimator, ProbabilisticThinPlateSpline
from spil.imitation.base import BaseEstimator, check_is_fitted
from spil.imitation.baselines import KMP, LPVDS, ProMP
from spil.imitation.estimator import StructuredPredictionEstimator
from spil.imitation.gmm import GaussianMixture
from spil.imitation.gmm import NotFittedError as GmmNotFittedError
from spil.imitation.kernels import GaussianKernel
from spil.imitation.manifolds import Sphere
from spil.imitation.manifolds.estimator import ManifoldStructuredPredictionEstimator
from spil.imitation.reference import ReferenceTrajectory
from spil.imitation.solvers import ExactKernelWeights, NystromKernelWeights

ESTIMATORS = {
    "sp": lambda: StructuredPredictionEstimator(kappa=3.0, mode="rkl"),
    "kinematic": lambda: KinematicEstimator(reg=1e-8),
    "kmp": lambda: KMP(lambda1=2.0),
    "promp": lambda: ProMP(n_basis=12),
    "lpvds": lambda: LPVDS(n_components=3, attractor=np.zeros(2)),
    "gmm": lambda: GaussianMixture(3, random_state=1),
    "manifold": lambda: ManifoldStructuredPredictionEstimator(Sphere(2), kappa=50.0),
    "tps": lambda: ProbabilisticThinPlateSpline(smoothing=0.1),
    "exact": lambda: ExactKernelWeights(GaussianKernel(2.0)),
    "nystrom": lambda: NystromKernelWeights(2.0, n_inducing=10),
}
# an unfitted call per estimator
UNFITTED = {
    "sp": lambda e: e.predict([0.1]),
    "kinematic": lambda e: e.predict([0.1]),
    "kmp": lambda e: e.predict([0.1]),
    "promp": lambda e: e.predict([0.1]),
    "lpvds": lambda e: e.predict([0.1]),
    "gmm": lambda e: e.score_samples(np.zeros((2, 2))),
    "manifold": lambda e: e.predict([0.1]),
    "tps": lambda e: e.transform(np.zeros((1, 2))),
    "exact": lambda e: e.weights([0.1]),
    "nystrom": lambda e: e.weights([0.1]),
}


@pytest.mark.parametrize("name", sorted(ESTIMATORS))
def test_parameters_come_from_the_signature(name):
    est = ESTIMATORS[name]()
    assert isinstance(est, BaseEstimator)
    params = est.get_params()
    signature = [p for p in inspect.signature(type(est).__init__).parameters if p != "self"]
    assert list(params) == signature
    clone = type(est)(**params)
    assert clone is not est and clone.get_params().keys() == params.keys()
    assert repr(clone) == repr(est)
    # set_params replaces by name and returns the estimator; unknown names are refused
    first = signature[-1]
    assert est.set_params(**{first: params[first]}) is est
    with pytest.raises(ValueError, match="invalid parameter 'no_such'"):
        est.set_params(no_such=1)


def test_repr_shows_the_parameters_that_differ_from_the_defaults():
    assert repr(StructuredPredictionEstimator()) == "StructuredPredictionEstimator()"
    est = StructuredPredictionEstimator(kernel=GaussianKernel(3.0), mode="rkl")
    assert (
        repr(est) == "StructuredPredictionEstimator(kernel=GaussianKernel(kappa=3.0), mode='rkl')"
    )
    assert repr(est.set_params(reg=1e-3)) == (
        "StructuredPredictionEstimator(kernel=GaussianKernel(kappa=3.0), reg=0.001, mode='rkl')"
    )


@pytest.mark.parametrize("name", sorted(ESTIMATORS))
def test_unfitted_use_raises_one_error_catchable_as_the_old_ones(name):
    est = ESTIMATORS[name]()
    with pytest.raises(NotFittedError, match="not fitted") as info:
        UNFITTED[name](est)
    # the estimators raised RuntimeError (LPVDS: ValueError) before; scikit-learn's is
    # both a ValueError and an AttributeError
    assert isinstance(info.value, RuntimeError | ValueError | AttributeError)
    assert all(isinstance(info.value, t) for t in (RuntimeError, ValueError, AttributeError))


def test_one_not_fitted_error_class():
    assert GmmNotFittedError is NotFittedError

    class Thing:
        pass

    thing = Thing()
    with pytest.raises(NotFittedError, match="Thing is not fitted"):
        check_is_fitted(thing)
    thing.coef_ = 1.0
    check_is_fitted(thing)
    with pytest.raises(NotFittedError):
        check_is_fitted(thing, "means_")


DEMOS = [(np.arange(3.0), np.ones((3, 1)))] * 2


def _reference():
    t = np.linspace(0.0, 1.0, 30)
    return ReferenceTrajectory(t, np.c_[t, t**2], np.tile(np.eye(2), (30, 1, 1)))


@pytest.mark.parametrize(
    "make, fit, match",
    [
        (lambda: StructuredPredictionEstimator(kappa=-1.0), lambda e: e.fit(_reference()), "kappa"),
        (lambda: KinematicEstimator(reg=0.0), lambda e: e.fit(_reference()), "reg"),
        (
            lambda: ProMP(ridge=-1.0),
            lambda e: e.fit([(np.arange(3.0), np.ones((3, 1)))] * 2),
            "ridge",
        ),
        (lambda: KMP(lambda2=0.0), lambda e: e.fit(_reference()), "lambda2"),
        (lambda: NystromKernelWeights(rank_tol=0.0), lambda e: e.fit(np.arange(5.0)), "rank_tol"),
        (
            lambda: ManifoldStructuredPredictionEstimator(Sphere(2), tol=-1.0),
            lambda e: e.fit(None),
            "tol",
        ),
    ],
)
def test_hyperparameters_are_validated_in_fit(make, fit, match):
    est = make()  # constructing stores, never raises
    with pytest.raises(ValueError, match=match):
        fit(est)


def test_dmp_parameters_are_hyperparameters_and_weights_are_get_weights():
    from spil.imitation.dmp import CDMP, DMP

    t = np.linspace(0.0, 1.0, 60)
    y = np.c_[0.3 * np.sin(np.pi * t), t]
    dmp = DMP(n_basis=8, alpha=20.0).fit(t, y)
    assert dmp.get_params()["n_basis"] == 8 and "weights_" not in dmp.get_params()
    assert repr(dmp) == "DMP(n_basis=8, alpha=20.0)"
    w = dmp.get_weights()
    assert w.shape == (dmp.n_weights,) == (16,)
    other = dmp.with_weights(w + 1.0)
    other.set_weights(w + 2.0)  # in place, on the new primitive only
    np.testing.assert_array_equal(dmp.get_weights(), w)
    np.testing.assert_array_equal(other.get_weights(), w + 2.0)
    assert dmp.set_weights(w + 3.0) is dmp
    np.testing.assert_array_equal(dmp.weights_, (w + 3.0).reshape(2, 8))
    with pytest.raises(ValueError, match=r"weights must have shape \(16,\)"):
        dmp.set_weights(np.zeros(3))
    # CDMP: its own parameters, the DMP's forwarded ones, never the fixed output map
    q_lim = np.array([1.0, 2.0])
    cdmp = CDMP(-q_lim, q_lim, n_basis=8)
    params = cdmp.get_params()
    assert list(params)[:3] == ["q_min", "q_max", "margin"] and params["n_basis"] == 8
    assert "output_map" not in params
    a = cdmp.fit(t, y).rollout().position
    b = CDMP(**params).fit(t, y).rollout().position
    np.testing.assert_array_equal(a, b)
    with pytest.raises(NotFittedError):
        DMP().get_weights()
