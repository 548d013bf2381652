"""Transformation system, integration scheme and plain DMP, Eqs. (11.3)-(11.8). Budget: < 5 s."""

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from spil.imitation.dmp import DMP, GaussianObstacleCoupling, SpringDamperSystem, goal_trajectory
from spil.imitation.dmp.dmp import MAX_STEPS


def minimum_jerk(t):
    x = t / t[-1]
    return 10 * x**3 - 15 * x**4 + 6 * x**5


@pytest.fixture(scope="module")
def demo():
    t = np.linspace(0.0, 1.5, 601)
    x = minimum_jerk(t)
    bump = np.sin(np.pi * x) ** 2
    y = np.stack([0.2 + 0.8 * x + 0.3 * bump, -0.5 * x - 0.4 * bump, 0.1 + 0.6 * bump], axis=1)
    return t, y


@pytest.fixture(scope="module")
def dmp(demo):
    return DMP(n_basis=30).fit(*demo)


# ---------------------------------------------------------------- integrator
@pytest.mark.parametrize("du", [1e-3, 0.05, 0.4])
def test_exact_against_analytic_critically_damped_spring(du):
    rng = np.random.default_rng(0)
    system = SpringDamperSystem(alpha=25.0)  # beta = alpha / 4: critical damping
    n, d = 80, 3
    g, y0, z0 = rng.normal(size=(3, 2, d))
    y, z = system.simulate(np.broadcast_to(system.stiffness * g[:, None], (2, n, d)), y0, z0, du)
    u = (np.arange(n) * du)[None, :, None]
    w = 12.5
    e0 = (y0 - g)[:, None]
    c1 = (z0 + w * (y0 - g))[:, None]
    assert_allclose(y, g[:, None] + (e0 + c1 * u) * np.exp(-w * u), atol=1e-12)
    assert_allclose(z, (c1 - w * (e0 + c1 * u)) * np.exp(-w * u), atol=1e-10)


def test_exact_against_analytic_underdamped_spring():
    alpha, beta = 4.0, 10.0
    system = SpringDamperSystem(alpha, beta)
    g, y0, z0, du, n = np.array([[1.0]]), np.array([[-2.0]]), np.array([[3.0]]), 0.02, 400
    y, _ = system.simulate(np.full((1, n, 1), alpha * beta * g), y0, z0, du)
    u = np.arange(n) * du
    sigma, omega = alpha / 2, np.sqrt(alpha * beta - alpha**2 / 4)
    e0 = -3.0
    osc = e0 * np.cos(omega * u) + (3.0 + sigma * e0) / omega * np.sin(omega * u)
    ref = 1.0 + np.exp(-sigma * u) * osc
    assert_allclose(y[0, :, 0], ref, atol=1e-12)


def test_filter_and_step_loop_are_the_same_scheme():
    rng = np.random.default_rng(3)
    system = SpringDamperSystem()
    drive = rng.normal(size=(2, 300, 4)) * 50
    y0, z0 = rng.normal(size=(2, 2, 4))
    y1, z1 = system.simulate(drive, y0, z0, 0.004)
    y2, z2 = system.simulate_coupled(drive, y0, z0, 0.004, lambda k, y, z: 0.0)
    assert_allclose(y1, y2, atol=1e-11)
    assert_allclose(z1, z2, atol=1e-9)


def test_huge_step_reaches_steady_state():
    phi, gamma = SpringDamperSystem().transition(1e300)
    assert np.all(np.isfinite(phi)) and np.abs(phi).max() < 1e-200
    assert_allclose(gamma, [1 / 156.25, 0.0], atol=1e-15)


def test_goal_dynamics_closed_form_solves_eq_11_4():
    u = np.linspace(0, 2, 2001)
    g = goal_trajectory(u, np.array([[1.0, -1.0]]), np.array([[0.0, 3.0]]), alpha_g=7.0)
    dg = np.gradient(g[0], u, axis=0, edge_order=2)
    assert_allclose(dg, 7.0 * (np.array([1.0, -1.0]) - g[0]), rtol=1e-4, atol=1e-3)


