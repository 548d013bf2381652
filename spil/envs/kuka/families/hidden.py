"""The hidden surface family: the surface pose family's poses, not observed; sensed instead.

The scene, the pose distributions per level, the target path, rewards and success are those
of :mod:`spil.envs.kuka.families.pose` (:class:`~spil.envs.kuka.families.pose.PoseTask`);
the observation shows neither the pose nor the normal. It carries what a robot senses
instead, read once per control step (at its end, after the last physics tick):

``force / 10 N`` (3)
    The contact force on the tool from the surface, ``sum_i f_i n_i`` over pybullet's
    contact points between the robot and the surface body (``f_i`` the normal force,
    ``n_i`` the contact normal on the surface, pointing out of it), clipped to +-10.
``contact normal`` (3)
    The unit direction of that force (zeros without contact).
``proximity / 10 cm`` (1)
    The distance from the tool point along the tool axis (the tool link's z axis) to the
    first body hit (``rayTest``, 10 cm range; 1 when nothing is in range).

Sensor noise (Gaussian, drawn from a generator seeded from the env's ``np_random`` at each
reset): easy none; medium ``0.5 N`` per force axis, ``0.05`` per normal axis (then
renormalised), ``2 mm`` on the proximity; hard twice that.

References
    ``"constant"``: sees no task parameters, so the best constant residual found by a small
    grid on the easy level (:data:`HIDDEN_CONSTANT`, stored): ``{-0.08, 0, 0.08}^3``, 4
    episodes each on the tuning seeds, the highest success rate, ties by the mean return
    (``constant_grid`` of ``scripts/experiments/rl_references.py`` reruns it). Writing:
    ``(-0.08, -0.08, -0.08)`` (1 of 4 episodes); polishing: ``(0.08, -0.08, -0.08)`` (none
    succeeds, the best return). Both lie on the grid's edge: a wider grid could find a
    stronger constant. ``"oracle"``: the pose family's (privileged: the true pose).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from spil.envs.core.backend import StepFigures
from spil.envs.core.sim import BulletSim
from spil.envs.core.task import Episode
from spil.envs.kuka.families.pose import (
    POLISHING_LEVELS,
    WRITING_LEVELS,
    PoseTask,
    polishing_spec,
    writing_spec,
)

SENSOR_SIZE = 7
FORCE_SCALE = 10.0  # N
RAY_RANGE = 0.10  # m
#: (force N, normal, proximity m) standard deviations per level
SENSOR_NOISE = {"easy": (0.0, 0.0, 0.0), "medium": (0.5, 0.05, 0.002), "hard": (1.0, 0.1, 0.004)}
#: the best constant residual per task on the easy level (grid search, module docstring)
HIDDEN_CONSTANT = {"writing": (-0.08, -0.08, -0.08), "polishing": (0.08, -0.08, -0.08)}
ROBOT = "robot"  # the arm's body name (spil.envs.kuka.robot.KukaIiwa)


class HiddenSurfaceTask(PoseTask):
    """A :class:`~spil.envs.kuka.families.pose.PoseTask` that observes sensors, not the pose.

    Parameters
    ----------
    name : {"writing", "polishing"}
        Which task (its stored constant reference).
    *args, **kwargs
        Those of :class:`~spil.envs.kuka.families.pose.PoseTask`.
    """

    reset_options = ("surface_pose", "sensor_seed")

    def __init__(self, name: str, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.name = name
        self.noise = SENSOR_NOISE[self.difficulty]
        self._sensor_rng = np.random.default_rng(0)
        self._sim: BulletSim | None = None

    def build(self, sim: BulletSim) -> None:
        super().build(sim)
        c = sim.bullet
        self._sim = sim
        self._robot = sim.body(ROBOT)
        self._tool_link = c.getNumJoints(self._robot) - 1
        self._surface_ids = [sim.body(name) for name in self._poses]
        self._contacts = c.getContactPoints
        self._link_state = c.getLinkState
        self._ray = c.rayTest

    def episode_options(self, options: dict[str, Any]) -> dict[str, Any]:
        out = super().episode_options(options)
        if "sensor_seed" in options:
            seed = options["sensor_seed"]
            if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
                raise ValueError(f"sensor_seed must be an int >= 0, got {seed!r}")
            out["sensor_seed"] = int(seed)
        return out

    def reset_scene(
        self, sim: BulletSim, rng: np.random.Generator, options: dict[str, Any]
    ) -> dict[str, Any]:
        replay = super().reset_scene(sim, rng, options)
        seed = options.get("sensor_seed")
        if seed is None:
            seed = int(rng.integers(2**63 - 1))
        self._sensor_rng = np.random.default_rng(seed)
        return {**replay, "sensor_seed": seed}

    # ------------------------------------------------------------------ sensing
    def sense(self, x: np.ndarray) -> np.ndarray:
        """The sensor block (7,) at tool point ``x``, noiseless (module docstring)."""
        fx = fy = fz = 0.0
        for body in self._surface_ids:
            for point in self._contacts(bodyA=self._robot, bodyB=body):
                n, f = point[7], point[9]
                fx, fy, fz = fx + f * n[0], fy + f * n[1], fz + f * n[2]
        norm = math.sqrt(fx * fx + fy * fy + fz * fz)
        normal = (fx / norm, fy / norm, fz / norm) if norm > 0.0 else (0.0, 0.0, 0.0)
        quat = self._link_state(self._robot, self._tool_link)[5]
        qx, qy, qz, qw = quat
        axis = (2 * (qx * qz + qw * qy), 2 * (qy * qz - qw * qx), 1 - 2 * (qx * qx + qy * qy))
        start = x.tolist()
        end = [start[i] + RAY_RANGE * axis[i] for i in range(3)]
        hit = self._ray(start, end)[0]
        fraction = hit[2] if hit[0] >= 0 and hit[0] != self._robot else 1.0
        force = np.array((fx, fy, fz)) / FORCE_SCALE
        return np.concatenate([force, normal, [fraction]])

    def task_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        low = np.array([-10.0] * 3 + [-1.0] * 3 + [0.0], dtype=np.float32)
        return low, np.array([10.0] * 3 + [1.0] * 3 + [1.0], dtype=np.float32)

    def task_entries(self, episode: Episode, k: int, figures: StepFigures) -> np.ndarray:
        s = self.sense(figures.x)
        sf, sn, sp = self.noise
        if sf > 0.0:
            noise = self._sensor_rng.normal(size=SENSOR_SIZE)
            s[:3] += (sf / FORCE_SCALE) * noise[:3]
            if s[3:6].any():
                n = s[3:6] + sn * noise[3:6]
                s[3:6] = n / np.linalg.norm(n)
            s[6] += (sp / RAY_RANGE) * noise[6]
        return s

    def reference_action(self, env: Any, name: str, observation: Any) -> np.ndarray:
        """``"constant"``: :data:`HIDDEN_CONSTANT`; ``"oracle"``: the pose family's."""
        if name == "constant":
            return np.array(HIDDEN_CONSTANT[self.name])
        return super().reference_action(env, name, observation)


def writing_hidden(
    difficulty: str = "medium",
    reward_type: str = "dense",
    letter: str = "N",
    scale: float = 0.15,
) -> HiddenSurfaceTask:
    """The writing task of the hidden surface family (module docstring)."""
    from spil.envs.kuka.writing import WritingTask

    return HiddenSurfaceTask(
        "writing",
        WritingTask(letter=letter, scale=scale),
        writing_spec(),
        WRITING_LEVELS,
        difficulty,
        reward_type=reward_type,
    )


def polishing_hidden(difficulty: str = "medium", reward_type: str = "dense") -> HiddenSurfaceTask:
    """The polishing task of the hidden surface family (module docstring)."""
    from spil.envs.kuka.polishing import PolishingTask

    return HiddenSurfaceTask(
        "polishing",
        PolishingTask(),
        polishing_spec(),
        POLISHING_LEVELS,
        difficulty,
        reward_type=reward_type,
    )
