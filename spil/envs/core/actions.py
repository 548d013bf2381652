"""Action types: how a ``Box(-1, 1)`` action modifies what the prior asks of the arm.

Each action type is one class that owns its control loop (:meth:`ActionType.run`): given
the action and the prior's segment of this step, it computes torques at every physics
tick and hands them to the robot's lowest layer (:meth:`spil.envs.core.robot.ArmRobot.command`,
where the joint-limit guard of :mod:`spil.envs.core.limits` acts), then lets the env
advance the world by one tick. With numba (:mod:`spil.envs.core.fast`) the controller and
the guard of a tick run as one compiled call instead, with the same results.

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
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike

from spil.envs.core import fast, geometry
from spil.envs.core.control import (
    JointServoController,
    PassiveDSController,
    PassiveDSGains,
    rotation_error,
)
from spil.envs.core.readings import work_size

if TYPE_CHECKING:
    from spil.envs.core.robot import ArmRobot
    from spil.envs.core.task import SurfaceTask

ACTION_TYPES = ("cartesian_residual", "joint_tanh")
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

    Parameters
    ----------
    robot : ArmRobot
    task : SurfaceTask
    push_speed : float
        Desired speed into the surface (m/s) that keeps the tool in contact.
    """

    name: str
    space: spaces.Box

    def __init__(self, robot: ArmRobot, task: SurfaceTask, push_speed: float) -> None:
        self.robot = robot
        self.task = task
        self.push_speed = float(push_speed)
        self._geometry: np.ndarray | None = None
        self._consts = np.zeros(0)  # set by reset_geometry, once the subclass is set up
        self._work = np.empty(work_size(robot.n_joints))  # the compiled ticks' scratch

    def reset(self, q: np.ndarray, orientation: np.ndarray) -> None:
        """Start an episode at configuration ``q`` with tool orientation ``orientation``."""
        self.reset_geometry()

    @abstractmethod
    def run(self, a: np.ndarray, seg: np.ndarray, n_ticks: int, tick: Callable[[], None]) -> None:
        """Control ``n_ticks`` physics ticks for action ``a`` (validated, clipped).

        ``seg`` (12,) is the prior over the step, ``[mu_0, mu_1, v_0, v_1]``: its means and
        velocities at the step's two ends (a row of
        :attr:`spil.envs.core.priors.PriorTrack.segments`). Each tick computes torques,
        sends them with ``robot.command`` and calls ``tick()`` (external pushes, then one
        physics step).
        """

    def reset_geometry(self) -> None:
        """Read the task's :meth:`~spil.envs.core.task.SurfaceTask.compiled_geometry` (at
        every reset: a varied surface moves between episodes) into the compiled ticks'
        constants."""
        self._geometry = geom = self.task.compiled_geometry()
        block = geom if geom is not None else np.zeros(geometry.SIZE)
        self._consts = np.concatenate(
            (self._scalars(), self.robot.tool_offset, block, self._tail())
        )

    def _scalars(self) -> tuple[float, float]:
        """The two scalars the compiled ticks' constants start with (see :meth:`_constants`;
        an action type whose ticks read none keeps these zeros)."""
        return 0.0, 0.0

    def _tail(self) -> np.ndarray:
        """What the compiled ticks' constants end with (nothing by default)."""
        return np.zeros(0)

    def _constants(self) -> np.ndarray:
        """The compiled ticks' constants: ``[2 scalars (:meth:`_scalars`), tool offset (3),
        surface geometry (:data:`spil.envs.core.geometry.SIZE`), tail (:meth:`_tail`)]``.

        For a task without a compiled geometry the geometry block is, at every tick, a plane
        carrying :meth:`~spil.envs.core.task.SurfaceTask.contact_geometry` at the tool point
        of :attr:`robot.reading <spil.envs.core.robot.ArmRobot.reading>` (its normal and
        target orientation are all a tick reads)."""
        consts = self._consts
        if self._geometry is None:
            normal, target = self.task.contact_geometry(self.robot.reading_tool_point().tolist())
            consts[_GEOMETRY : _GEOMETRY + geometry.SIZE] = geometry.plane(
                normal, np.zeros(3), target
            )
        return consts

    def _reading(self) -> tuple[np.ndarray, ...]:
        """Copies of the reading's ``q, q_dot, x, quaternion, J, M, b`` (the numpy path's)."""
        robot = self.robot
        r, lay, n = robot.reading, robot.layout, robot.n_joints
        return (
            r[lay.q : lay.q + n].copy(),
            r[lay.dq : lay.dq + n].copy(),
            robot.reading_tool_point(),
            r[lay.quaternion : lay.quaternion + 4].copy(),
            r[lay.jacobian : lay.mass].reshape(6, n).copy(),
            r[lay.mass : lay.bias].reshape(n, n).copy(),
            r[lay.bias : lay.bias + n].copy(),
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
        *,
        gains: PassiveDSGains,
        dt: float,
        max_speed: float = 0.05,
    ) -> None:
        super().__init__(robot, task, push_speed)
        if not (np.isfinite(max_speed) and max_speed > 0):
            raise ValueError(f"max_speed must be a positive finite number, got {max_speed!r}")
        self.max_speed = float(max_speed)
        self.space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self.controller = PassiveDSController(gains, robot.home, dt)
        self.reset_geometry()

    def _scalars(self) -> tuple[float, float]:
        return self.max_speed, self.push_speed

    def residual_velocity(self, a: np.ndarray) -> np.ndarray:
        return self.max_speed * a

    def reset(self, q: np.ndarray, orientation: np.ndarray) -> None:
        super().reset(q, orientation)
        self.controller.reset(orientation, posture=q)

    def run(self, a: np.ndarray, seg: np.ndarray, n_ticks: int, tick: Callable[[], None]) -> None:
        kernels = fast.kernels()
        if kernels is not None:
            return self._run_compiled(kernels, a, seg, n_ticks, tick)
        robot, task, ctrl = self.robot, self.task, self.controller
        extra = self.residual_velocity(a)
        mu0, mu1, v0, v1 = seg[0:3], seg[3:6], seg[6:9], seg[9:12]
        for j in range(n_ticks):
            w = (j + 1) / n_ticks
            mu = mu0 + w * (mu1 - mu0)
            v = v0 + w * (v1 - v0)
            q, dq = robot.joint_state()
            x, quat, jac = robot.tool_kinematics(q)
            desired = ctrl.desired_velocity(x, mu, v, extra - self.push_speed * task.normal(x))
            m, b = robot.mass_matrix(q), robot.bias_torques(q, dq)
            tau = ctrl.torques(q, dq, jac, m, b, desired, quat, task.target_orientation(x))
            robot.command(tau, q, dq, m, b)
            tick()

    def _run_compiled(self, kernels, a, seg: np.ndarray, n_ticks: int, tick) -> None:
        """:meth:`run` through :func:`spil.envs.core._tick_kernels.passive_ds_reading_tick`."""
        robot, ctrl = self.robot, self.controller
        guard = robot.guard
        kernel, read, send = kernels.passive_ds_reading_tick, robot.read_dynamics, robot.send
        cp, cs, gp, gs = ctrl.params, ctrl.state, guard.params, guard.state
        buf, torque, work, push = robot.reading, guard.torque, self._work, self.push_speed
        unreferenced = ctrl.reference_orientation is None  # no reset yet
        for j in range(n_ticks):
            read()
            if unreferenced:  # start the slerp reference at the tool's orientation
                lay = robot.layout
                ctrl.reference_orientation = buf[lay.quaternion : lay.quaternion + 4].copy()
                unreferenced = False
            w = (j + 1) / n_ticks
            consts = self._consts if self._geometry is not None else self._constants()
            code = kernel(buf, seg, a, w, consts, cp, cs, gp, gs, work)
            if code == 0:
                send(torque.tolist())
            else:  # not factorisable (NaN state): the numpy tick, as it always was
                q, dq, x, quat, jac, m, b = self._reading()
                mu = seg[0:3] + w * (seg[3:6] - seg[0:3])
                v = seg[6:9] + w * (seg[9:12] - seg[6:9])
                normal, target = self.task.contact_geometry(x.tolist())
                extra = self.residual_velocity(a) - push * normal
                desired = ctrl.desired_velocity(x, mu, v, extra)
                tau = ctrl.torques(q, dq, jac, m, b, desired, quat, target)
                robot.command(tau, q, dq, m, b)
            tick()


