"""The generic environment: one sim, one torque-controlled arm, one surface task, one prior.

:class:`RobotTaskEnv` composes a :class:`~spil.envs.core.sim.BulletSim`, an
:class:`~spil.envs.core.robot.ArmRobot`, a :class:`~spil.envs.core.task.SurfaceTask` and the
task's :class:`~spil.envs.core.priors.TrajectoryPrior`, with the options of an
:class:`~spil.envs.core.config.EnvConfig`. Everything is loaded once in ``__init__`` and
snapshotted; ``reset`` restores the snapshot, adapts the prior to the episode's
via-points, evaluates it on the episode's whole phase grid (one batched estimator call),
lets the task set up its scene and places the tool on the prior's start point by inverse
kinematics.

The shape is panda-gym's: the env steps the robot (the action type's control loop on the
env's tick backend, :mod:`spil.envs.core.backend`) and measures the step's end (one
:class:`~spil.envs.core.backend.StepFigures`); the task turns that into the reward,
success and its part of the observation (:meth:`~spil.envs.core.task.SurfaceTask.score`,
:meth:`~spil.envs.core.task.SurfaceTask.observe`).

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

Prior switch (``EnvConfig.prior``, ``gym.make(id, prior=None)``)
    With ``prior=None`` the prior no longer drives the tool: each step's segment comes
    from the action alone (:meth:`spil.envs.core.actions.ActionType.prior_off`: the
    Cartesian action is the tool's whole velocity command, the joint action offsets the
    configuration that holds the tool point). The task is unchanged: the same start (the
    prior's start point), observation (the prior's mean and covariance still show the
    target), reward and success test, and the same joint-limit guard. It is the
    from-scratch mode the RL benchmark compares the residual mode with.

Reward: the task's (:meth:`spil.envs.core.task.SurfaceTask.score`; by default
:func:`spil.envs.core.task.reward_terms`, every term in ``info``).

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
reward         the task's, by default :func:`spil.envs.core.task.reward_terms`
success        ``info["is_success"]`` at every step (above)
termination    never; truncated after ``n_steps`` (the registered ``max_episode_steps``)
joint limits   guaranteed by :mod:`spil.envs.core.limits` for both action types
copies         ``deepcopy``/``pickle`` rebuild and replay (:mod:`spil.envs.core.lifecycle`)
=============  ==============================================================

Determinism: no randomness is drawn (``reset`` always starts the tool on the prior's
start point); the same seed, options and actions give bit-identical rollouts.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable, Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike

from spil.envs.core.actions import ACTION_CLASSES, ActionType, validate_action
from spil.envs.core.backend import PYTHON, StepFigures, select_backend
from spil.envs.core.config import (
    DEFAULT_CONTROL_HZ,
    MAX_DURATION,
    EnvConfig,
    bounded,
    check_prior,
    substeps,
)
from spil.envs.core.disturbances import (
    Disturbance,
    check_budget,
    check_force,
    check_point,
    check_velocity_change,
    impulse_force,
    push_disturbance,
)
from spil.envs.core.lifecycle import LifecycleEnv
from spil.envs.core.markers import TaskMarkers
from spil.envs.core.priors import (
    PriorTrack,
    TrajectoryPrior,
    ViaPoint,
    parse_via_points,
    via_position,
)
from spil.envs.core.robot import ArmRobot
from spil.envs.core.sim import BulletSim
from spil.envs.core.task import POSITION_BOUND, Episode, Score, SurfaceTask

RESET_OPTIONS = ("via_points", "duration", "control_hz", "demonstrations")
INK_DISTANCE = 2e-3  # m: the tool inks the surface within this distance of it
_CACHE_SIZE = 8  # un-adapted priors and tracks kept per env (the most recently used)

RobotFactory = Callable[[BulletSim, str], ArmRobot]


class RobotTaskEnv(LifecycleEnv):
    """An arm doing a surface task under a trajectory prior (see the module docstring).

    Parameters
    ----------
    robot_factory : callable(sim, tool) -> ArmRobot
        Builds the robot into the sim, carrying the task's tool.
    task : SurfaceTask
        The task (scene, surface, prior, objective); one env's own.
    config : EnvConfig, optional
        The options (action type, timing, via-points, gains, backend, camera); default
        ``EnvConfig()``.
    render_mode : {None, "rgb_array", "human"}

    Attributes
    ----------
    backend : TickBackend
        The tick backend, chosen here from ``config.backend``.
    episode : Episode or None
        The current episode's prior track, via-points and running success (``None``
        before the first ``reset``).
    k, n_steps : int
        The steps done in the episode, and its length.
    prior_on : bool
        Whether the prior drives the tool (``config.prior``; ``False``: from scratch).
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": DEFAULT_CONTROL_HZ}

    def __init__(
        self,
        robot_factory: RobotFactory,
        task: SurfaceTask,
        config: EnvConfig | None = None,
        *,
        render_mode: str | None = None,
    ) -> None:
        super().__init__()
        self._check_render_mode(render_mode)
        if config is None:
            config = EnvConfig()
        elif not isinstance(config, EnvConfig):
            raise TypeError(f"config must be an EnvConfig, got {type(config).__name__}")
        if not isinstance(task, SurfaceTask):
            raise TypeError(f"task must be a SurfaceTask, got {type(task).__name__}")
        self.render_mode, self.config, self.task = render_mode, config, task
        self.action_type = config.action_type
        self.physics_hz = config.physics_hz
        self.backend = select_backend(config.backend)
        self._build_world(robot_factory)
        self._set_control_hz(config.control_hz)
        self._default_control_hz = self.control_hz
        self._init_priors()
        self.action_map: ActionType = ACTION_CLASSES[config.action_type].from_config(
            self.robot, task, config, self.backend
        )
        self.action_space = self.action_map.space
        self.prior_on = check_prior(config.prior)
        self._init_observation()
        if task.goal_conditioned:  # the Gymnasium-Robotics contract (only goal envs have it)
            self.compute_reward = task.compute_reward
            self.compute_terminated = task.compute_terminated
            self.compute_truncated = task.compute_truncated
        self.episode: Episode | None = None
        self.k = 0
        self._outcome: Callable[[int], StepFigures] | None = None  # bound per episode
        #: the task's ``before_step(env, k)`` if it has one (called before each step's
        #: physics: a task that moves its surface or schedules pushes)
        self._before_step: Callable[[RobotTaskEnv, int], None] | None = getattr(
            task, "before_step", None
        )
        # pending disturbances (spil.envs.core.disturbances)
        self._external: list[Disturbance] = []

    # ----------------------------------------------------------------- setup
    def _build_world(self, robot_factory: RobotFactory) -> None:
        """The sim, the robot, the task's scene and the markers, snapshotted."""
        camera = self.config.camera.apply(self.task.camera)
        self.sim = self._world = BulletSim(
            self.render_mode, timestep=1.0 / self.physics_hz, camera=camera
        )
        self._closed = False
        try:
            self.robot = robot_factory(self.sim, self.task.tool)
            self._guard_state = self.robot.guard.state
            self._step_physics = self.sim.step_once
            self.task.build(self.sim)
            # Visual-only task markers, only in envs that render (see markers.py).
            self.markers = TaskMarkers(self.sim) if self.render_mode is not None else None
            self.sim.save_state("initial")
        except Exception:
            self.sim.close()
            raise

    def _init_priors(self) -> None:
        """The prior caches, the default episode's prior and length (reset sets each
        episode's own), and the default via-points checked against its duration."""
        self._last_custom: tuple | None = None
        self._base_priors: OrderedDict[float, TrajectoryPrior] = OrderedDict()
        self._base_tracks: OrderedDict[tuple[float, int], PriorTrack] = OrderedDict()
        self._default_duration = self.config.duration
        self._default_via_points = self.config.via_points
        duration = self._duration(None)
        self.n_steps = max(1, int(round(duration * self.control_hz)))
        self.prior = self._base_prior(duration)
        if self._default_via_points is not None:
            parse_via_points(self._default_via_points, self.prior.duration)

    def _init_observation(self) -> None:
        """The base observation's bounds (robot, clock, then the task's entries) and the
        observation space the task makes of them."""
        lim = self.robot.limits
        vel = np.maximum(lim.velocity, 1.0)
        pos = np.full(3, POSITION_BOUND)
        task_low, task_high = self.task.observation_bounds()
        low = np.concatenate([lim.lower, -vel, -pos, [0.0], task_low])
        high = np.concatenate([lim.upper, vel, pos, [1.0], task_high])
        self.observation_low = low.astype(np.float32)
        self.observation_high = high.astype(np.float32)
        base = spaces.Box(self.observation_low, self.observation_high, dtype=np.float32)
        self.observation_space = self.task.observation_space(base)

    def _set_control_hz(self, control_hz: float) -> None:
        self.control_hz, self.n_substeps = substeps(self.physics_hz, control_hz)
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
        return bounded(duration, "duration", 0.0, MAX_DURATION, open_low=True)

    def _custom_prior(self, demonstrations, duration: float) -> TrajectoryPrior:
        last = self._last_custom
        if last is not None and last[0] is demonstrations and last[1] == duration:
            return last[2]
        prior = self.task.prior(duration, demonstrations)
        self._last_custom = (demonstrations, duration, prior)
        return prior

    def _base_prior(self, duration: float) -> TrajectoryPrior:
        return _lru_get(self._base_priors, duration, lambda: self.task.prior(duration))

    # ------------------------------------------------------- episode state
    @property
    def track(self) -> PriorTrack | None:
        """The episode's prior on its steps (``None`` before the first reset)."""
        return None if self.episode is None else self.episode.track

    @property
    def via_points(self) -> tuple:
        """The episode's via-points, on the surface."""
        return () if self.episode is None else self.episode.via_points

    @property
    def via_errors(self) -> list[float]:
        """Distance (m) to each via-point at its step, NaN before it."""
        return [] if self.episode is None else self.episode.via_errors

    @property
    def goal_conditioned(self) -> bool:
        """Whether observations are goal dicts (the task's)."""
        return self.task.goal_conditioned

    # ----------------------------------------------------------------- reset
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict]:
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
        and the task's own (:attr:`~spil.envs.core.task.SurfaceTask.reset_options`, e.g.
        the varied tasks' ``scene_offset``).
        """
        super().reset(seed=seed)
        self._check_open()
        self._record_reset(seed, options)
        options, task_options = self._split_options(options)
        self._start_episode(options)
        self.sim.restore_state("initial")
        replay = self.task.reset_scene(self.sim, self.np_random, task_options)
        if replay:  # copies replay the reset with what was drawn (np_random is restored)
            self._events[0] = ("reset", seed, {**options, **replay})
        self._place_arm()
        return self._first_observation()

    def _split_options(self, options: dict[str, Any] | None) -> tuple[dict, dict]:
        """The env's reset options and the task's (checked by the task), by name."""
        if options is not None and not isinstance(options, Mapping):
            raise TypeError(f"options must be a dict or None, got {type(options).__name__}")
        options = dict(options or {})
        known = RESET_OPTIONS + self.task.reset_options
        unknown = set(options) - set(known)
        if unknown:
            raise ValueError(
                f"unknown reset options {sorted(unknown)}; expected some of {list(known)}"
            )
        own = {k: options.pop(k) for k in self.task.reset_options if k in options}
        return options, self.task.episode_options(own)

    def _start_episode(self, options: dict[str, Any]) -> None:
        """Rate, duration, prior (adapted to the via-points, projected on the surface),
        its track and the :class:`~spil.envs.core.task.Episode`."""
        self._set_control_hz(options.get("control_hz", self._default_control_hz))
        duration = self._duration(options.get("duration"))
        demos = options.get("demonstrations")
        if demos is None:
            prior = self._base_prior(duration)
        else:
            prior = self._custom_prior(demos, duration)
        vps = parse_via_points(options.get("via_points", self._default_via_points), duration)
        # Via-points are projected onto the surface: the tool can only pass there.
        project = self.task.project
        vps = tuple(ViaPoint(v.input, project(via_position(v)), v.velocity) for v in vps)
        if vps:
            prior = prior.with_via_points(vps)
        self.prior = prior
        self.n_steps = n = max(1, int(round(duration * self.control_hz)))
        if vps:
            track = prior.track(n)
        else:  # the un-adapted prior's track depends on (duration, steps) only
            track = _lru_get(self._base_tracks, (duration, n), lambda: prior.track(n))
        steps = [int(round(v.time * self.control_hz)) for v in vps]
        self.episode = Episode(track, vps, steps, self.config.reward_weights)
        self.prior_observations = self.task.observation_entries(self.episode)
        self._outcome = None

    def _place_arm(self) -> None:
        """The tool on the task's start point (IK), the controllers and pushes reset."""
        ep = self.episode
        assert ep is not None
        if self.markers is not None:
            plan = self.task.plan_points(ep.track.means)
            self.markers.show_plan(plan, [via_position(v) for v in ep.via_points])
            self.markers.reset_trace()
        start = self.task.start_point(ep.track.means[0])
        self.robot.inverse_kinematics(start, self.task.target_orientation(start))
        q, _ = self.robot.joint_state()
        x, quat, _ = self.robot.tool_kinematics()
        self.action_map.reset(q, quat)
        self.robot.guard.reset()
        self._external = []
        self._guard_saturated = False
        self.k = 0
        self._x = x
        for i, step_i in enumerate(ep.via_steps):
            if step_i == 0:  # a via-point at t = 0 is met (or not) by the initial placement
                ep.via_errors[i] = float(np.linalg.norm(x - via_position(ep.via_points[i])))

    def _first_observation(self) -> tuple[Any, dict]:
        """The start, measured in numpy whatever the backend (once an episode)."""
        ep = self.episode
        assert ep is not None
        f = PYTHON.outcome(self)(0)
        score = self.task.score(ep, 0, f, (), rewarded=False)
        return self.task.observe(ep, 0, f), self._info(0, f, score)

    # ------------------------------------------------------------------ step
    def step(self, action: ArrayLike) -> tuple[Any, float, bool, bool, dict]:
        ep, k = self.episode, self.k
        if self._closed or ep is None or k >= self.n_steps:
            raise self._not_steppable()
        a = validate_action(action, self.action_map.space)
        self._record("step", a)  # for copies
        seg, a = self._segment(ep, k, a)
        self.action_map.run(a, seg, self.n_substeps, self._tick)
        self.k = k = k + 1
        f = self._measure(k)
        via = ep.record_via_points(k, f.x) if ep.via_steps else ()
        score = self.task.score(ep, k, f, via)
        obs = self.task.observe(ep, k, f)
        return obs, score.reward, False, k >= self.n_steps, self._info(k, f, score)

    def _segment(self, ep: Episode, k: int, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The segment step ``k`` runs on and the action to run: the prior's segment and
        ``a`` (after a task acting on the scene, e.g. moving its surface); with the prior
        switched off, the line the action itself commands from the tool point."""
        if self._before_step is not None:
            self._before_step(self, k)
        if self.prior_on:
            return ep.track.segments[k], a
        return self.action_map.prior_off(a, self._x, self.n_substeps / self.physics_hz)

    def _measure(self, k: int) -> StepFigures:
        """The step's end measured by the backend's outcome (bound at the episode's first
        step); the tool point kept, the ink laid."""
        f = (self._outcome or self._bind_outcome())(k)
        self._x = x = f.x
        if self.markers is not None:
            self.markers.trace(x, abs(f.surface_distance) <= INK_DISTANCE)
        return f

    def _bind_outcome(self) -> Callable[[int], StepFigures]:
        self._outcome = outcome = self.backend.outcome(self)
        return outcome

    def _info(self, k: int, f: StepFigures, score: Score) -> dict:
        """The step's info (module docstring): the env's figures, then the task's."""
        ep = self.episode
        assert ep is not None
        info = {
            "phase": k / self.n_steps,
            "time": ep.track.time_floats[k],
            "tool_position": f.x.copy(),
            "prior_mean": ep.track.means[k].copy(),
            "tracking_error": f.tracking_error,
            "surface_distance": float(f.surface_distance),
            "joint_limit_margins": f.margins,
            "joint_limit_margin": f.margin,
            "joint_limit_guard_saturated": self._guard_saturated,
        }
        self._guard_saturated = False
        info.update(score.info)
        if ep.via_points:
            info["via_point_errors"] = np.array(ep.via_errors)
        info["is_success"] = score.success
        return info

    def _not_steppable(self) -> Exception:
        """The error of a step the env cannot take (closed, not reset, or truncated)."""
        if self._closed:
            return RuntimeError("the environment is closed")
        if self.episode is None:
            return RuntimeError("call reset() before step()")
        return RuntimeError("the episode is over (truncated); call reset()")

    def _tick(self) -> None:
        """One physics tick: pending external pushes, then the step; guard saturation noted."""
        if self._external:
            self._apply_external()
        self._step_physics()
        if self._guard_state[2]:  # JointLimitGuard.saturated
            self._guard_saturated = True

    # ---------------------------------------------------------- perturbation
    def apply_disturbance(
        self,
        *,
        force: ArrayLike | None = None,
        duration: float | None = None,
        velocity_change: ArrayLike | None = None,
        link: int | None = None,
        position: ArrayLike | None = None,
    ) -> None:
        """The one entry of external disturbances (:mod:`spil.envs.core.disturbances`):
        a force held for ``duration`` s, or a push (a velocity change of the tool point),
        from the next physics tick.

        Parameters
        ----------
        force : array_like, shape (3,), optional
            Finite force (N, world frame), norm at most
            :data:`~spil.envs.core.disturbances.MAX_FORCE` (150 N).
        duration : float
            How long the force lasts (s), in ``(0, MAX_DURATION]`` (a force only).
        velocity_change : array_like, shape (3,), optional
            A push: the tool point's velocity change (m/s, world frame), norm at most
            :data:`~spil.envs.core.disturbances.MAX_VELOCITY_CHANGE` (0.2 m/s), applied as
            the one-tick impulse ``Lambda dv / dt`` at the tool point.
        link : int, optional
            Link the force acts on, ``-1`` (base) to the last link; default the fourth
            movable link (the elbow). A force only.
        position : array_like, shape (3,), optional
            Finite world point the force is applied at (m), where its moment about the
            link's centre of mass now is at most
            :data:`~spil.envs.core.disturbances.MAX_MOMENT` (2 N m); default the link's
            centre of mass at each tick. Each force keeps
            its own point, so forces with and without one can overlap. A force only.

        Raises
        ------
        ValueError
            Not exactly one of ``force`` and ``velocity_change``, a value beyond its
            maximum (alone or summed with the pending ones of its kind), a non-finite
            value, a bad ``duration`` or ``link``.

        Notes
        -----
        Within the maxima the joint limits hold (the guard of :mod:`spil.envs.core.limits`;
        measured by ``scripts/benchmark_disturbances.py``); ``info["joint_limit_margin"]``
        reports the margin. Disturbances are part of the episode's record: copies and
        pickles replay them.
        """
        self._check_open()
        if (force is None) == (velocity_change is None):
            raise ValueError("give exactly one of force (N) and velocity_change (m/s)")
        if velocity_change is not None:
            if duration is not None or link is not None or position is not None:
                raise ValueError(
                    "velocity_change is a push on the tool point: duration, link and "
                    "position are not taken"
                )
            dv = check_velocity_change(velocity_change)
            check_budget(self._external, dv, "velocity_change", push=True)
            self._disturb(push_disturbance(dv, self.robot))
            return
        if duration is None:
            raise ValueError("a force needs a duration (s)")
        assert force is not None  # exactly one of the two was given
        self._disturb(self._force_disturbance(force, duration, link, position))

    def apply_external_force(
        self,
        force: ArrayLike,
        duration: float,
        link: int | None = None,
        position: ArrayLike | None = None,
    ) -> None:
        """Push the arm with ``force`` (N, world, norm at most 150 N) for ``duration`` s:
        :meth:`apply_disturbance` with a force (its parameters)."""
        self.apply_disturbance(force=force, duration=duration, link=link, position=position)

    def _force_disturbance(
        self, force: ArrayLike, duration: float, link: int | None, position: ArrayLike | None
    ) -> Disturbance:
        f = check_force(force)
        check_budget(self._external, f, "force", push=False)
        duration = bounded(duration, "duration", 0.0, MAX_DURATION, open_low=True)
        ticks = max(1, int(round(duration * self.physics_hz)))
        links = self.robot.link_indices
        if link is None:
            link = self.robot.joint_indices[3]
        elif isinstance(link, bool) or not isinstance(link, (int, np.integer)):
            raise TypeError(f"link must be an int in [{links[0]}, {links[-1]}], got {link!r}")
        elif link not in links:
            raise ValueError(f"link must be an int in [{links[0]}, {links[-1]}], got {link}")
        pos = None
        if position is not None:
            c, body = self.sim.bullet, self.robot.body
            com = (
                c.getBasePositionAndOrientation(body)[0]
                if link == -1
                else c.getLinkState(body, int(link))[0]
            )
            pos = check_point(position, f, np.array(com))
        return Disturbance(int(link), f, ticks, pos)

    @property
    def pending_disturbances(self) -> tuple[Disturbance, ...]:
        """The disturbances still to act (forces with their ticks left, pushes)."""
        return tuple(self._external)

    def _disturb(self, disturbance: Disturbance, *, record: bool = True) -> None:
        """Queue a checked disturbance; ``record=False`` for one a task schedules (it is
        scheduled again when the episode is replayed)."""
        if record:
            self._record("disturbance", disturbance)
        self._external.append(disturbance)

    def _replay(self, event: tuple) -> None:
        if event[0] == "disturbance":
            self._disturb(event[1])
        else:
            super()._replay(event)

    def _apply_external(self) -> None:
        if not self._external:
            return
        kept = []
        for d in self._external:
            if d.velocity_change is not None:  # a push: its impulse at this tick's state
                x, _, jac = self.robot.tool_kinematics()
                q, _ = self.robot.joint_state()
                m = self.robot.mass_matrix(q)
                f = impulse_force(jac[:3], m, d.velocity_change, self.sim.timestep)
                self.sim.apply_force(self.robot.name, d.link, f, x.tolist())
                continue
            assert d.force is not None  # a force (a push has its velocity change)
            self.sim.apply_force(self.robot.name, d.link, d.force, d.position)
            if d.ticks > 1:
                kept.append(d._replace(ticks=d.ticks - 1))
        self._external = kept

    # ------------------------------------------------------- task hooks, references
    def surface_moved(self) -> None:
        """Read the task's surface geometry again (a task that moves its surface during an
        episode calls it after each move): the ticks and the step's measurement are bound
        again at the next step."""
        self.action_map.reset_geometry()
        self._outcome = None

    def reference_action(self, name: str, observation: Any) -> np.ndarray:
        """The task's no-learning reference ``name`` (``"constant"`` or ``"oracle"``) at
        this step (:mod:`spil.envs.families`), for a task that defines them."""
        ref = getattr(self.task, "reference_action", None)
        if ref is None:
            raise TypeError(f"the task {type(self.task).__name__} computes no {name!r} reference")
        return np.asarray(ref(self, name, observation))

    # --------------------------------------------------------------- render
    def render(self) -> np.ndarray | None:
        if self.render_mode == "rgb_array":
            self._check_open()
            return self.sim.render()
        return None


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
