"""imitation.metrics: the mixture Mahalanobis distance (10.5) and the median / IQR summary."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from spil.imitation.metrics import iqr_summary, mahalanobis_to_mixture


def _mixture(rng, n_steps, n_comp, dim, scale=1.0):
    a = rng.standard_normal((n_steps, n_comp, dim, dim))
    covs = scale**2 * (a @ np.swapaxes(a, -1, -2) + 0.5 * np.eye(dim))
    means = scale * rng.standard_normal((n_steps, n_comp, dim))
    weights = rng.dirichlet(np.ones(n_comp), size=n_steps)
    q = scale * rng.standard_normal((n_steps, dim))
    return q, weights, means, covs


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    n_comp=st.integers(1, 3),
    dim=st.integers(1, 4),
    log_scale=st.floats(-6, 6),
)
def test_mixture_distance_matches_a_loop_with_explicit_inverses(seed, n_comp, dim, log_scale):
    rng = np.random.default_rng(seed)
    q, w, means, covs = _mixture(rng, 5, n_comp, dim, scale=10.0**log_scale)
    got = mahalanobis_to_mixture(q, w, means, covs)
    want = [
        sum(
            w[t, k]
            * np.sqrt((q[t] - means[t, k]) @ np.linalg.inv(covs[t, k]) @ (q[t] - means[t, k]))
            for k in range(n_comp)
        )
        for t in range(5)
    ]
    assert_allclose(got, want, rtol=1e-8)
    # a Mahalanobis distance is invariant to a common rescaling of data and covariance
    assert_allclose(mahalanobis_to_mixture(3 * q, w, 3 * means, 9 * covs), got, rtol=1e-10)


def test_mixture_distance_of_the_means_themselves_with_one_hot_weights_is_zero():
    rng = np.random.default_rng(1)
    q, _, means, covs = _mixture(rng, 4, 2, 3)
    w = np.zeros((4, 2))
    w[:, 1] = 1.0
    assert_allclose(mahalanobis_to_mixture(means[:, 1], w, means, covs), 0.0, atol=1e-12)


def test_mixture_distance_bad_inputs_name_the_argument():
    rng = np.random.default_rng(2)
    q, w, means, covs = _mixture(rng, 4, 2, 3)
    with pytest.raises(ValueError, match="weights"):
        mahalanobis_to_mixture(q, w[:3], means, covs)
    with pytest.raises(ValueError, match="means"):
        mahalanobis_to_mixture(q, w, means[:, :, :2], covs)
    with pytest.raises(ValueError, match="covariances"):
        mahalanobis_to_mixture(q, w, means, -covs)
    bad = covs.copy()
    bad[0, 0, 0, 1] += 1.0
    with pytest.raises(ValueError, match="symmetric"):
        mahalanobis_to_mixture(q, w, means, bad)
    with pytest.raises(ValueError, match="q contains NaN"):
        mahalanobis_to_mixture(np.full_like(q, np.nan), w, means, covs)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-1e6, 1e6), min_size=1, max_size=30))
def test_iqr_summary_is_numpys_median_and_quartiles(values):
    got = iqr_summary(values)
    assert got["n"] == len(values)
    assert got["median"] == float(np.median(values))
    assert got["iqr"] == [float(np.percentile(values, 25)), float(np.percentile(values, 75))]
    assert got["iqr"][0] <= got["median"] <= got["iqr"][1]


def test_iqr_summary_closed_form_axis_and_empty():
    # 1..5: quartiles 2 and 4 by linear interpolation, median 3
    assert iqr_summary([5, 1, 4, 2, 3]) == {"median": 3.0, "iqr": [2.0, 4.0], "n": 5}
    per_budget = iqr_summary(np.array([[1.0, 10.0], [2.0, 20.0], [3.0, 30.0]]), axis=0)
    assert per_budget == {"median": [2.0, 20.0], "iqr": [[1.5, 15.0], [2.5, 25.0]], "n": 3}
    assert iqr_summary([]) == {"median": None, "iqr": [None, None], "n": 0}
    with pytest.raises(ValueError, match="values contains NaN"):
        iqr_summary([1.0, np.nan])
