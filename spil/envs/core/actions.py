"""Action types: how a ``Box(-1, 1)`` action modifies what the prior asks of the arm.

Each action type is one class that owns its control loop (:meth:`ActionType.run`): given
the action and the prior's segment of this step, it reads the robot at every physics tick
(:mod:`spil.envs.core.readings`), lets the env's tick backend compute the torque
(:mod:`spil.envs.core.backend`: the controller, then the joint-limit guard of
:mod:`spil.envs.core.limits`), sends it and lets the env advance the world by one tick.
The loop is the same on both backends; only the tick function differs.

Adding an action type: a subclass of :class:`ActionType` (its ``name``, ``space``,
:meth:`~ActionType.from_config` and :meth:`~ActionType.run`), a row of
:data:`ACTION_CLASSES` (which makes its name a valid ``EnvConfig.action_type``), and its
tick function in both backends (:class:`spil.envs.core.backend.TickBackend`).

``"cartesian_residual"`` (:class:`CartesianResidualAction`, default)
    ``a (3,)`` is a residual tool velocity ``max_speed * a`` added to the desired
    velocity of the passive DS controller (eq. 9.2). Zero action: the prior alone.

``"joint_tanh"`` (:class:`JointTanhAction`)
    ``a (n,)`` moves the joint target in the tanh space of the CDMPs (eqs. 11.1-11.2):
    ``q_t = q_e tanh(arctanh((q_ref - q_o) / q_e) + scale * a) + q_o`` where ``q_ref``
    is the joint configuration that realises the prior's next point (one resolved-rate
    step from the current configuration). Whatever the action (even 1e6 before
    clipping), ``q_t`` lies strictly inside the URDF limits, inside a band of
    ``margin`` times the half range; the tanh map is
    :class:`spil.imitation.dmp.tanh_space.TanhJointMap`. Zero action: the prior alone.
    The joint positions themselves are kept inside the URDF limits by the guard
    (:mod:`spil.envs.core.limits`), for both action types.

The prior switched off (``prior=None``, :meth:`ActionType.prior_off`)
    The same action type, the same loop and the same guard, with the prior's segment of the
    step replaced by one the action alone makes from the tool point ``x_k`` at the step's
    start: the prior's velocity and its position feedback leave the command, so the
    residual becomes the full command. ``"cartesian_residual"``: the segment is the
    straight line ``x_k + u tau`` at the velocity ``u = max_speed * a`` (``tau`` the time
    since the step's start), tracked by the same passive DS law with no residual on top,
    ``xi_dot_d = u + h (x_k + u tau - xi) + v_push (-n)``: the tool moves at the commanded
    velocity and a zero action holds it where it is. (Holding the start pose instead would
    leave the action a bounded offset of at most ``max_speed / h`` (4 cm on the RL ids)
    around it, and re-anchoring at ``x_k`` keeps the command a function of the observed
    state.) ``"joint_tanh"``: the reference configuration is the one holding ``x_k`` (the
    same resolved-rate step, towards the tool point instead of the prior's next point, no
    velocity fed forward), offset in tanh space by the action exactly as before. In both
    the contact push and the tool-axis orientation stay: they are the task's contact, not
    the prior's path.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike

from spil.envs.core import geometry
from spil.envs.core.backend import PassiveDSTick, ServoTicks, TickBackend
from spil.envs.core.control import (
    JointServoController,
    PassiveDSController,
    PassiveDSGains,
    rotation_error,
)
from spil.envs.core.readings import work_size

if TYPE_CHECKING:
    from spil.envs.core.config import EnvConfig
    from spil.envs.core.robot import ArmRobot
    from spil.envs.core.task import SurfaceTask

_GEOMETRY = 5  # offset of the geometry block in the compiled ticks' constants


def validate_action(action: ArrayLike, space: spaces.Box) -> np.ndarray:
    """The action as float64 clipped to ``[-1, 1]``.

    Parameters
    ----------
    action : array_like
        Of exactly ``space.shape``; no reshaping is done (``(3, 1)`` or ``(1, 3)`` is not a
        ``(3,)`` action).
    space : gymnasium.spaces.Box

    Raises
    ------
    TypeError
        If ``action`` is not numeric.
    ValueError
        If its shape is not ``space.shape`` or it contains NaN or inf.
    """
    shape = space.shape
    if (
        type(action) is np.ndarray
        and action.dtype.kind == "f"
        and action.shape == shape
        and len(shape) == 1
    ):  # the usual case, in plain floats: the same values, a fraction of the ufunc calls
        values = action.tolist()
        if math.isfinite(sum(values)):  # a float sum is finite only if every entry is
            return np.array([-1.0 if v < -1.0 else 1.0 if v > 1.0 else v for v in values])
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"action must be a numeric array of shape {space.shape}: {exc}") from None
    if a.shape != space.shape:
        raise ValueError(f"action must have shape {space.shape}, got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"action contains NaN or inf: {a}")
    # np.clip's Python wrapper costs more than these two ufuncs (same values: a is finite)
    return np.minimum(np.maximum(a, -1.0), 1.0)


class ActionType(ABC):
    """An action type: its space and the control loop of one step.

    The loop (:meth:`run`) is the same code on both tick backends
    (:mod:`spil.envs.core.backend`): it reads the robot into its reading array, calls the
    backend's tick function for this action type (bound at the first step of each
    episode) and sends the torque that function left in the guard.

    Parameters
    ----------
    robot : ArmRobot
    task : SurfaceTask
    push_speed : float
        Desired speed into the surface (m/s) that keeps the tool in contact.
    backend : TickBackend
        The env's backend.
    """

    name: str
    space: spaces.Box

    @classmethod
    @abstractmethod
    def from_config(
        cls, robot: ArmRobot, task: SurfaceTask, config: EnvConfig, backend: TickBackend
    ) -> ActionType:
        """The action type of an env with options ``config``."""

    def __init__(
        self, robot: ArmRobot, task: SurfaceTask, push_speed: float, backend: TickBackend
    ) -> None:
        self.robot = robot
        self.task = task
        self.push_speed = float(push_speed)
        self.backend = backend
        #: The task's compiled geometry of this episode (``None``: a surface the compiled
        #: ticks do not know, see :meth:`plane_at_tool`).
        self.geometry: np.ndarray | None = None
        #: The compiled ticks' constants (:meth:`_scalars`, tool offset, geometry,
        #: :meth:`_tail`), updated in place at every reset.
        self.constants = np.concatenate(
            (self._scalars(), robot.tool_offset, np.zeros(geometry.SIZE), self._tail())
        )
        self.work = np.empty(work_size(robot.n_joints))  # the compiled ticks' scratch
        self._torque = robot.guard.torque  # where a tick leaves the torque to send
        self._ticks: Any = None  # the backend's tick functions, bound per episode
        self._own_segment = np.zeros(12)  # the step's segment with the prior off

    def reset(self, q: np.ndarray, orientation: np.ndarray) -> None:
        """Start an episode at configuration ``q`` with tool orientation ``orientation``."""
        self.reset_geometry()

    @abstractmethod
    def run(self, a: np.ndarray, seg: np.ndarray, n_ticks: int, tick: Callable[[], None]) -> None:
        """Control ``n_ticks`` physics ticks for action ``a`` (validated, clipped).

        ``seg`` (12,) is the prior over the step, ``[mu_0, mu_1, v_0, v_1]``: its means and
        velocities at the step's two ends (a row of
        :attr:`spil.envs.core.priors.PriorTrack.segments`). Each tick reads the robot,
        computes the torque, sends it (the joint-limit guard acted on it) and calls
        ``tick()`` (external pushes, then one physics step).
        """

    def prior_off(
        self, a: np.ndarray, x: np.ndarray, step_time: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """The step's segment and action with the prior switched off (``prior=None``).

        Parameters
        ----------
        a : ndarray
            The validated action.
        x : ndarray (3,)
            The tool point at the step's start.
        step_time : float
            The step's duration (s).

        Returns
        -------
        segment : ndarray (12,)
            ``[x, x, 0, 0]``: the tool point held (overridden by an action type whose
            action is a velocity); a buffer of this action type, rewritten every step.
        action : ndarray
            What :meth:`run` gets: ``a``.
        """
        seg = self._own_segment
        seg[0:3] = x
        seg[3:6] = x
        return seg, a

    def reset_geometry(self) -> None:
        """Read the task's :meth:`~spil.envs.core.task.SurfaceTask.compiled_geometry` (at
        every reset: a varied surface moves between episodes) into :attr:`constants`; the
        tick functions are bound again at the next step."""
        self.geometry = geom = self.task.compiled_geometry()
        if geom is not None:
            self.constants[_GEOMETRY : _GEOMETRY + geometry.SIZE] = geom
        self._ticks = None

    def _scalars(self) -> tuple[float, float]:
        """The two scalars the compiled ticks' constants start with (an action type whose
        ticks read none keeps these zeros)."""
        return 0.0, 0.0

    def _tail(self) -> np.ndarray:
        """What the compiled ticks' constants end with (nothing by default)."""
        return np.zeros(0)

    def plane_at_tool(self) -> None:
        """For a task without a compiled geometry: the geometry block of :attr:`constants`
        becomes a plane carrying :meth:`~spil.envs.core.task.SurfaceTask.contact_geometry`
        at the tool point of the reading (its normal and target orientation are all a tick
        reads); the compiled ticks call it at every tick."""
        normal, target = self.task.contact_geometry(self.robot.tool_point().tolist())
        self.constants[_GEOMETRY : _GEOMETRY + geometry.SIZE] = geometry.plane(
            normal, np.zeros(3), target
        )