class JointTanhAction(ActionType):
    """Tanh-space joint-target offsets ``scale * a``, ``a in [-1, 1]^n`` (eqs. 11.1-11.2).

    Parameters
    ----------
    robot : ArmRobot
    task : SurfaceTask
    push_speed : float
    margin : float
        Fraction of the half range kept free at each limit (the band the targets live
        in; the servo's band clip keeps positions in it too, up to its lag).
    scale : float
        Tanh-space offset of a full action.
    """

    name = "joint_tanh"

    def __init__(
        self,
        robot: ArmRobot,
        task: SurfaceTask,
        push_speed: float,
        *,
        margin: float = 0.05,
        scale: float = 0.5,
    ) -> None:
        from spil.imitation.dmp.tanh_space import TanhJointMap

        super().__init__(robot, task, push_speed)
        limits = robot.limits
        self.map = TanhJointMap(limits.lower, limits.upper, margin=margin)
        self.scale = float(scale)
        self.space = spaces.Box(-1.0, 1.0, shape=(limits.lower.shape[0],), dtype=np.float32)
        self.servo = JointServoController(self.map.lower, self.map.upper)
        mp = self.map
        # [t_max, band lower (n), band upper (n), q_o (n), q_e (n)] for the compiled step
        self._map_params = np.concatenate(([mp.t_max], mp.lower, mp.upper, mp.q_o, mp.q_e))
        n = limits.lower.shape[0]
        self._q_target, self._dq_ff = np.zeros(n), np.zeros(n)
        self.reset_geometry()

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
        robot = self.robot
        kernels = fast.kernels()
        if kernels is not None:
            return self._run_compiled(kernels, a, seg, n_ticks, tick)
        q, dq = robot.joint_state()
        x, quat, jac = robot.tool_kinematics(q)
        q_ref, dq_ff = self.reference(q, x, quat, jac, seg[3:6], seg[9:12])
        q_target = self.targets(q_ref, a)
        for _ in range(n_ticks):
            q, dq = robot.joint_state()
            m, b = robot.mass_matrix(q), robot.bias_torques(q, dq)
            robot.command(self.servo.torques(q, dq, q_target, dq_ff, m, b), q, dq, m, b)
            tick()

    def _run_compiled(self, kernels, a, seg: np.ndarray, n_ticks: int, tick) -> None:
        """:meth:`run` through :func:`spil.envs.core._tick_kernels.servo_reference_tick`
        (the targets and the first tick) and
        :func:`~spil.envs.core._tick_kernels.servo_reading_tick` (the other ticks)."""
        robot = self.robot
        buf, guard, sp = robot.reading, robot.guard, self.servo.params
        gp, gs, torque, send = guard.params, guard.state, guard.torque, robot.send
        q_target, dq_ff = self._q_target, self._dq_ff
        # the state, Jacobian, mass matrix and bias of the step's start (the reference
        # step's and the first tick's: nothing moves between them)
        robot.read_dynamics()
        consts = self._consts if self._geometry is not None else self._constants()
        work = self._work
        code = kernels.servo_reference_tick(buf, seg, a, consts, q_target, dq_ff, sp, gp, gs, work)
        if code == -2:  # NaN state: the numpy step, which reports it as it always did
            qa, _, xa, quat, jac, _, _ = self._reading()
            q_ref, dq_ff = self.reference(qa, xa, quat, jac, seg[3:6], seg[9:12])
            q_target = self.targets(q_ref, a)
            code = kernels.servo_reading_tick(buf, q_target, dq_ff, sp, gp, gs, work)
        kernel = kernels.servo_reading_tick
        for j in range(n_ticks):
            if j:
                robot.read_mass_bias(*robot.read_joints())
                code = kernel(buf, q_target, dq_ff, sp, gp, gs, work)
            if code == 0:
                send(torque.tolist())
            else:  # singular M (NaN state): the numpy tick, as it always was
                qa, dqa, _, _, _, ma, ba = self._reading()
                tau = self.servo.torques(qa, dqa, q_target, dq_ff, ma, ba)
                robot.command(tau, qa, dqa, ma, ba)
            tick()


ACTION_CLASSES: dict[str, type[ActionType]] = {
    CartesianResidualAction.name: CartesianResidualAction,
    JointTanhAction.name: JointTanhAction,
}
