"""Varied surface tasks for RL: a moved surface, dense or sparse rewards, goal observations.

:class:`VariedTaskEnv` is a :class:`~spil.envs.core.env.RobotTaskEnv` whose surface (the
board, the ball) is translated at every ``reset`` by an offset ``g`` drawn from
``self.np_random`` (:class:`~spil.envs.core.variation.SceneShift`), while the prior stays the
one fitted for the nominal scene: the residual policy has to move the tool onto the
displaced path ``mu_k + g`` that the prior does not know. The episode starts with the tool
on the displaced path's start; the prior alone then pulls it back onto the nominal path
within about ``1 / h = 0.04 s``.

Goals (centimetres, float32, in the surface frame ``R_k = (t_1, t_2, n_k)`` of
:func:`surface_frame`)
    ``achieved_goal = 100 R_k^T (x_k - mu_k)``: the tool's offset from the prior's mean;
    ``desired_goal = 100 R_k^T g``: the surface's offset. ``n_k`` is the nominal surface's
    normal at ``mu_k`` (``info["surface_normal"]``), which is also the moved surface's
    normal at ``mu_k + g`` (a translation). On the board ``R_k`` is the identity and the
    desired goal is constant; on the ball it turns with the stroke.

Error and success
    With ``e = achieved_goal - desired_goal`` (two tangential entries, then the normal one)
    the normalised error is ``m = sqrt((e_1^2 + e_2^2) / (1 cm)^2 + e_3^2 / (0.5 cm)^2)``:
    ``m <= 1`` means the tool is within 1 cm of the target point along the surface and 5 mm
    of the surface (the thesis's thresholds, :class:`~spil.envs.core.task.SuccessThresholds`).
    ``info["is_success"]`` is true while ``m <= 1`` at every step so far (the reset state
    included); at the last step it is the episode's success: the letter (the stroke) was
    drawn where the surface is.

Rewards (:meth:`VariedTaskEnv.goal_reward`, the goal-conditioned envs' ``compute_reward``;
per step, a function of the goals only, so hindsight relabelling needs no stored info)
    ``"dense"``: ``r = -min(m, 10) / 10`` in ``[-1, 0]``; ``"sparse"`` (panda-gym's
    convention): ``r = 0`` if ``m <= 1`` else ``-1``. Either way an episode's return lies in
    ``[-n_steps, 0]`` for any action type (100-120 steps at the registered 20 Hz).

Observation
    ``goal_conditioned=False``: a ``Box``, the base observation of
    :class:`~spil.envs.core.env.RobotTaskEnv` followed by ``g / 2 cm`` (3),
    ``(x_k - mu_k - g) / 2 cm`` (3, clipped to +-10) and ``n_k`` (3).
    ``goal_conditioned=True``: ``Dict(observation, achieved_goal, desired_goal)`` (the
    Gymnasium-Robotics contract), the observation being the base one followed by ``n_k``;
    the offset is only in ``desired_goal``.

``info`` also carries ``scene_offset`` (m), ``goal_error`` (``m``) and the base env's keys
except its thesis reward terms. ``reset(options={"scene_offset": g})`` fixes the offset of
one episode (within the distribution's box) instead of drawing it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike

from spil.envs.core.env import RobotTaskEnv
from spil.envs.core.robot import ArmRobot
from spil.envs.core.sim import BulletSim
from spil.envs.core.task import SurfaceTask
from spil.envs.core.variation import SceneShift, TranslatedTask

REWARD_TYPES = ("dense", "sparse")
GOAL_UNIT = 100.0  # goals in centimetres
OFFSET_SCALE = 0.02  # m: scale of the offset and error entries of the Box observation
ERROR_CLIP = 10.0  # bound of the scaled error entries (and of the dense reward's m)
_GOAL_BOUND = 300.0  # cm, every goal entry (the base observation's position bound)
_THESIS_REWARD_KEYS = (
    "reward_log_likelihood",
    "reward_off_surface",
    "reward_penetration",
    "reward_via_point",
    "reward",
)


def surface_frame(normal: ArrayLike) -> np.ndarray:
    """Right-handed orthonormal frame ``(t_1, t_2, n)`` (columns, (..., 3, 3)) at a normal.

    ``t_1`` is the world x axis projected onto the tangent plane (the normals of the KUKA
    tasks are never along x), ``t_2 = n x t_1``. On the board ``n = z`` and the frame is
    the world's.
    """
    n = np.asarray(normal, dtype=np.float64)
    ex = np.zeros_like(n)
    ex[..., 0] = 1.0
    t1 = ex - n[..., :1] * n
    t1 /= np.linalg.norm(t1, axis=-1, keepdims=True)
    t2 = np.cross(n, t1)
    return np.stack([t1, t2, n], axis=-1)


def normalised_error(
    achieved_goal: ArrayLike,
    desired_goal: ArrayLike,
    tangential_tol: float = 1.0,
    normal_tol: float = 0.5,
) -> np.ndarray:
    """``m = sqrt((e_1^2 + e_2^2) / tangential_tol^2 + e_3^2 / normal_tol^2)``, batched.

    Parameters
    ----------
    achieved_goal, desired_goal : array_like (..., 3)
        Goals in the surface frame (:func:`surface_frame`): two tangential entries, then
        the one along the normal (cm).
    tangential_tol, normal_tol : float
        Tolerances along and across the surface (cm).

    Returns
    -------
    ndarray (...)
    """
    e = np.asarray(achieved_goal, dtype=np.float64) - np.asarray(desired_goal, dtype=np.float64)
    return np.sqrt(
        (e[..., 0] ** 2 + e[..., 1] ** 2) / tangential_tol**2 + e[..., 2] ** 2 / normal_tol**2
    )


class VariedTaskEnv(RobotTaskEnv):
    """A surface task whose surface moves at every reset (see the module docstring).

    Parameters
    ----------
    robot_factory, task
        As :class:`~spil.envs.core.env.RobotTaskEnv`; ``task`` names its ``surface_bodies``.
    shift : SceneShift
        Distribution of the surface's offset.
    reward_type : {"dense", "sparse"}
    goal_conditioned : bool
        ``Dict`` observations with goals (for HER) instead of a ``Box``.
    control_hz : float
        Agent rate (Hz), default 20 (12 physics ticks per step).
    max_residual_speed : float
        Residual velocity of a full action (m/s), default 1: against the prior's stiffness
        ``h = 25 1/s`` a constant action ``a`` holds the tool ``a * 4 cm`` off its mean.
    **kwargs
        Of :class:`~spil.envs.core.env.RobotTaskEnv`.
    """

    def __init__(
        self,
        robot_factory: Callable[[BulletSim, str], ArmRobot],
        task: SurfaceTask,
        *,
        shift: SceneShift,
        reward_type: str = "dense",
        goal_conditioned: bool = False,
        control_hz: float = 20.0,
        max_residual_speed: float = 1.0,
        **kwargs: Any,
    ) -> None:
        if reward_type not in REWARD_TYPES:
            raise ValueError(
                f"reward_type must be one of {list(REWARD_TYPES)}, got {reward_type!r}"
            )
        if not isinstance(goal_conditioned, (bool, np.bool_)):
            raise TypeError(f"goal_conditioned must be a bool, got {goal_conditioned!r}")
        if not isinstance(shift, SceneShift):
            raise TypeError(f"shift must be a SceneShift, got {type(shift).__name__}")
        self.shift = shift
        self.reward_type = reward_type
        self.goal_conditioned = bool(goal_conditioned)
        self.offset = np.zeros(3)
        self._forced_offset: np.ndarray | None = None
        self._on_target = True
        if self.goal_conditioned:
            self.compute_reward = self.goal_reward
        super().__init__(
            robot_factory,
            TranslatedTask(task),
            control_hz=control_hz,
            max_residual_speed=max_residual_speed,
            **kwargs,
        )
        base = self.observation_space
        unit = np.ones(3, dtype=np.float32)
        if self.goal_conditioned:
            obs = spaces.Box(
                np.concatenate([base.low, -unit]),
                np.concatenate([base.high, unit]),
                dtype=np.float32,
            )
            goal = spaces.Box(-_GOAL_BOUND, _GOAL_BOUND, shape=(3,), dtype=np.float32)
            self.observation_space = spaces.Dict(
                {"observation": obs, "achieved_goal": goal, "desired_goal": goal}
            )
        else:
            hw = np.asarray(shift.half_widths, dtype=np.float32) / OFFSET_SCALE
            clip = np.full(3, ERROR_CLIP, dtype=np.float32)
            self.observation_space = spaces.Box(
                np.concatenate([base.low, -hw, -clip, -unit]),
                np.concatenate([base.high, hw, clip, unit]),
                dtype=np.float32,
            )

    # ----------------------------------------------------------------- reset
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict]:
        """Start an episode on a surface moved by an offset drawn from ``self.np_random``.

        Options: those of :meth:`spil.envs.core.env.RobotTaskEnv.reset`, and
        ``scene_offset`` (3,) (m, within the distribution's box) to fix this episode's
        offset instead of drawing it.
        """
        options = dict(options or {})
        forced = options.pop("scene_offset", None)
        self._forced_offset = None if forced is None else self.shift.check(forced)
        try:
            obs, info = super().reset(seed=seed, options=options or None)
        finally:
            self._forced_offset = None
        # Copies replay the reset with the drawn offset (np_random is restored after it).
        self._events[0] = ("reset", seed, {**options, "scene_offset": self.offset.copy()})
        if self.markers is not None:
            self.markers.show_plan(
                self.track.means + self.offset, [v.position for v in self.via_points]
            )
        return obs, info

    def _start_scene(self) -> None:
        if self._forced_offset is not None:
            offset = self._forced_offset
        else:
            offset = self.shift.sample(self.np_random)
        self.offset = offset
        self.task.place(self.sim, offset)
        self._on_target = True

    def _place_tool(self, target: np.ndarray) -> None:
        super()._place_tool(target + self.offset)

    # ------------------------------------------------------------------ step
    def step(self, action: ArrayLike) -> tuple[Any, float, bool, bool, dict]:
        obs, _, terminated, truncated, info = super().step(action)
        achieved, desired = self._goals(self._x)
        reward = float(self.goal_reward(achieved, desired, info))
        return obs, reward, terminated, truncated, info

    def goal_reward(
        self, achieved_goal: ArrayLike, desired_goal: ArrayLike, info: Any = None
    ) -> np.ndarray | float:
        """The step reward for goals (cm, surface frame), vectorised over leading axes.

        Goal-conditioned envs expose it as ``compute_reward`` (the Gymnasium-Robotics
        name); Box envs do not (the checkers take an env with ``compute_reward`` for a goal
        env), though their step reward is the same function of the same goals.

        A function of the goals alone (``info`` is not read), so SB3's ``HerReplayBuffer``
        works with its default ``copy_info_dict=False``.

        Parameters
        ----------
        achieved_goal, desired_goal : array_like (..., 3)
            Goals (cm, surface frame).
        info : dict, array_like of dicts or None
            Not used.

        Returns
        -------
        ndarray (...) (a float for single goals)
        """
        ag = np.asarray(achieved_goal, dtype=np.float64)
        dg = np.asarray(desired_goal, dtype=np.float64)
        if ag.shape != dg.shape or ag.shape[-1:] != (3,):
            raise ValueError(
                f"achieved_goal and desired_goal must have one shape (..., 3), "
                f"got {ag.shape} and {dg.shape}"
            )
        m = normalised_error(ag, dg, *self._tolerances())
        if self.reward_type == "sparse":
            reward = -(m > 1.0).astype(np.float64)
        else:
            reward = -np.minimum(m, ERROR_CLIP) / ERROR_CLIP
        return float(reward) if reward.ndim == 0 else reward

    # --------------------------------------------------------- observation
    def _tolerances(self) -> tuple[float, float]:
        crit = self.task.success
        return GOAL_UNIT * crit.tracking, GOAL_UNIT * crit.surface

    def _goals(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(achieved, desired) goals (cm, surface frame, float32, within the goal bounds)."""
        frame = surface_frame(self._normal())
        achieved = GOAL_UNIT * (frame.T @ (x - self.track.means[self.k]))
        desired = GOAL_UNIT * (frame.T @ self.offset)
        achieved = np.clip(achieved, -_GOAL_BOUND, _GOAL_BOUND)
        return achieved.astype(np.float32), desired.astype(np.float32)

    def _normal(self) -> np.ndarray:
        return np.array(self.task.inner.normal(self.track.means[self.k]), dtype=np.float64)

    def _extend_observation(self, base: np.ndarray, x: np.ndarray) -> Any:
        n = self._normal().astype(np.float32)
        if self.goal_conditioned:
            achieved, desired = self._goals(x)
            return {
                "observation": np.concatenate([base, n]),
                "achieved_goal": achieved,
                "desired_goal": desired,
            }
        error = (x - self.track.means[self.k] - self.offset) / OFFSET_SCALE
        extra = np.concatenate(
            [self.offset / OFFSET_SCALE, np.clip(error, -ERROR_CLIP, ERROR_CLIP)]
        ).astype(np.float32)
        return np.concatenate([base, extra, n])

    def _extend_info(self, info: dict, x: np.ndarray) -> dict:
        for key in _THESIS_REWARD_KEYS:
            info.pop(key, None)
        achieved, desired = self._goals(x)
        normal = self._normal()
        m = float(normalised_error(achieved, desired, *self._tolerances()))
        self._on_target &= m <= 1.0
        info["scene_offset"] = self.offset.copy()
        info["surface_normal"] = normal
        info["goal_error"] = m
        info["is_success"] = bool(self._on_target)
        return info
