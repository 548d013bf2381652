"""The reading array and the compiled geometry equal what they stand for.

``ArmRobot.read_*`` must put pybullet's own numbers (those of ``getJointStates``,
``getLinkState``, ``calculateJacobian``, ``calculateMassMatrix`` and
``calculateInverseDynamics``, and the model queries ``mass_matrix`` and ``bias_torques``)
at the offsets of ``ReadingLayout``; the compiled contact geometry must equal the tasks'
Python methods; the compiled step outcome must equal the numpy step's observation and info.
"""

from __future__ import annotations

import struct

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import spil.envs  # noqa: F401  (registers the ids)
from spil.envs.core import geometry
from spil.envs.core.readings import Reading, ReadingLayout

kernels = pytest.importorskip("spil.envs.core._tick_kernels")

IDS = ("spil/KukaWriting-v0", "spil/KukaPolishing-v0")


def test_layout_offsets_tile_the_array():
    lay = ReadingLayout(7)
    blocks = [
        (lay.q, 7),
        (lay.dq, 7),
        (lay.position, 3),
        (lay.quaternion, 4),
        (lay.jacobian, 42),
        (lay.mass, 49),
        (lay.bias, 7),
    ]
    start = 0
    for offset, length in blocks:
        assert offset == start
        start += length
    assert lay.size == start == 119
    with pytest.raises(ValueError, match="n must be"):
        ReadingLayout(0)


def test_packing_writes_rows_in_order_and_checks_lengths():
    r = Reading(2)  # 2 joints: 4 + 7 + 12 + 4 + 2 floats
    lay = r.layout
    assert lay.size == r.array.shape[0] == 29
    q, dq, p, o = (1.0, 2.0), (3.0, 4.0), (5.0, 6.0, 7.0), (8.0, 9.0, 10.0, 11.0)
    lin = ((12.0, 13.0), (14.0, 15.0), (16.0, 17.0))
    ang = ((18.0, 19.0), (20.0, 21.0), (22.0, 23.0))
    m, b = ((24.0, 25.0), (26.0, 27.0)), (28.0, 29.0)
    r.pack_dynamics(q, dq, p, o, lin, ang, m, b)
    np.testing.assert_array_equal(r.array, np.arange(1.0, 30.0))
    np.testing.assert_array_equal(r.jacobian, np.arange(12.0, 24.0).reshape(6, 2))
    np.testing.assert_array_equal(r.mass, [[24.0, 25.0], [26.0, 27.0]])
    r.array[:] = 0.0
    r.pack_pose(q, dq, p, o)
    r.pack_jacobian(lin, ang)
    r.pack_mass_bias(m, b)
    np.testing.assert_array_equal(r.array, np.arange(1.0, 30.0))
    r.pack_joints((-1.0, -2.0), (-3.0, -4.0))
    np.testing.assert_array_equal(r.array[:5], [-1.0, -2.0, -3.0, -4.0, 5.0])
    copies = r.arrays()
    copies[0][:] = 7.0
    assert r.q[0] == -1.0  # copies, not views
    with pytest.raises(struct.error):
        r.pack_joints((1.0,), (2.0, 3.0))
    with pytest.raises(struct.error):
        r.pack_mass_bias(((1.0, 2.0), (3.0,)), b)
    with pytest.raises(ValueError):  # a Jacobian has three linear rows
        r.pack_jacobian(lin[:2], ang)


