"""The Gaussian kernel as one value: evaluation, the row-rescaled form, the derivative kernels
of Table 7.2, one validation of kappa, one object from the estimator to its solver.
Budget: < 2 s."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose, assert_array_equal

from spil.imitation.adaptation.kinematic import KinematicEstimator
from spil.imitation.derivative_kernels import (
    finite_difference_kernel,
    rbf_derivative_kernel,
)
from spil.imitation.estimator import StructuredPredictionEstimator
from spil.imitation.kernels import DEFAULT_KAPPA, GaussianKernel, as_kernel
from spil.imitation.reference import ReferenceTrajectory
from spil.imitation.via_points import ViaPoint


@settings(max_examples=30, deadline=None)
@given(
    log_kappa=st.floats(-6.0, 6.0),
    shift=st.floats(-1e3, 1e3),
    seed=st.integers(0, 2**16),
)
def test_matrix_and_rescaled_form_match_the_closed_form(log_kappa, shift, seed):
    kernel = GaussianKernel(10.0**log_kappa)
    rng = np.random.default_rng(seed)
    a = rng.uniform(-2.0, 2.0, (7, 2)) + shift
    b = rng.uniform(-2.0, 2.0, (5, 2))
    d2 = ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)
    expected = np.exp(-kernel.kappa * d2)
    assert_allclose(kernel.matrix(a, b), expected, rtol=1e-12, atol=1e-300)
    assert_allclose(kernel(a, b), expected, rtol=1e-12, atol=1e-300)
    k_tilde, log_scale = kernel.rescaled(a, b)
    # never underflows: every row's largest entry is one, whatever the distance
    assert_allclose(k_tilde.max(axis=1), 1.0)
    assert np.isfinite(log_scale).all()
    assert_allclose(log_scale, kernel.kappa * d2.min(axis=1), rtol=1e-12)
    assert_allclose(kernel.sq_distance_from_log_scale(log_scale), d2.min(axis=1), rtol=1e-12)
    ok = log_scale < 700.0  # where the plain kernel is representable
    assert_allclose((k_tilde * np.exp(-log_scale)[:, None])[ok], expected[ok], rtol=1e-10)


def test_derivative_kernels_are_table_7_2():
    kernel = GaussianKernel(30.0)
    t, s = np.linspace(0.0, 1.0, 6), np.linspace(0.1, 0.9, 4)
    for a in range(3):
        for b in range(3):
            assert_array_equal(
                kernel.derivative(t, s, a, b), rbf_derivative_kernel(t, s, 30.0, a, b)
            )
            assert_array_equal(
                kernel.finite_difference(t, s, a, b, 1e-3),
                finite_difference_kernel(t, s, 30.0, a, b, 1e-3),
            )
    # the order-0 derivative kernel is the kernel itself
    assert_allclose(kernel.derivative(t, s), kernel(t, s), rtol=1e-14)
    # d/ds k(t, s) = 2 kappa (t - s) k(t, s)
    r = t[:, None] - s[None, :]
    assert_allclose(kernel.derivative(t, s, 0, 1), 2 * 30.0 * r * kernel(t, s), rtol=1e-12)


@pytest.mark.parametrize(
    "bad, error", [(0.0, ValueError), (-1.0, ValueError), (np.nan, ValueError),
                   (np.inf, ValueError), ("6", TypeError), (True, TypeError)]
)  # fmt: skip
def test_kappa_is_validated_when_the_kernel_is_made(bad, error):
    with pytest.raises(error, match="kappa"):
        GaussianKernel(bad)
    # the estimators validate it in fit, through the same object
    with pytest.raises(error, match="kappa|kernel"):
        StructuredPredictionEstimator(kernel=bad).fit(_reference())


def test_as_kernel_maps_numbers_and_kappa_to_the_same_object():
    assert as_kernel(None) == GaussianKernel(DEFAULT_KAPPA)
    assert as_kernel(3.0) == GaussianKernel(3.0) == as_kernel(None, kappa=3.0)
    kernel = GaussianKernel(2.0)
    assert as_kernel(kernel) is kernel
    with pytest.raises(ValueError, match="not both"):
        as_kernel(kernel, kappa=2.0)
    with pytest.raises(TypeError, match="GaussianKernel or a number"):
        as_kernel("rbf")


def _reference(n=80):
    t = np.linspace(0.0, 3.0, n)
    return ReferenceTrajectory(
        t, np.c_[np.sin(2 * t), np.cos(t)], np.tile(np.diag([0.2, 0.1]), (n, 1, 1))
    )


@pytest.mark.parametrize("make", [StructuredPredictionEstimator, KinematicEstimator])
def test_one_kernel_hyperparameter_reaches_the_solver(make):
    ref = _reference()
    q = np.linspace(-0.5, 3.5, 17)
    kernel = GaussianKernel(4.0)
    with_kernel = make(kernel=kernel).fit(ref)
    with_kappa = make(kappa=4.0).fit(ref)
    positional = make(4.0).fit(ref)
    assert with_kernel.kernel_ is kernel
    for other in (with_kappa, positional):
        for x, y in zip(with_kernel.predict(q), other.predict(q)):
            assert_array_equal(x, y)
    if make is StructuredPredictionEstimator:
        assert with_kernel.weights_solver_.kernel_ is kernel
        adapted = with_kappa.with_via_points(ViaPoint(1.0, position=[0.0, 0.0]))
        assert adapted.kernel_ is adapted.weights_solver_.kernel_ is with_kappa.kernel_
    with pytest.raises(ValueError, match="not both"):
        make(kernel=kernel, kappa=4.0).fit(ref)
