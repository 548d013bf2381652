"""Varied surface tasks for RL: a moved surface, dense or sparse rewards, goal observations.

:class:`GoalTask` wraps a :class:`~spil.envs.core.task.SurfaceTask` (through
:class:`~spil.envs.core.variation.TranslatedTask`) so that, in a
:class:`~spil.envs.core.env.RobotTaskEnv`, its surface (the board, the ball) is translated
at every ``reset`` by an offset ``g`` drawn from the env's ``np_random``
(:class:`~spil.envs.core.variation.SceneShift`), while the prior stays the one fitted for
the nominal scene: the residual policy has to move the tool onto the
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

Rewards (:meth:`GoalTask.compute_reward`, the goal-conditioned envs' ``compute_reward``;
per step, a function of the goals only, so hindsight relabelling needs no stored info)
    ``"dense"``: ``r = -min(m, 10) / 10`` in ``[-1, 0]``; ``"sparse"`` (panda-gym's
    convention): ``r = 0`` if ``m <= 1`` else ``-1``. Either way an episode's return lies in
    ``[-n_steps, 0]`` for any action type (100-120 steps at the registered 20 Hz).

The goal-env contract (Gymnasium-Robotics' ``GoalEnv``)
    Goal-conditioned envs have ``compute_reward``, ``compute_terminated`` and
    ``compute_truncated(achieved_goal, desired_goal, info)``, vectorised over leading axes;
    the last two are ``False`` everywhere (the episode always runs the whole stroke, and is
    truncated by time at ``max_episode_steps``). All three, and :meth:`GoalTask.is_success`,
    refuse goals holding NaN or inf with a ``ValueError`` naming the argument
    (:func:`check_goals`): a non-finite goal is never scored, so never a success.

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

from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike

from spil.envs.core.backend import StepFigures
from spil.envs.core.sim import BulletSim
from spil.envs.core.task import Episode, Score, SurfaceTask
from spil.envs.core.variation import SceneShift, TranslatedTask

REWARD_TYPES = ("dense", "sparse")
GOAL_UNIT = 100.0  # goals in centimetres
OFFSET_SCALE = 0.02  # m: scale of the offset and error entries of the Box observation
ERROR_CLIP = 10.0  # bound of the scaled error entries (and of the dense reward's m)
_GOAL_BOUND = 300.0  # cm, every goal entry (the base observation's position bound)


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


def check_goals(achieved_goal: ArrayLike, desired_goal: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """``(achieved_goal, desired_goal)`` as float64 arrays of one shape ``(..., 3)``, finite.

    Raises
    ------
    ValueError
        Naming the argument: not numeric, shapes that differ or are not ``(..., 3)``, or a
        NaN or inf entry.
    """
    goals = []
    for name, value in (("achieved_goal", achieved_goal), ("desired_goal", desired_goal)):
        try:
            goal = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(
                f"{name} must be an array of numbers (..., 3), got {value!r}"
            ) from None
        goals.append(goal)
    ag, dg = goals
    if ag.shape != dg.shape or ag.shape[-1:] != (3,):
        raise ValueError(
            f"achieved_goal and desired_goal must have one shape (..., 3), "
            f"got {ag.shape} and {dg.shape}"
        )
    for name, goal in (("achieved_goal", ag), ("desired_goal", dg)):
        if not np.isfinite(goal).all():
            raise ValueError(f"{name} must be finite, got NaN or inf entries")
    return ag, dg


class GoalTask(TranslatedTask):
    """A surface task whose surface moves at every reset, scored on goals (module docstring).

    Parameters
    ----------
    task : SurfaceTask
        The nominal task; it names its ``surface_bodies``.
    shift : SceneShift or (3,) sequence of float
        Distribution of the surface's offset (a sequence: the half widths of the box, m).
    reward_type : {"dense", "sparse"}
    goal_conditioned : bool
        ``Dict`` observations with goals (for HER) instead of a ``Box``.

    Attributes
    ----------
    offset : ndarray (3,)
        The surface's offset this episode (m).
    """

    reset_options = ("scene_offset",)

    def __init__(
        self,
        task: SurfaceTask,
        shift: SceneShift | ArrayLike,
        *,
        reward_type: str = "dense",
        goal_conditioned: bool = False,
    ) -> None:
        if reward_type not in REWARD_TYPES:
            raise ValueError(
                f"reward_type must be one of {list(REWARD_TYPES)}, got {reward_type!r}"
            )
        if not isinstance(goal_conditioned, (bool, np.bool_)):
            raise TypeError(f"goal_conditioned must be a bool, got {goal_conditioned!r}")
        if not isinstance(shift, SceneShift):
            shift = SceneShift(tuple(np.asarray(shift, dtype=float).tolist()))  # type: ignore[arg-type]
        super().__init__(task)
        self.shift = shift
        self.reward_type = reward_type
        self.goal_conditioned = bool(goal_conditioned)

    # ------------------------------------------------------------- the episode's scene
    def episode_options(self, options: dict[str, Any]) -> dict[str, Any]:
        """``scene_offset`` (3,) (m, within the distribution's box) fixes this episode's
        offset instead of drawing it."""
        forced = options.get("scene_offset")
        return {} if forced is None else {"scene_offset": self.shift.check(forced)}

    def reset_scene(
        self, sim: BulletSim, rng: np.random.Generator, options: dict[str, Any]
    ) -> dict[str, Any]:
        offset = options.get("scene_offset")
        self.place(sim, self.shift.sample(rng) if offset is None else offset)
        return {"scene_offset": self.offset.copy()}

    def start_point(self, point: np.ndarray) -> np.ndarray:
        """On the displaced path's start (the prior alone then pulls the tool back onto the
        nominal path within about ``1 / h``)."""
        return point + self.offset

    def plan_points(self, means: np.ndarray) -> np.ndarray:
        return means + self.offset

    # -------------------------------------------------------------- the objective
    def compute_reward(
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
            Finite goals (cm, surface frame).
        info : dict, array_like of dicts or None
            Not used.

        Returns
        -------
        ndarray (...) (a float for single goals)

        Raises
        ------
        ValueError
            For goals of different shapes, not ``(..., 3)``, or holding NaN or inf (the
            message names the argument): a non-finite goal is never scored, so it can never
            count as a success.
        """
        m = self._goal_error(achieved_goal, desired_goal)
        if self.reward_type == "sparse":
            reward = -(m > 1.0).astype(np.float64)
        else:
            reward = -np.minimum(m, ERROR_CLIP) / ERROR_CLIP
        return float(reward) if reward.ndim == 0 else reward

    def is_success(self, achieved_goal: ArrayLike, desired_goal: ArrayLike) -> np.ndarray | bool:
        """Whether goals are within the thresholds (``m <= 1``), vectorised like
        :meth:`compute_reward` and checked the same way (non-finite goals raise).

        ``info["is_success"]`` is this test held at every step so far.
        """
        m = self._goal_error(achieved_goal, desired_goal)
        ok = m <= 1.0
        return bool(ok) if ok.ndim == 0 else ok

    def compute_terminated(
        self, achieved_goal: ArrayLike, desired_goal: ArrayLike, info: Any = None
    ) -> np.ndarray | bool:
        """Whether goals end the episode (the Gymnasium-Robotics ``GoalEnv`` contract):
        never, the episode runs the whole stroke whatever the goals (``False`` of the
        goals' leading shape). Goals are checked as in :meth:`compute_reward`."""
        return self._never(achieved_goal, desired_goal)

    def compute_truncated(
        self, achieved_goal: ArrayLike, desired_goal: ArrayLike, info: Any = None
    ) -> np.ndarray | bool:
        """Whether goals truncate the episode: never (truncation is by time alone, at the
        registered ``max_episode_steps``); ``False`` of the goals' leading shape, goals
        checked as in :meth:`compute_reward`."""
        return self._never(achieved_goal, desired_goal)

    def _never(self, achieved_goal: ArrayLike, desired_goal: ArrayLike) -> np.ndarray | bool:
        out = np.zeros(self._goal_error(achieved_goal, desired_goal).shape, dtype=bool)
        return bool(out) if out.ndim == 0 else out

    def _goal_error(self, achieved_goal: ArrayLike, desired_goal: ArrayLike) -> np.ndarray:
        """The normalised error ``m`` of checked goals (:func:`check_goals`)."""
        ag, dg = check_goals(achieved_goal, desired_goal)
        return normalised_error(ag, dg, *self._tolerances())

    def observation_space(self, base: spaces.Box) -> spaces.Space:
        unit = np.ones(3, dtype=np.float32)
        if self.goal_conditioned:
            obs = spaces.Box(
                np.concatenate([base.low, -unit]),
                np.concatenate([base.high, unit]),
                dtype=np.float32,
            )
            goal = spaces.Box(-_GOAL_BOUND, _GOAL_BOUND, shape=(3,), dtype=np.float32)
            return spaces.Dict({"observation": obs, "achieved_goal": goal, "desired_goal": goal})
        hw = np.asarray(self.shift.half_widths, dtype=np.float32) / OFFSET_SCALE
        clip = np.full(3, ERROR_CLIP, dtype=np.float32)
        return spaces.Box(
            np.concatenate([base.low, -hw, -clip, -unit]),
            np.concatenate([base.high, hw, clip, unit]),
            dtype=np.float32,
        )

    def observe(self, episode: Episode, k: int, figures: StepFigures) -> Any:
        base, x = figures.observation, figures.x
        n = self._normal(episode, k).astype(np.float32)
        if self.goal_conditioned:
            achieved, desired = self._goals(episode, k, x)
            return {
                "observation": np.concatenate([base, n]),
                "achieved_goal": achieved,
                "desired_goal": desired,
            }
        error = (x - episode.track.means[k] - self.offset) / OFFSET_SCALE
        extra = np.concatenate(
            [self.offset / OFFSET_SCALE, np.clip(error, -ERROR_CLIP, ERROR_CLIP)]
        ).astype(np.float32)
        return np.concatenate([base, extra, n])

    def score(
        self,
        episode: Episode,
        k: int,
        figures: StepFigures,
        via_now: Any,
        *,
        rewarded: bool = True,
    ) -> Score:
        """The goal reward (:meth:`compute_reward`) and success: the normalised goal error
        at most 1 at every step so far; ``info`` gets ``scene_offset``, ``surface_normal``
        and ``goal_error`` (and none of the thesis's reward terms)."""
        achieved, desired = self._goals(episode, k, figures.x)
        m = float(normalised_error(achieved, desired, *self._tolerances()))
        episode.held &= m <= 1.0
        info = {
            "scene_offset": self.offset.copy(),
            "surface_normal": self._normal(episode, k),
            "goal_error": m,
        }
        reward = float(self.compute_reward(achieved, desired)) if rewarded else 0.0
        return Score(reward, info, bool(episode.held))

    def _tolerances(self) -> tuple[float, float]:
        crit = self.success
        return GOAL_UNIT * crit.tracking, GOAL_UNIT * crit.surface

    def _goals(self, episode: Episode, k: int, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(achieved, desired) goals (cm, surface frame, float32, within the goal bounds)."""
        frame = surface_frame(self._normal(episode, k))
        achieved = GOAL_UNIT * (frame.T @ (x - episode.track.means[k]))
        desired = GOAL_UNIT * (frame.T @ self.offset)
        achieved = np.clip(achieved, -_GOAL_BOUND, _GOAL_BOUND)
        return achieved.astype(np.float32), desired.astype(np.float32)

    def _normal(self, episode: Episode, k: int) -> np.ndarray:
        return np.array(self.inner.normal(episode.track.means[k]), dtype=np.float64)
