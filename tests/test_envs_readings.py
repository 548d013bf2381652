"""The reading array and the compiled geometry equal what they stand for.

``ArmRobot.read_*`` must put pybullet's own numbers (the ones ``joint_state``,
``tool_kinematics``, ``mass_matrix`` and ``bias_torques`` return) at the offsets of
``ReadingLayout``; the compiled contact geometry must equal the tasks' Python methods; the
compiled step outcome must equal the numpy step's observation and info.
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
from spil.envs.core.readings import ReadingLayout, packer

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


def test_packer_writes_rows_in_order_and_checks_lengths():
    buf = bytearray(8 * 10)
    view = np.frombuffer(buf)
    pack = packer(2, [(0, 2), (2, 3)])
    pack(buf, (1.0, 2.0), ((3.0, 4.0, 5.0), (6.0, 7.0, 8.0)))
    np.testing.assert_array_equal(view, [0, 0, 1, 2, 3, 4, 5, 6, 7, 8])
    with pytest.raises(struct.error):
        pack(buf, (1.0,), ((3.0, 4.0, 5.0), (6.0, 7.0, 8.0)))
    with pytest.raises(ValueError, match="blocks"):
        packer(0, [(0, 0)])
    with pytest.raises(ValueError, match="offset"):
        packer(-1, [(0, 1)])


@pytest.mark.parametrize("env_id", IDS)
def test_readings_equal_the_robot_queries(env_id):
    env = gym.make(env_id)
    try:
        env.reset(seed=0)
        u = env.unwrapped
        rng = np.random.default_rng(1)
        for _ in range(5):
            env.step(rng.uniform(-1, 1, env.action_space.shape))
        robot, lay, n = u.robot, u.robot.layout, u.robot.n_joints
        q, dq = robot.joint_state()
        x, quat, jac = robot.tool_kinematics(q)
        m, b = robot.mass_matrix(q), robot.bias_torques(q, dq)
        robot.read_dynamics()
        r = robot.reading.copy()
        np.testing.assert_array_equal(r[lay.q : lay.q + n], q)
        np.testing.assert_array_equal(r[lay.dq : lay.dq + n], dq)
        np.testing.assert_array_equal(r[lay.quaternion : lay.quaternion + 4], quat)
        np.testing.assert_array_equal(r[lay.jacobian : lay.mass].reshape(6, n), jac)
        np.testing.assert_array_equal(r[lay.mass : lay.bias].reshape(n, n), m)
        np.testing.assert_array_equal(r[lay.bias : lay.bias + n], b)
        np.testing.assert_allclose(robot.reading_tool_point(), x, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(robot.reading_tool_point(), robot.tool_position())
        np.testing.assert_array_equal(
            kernels.tool_point(robot.reading, n, robot.tool_offset), robot.tool_position()
        )
        robot.reading[:] = 0.0
        robot.read_pose()
        np.testing.assert_array_equal(robot.reading[: lay.jacobian], r[: lay.jacobian])
        robot.reading[:] = 0.0
        assert robot.read_kinematics() == (q.tolist(), dq.tolist())
        np.testing.assert_array_equal(robot.reading[: lay.mass], r[: lay.mass])
        robot.read_mass_bias(q.tolist(), dq.tolist())
        np.testing.assert_array_equal(robot.reading, r)
    finally:
        env.close()


points = st.tuples(*[st.floats(-2.0, 2.0, allow_nan=False)] * 3)


@pytest.mark.parametrize(
    "env_id", IDS + ("spil/KukaPolishingVaried-v0", "spil/KukaWritingVaried-v0")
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
def test_compiled_outcome_equals_the_numpy_outcome(monkeypatch, env_id, action_type):
    """Each step of a seeded episode: the compiled outcome against the numpy one, in the
    same state (``_step_outcome`` reads the same pybullet state again)."""
    env = gym.make(env_id, action_type=action_type)
    try:
        u = env.unwrapped
        env.reset(seed=0)
        rng = np.random.default_rng(5)
        for _ in range(40):
            a = rng.uniform(-1.5, 1.5, env.action_space.shape)
            obs, reward, _, _, info = env.step(a)
            # the numpy outcome of the same step, from the same state and step index (its
            # success update repeats the same condition)
            u._guard_saturated = info["joint_limit_guard_saturated"]
            obs2, reward2, _, _, info2 = u._step_outcome(u.k)
            np.testing.assert_allclose(obs, obs2, rtol=2e-7, atol=0)
            assert reward == pytest.approx(reward2, rel=1e-12, abs=1e-12)
            for key, value in info.items():
                np.testing.assert_allclose(value, info2[key], rtol=1e-12, atol=1e-15, err_msg=key)
    finally:
        env.close()


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("action_type", ["cartesian_residual", "joint_tanh"])
def test_a_task_without_compiled_geometry_gives_the_same_episode(monkeypatch, env_id, action_type):
    """A surface the compiled ticks do not know (``compiled_geometry`` is ``None``) runs
    through the task's Python geometry and the numpy step outcome: the same episode."""

    def run(geometry_known: bool) -> list[np.ndarray]:
        env = gym.make(env_id, action_type=action_type)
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
            assert env.unwrapped._geometry is None or geometry_known
            return out
        finally:
            env.close()

    for got, want in zip(run(False), run(True), strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
