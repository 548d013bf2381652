"""Joint limits are guaranteed: the guard's barrier (closed-form checks) and 10^5-step
adversarial rollouts per KUKA env at the registered defaults, positions read straight from
pybullet; large pushes beyond the effort limits are reported in ``info``.

Budget: the two 10^5-step rollouts and the two 20,000-step RL-id rollouts dominate (about
25-40 s each on an idle core).
"""

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import spil.envs  # noqa: F401  (registers the ids)
from spil.envs.core.limits import JointLimitGuard

KUKA_IDS = ["spil/KukaWriting-v0", "spil/KukaPolishing-v0"]
N_STEPS = 100_000


def _pybullet_positions(env) -> np.ndarray:
    c, r = env.sim.client, env.robot
    return np.array([s[0] for s in c.getJointStates(r.body, r.joint_indices)])


def _adversarial_rollout(env, n_steps: int, seed: int) -> dict:
    """Episodes cycling through held box-edge sign patterns, uniform random actions and
    huge (+-1e6, clipped) actions; the worst URDF margin read from pybullet at every step."""
    rng = np.random.default_rng(seed)
    lim = env.robot.limits
    shape = env.action_space.shape
    worst, steps, episode, saturated = np.inf, 0, 0, 0
    while steps < n_steps:
        env.reset()
        kind = episode % 3
        held = rng.choice([-1.0, 1.0], size=shape)
        done = False
        while not done and steps < n_steps:
            if kind == 0:
                a = held
            elif kind == 1:
                a = rng.uniform(-1.0, 1.0, shape)
            else:
                a = rng.choice([-1e6, 1e6], size=shape)
            *_, done, info = env.step(a)
            q = _pybullet_positions(env)
            worst = min(worst, float(np.min(np.minimum(q - lim.lower, lim.upper - q))))
            saturated += info["joint_limit_guard_saturated"]
            assert info["joint_limit_margin"] == pytest.approx(
                float(np.min(np.minimum(q - lim.lower, lim.upper - q)))
            )
            steps += 1
        episode += 1
    return {"steps": steps, "episodes": episode, "worst_margin": worst, "saturated": saturated}


@pytest.mark.parametrize("env_id", KUKA_IDS)
def test_joint_tanh_keeps_urdf_limits_over_1e5_adversarial_steps(env_id):
    env = gym.make(env_id, action_type="joint_tanh").unwrapped
    try:
        out = _adversarial_rollout(env, N_STEPS, seed=16)
    finally:
        env.close()
    print(env_id, out)
    assert out["steps"] == N_STEPS
    assert out["worst_margin"] >= 0.0, out
    assert out["saturated"] == 0, out


@pytest.mark.parametrize("env_id", KUKA_IDS)
def test_cartesian_residual_keeps_urdf_limits(env_id):
    env = gym.make(env_id).unwrapped
    try:
        out = _adversarial_rollout(env, 6 * env.n_steps, seed=3)
    finally:
        env.close()
    assert out["worst_margin"] >= 0.0, out


@pytest.mark.parametrize("env_id", ["spil/KukaWritingVaried-v0", "spil/KukaPolishingVaried-v0"])
def test_varied_rl_ids_keep_urdf_limits_at_their_registered_defaults(env_id):
    """The RL ids act at 20 Hz with 1 m/s of residual velocity per unit action: 20,000
    adversarial steps are 2.4e5 physics ticks, more simulated time than the 10^5 steps at
    120 Hz above. Their residual can ask for more than the effort limits (reported as
    saturation, not asserted away); the limits must hold regardless."""
    env = gym.make(env_id).unwrapped
    try:
        out = _adversarial_rollout(env, 20_000, seed=5)
    finally:
        env.close()
    print(env_id, out)
    assert out["steps"] == 20_000
    assert out["worst_margin"] >= 0.0, out


def test_the_guard_acts_and_holds_when_the_arm_is_driven_at_a_limit():
    """Without the controller's band (a raw torque push towards the limit of joint 5), the
    guard alone stops the joint before ``upper - margin``; without it pybullet lets it through."""
    env = gym.make("spil/KukaWriting-v0").unwrapped
    try:
        env.reset()
        robot = env.robot
        j = 5
        worst_guarded = np.inf
        active = 0
        for _ in range(480):
            q, dq = robot.joint_state()
            m, b = robot.mass_matrix(q), robot.bias_torques(q, dq)
            tau = b.copy()
            tau[j] += 100.0  # 100 N m towards the upper limit
            robot.send(robot.guard.torques(tau, q, dq, m, b).tolist())
            env.sim.step()
            active += robot.guard.active
            worst_guarded = min(worst_guarded, robot.limits.upper[j] - _pybullet_positions(env)[j])
        assert active > 0
        assert worst_guarded >= robot.guard.margin - 1e-9
        env.reset()
        worst_raw = np.inf
        for _ in range(480):
            q, dq = robot.joint_state()
            tau = robot.bias_torques(q, dq)
            tau[j] += 100.0
            robot.apply_torques(tau)  # unguarded
            env.sim.step()
            worst_raw = min(worst_raw, robot.limits.upper[j] - _pybullet_positions(env)[j])
        assert worst_raw < 0.0  # pybullet's own limit does not hold: the guard is needed
    finally:
        env.close()


