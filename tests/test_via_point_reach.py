"""Via-points in the precision-weighted modes stay local and continuous
(:mod:`spil.imitation.via_reach`), and the KL mode's via-points are what they were.

The properties, on four LASA letters (kappa = 6 on seconds, a kernel width 1 / sqrt(kappa)
= 0.41 s), for hard via-points with covariances from 1e-16 to 1e4 mm^2:

* three kernel widths or more from the via time the mean moves by less than 1 % of the
  letter's size (the diagonal of its bounding box);
* ``|mean(t_v +- 1 ms) - mean(t_v)|`` stays below twice the letter's peak speed times 1 ms;
* the via-point is met within its standard deviation.

Before the shares and the precision bound, on NShape with a via-point at 2.5 s: the mean
at t = 0 moved 66.8 mm (1e-16...1e-5 mm^2), left the letter by 65-76 mm (1e-2...1) and was
9.6 mm away 1 ms after the via-point (1e2). Budget: < 10 s.
"""

import functools
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose, assert_array_equal

from spil.imitation import fit_reference, load_lasa
from spil.imitation.estimator import StructuredPredictionEstimator as SP
from spil.imitation.via_points import ViaPoint
from spil.imitation.via_reach import REACH_END, bound_via_covariances, reach_taper

LETTERS = ("NShape", "GShape", "Angle", "Sshape")
VARIANCES = (1e-16, 1e-10, 1e-5, 1e-2, 1.0, 1e2, 1e4)
MS = 1e-3


@functools.cache
def letter(name):
    """(reference, fitted RKL estimator, size, peak speed) of a LASA letter."""
    demos = load_lasa(name, n_points=100)
    size = float(np.linalg.norm(np.ptp(np.concatenate(demos.positions), axis=0)))
    ref = fit_reference(demos, n_components=10, n_points=1000).in_seconds()
    speed = np.linalg.norm(np.gradient(ref.means, ref.inputs[:, 0], axis=0), axis=1).max()
    return ref, SP(mode="rkl").fit(ref), size, float(speed)


def check_local_continuous_met(name, t_v, target, variance):
    ref, est, size, speed = letter(name)
    vp = ViaPoint(t_v, position=target, covariance=variance * np.eye(2))
    adapted = est.with_via_points(vp)
    width = 1.0 / np.sqrt(est.kernel_.kappa)
    t = np.linspace(0.0, ref.duration, 600)
    far = t[np.abs(t - t_v) > 3.0 * width]
    mean, cov = adapted.predict(np.r_[far, t_v - MS, t_v, t_v + MS])
    np.linalg.cholesky(cov)
    moved = np.linalg.norm(mean[: far.size] - est.predict(far)[0], axis=1)
    assert moved.max(initial=0.0) < 0.01 * size, (name, t_v, variance, moved.max())
    near, at = mean[far.size :][[0, 2]], mean[-2]
    assert np.linalg.norm(near - at, axis=1).max() < 2.0 * speed * MS, (name, t_v, variance)
    assert np.linalg.norm(at - target) <= np.sqrt(variance), (name, t_v, variance)
    return adapted, t


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    name=st.sampled_from(LETTERS),
    where=st.floats(0.1, 0.9),
    angle=st.floats(0.0, 2.0 * np.pi),
    offset=st.floats(0.0, 0.7),
    variance=st.sampled_from(VARIANCES),
)
def test_rkl_via_points_are_local_continuous_and_met(name, where, angle, offset, variance):
    ref, est, size, _ = letter(name)
    t_v = where * ref.duration
    target = est.predict([t_v])[0][0] + offset * size * np.array([np.cos(angle), np.sin(angle)])
    check_local_continuous_met(name, t_v, target, variance)


@pytest.mark.parametrize("variance", VARIANCES)
def test_the_nshape_via_point_stays_between_the_letter_and_its_target(variance):
    """The reported case; the mean also stays within the box of the fitted mean and target."""
    target = np.array([-30.0, 20.0])
    adapted, t = check_local_continuous_met("NShape", 2.5, target, variance)
    base = letter("NShape")[1].predict(t)[0]
    box = np.vstack([base, target])
    lo, hi = box.min(axis=0), box.max(axis=0)
    mean = adapted.predict(t)[0]
    assert np.all(mean >= lo - 1e-9) and np.all(mean <= hi + 1e-9)


def test_kl_via_points_are_bit_identical_to_before():
    """The KL mode keeps the thesis's via-points (6.6, 7.4-7.5): outputs recorded before the
    precision-weighted modes changed (``tests/_kl_via_cases.py``)."""
    from _kl_via_cases import kl_via_outputs

    recorded = np.load(Path(__file__).parent / "data" / "kl_via_points.npz")
    now = kl_via_outputs()
    assert sorted(now) == sorted(recorded.files)
    for key, value in now.items():
        assert_array_equal(value, recorded[key], err_msg=key)


def test_bound_keeps_inside_covariances_and_clips_generalised_eigenvalues():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(6, 3, 3))
    predicted = a @ np.swapaxes(a, 1, 2) + 0.5 * np.eye(3)
    b = rng.normal(size=(6, 3, 3))
    wild = (b @ np.swapaxes(b, 1, 2) + 1e-3 * np.eye(3)) * np.logspace(-16, 4, 6)[:, None, None]
    inside = 0.3 * predicted
    out = bound_via_covariances(np.concatenate([wild, inside]), np.concatenate([predicted] * 2))
    assert_array_equal(out[6:], inside)  # kept bit for bit
    for cov, p in zip(out[:6], predicted):
        gen = np.linalg.eigvals(np.linalg.solve(p, cov)).real  # of (Sigma~, Sigma^0)
        assert gen.min() >= 0.1 * (1 - 1e-9) and gen.max() <= 1.0 + 1e-9
        np.linalg.cholesky(cov)
    # the clip is the Loewner projection of a scalar multiple exactly
    assert_allclose(bound_via_covariances(1e-9 * predicted, predicted), 0.1 * predicted)
    assert_allclose(bound_via_covariances(1e9 * predicted, predicted), predicted)


def test_taper_is_one_then_a_c1_step_then_zero():
    u = np.array([0.0, 1.0, 2.0, 2.5, 3.0, 4.0])
    assert_allclose(reach_taper(u**2), [1.0, 1.0, 1.0, 0.5, 0.0, 0.0])
    h = 1e-6
    for edge in (2.0, REACH_END):  # the slope is zero at both ends of the step
        for side in (-1.0, 1.0):
            slope = (reach_taper((edge + side * h) ** 2) - reach_taper(edge**2)) / h
            assert abs(slope) < 1e-5