# ---------------------------------------------------------------- DMP
def test_rollout_matches_ode_solver_with_forcing_and_moving_goal(dmp):
    """Independent reference: RK45 on the continuous DMP with the same forcing function."""
    goal, goal_start, start = np.array([1.4, -0.2, 0.5]), np.array([1.1, -0.9, 0.1]), dmp.start_
    out = dmp.rollout(n_steps=1501, dt=1e-3, goal=goal, goal_start=goal_start)
    _, basis, system, alpha_g, _ = dmp._blocks
    tau = dmp.tau_
    a = np.where(dmp.amplitude_scaled_, dmp.amplitude_, 1.0)

    def rhs(t, x):
        y, z = x[:3], x[3:]
        u = t / tau
        g = goal + (goal_start - goal) * np.exp(-alpha_g * u)
        s = np.exp(-basis.alpha_s * u)
        f = np.where(dmp.amplitude_scaled_, (g - start) / a, 1.0) * (
            basis.features(np.array([s]))[0] @ dmp.weights_.T
        )
        return np.concatenate([z / tau, system.acceleration(y, z, g, f) / tau])

    sol = solve_ivp(
        rhs, (0, 1.5), np.concatenate([start, np.zeros(3)]), t_eval=out.t, rtol=1e-10, atol=1e-12
    )
    assert_allclose(out.position, sol.y[:3].T, atol=2e-5)
    assert_allclose(out.velocity, sol.y[3:].T / tau, atol=2e-4)


def test_reproduces_demonstration_and_reaches_goal(demo, dmp):
    t, y = demo
    out = dmp.rollout()
    assert out.position.shape == y.shape
    assert_allclose(out.t, t, atol=1e-12)
    assert np.abs(out.position - y).max() < 5e-3
    assert_allclose(out.velocity, np.gradient(out.position, out.t, axis=0), atol=2e-2)
    long = dmp.rollout(n_steps=3 * t.size, goal=[0.0, 0.3, -0.2])
    assert_allclose(long.position[-1], [0.0, 0.3, -0.2], atol=1e-4)
    assert np.abs(long.velocity[-1]).max() < 1e-3


def test_lwr_fit_also_reproduces(demo):
    t, y = demo
    out = DMP(n_basis=40, method="lwr").fit(t, y).rollout()
    assert np.abs(out.position - y).max() < 0.05


def test_temporal_scaling_is_a_time_stretch(dmp):
    base = dmp.rollout(n_steps=400, dt=0.004)
    slow = dmp.rollout(n_steps=400, dt=0.008, tau=2 * dmp.tau_)
    assert_allclose(slow.t, 2 * base.t)
    assert_allclose(slow.position, base.position, atol=1e-12)
    assert_allclose(slow.velocity, base.velocity / 2, atol=1e-12)
    assert_allclose(slow.acceleration, base.acceleration / 4, atol=1e-10)
    assert dmp.rollout(tau=3.0).t[-1] == pytest.approx(3.0)


def test_goal_scaling_and_degenerate_amplitude():
    t = np.linspace(0, 1, 401)
    x = minimum_jerk(t)
    y = np.stack([2 * x, np.sin(np.pi * x)], axis=1)  # second DoF returns to its start
    dmp = DMP(n_basis=30).fit(t, y)
    assert dmp.amplitude_scaled_.tolist() == [True, False]
    out = dmp.rollout()
    assert np.abs(out.position - y).max() < 1e-2
    moved = dmp.rollout(goal=[4.0, 0.5])
    # the scaled DoF is the demonstration stretched by (4 - 0) / (2 - 0)
    assert_allclose(moved.position[:, 0], 2 * out.position[:, 0], atol=1e-9)
    assert np.abs(moved.position[:, 1] - 0.5).max() < 1.2  # bounded, shape kept


def test_batch_equals_individual_rollouts(dmp):
    rng = np.random.default_rng(4)
    params = dmp.get_weights() + rng.normal(size=(5, dmp.n_weights))
    goals = rng.normal(size=(5, 3))
    batch = dmp.rollout(weights=params, goal=goals, n_steps=200)
    assert batch.position.shape == (5, 200, 3)
    for b in range(5):
        one = dmp.with_weights(params[b]).rollout(goal=goals[b], n_steps=200)
        assert_allclose(batch.position[b], one.position, atol=1e-12)
        assert_allclose(batch.acceleration[b], one.acceleration, atol=1e-9)


def test_params_round_trip_and_new_objects(dmp):
    theta = dmp.get_weights()
    assert theta.shape == (dmp.n_weights,) == (3 * 30,)
    assert_allclose(theta.reshape(3, 30), dmp.weights_)
    other = dmp.with_weights(theta + 1.0)
    assert other is not dmp
    assert_allclose(dmp.get_weights(), theta)
    assert_allclose(other.get_weights(), theta + 1.0)
    assert not np.allclose(other.rollout().position, dmp.rollout().position)


def test_learn_goal_appends_goal_to_params(demo):
    dmp = DMP(n_basis=10, learn_goal=True).fit(*demo)
    theta = dmp.get_weights()
    assert theta.shape == (33,)
    assert_allclose(theta[-3:], demo[1][-1])
    theta[-3:] = [0.0, 1.0, 2.0]
    assert_allclose(
        dmp.rollout(weights=theta).position, dmp.rollout(goal=[0.0, 1.0, 2.0]).position, atol=1e-12
    )
    with pytest.raises(ValueError, match="goal is part of weights"):
        dmp.rollout(weights=theta, goal=[0.0, 0.0, 0.0])


