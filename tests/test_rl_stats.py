"""The RL benchmark's statistics (spil.policy_search.rl_stats) against hand-computed values:
the IQM's closed form, the interpolated first crossing, the censoring of steps to 80%, and
95% bootstrap CIs that cover the true value on synthetic data with a known answer.

Budget: a few seconds (small bootstraps).
"""

import numpy as np
import pytest
from scipy.stats import trim_mean

from spil.policy_search import rl_stats
from spil.policy_search.rl_seeds import check_disjoint


def test_iqm_closed_form():
    # n = 4: floor(4 / 4) = 1 dropped at each end -> mean of the middle two
    assert rl_stats.iqm([4.0, 1.0, 3.0, 2.0]) == pytest.approx(2.5)
    # n = 5: one dropped at each end -> (2 + 5 + 7) / 3
    assert rl_stats.iqm([5.0, 1.0, 9.0, 2.0, 7.0]) == pytest.approx(14 / 3)
    # n = 8: two dropped at each end, an outlier has no effect
    assert rl_stats.iqm([0, 10, 1, 2, 3, 4, 1e6, 5]) == pytest.approx(3.5)
    # n = 3: nothing dropped (the IQM of three seeds is their mean)
    assert rl_stats.iqm([0.0, 0.3, 0.9]) == pytest.approx(0.4)
    x = np.random.default_rng(0).random((7, 3))
    assert rl_stats.iqm(x) == pytest.approx(trim_mean(x.ravel(), 0.25))


def test_iqm_interval_contains_the_point_and_is_degenerate_on_constant_scores():
    value, (lo, hi) = rl_stats.iqm_interval(np.full((5, 2), 0.7), reps=200)
    assert value == lo == hi == pytest.approx(0.7)
    x = np.random.default_rng(1).random((10, 3))
    value, (lo, hi) = rl_stats.iqm_interval(x, reps=300)
    assert lo < value < hi


def test_iqm_interval_covers_the_true_iqm_about_95_percent_of_the_time():
    # runs ~ N(0.5, 0.1): the population IQM of a symmetric law is its centre, 0.5
    rng = np.random.default_rng(2)
    covered = []
    for i in range(60):
        x = rng.normal(0.5, 0.1, size=(20, 1))
        _, (lo, hi) = rl_stats.iqm_interval(x, reps=200, seed=i)
        covered.append(lo <= 0.5 <= hi)
    assert 0.8 <= np.mean(covered) <= 1.0  # a 50% interval would cover about half


def test_the_vectorised_bootstrap_is_rliables():
    import warnings

    from rliable import library, metrics

    x = np.random.default_rng(3).random((10, 3))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # arch, about rliable's RandomState
        _, ref = library.get_interval_estimates(
            {"x": x},
            lambda s: np.array([metrics.aggregate_iqm(s)]),
            reps=3000,
            random_state=np.random.RandomState(0),
        )
    _, (lo, hi) = rl_stats.iqm_interval(x, reps=3000)
    # two Monte-Carlo estimates of the same percentiles (CI width about 0.2)
    assert lo == pytest.approx(ref["x"][0, 0], abs=0.02)
    assert hi == pytest.approx(ref["x"][1, 0], abs=0.02)
    prof = rl_stats.performance_profile({"x": x}, taus=[0.25, 0.5, 0.75], reps=2000)
    want = library.score_distributions(x, np.array([0.25, 0.5, 0.75]))
    np.testing.assert_allclose(prof["x"]["profile"], want)


def test_iqm_curve_band_per_point():
    curves = np.stack([np.linspace(0, 1, 4)] * 6)[:, None, :]
    band = rl_stats.iqm_curve(curves, reps=100)
    np.testing.assert_allclose(band["iqm"], np.linspace(0, 1, 4))
    np.testing.assert_allclose(band["lo"], band["hi"])


def test_performance_profile_counts_runs_above_tau():
    scores = {"a": np.array([[0.0, 0.5], [1.0, 0.5]])}
    prof = rl_stats.performance_profile(scores, taus=[0.0, 0.4, 0.5, 1.0], reps=100)
    # fraction of the 4 scores strictly above tau: 3/4, 3/4, 1/4, 0
    np.testing.assert_allclose(prof["a"]["profile"], [0.75, 0.75, 0.25, 0.0])
    assert prof["tau"] == [0.0, 0.4, 0.5, 1.0]


