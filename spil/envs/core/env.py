"""The generic environment: one sim, one torque-controlled arm, one surface task, one prior.

:class:`RobotTaskEnv` composes a :class:`~spil.envs.core.sim.BulletSim`, an
:class:`~spil.envs.core.robot.ArmRobot`, a :class:`~spil.envs.core.task.SurfaceTask` and the
task's :class:`~spil.envs.core.priors.TrajectoryPrior`. Everything is loaded once in
``__init__`` and snapshotted; ``reset`` restores the snapshot, adapts the prior to
the episode's via-points, evaluates it on the episode's whole phase grid (one
batched estimator call), and places the tool on the prior's start point by
inverse kinematics.

Timing
------
Physics runs at ``physics_hz`` (default 240 Hz). Torques are recomputed at every
physics tick (the thesis's controller ran at 500 Hz on the real arm); the agent
acts at ``control_hz`` (default 120 Hz, so 2 physics ticks per ``step``). An
episode lasts ``duration`` seconds (default: the task's), i.e.
``round(duration * control_hz)`` steps, then it is truncated. One frame is
rendered per step, so ``metadata["render_fps"]`` is the control rate: the class
value is the default rate, and an instance running at another rate (constructor
or ``reset`` option) carries its own ``metadata`` with that ``render_fps``.

Control (each action type owns its loop, :mod:`spil.envs.core.actions`; every torque passes
the joint-limit guard of :mod:`spil.envs.core.limits`)

``action_type="cartesian_residual"`` (eqs. 9.1-9.2)
    ``xi_dot_d = v_prior + h (mu - xi) + v_push (-n) + max_speed * a``, where ``mu``
    and ``v_prior`` are the prior's mean and velocity interpolated at the tick,
    ``n`` the surface normal and ``v_push`` (default 1 cm/s) the small constant
    push that keeps the tool in contact (thesis 9.2.1); the passive DS controller
    turns it into a force, the slerp-PD law keeps the tool axis into the surface.
``action_type="joint_tanh"`` (eqs. 11.1-11.2)
    The prior's next point is turned into a joint reference by one damped
    resolved-rate step (6-D, tool axis included) from the current configuration,
    offset in tanh space by the action (:class:`spil.envs.core.actions.JointTanhAction`),
    and tracked by :class:`spil.envs.core.control.JointServoController` (computed-torque
    cascade with the prior's velocity fed forward, unable to command the joints out
    of the tanh map's band).

Observation (float32, finite bounds; values are clipped into them)
    ``[q (n), q_dot (n), x (3), phase (1), mu_t (3), chol(Sigma_t) lower triangle (6),
    next via-point position (3), its time to go / duration (1), via-point flag (1)]``.

Reward: :func:`spil.envs.core.task.reward_terms`; every term is in ``info``.

Numerical failure: if the physics produces a non-finite joint state (e.g. under an
absurdly large external force), ``step`` raises ``FloatingPointError`` instead of
returning NaN observations and rewards; ``reset`` restores a valid state.

Info (every step): ``phase``, ``time``, ``tool_position`` (3,), ``prior_mean`` (3,),
``tracking_error`` (m, to the prior's mean now), ``surface_distance`` (m, signed),
``reward_log_likelihood``, ``reward_off_surface``, ``reward_penetration``,
``reward_via_point``, ``reward``; with via-points ``via_point_errors`` (m, NaN until the
via-point's step); ``joint_limit_margins`` (n,) and ``joint_limit_margin`` (rad, to the
nearer URDF limit, from pybullet), ``joint_limit_guard_saturated`` (the guard needed more
than the effort limits during the step); ``is_success``
(:class:`spil.envs.core.task.SuccessThresholds`: so far within 1 cm of the adapted prior
and 5 mm of the surface, every via-point due met within 5 mm; at the last step the
episode's success, which SB3's success-rate logging reads).

Summary

=============  ==============================================================
observation    ``Box`` float32, ``2n + 23`` entries (above), clipped into bounds
action         ``Box(-1, 1, (3,))`` (``cartesian_residual``) or ``(n,)`` (``joint_tanh``)
reward         :func:`spil.envs.core.task.reward_terms`
success        ``info["is_success"]`` at every step (above)
termination    never; truncated after ``n_steps`` (the registered ``max_episode_steps``)
joint limits   guaranteed by :mod:`spil.envs.core.limits` for both action types
copies         ``deepcopy``/``pickle`` rebuild and replay (:mod:`spil.envs.core.lifecycle`)
=============  ==============================================================

Determinism: no randomness is drawn (``reset`` always starts the tool on the prior's
start point); the same seed, options and actions give bit-identical rollouts.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Callable, Hashable, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array, check_positive
from spil.envs.core.actions import (
    ACTION_TYPES,
    CartesianResidualAction,
    JointTanhAction,
    validate_action,
)
from spil.envs.core.backend import PYTHON, StepFigures, select_backend
from spil.envs.core.control import PassiveDSGains
from spil.envs.core.lifecycle import LifecycleEnv, render_camera
from spil.envs.core.markers import TaskMarkers
from spil.envs.core.priors import PriorTrack, TrajectoryPrior, ViaPointSpec, parse_via_points
from spil.envs.core.robot import ArmRobot
from spil.envs.core.sim import BulletSim
from spil.envs.core.task import RewardWeights, SurfaceTask, reward_terms

RESET_OPTIONS = ("via_points", "duration", "control_hz", "demonstrations")
MAX_DURATION = 300.0  # s: an episode's track is ~0.3 kB/step and its estimator call ~2 kB/step
INK_DISTANCE = 2e-3  # m: the tool inks the surface within this distance of it
MIN_CONTROL_HZ = 1.0  # Hz: at most physics_hz physics ticks per step
MIN_PHYSICS_HZ, MAX_PHYSICS_HZ = 60.0, 2000.0  # Hz: stable contact ... cost of a second
_NO_VIA_POINT = np.zeros(5)  # the observation's via-point block when none is ahead
_NO_VIA_POINT.setflags(write=False)
_POSITION_BOUND = 3.0  # m, every world position in the observation
_CHOLESKY_BOUND = 1.0  # m, entries of the prior's Cholesky factor
_DEFAULT_CONTROL_HZ = 120.0  # Hz, agent rate (and frame rate of rendered episodes)
_CACHE_SIZE = 8  # un-adapted priors and tracks kept per env (the most recently used)


class RobotTaskEnv(LifecycleEnv):
    """An arm doing a surface task under a trajectory prior (see the module docstring).

    Parameters
    ----------
    robot_factory : callable(sim, tool) -> ArmRobot
        Builds the robot into the sim.
    task : SurfaceTask
        The task (scene, surface, prior).
    render_mode : {None, "rgb_array", "human"}
    action_type : {"cartesian_residual", "joint_tanh"}
    duration : float, optional
        Episode duration (s); default the task's.
    control_hz : float
        Agent rate (Hz); ``physics_hz`` must be a multiple of it.
    physics_hz : float
        Physics and torque rate (Hz).
    via_points : optional
        Default via-points of every episode (``reset(options={"via_points": ...})``
        overrides them), see :func:`spil.envs.core.priors.parse_via_points`.
    gains : PassiveDSGains, optional
    push_speed : float
        Constant desired speed into the surface (m/s).
    max_residual_speed : float
        Residual velocity of a full ``"cartesian_residual"`` action (m/s).
    reward_weights : RewardWeights, optional
    render_width, render_height, render_target_position, render_distance, render_yaw, render_pitch
        Camera of ``rgb_array`` frames (panda-gym's names); absent ones take the task's
        camera, see :func:`spil.envs.core.lifecycle.render_camera`.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": _DEFAULT_CONTROL_HZ}

    def __init__(
        self,
        robot_factory: Callable[[BulletSim, str], ArmRobot],
        task: SurfaceTask,
        *,
        render_mode: str | None = None,
        action_type: str = "cartesian_residual",
        duration: float | None = None,
        control_hz: float = _DEFAULT_CONTROL_HZ,
        physics_hz: float = 240.0,
        via_points: ViaPointSpec
        | tuple
        | dict
        | Sequence[ViaPointSpec | tuple | dict]
        | None = None,
        gains: PassiveDSGains | None = None,
        push_speed: float = 0.01,
        max_residual_speed: float = 0.05,
        reward_weights: RewardWeights | None = None,
        render_width: int | None = None,
        render_height: int | None = None,
        render_target_position: Sequence[float] | None = None,
        render_distance: float | None = None,
        render_yaw: float | None = None,
        render_pitch: float | None = None,
        backend: str = "auto",
    ) -> None:
        super().__init__()
        self._check_render_mode(render_mode)
        camera = render_camera(
            task.camera,
            render_width=render_width,
            render_height=render_height,
            render_target_position=render_target_position,
            render_distance=render_distance,
            render_yaw=render_yaw,
            render_pitch=render_pitch,
        )
        if action_type not in ACTION_TYPES:
            raise ValueError(
                f"action_type must be one of {list(ACTION_TYPES)}, got {action_type!r}"
            )
        self.render_mode = render_mode
        self.action_type = action_type
        self.task = task
        self.physics_hz = _bounded(physics_hz, "physics_hz", MIN_PHYSICS_HZ, MAX_PHYSICS_HZ)
        self.gains = gains if gains is not None else PassiveDSGains()
        self.push_speed = float(push_speed)
        self.reward_weights = reward_weights if reward_weights is not None else RewardWeights()
        self.backend = select_backend(backend)
        self.sim = BulletSim(render_mode, timestep=1.0 / self.physics_hz, camera=camera)
        self._closed = False
        try:
            self.robot = robot_factory(self.sim, task.tool)
            self._guard_state = self.robot.guard.state
            self._step_physics = self.sim.step_once
            task.build(self.sim)
            # Visual-only task markers, only in envs that render (see markers.py).
            self.markers = TaskMarkers(self.sim) if render_mode is not None else None
            self.sim.save_state("initial")
        except Exception:
            self.sim.close()
            raise
        self._default_duration = duration
        self._set_control_hz(control_hz)
        self._default_control_hz = self.control_hz
        # The default episode's length (reset sets each episode's own).
        self.n_steps = max(1, int(round(self._duration(None) * self.control_hz)))
        self._last_custom: tuple | None = None
        self._base_priors: OrderedDict[float, TrajectoryPrior] = OrderedDict()
        self._base_tracks: OrderedDict[tuple[float, int], PriorTrack] = OrderedDict()
        self._default_via_points = via_points
        self.prior = self._base_prior(self._duration(None))
        if via_points is not None:  # validate early
            parse_via_points(via_points, self.prior.duration)

        if action_type == "cartesian_residual":
            self.action_map = CartesianResidualAction(
                self.robot,
                task,
                self.push_speed,
                self.backend,
                gains=self.gains,
                dt=1.0 / self.physics_hz,
                max_speed=max_residual_speed,
            )
        else:
            self.action_map = JointTanhAction(self.robot, task, self.push_speed, self.backend)
        self.action_space = self.action_map.space
        n = self.robot.n_joints
        lim = self.robot.limits
        vel = np.maximum(lim.velocity, 1.0)
        pos = np.full(3, _POSITION_BOUND)
        low = np.concatenate(
            [lim.lower, -vel, -pos, [0.0], -pos, np.full(6, -_CHOLESKY_BOUND), -pos, [0.0, 0.0]]
        )
        high = np.concatenate(
            [lim.upper, vel, pos, [1.0], pos, np.full(6, _CHOLESKY_BOUND), pos, [1.0, 1.0]]
        )
        self.observation_low = low.astype(np.float32)
        self.observation_high = high.astype(np.float32)
        self.observation_space = spaces.Box(
            self.observation_low, self.observation_high, dtype=np.float32
        )
        self._n = n
        self.track: PriorTrack | None = None
        self._outcome: Callable[[int], StepFigures] | None = None  # bound per episode
        # pending pushes: (link, force (3,), ticks left, world point (3,) or None)
        self._external: list[tuple[int, np.ndarray, int, list[float] | None]] = []

    # ----------------------------------------------------------------- setup
    def _set_control_hz(self, control_hz: float) -> None:
        control_hz = _bounded(control_hz, "control_hz", MIN_CONTROL_HZ, self.physics_hz)
        ratio = self.physics_hz / control_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"physics_hz ({self.physics_hz}) must be a multiple of control_hz ({control_hz})"
            )
        self.control_hz = control_hz
        self.n_substeps = int(round(ratio))
        self._sync_render_fps()

    def _sync_render_fps(self) -> None:
        """``metadata["render_fps"]`` is the current control rate (one frame per step)."""
        default = type(self).metadata
        if self.control_hz == default["render_fps"]:
            self.__dict__.pop("metadata", None)  # the class constant again
        else:
            self.metadata = {**default, "render_fps": self.control_hz}

    def _duration(self, duration: float | None) -> float:
        if duration is None:
            duration = self._default_duration
        if duration is None:
            duration = self.task.default_duration
        return _bounded(duration, "duration", 0.0, MAX_DURATION, open_low=True)

    def _custom_prior(self, demonstrations, duration: float) -> TrajectoryPrior:
        last = self._last_custom
        if last is not None and last[0] is demonstrations and last[1] == duration:
            return last[2]
        prior = self.task.prior(duration, demonstrations)
        self._last_custom = (demonstrations, duration, prior)
        return prior

    def _base_prior(self, duration: float) -> TrajectoryPrior:
        return _lru_get(self._base_priors, duration, lambda: self.task.prior(duration))

    # ----------------------------------------------------------------- reset
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        """Restore the initial state and start an episode.

        Options (each for this episode only; absent ones take the constructor's values)
        -------
        via_points : via-points of this episode (replacing the constructor's), see
            :func:`spil.envs.core.priors.parse_via_points`.
        duration : episode duration (s).
        control_hz : agent rate (Hz).
        demonstrations : a demonstration set for the prior of this episode, in the form
            the task accepts (:meth:`spil.envs.core.task.SurfaceTask.prior`); the prior is
            refitted (GMR + estimator) unless the same object was used last time.
        """
        super().reset(seed=seed)
        self._check_open()
        self._record_reset(seed, options)
        options = dict(options or {})
        unknown = set(options) - set(RESET_OPTIONS)
        if unknown:
            raise ValueError(
                f"unknown reset options {sorted(unknown)}; expected some of {list(RESET_OPTIONS)}"
            )
        self._set_control_hz(options.get("control_hz", self._default_control_hz))
        duration = self._duration(options.get("duration"))
        demos = options.get("demonstrations")
        if demos is None:
            prior = self._base_prior(duration)
        else:
            prior = self._custom_prior(demos, duration)
        via = options.get("via_points", self._default_via_points)
        vps = parse_via_points(via, duration)
        # Via-points are projected onto the surface: the tool can only pass there.
        vps = tuple(ViaPointSpec(v.time, self.task.project(v.position), v.velocity) for v in vps)
        if vps:
            prior = prior.with_via_points(vps)
        self.prior = prior
        self.via_points = vps
        self.n_steps = max(1, int(round(duration * self.control_hz)))
        if vps:
            self.track = prior.track(self.n_steps)
        else:  # the un-adapted prior's track depends on (duration, steps) only
            key = (duration, self.n_steps)
            self.track = _lru_get(self._base_tracks, key, lambda: prior.track(self.n_steps))
        self._via_steps = [int(round(v.time * self.control_hz)) for v in vps]
        self.via_errors = [math.nan] * len(vps)
        self.prior_observations = self._prior_observations()

        self.sim.restore_state("initial")
        self._start_scene()
        self._outcome = None
        if self.markers is not None:
            self.markers.show_plan(self.track.means, [v.position for v in vps])
        start = self.track.means[0]
        self._place_tool(start)
        q, _ = self.robot.joint_state()
        x, quat, _ = self.robot.tool_kinematics()
        self.action_map.reset(q, quat)
        self.robot.guard.reset()
        self._external = []
        self._guard_saturated = False
        self._on_course = True
        self.k = 0
        self._x = x
        for i, step_i in enumerate(self._via_steps):
            if step_i == 0:  # a via-point at t = 0 is met (or not) by the initial placement
                self.via_errors[i] = float(np.linalg.norm(x - vps[i].position))
        # the start is measured in numpy, whatever the backend (once an episode)
        f = PYTHON.outcome(self)(0)
        d, tracking = f.surface_distance, f.tracking_error
        info = self._assemble_info(x, None, d, tracking, f.margins, f.margin)
        return self._extend_observation(f.observation, x), info

    def _start_scene(self) -> None:
        """Set up the episode's scene after the snapshot is restored (here: nothing; the
        varied envs of :mod:`spil.envs.core.goal` draw and place their variation)."""

    def _place_tool(self, target: np.ndarray) -> None:
        """Joint configuration putting the tool point on ``target`` with the desired axis."""
        self.robot.inverse_kinematics(target, self.task.target_orientation(target))

    # ------------------------------------------------------------------ step
    def step(self, action: ArrayLike) -> tuple[np.ndarray, float, bool, bool, dict]:
        if self._closed or self.track is None or self.k >= self.n_steps:
            self._check_steppable()  # raises the error of the case
        a = validate_action(action, self.action_space)
        self._record("step", a)
        k, tr = self.k, self.track
        self.action_map.run(a, tr.segments[k], self.n_substeps, self._tick)
        self.k = k = k + 1
        f = (self._outcome or self._bind_outcome())(k)
        x = self._x = f.x
        d = f.surface_distance
        if self.markers is not None and k % 2 == 0 and abs(d) <= INK_DISTANCE:
            self.markers.ink(x)
        via = self._record_via_points(k, x) if self._via_steps else ()
        terms = reward_terms(self.reward_weights, tr, k, x, d, via, f.log_likelihood)
        info = self._assemble_info(x, terms, d, f.tracking_error, f.margins, f.margin)
        obs = self._extend_observation(f.observation, x)
        return obs, terms["reward"], False, k >= self.n_steps, info

    def _bind_outcome(self) -> Callable[[int], StepFigures]:
        self._outcome = outcome = self.backend.outcome(self)
        return outcome

    def _check_steppable(self) -> None:
        self._check_open()
        if self.track is None:
            raise RuntimeError("call reset() before step()")
        if self.k >= self.n_steps:
            raise RuntimeError("the episode is over (truncated); call reset()")

    def _tick(self) -> None:
        """One physics tick: pending external pushes, then the step; guard saturation noted."""
        if self._external:
            self._apply_external()
        self._step_physics()
        if self._guard_state[2]:  # JointLimitGuard.saturated
            self._guard_saturated = True

    def _record_via_points(self, k: int, x: np.ndarray) -> list[float]:
        """Distances (m) to the via-points whose step is ``k`` (recorded for ``info``)."""
        now = []
        for i, step_i in enumerate(self._via_steps):
            if step_i == k:
                err = float(np.linalg.norm(x - self.via_points[i].position))
                self.via_errors[i] = err
                now.append(err)
        return now

    # ---------------------------------------------------------- perturbation
    def apply_external_force(
        self,
        force: ArrayLike,
        duration: float,
        link: int | None = None,
        position: ArrayLike | None = None,
    ) -> None:
        """Push the arm with ``force`` for ``duration`` s from the next physics tick.

        Parameters
        ----------
        force : array_like, shape (3,)
            Finite force (N, world frame).
        duration : float
            How long the push lasts (s), in ``(0, MAX_DURATION]``.
        link : int, optional
            Link pushed, ``-1`` (base) to the last link; default the fourth movable link
            (the elbow).
        position : array_like, shape (3,), optional
            Finite world point the force is applied at (m); default the link's centre of
            mass at each tick. Each push keeps its own point, so pushes with and without
            one can overlap.

        Notes
        -----
        The force is re-applied at every physics tick (pybullet clears external forces
        after each ``stepSimulation``). A push whose joint torques ``J^T F`` leave the
        joint-limit guard less than it needs within the effort limits can move a joint past
        its limit (:mod:`spil.envs.core.limits`); ``info["joint_limit_guard_saturated"]``
        then says so and ``info["joint_limit_margin"]`` gives the margin.
        """
        self._check_open()
        f = as_float_array(force, "force", shape=(3,))
        pos = None
        if position is not None:
            pos = as_float_array(position, "position", shape=(3,)).tolist()
        duration = _bounded(duration, "duration", 0.0, MAX_DURATION, open_low=True)
        ticks = max(1, int(round(duration * self.physics_hz)))
        links = self.robot.link_indices
        if link is None:
            link = self.robot.joint_indices[3]
        elif isinstance(link, bool) or not isinstance(link, (int, np.integer)):
            raise TypeError(f"link must be an int in [{links[0]}, {links[-1]}], got {link!r}")
        elif link not in links:
            raise ValueError(f"link must be an int in [{links[0]}, {links[-1]}], got {link}")
        self._record("push", f.copy(), duration, int(link), None if pos is None else list(pos))
        self._external.append((int(link), f, ticks, pos))

    def _replay(self, event: tuple) -> None:
        if event[0] == "push":
            self.apply_external_force(event[1], event[2], event[3], event[4])
        else:
            super()._replay(event)

    def _apply_external(self) -> None:
        if not self._external:
            return
        kept = []
        for link, f, ticks, pos in self._external:
            self.sim.apply_force(self.robot.name, link, f, pos)
            if ticks > 1:
                kept.append((link, f, ticks - 1, pos))
        self._external = kept

    # --------------------------------------------------------- observation
    def _prior_observations(self) -> np.ndarray:
        """The observation's prior entries of every step of the episode, ``(K + 1, 14)``:
        ``[mu_k (3), chol lower triangle (6), next via-point position (3), its time to go /
        duration (1), via-point flag (1)]`` (they depend on the step alone)."""
        tr = self.track
        via = np.broadcast_to(_NO_VIA_POINT, (tr.means.shape[0], 5)).copy()
        if self._via_steps:
            ahead = np.asarray(self._via_steps)[None, :] >= np.arange(via.shape[0])[:, None]
            rows = np.flatnonzero(ahead.any(axis=1))
            nxt = ahead[rows].argmax(axis=1)  # the first via-point at or after step k
            times = np.array([v.time for v in self.via_points])[nxt]
            togo = (times - tr.times[rows]) / tr.times[-1]
            via[rows, :3] = np.array([v.position for v in self.via_points])[nxt]
            via[rows, 3] = np.where(0.0 > togo, 0.0, togo)  # max(togo, 0.0)
            via[rows, 4] = 1.0
        return np.concatenate((tr.means, tr.tril, via), axis=1)

    def _extend_observation(self, base: np.ndarray, x: np.ndarray) -> Any:
        """The observation returned for the base one ``base`` (float32, clipped) at tool
        point ``x`` (here ``base`` itself; the varied envs of :mod:`spil.envs.core.goal`
        append their entries)."""
        return base

    def _assemble_info(
        self,
        x: np.ndarray,
        terms: dict | None,
        d: float,
        tracking: float,
        margins: np.ndarray,
        margin: float,
    ) -> dict:
        """The step's info (module docstring) from its measured figures; updates success."""
        k = self.k
        info = {
            "phase": k / self.n_steps,
            "time": self.track.time_floats[k],
            "tool_position": x.copy(),
            "prior_mean": self.track.means[k].copy(),
            "tracking_error": tracking,
            "surface_distance": float(d),
            "joint_limit_margins": margins,
            "joint_limit_margin": margin,
            "joint_limit_guard_saturated": self._guard_saturated,
        }
        self._guard_saturated = False
        if terms is not None:
            info.update(terms)
        if self.via_points:
            info["via_point_errors"] = np.array(self.via_errors)
        crit = self.task.success
        self._on_course &= tracking <= crit.tracking and abs(d) <= crit.surface
        info["is_success"] = bool(
            self._on_course
            and (not self.via_errors or all(not e > crit.via_point for e in self.via_errors))
        )
        return self._extend_info(info, x)

    def _extend_info(self, info: dict, x: np.ndarray) -> dict:
        """The info returned for the base one ``info`` at tool point ``x`` (here ``info``
        itself; the varied envs of :mod:`spil.envs.core.goal` change and add entries)."""
        return info

    # --------------------------------------------------------------- render
    def render(self) -> np.ndarray | None:
        if self.render_mode == "rgb_array":
            self._check_open()
            return self.sim.render()
        return None

    def close(self) -> None:
        if getattr(self, "_closed", True):
            return
        self._closed = True
        self.sim.close()


def _lru_get(cache: OrderedDict, key: Hashable, build: Callable[[], Any]) -> Any:
    """``cache[key]``, built by ``build()`` if absent; keeps the ``_CACHE_SIZE`` latest keys."""
    if key in cache:
        cache.move_to_end(key)
        return cache[key]
    value = build()
    cache[key] = value
    while len(cache) > _CACHE_SIZE:
        cache.popitem(last=False)
    return value


def _bounded(value, name: str, low: float, high: float, *, open_low: bool = False) -> float:
    """``value`` as a float in ``[low, high]`` (``(low, high]`` if ``open_low``)."""
    v = check_positive(value, name, allow_zero=True)
    if v > high or v < low or (open_low and v == low):
        left = "(" if open_low else "["
        raise ValueError(f"{name} must lie in {left}{low:g}, {high:g}], got {value!r}")
    return v
