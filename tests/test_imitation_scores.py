"""spil.imitation.scores: held-out NLL, RMSE, arc-length resampling, discrete Frechet."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import multivariate_normal

from spil.imitation.scores import arc_length_resample, discrete_frechet, gaussian_nll, rmse


def _random_spd(rng, n, d):
    a = rng.standard_normal((n, d, d))
    return a @ np.swapaxes(a, 1, 2) + 0.1 * np.eye(d)


@pytest.mark.parametrize("d", [1, 2, 3])
def test_gaussian_nll_is_minus_scipy_logpdf(d):
    rng = np.random.default_rng(d)
    y, mu = rng.standard_normal((25, d)) * 10, rng.standard_normal((25, d)) * 10
    cov = _random_spd(rng, 25, d)
    expected = [-multivariate_normal(mu[i], cov[i]).logpdf(y[i]) for i in range(25)]
    np.testing.assert_allclose(gaussian_nll(y, mu, cov), expected, rtol=1e-12)


def test_gaussian_nll_units_shift_by_log_of_the_scale():
    """Positions in mm instead of m: the NLL grows by D log(1000) per step."""
    rng = np.random.default_rng(0)
    y, mu, cov = rng.standard_normal((10, 2)), rng.standard_normal((10, 2)), _random_spd(rng, 10, 2)
    in_mm = gaussian_nll(1e3 * y, 1e3 * mu, 1e6 * cov)
    np.testing.assert_allclose(in_mm, gaussian_nll(y, mu, cov) + 2 * np.log(1e3), rtol=1e-12)


def test_gaussian_nll_refuses_bad_covariances_and_shapes():
    y = np.zeros((3, 2))
    with pytest.raises(ValueError, match="positive definite"):
        gaussian_nll(y, y, np.zeros((3, 2, 2)))
    with pytest.raises(ValueError, match="means"):
        gaussian_nll(y, np.zeros((4, 2)), np.tile(np.eye(2), (3, 1, 1)))
    with pytest.raises(ValueError, match="covariances"):
        gaussian_nll(y, y, np.tile(np.eye(3), (3, 1, 1)))


def test_rmse_matches_its_definition():
    rng = np.random.default_rng(1)
    a, b = rng.standard_normal((40, 2)), rng.standard_normal((40, 2))
    assert rmse(a, b) == pytest.approx(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))
    assert rmse(a, a) == 0.0


def test_arc_length_resample_spacing_ends_and_timing_invariance():
    s = np.linspace(0, 1, 300) ** 3  # a path traversed with a very uneven speed
    path = np.c_[np.cos(3 * s), np.sin(3 * s)]
    out = arc_length_resample(path, 30)
    steps = np.linalg.norm(np.diff(out, axis=0), axis=1)
    np.testing.assert_allclose(steps, steps.mean(), rtol=5e-3)  # chords of a fine polyline
    np.testing.assert_allclose(out[[0, -1]], path[[0, -1]])
    other = np.c_[np.cos(3 * np.linspace(0, 1, 400)), np.sin(3 * np.linspace(0, 1, 400))]
    np.testing.assert_allclose(out, arc_length_resample(other, 30), atol=2e-3)
    # repeated vertices and a zero-length path
    stalled = np.repeat(path, 3, axis=0)
    np.testing.assert_allclose(arc_length_resample(stalled, 30), out, atol=1e-12)
    np.testing.assert_array_equal(arc_length_resample(np.ones((5, 2)), 4), np.ones((4, 2)))


def _frechet_reference(a, b):
    """The plain O(n m) recursion of Eiter and Mannila."""
    n, m = len(a), len(b)
    d = np.linalg.norm(a[:, None] - b[None], axis=2)
    c = np.zeros((n, m))
    for i in range(n):
        for j in range(m):
            if i == 0 and j == 0:
                prev = 0.0
            elif i == 0:
                prev = c[0, j - 1]
            elif j == 0:
                prev = c[i - 1, 0]
            else:
                prev = min(c[i - 1, j], c[i, j - 1], c[i - 1, j - 1])
            c[i, j] = max(d[i, j], prev)
    return c[-1, -1]


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 9), st.integers(1, 9), st.integers(0, 10_000))
def test_discrete_frechet_matches_the_plain_recursion(n, m, seed):
    rng = np.random.default_rng(seed)
    a, b = rng.standard_normal((n, 2)), rng.standard_normal((m, 2))
    assert discrete_frechet(a, b) == pytest.approx(_frechet_reference(a, b), rel=1e-12)
    assert discrete_frechet(a, b) == pytest.approx(discrete_frechet(b, a), rel=1e-12)


def test_discrete_frechet_known_values():
    line = np.c_[np.linspace(0, 1, 11), np.zeros(11)]
    assert discrete_frechet(line, line) == 0.0
    assert discrete_frechet(line, line + [0.0, 0.5]) == pytest.approx(0.5)
    # the reversed path must couple the start with the end: distance 1
    assert discrete_frechet(line, line[::-1]) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="b"):
        discrete_frechet(line, np.zeros((3, 3)))