@pytest.mark.parametrize("env_id", IDS)
def test_readings_equal_the_pybullet_queries(env_id):
    env = gym.make(env_id)
    try:
        env.reset(seed=0)
        u = env.unwrapped
        rng = np.random.default_rng(1)
        for _ in range(5):
            env.step(rng.uniform(-1, 1, env.action_space.shape))
        robot, n = u.robot, u.robot.n_joints
        c, body, link = u.sim.client, robot.body, robot.tool_link
        states = c.getJointStates(body, robot.joint_indices)
        q, dq = [s[0] for s in states], [s[1] for s in states]
        st = c.getLinkState(body, link, computeForwardKinematics=1)
        zero = [0.0] * n
        lin, ang = c.calculateJacobian(body, link, robot.tool_offset.tolist(), q, zero, zero)
        m = c.calculateMassMatrix(body, q)
        b = c.calculateInverseDynamics(body, q, dq, [0.0] * n)
        robot.read_dynamics()
        r = robot.reading
        full = r.array.copy()
        np.testing.assert_array_equal(r.q, q)
        np.testing.assert_array_equal(r.dq, dq)
        np.testing.assert_array_equal(r.position, st[4])
        np.testing.assert_array_equal(r.quaternion, st[5])
        np.testing.assert_array_equal(r.jacobian, np.array(lin + ang))
        np.testing.assert_array_equal(r.mass, m)
        np.testing.assert_array_equal(r.bias, b)
        np.testing.assert_array_equal(r.mass, robot.mass_matrix(np.array(q)))
        np.testing.assert_array_equal(r.bias, robot.bias_torques(np.array(q), np.array(dq)))
        # the tool point: the link position plus the rotated offset (a rotation by hand)
        qx, qy, qz, qw = st[5]
        rot = np.array(
            [
                [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
                [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
                [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)],
            ]
        )
        want = np.array(st[4]) + rot @ robot.tool_offset
        np.testing.assert_allclose(robot.tool_point(), want, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(robot.tool_point(), robot.tool_position())
        np.testing.assert_array_equal(
            kernels.tool_point(r.array, n, robot.tool_offset), robot.tool_position()
        )
        lay = r.layout
        r.array[:] = 0.0
        robot.read_pose()
        np.testing.assert_array_equal(r.array[: lay.jacobian], full[: lay.jacobian])
        r.array[:] = 0.0
        assert robot.read_kinematics() == (q, dq)
        np.testing.assert_array_equal(r.array[: lay.mass], full[: lay.mass])
        robot.read_mass_bias(q, dq)
        np.testing.assert_array_equal(r.array, full)
        r.array[:] = 0.0
        assert robot.read_joints() == (q, dq)
        np.testing.assert_array_equal(r.array[: lay.position], full[: lay.position])
        x, quat, jac = robot.tool_kinematics()
        np.testing.assert_array_equal(x, robot.tool_point())
        np.testing.assert_array_equal(quat, st[5])
        np.testing.assert_array_equal(jac, np.array(lin + ang))
    finally:
        env.close()


points = st.tuples(*[st.floats(-2.0, 2.0, allow_nan=False)] * 3)


@pytest.mark.parametrize(
    "env_id", IDS + ("spil/KukaPolishingVariedDense-v0", "spil/KukaWritingVariedDense-v0")
)
@settings(max_examples=60, deadline=None)
@given(point=points, seed=st.integers(0, 2**16))
def test_compiled_contact_equals_the_task(env_id, point, seed):
    env = _env(env_id)
    env.reset(seed=seed)
    task = env.unwrapped.task
    x = np.array(point)
    geom = task.compiled_geometry()
    centre = geom[geometry.A : geometry.A + 3] + geom[geometry.OFFSET : geometry.OFFSET + 3]
    if geom[0] == geometry.SPHERE and np.linalg.norm(x - centre) < 1e-6:
        return  # the normal is undefined at the centre
    normal, target = np.empty(3), np.empty(4)
    d = kernels.contact(x, geom, normal, target)
    want_normal, want_target = task.contact_geometry(x.tolist())
    np.testing.assert_allclose(normal, want_normal, rtol=0, atol=1e-12)
    np.testing.assert_allclose(target, want_target, rtol=0, atol=1e-12)
    assert d == pytest.approx(task.signed_distance(x), abs=1e-12)


_ENVS: dict[str, gym.Env] = {}


def _env(env_id: str) -> gym.Env:
    """One env per id for the hypothesis examples (closed at the end of the session)."""
    if env_id not in _ENVS:
        _ENVS[env_id] = gym.make(env_id)
    return _ENVS[env_id]


@pytest.fixture(scope="module", autouse=True)
def _close_envs():
    yield
    for env in _ENVS.values():
        env.close()
    _ENVS.clear()


def test_geometry_builders_check_their_arguments():
    with pytest.raises(ValueError, match="normal"):
        geometry.plane([0.0, 1.0], [0, 0, 0], [0, 0, 0, 1])
    with pytest.raises(ValueError, match="offset"):
        geometry.translated(geometry.sphere([0, 0, 0], 1.0, [1, 0, 0]), [np.nan, 0, 0])
    g = geometry.translated(geometry.sphere([0, 0, 0], 1.0, [1, 0, 0]), [0.1, 0, 0])
    normal, target = np.empty(3), np.empty(4)
    assert kernels.contact(np.array([2.1, 0.0, 0.0]), g, normal, target) == pytest.approx(1.0)


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("action_type", ["cartesian_residual", "joint_tanh"])
def test_a_task_without_compiled_geometry_gives_the_same_episode(monkeypatch, env_id, action_type):
    """A surface the compiled ticks do not know (``compiled_geometry`` is ``None``) runs
    through the task's Python geometry and the numpy step outcome: the same episode (the
    compiled outcome is compared with the numpy one in ``test_envs_backends.py``)."""

    def run(geometry_known: bool) -> list[np.ndarray]:
        env = gym.make(env_id, action_type=action_type, backend="compiled")
        try:
            task = env.unwrapped.task
            if not geometry_known:
                monkeypatch.setattr(task, "compiled_geometry", lambda: None)
            obs, _ = env.reset(seed=0)
            rng = np.random.default_rng(11)
            out = [obs]
            for _ in range(60):
                obs, reward, _, _, info = env.step(rng.uniform(-1, 1, env.action_space.shape))
                out += [obs, np.array([reward]), info["tool_position"], info["joint_limit_margins"]]
            assert env.unwrapped.action_map.geometry is None or geometry_known
            return out
        finally:
            env.close()

    for got, want in zip(run(False), run(True), strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
