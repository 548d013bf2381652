"""One validator for every public argument: strings, complex numbers and booleans where a number
is expected are TypeErrors naming the argument; counts are integers."""

import warnings

import numpy as np
import pytest

from spil._util.checks import as_float_array, check_int, check_real, check_size
from spil.imitation.adaptation import ViaPoint
from spil.imitation.adaptation.phase import LinearPhase
from spil.imitation.estimator import StructuredPredictionEstimator as SP
from spil.imitation.reference import ReferenceTrajectory

NOT_REAL = ["2", b"2", True, np.bool_(False), 1 + 2j, np.complex128(1.0), None, [1.0]]


@pytest.mark.parametrize("value", NOT_REAL)
def test_scalars_refuse_strings_complex_bools(value):
    with pytest.raises(TypeError, match="rate"):
        LinearPhase(value)
    with pytest.raises(TypeError, match="weight"):
        ViaPoint(0.5, position=[0.0, 0.0], weight=value)
    with pytest.raises(TypeError, match="kappa"):
        SP(kappa=value).fit(_ref())
    with pytest.raises(TypeError, match="max_cancellation"):
        SP(max_cancellation=value).fit(_ref())


@pytest.mark.parametrize("value", [np.array([1.0 + 1e-3j, 2.0]), ["1.0", "2.0"], [True, False]])
def test_arrays_refuse_complex_strings_bools_without_a_warning(value):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(TypeError, match="inputs"):
            as_float_array(value, "inputs")
        with pytest.raises(TypeError, match="input"):
            ViaPoint(value[0] if len(value) else value, position=[0.0, 0.0])


@pytest.mark.parametrize("step", [0, -2, 2.5, 2.0, "2", True])
def test_counts_are_integers(step):
    ref = _ref()
    with pytest.raises((TypeError, ValueError), match="step"):
        ref.subsample(step)
    from spil.imitation.manifolds import Sphere, learn_manifold_prior

    with pytest.raises((TypeError, ValueError), match="n_reference"):
        phases = np.linspace(0, 1, 30)
        pts = np.c_[np.cos(phases), np.sin(phases), 0 * phases]
        learn_manifold_prior(Sphere(2), phases, pts, n_components=2, n_reference=step)


def test_scalar_validators_bounds_and_messages():
    assert check_real(np.float32(2.5), "x") == 2.5
    assert check_real(np.inf, "w", allow_inf=True) == np.inf
    with pytest.raises(ValueError, match="x must be finite"):
        check_real(np.nan, "x", allow_inf=True)
    with pytest.raises(ValueError, match="> 0"):
        check_real(0.0, "x", minimum=0.0, strict=True)
    assert check_int(np.int64(3), "n") == 3
    with pytest.raises(ValueError, match="<= 4"):
        check_int(5, "n", maximum=4)
    with pytest.raises(ValueError, match="GiB"):
        check_size(8.0 * 10**12, "an array of 10**12 floats")


def _ref():
    t = np.linspace(0.0, 1.0, 20)
    return ReferenceTrajectory(t, np.c_[t, t**2], np.tile(np.eye(2), (20, 1, 1)))


def test_sizes_beyond_the_limit_are_refused_with_the_estimate():
    from spil.imitation import GaussianMixture, fit_reference, load_lasa

    with pytest.raises(ValueError, match=r"n_points=1000000000 would need about \d+ GiB"):
        load_lasa("NShape", n_points=10**9)
    demos = load_lasa("NShape", n_points=50)
    with pytest.raises(ValueError, match="GiB"):
        fit_reference(demos, n_components=2, n_points=10**10)
    gmm = GaussianMixture(2).fit(np.random.default_rng(0).normal(size=(50, 2)))
    with pytest.raises(ValueError, match="n_samples=10000000000"):
        gmm.sample(10**10)


def test_overflow_is_refused_or_computed_right():
    from spil.imitation import GaussianMixture, fit_reference, load_lasa, metrics
    from spil.imitation.adaptation import KinematicEstimator
    from spil.imitation.baselines.promp import ProMP

    x = np.random.default_rng(0).normal(size=(60, 2))
    with pytest.raises(ValueError, match="X .centred. has a value of magnitude"):
        GaussianMixture(3).fit(x * 1e300)
    demos = load_lasa("NShape", n_points=40)
    ref = fit_reference(demos, n_components=3, n_points=60).in_seconds()
    with pytest.raises(ValueError, match="inputs has a value of magnitude"):
        KinematicEstimator().fit(ref).predict_derivative([1e200], 1)
    with pytest.raises(ValueError, match="t has a value of magnitude"):
        ProMP().fit(demos).predict([1e200])
    # far but representable: finite, features saturate on the last basis function
    m, c = ProMP().fit(demos).predict([1e140])
    assert np.isfinite(m).all() and np.isfinite(c).all()
    # metrics: scaled sums, exact closed forms at 1e300 and across 600 decades
    assert metrics.mean_error(x * 1e300, -x * 1e300) == pytest.approx(
        2e300 * np.sqrt(np.sum(x**2)), rel=1e-12
    )
    eye = np.tile(np.eye(2), (5, 1, 1))
    assert metrics.covariance_error(eye * 1e300, eye * 1e-300) == pytest.approx(
        np.sqrt(10) * 600 * np.log(10), rel=1e-12
    )
    with pytest.raises(FloatingPointError, match="C_m"):
        metrics.mean_error(x * 1e307, -x * 1e307)