def test_a_push_beyond_the_effort_limits_is_refused_and_saturation_reported():
    """Within the entry's maximum the guard is not saturated; beyond it the entry refuses
    the force, and a raw pybullet force of that size (past the entry) is reported."""
    env = gym.make("spil/KukaWriting-v0", action_type="joint_tanh").unwrapped
    try:
        env.reset()
        env.apply_external_force([0.0, 0.0, 50.0], 0.5)  # moderate: inside the guarantee
        infos = [env.step(np.zeros(7))[-1] for _ in range(60)]
        assert not any(i["joint_limit_guard_saturated"] for i in infos)
        assert min(i["joint_limit_margin"] for i in infos) > 0.0
        env.reset()
        with pytest.raises(ValueError, match="force must have a norm of at most MAX_FORCE"):
            env.apply_external_force([0.0, 3000.0, 0.0], 1.0, link=6)
        step_physics = env._step_physics

        def raw_push():  # the force at every tick, bypassing the entry
            env.sim.apply_force(env.robot.name, 6, np.array([0.0, 3000.0, 0.0]))
            step_physics()

        env._step_physics = raw_push
        infos = [env.step(np.zeros(7))[-1] for _ in range(120)]
        assert any(i["joint_limit_guard_saturated"] for i in infos)
    finally:
        env.close()


# ------------------------------------------------------------------ the barrier itself
def _semi_implicit(guard, q, dq, m, tau, bias, dt):
    """pybullet's integrator for a fixed-base multibody: velocity first, then position."""
    tau = guard.torques(tau, q, dq, m, bias)
    dq = dq + dt * np.linalg.solve(m, tau - bias)
    return q + dt * dq, dq


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    torque_scale=st.sampled_from([1.0, 1e2, 1e4, 1e8]),
    inertia_scale=st.sampled_from([1e-3, 1.0, 10.0]),
)
def test_barrier_never_crosses_its_edge_without_saturation(seed, torque_scale, inertia_scale):
    """A coupled 4-joint system under random huge torques, integrated as pybullet does:
    whenever the guard is not saturated, ``q`` stays within ``[lower + m, upper - m]``."""
    rng = np.random.default_rng(seed)
    n, dt = 4, 1.0 / 240.0
    lower, upper = -np.ones(n), np.ones(n)
    a = rng.normal(size=(n, n))
    m = inertia_scale * (a @ a.T + n * np.eye(n))
    guard = JointLimitGuard(lower, upper, np.full(n, np.inf), dt, margin=0.05)
    q, dq = rng.uniform(-0.9, 0.9, n), np.zeros(n)
    bias = np.zeros(n)
    for _ in range(300):
        tau = torque_scale * rng.normal(size=n)
        q, dq = _semi_implicit(guard, q, dq, m, tau, bias, dt)
        assert not guard.saturated
        assert np.all(q <= upper - 0.05 + 1e-9) and np.all(q >= lower + 0.05 - 1e-9)


def test_barrier_bounds_and_validation():
    guard = JointLimitGuard(-np.ones(2), np.ones(2), np.full(2, 10.0), 0.01, margin=0.1)
    v_min, v_max = guard.velocity_bounds(np.array([0.9, -0.9]))
    # at the edge the bound is zero; beyond it the joint is sent back
    np.testing.assert_allclose([v_max[0], v_min[1]], [0.0, 0.0], atol=1e-12)
    v_min, v_max = guard.velocity_bounds(np.array([0.95, 0.0]))
    assert v_max[0] == pytest.approx(-0.05 / (2 * 0.01))
    # far away the braking curve sqrt(2 a s) is the bound
    assert v_max[1] == pytest.approx(np.sqrt(2 * 20.0 * 0.9))
    with pytest.raises(ValueError, match="margin"):
        JointLimitGuard(-np.ones(2), np.ones(2), np.ones(2), 0.01, margin=1.5)
    with pytest.raises(ValueError, match="deceleration"):
        JointLimitGuard(-np.ones(2), np.ones(2), np.ones(2), 0.01, deceleration=0.0)
