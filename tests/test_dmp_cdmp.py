"""Constrained DMP in tanh space: the joint-limit guarantee as a property. Budget: < 10 s."""

import os
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from numpy.testing import assert_allclose

from spil.imitation.dmp import (
    CDMP,
    DMP,
    GaussianObstacleCoupling,
    LimitClippingWarning,
    TanhJointMap,
)

Q_MIN = np.array([-0.6, -1.0])
Q_MAX = np.array([0.6, 2.0])


def demo_near_limits():
    t = np.linspace(0.0, 1.0, 301)
    x = 10 * (t) ** 3 - 15 * t**4 + 6 * t**5
    bump = np.sin(np.pi * x) ** 2
    q = np.stack([-0.3 + 0.5 * x + 0.35 * bump, 0.2 + 1.5 * x], axis=1)  # peaks ~0.58, 1.7
    return t, q


T_DEMO, Q_DEMO = demo_near_limits()
CDMP_FIT = CDMP(Q_MIN, Q_MAX, n_basis=15).fit(T_DEMO, Q_DEMO)
N_PARAMS = CDMP_FIT.n_weights

finite = st.floats(allow_nan=False, allow_infinity=False)


def strictly_inside(q):
    return bool(np.all(q > Q_MIN) and np.all(q < Q_MAX))


def make_coupling(kind, amplitude, freq):
    if kind == "none":
        return None
    if kind == "constant":
        return lambda t, y, yd: amplitude
    # state- and time-dependent, always finite
    return lambda t, y, yd: amplitude * np.sin(freq * (y + yd) + t)


@given(
    perturbation=arrays(np.float64, (N_PARAMS,), elements=finite),
    goal=arrays(np.float64, (2,), elements=finite),
    start=arrays(np.float64, (2,), elements=finite),
    start_velocity=arrays(np.float64, (2,), elements=finite),
    tau=st.floats(1e-6, 1e6),
    steps_per_tau=st.floats(1.0, 200.0),
    coupling_kind=st.sampled_from(["none", "constant", "field"]),
    amplitude=arrays(np.float64, (2,), elements=finite),
    freq=st.floats(-1e3, 1e3),
)
@settings(max_examples=int(os.environ.get("SPIL_HYPOTHESIS_EXAMPLES", 150)), deadline=None)
def test_every_position_strictly_inside_the_limits(
    perturbation, goal, start, start_velocity, tau, steps_per_tau, coupling_kind, amplitude, freq
):
    out = CDMP_FIT.rollout(
        n_steps=40,
        dt=tau / steps_per_tau,
        tau=tau,
        start=start,
        start_velocity=start_velocity,
        goal=goal,
        weights=CDMP_FIT.get_weights() + perturbation,
        coupling=make_coupling(coupling_kind, amplitude, freq),
    )
    assert strictly_inside(out.position)
    assert np.all(np.isfinite(out.velocity)) and np.all(np.isfinite(out.acceleration))


@given(scale=st.floats(0.0, 1e300), seed=st.integers(0, 2**32 - 1))
@settings(max_examples=40, deadline=None)
def test_batched_perturbations_never_violate(scale, seed):
    noise = np.random.default_rng(seed).standard_normal((16, N_PARAMS)) * scale
    out = CDMP_FIT.rollout(weights=CDMP_FIT.get_weights() + noise, n_steps=120)
    assert out.position.shape == (16, 120, 2)
    assert strictly_inside(out.position)


def test_same_perturbations_break_the_plain_dmp():
    dmp = DMP(n_basis=15).fit(T_DEMO, Q_DEMO)
    rng = np.random.default_rng(0)
    noise = rng.standard_normal((200, N_PARAMS)) * 300.0
    plain = dmp.rollout(weights=dmp.get_weights() + noise).position
    safe = CDMP_FIT.rollout(weights=CDMP_FIT.get_weights() + noise).position
    violating = ~((plain > Q_MIN) & (plain < Q_MAX)).all(axis=(1, 2))
    assert violating.sum() > 20
    assert strictly_inside(safe)


def test_cdmp_is_the_dmp_with_the_tanh_output_map():
    other = DMP(n_basis=15, output_map=TanhJointMap(Q_MIN, Q_MAX)).fit(T_DEMO, Q_DEMO)
    assert_allclose(other.weights_, CDMP_FIT.weights_)
    a, b = other.rollout(goal=[0.9, 0.0]), CDMP_FIT.rollout(goal=[0.9, 0.0])
    c = CDMP_FIT.rollout(goal=[0.3, 0.0])
    assert_allclose(a.position, b.position)
    assert_allclose(c.internal_position, CDMP_FIT.joint_map.to_tanh(c.position), atol=1e-8)


