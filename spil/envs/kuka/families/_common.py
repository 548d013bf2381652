"""What the via-point and the disturbance families share: the level check, a target path
per episode, its success test and its dense or sparse reward.

A family task wraps a nominal KUKA task (:class:`~spil.envs.kuka.writing.WritingTask`,
:class:`~spil.envs.kuka.polishing.PolishingTask`) as a
:class:`~spil.envs.core.variation.TranslatedTask` (its surface may move; the prior stays the
nominal one) and scores the tool against the episode's *target path* ``p_k`` (the
via-point family: the prior adapted to the episode's via-point; the disturbance family: the
prior's mean carried by the moving surface), which the env's prior does not know.

Error, success and reward (per step ``k``; the thesis's thresholds,
:class:`~spil.envs.core.task.SuccessThresholds`)
    With ``e = R_k^T (x_k - p_k)`` in the surface frame ``R_k`` at ``p_k``
    (:func:`spil.envs.core.goal.surface_frame`, the true surface's normal), the normalised
    error is ``m_k = sqrt((e_1^2 + e_2^2) / (1 cm)^2 + e_3^2 / (0.5 cm)^2)``: ``m_k <= 1``
    is within 1 cm of the target along the surface and 5 mm of it across. A family may
    raise ``m_k`` at some steps (the via-point's: ``max(m_k, |x_k - v| / 5 mm)``).
    ``info["is_success"]`` is true while ``m_k <= 1`` at every step so far (the reset state
    included). Dense reward ``-min(m_k, 10) / 10``, sparse ``0`` if ``m_k <= 1`` else ``-1``
    (returns in ``[-n_steps, 0]``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from spil.envs.core.backend import StepFigures
from spil.envs.core.goal import ERROR_CLIP, REWARD_TYPES, surface_frame
from spil.envs.core.priors import TrajectoryPrior
from spil.envs.core.task import Episode, Score, SurfaceTask
from spil.envs.core.variation import TranslatedTask
from spil.envs.families import LEVELS

TANGENTIAL_TOLERANCE = 0.01  # m (SuccessThresholds.tracking)
NORMAL_TOLERANCE = 0.005  # m (SuccessThresholds.surface)
FEEDBACK = 1.0  # the oracle's extra feedback on the true tool error, in units of h


def check_level(difficulty: object) -> str:
    """``difficulty`` if it is one of :data:`spil.envs.families.LEVELS`."""
    if not isinstance(difficulty, str) or difficulty not in LEVELS:
        raise ValueError(f"difficulty must be one of {list(LEVELS)}, got {difficulty!r}")
    return difficulty


def target_error(task: SurfaceTask, x: np.ndarray, target: np.ndarray) -> float:
    """``m`` of the module docstring: the tool ``x`` against the target point ``target``."""
    frame = surface_frame(task.normal(target))
    e = frame.T @ (np.asarray(x, dtype=float) - target)
    return float(
        np.sqrt((e[0] ** 2 + e[1] ** 2) / TANGENTIAL_TOLERANCE**2 + e[2] ** 2 / NORMAL_TOLERANCE**2)
    )


class FamilyTask(TranslatedTask):
    """A nominal task scored against a per-episode target path (module docstring).

    Subclasses draw the episode in :meth:`reset_scene`, build its target in
    :meth:`begin_episode` (called at the reset's first measurement) and may add to the
    step error (:meth:`step_error`) and the observation (:meth:`observe`).

    Parameters
    ----------
    task : SurfaceTask
        The nominal task (it names its ``surface_bodies``).
    difficulty : {"easy", "medium", "hard"}
    reward_type : {"dense", "sparse"}
    """

    def __init__(self, task: SurfaceTask, difficulty: str, reward_type: str) -> None:
        self.difficulty = check_level(difficulty)
        if reward_type not in REWARD_TYPES:
            raise ValueError(
                f"reward_type must be one of {list(REWARD_TYPES)}, got {reward_type!r}"
            )
        super().__init__(task)
        self.reward_type = reward_type
        self._priors: dict[float, TrajectoryPrior] = {}
        #: the episode's target path ``(K + 1, 3)`` (set by :meth:`begin_episode`)
        self.target = np.zeros((1, 3))

    def nominal_prior(self, duration: float) -> TrajectoryPrior:
        """The task's un-adapted prior over ``duration`` s (kept per duration)."""
        if duration not in self._priors:
            self._priors[duration] = self.inner.prior(duration)
        return self._priors[duration]

    def begin_episode(self, episode: Episode) -> None:
        """Set :attr:`target` for ``episode`` (here: the prior's mean)."""
        self.target = episode.track.means.copy()

    def step_error(self, episode: Episode, k: int, x: np.ndarray, m: float) -> float:
        """The step's error given the target error ``m`` (here: ``m``)."""
        return m

    def score(
        self,
        episode: Episode,
        k: int,
        figures: StepFigures,
        via_now: Any,
        *,
        rewarded: bool = True,
    ) -> Score:
        """Reward and success of step ``k`` (module docstring); ``info`` gets
        ``target_position`` and ``target_error`` (the step's ``m``)."""
        if k == 0 and not rewarded:  # the reset's measurement: a new episode
            self.begin_episode(episode)
        x = figures.x
        target = self.target[k]
        m = self.step_error(episode, k, x, target_error(self, x, target))
        episode.held &= m <= 1.0
        info = {"target_position": target.copy(), "target_error": m}
        if not rewarded:
            return Score(0.0, info, bool(episode.held))
        if self.reward_type == "sparse":
            reward = 0.0 if m <= 1.0 else -1.0
        else:
            reward = -min(m, ERROR_CLIP) / ERROR_CLIP
        return Score(reward, info, bool(episode.held))

    def tracking_action(self, env: Any, k: int, target: np.ndarray) -> np.ndarray:
        """The residual that makes the prior's DS follow ``target`` (K + 1, 3) at step
        ``k``: with ``d = target - mu`` the prior's DS ``v + h (mu - x)`` plus ``u = d_dot +
        h d`` is ``v + d_dot + h (target - x)`` (eq. 9.2 about the target), ``d`` at the
        step's middle and ``d_dot`` its difference over the step, over ``max_speed``."""
        means = env.track.means
        d0, d1 = target[k] - means[k], target[k + 1] - means[k + 1]
        dt = 1.0 / env.control_hz
        h = env.config.gains.h
        u = (d1 - d0) / dt + h * 0.5 * (d0 + d1)
        # the controller's lag: the true tool position against the target, fed back
        u = u + FEEDBACK * h * (target[k] - env.robot.tool_position())
        return np.clip(u / env.config.max_residual_speed, -1.0, 1.0)


#: the family ids' registered defaults: the Varied ids' 20 Hz and 1 m/s per unit action
RL_DEFAULTS = {"control_hz": 20.0, "max_residual_speed": 1.0}


def register_family_ids(family: str, tasks: tuple[tuple[str, str, int], ...]) -> list[str]:
    """Register ``spil/Kuka{Task}{Family}{Dense|Sparse}-v0`` for each ``(Task, "module:
    factory", max_episode_steps)`` of ``tasks`` (the factory takes ``difficulty`` and
    ``reward_type``), and one :class:`~spil.envs.families.FamilyEntry` per level for each
    Dense id (family ``"{family}/{task}"``, with ``family`` e.g. ``"via"``). Returns the ids."""
    from spil.envs.families import FamilyEntry, register_family
    from spil.envs.registration import TaskRow, register_task

    name = {"via": "ViaPoint", "disturbed": "Disturbed"}[family]
    ids = []
    for task, factory, steps in tasks:
        for variant, reward_type in (("Dense", "dense"), ("Sparse", "sparse")):
            env_id = f"spil/Kuka{task}{name}{variant}-v0"
            kwargs = {"difficulty": "medium", "reward_type": reward_type, **RL_DEFAULTS}
            register_task(TaskRow(env_id, factory, steps, kwargs))
            ids.append(env_id)
        for level in LEVELS:
            register_family(
                FamilyEntry(
                    f"spil/Kuka{task}{name}Dense-v0",
                    f"{family}/{task.lower()}",
                    level,
                    {"difficulty": level},
                )
            )
    return ids
