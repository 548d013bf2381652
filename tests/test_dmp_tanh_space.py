"""Tanh-space joint map, Eqs. (11.1)-(11.2). Budget: < 3 s."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from numpy.testing import assert_allclose

from spil.imitation.dmp import TanhJointMap

Q_MIN = np.radians([-170.0, -120.0, -10.0])
Q_MAX = np.radians([170.0, 120.0, 95.0])


@pytest.fixture
def jmap():
    return TanhJointMap(Q_MIN, Q_MAX, margin=1e-4)


def test_is_eq_11_1_and_inverts_eq_11_2(jmap):
    xi = np.random.default_rng(0).normal(size=(50, 3)) * 2
    q = jmap.to_joint(xi)
    q_e, q_o = (Q_MAX - Q_MIN) / 2, (Q_MAX + Q_MIN) / 2
    assert_allclose(q, q_e * np.tanh(xi) + q_o, atol=1e-15)
    assert_allclose(jmap.to_tanh(q), xi, atol=1e-10)
    assert_allclose(jmap.to_joint(jmap.to_tanh(q)), q, atol=1e-14)


@given(arrays(np.float64, (4, 3), elements=st.floats(allow_nan=False, allow_infinity=False)))
@settings(max_examples=200, deadline=None)
def test_any_finite_xi_lands_strictly_inside(xi):
    jmap = TanhJointMap(Q_MIN, Q_MAX, margin=1e-4)
    q = jmap.to_joint(xi)
    assert np.all(q > Q_MIN) and np.all(q < Q_MAX)
    assert np.all(q >= jmap.lower) and np.all(q <= jmap.upper)


def test_float64_saturation_of_tanh_does_not_reach_the_limit():
    # tanh rounds to exactly 1.0 beyond ~19.06: without the cap q would equal q_max
    assert np.tanh(20.0) == 1.0
    jmap = TanhJointMap([0.0], [1.0], margin=1e-12)
    q = jmap.to_joint([[20.0], [-20.0], [1e308]])
    assert np.all(q > 0.0) and np.all(q < 1.0)


def test_margin_below_float_resolution_is_refused():
    with pytest.raises(ValueError, match="float64 resolution"):
        TanhJointMap([1e16], [1e16 + 4.0], margin=1e-6)


def test_demonstrations_beyond_limits_are_clipped_into_band(jmap):
    q = np.stack([Q_MIN - 1.0, Q_MAX, Q_MAX + 5.0, (Q_MIN + Q_MAX) / 2])
    xi = jmap.to_tanh(q)
    assert np.all(np.isfinite(xi)) and np.abs(xi).max() <= jmap.xi_max
    assert_allclose(jmap.to_joint(xi[0]), jmap.lower)
    assert_allclose(jmap.to_joint(xi[2]), jmap.upper)
    assert np.all(jmap.upper < Q_MAX) and np.all(jmap.lower > Q_MIN)
    assert_allclose(Q_MAX - jmap.upper, 1e-4 * (Q_MAX - Q_MIN) / 2, rtol=1e-6)


def test_jacobian_matches_finite_differences_and_is_zero_past_cap(jmap):
    xi = np.array([[-2.0, 0.3, 4.0], [0.0, -4.5, 1.0]])
    h = 1e-6
    fd = (jmap.to_joint(xi + h) - jmap.to_joint(xi - h)) / (2 * h)
    assert_allclose(jmap.jacobian(xi), fd, rtol=1e-6)
    q_e = (Q_MAX - Q_MIN) / 2
    assert_allclose(jmap.jacobian(np.zeros(3)), q_e)
    assert_allclose(jmap.jacobian(np.full(3, 30.0)), 0.0)
    assert_allclose(jmap.jacobian(np.full(3, 800.0)), 0.0)


def test_forward_derivatives_match_finite_differences(jmap):
    t = np.linspace(0, 1, 2001)
    xi = np.stack([2 * np.sin(3 * t), -1 + 3 * t**2, np.cos(5 * t)], axis=1)
    xid = np.gradient(xi, t, axis=0, edge_order=2)
    xidd = np.gradient(xid, t, axis=0, edge_order=2)
    q, qd, qdd = jmap.forward(xi, xid, xidd)
    assert_allclose(q, jmap.to_joint(xi))
    assert_allclose(qd, np.gradient(q, t, axis=0, edge_order=2), rtol=1e-5, atol=1e-4)
    assert_allclose(qdd[5:-5], np.gradient(qd, t, axis=0, edge_order=2)[5:-5], atol=1e-3)


def test_box_actions(jmap):
    low, high = jmap.action_bounds()
    assert_allclose(low, -1.0) and assert_allclose(high, 1.0)
    assert_allclose(jmap.action_to_joint(np.ones(3)), jmap.upper)
    assert_allclose(jmap.action_to_joint(-np.ones(3)), jmap.lower)
    assert_allclose(jmap.action_to_joint(np.full(3, 1e9)), jmap.upper)  # Box clips
    a = np.random.default_rng(1).uniform(-1, 1, size=(20, 3))
    q = jmap.action_to_joint(a)
    assert np.all(q > Q_MIN) and np.all(q < Q_MAX)
    assert_allclose(jmap.joint_to_action(q), a, atol=1e-12)
    # the Box action is the normalised tanh coordinate
    assert_allclose(jmap.action_to_joint(np.tanh(a) / jmap.t_max), jmap.to_joint(a), atol=1e-14)


def test_tanh_map_bad_inputs(jmap):
    with pytest.raises(ValueError, match="strictly greater"):
        TanhJointMap([0.0, 1.0], [1.0, 1.0])
    with pytest.raises(ValueError, match="q_max must have shape"):
        TanhJointMap([0.0, 1.0], [1.0])
    with pytest.raises(ValueError, match="margin"):
        TanhJointMap([0.0], [1.0], margin=1.0)
    with pytest.raises(ValueError, match="margin"):
        TanhJointMap([0.0], [1.0], margin=0.0)
    with pytest.raises(ValueError, match=r"xi must have shape \(\.\.\., 3\)"):
        jmap.to_joint(np.zeros(2))
    with pytest.raises(ValueError, match="NaN or inf"):
        jmap.to_joint([0.0, np.inf, 0.0])
    with pytest.raises(ValueError, match="NaN or inf"):
        jmap.to_tanh([0.0, np.nan, 0.0])
    with pytest.raises(TypeError):
        jmap.action_to_joint("up")