def test_reproduces_a_demonstration_inside_the_limits():
    out = CDMP_FIT.rollout()
    assert CDMP_FIT.n_clipped_ == 0
    assert np.abs(out.position - Q_DEMO).max() < 1e-2
    assert_allclose(out.velocity, np.gradient(out.position, out.t, axis=0), atol=0.05)


def test_goal_outside_limits_is_approached_from_inside():
    out = CDMP_FIT.rollout(goal=[5.0, -7.0], n_steps=1200)
    assert strictly_inside(out.position)
    assert_allclose(
        out.position[-1], [CDMP_FIT.joint_map.upper[0], CDMP_FIT.joint_map.lower[1]], atol=1e-3
    )


def test_demonstration_touching_and_exceeding_limits_is_clipped():
    q = Q_DEMO.copy()
    q[100:140, 0] = Q_MAX[0] + 0.05  # exceeds
    q[200:, 1] = Q_MAX[1]  # touches and ends on the limit
    with pytest.warns(LimitClippingWarning, match="clipped 141 demonstration sample") as record:
        cdmp = CDMP(Q_MIN, Q_MAX, n_basis=15, margin=1e-3).fit(T_DEMO, q)
    assert len(record) == 1
    message = str(record[0].message)
    assert "joint 0: 40 above the upper" in message and "joint 1: 101 above the upper" in message
    assert "below" not in message
    assert cdmp.n_clipped_ == 40 + 101
    assert np.all(np.isfinite(cdmp.weights_))
    out = cdmp.rollout()
    assert strictly_inside(out.position)
    assert out.position[-1, 1] <= cdmp.joint_map.upper[1]


def test_clipping_warning_names_the_lower_limit_and_silence_inside():
    q = Q_DEMO.copy()
    q[:10, 1] = Q_MIN[1] - 1.0
    with pytest.warns(
        LimitClippingWarning, match=r"joint 1: 10 below the lower band edge -0\.99985"
    ):
        cdmp = CDMP(Q_MIN, Q_MAX, n_basis=15).fit(T_DEMO, q)
    assert cdmp.n_clipped_ == 10
    assert issubclass(LimitClippingWarning, UserWarning)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a demonstration inside the band warns about nothing
        assert CDMP(Q_MIN, Q_MAX, n_basis=15).fit(T_DEMO, Q_DEMO).n_clipped_ == 0


def test_obstacle_in_tanh_space_is_still_safe():
    center = CDMP_FIT.rollout().internal_position[150] + [0.05, 0.0]
    pushed = CDMP_FIT.rollout(coupling=GaussianObstacleCoupling(center, strength=1e6, width=0.2))
    assert strictly_inside(pushed.position)


def test_non_finite_inputs_raise():
    theta = CDMP_FIT.get_weights()
    theta[3] = np.nan
    with pytest.raises(ValueError, match="weights contains NaN"):
        CDMP_FIT.rollout(weights=theta)
    with pytest.raises(ValueError, match="goal contains NaN or inf"):
        CDMP_FIT.rollout(goal=[np.inf, 0.0])
    with pytest.raises(ValueError, match="start contains NaN"):
        CDMP_FIT.rollout(start=[0.0, np.nan])
    with pytest.raises(ValueError, match="coupling returned NaN or inf"):
        CDMP_FIT.rollout(coupling=lambda t, y, yd: np.array([np.inf, 0.0]))
    with pytest.raises(ValueError, match="tau must lie"):
        CDMP_FIT.rollout(tau=1e-9)
    with pytest.raises(ValueError, match="y contains NaN"):
        CDMP(Q_MIN, Q_MAX).fit(T_DEMO, np.full_like(Q_DEMO, np.nan))
    with pytest.raises(ValueError, match="shape"):
        CDMP(Q_MIN, Q_MAX).fit(T_DEMO, np.zeros((T_DEMO.size, 3)))
    with pytest.raises(TypeError, match="output map"):
        CDMP(Q_MIN, Q_MAX, output_map=None)


def test_start_velocity_is_honoured_in_joint_space():
    v0 = np.array([0.4, -1.5])
    out = CDMP_FIT.rollout(start=[0.1, 0.5], start_velocity=v0)
    assert_allclose(out.position[0], [0.1, 0.5], atol=1e-12)
    assert_allclose(out.velocity[0], v0, rtol=1e-10)
    xi = CDMP_FIT.joint_map.to_tanh(out.position[:1])
    assert_allclose(CDMP_FIT.joint_map.jacobian(xi)[0] * out.internal_velocity[0], v0, rtol=1e-10)
