"""iCub model, numpy chain kinematics against pybullet, closed-loop null-space IK, and the
regularised covariance propagation of eq. (10.4). Budget: < 10 s."""

import numpy as np
import pytest

from spil._util.linalg import is_spd
from spil.envs.core.sim import BulletSim
from spil.envs.icub.ik import NullSpaceIK, inverse3, null_space_covariance, null_space_precision
from spil.envs.icub.robot import (
    ALL_CHAIN_JOINTS,
    DEFAULT_ACTIVE_JOINTS,
    NATURAL_POSE,
    ICubBody,
    PybulletHandKinematics,
    hand_kinematics,
    natural_configuration,
)


@pytest.fixture(scope="module")
def world():
    sim = BulletSim()
    body = ICubBody(sim, ALL_CHAIN_JOINTS)
    yield sim, body
    sim.close()


def test_model_loads_merged_with_urdf_limits(world):
    sim, body = world
    assert sim.client.getNumJoints(body.body_id) == 32  # 212 links merged
    kin = hand_kinematics(ALL_CHAIN_JOINTS)
    np.testing.assert_allclose(body.lower, kin.lower)
    np.testing.assert_allclose(body.upper, kin.upper)
    q0 = natural_configuration(ALL_CHAIN_JOINTS)
    assert np.all((q0 > kin.lower) & (q0 < kin.upper))
    # The all-zero pose is outside the elbow's range, hence the natural pose.
    elbow = ALL_CHAIN_JOINTS.index("r_elbow")
    assert kin.lower[elbow] > 0


@pytest.mark.parametrize("joints", [DEFAULT_ACTIVE_JOINTS, ALL_CHAIN_JOINTS])
def test_numpy_kinematics_match_pybullet(world, joints):
    sim, _ = world
    body = ICubBody(sim, joints, name=f"icub_{len(joints)}")
    ref = PybulletHandKinematics(body)
    ours = hand_kinematics(joints)
    rng = np.random.default_rng(0)
    for _ in range(10):
        q = rng.uniform(ours.lower, ours.upper)
        x_ref, j_ref = ref.forward(q)
        x, j = ours.forward(q)
        np.testing.assert_allclose(x, x_ref, atol=1e-6)  # pybullet stores frames in float32
        np.testing.assert_allclose(j, j_ref, atol=1e-9)
        # The Jacobian is the derivative of the position (central differences).
        eps = 1e-6
        steps = eps * np.eye(len(q))
        fd = np.array([ours.position(q + e) - ours.position(q - e) for e in steps]).T / (2 * eps)
        np.testing.assert_allclose(j, fd, atol=1e-8)


def test_frozen_joints_follow_the_given_pose():
    pose = dict(NATURAL_POSE, r_wrist_pitch=0.3)
    seven = hand_kinematics(DEFAULT_ACTIVE_JOINTS, pose)
    ten = hand_kinematics(ALL_CHAIN_JOINTS)
    q7 = natural_configuration()
    q10 = np.r_[q7, 0.0, 0.3, 0.0]
    np.testing.assert_allclose(seven.position(q7), ten.position(q10), atol=1e-14)
    with pytest.raises(ValueError, match="kinematic order"):
        hand_kinematics(("r_elbow", "torso_pitch"))
    with pytest.raises(ValueError, match="subset"):
        hand_kinematics(("l_elbow",))


def test_inverse3():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(3, 7))
    g = a @ a.T
    inv, det = inverse3(g)
    np.testing.assert_allclose(inv, np.linalg.inv(g), rtol=1e-10)
    assert det == pytest.approx(np.linalg.det(g))
    for bad in (np.zeros((3, 3)), np.diag([1.0, 1.0, -1.0]), np.full((3, 3), np.nan)):
        with pytest.raises(FloatingPointError, match="gram must be SPD"):
            inverse3(bad)


def test_regularised_covariance_keeps_cartesian_part_and_fills_null_space():
    kin = hand_kinematics()
    rng = np.random.default_rng(2)
    q = rng.uniform(kin.lower, kin.upper, size=(5, 7))
    jac = np.array([kin.forward(qi)[1] for qi in q])
    a = rng.normal(size=(5, 3, 3)) * 0.01
    sigma_x = a @ np.swapaxes(a, 1, 2) + 1e-5 * np.eye(3)
    sigma_n = 0.1
    cov = null_space_covariance(jac, sigma_x, sigma_n)
    assert is_spd(cov)
    # Literal (10.4) is singular: rank 3 of 7, so its KL would be infinite.
    pinv = np.linalg.pinv(jac)
    literal = pinv @ sigma_x @ np.swapaxes(pinv, 1, 2)
    assert np.all(np.linalg.matrix_rank(literal, tol=1e-12) == 3)
    # The Cartesian covariance is untouched: J Sigma^C J^T = Sigma_x.
    np.testing.assert_allclose(jac @ cov @ np.swapaxes(jac, 1, 2), sigma_x, atol=1e-12)
    # The null space carries exactly sigma_n^2 in every direction.
    proj = np.eye(7) - pinv @ jac
    np.testing.assert_allclose(proj @ cov @ proj, sigma_n**2 * proj, atol=1e-12)
    # Closed-form precision and log-determinant.
    logdet_x = np.linalg.slogdet(sigma_x)[1]
    prec, logdet = null_space_precision(jac, np.linalg.inv(sigma_x), logdet_x, sigma_n)
    np.testing.assert_allclose(prec @ cov, np.broadcast_to(np.eye(7), cov.shape), atol=1e-8)
    np.testing.assert_allclose(logdet, np.linalg.slogdet(cov)[1], rtol=1e-10)
    with pytest.raises(ValueError, match="null_std"):
        null_space_covariance(jac, sigma_x, 0.0)


@pytest.mark.parametrize("space", ["plain", "tanh"])
def test_ik_tracks_and_null_motion_does_not_move_the_hand(space):
    kin = hand_kinematics()
    ik = NullSpaceIK(kin, space)
    q0 = natural_configuration()
    z = ik.to_internal(q0)
    x, jac = kin.forward(ik.to_joint(z))
    x_start = x.copy()
    rng = np.random.default_rng(3)
    for _ in range(50):
        z, q, x, jac, _ = ik.step(z, x, jac, x_start, rng.uniform(-0.5, 0.5, 7), 0.1)
        assert np.linalg.norm(x - x_start) < ik.tol
    assert np.linalg.norm(q - q0) > 0.1  # the posture did move
    target = x_start + np.array([0.03, -0.02, 0.04])
    q, x = ik.solve(q0, target)
    assert np.linalg.norm(x - target) < ik.tol


def test_tanh_ik_respects_limits_under_huge_null_commands():
    kin = hand_kinematics()
    ik = NullSpaceIK(kin, "tanh")
    z = ik.to_internal(natural_configuration())
    x, jac = kin.forward(ik.to_joint(z))
    target = x.copy()
    rng = np.random.default_rng(4)
    for _ in range(200):
        z, q, x, jac, _ = ik.step(z, x, jac, target, rng.choice([-1e6, 1e6], 7), 0.1)
        assert np.all((q > kin.lower) & (q < kin.upper))
        assert np.all(np.isfinite(q))
    with pytest.raises(ValueError, match="joint_space"):
        NullSpaceIK(kin, "joint")