def test_first_crossing_interpolates_and_censors():
    steps = [0, 10, 20]
    assert rl_stats.first_crossing(steps, [0.0, 0.6, 1.0]) == pytest.approx(15.0)
    assert rl_stats.first_crossing(steps, [0.9, 0.0, 0.0]) == 0.0
    assert rl_stats.first_crossing(steps, [0.0, 0.8, 0.0]) == 10.0
    assert np.isinf(rl_stats.first_crossing(steps, [0.0, 0.5, 0.79]))
    batch = rl_stats.first_crossing(steps, [[0.0, 0.6, 1.0], [0.0, 0.0, 0.0]])
    assert batch.shape == (2,) and batch[0] == pytest.approx(15.0) and np.isinf(batch[1])
    with pytest.raises(ValueError, match="increasing"):
        rl_stats.first_crossing([0, 0, 1], [0.0, 0.5, 1.0])


STEPS = np.arange(11) * 1000.0


def _linear(tau: float, runs: int, noise: float = 0.0, seed: int = 0) -> np.ndarray:
    """Runs whose success grows as steps / tau plus a per-run offset (clipped to [0, 1])."""
    offset = np.random.default_rng(seed).normal(0.0, noise, size=(runs, 1))
    return np.clip(STEPS[None] / tau + offset, 0.0, 1.0)


def test_steps_to_80_ratio_closed_form_without_noise():
    out = rl_stats.steps_to_threshold(
        STEPS, _linear(2500, 5), _linear(10_000, 5), budget=10_000, reps=200
    )
    assert out["residual"]["steps"] == pytest.approx(2000.0)  # 0.8 * 2500
    assert out["scratch"]["steps"] == pytest.approx(8000.0)
    assert out["ratio"] == pytest.approx(4.0)
    assert out["ci95"] == pytest.approx([4.0, 4.0])
    assert out["censored"] is None and out["ratio_lower_bound"] is None


def test_steps_to_80_censored_scratch_gives_a_lower_bound_and_says_so():
    out = rl_stats.steps_to_threshold(
        STEPS, _linear(2500, 5), _linear(20_000, 5), budget=10_000, reps=200
    )
    assert out["scratch"]["censored"] and out["scratch"]["steps"] is None
    assert out["scratch"]["per_seed"] == [None] * 5
    assert out["censored"] == "scratch"
    assert out["ratio"] is None
    assert out["ratio_lower_bound"] == pytest.approx(10_000 / 2000)
    assert out["ci95"][1] is None  # unbounded
    assert "censored" in out["note"] and "at least" in out["note"]


def test_steps_to_80_censored_residual_or_both_has_no_ratio():
    never = _linear(20_000, 5)
    both = rl_stats.steps_to_threshold(STEPS, never, never, budget=10_000, reps=100)
    assert both["censored"] == "both" and both["ratio"] is None and both["ci95"] == [None, None]
    res = rl_stats.steps_to_threshold(STEPS, never, _linear(2500, 5), budget=10_000, reps=100)
    assert res["censored"] == "residual" and res["ratio"] is None
    assert "residual mode never reaches" in res["note"]
    at_zero = rl_stats.steps_to_threshold(
        STEPS, np.ones((5, 11)), _linear(2500, 5), budget=10_000, reps=100
    )
    assert at_zero["ratio"] is None and "before training" in at_zero["note"]


def test_steps_to_80_ratio_ci_covers_the_true_ratio():
    # offsets symmetric about 0 keep the population IQM curve at steps / tau, so the true
    # crossings are 0.8 tau and the true ratio tau_s / tau_r = 3
    covered = []
    for i in range(60):
        res = _linear(3000, 10, noise=0.05, seed=2 * i)
        scr = _linear(9000, 10, noise=0.05, seed=2 * i + 1)
        out = rl_stats.steps_to_threshold(STEPS, res, scr, budget=10_000, reps=500, seed=i)
        covered.append(out["ci95"][0] <= 3.0 <= out["ci95"][1])
    assert 0.8 <= np.mean(covered) <= 1.0


def test_bad_scores_are_refused():
    with pytest.raises(ValueError, match="2 dimensions"):
        rl_stats.iqm_interval([0.1, 0.2])
    with pytest.raises(ValueError, match="finite"):
        rl_stats.iqm_interval([[np.nan]])


def test_training_tuning_and_evaluation_seeds_are_disjoint():
    check_disjoint()
