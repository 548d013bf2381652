"""Controllers and quaternion helpers against scipy, and the arm's kinematics against finite
differences and the URDF.

Budget: about 4 s.
"""

import xml.etree.ElementTree as ET

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from spil.envs.core.control import (
    JointServoController,
    PassiveDSController,
    PassiveDSGains,
    damping_matrix,
    frame_quaternion,
    matrix_quaternion,
    rotation_error,
    slerp,
)
from spil.envs.core.sim import BulletSim
from spil.envs.kuka.robot import KUKA_HOME, KukaIiwa, tool_urdf_path

RNG = np.random.default_rng(0)


def _random_quats(n):
    return Rotation.random(n, random_state=1).as_quat()  # (x, y, z, w)


def _same_rotation(q1, q2, atol=1e-10):
    return abs(abs(float(np.dot(q1, q2))) - 1.0) < atol


def test_matrix_quaternion_matches_scipy():
    for q in _random_quats(50):
        r = Rotation.from_quat(q).as_matrix()
        assert _same_rotation(matrix_quaternion(r), q)


def test_frame_quaternion_has_the_requested_axes():
    for _ in range(30):
        z = RNG.normal(size=3)
        hint = RNG.normal(size=3)
        r = Rotation.from_quat(frame_quaternion(z, hint)).as_matrix()
        np.testing.assert_allclose(r[:, 2], z / np.linalg.norm(z), atol=1e-12)
        x_expected = hint - (hint @ r[:, 2]) * r[:, 2]
        np.testing.assert_allclose(r[:, 0], x_expected / np.linalg.norm(x_expected), atol=1e-12)
    # hint parallel to z still gives a proper frame
    r = Rotation.from_quat(frame_quaternion([0, 0, 1.0], [0, 0, 2.0])).as_matrix()
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)


def test_slerp_matches_scipy():
    qs = _random_quats(20)
    for q0, q1 in zip(qs[:-1], qs[1:]):
        for w in (0.0, 0.3, 0.9, 1.0):
            ref = Slerp([0, 1], Rotation.from_quat([q0, q1]))([w]).as_quat()[0]
            assert _same_rotation(slerp(q0, q1, w), ref, atol=1e-9)


def test_rotation_error_is_the_world_rotation_vector():
    qs = _random_quats(20)
    for q_ref, q in zip(qs[:-1], qs[1:]):
        ref = (Rotation.from_quat(q_ref) * Rotation.from_quat(q).inv()).as_rotvec()
        np.testing.assert_allclose(rotation_error(q_ref, q), ref, atol=1e-10)