def test_obstacle_coupling_pushes_trajectory_away(dmp):
    free = dmp.rollout()
    center = free.position[len(free.t) // 2] + np.array([0.03, 0.0, 0.0])
    coupling = GaussianObstacleCoupling(center, strength=20.0, width=0.1)
    pushed = dmp.rollout(coupling=coupling)
    dist = lambda p: np.linalg.norm(p - center, axis=-1).min()  # noqa: E731
    assert dist(pushed.position) > dist(free.position) + 0.02
    zero = dmp.rollout(coupling=GaussianObstacleCoupling(center, strength=0.0, width=0.1))
    assert_allclose(zero.position, free.position, atol=1e-10)
    batch = dmp.rollout(weights=np.stack([dmp.get_weights()] * 2), coupling=coupling)
    assert_allclose(batch.position[1], pushed.position, atol=1e-12)


def test_dmp_bad_inputs(demo, dmp):
    t, y = demo
    with pytest.raises(RuntimeError, match="not fitted"):
        DMP().rollout()
    with pytest.raises(ValueError, match="strictly increasing"):
        DMP().fit(t[::-1], y)
    with pytest.raises(ValueError, match="y must have shape"):
        DMP().fit(t, y[:-1])
    with pytest.raises(ValueError, match="method"):
        DMP(method="gp").fit(t, y)
    with pytest.raises(ValueError, match="tau must lie"):
        dmp.rollout(tau=1e9)
    with pytest.raises(ValueError, match="tau"):
        dmp.rollout(tau=-1.0)
    with pytest.raises(ValueError, match="weights must have shape"):
        dmp.rollout(weights=np.zeros(5))
    with pytest.raises(ValueError, match="goal must have shape"):
        dmp.rollout(goal=[1.0, 2.0])
    with pytest.raises(ValueError, match="NaN"):
        dmp.rollout(goal=[np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="NaN"):
        dmp.rollout(weights=np.full(dmp.n_weights, np.inf))
    with pytest.raises(ValueError, match="coupling returned NaN"):
        dmp.rollout(coupling=lambda t, y, yd: np.full(3, np.nan))
    with pytest.raises(ValueError, match="broadcastable"):
        dmp.rollout(coupling=lambda t, y, yd: np.zeros(4))
    with pytest.raises(ValueError, match="batch sizes"):
        dmp.rollout(weights=np.zeros((2, dmp.n_weights)), goal=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="n_steps"):
        dmp.rollout(n_steps=0)


def test_rollout_refuses_more_than_max_steps_before_allocating(dmp):
    # 2 s at dt = 1e-9 would be 2e9 samples (tens of GB): refused up front, naming dt
    with pytest.raises(ValueError, match=r"dt=1e-09 s is too small for tau=2.0 s.*MAX_STEPS"):
        dmp.rollout(tau=2.0, dt=1e-9)
    with pytest.raises(ValueError, match="dt=1e-12"):
        dmp.rollout(dt=1e-12)
    with pytest.raises(ValueError, match="n_steps must be at most MAX_STEPS"):
        dmp.rollout(n_steps=MAX_STEPS + 1)
    assert dmp.rollout(tau=2.0, dt=2e-4).t.size == 10_001  # a fine but sane dt still works


def test_zero_forcing_dmp_is_the_analytic_spring_in_real_time(dmp):
    """Whole pipeline (tau scaling, real-time derivatives) against the closed form."""
    flat = dmp.with_weights(np.zeros(dmp.n_weights))
    tau, goal, start = 0.8, np.array([0.3, -1.0, 2.0]), np.array([-0.2, 0.4, 0.0])
    v0 = np.array([1.0, 0.0, -2.0])
    out = flat.rollout(n_steps=300, dt=0.005, tau=tau, start=start, goal=goal, start_velocity=v0)
    w = 12.5 / tau  # critical damping rate in real time
    t = out.t[:, None]
    e0, c1 = start - goal, v0 + w * (start - goal)
    assert_allclose(out.position, goal + (e0 + c1 * t) * np.exp(-w * t), atol=1e-12)
    assert_allclose(out.velocity, (c1 - w * (e0 + c1 * t)) * np.exp(-w * t), atol=1e-10)
    acc = (w * w * (e0 + c1 * t) - 2 * w * c1) * np.exp(-w * t)
    assert_allclose(out.acceleration, acc, atol=1e-8)
