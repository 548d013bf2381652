"""``spil/ICubSequencingVaried{Dense,Sparse}-v0``: the iCub sequencing task with a handover
and a destination drawn per episode.

The thesis task (chapter 10, :class:`spil.envs.icub.env.ICubSequencingEnv`) hands the
sponge over and places it at one fixed pair of positions, so its hand path is the blended
prior (10.2) and only the null space is left to learn. Here both positions are drawn at
every reset from ``np_random`` and shown in the observation; the prior does not know them.

Distribution (per level, the ``difficulty`` keyword; half widths ``w`` in m)
    handover ``h = h_0 + U(-w, w)^3``; destination ``d = d_0 + (U(-w, w)^2, 0)`` (on the
    table: its height does not vary), with ``w`` = 3 cm (``"easy"``, about the spread of
    the demonstrations' keypoints, 1.2 cm standard deviation), 6 cm (``"medium"``, the
    default) and 9 cm (``"hard"``: near the oracle's edge, where its ``J_KL`` on the
    widest draws nears the success threshold).
    ``h_0`` and ``d_0`` are the prior's blended hand mean at the grasp (4.5 s of the
    pick-and-place clock) and the release (13.8 s), :data:`GRASP_TIME`,
    :data:`RELEASE_TIME`: at ``h = h_0, d = d_0`` this is the thesis task.

Action ``Box(-1, 1, (3 + d,), float32)``
    ``a[:3]``: a velocity of ``delta``, the offset of the pick-and-place task's reference,
    ``delta <- clip(delta + a[:3] v dt, -w, w)`` (``v = max_residual_speed``, 0.1 m/s);
    the hand target is the blend (10.2) of the moved pick-and-place mean and the cleaning
    mean, ``mu_t + Sigma_t pi_1 Sigma_1^{-1} delta`` (the blend is linear in the task
    means), no lower than the hand on the table (2.5 cm above its top) or the prior path
    where that is lower. While cleaning dominates the hand therefore stays on the cleaning
    path, and the box keeps the target where the arm can reach it. The hand follows the
    target by the closed-loop IK (10.3). ``a[3:]``: the null-space velocity of the thesis id.

Observation (float32, finite bounds)
    The thesis id's (phase, ``q``, hand, blended hand mean, activations, the tasks' joint
    means), then ``delta`` (3), ``h`` (3) and ``d`` (3).

Limits
    The tanh joint space keeps every joint inside its limits for every action. Held
    box-edge actions on the hard level (``scripts/check_icub_varied.py``) can carry the
    target to the edge of the workspace, where for about 1 % of the sign patterns the IK
    loses the hand's path (the tracking test then fails the episode).

Success (``info["is_success"]``, every step: no test failed so far)
    the hand within :data:`REACH_TOLERANCE` (2 cm) of ``h`` at the grasp step and of ``d``
    at the release step; ``J_KL = sum_t KL_t`` (10.6, the thesis's cost against the
    demonstrations' joint mixture, which is not adapted) at most ``30 T`` (6000 at the
    default 200 steps, the thesis id's :data:`~spil.envs.icub.env.SUCCESS_MEAN_KL`); the
    hand within 1 mm of its target at every step (the thesis id's tracking test).

Rewards (``reward_type``)
    ``"dense"``: ``r_t = -KL_t / 30 - e_t``, ``e_t = min(|x_t - g| / 2 cm, 10)`` on the steps
    of the two holds (``g = h`` from 3.5 s to 4.5 s of the pick-and-place clock, ``g = d``
    from 13.0 s to 13.8 s), 0 elsewhere; ``"sparse"``: 0, and -1 at the last step of an
    episode that failed.

References (:meth:`ICubSequencingVariedEnv.reference_action`)
    ``"constant"``: from the observed ``h, d`` only, the constant target velocity whose
    ramp ``delta_i = i c`` is closest (least squares) to the two offsets at the grasp and
    release steps, and no null-space motion; ``"oracle"``: the true positions
    (:meth:`ICubSequencingVariedEnv.scene`), ``delta`` driven along the via-point bumps of
    :func:`via_point_offsets` (the pick-and-place reference adapted to the two positions,
    blended again by (10.2)), plus the
    prior's posture feedback in the null space
    (:meth:`spil.envs.icub.task.SequencingTask.posture_feedback_actions`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike

from spil._util.checks import check_choice, check_real
from spil.envs.icub.env import SUCCESS_MEAN_KL, TABLE_TOP, ICubSequencingEnv

__all__ = [
    "DIFFICULTIES",
    "HALF_WIDTHS",
    "ICubSequencingVariedEnv",
    "REACH_TOLERANCE",
    "via_point_offsets",
]

#: half widths (m) of the handover box (per axis) and the destination box (x, y) per level
HALF_WIDTHS = {"easy": 0.03, "medium": 0.06, "hard": 0.09}
DIFFICULTIES = tuple(HALF_WIDTHS)
REWARD_TYPES = ("dense", "sparse")
REACH_TOLERANCE = 0.02  # m, hand to handover at the grasp, to destination at the release
MAX_RESIDUAL_SPEED = 0.1  # m/s of a unit Cartesian action
HAND_ABOVE_TABLE = 0.025  # m, the hand holding the sponge on the table (the demonstrations')
ERROR_CLIP = 10.0  # bound of the dense reward's reach term (in tolerances)
# the pick-and-place clock (s; the demonstrations' keypoints): the hand reaches the handover,
# grasps, is placed at the destination, releases
HANDOVER_TIME, GRASP_TIME, PLACE_TIME, RELEASE_TIME = 3.5, 4.5, 13.0, 13.8
ORACLE_RAMP = 1.5  # s of the pick-and-place clock, rise and fall of the oracle's bumps
_POSTURE_GAIN, _POSTURE_LOOKAHEAD = 16.0, 3  # the task's posture feedback defaults


def _minimum_jerk(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10.0 - 15.0 * u + 6.0 * u**2)


def via_point_offsets(
    clock: ArrayLike, handover_offset: ArrayLike, destination_offset: ArrayLike, end: float
) -> np.ndarray:
    """The oracle's offset of the pick-and-place reference on its own clock, (T, 3).

    The via-point adaptation of the pick-and-place task: its mean is moved by ``Delta_h``
    while the hand is at the handover (``[3.5, 4.5]`` s) and by ``Delta_d`` while it is at
    the destination (``[13.0, 13.8]`` s), with minimum-jerk rises and falls of
    :data:`ORACLE_RAMP` (the last fall ends at ``end``, the task's duration) and zero
    elsewhere, so the motion stays on the demonstrations except near the two via-points.
    """
    s = np.asarray(clock, dtype=float)

    def bump(rise: float, top: float, fall: float, down: float) -> np.ndarray:
        return _minimum_jerk((s - rise) / (top - rise)) * (
            1.0 - _minimum_jerk((s - fall) / (down - fall))
        )

    b_h = bump(HANDOVER_TIME - ORACLE_RAMP, HANDOVER_TIME, GRASP_TIME, GRASP_TIME + ORACLE_RAMP)
    b_d = bump(PLACE_TIME - ORACLE_RAMP, PLACE_TIME, RELEASE_TIME, max(end, RELEASE_TIME + 1e-3))
    return b_h[:, None] * np.asarray(handover_offset) + b_d[:, None] * np.asarray(
        destination_offset
    )


class ICubSequencingVariedEnv(ICubSequencingEnv):
    """iCub sequencing with a drawn handover and destination; see the module docstring.

    Parameters
    ----------
    render_mode : {None, "rgb_array", "human"}
    difficulty : {"easy", "medium", "hard"}
        The level (:data:`HALF_WIDTHS`).
    reward_type : {"dense", "sparse"}
    max_residual_speed : float
        Speed (m/s) of a unit Cartesian action, in ``(0, 1]``.
    **kwargs
        The thesis id's arguments (:class:`~spil.envs.icub.env.ICubSequencingEnv`).
    """

    def __init__(
        self,
        render_mode: str | None = None,
        *,
        difficulty: str = "medium",
        reward_type: str = "dense",
        max_residual_speed: float = MAX_RESIDUAL_SPEED,
        **kwargs: Any,
    ) -> None:
        self.difficulty = check_choice(difficulty, "difficulty", DIFFICULTIES)
        self.reward_type = check_choice(reward_type, "reward_type", REWARD_TYPES)
        self.max_residual_speed = check_real(
            max_residual_speed, "max_residual_speed", minimum=0.0, strict=True, maximum=1.0
        )
        self.half_width = HALF_WIDTHS[self.difficulty]
        super().__init__(render_mode, **kwargs)
        task = self.task
        ref = task.reference
        clock = ref.task_times[:, 0]
        self.grasp_step = int(np.argmin(np.abs(clock - GRASP_TIME)))
        self.release_step = int(np.argmin(np.abs(clock - RELEASE_TIME)))
        self.nominal_handover = ref.cartesian_mean[self.grasp_step].copy()
        self.nominal_destination = ref.cartesian_mean[self.release_step].copy()
        self._holds = [
            ((clock >= HANDOVER_TIME - 1e-9) & (clock <= GRASP_TIME + 1e-9), 0),
            ((clock >= PLACE_TIME - 1e-9) & (clock <= RELEASE_TIME + 1e-9), 1),
        ]
        # (10.2) is linear in the task means: moving the pick-and-place mean by delta moves
        # the blended mean by Sigma_bar pi_1 Sigma_1^{-1} delta
        pp_cov = ref.task_cartesian_covariances[:, 0]
        self._pp_gain = np.linalg.solve(pp_cov, ref.cartesian_covariance).transpose(0, 2, 1)
        self._pp_gain *= ref.weights[:, 0, None, None]
        last = task.n_steps
        ahead = np.minimum(np.arange(1, last + 1) + _POSTURE_LOOKAHEAD, last)
        self._posture_goals = task.ik.to_internal(task._mix_mean[ahead])
        self._floor = np.minimum(ref.cartesian_mean[:, 2], TABLE_TOP + HAND_ABOVE_TABLE)
        d = task.n_joints
        self.action_space = spaces.Box(-1.0, 1.0, shape=(3 + d,), dtype=np.float32)
        w = np.array([self.half_width] * 3)
        box = np.concatenate([self.nominal_handover - w, self.nominal_destination - w])
        low = np.concatenate([self._obs_low, -w, box])
        high = np.concatenate([self._obs_high, w, box + 2 * np.concatenate([w, w])])
        self._obs_low, self._obs_high = low, high
        self.observation_space = spaces.Box(
            low.astype(np.float32), high.astype(np.float32), dtype=np.float32
        )
        self._start_episode()

    # -------------------------------------------------------------- episode
    def _start_episode(self) -> None:
        w = self.half_width
        rng = self.np_random
        self._handover = self.nominal_handover + rng.uniform(-w, w, size=3)
        self._destination = self.nominal_destination.copy()
        self._destination[:2] += rng.uniform(-w, w, size=2)
        self._sponge_position = self._handover.copy()
        self._offset = np.zeros(3)
        self._released_at = self._handover
        self._reach_errors = [np.inf, np.inf]  # until their steps
        self._oracle_plan: np.ndarray | None = None
        self._scene_obs = np.concatenate([self._handover, self._destination]).astype(np.float32)

    def scene(self) -> dict[str, np.ndarray]:
        """The episode's true task parameters (what the oracle reads): ``handover``,
        ``destination`` (m, world frame) and the current ``offset`` ``delta`` of the
        pick-and-place reference."""
        return {
            "handover": self._handover.copy(),
            "destination": self._destination.copy(),
            "offset": self._offset.copy(),
        }

    def _command(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        step = np.minimum(np.maximum(action[:3], -1.0), 1.0) * (
            self.max_residual_speed * self.task.dt
        )
        w = self.half_width
        self._offset = np.minimum(np.maximum(self._offset + step, -w), w)
        i = self._step + 1
        target = self.task.reference.cartesian_mean[i] + self._pp_gain[i] @ self._offset
        target[2] = max(target[2], self._floor[i])  # the hand does not go into the table
        return target, action[3:]

    def _observation(self) -> np.ndarray:
        offset = self._offset.astype(np.float32)
        return np.concatenate([super()._observation(), offset, self._scene_obs])

    def _goal_error(self, which: int) -> float:
        goal = self._handover if which == 0 else self._destination
        e = self._x - goal
        return float(np.sqrt(e @ e))

    def _info(self) -> dict:
        info = super()._info()
        step = self._step
        for which, at in enumerate((self.grasp_step, self.release_step)):
            if step == at:
                self._reach_errors[which] = self._goal_error(which)
        if step == self.release_step:  # the sponge stays where the hand released it
            self._released_at = self._x - np.array([0.0, 0.0, 0.02])
        reached = all(
            step < at or err <= REACH_TOLERANCE
            for at, err in zip((self.grasp_step, self.release_step), self._reach_errors)
        )
        info["handover_error"], info["destination_error"] = self._reach_errors
        info["target_offset"] = self._offset.copy()
        info["is_success"] = bool(info["is_success"] and reached)
        return info

    def _reward(self, kl: float, info: dict) -> float:
        if self.reward_type == "sparse":
            return -1.0 if self._step >= self.n_steps and not info["is_success"] else 0.0
        reward = -kl / SUCCESS_MEAN_KL
        for mask, which in self._holds:
            if mask[self._step]:
                reward -= min(self._goal_error(which) / REACH_TOLERANCE, ERROR_CLIP)
        return reward

    # -------------------------------------------------------------- references
    def reference_action(self, name: str, observation: Any) -> np.ndarray:
        """The ``"constant"`` or ``"oracle"`` reference's action at this step (float32).

        ``"constant"`` reads only the observed handover and destination (the last six
        entries of ``observation``): the target velocity ``c`` minimising
        ``|i_g c - Delta_h|^2 + |i_r c - Delta_d|^2`` (grasp and release steps ``i_g``,
        ``i_r``), no null-space motion. ``"oracle"`` reads :meth:`scene`: the velocity
        that moves ``delta`` onto :func:`via_point_offsets` of the true positions at the
        next step, and the posture feedback of
        :meth:`~spil.envs.icub.task.SequencingTask.posture_feedback_actions` in the null
        space. Both clip to the action box.

        Raises
        ------
        ValueError
            For another ``name``.
        """
        name = check_choice(name, "name", ("constant", "oracle"))
        task, d = self.task, self.task.n_joints
        unit = self.max_residual_speed * task.dt
        out = np.zeros(3 + d)
        if name == "constant":
            obs = np.asarray(observation, dtype=np.float64)
            dh = obs[-6:-3] - self.nominal_handover
            dd = obs[-3:] - self.nominal_destination
            i_g, i_r = self.grasp_step, self.release_step
            out[:3] = (i_g * dh + i_r * dd) / (i_g**2 + i_r**2) / unit
        elif self._step < self.n_steps:
            i = self._step
            plan = self._oracle_offsets()
            out[:3] = (plan[i + 1] - self._offset) / unit
            out[3:] = _POSTURE_GAIN * (self._posture_goals[i] - self._z) / task.max_null_speed
        return np.clip(out, -1.0, 1.0).astype(np.float32)

    def _oracle_offsets(self) -> np.ndarray:
        """The oracle's ``delta`` on the grid (T + 1, 3), built once per episode."""
        if self._oracle_plan is None:
            ref = self.task.reference
            delta = via_point_offsets(
                ref.task_times[:, 0],
                self._handover - self.nominal_handover,
                self._destination - self.nominal_destination,
                float(ref.task_times[-1, 0]),
            )
            self._oracle_plan = delta
        return self._oracle_plan

    # -------------------------------------------------------------- rendering
    def _build_scene(self) -> None:
        super()._build_scene()
        self._sim.create_box(
            "destination",
            (0.04, 0.03, 0.001),
            position=tuple(self._handover),
            rgba=(0.2, 0.7, 0.3, 1.0),
            collision=False,
        )

    def _sponge_target(self) -> np.ndarray:
        # from the episode's state, so that a frame shows the sponge right however few
        # frames were rendered before it
        if self._step < self.grasp_step:
            return self._handover
        if self._step < self.release_step:
            return self._x - np.array([0.0, 0.0, 0.02])
        return self._released_at

    def render(self) -> np.ndarray | None:
        if self.render_mode is not None:
            spot = self._destination - np.array([0.0, 0.0, 0.025])
            self.sim.set_base_position("destination", spot)
        return super().render()

    # -------------------------------------------------------------- policy search
    def parameter_actions(self, theta: ArrayLike) -> np.ndarray:
        """Open-loop actions ``(T, 3 + d)``: no Cartesian motion (the hand follows the
        prior path) and ``Theta^T Phi(t)`` in the null space."""
        null = super().parameter_actions(theta)
        return np.concatenate([np.zeros((len(null), 3)), null], axis=1)

    # No open-loop cost: an episode's cost depends on its draws, so policy search steps
    # the env with :meth:`parameter_actions` (spil.policy_search.problems.EnvProblem).
    rollout_cost = None  # type: ignore[assignment]
