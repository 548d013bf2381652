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

from spil.envs.core import fast
from spil.envs.core.control import (
    JointServoController,
    PassiveDSController,
    PassiveDSGains,
    rotation_error,
)

if TYPE_CHECKING:
    from spil.envs.core.robot import ArmRobot
    from spil.envs.core.task import SurfaceTask

ACTION_TYPES = ("cartesian_residual", "joint_tanh")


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
    if (
        type(action) is np.ndarray
        and action.dtype.kind == "f"
        and action.shape == space.shape
        and len(space.shape) == 1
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


class Segment:
    """The prior over one control step: means and velocities at its two ends, each (3,)."""

    __slots__ = ("mu0", "mu1", "v0", "v1")

    def __init__(self, mu0, mu1, v0, v1) -> None:
        self.mu0, self.mu1, self.v0, self.v1 = mu0, mu1, v0, v1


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

    def reset(self, q: np.ndarray, orientation: np.ndarray) -> None:  # noqa: B027
        """Start an episode at configuration ``q`` with tool orientation ``orientation``."""

    @abstractmethod
    def run(self, a: np.ndarray, seg: Segment, n_ticks: int, tick: Callable[[], None]) -> None:
        """Control ``n_ticks`` physics ticks for action ``a`` (validated, clipped).

        Each tick computes torques, sends them with ``robot.command`` and calls ``tick()``
        (external pushes, then one physics step).
        """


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

    def residual_velocity(self, a: np.ndarray) -> np.ndarray:
        return self.max_speed * a

    def reset(self, q: np.ndarray, orientation: np.ndarray) -> None:
        self.controller.reset(orientation, posture=q)

    def run(self, a: np.ndarray, seg: Segment, n_ticks: int, tick: Callable[[], None]) -> None:
        kernels = fast.kernels()
        if kernels is not None:
            return self._run_compiled(kernels, a, seg, n_ticks, tick)
        robot, task, ctrl = self.robot, self.task, self.controller
        extra = self.residual_velocity(a)
        for j in range(n_ticks):
            w = (j + 1) / n_ticks
            mu = seg.mu0 + w * (seg.mu1 - seg.mu0)
            v = seg.v0 + w * (seg.v1 - seg.v0)
            q, dq = robot.joint_state()
            x, quat, jac = robot.tool_kinematics(q)
            desired = ctrl.desired_velocity(x, mu, v, extra - self.push_speed * task.normal(x))
            m, b = robot.mass_matrix(q), robot.bias_torques(q, dq)
            tau = ctrl.torques(q, dq, jac, m, b, desired, quat, task.target_orientation(x))
            robot.command(tau, q, dq, m, b)
            tick()

    def _run_compiled(self, kernels, a, seg: Segment, n_ticks: int, tick) -> None:
        """:meth:`run` through :func:`spil.envs.core._tick_kernels.passive_ds_tick`."""
        robot, task, ctrl = self.robot, self.task, self.controller
        guard = robot.guard
        extra = self.residual_velocity(a)
        kernel = kernels.passive_ds_tick
        cp, cs, gp, gs = ctrl.params, ctrl.state, guard.params, guard.state
        mu0, mu1, v0, v1, push = seg.mu0, seg.mu1, seg.v0, seg.v1, self.push_speed
        raw_state, raw_dynamics, geometry = (
            robot.raw_state,
            robot.raw_dynamics,
            task.contact_geometry,
        )
        for j in range(n_ticks):
            q, dq = raw_state()
            x, quat, jac, m, b = raw_dynamics(q, dq)
            if ctrl.reference_orientation is None:
                ctrl.reference_orientation = quat
            # writable float64 arrays: one compiled specialisation for every task
            normal, target = geometry(x)
            w = (j + 1) / n_ticks
            code = kernel(
                q, dq, x, quat, jac, m, b, mu0, mu1, v0, v1, w, extra, push, normal, target,
                cp, cs, gp, gs
            )  # fmt: skip
            if code < 0:  # not factorisable (NaN state): the numpy tick, as it always was
                qa, dqa, ma, ba = np.array(q), np.array(dq), np.array(m), np.array(b)
                xa = np.array(x)
                mu = mu0 + w * (mu1 - mu0)
                v = v0 + w * (v1 - v0)
                desired = ctrl.desired_velocity(xa, mu, v, extra - push * normal)
                tau = ctrl.torques(qa, dqa, np.array(jac), ma, ba, desired, np.array(quat), target)
                robot.command(tau, qa, dqa, ma, ba)
            else:
                _send(robot, code, q, dq, m, b)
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

    def run(self, a: np.ndarray, seg: Segment, n_ticks: int, tick: Callable[[], None]) -> None:
        robot = self.robot
        kernels = fast.kernels()
        if kernels is not None:
            return self._run_compiled(kernels, a, seg, n_ticks, tick)
        q, dq = robot.joint_state()
        x, quat, jac = robot.tool_kinematics(q)
        q_ref, dq_ff = self.reference(q, x, quat, jac, seg.mu1, seg.v1)
        q_target = self.targets(q_ref, a)
        for _ in range(n_ticks):
            q, dq = robot.joint_state()
            m, b = robot.mass_matrix(q), robot.bias_torques(q, dq)
            robot.command(self.servo.torques(q, dq, q_target, dq_ff, m, b), q, dq, m, b)
            tick()

    def _run_compiled(self, kernels, a, seg: Segment, n_ticks: int, tick) -> None:
        """:meth:`run` through :func:`spil.envs.core._tick_kernels.servo_reference` and
        :func:`~spil.envs.core._tick_kernels.servo_tick`."""
        robot, task = self.robot, self.task
        state = robot.raw_state()  # also the first tick's: nothing moves before it
        q = state[0]
        x, quat, jac = robot.raw_kinematics(q)
        normal, target = task.contact_geometry(x)  # see CartesianResidualAction
        q_target, dq_ff = self._q_target, self._dq_ff
        if not kernels.servo_reference(
            q, x, quat, jac, seg.mu1, seg.v1, normal, target, self.push_speed, a,
            self.scale, self._map_params, q_target, dq_ff,
        ):  # fmt: skip
            # NaN state: the numpy step, which reports it as it always did
            qa, xa = np.array(q), np.array(x)
            q_ref, dq_ff = self.reference(qa, xa, np.array(quat), np.array(jac), seg.mu1, seg.v1)
            q_target = self.targets(q_ref, a)
        kernel, guard, sp = kernels.servo_tick, robot.guard, self.servo.params
        gp, gs = guard.params, guard.state
        for _ in range(n_ticks):
            q, dq = state if state is not None else robot.raw_state()
            state = None
            m, b = robot.raw_mass_bias(q, dq)
            code = kernel(q, dq, q_target, dq_ff, m, b, sp, gp, gs)
            if code < 0:  # singular M (NaN state): the numpy tick, as it always was
                qa, dqa, ma, ba = np.array(q), np.array(dq), np.array(m), np.array(b)
                tau = self.servo.torques(qa, dqa, q_target, dq_ff, ma, ba)
                robot.command(tau, qa, dqa, ma, ba)
            else:
                _send(robot, code, q, dq, m, b)
            tick()


def _send(robot: ArmRobot, code: int, q, dq, m, b) -> None:
    """Send the torque a compiled tick left in the guard's state (``code`` 0), or after
    the guard's numpy brake (``code`` 1: a joint near its limit)."""
    guard = robot.guard
    if code == 0:
        robot.send(guard.torque.tolist())
        return
    tau = guard.finish_braking(
        guard.torque.copy(),
        np.array(q),
        np.array(dq),
        np.array(m),
        np.array(b),
        guard.v_free.copy(),
    )
    robot.send(tau.tolist())


ACTION_CLASSES: dict[str, type[ActionType]] = {
    CartesianResidualAction.name: CartesianResidualAction,
    JointTanhAction.name: JointTanhAction,
}
