"""Kernel-ridge weight solvers: adaptive Nystrom inducing sets, the "auto" choice and the
blocked signed weight sums (budget: < 4 s)."""

import warnings

import numpy as np
import pytest
from numpy.testing import assert_allclose

from spil.imitation.kernels import GaussianKernel
from spil.imitation.solvers import (
    ExactKernelWeights,
    NystromKernelWeights,
    expected_inducing,
    make_kernel_weights,
)

# A 110-s recording sampled at 10 Hz: at kappa = 6 the Gaussian kernel has numerical rank
# ~940 on it, so 1024 inducing inputs do not resolve it (rank > 0.8 * 1024).
LONG_T = np.linspace(0.0, 110.0, 1100)


def _long_targets(t):
    return np.c_[10.0 * np.sin(0.37 * t) + 0.1 * t, 5.0 * np.cos(0.21 * t), np.ones_like(t)]


@pytest.fixture(scope="module")
def long_nystrom():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # resolved: no warning
        return NystromKernelWeights(6.0, 1e-8).fit(LONG_T)


def test_nystrom_inducing_set_grows_until_it_resolves_a_long_recording(long_nystrom):
    solver = long_nystrom
    assert solver.inducing_.shape[0] > 1024
    assert solver.saturated_
    f = _long_targets(LONG_T)
    q = np.linspace(-1.0, 111.0, 301)
    exact = ExactKernelWeights(6.0, 1e-8).fit(LONG_T).apply(q, f)
    assert_allclose(solver.apply(q, f), exact, rtol=0, atol=1e-8 * np.abs(f).max())


def test_nystrom_warns_when_the_memory_budget_stops_an_unresolved_inducing_set():
    solver = NystromKernelWeights(6.0, 1e-8, memory_budget=1e6)
    assert solver.max_inducing(LONG_T.size) == 1024  # never below 1024
    with pytest.warns(UserWarning, match=r"n_inducing=1024 .*memory_budget"):
        solver.fit(LONG_T)
    assert not solver.saturated_
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an explicit n_inducing is the caller's choice
        NystromKernelWeights(6.0, 1e-8, n_inducing=200).fit(LONG_T)
    with pytest.raises(ValueError, match="memory_budget"):
        NystromKernelWeights(memory_budget=0).fit(LONG_T[:10])  # validated in fit


def test_max_inducing_follows_the_memory_budget():
    n, m = 100_000, 2000
    solver = NystromKernelWeights(memory_budget=8.0 * (n * m + 3 * m * m))
    assert solver.max_inducing(n) == m
    assert solver.max_inducing(500) == 500
    assert NystromKernelWeights(memory_budget=1.0).max_inducing(n) == 1024


def test_auto_solver_is_exact_where_nystrom_would_need_most_points():
    assert expected_inducing(LONG_T, 6.0) > LONG_T.size / 4
    short = np.linspace(0.0, 5.0, 1100)
    args = (LONG_T.size, GaussianKernel(6.0), 1e-6)
    assert isinstance(make_kernel_weights("auto", *args, inputs=LONG_T), ExactKernelWeights)
    assert isinstance(make_kernel_weights("auto", *args, inputs=short), NystromKernelWeights)
    assert isinstance(make_kernel_weights("auto", *args), NystromKernelWeights)
    assert isinstance(make_kernel_weights("nystrom", *args, inputs=LONG_T), NystromKernelWeights)
    # separated clusters: only the covered length counts
    clusters = np.r_[np.linspace(0, 2, 600), np.linspace(500, 502, 600)]
    assert expected_inducing(clusters, 6.0) < 60
    assert expected_inducing(np.zeros((5, 2)), 6.0) is None


def _signed_reference(alpha, f):
    pos = np.maximum(alpha, 0.0)
    neg = pos - alpha
    return pos.sum(1), neg.sum(1), pos @ f, neg @ f


def _solvers():
    rng = np.random.default_rng(0)
    x = np.sort(rng.uniform(0.0, 3.0, 150))
    w = rng.uniform(0.5, 2.0, x.size)
    exact = ExactKernelWeights(6.0, 1e-6).fit(x)
    # rows with regularisers 0 (hard) and 1e-7, i.e. weights inf and c / 1e-7
    via = exact.extended([[1.234], [2.5]], [np.inf, exact.reg_scale_ * exact.reg / 1e-7])
    return x, {
        "exact": exact,
        "nystrom": NystromKernelWeights(6.0, 1e-6).fit(x),
        "nystrom_weighted": NystromKernelWeights(6.0, 1e-6).fit(x, sample_weight=w),
        "via": via,
    }


@pytest.mark.parametrize("max_elements", [1, 37, 10**7])
def test_signed_sums_equal_the_explicit_weight_matrix(max_elements):
    x, solvers = _solvers()
    q = np.r_[np.linspace(-2.0, 5.0, 23), x[::40]]
    for name, solver in solvers.items():
        f = np.random.default_rng(1).normal(size=(solver.n_points_, 4))
        expected = _signed_reference(solver.weights(q, rescaled=True), f)
        got = solver.signed_sums(q, f, max_elements=max_elements)
        for a, b in zip(got, expected):
            assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max(), err_msg=name)


def test_exact_nearest_distance_from_the_kernel_log_scale():
    x, solvers = _solvers()
    q = np.r_[np.linspace(-2.0, 5.0, 23), 1.234]
    for name in ("exact", "via"):
        solver = solvers[name]
        _, log_scale = solver.evaluate(q, np.zeros((solver.n_points_, 1)), rescaled=True)
        searched = solver.nearest_sq_distance(q)
        assert_allclose(solver.nearest_sq_distance(q, log_scale), searched, rtol=1e-14)
    assert solvers["via"].nearest_sq_distance([1.234])[0] == 0.0  # via inputs are inputs


@pytest.mark.parametrize("solver", [ExactKernelWeights, NystromKernelWeights])
def test_solvers_refuse_a_missing_kernel(solver):
    with pytest.raises(TypeError, match="kernel must be"):
        solver(None).fit(np.linspace(0.0, 1.0, 10))