class CartesianResidualAction(ActionType):
    """Residual tool velocity ``max_speed * a`` (m/s), ``a in [-1, 1]^3`` (eqs. 9.1-9.2).

    ``xi_dot_d = v_prior + h (mu - xi) + v_push (-n) + max_speed * a``, the prior's mean and
    velocity interpolated at every tick; the passive DS controller turns it into torques.
    """

    name = "cartesian_residual"

    def __init__(
        self,
        robot: ArmRobot,
        task: SurfaceTask,
        push_speed: float,
        backend: TickBackend,
        *,
        gains: PassiveDSGains,
        dt: float,
        max_speed: float = 0.05,
    ) -> None:
        if not (np.isfinite(max_speed) and max_speed > 0):
            raise ValueError(f"max_speed must be a positive finite number, got {max_speed!r}")
        self.max_speed = float(max_speed)
        self.push_speed = float(push_speed)
        super().__init__(robot, task, push_speed, backend)
        self.space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self.controller = PassiveDSController(gains, robot.home, dt)
        self._no_residual = np.zeros(3)
        self.reset_geometry()

    @classmethod
    def from_config(
        cls, robot: ArmRobot, task: SurfaceTask, config: EnvConfig, backend: TickBackend
    ) -> CartesianResidualAction:
        return cls(
            robot,
            task,
            config.push_speed,
            backend,
            gains=config.gains,
            dt=1.0 / config.physics_hz,
            max_speed=config.max_residual_speed,
        )

    def _scalars(self) -> tuple[float, float]:
        return self.max_speed, self.push_speed

    def residual_velocity(self, a: np.ndarray) -> np.ndarray:
        return self.max_speed * a

    def prior_off(
        self, a: np.ndarray, x: np.ndarray, step_time: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """The line ``[x, x + u T, u, u]`` at ``u = max_speed * a`` over the step's ``T``,
        and a zero residual: the action's velocity is the whole command (module
        docstring)."""
        seg, u = self._own_segment, self.max_speed * a
        seg[0:3] = x
        seg[3:6] = x + u * step_time
        seg[6:9] = u
        seg[9:12] = u
        return seg, self._no_residual

    def reset(self, q: np.ndarray, orientation: np.ndarray) -> None:
        super().reset(q, orientation)
        self.controller.reset(orientation, posture=q)

    def run(self, a: np.ndarray, seg: np.ndarray, n_ticks: int, tick: Callable[[], None]) -> None:
        law = self._ticks or self._bind()
        read, send, torque = self.robot.read_dynamics, self.robot.send, self._torque
        for j in range(n_ticks):
            read()
            law(seg, a, (j + 1) / n_ticks)
            send(torque.tolist())
            tick()

    def _bind(self) -> PassiveDSTick:
        """The backend's tick function; an episode run before any reset starts the slerp
        reference at the tool's orientation."""
        if self.controller.reference_orientation is None:
            self.robot.read_pose()
            self.controller.reference_orientation = self.robot.reading.quaternion.copy()
        self._ticks = law = self.backend.passive_ds(self)
        return law


class JointTanhAction(ActionType):
    """Tanh-space joint-target offsets ``scale * a``, ``a in [-1, 1]^n`` (eqs. 11.1-11.2).

    Parameters
    ----------
    robot : ArmRobot
    task : SurfaceTask
    push_speed : float
    backend : TickBackend
    margin : float
        Fraction of the half range kept free at each limit (the band the targets live
        in; the servo's band clip keeps positions in it too, up to its lag).
    scale : float
        Tanh-space offset of a full action.

    Attributes
    ----------
    q_target, dq_ff : ndarray (n,)
        The step's joint targets and the velocity fed forward (written by the first tick).
    """

    name = "joint_tanh"

    def __init__(
        self,
        robot: ArmRobot,
        task: SurfaceTask,
        push_speed: float,
        backend: TickBackend,
        *,
        margin: float = 0.05,
        scale: float = 0.5,
    ) -> None:
        from spil.imitation.dmp.tanh_space import TanhJointMap

        limits = robot.limits
        self.map = mp = TanhJointMap(limits.lower, limits.upper, margin=margin)
        self.scale = float(scale)
        self.push_speed = float(push_speed)
        # [t_max, band lower (n), band upper (n), q_o (n), q_e (n)] for the compiled step
        self._map_params = np.concatenate(([mp.t_max], mp.lower, mp.upper, mp.q_o, mp.q_e))
        super().__init__(robot, task, push_speed, backend)
        n = limits.lower.shape[0]
        self.space = spaces.Box(-1.0, 1.0, shape=(n,), dtype=np.float32)
        self.servo = JointServoController(mp.lower, mp.upper)
        self.q_target, self.dq_ff = np.zeros(n), np.zeros(n)
        self.reset_geometry()

    @classmethod
    def from_config(
        cls, robot: ArmRobot, task: SurfaceTask, config: EnvConfig, backend: TickBackend
    ) -> JointTanhAction:
        return cls(robot, task, config.push_speed, backend)

    def _scalars(self) -> tuple[float, float]:
        return self.push_speed, self.scale

    def _tail(self) -> np.ndarray:
        return self._map_params

    def targets(self, q_ref: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Joint targets ``(n,)`` strictly inside the limits for any ``q_ref`` and action."""
        return self.map.to_joint(self.map.to_tanh(q_ref) + self.scale * a)

    def reference(self, q, x, quat, jac, mu, v) -> tuple[np.ndarray, np.ndarray]:
        """One damped resolved-rate step towards the prior's next point, and its velocity."""
        normal = self.task.normal(x)
        target_quat = self.task.target_orientation(x)
        # Aim slightly below the surface (push_speed * 0.1 s) so that contact is kept.
        err = np.concatenate(
            [mu - x - 0.1 * self.push_speed * normal, rotation_error(target_quat, quat)]
        )
        jjt = jac @ jac.T
        jjt[np.diag_indices_from(jjt)] += 1e-4
        dq = jac.T @ np.linalg.solve(jjt, err)
        dq_ff = jac.T @ np.linalg.solve(jjt, np.concatenate([v, np.zeros(3)]))
        return q + dq, dq_ff

    def run(self, a: np.ndarray, seg: np.ndarray, n_ticks: int, tick: Callable[[], None]) -> None:
        first, law = self._ticks or self._bind()
        robot = self.robot
        send, torque = robot.send, self._torque
        # the first tick reads everything: the targets need the pose and the Jacobian
        robot.read_dynamics()
        first(seg, a)
        send(torque.tolist())
        tick()
        read_joints, read_mass_bias = robot.read_joints, robot.read_mass_bias
        for _ in range(n_ticks - 1):
            read_mass_bias(*read_joints())
            law()
            send(torque.tolist())
            tick()

    def _bind(self) -> ServoTicks:
        self._ticks = ticks = self.backend.servo(self)
        return ticks


#: The action types by name (``EnvConfig.action_type``).
ACTION_CLASSES: dict[str, type[ActionType]] = {
    CartesianResidualAction.name: CartesianResidualAction,
    JointTanhAction.name: JointTanhAction,
}
ACTION_TYPES = tuple(ACTION_CLASSES)