def test_damping_matrix_eigenstructure():
    g = PassiveDSGains(d1=250.0, d2=150.0)
    v = np.array([0.03, -0.01, 0.02])
    d = damping_matrix(v, g)
    np.testing.assert_allclose(d, d.T)
    np.testing.assert_allclose(d @ v, 250.0 * v, rtol=1e-12, atol=1e-15)  # eigenvector v
    ortho = np.cross(v, [1.0, 0.0, 0.0])
    np.testing.assert_allclose(d @ ortho, 150.0 * ortho, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(damping_matrix(np.zeros(3), g), 150.0 * np.eye(3))
    assert np.all(np.linalg.eigvalsh(damping_matrix(1e-5 * v, g)) > 0)


def _random_arm_state(n=7):
    a = RNG.normal(size=(n, n))
    mass = a @ a.T + n * np.eye(n)
    jac = RNG.normal(size=(6, n))
    return RNG.normal(size=n), RNG.normal(size=n), jac, mass, RNG.normal(size=n)


def test_implicit_damping_tends_to_the_continuous_law():
    """dt -> 0: tau -> J^T (D xi_d - D J_v dq) + rotational PD + null-space PD + b."""
    g = PassiveDSGains()
    q, dq, jac, mass, bias = _random_arm_state()
    xd = np.array([0.02, -0.01, 0.03])
    quat = np.array([0.0, 0.0, 0.0, 1.0])
    target = frame_quaternion([0.1, 0.0, 1.0], [1.0, 0.0, 0.0])
    ctl = PassiveDSController(g, np.zeros(7), dt=1e-9)
    ctl.reset(target)  # reference already at the target: the slerp step is exact
    tau = ctl.torques(q, dq, jac, mass, bias, xd, quat, target)
    d = damping_matrix(xd, g)
    err = rotation_error(target, quat)
    jjt = jac @ jac.T + 1e-4 * np.eye(6)
    null_t = np.eye(7) - jac.T @ np.linalg.solve(jjt, jac)
    expected = (
        jac[:3].T @ (d @ (xd - jac[:3] @ dq))
        + jac[3:].T @ (g.k_rot * err - g.d_rot * (jac[3:] @ dq))
        + null_t @ (-g.k_null * q - g.d_null * dq)
        + bias
    )
    np.testing.assert_allclose(tau, expected, rtol=1e-5, atol=1e-6)


def test_implicit_damping_dissipates_on_a_light_mass():
    """A unit-Jacobian point mass of 0.05 kg under d = 250 N s/m at 240 Hz: explicit Euler
    diverges (d dt / m = 21), the implicit law decays monotonically."""
    g = PassiveDSGains(d1=250.0, d2=250.0, k_rot=0.0, d_rot=0.0, k_null=0.0, d_null=0.0)
    n, m, dt = 6, 0.05, 1.0 / 240.0
    jac = np.eye(6, n)
    ctl = PassiveDSController(g, np.zeros(n), dt=dt)
    quat = np.array([0.0, 0.0, 0.0, 1.0])
    ctl.reset(quat)
    dq = np.array([1.0, -0.5, 0.2, 0.0, 0.0, 0.0])
    speeds = []
    for _ in range(50):
        tau = ctl.torques(np.zeros(n), dq, jac, m * np.eye(n), np.zeros(n), np.zeros(3), quat, quat)
        dq = dq + dt * tau / m
        speeds.append(np.linalg.norm(dq))
    assert np.all(np.diff(speeds) <= 0) and speeds[-1] < 1e-3


def test_joint_servo_never_commands_out_of_the_band():
    lower, upper = -np.ones(3), np.ones(3)
    servo = JointServoController(lower, upper)
    mass = np.eye(3)
    for q in (np.full(3, 0.999), np.full(3, 1.0), np.full(3, -1.0)):
        tau = servo.torques(q, np.zeros(3), 10 * np.sign(q), 5 * np.sign(q), mass, np.zeros(3))
        # at (or beyond) the edge the commanded velocity points back inside or is zero
        assert np.all(tau * np.sign(q) <= servo.kd * servo.kv * 1e-3 + 1e-12)


# ------------------------------------------------------------------------ the arm
@pytest.fixture(scope="module")
def arm():
    sim = BulletSim()
    robot = KukaIiwa(sim, "marker")
    yield sim, robot
    sim.close()


def test_limits_are_read_from_the_urdf(arm):
    _, robot = arm
    root = ET.parse(tool_urdf_path("marker")).getroot()
    joints = [j for j in root.iter("joint") if j.get("type") == "revolute"]
    lower = [float(j.find("limit").get("lower")) for j in joints]
    upper = [float(j.find("limit").get("upper")) for j in joints]
    assert [j.get("name") for j in joints] == robot.joint_names
    np.testing.assert_array_equal(robot.limits.lower, lower)
    np.testing.assert_array_equal(robot.limits.upper, upper)


def test_jacobian_matches_finite_differences(arm):
    _, robot = arm
    q0 = KUKA_HOME + RNG.uniform(-0.3, 0.3, 7)
    robot.set_joint_positions(q0)
    _, _, jac = robot.tool_kinematics()
    # pybullet reports link poses in single precision (~5e-8 m), so the step must be large;
    # the five-point stencil keeps the truncation error at O(h^4) ~ 1e-8.
    h = 1e-2
    fd = np.empty((3, 7))
    for i in range(7):
        e = np.zeros(7)
        e[i] = h
        pts = []
        for k in (2, 1, -1, -2):
            robot.set_joint_positions(q0 + k * e)
            pts.append(robot.tool_position())
        fd[:, i] = (-pts[0] + 8 * pts[1] - 8 * pts[2] + pts[3]) / (12 * h)
    np.testing.assert_allclose(jac[:3], fd, atol=1e-5)


def test_inverse_kinematics_is_exact(arm):
    _, robot = arm
    target = np.array([0.5, 0.1, 0.25])
    quat = frame_quaternion([0, 0, -1.0], [-1.0, 0, 0])
    q, err = robot.inverse_kinematics(target, quat)
    assert err < 1e-6
    np.testing.assert_allclose(robot.tool_position(), target, atol=1e-6)
    assert np.all(q > robot.limits.lower) and np.all(q < robot.limits.upper)


def test_gravity_compensation_holds_the_arm_still(arm):
    sim, robot = arm
    robot.set_joint_positions(KUKA_HOME)
    for _ in range(240):
        q, dq = robot.joint_state()
        robot.apply_torques(robot.bias_torques(q, dq))
        sim.step()
    np.testing.assert_allclose(robot.joint_state()[0], KUKA_HOME, atol=1e-8)
