"""The surface pose family: the board (the ball) moved and rotated at every reset, pose observed.

A :class:`SurfacePose` is a similarity of the scene about the surface's pivot ``c`` (the
board's centre; the ball's centre)::

    T(p) = c + t + s R (p - c)

with ``t`` a translation, ``R`` a rotation (``R = R_tilt R_yaw``: a yaw about the nominal
normal ``n_0`` at the pivot, then a tilt about a tangent axis of ``n_0``) and ``s`` the
scale of the surface (``1`` on the board, ``(r + dr) / r`` on the ball of radius ``r``).
The moved surface is the image of the nominal one (the board's plane through ``c + t``
with normal ``R n_0``; the ball of centre ``c + t`` and radius ``r + dr``), and the target
path of an episode is the image ``T(mu_k)`` of the prior's mean, which the prior does not
know. On the ball the rotation turns the stroke on the ball's surface about the ball's
normal through the stroke's middle (and tilts it along the ball); a radius change moves
every point along its own normal. The displacement ``T(mu_k) - mu_k`` therefore turns with
the stroke (yaw, tilt, radius) and a constant residual cannot follow it.

Distributions (:data:`WRITING_LEVELS`, :data:`POLISHING_LEVELS`): ``t`` uniform in a box,
the yaw's magnitude uniform in ``[yaw_lo, yaw_hi]`` with a random sign, the tilt's
magnitude uniform in ``[tilt_lo, tilt_hi]`` about a tangent axis of uniform direction,
``dr`` uniform on a finite set (the ball's radius is a physical collision shape: each
radius of the level is a body built once; the unused ones are parked far away).

Observation (``Box``): the base observation of :class:`~spil.envs.core.env.RobotTaskEnv`,
then the pose ``[t / 2 cm (3), rotation vector of R (3, rad), dr / 2 cm (1)]`` and the
true surface normal at the target point ``n_k`` (3). Goal-conditioned: the observation
is that, and the goals are those of :class:`~spil.envs.core.goal.GoalTask` with the
target displacement: ``achieved_goal = 100 F_k^T (x_k - mu_k)``, ``desired_goal =
100 F_k^T (T(mu_k) - mu_k)`` (cm) in the frame ``F_k = surface_frame(n_k)`` of the true
normal; the error, tolerances (1 cm along the surface, 5 mm across it), rewards and
success are :class:`~spil.envs.core.goal.GoalTask`'s.

References (:meth:`PoseTask.reference_action`)
    ``"constant"``: ``a = h mean_k(T(mu_k) - mu_k) / v_max`` from the *observed* pose (the
    best time-invariant residual in the least-squares sense: the prior's DS pulls the tool
    towards ``mu_k`` with gain ``h``, a residual ``v`` holds it at ``mu_k + v / h``);
    ``"oracle"``: privileged, from the true pose of the episode (:attr:`PoseTask.pose`):
    over step ``k`` the residual velocity ``h (T(mu) - mu) + (s R - I) v`` at the step's
    middle, which makes the controller's desired velocity ``s R v + h (T(mu) - x)``, the
    moved and rotated prior path tracked with eq. (9.2)'s feedback; the tool axis follows
    the true normal through the env's own orientation control.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from gymnasium import spaces
from scipy.spatial.transform import Rotation

from spil._util.checks import as_float_array
from spil.envs.core import geometry
from spil.envs.core.backend import StepFigures
from spil.envs.core.control import frame_quaternion, frame_quaternion_floats
from spil.envs.core.goal import GOAL_UNIT, OFFSET_SCALE, GoalTask, surface_frame
from spil.envs.core.sim import BulletSim
from spil.envs.core.task import Episode, SurfaceTask
from spil.envs.families import LEVELS

if TYPE_CHECKING:
    from spil.envs.core.env import RobotTaskEnv

POSE_SIZE = 7  # [t (3), rotation vector (3), dr (1)]
_PARK = np.array([20.0, 20.0, -20.0])  # m: where the unused balls wait


@dataclass(frozen=True)
class PoseLevel:
    """The pose distribution of one level.

    Attributes
    ----------
    shift : tuple of 3 floats
        Half widths of the translation's box (m, world axes).
    tilt, yaw : (lo, hi) tuple of floats
        Range of the tilt's and the yaw's magnitudes (degrees).
    radius : tuple of floats
        The radius changes drawn from, uniformly (m; ``(0.0,)`` on the board).
    """

    shift: tuple[float, float, float]
    tilt: tuple[float, float]
    yaw: tuple[float, float]
    radius: tuple[float, ...] = (0.0,)

    def __post_init__(self) -> None:
        for name in ("tilt", "yaw"):
            lo, hi = getattr(self, name)
            if not 0.0 <= lo <= hi < 90.0:
                raise ValueError(f"{name} must be 0 <= lo <= hi < 90 degrees, got {(lo, hi)}")

    @property
    def max_angle(self) -> float:
        """A bound of the rotation's angle (rad)."""
        return math.radians(self.tilt[1] + self.yaw[1])

    def sample(self, rng: np.random.Generator, n0: np.ndarray) -> np.ndarray:
        """One pose's parameters ``[t (3), rotation vector (3), dr]`` drawn from ``rng``."""
        hw = np.asarray(self.shift)
        t = rng.uniform(-hw, hw)
        e1, e2 = tangents(n0)
        alpha = rng.uniform(0.0, 2.0 * math.pi)
        tilt = math.radians(rng.uniform(*self.tilt))
        yaw = math.radians(rng.uniform(*self.yaw)) * (1.0 if rng.integers(2) else -1.0)
        axis = math.cos(alpha) * e1 + math.sin(alpha) * e2
        r = Rotation.from_rotvec(tilt * axis) * Rotation.from_rotvec(yaw * n0)
        dr = self.radius[int(rng.integers(len(self.radius)))]
        return np.concatenate([t, r.as_rotvec(), [dr]])

    def check(self, params: Any, name: str = "surface_pose") -> np.ndarray:
        """``params`` as a (7,) float array of a pose this level can draw."""
        p = as_float_array(params, name, shape=(POSE_SIZE,))
        if np.any(np.abs(p[:3]) > np.asarray(self.shift) + 1e-12):
            raise ValueError(f"{name}[:3] must lie within +-{list(self.shift)} m, got {p[:3]}")
        if np.linalg.norm(p[3:6]) > self.max_angle + 1e-9:
            raise ValueError(f"{name}[3:6] must be a rotation of at most {self.max_angle} rad")
        if not np.any(np.isclose(p[6], self.radius, rtol=0.0, atol=1e-12)):
            raise ValueError(f"{name}[6] must be one of {list(self.radius)} m, got {p[6]}")
        return p


