"""``spil/ICubSequencing-v0``: null-space control of iCub while it sequences two tasks.

A step-wise MDP over the sequenced trajectory of thesis chapter 10 (Algorithm 4):

* the hand follows the blended Cartesian path (10.2) by closed-loop IK (10.3), so the policy
  cannot disturb the task: in the default tanh joint space ``info["cartesian_error"]`` (m)
  stays below the IK tolerance (0.1 mm) for every action sequence and every allowed
  ``max_null_speed`` (the null-space band of :class:`spil.envs.icub.ik.NullSpaceIK` keeps
  the joints serving the hand);
* **action** ``a_t`` in ``Box(-1, 1, (d,), float32)``: the null-space velocity ``N_t`` of
  (10.3), scaled by ``max_null_speed`` (default 0.25 rad/s; in ``joint_space="tanh"`` it is a
  velocity of the tanh coordinate ``xi``, ``dq = q_e sech^2(xi) dxi``);
* **reward** ``r_t = -KL_t``, the variational KL (10.8) between the joint reference mixture
  (10.5) and the propagated Gaussian (10.4, regularised in the null space), so the episode
  return is ``-J_KL`` (10.6);
* **observation** (float32, finite bounds): phase ``t / T``, joint positions ``q`` (d), hand
  position (3), and the reference at this phase: blended hand mean (3), activations
  ``pi_k`` (K) and the joint means of every task (K x d);
* **prior switch** ``prior=None`` (default ``"task"``): the task's sequenced path no longer
  drives the hand. Eq. (10.3)'s step is ``J^+ (x*_t - x) + N a``: the range-space term is
  the prior's, and the null-space projector only keeps the action from disturbing it. With
  the prior off both go, and the action becomes the whole joint velocity,
  ``xi_{t+1} = xi_t + max_null_speed a dt`` (:meth:`spil.envs.icub.ik.NullSpaceIK.free_step`,
  the same bounds: in tanh space no action reaches a joint limit); the observation
  (which shows the path), the reward and the success test are the task's, unchanged. It is
  the RL benchmark's from-scratch mode; :meth:`ICubSequencingEnv.rollout_cost` (the prior's
  policy search) is refused in it;
* start: the hand on the blended path at ``t = 0``, in the posture closest to the
  pick-and-place joint reference there (static IK from that reference); the rest of the body
  (left arm, legs, head, and the wrist unless active) holds
  :data:`spil.envs.icub.robot.NATURAL_POSE`;
* ``truncated`` at the end of the sequence (``T = duration * control_rate`` steps, 200 at
  the default 10 Hz, registered as ``max_episode_steps``); never ``terminated``;
* **success** ``info["is_success"]`` (every step): the hand error stayed within 1 mm
  (:data:`SUCCESS_CARTESIAN_ERROR`) at every step so far and the running
  ``info["j_kl"] = sum_t KL_t`` is at most ``30 T`` (:data:`SUCCESS_MEAN_KL` per step:
  6000 at the default 200 steps; zero actions give 4765, held +-1 actions ~25000);
* copies: ``copy.deepcopy`` and ``pickle`` rebuild an independent world and replay the
  episode (:mod:`spil.envs.core.lifecycle`);
* native memory: creating and closing this env leaks about 0.33 MB per cycle inside
  pybullet's URDF loader (``URDF_MERGE_FIXED_LINKS``, 0.06 MB without the flag, which the
  model needs; measured over 30 cycles); resets do not grow. Create it once per process;
* rendering: the hand's target path (green dots) and its trace so far (dark blue,
  :class:`spil.envs.core.markers.TaskMarkers`), from :data:`DEFAULT_CAMERA` on the hand's
  workspace; one frame per step, so ``metadata["render_fps"]`` is the control rate (the class
  value is the default 10 Hz; an instance at another ``control_rate`` carries its own
  ``metadata``);
* after :meth:`ICubSequencingEnv.close` (idempotent), ``reset``, ``step`` and ``render``
  raise ``RuntimeError``.

The rollout is kinematic (joint states are set, physics is never stepped; the pybullet body
is brought to the IK configuration whenever the world is looked at, :attr:`sim` and
:meth:`render`, so an unrendered training episode makes no pybullet call), the reference,
the cost's constant terms and the bases are computed once at construction; an episode is
the IK loop plus the closed-form KL per step. The open-loop basis policy
``a_t = Theta^T Phi(t)`` of (10.3) is :meth:`ICubSequencingEnv.parameter_actions`, and
:func:`spil.envs.icub.task.rollout_cost` evaluates ``J_KL(Theta)`` without pybullet.
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike

from spil._util.checks import check_real
from spil.envs.core.config import TASK_PRIOR, CameraOptions, check_prior
from spil.envs.core.lifecycle import LifecycleEnv
from spil.envs.core.markers import TaskMarkers
from spil.envs.core.sim import BulletSim, Camera
from spil.envs.icub.demonstrations import _KEYPOINTS, TASKS
from spil.envs.icub.robot import DEFAULT_ACTIVE_JOINTS, ICubBody
from spil.envs.icub.task import SequencingTask
from spil.imitation.sequencing import ActivationSchedule

__all__ = ["ICubSequencingEnv", "DEFAULT_CAMERA"]

DEFAULT_CAMERA = Camera(
    target=(0.25, -0.17, 0.63), distance=0.6, yaw=55.0, pitch=-22.0, width=320, height=240
)
TABLE_TOP = 0.51
_DEFAULT_CONTROL_RATE = 10.0  # Hz, steps per second (and frames per second of a video)
_GRASP_TIME, _RELEASE_TIME = 4.5, 13.8  # s on the pick-and-place clock (see demonstrations)
MAX_NULL_SPEED = 5.0  # the largest max_null_speed (the tracking promise is tested there)
MAX_CONTROL_RATE = 100.0  # Hz (2000 steps for the default 20 s schedule)
SUCCESS_CARTESIAN_ERROR = 1e-3  # m, largest hand error of a successful episode
SUCCESS_MEAN_KL = 30.0  # largest J_KL / T of a success (zero actions give 23.8 at defaults)


class ICubSequencingEnv(LifecycleEnv):
    """iCub sequencing pick-and-place and cleaning (thesis Sec. 10.3); see the module docstring.

    Parameters
    ----------
    render_mode : {None, "rgb_array", "human"}
    joint_space : {"tanh", "plain"}
        ``"tanh"`` (default) integrates the IK on ``xi`` with ``q = q_e tanh(xi) + q_o``: no
        action can push a joint past its limit, and the hand tracks its path whatever the
        actions. ``"plain"`` integrates ``q`` and clips it at the limits; a joint held at its
        limit by the clip can no longer serve the hand, so null-space commands can then break
        the tracking (``info["cartesian_error"]`` shows it; with ``+-1`` actions held for the
        whole episode it reaches about 1 cm for 15 of the 128 sign patterns).
    control_rate : float
        Steps per second (default 10 Hz); also ``metadata["render_fps"]``.
    schedule : ActivationSchedule, optional
        Task activations (default: 20 s, cleaning from 7.5 s to 12.5 s).
    active_joints : sequence of str
        Default torso + right arm (7); add ``spil.envs.icub.robot.WRIST_JOINTS`` for 10.
    null_std : float
        Null-space standard deviation (rad) completing the propagated covariance.
    max_null_speed : float
        Speed of a unit action, in ``(0, 5]`` (:data:`MAX_NULL_SPEED`). In tanh space the
        hand error stays below the IK tolerance for every value (the null-space band of
        :class:`spil.envs.icub.ik.NullSpaceIK`; tested with all 128 held +-1 sign patterns
        at 0.25 and 5).
    n_basis : int
        Bases ``O`` of the open-loop basis policy.
    camera : spil.envs.core.sim.Camera, optional
        Base camera (default :data:`DEFAULT_CAMERA`).
    render_width, render_height, render_target_position, render_distance, render_yaw, render_pitch
        Camera arguments as in panda-gym (:class:`spil.envs.core.config.CameraOptions`).
    prior : {"task", None}
        ``"task"`` (default): the hand follows the sequenced path and the action is the
        null-space velocity; ``None``: the prior is switched off and the action is the
        whole joint velocity (module docstring).
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": _DEFAULT_CONTROL_RATE}

    def __init__(
        self,
        render_mode: str | None = None,
        *,
        joint_space: str = "tanh",
        control_rate: float = _DEFAULT_CONTROL_RATE,
        schedule: ActivationSchedule | None = None,
        active_joints: Sequence[str] = DEFAULT_ACTIVE_JOINTS,
        null_std: float = 0.1,
        max_null_speed: float = 0.25,
        n_basis: int = 5,
        camera: Camera | None = None,
        render_width: int | None = None,
        render_height: int | None = None,
        render_target_position: Sequence[float] | None = None,
        render_distance: float | None = None,
        render_yaw: float | None = None,
        render_pitch: float | None = None,
        prior: str | None = TASK_PRIOR,
    ) -> None:
        self._check_render_mode(render_mode)
        self.prior_on = check_prior(prior)
        camera = CameraOptions(
            render_width, render_height, render_target_position,  # type: ignore[arg-type]
            render_distance, render_yaw, render_pitch,
        ).apply(camera or DEFAULT_CAMERA)  # fmt: skip
        max_null_speed = check_real(
            max_null_speed, "max_null_speed", minimum=0.0, strict=True, maximum=MAX_NULL_SPEED
        )
        control_rate = check_real(
            control_rate, "control_rate", minimum=0.0, strict=True, maximum=MAX_CONTROL_RATE
        )
        self.render_mode = render_mode
        self.task = task = SequencingTask(
            active_joints=tuple(active_joints),
            joint_space=joint_space,
            control_rate=control_rate,
            schedule=schedule,
            null_std=null_std,
            max_null_speed=max_null_speed,
            n_basis=n_basis,
        )
        if task.control_rate != type(self).metadata["render_fps"]:
            self.metadata = {**type(self).metadata, "render_fps": task.control_rate}
        self.n_steps = task.n_steps
        self.action_space = spaces.Box(-1.0, 1.0, shape=(task.n_joints,), dtype=np.float32)
        self._init_observation()
        self._sim = self._world = BulletSim(render_mode, camera=camera)
        self._closed = False
        try:
            self.robot = ICubBody(self._sim, task.active_joints)
            self._build_scene()
            self._sim.save_state()
        except Exception:
            self.close()
            raise
        self._step = 0
        self._plan_shown = False
        self._j_kl = 0.0
        self._tracking_held = True
        self._z = task.z0
        self._q = task.ik.to_joint(task.z0)
        self._x, self._jac = task.x0, task.jac0
        self._target = task.reference.cartesian_mean[0]
        self._sim_stale = True

    def _init_observation(self) -> None:
        """The observation's bounds and its rows that depend on the step alone (phase and
        reference, float32, inside the bounds; ``q`` and the hand are filled in per step)."""
        task = self.task
        d, k = task.n_joints, len(TASKS)
        lo_x, hi_x = np.array([-1.0, -1.0, -0.4]), np.array([1.0, 1.0, 1.6])
        low = np.concatenate(
            [[0.0], task.lower, lo_x, lo_x, np.zeros(k), np.tile(task.lower - np.pi, k)]
        )
        high = np.concatenate(
            [[1.0], task.upper, hi_x, hi_x, np.ones(k), np.tile(task.upper + np.pi, k)]
        )
        self._obs_low, self._obs_high = low, high
        self.observation_space = spaces.Box(
            low.astype(np.float32), high.astype(np.float32), dtype=np.float32
        )
        ref = task.reference
        self._ref_obs = np.concatenate(
            [
                ref.cartesian_mean,
                ref.weights,
                ref.joint.means.reshape(ref.joint.means.shape[0], -1),
            ],
            axis=1,
        )
        rows = np.concatenate(
            [
                (np.arange(self.n_steps + 1) / self.n_steps)[:, None],
                np.zeros((self.n_steps + 1, d + 3)),
                self._ref_obs,
            ],
            axis=1,
        )
        self._obs_rows = np.clip(rows, low, high).astype(np.float32)

    # -------------------------------------------------------------- scene
    def _build_scene(self) -> None:
        sim = self._sim
        sim.create_box(
            "table",
            (0.16, 0.28, 0.02),
            position=(0.36, -0.16, TABLE_TOP - 0.02),
            rgba=(0.55, 0.4, 0.25, 1.0),
            collision=False,
        )
        self._handover = np.array(_KEYPOINTS["pick_and_place"][2][1])
        sim.create_box(
            "sponge",
            (0.035, 0.025, 0.015),
            position=tuple(self._handover),
            rgba=(0.95, 0.85, 0.1, 1.0),
            collision=False,
        )
        self._sponge_position = self._handover.copy()
        # The hand's blended target path (visual-only dots), in envs that render.
        self._markers = None
        if self.render_mode is not None:
            self._markers = TaskMarkers(
                sim, n_prior=120, n_via=0, n_ink=400, prior_radius=0.004, ink_radius=0.005,
                ink_spacing=0.005,
            )  # fmt: skip

    def _sponge_target(self) -> np.ndarray:
        clock = self.task.reference.task_times[self._step, 0]
        if clock < _GRASP_TIME:
            return self._handover
        if clock < _RELEASE_TIME:
            self._sponge_position = self._x - np.array([0.0, 0.0, 0.02])
        return self._sponge_position

    # -------------------------------------------------------------- gymnasium API
    def _observation(self) -> np.ndarray:
        # Phase and reference rows are precomputed (float32, inside the bounds); q is inside
        # the joint limits and the hand inside its reach, so only they are filled in.
        obs = self._obs_rows[self._step].copy()
        d = self.task.n_joints
        obs[1 : 1 + d] = self._q
        obs[1 + d : 4 + d] = self._x
        return obs

    def _info(self) -> dict:
        margins = np.minimum(self._q - self.task.lower, self.task.upper - self._q)
        err = self._x - self._target
        cartesian_error = float(np.sqrt(err @ err))
        self._tracking_held &= cartesian_error <= SUCCESS_CARTESIAN_ERROR
        return {
            "time": float(self.task.times[self._step]),
            "cartesian_error": cartesian_error,
            "joint_limit_margins": margins,
            "joint_limit_margin": float(margins.min()),
            "j_kl": self._j_kl,
            "is_success": bool(
                self._tracking_held and self._j_kl <= SUCCESS_MEAN_KL * self.n_steps
            ),
        }

    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self._check_open()
        self._record_reset(seed, options)
        if options:
            raise ValueError(f"ICubSequencingEnv.reset takes no options, got {sorted(options)}")
        self._sim.restore_state()
        self._plan_shown = False
        task = self.task
        self._step = 0
        self._z = task.z0.copy()
        self._q = task.ik.to_joint(self._z)
        self._x, self._jac = task.x0.copy(), task.jac0.copy()
        self._sponge_position = self._handover.copy()
        self._sim_stale = True
        self._j_kl = 0.0
        self._tracking_held = True
        self._target = task.reference.cartesian_mean[0]
        self._start_episode()
        if self._markers is not None:  # the hand's trace starts at its start
            self._markers.reset_trace()
            self._markers.trace(self._x, True)
        return self._observation(), self._info()

    def _start_episode(self) -> None:
        """Draw what varies per episode (after the reset, ``np_random`` seeded); none here."""

    def _command(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The hand target of the next step and the normalised null-space action."""
        return self.task.reference.cartesian_mean[self._step + 1], action

    def _reward(self, kl: float, info: dict) -> float:
        """The step's reward from its ``KL_t`` and ``info``: ``-KL_t`` (10.6)."""
        return -kl

    def step(self, action: ArrayLike) -> tuple[np.ndarray, float, bool, bool, dict]:
        self._check_open()
        if self._step >= self.n_steps:
            raise RuntimeError("the episode is over (truncated); call reset()")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError("action contains NaN or inf")
        self._record("step", a.copy())
        task = self.task
        i = self._step
        self._target, null_action = self._command(a)  # the path's target, in both modes
        if self.prior_on:
            self._z, self._q, self._x, self._jac, n_corr = task.ik.step(
                self._z, self._x, self._jac, self._target, task.null_velocity(null_action), task.dt
            )
        else:  # the null-space action is the whole joint velocity; nothing tracks the target
            self._z, self._q, self._x, self._jac = task.ik.free_step(
                self._z, task.null_velocity(null_action), task.dt
            )
            n_corr = 0
        self._step = i + 1
        kl = task.kl_step(i + 1, self._q, self._jac)
        self._j_kl += kl
        self._sim_stale = True
        if self._markers is not None:
            self._markers.trace(self._x, True)
        info = self._info()
        info["kl"] = kl
        info["ik_corrections"] = n_corr
        truncated = self._step >= self.n_steps
        return self._observation(), self._reward(kl, info), False, truncated, info

    @property
    def sim(self) -> BulletSim:
        """The pybullet world, with the robot in the current IK configuration."""
        self._check_open()
        if self._sim_stale:
            self.robot.set_positions(self._q)
            self._sim_stale = False
        return self._sim

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gymnasium.logger.warn("render() called with render_mode=None")
            return None
        sponge = self._sponge_target()
        c = self.sim.bullet
        c.resetBasePositionAndOrientation(self._sim.body("sponge"), sponge.tolist(), [0, 0, 0, 1])
        if self._markers is not None and not self._plan_shown:
            self._markers.show_plan(self.task.reference.cartesian_mean)
            self._plan_shown = True
        if self.render_mode == "rgb_array":
            return self._sim.render()
        return None

    # -------------------------------------------------------------- policy-search interface
    @property
    def n_parameters(self) -> int:
        """Entries of ``Theta`` (``O x d``) for :meth:`parameter_actions`."""
        return self.task.n_parameters

    @property
    def n_basis(self) -> int:
        """Number of bases ``O`` of the open-loop policy."""
        return self.task.n_basis

    @property
    def theta_shape(self) -> tuple[int, int]:
        """Shape ``(O, d)`` of ``Theta``."""
        return (self.task.n_basis, self.task.n_joints)

    def basis_policy(self, theta: ArrayLike) -> np.ndarray:
        """Alias of :meth:`parameter_actions`."""
        return self.parameter_actions(theta)

    def parameter_actions(self, theta: ArrayLike) -> np.ndarray:
        """Open-loop actions ``a_t = Theta^T Phi(t)`` for the whole episode, shape (T, d).

        ``theta`` has shape (O, d) or (O * d,); the env clips the actions to [-1, 1]. Returned
        in float64 so that stepping them reproduces :meth:`rollout_cost` exactly.
        """
        return self.task.actions_from_parameters(theta)

    def rollout_cost(self, theta: ArrayLike, seed: int | None = None) -> float:
        """``J_KL(Theta)`` of the open-loop policy, computed without stepping this env.

        Raises
        ------
        RuntimeError
            With the prior switched off (``prior=None``): the cost runs the prior's IK.
        """
        if not self.prior_on:
            raise RuntimeError("rollout_cost runs the prior's IK; this env has prior=None")
        return self.task.rollout_cost(theta, seed)
