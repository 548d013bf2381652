"""The one disturbance entry (spil.envs.core.disturbances): its maxima and checks, the
push's closed form, the joint limits under disturbances at the maxima (a short run of
scripts/benchmark_disturbances.py), and copies replaying disturbances."""

from __future__ import annotations

import copy
import importlib.util
import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import spil.envs  # noqa: F401  (registers the ids)
from spil.envs.core.disturbances import (
    MAX_FORCE,
    MAX_VELOCITY_CHANGE,
    check_force,
    check_velocity_change,
    impulse_force,
)

ROOT = Path(__file__).resolve().parents[1]


def _script():
    path = ROOT / "scripts" / "benchmark_disturbances.py"
    spec = importlib.util.spec_from_file_location("benchmark_disturbances", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def test_the_maxima_and_what_is_refused():
    assert check_force([0.0, 0.0, MAX_FORCE]).tolist() == [0.0, 0.0, MAX_FORCE]
    assert np.linalg.norm(check_velocity_change(np.full(3, MAX_VELOCITY_CHANGE / 3**0.5))) == (
        pytest.approx(MAX_VELOCITY_CHANGE)
    )
    with pytest.raises(ValueError, match="force must have a norm of at most MAX_FORCE = 150 N"):
        check_force([0.0, 0.0, MAX_FORCE * 1.001])
    with pytest.raises(ValueError, match=r"at most MAX_VELOCITY_CHANGE = 0.2 m/s"):
        check_velocity_change([0.21, 0.0, 0.0])
    with pytest.raises(ValueError, match="NaN or inf"):
        check_force([np.inf, 0.0, 0.0])
    with pytest.raises(ValueError, match="velocity_change contains NaN"):
        check_velocity_change([np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="MAX_FORCE"):
        check_force([1e308, 1e308, 0.0])  # no overflow to a silent inf


def test_the_entry_refuses_bad_calls_and_queues_nothing():
    env = gym.make("spil/KukaWriting-v0").unwrapped
    try:
        env.reset(seed=0)
        bad = [
            ({}, "exactly one of force"),
            ({"force": [0, 0, 1], "velocity_change": [0, 0, 0.1]}, "exactly one of force"),
            ({"force": [0, 0, 1]}, "a force needs a duration"),
            ({"velocity_change": [0, 0, 0.1], "duration": 0.1}, "duration, link and position"),
            ({"velocity_change": [0, 0, 0.1], "link": 3}, "duration, link and position"),
            ({"velocity_change": [0, 0, 1.0]}, "MAX_VELOCITY_CHANGE"),
            ({"velocity_change": [0, np.nan, 0]}, "velocity_change contains NaN"),
            ({"force": [0, 0, 200.0], "duration": 0.1}, "MAX_FORCE"),
            ({"force": [0, 0, 10.0], "duration": np.nan}, "duration"),
        ]
        for kwargs, message in bad:
            with pytest.raises(ValueError, match=message):
                env.apply_disturbance(**kwargs)
        assert env._external == []
        with pytest.raises(TypeError, match="positional argument"):
            env.apply_disturbance([0, 0, 1.0], 0.1)  # keywords only
    finally:
        env.close()


def test_the_impulse_changes_the_tool_velocity_by_dv_in_closed_form():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(7, 7))
    m = a @ a.T + 7 * np.eye(7)
    jac = rng.normal(size=(3, 7))
    dv, dt = rng.normal(size=3), 1.0 / 240.0
    f = impulse_force(jac, m, dv, dt)
    # one tick of F at the tool: dq_dot = dt M^-1 J^T F, and J dq_dot = dv
    np.testing.assert_allclose(jac @ np.linalg.solve(m, dt * jac.T @ f), dv, rtol=1e-10)


def test_a_push_on_the_free_arm_changes_the_tool_velocity_by_dv():
    """The arm lifted off the board and held by its gravity torques only: one tick of the
    push's impulse changes the tool velocity by ``dv`` (up to the tick's gravity/Coriolis
    mismatch, well under 1 %)."""
    env = gym.make("spil/KukaWriting-v0").unwrapped
    try:
        env.reset(seed=0)
        robot = env.robot
        q = robot.home.copy()
        robot.set_joint_positions(q)
        assert robot.tool_position()[2] > 0.25  # clear of the board
        dv = np.array([0.08, -0.12, 0.1])
        _, _, jac = robot.tool_kinematics()
        v0 = jac[:3] @ robot.joint_state()[1]
        env.apply_disturbance(velocity_change=dv)
        q, dq = robot.joint_state()
        robot.apply_torques(robot.bias_torques(q, dq))
        env._tick()
        q, dq = robot.joint_state()
        v1 = robot.tool_kinematics()[2][:3] @ dq
        np.testing.assert_allclose(v1 - v0, dv, atol=0.01 * np.linalg.norm(dv))
        assert env._external == []  # a push acts once
    finally:
        env.close()


def test_copies_replay_the_disturbances():
    env = gym.make("spil/KukaPolishing-v0").unwrapped
    try:
        env.reset(seed=0)
        env.step(np.zeros(3))
        env.apply_disturbance(velocity_change=[0.0, 0.15, 0.1])
        env.apply_disturbance(force=[0.0, 0.0, 100.0], duration=0.1)
        env.step(np.zeros(3))
        clone = copy.deepcopy(env)
        try:
            for _ in range(10):
                np.testing.assert_array_equal(clone.step(np.zeros(3))[0], env.step(np.zeros(3))[0])
        finally:
            clone.close()
    finally:
        env.close()


def test_joint_limits_hold_under_disturbances_at_the_maxima():
    """A short run of the committed 10^5-step benchmark: held box-edge joint actions and a
    disturbance at the maximum every third step on average."""
    out = _script().rollout("spil/KukaWriting-v0", 1500, 0.3, 7, action_type="joint_tanh")
    assert out["pushes"] > 100 and out["forces"] > 20, out
    assert out["violations"] == 0 and out["worst_margin_rad"] >= 0.0, out


@pytest.mark.parametrize(
    ("name", "n_cases", "steps"),
    [("benchmark_disturbances", 2, 100_000), ("benchmark_disturbances_families", 2, 10_000)],
)
def test_the_committed_benchmark_has_no_violation(name, n_cases, steps):
    """The thesis ids with joint actions (10^5 steps each), and the
    disturbance family's hard levels (10^4 steps each, 1.2e5 physics ticks at 20 Hz)."""
    report = json.loads((ROOT / "results" / f"{name}.json").read_text())
    assert report["max_force_n"] == MAX_FORCE
    assert report["max_velocity_change_m_s"] == MAX_VELOCITY_CHANGE
    assert report["kinds"] == ["push", "force"] and report["violations"] == 0
    assert len(report["envs"]) == n_cases
    for case, out in report["envs"].items():
        assert out["steps"] == steps, case
        assert out["violations"] == 0 and out["worst_margin_rad"] >= 0.0, case
        assert out["pushes"] > steps / 100 and out["forces"] > steps / 200, case