def tangents(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit tangents ``(e_1, e_2)`` of the unit normal ``n`` (``e_1`` from world x)."""
    frame = surface_frame(n)
    return frame[:, 0], frame[:, 1]


@dataclass(frozen=True)
class SurfacePose:
    """The similarity ``T(p) = c + t + s R (p - c)`` of an episode (module docstring)."""

    params: np.ndarray  # [t (3), rotation vector (3), dr]
    pivot: np.ndarray
    scale: float
    rotation: np.ndarray  # (3, 3)

    @classmethod
    def of(cls, params: np.ndarray, pivot: np.ndarray, radius: float | None) -> SurfacePose:
        scale = 1.0 if radius is None else (radius + float(params[6])) / radius
        rotation = Rotation.from_rotvec(params[3:6]).as_matrix()
        return cls(np.array(params, dtype=float), pivot, scale, rotation)

    @property
    def offset(self) -> np.ndarray:
        return self.params[:3]

    def apply(self, points: np.ndarray) -> np.ndarray:
        """``T`` of points ``(..., 3)``."""
        return self.pivot + self.offset + self.scale * (points - self.pivot) @ self.rotation.T

    def linear(self, vectors: np.ndarray) -> np.ndarray:
        """``s R v`` of vectors ``(..., 3)`` (velocities)."""
        return self.scale * vectors @ self.rotation.T


@dataclass(frozen=True)
class SurfaceSpec:
    """What a pose family needs of its nominal surface.

    Attributes
    ----------
    pivot : ndarray (3,)
        The board's centre (on its top), the ball's centre.
    normal : ndarray (3,)
        The yaw axis ``n_0``: the board's normal; the ball's normal at the stroke's middle.
    radius : float or None
        The ball's radius (``None``: a plane through ``pivot`` with normal ``normal``).
    bodies : tuple of str
        The sim bodies that make the surface (moved rigidly by the pose).
    rgba : tuple of 4 floats
        The ball's colour (its other radii are built in it).
    """

    pivot: np.ndarray
    normal: np.ndarray
    radius: float | None
    bodies: tuple[str, ...]
    rgba: tuple[float, float, float, float] = (0.25, 0.45, 0.85, 1.0)


class PoseTask(GoalTask):
    """A surface task whose surface's pose is drawn at every reset (module docstring).

    Parameters
    ----------
    task : SurfaceTask
        The nominal task (writing, polishing).
    spec : SurfaceSpec
        Its surface.
    levels : mapping of level name to PoseLevel
    difficulty : {"easy", "medium", "hard"}
    reward_type : {"dense", "sparse"}
    goal_conditioned : bool

    Attributes
    ----------
    pose : SurfacePose
        The episode's true pose (the oracle's privileged input).
    """

    reset_options = ("surface_pose",)

    def __init__(
        self,
        task: SurfaceTask,
        spec: SurfaceSpec,
        levels: dict[str, PoseLevel],
        difficulty: str = "medium",
        *,
        reward_type: str = "dense",
        goal_conditioned: bool = False,
    ) -> None:
        if not isinstance(difficulty, str) or difficulty not in LEVELS:
            raise ValueError(f"difficulty must be one of {list(LEVELS)}, got {difficulty!r}")
        self.difficulty = difficulty
        self.level = levels[difficulty]
        super().__init__(
            task, self.level.shift, reward_type=reward_type, goal_conditioned=goal_conditioned
        )
        self.spec = spec
        self.pose = SurfacePose.of(np.zeros(POSE_SIZE), spec.pivot, spec.radius)
        self._balls: dict[float, str] = {}
        self._parked: dict[str, np.ndarray] = {}
        self._poses: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._cache: tuple[Any, SurfacePose, np.ndarray, np.ndarray] | None = None
        self._set_geometry()

    # ------------------------------------------------------------------ the scene
    def build(self, sim: BulletSim) -> None:
        self.inner.build(sim)
        bodies = list(self.spec.bodies)
        if self.spec.radius is not None:  # one ball per radius of the level
            self._balls = {0.0: self.spec.bodies[0]}
            self._parked = {self.spec.bodies[0]: _PARK.copy()}
            for i, dr in enumerate(sorted(set(self.level.radius) - {0.0})):
                name = f"{self.spec.bodies[0]}_{i}"
                self._parked[name] = _PARK + [i + 1.0, 0.0, 0.0]
                sim.create_sphere(
                    name, self.spec.radius + dr, position=self._parked[name], rgba=self.spec.rgba
                )
                self._balls[dr] = name
                bodies.append(name)
        c = sim.bullet
        self._poses = {}
        for name in bodies:  # the nominal poses (every ball's: at the pivot)
            pos, quat = c.getBasePositionAndOrientation(sim.body(name))
            pos = self.spec.pivot if name in self._parked else pos
            self._poses[name] = (np.array(pos), np.array(quat))

    def place_pose(self, sim: BulletSim, params: np.ndarray) -> None:
        """Move the surface bodies to the pose of ``params`` (7,)."""
        spec = self.spec
        self.pose = pose = SurfacePose.of(params, spec.pivot, spec.radius)
        self.offset = pose.offset.copy()
        c = sim.bullet
        rot = Rotation.from_matrix(pose.rotation)
        used = set(spec.bodies)
        if self._balls:
            used = {self._balls[float(params[6])]} | (used - {spec.bodies[0]})
        for name, (pos, quat) in self._poses.items():
            if name in used:
                new_pos = spec.pivot + pose.offset + pose.rotation @ (pos - spec.pivot)
                new_quat = (rot * Rotation.from_quat(quat)).as_quat()
            else:  # a ball of another radius waits far away
                new_pos, new_quat = self._parked[name], quat
            c.resetBasePositionAndOrientation(sim.body(name), new_pos.tolist(), new_quat.tolist())
        c.performCollisionDetection()  # the moved bodies' bounding boxes, for ray tests
        self._set_geometry()

    def _set_geometry(self) -> None:
        pose, spec = self.pose, self.spec
        centre = spec.pivot + pose.offset
        if spec.radius is None:
            n = pose.rotation @ spec.normal
            self._geom = geometry.plane(n, centre, frame_quaternion(-n, self.x_hint))
        else:
            self._geom = geometry.sphere(centre, spec.radius * pose.scale, self.x_hint)
        self._a = self._geom[geometry.A : geometry.A + 3].tolist()
        self._b = self._geom[geometry.B : geometry.B + 3].tolist()
        self._r = float(self._geom[geometry.RADIUS])
        self._orientation = self._geom[geometry.ORIENTATION : geometry.ORIENTATION + 4].copy()
        self._hint = self.x_hint.tolist()

    def episode_options(self, options: dict[str, Any]) -> dict[str, Any]:
        """``surface_pose`` (7,): ``[t (m), rotation vector (rad), dr (m)]``, a pose of the
        level, fixes this episode's pose instead of drawing it."""
        forced = options.get("surface_pose")
        return {} if forced is None else {"surface_pose": self.level.check(forced)}

    def reset_scene(
        self, sim: BulletSim, rng: np.random.Generator, options: dict[str, Any]
    ) -> dict[str, Any]:
        params = options.get("surface_pose")
        if params is None:
            params = self.level.sample(rng, self.spec.normal)
        self.place_pose(sim, params)
        return {"surface_pose": self.pose.params.copy()}

    def start_point(self, point: np.ndarray) -> np.ndarray:
        """On the moved path's start."""
        return self.pose.apply(point)

    def plan_points(self, means: np.ndarray) -> np.ndarray:
        return self.pose.apply(means)

    # ------------------------------------------------------------ the moved surface
    # the same arithmetic as the compiled ticks (_tick_kernels.contact), in plain floats
    def signed_distance(self, x: np.ndarray) -> float:
        x0, x1, x2 = x.tolist() if isinstance(x, np.ndarray) else x
        a0, a1, a2 = self._a
        if self.spec.radius is None:
            b0, b1, b2 = self._b
            return a0 * (x0 - b0) + a1 * (x1 - b1) + a2 * (x2 - b2)
        dx, dy, dz = x0 - a0, x1 - a1, x2 - a2
        return math.sqrt(dx * dx + dy * dy + dz * dz) - self._r

    def _normal_floats(self, x: Sequence[float]) -> tuple[float, float, float]:
        a0, a1, a2 = self._a
        if self.spec.radius is None:
            return a0, a1, a2
        dx, dy, dz = x[0] - a0, x[1] - a1, x[2] - a2
        r = math.sqrt(dx * dx + dy * dy + dz * dz)
        return dx / r, dy / r, dz / r

    def normal(self, x: np.ndarray) -> np.ndarray:
        return np.array(self._normal_floats(np.asarray(x, dtype=float).tolist()))

    def project(self, x: np.ndarray) -> np.ndarray:
        return x - self.signed_distance(x) * self.normal(x)

    def tool_axis(self, x: np.ndarray) -> np.ndarray:
        return -self.normal(x)

    def target_orientation(self, x: np.ndarray) -> np.ndarray:
        return self.contact_geometry(np.asarray(x, dtype=float).tolist())[1]

    def contact_geometry(self, x: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        nx, ny, nz = self._normal_floats(x)
        if self.spec.radius is None:
            return np.array((nx, ny, nz)), self._orientation.copy()
        hx, hy, hz = self._hint
        return np.array((nx, ny, nz)), frame_quaternion_floats(-nx, -ny, -nz, hx, hy, hz)

    def compiled_geometry(self) -> np.ndarray:
        return self._geom.copy()

    # ---------------------------------------------------------------- the objective
    def targets(self, episode: Episode) -> tuple[np.ndarray, np.ndarray]:
        """The episode's target path ``T(mu_k)`` and the true normals there, ``(K + 1, 3)``."""
        cache = self._cache
        if cache is None or cache[0] is not episode.track or cache[1] is not self.pose:
            points = self.pose.apply(episode.track.means)
            normals = np.array([self._normal_floats(p) for p in points.tolist()])
            cache = self._cache = (episode.track, self.pose, points, normals)
        return cache[2], cache[3]

    def _normal(self, episode: Episode, k: int) -> np.ndarray:
        return self.targets(episode)[1][k].copy()

    def _goals(self, episode: Episode, k: int, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        points, normals = self.targets(episode)
        frame = surface_frame(normals[k])
        mu = episode.track.means[k]
        achieved = np.clip(GOAL_UNIT * (frame.T @ (x - mu)), -300.0, 300.0)
        desired = np.clip(GOAL_UNIT * (frame.T @ (points[k] - mu)), -300.0, 300.0)
        return achieved.astype(np.float32), desired.astype(np.float32)

    def pose_bounds(self) -> np.ndarray:
        """Bounds (7,) of the observation's pose block (symmetric)."""
        hw = np.asarray(self.level.shift) / OFFSET_SCALE
        dr = max(max(abs(v) for v in self.level.radius) / OFFSET_SCALE, 1.0)
        return np.concatenate([hw, np.full(3, math.pi), [dr]]).astype(np.float32)

    def pose_block(self) -> np.ndarray:
        p = self.pose.params
        return np.concatenate([p[:3] / OFFSET_SCALE, p[3:6], p[6:] / OFFSET_SCALE])

    def task_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of what this family appends to the base observation."""
        b = self.pose_bounds()
        unit = np.ones(3, dtype=np.float32)
        return np.concatenate([-b, -unit]), np.concatenate([b, unit])

    def task_entries(self, episode: Episode, k: int, figures: StepFigures) -> np.ndarray:
        """What this family appends to the base observation at step ``k``."""
        return np.concatenate([self.pose_block(), self.targets(episode)[1][k]])

    def observation_space(self, base: spaces.Box) -> spaces.Space:
        low, high = self.task_bounds()
        obs = spaces.Box(
            np.concatenate([base.low, low]), np.concatenate([base.high, high]), dtype=np.float32
        )
        if not self.goal_conditioned:
            return obs
        goal = spaces.Box(-300.0, 300.0, shape=(3,), dtype=np.float32)
        return spaces.Dict({"observation": obs, "achieved_goal": goal, "desired_goal": goal})

    def observe(self, episode: Episode, k: int, figures: StepFigures) -> Any:
        low, high = self.task_bounds()
        extra = np.clip(self.task_entries(episode, k, figures), low, high).astype(np.float32)
        obs = np.concatenate([figures.observation, extra])
        if not self.goal_conditioned:
            return obs
        achieved, desired = self._goals(episode, k, figures.x)
        return {"observation": obs, "achieved_goal": achieved, "desired_goal": desired}

    # ---------------------------------------------------------------- references
    def reference_action(self, env: RobotTaskEnv, name: str, observation: Any) -> np.ndarray:
        """The ``"constant"`` or ``"oracle"`` reference's action (module docstring)."""
        track = env.track
        assert track is not None
        gain = env.action_map.controller.gains.h  # type: ignore[attr-defined]
        speed = env.action_map.max_speed  # type: ignore[attr-defined]
        if name == "constant":
            pose = self.observed_pose(env, observation)
            residual = gain * (pose.apply(track.means) - track.means).mean(axis=0)
        elif name == "oracle":
            seg = track.segments[min(env.k, track.segments.shape[0] - 1)]
            mu, v = 0.5 * (seg[0:3] + seg[3:6]), 0.5 * (seg[6:9] + seg[9:12])
            pose = self.pose
            residual = gain * (pose.apply(mu) - mu) + pose.linear(v) - v
        else:
            raise ValueError(f"name must be 'constant' or 'oracle', got {name!r}")
        return np.clip(residual / speed, -1.0, 1.0)

    def observed_pose(self, env: RobotTaskEnv, observation: Any) -> SurfacePose:
        """The pose the observation shows (float32: rounded)."""
        obs = observation["observation"] if isinstance(observation, dict) else observation
        n = env.observation_low.shape[0]
        block = np.asarray(obs[n : n + POSE_SIZE], dtype=float)
        params = np.concatenate([block[:3] * OFFSET_SCALE, block[3:6], block[6:] * OFFSET_SCALE])
        params[6] = min(self.level.radius, key=lambda r: abs(r - params[6]))
        return SurfacePose.of(params, self.spec.pivot, self.spec.radius)


# ------------------------------------------------------------------- the two tasks
#: The writing levels: the board (with its stand) about the centre of its top.
WRITING_LEVELS = {
    "easy": PoseLevel(shift=(0.02, 0.02, 0.01), tilt=(0.0, 3.0), yaw=(0.0, 5.0)),
    "medium": PoseLevel(shift=(0.015, 0.015, 0.01), tilt=(4.0, 8.0), yaw=(8.0, 13.0)),
    "hard": PoseLevel(shift=(0.01, 0.01, 0.01), tilt=(6.0, 10.0), yaw=(11.0, 16.0)),
}
#: The polishing levels: the ball about its centre, the yaw about its normal through the
#: stroke's middle, radius changes on a 5 mm grid.
POLISHING_LEVELS = {
    "easy": PoseLevel(
        shift=(0.02, 0.02, 0.02), tilt=(0.0, 1.0), yaw=(0.0, 3.0), radius=(-0.01, 0.0, 0.01)
    ),
    "medium": PoseLevel(
        shift=(0.01, 0.01, 0.01), tilt=(0.0, 1.0), yaw=(5.0, 8.0), radius=(-0.01, 0.0, 0.01)
    ),
    "hard": PoseLevel(
        shift=(0.008, 0.008, 0.008),
        tilt=(0.5, 1.5),
        yaw=(7.0, 9.5),
        radius=(-0.015, -0.01, 0.01, 0.015),
    ),
}


def writing_spec() -> SurfaceSpec:
    """The board: pivot the centre of its top, yaw about ``+z``."""
    from spil.envs.kuka.writing import BOARD_CENTRE

    return SurfaceSpec(BOARD_CENTRE.copy(), np.array([0.0, 0.0, 1.0]), None, ("board", "stand"))


def polishing_spec() -> SurfaceSpec:
    """The ball: pivot its centre, yaw about its normal at the demonstrations' middle
    (polar angle 36 degrees, azimuth 0: :func:`spil.envs.kuka.polishing.default_demonstrations`)."""
    from spil.envs.kuka.polishing import BALL_CENTRE, BALL_RADIUS, sphere_point

    theta = np.array(math.radians(36.0))
    n0 = (sphere_point(theta, np.zeros(())) - BALL_CENTRE) / BALL_RADIUS
    return SurfaceSpec(BALL_CENTRE.copy(), n0, BALL_RADIUS, ("ball",))


def writing_pose(
    difficulty: str = "medium",
    reward_type: str = "dense",
    goal_conditioned: bool = False,
    letter: str = "N",
    scale: float = 0.15,
) -> PoseTask:
    """The writing task of the surface pose family (module docstring)."""
    from spil.envs.kuka.writing import WritingTask

    return PoseTask(
        WritingTask(letter=letter, scale=scale),
        writing_spec(),
        WRITING_LEVELS,
        difficulty,
        reward_type=reward_type,
        goal_conditioned=goal_conditioned,
    )


def polishing_pose(
    difficulty: str = "medium", reward_type: str = "dense", goal_conditioned: bool = False
) -> PoseTask:
    """The polishing task of the surface pose family (module docstring)."""
    from spil.envs.kuka.polishing import PolishingTask

    return PoseTask(
        PolishingTask(),
        polishing_spec(),
        POLISHING_LEVELS,
        difficulty,
        reward_type=reward_type,
        goal_conditioned=goal_conditioned,
    )
