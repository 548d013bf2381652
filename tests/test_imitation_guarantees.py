"""The estimator's documented guarantees at its defaults, over random references and via-points
at many scales: finite means within the bound of :mod:`spil.imitation.cancellation`,
covariances that pass Cholesky."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from spil.imitation.adaptation import ViaPoint
from spil.imitation.cancellation import precision_ratio, scalar_shrink
from spil.imitation.estimator import StructuredPredictionEstimator as SP
from spil.imitation.reference import ReferenceTrajectory


def random_reference(seed, n, extent, var_scale, var_decades, aniso):
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 2.0, n)
    freq = rng.uniform(1.0, 4.0, size=2)
    mu = extent * np.c_[np.sin(freq[0] * t + rng.uniform(0, 6)), np.cos(freq[1] * t)]
    # variance varying smoothly over ``var_decades`` decades, axis ratio ``aniso``
    lam = var_scale * 10.0 ** (var_decades * (0.5 + 0.5 * np.sin(3.0 * t + rng.uniform(0, 6))))
    ang = rng.uniform(0, np.pi) + t
    rot = np.stack([np.c_[np.cos(ang), -np.sin(ang)], np.c_[np.sin(ang), np.cos(ang)]], axis=1)
    diag = np.stack([lam, lam * aniso], axis=1)
    cov = rot @ (diag[:, :, None] * np.swapaxes(rot, 1, 2))
    return ReferenceTrajectory(t, mu, cov)


def mean_bound(est, mode):
    """``rho sqrt(kappa) max_n ||mu_n - z||`` about the midrange ``z`` (module docstrings)."""
    means, covs = est.reference_.means, est.reference_.covariances
    z = 0.5 * (means.max(axis=0) + means.min(axis=0))
    radius = np.linalg.norm(means - z, axis=1).max()
    ev = np.linalg.eigvalsh(covs)
    kappa = 1.0 if mode == "kl" else float((ev[:, -1] / ev[:, 0]).max())
    return z, est.max_cancellation * np.sqrt(kappa) * radius


def check_guarantees(est, mode, q):
    m, c = est.predict(q)
    assert np.isfinite(m).all() and np.isfinite(c).all()
    np.linalg.cholesky(c)  # every covariance passes Cholesky
    z, bound = mean_bound(est, mode)
    assert np.linalg.norm(m - z, axis=1).max() <= bound * (1 + 1e-9)


scales = st.sampled_from([1e-16, 1e-12, 1e-8, 1e-4, 1e-2, 1.0, 1e2, 1e4, 1e6])


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**16),
    mode=st.sampled_from(["kl", "rkl"]),
    extent=st.sampled_from([1e-3, 1.0, 50.0, 1e5]),
    var_rel=st.sampled_from([1e-6, 1e-3, 1e-1, 1.0]),
    var_decades=st.sampled_from([0.0, 2.0, 4.0]),
    aniso=st.sampled_from([1.0, 0.1]),
    via_rel=scales,
    via_offset=st.floats(-3.0, 3.0),
    hard=st.booleans(),
    solver=st.sampled_from(["exact", "nystrom"]),
)
def test_closed_forms_keep_the_mean_bound_and_spd(
    seed, mode, extent, var_rel, var_decades, aniso, via_rel, via_offset, hard, solver
):
    ref = random_reference(seed, 120, extent, (var_rel * extent) ** 2, var_decades, aniso)
    est = SP(mode=mode, solver=solver).fit(ref)
    rng = np.random.default_rng(seed)
    t_via = rng.uniform(0.2, 1.8)
    pos = ref.means[np.argmin(np.abs(ref.inputs[:, 0] - t_via))] + via_offset * extent
    cov = via_rel * np.mean(np.linalg.eigvalsh(ref.covariances)) * np.eye(2)
    vp = ViaPoint(t_via, position=pos, covariance=cov, weight=np.inf if hard else 10.0)
    adapted = est.with_via_points(vp)
    q = np.r_[np.linspace(-1.0, 3.0, 161), rng.uniform(0.0, 2.0, 40)]
    check_guarantees(est, mode, q)
    check_guarantees(adapted, mode, q)


@pytest.mark.parametrize("via_rel", [1e-16, 1e-4, 1e6])
def test_jeffreys_keeps_the_mean_bound_and_spd(via_rel):
    ref = random_reference(3, 60, 50.0, 4.0, 2.0, 0.3)
    est = SP(mode="jeffreys", solver="exact").fit(ref)
    vp = ViaPoint(1.0, position=ref.means[30] + [30.0, -20.0], covariance=via_rel * np.eye(2))
    check_guarantees(est.with_via_points(vp), "jeffreys", np.linspace(-0.5, 2.5, 13))


def test_precision_ratio_is_scale_free_and_exact_for_equal_precisions():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(5, 3, 3))
    p = a @ np.swapaxes(a, 1, 2) + np.eye(3)
    s_pos, s_neg = rng.uniform(1, 2, 5), rng.uniform(0, 1, 5)
    lam = precision_ratio(s_pos[:, None, None] * p, s_neg[:, None, None] * p)
    np.testing.assert_allclose(lam, s_neg / s_pos, rtol=1e-10)
    for scale in (1e-150, 1e150):
        np.testing.assert_allclose(
            precision_ratio(scale * s_pos[:, None, None] * p, scale * s_neg[:, None, None] * p),
            lam,
            rtol=1e-10,
        )
    c = scalar_shrink(np.ones(3), np.array([0.0, 0.5, 10.0]), 5.0)
    np.testing.assert_allclose(c, [1.0, 1.0, (4 / 6) / 10.0])


def test_amplification_schedule_is_exact_below_3_full_above_6_and_continuous():
    from spil.imitation.cancellation import amplification_weight

    rq = np.full(7, 0.2)
    lam = rq * np.array([0.5, 1.0, 3.0, np.sqrt(18.0), 6.0, 50.0, 1e16])
    np.testing.assert_allclose(amplification_weight(lam, rq), [0, 0, 0, 0.5, 1, 1, 1], atol=1e-12)
    assert amplification_weight(np.array([0.0, 1.0]), np.zeros(2)).tolist() == [0.0, 1.0]


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("covariance", ["full", "approx"])
def test_kl_covariances_pass_cholesky_on_wide_paths_with_tiny_variances(seed, covariance):
    """Mean spread 1e5-1e6 with variances 1e-6-1e-3 (the issue: 34 of 600 failed Cholesky)."""
    rng = np.random.default_rng(seed)
    extent = 10.0 ** rng.uniform(5, 6)
    var = 10.0 ** rng.uniform(-6, -3)
    ref = random_reference(seed, 150, extent, var, 1.0, 0.2)
    est = SP(mode="kl", covariance=covariance).fit(ref)
    q = np.r_[np.linspace(-0.5, 2.5, 200), rng.uniform(0, 2, 50)]
    check_guarantees(est, "kl", q)
    vp = ViaPoint(1.0, position=ref.means[75], covariance=1e-16 * np.eye(2))
    check_guarantees(est.with_via_points(vp), "kl", q)
