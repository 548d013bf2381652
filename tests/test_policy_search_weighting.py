"""Cost-to-weight maps: Eq. (10.16) computed safely, range normalisation, NaN/equal costs."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spil.policy_search.weighting import (
    ExponentialWeighting,
    RangeNormalizedWeighting,
    RankWeighting,
    TargetESSWeighting,
    effective_sample_size,
    make_weighting,
)


def test_exponential_matches_literal_formula_where_it_is_representable():
    costs = np.array([1.0, 1.3, 0.7, 2.0, 1.1])
    lam = 0.3
    literal = np.exp(-costs / lam) / np.sum(np.exp(-costs / lam))
    np.testing.assert_allclose(ExponentialWeighting(lam).weights(costs), literal, rtol=1e-12)


def test_exponential_does_not_underflow_for_costs_in_the_hundreds():
    costs = np.array([412.0, 400.0, 401.5, 430.0, 400.2])
    with np.errstate(all="ignore"):
        literal = np.exp(-costs / 0.3) / np.sum(np.exp(-costs / 0.3))
    assert np.all(np.isnan(literal))  # the trap the shift avoids
    w = ExponentialWeighting(0.3).weights(costs)
    assert np.all(np.isfinite(w)) and w.sum() == pytest.approx(1.0)
    # Shift invariance: the same weights as the costs minus 400.
    np.testing.assert_allclose(w, ExponentialWeighting(0.3).weights(costs - 400.0), rtol=1e-12)
    assert np.argmax(w) == 1


def test_equal_costs_give_uniform_weights():
    for weighting in (ExponentialWeighting(0.3), RangeNormalizedWeighting(10)):
        np.testing.assert_array_equal(weighting.weights(np.full(5, 123.0)), np.full(5, 0.2))


def test_nan_and_inf_costs_get_zero_weight_and_the_rest_is_unchanged():
    costs = np.array([3.0, np.nan, 1.0, np.inf, 2.0])
    for weighting in (ExponentialWeighting(0.5), RangeNormalizedWeighting(10)):
        w = weighting.weights(costs)
        assert w[1] == 0.0 and w[3] == 0.0
        np.testing.assert_allclose(w[[0, 2, 4]], weighting.weights(costs[[0, 2, 4]]))


def test_all_failed_or_minus_inf_is_an_error():
    with pytest.raises(ValueError, match="no rollout succeeded"):
        ExponentialWeighting().weights([np.nan, np.inf])
    with pytest.raises(ValueError, match="-inf"):
        RangeNormalizedWeighting().weights([1.0, -np.inf])


def test_range_normalised_is_affine_invariant_and_best_to_worst_ratio_is_e_to_h():
    rng = np.random.default_rng(0)
    costs = rng.uniform(0, 5, 8)
    weighting = RangeNormalizedWeighting(eliteness=10)
    w = weighting.weights(costs)
    np.testing.assert_allclose(w, weighting.weights(1e3 * costs + 7e4), rtol=1e-10)
    assert w.max() / w.min() == pytest.approx(np.exp(10.0))


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=1, max_size=12),
    st.floats(1e-3, 1e3),
)
def test_weights_are_a_distribution_ordered_like_the_costs(costs, param):
    costs = np.asarray(costs)
    for weighting in (ExponentialWeighting(param), RangeNormalizedWeighting(param)):
        w = weighting.weights(costs)
        assert np.all(w >= 0) and w.sum() == pytest.approx(1.0)
        order = np.argsort(costs, kind="stable")
        assert np.all(np.diff(w[order]) <= 1e-15)  # lower cost, no smaller weight


def test_effective_sample_size_extremes():
    assert effective_sample_size(np.full(5, 0.2)) == pytest.approx(5.0)
    assert effective_sample_size(np.array([1.0, 0, 0, 0])) == pytest.approx(1.0)
    with pytest.raises(ValueError):
        effective_sample_size(np.array([0.5, -0.5]))


def test_bad_inputs_and_factory():
    with pytest.raises(ValueError, match="temperature"):
        ExponentialWeighting(0.0)
    with pytest.raises(ValueError, match="eliteness"):
        RangeNormalizedWeighting(-1)
    with pytest.raises(ValueError, match=r"shape \(L,\)"):
        ExponentialWeighting().weights(np.ones((2, 2)))
    with pytest.raises(TypeError):
        ExponentialWeighting().weights("abc")
    assert isinstance(make_weighting({"kind": "range", "eliteness": 5}), RangeNormalizedWeighting)
    with pytest.raises(ValueError, match="kind"):
        make_weighting("softmax")
    with pytest.raises(TypeError, match="bad options"):
        make_weighting({"kind": "range", "temperature": 1.0})


@pytest.mark.parametrize(
    "weighting",
    [RangeNormalizedWeighting(), TargetESSWeighting(), ExponentialWeighting(), RankWeighting()],
    ids=lambda w: w.kind,
)
def test_costs_at_the_float_limits_give_finite_weights(weighting):
    """The spread 1.7e308 - (-1.7e308) overflows; the range weights used to be NaN."""
    costs = np.array([1.7e308, -1.7e308, 0.0, np.inf, np.nan])
    w = weighting.weights(costs)
    assert np.all(np.isfinite(w)) and w.sum() == pytest.approx(1.0) and np.all(w >= 0)
    assert w[1] == w.max() and w[3] == w[4] == 0.0
    if weighting.kind != "exponential":  # scale-free: the halved form agrees at any scale
        small = np.array([3.0, -1.0, 0.5])
        np.testing.assert_allclose(weighting.weights(small), weighting.weights(small * 1e300))
