"""The env options (:class:`spil.envs.core.config.EnvConfig`) and the registration: every
registered id takes the keyword arguments it always took (explicit defaults change nothing),
a bad option is refused naming it, only the table's callables are ever imported, and a new
task family is a task class and a row."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import spil.envs  # noqa: F401  (registers the ids)
from spil.envs.core.config import CameraOptions, EnvConfig
from spil.envs.core.control import PassiveDSGains
from spil.envs.core.env import RobotTaskEnv
from spil.envs.core.task import RewardWeights
from spil.envs.kuka.writing import WritingTask
from spil.envs.registration import RL_ENV_IDS, TaskRow, make_task_env, register_task

# what the constructors of the KUKA ids took before they were rows, at their defaults
ENV_OPTIONS = {
    "render_mode": None,
    "action_type": "cartesian_residual",
    "duration": None,
    "control_hz": 120.0,
    "physics_hz": 240.0,
    "via_points": None,
    "gains": None,
    "push_speed": 0.01,
    "max_residual_speed": 0.05,
    "reward_weights": None,
    "render_width": None,
    "render_height": None,
    "render_target_position": None,
    "render_distance": None,
    "render_yaw": None,
    "render_pitch": None,
    "prior": "task",
}
OLD_KWARGS = {
    "spil/KukaWriting-v0": {
        "letter": "N",
        "demonstrations": None,
        "scale": 0.15,
        **ENV_OPTIONS,
    },
    "spil/KukaPolishing-v0": {"demonstrations": None, **ENV_OPTIONS},
}
for _id in RL_ENV_IDS:
    OLD_KWARGS[_id] = {
        **ENV_OPTIONS,
        "control_hz": 20.0,
        "max_residual_speed": 1.0,
        "reward_type": "sparse" if "Sparse" in _id or _id.endswith("Goal-v0") else "dense",
        "goal_conditioned": "Goal" in _id,
    }


def _steps(env, n=4):
    obs, _ = env.reset(seed=2)
    out = [obs]
    for _ in range(n):
        out.append(env.step(np.full(env.action_space.shape, 0.3))[0])
    env.close()
    return out


@pytest.mark.parametrize("env_id", list(OLD_KWARGS))
def test_every_id_takes_its_keyword_arguments_and_explicit_defaults_change_nothing(env_id):
    got = _steps(gym.make(env_id, **OLD_KWARGS[env_id]))
    want = _steps(gym.make(env_id))
    for a, b in zip(got, want, strict=True):
        if isinstance(a, dict):
            for key in a:
                np.testing.assert_array_equal(a[key], b[key])
        else:
            np.testing.assert_array_equal(a, b)


def test_the_options_reach_the_env():
    env = gym.make(
        "spil/KukaWriting-v0",
        letter="S",
        action_type="joint_tanh",
        duration=0.5,
        control_hz=60.0,
        gains=PassiveDSGains(d1=310.0),
        push_speed=0.0,
        reward_weights=RewardWeights(via_point=10.0),
        backend="python",
        render_width=64,
    ).unwrapped
    try:
        assert env.task.letter == "Sshape"
        assert env.n_steps == 30 and env.n_substeps == 4
        c = env.config
        assert (c.gains.d1, c.push_speed, c.reward_weights.via_point) == (310.0, 0.0, 10.0)
        assert env.backend.name == "python" and env.action_type == "joint_tanh"
        assert env.sim.camera.width == 64 and env.sim.camera.height == 240
    finally:
        env.close()


@pytest.mark.parametrize(
    ("options", "error", "match"),
    [
        ({"action_type": "joint_position"}, ValueError, "action_type must be one of"),
        ({"physics_hz": 10.0}, ValueError, r"physics_hz must lie in \[60, 2000\]"),
        ({"control_hz": 100.0}, ValueError, "multiple of control_hz"),
        ({"control_hz": "fast"}, TypeError, "control_hz must be a real scalar"),
        ({"duration": 0.0}, ValueError, r"duration must lie in \(0, 300\]"),
        ({"via_points": [(400.0, [0.5, 0.0, 0.2])]}, ValueError, "via_points"),
        ({"duration": 1.0, "via_points": [(2.0, [0.5, 0.0, 0.2])]}, ValueError, "via_points"),
        ({"gains": {"d1": 1.0}}, TypeError, "gains must be a PassiveDSGains"),
        ({"reward_weights": 1.0}, TypeError, "reward_weights must be a RewardWeights"),
        ({"push_speed": -0.01}, ValueError, "push_speed must be finite and >= 0"),
        ({"max_residual_speed": 0.0}, ValueError, "max_residual_speed must be finite and > 0"),
        ({"max_residual_speed": np.nan}, ValueError, "max_residual_speed"),
        ({"backend": "numba"}, ValueError, "backend must be one of"),
        ({"prior": "none"}, ValueError, "prior must be 'task' or None"),
        ({"prior": False}, ValueError, "prior must be 'task' or None"),
        ({"camera": {"render_width": 10}}, TypeError, "camera must be a CameraOptions"),
    ],
)
def test_a_bad_option_is_refused_naming_it(options, error, match):
    with pytest.raises(error, match=match):
        EnvConfig(**options)


@pytest.mark.parametrize(
    ("options", "error", "match"),
    [
        ({"render_width": 0}, ValueError, r"render_width must lie in \[1, 4096\]"),
        ({"render_height": 2.5}, TypeError, "render_height must be an int"),
        ({"render_target_position": (0.0, np.inf, 0.0)}, ValueError, "render_target_position"),
        ({"render_distance": -1.0}, ValueError, "render_distance"),
        ({"render_yaw": np.nan}, ValueError, "render_yaw"),
        ({"render_pitch": 90.0}, ValueError, "render_pitch"),
    ],
)
def test_a_bad_camera_option_is_refused_naming_it(options, error, match):
    with pytest.raises(error, match=match):
        CameraOptions(**options)
    with pytest.raises(error, match=match):
        EnvConfig.from_options(**options)


def test_the_config_is_frozen_and_flat_options_map_onto_it():
    config = EnvConfig.from_options(action_type="joint_tanh", render_yaw=10.0, gains=None)
    assert config.camera == CameraOptions(render_yaw=10.0)
    assert config.gains == PassiveDSGains() and config.action_type == "joint_tanh"
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.action_type = "cartesian_residual"  # type: ignore[misc]
    with pytest.raises(TypeError, match=r"unknown env options \['letter'\]"):
        EnvConfig.from_options(letter="N")
    assert set(EnvConfig.option_names()) == set(ENV_OPTIONS) - {"render_mode"} | {"backend"}


def test_unknown_keyword_arguments_name_what_the_id_takes():
    with pytest.raises(TypeError, match=r"unexpected keyword arguments \['colour'\]"):
        gym.make("spil/KukaWriting-v0", colour="red")
    with pytest.raises(TypeError, match=r"\['reward_type'\]"):  # only the varied ids
        gym.make("spil/KukaPolishing-v0", reward_type="dense")
    with pytest.raises(TypeError, match=r"\['letter'\]"):
        gym.make("spil/KukaPolishing-v0", letter="N")


def test_only_the_tables_callables_are_imported():
    with pytest.raises(ValueError, match="task must be one of the registered"):
        make_task_env("os:system")
    with pytest.raises(ValueError, match="robot must be one of the registered"):
        make_task_env("spil.envs.kuka.writing:WritingTask", robot="os:getcwd")
    with pytest.raises(ValueError, match="task must be one of the registered"):
        gym.make("spil/KukaWriting-v0", task="spil.envs.kuka.robot:tool_urdf_path")


def test_the_entry_points_metadata_is_the_envs():
    assert make_task_env.metadata == RobotTaskEnv.metadata  # type: ignore[attr-defined]


# ------------------------------------------------------------- a new task family
class FlatBoardTask(WritingTask):
    """A task family of its own: the writing board, with a surface the compiled ticks are
    not told about (its contact geometry is evaluated in Python at every tick)."""

    def __init__(self, letter: str = "N", tilt: float = 0.0) -> None:
        super().__init__(letter=letter)
        self.tilt = float(tilt)

    def compiled_geometry(self) -> None:
        return None


register_task(TaskRow("spil-test/FlatBoard-v0", f"{__name__}:FlatBoardTask", 24, {"duration": 0.2}))


@pytest.mark.parametrize("backend", ["python", "compiled"])
def test_a_new_family_is_a_task_class_and_a_row(backend):
    env = gym.make("spil-test/FlatBoard-v0", tilt=0.5, action_type="joint_tanh", backend=backend)
    assert isinstance(env.unwrapped.task, FlatBoardTask) and env.unwrapped.task.tilt == 0.5
    got = _steps(env, 24)
    want = _steps(gym.make("spil/KukaWriting-v0", action_type="joint_tanh", duration=0.2), 24)
    np.testing.assert_allclose(np.array(got), np.array(want), rtol=1e-6, atol=1e-9)
    with pytest.raises(TypeError, match=r"\['scale'\]"):  # its own signature decides
        gym.make("spil-test/FlatBoard-v0", scale=0.1)
