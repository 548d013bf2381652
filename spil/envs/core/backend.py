"""The tick backend of an environment: the one place that decides whether the control of
the physics ticks and the end of each step run compiled (numba) or in numpy.

Choosing (the one switch)
-------------------------
An env takes its backend once, when it is built, from ``EnvConfig.backend``
(:func:`select_backend`):

``"auto"`` (default)
    compiled when numba is installed (the ``fast`` extra) and the environment variable
    ``SPIL_DISABLE_NUMBA`` is unset or empty (:data:`spil._util.compiled.NUMBA_ALLOWED`),
    numpy otherwise. The iCub task's batched rollouts follow the same rule
    (:func:`resolve`).
``"compiled"``
    the numba kernels of :mod:`spil.envs.core._tick_kernels`, whatever the environment
    variable says (``ImportError`` without numba).
``"python"``
    the numpy classes (:class:`~spil.envs.core.control.PassiveDSController`,
    :class:`~spil.envs.core.control.JointServoController`,
    :class:`~spil.envs.core.limits.JointLimitGuard`).

numba is imported when an env first steps, not when it is built or reset (about 0.7 s,
plus loading the cached kernels; compiling them once per installation takes a few seconds
more). If numba is installed but fails to import, the compiled backend warns once and runs
the numpy ticks.

What the backends implement (:class:`TickBackend`), and only that
------------------------------------------------------------------
Each method binds the per-tick function of one component to that component's arrays; the
env and the action types bind them at the first step of every episode:

* :meth:`~TickBackend.passive_ds`: one tick of ``"cartesian_residual"`` (the passive DS
  controller, then the joint-limit guard), ``tick(seg, a, w)``;
* :meth:`~TickBackend.servo`: the ``"joint_tanh"`` step's joint targets with its first
  tick, ``first(seg, a)``, and its other ticks, ``tick()`` (the joint servo, then the
  guard);
* :meth:`~TickBackend.outcome`: what a step reports, from the reading of its end,
  ``outcome(k) -> StepFigures``.

A tick function reads the robot from :attr:`ArmRobot.reading
<spil.envs.core.robot.ArmRobot.reading>` (which the caller filled) and writes the torque to
send into the guard's :attr:`~spil.envs.core.limits.JointLimitGuard.torque`. Everything
else is shared code whatever the backend: which readings a tick takes, the loop over the
ticks, sending the torque, the task's reward, success and observation. The two backends
agree to rounding at every tick (about 1e-13 relative: the compiled solves and products are
written out, the numpy ones are LAPACK's and BLAS's; tested tick by tick along whole
episodes in ``tests/test_envs_backends.py``).

Extending
---------
A new task family needs nothing here: its surface reaches both backends through
:meth:`~spil.envs.core.task.SurfaceTask.compiled_geometry` (a plane or a sphere, computed
inside the compiled tick) or, for any other surface,
:meth:`~spil.envs.core.task.SurfaceTask.contact_geometry` (called in Python at every tick,
by both backends). A new action type is a class in :mod:`spil.envs.core.actions` and one
method in each backend here (the compiled one may return the numpy function until a kernel
is written).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from types import ModuleType
from typing import TYPE_CHECKING, NamedTuple, Protocol

import numpy as np

from spil._util.compiled import NUMBA_ALLOWED, load_compiled, numba_installed

if TYPE_CHECKING:
    from spil.envs.core.actions import CartesianResidualAction, JointTanhAction
    from spil.envs.core.env import RobotTaskEnv

BACKENDS = ("auto", "compiled", "python")
KERNELS = "spil.envs.core._tick_kernels"

PassiveDSTick = Callable[[np.ndarray, np.ndarray, float], None]
ServoTicks = tuple[Callable[[np.ndarray, np.ndarray], None], Callable[[], None]]


class StepFigures(NamedTuple):
    """What a step reports, measured at its end (:meth:`TickBackend.outcome`).

    Attributes
    ----------
    x : ndarray (3,)
        Tool point (m).
    surface_distance : float
        Signed distance of ``x`` to the task's surface (m).
    tracking_error : float
        Distance of ``x`` to the prior's mean at the step (m).
    log_likelihood : float
        ``log N(x | mu_k, Sigma_k)``.
    margins : ndarray (n,)
        Joint distances to the nearer URDF limit (rad).
    margin : float
        Their smallest.
    observation : ndarray
        The base observation (float32, clipped into its bounds), see
        :meth:`spil.envs.core.env.RobotTaskEnv.observation_layout`.
    """

    x: np.ndarray
    surface_distance: float
    tracking_error: float
    log_likelihood: float
    margins: np.ndarray
    margin: float
    observation: np.ndarray


class TickBackend(Protocol):
    """What differs between the compiled and the numpy control (module docstring)."""

    #: ``"compiled"`` or ``"python"``
    name: str

    def passive_ds(self, action: CartesianResidualAction) -> PassiveDSTick:
        """``tick(seg, a, w)``: the torque of one ``"cartesian_residual"`` tick at the
        fraction ``w`` of the step, for the segment ``seg`` and the action ``a``."""
        ...

    def servo(self, action: JointTanhAction) -> ServoTicks:
        """``(first(seg, a), tick())``: the ``"joint_tanh"`` step's targets and first
        tick's torque, and the torque of each further tick."""
        ...

    def outcome(self, env: RobotTaskEnv) -> Callable[[int], StepFigures]:
        """``outcome(k)``: reads the step's end and returns its figures, for step ``k``."""
        ...


def resolve(backend: str = "auto") -> str:
    """``"compiled"`` or ``"python"``: what ``backend`` (one of :data:`BACKENDS`) runs on
    this installation (``"auto"``: compiled when numba is installed and allowed)."""
    if not isinstance(backend, str) or backend not in BACKENDS:
        raise ValueError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
    if backend == "auto":
        return "compiled" if NUMBA_ALLOWED and numba_installed() else "python"
    if backend == "compiled" and not numba_installed():
        raise ImportError("the compiled backend needs numba (pip install spil-robotics[fast])")
    return backend


def select_backend(backend: str = "auto") -> TickBackend:
    """The tick backend of an env built with ``EnvConfig.backend = backend``."""
    return CompiledBackend() if resolve(backend) == "compiled" else PYTHON


def check_finite_state(q: np.ndarray, dq: np.ndarray) -> None:
    """Raise ``FloatingPointError`` if the simulated joint state is not finite."""
    if not (np.isfinite(q).all() and np.isfinite(dq).all()):
        raise FloatingPointError(
            f"the physics produced a non-finite joint state (q = {q}, q_dot = {dq}); call reset()"
        )


def clipped_observation(obs: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """``obs`` (float64) as float32 clipped into ``[low, high]``; ``FloatingPointError`` if
    an entry is not finite (clipping would pass NaN through)."""
    # a float sum is finite only if every entry is (the exact check when it is not:
    # finite entries may overflow it)
    if not math.isfinite(sum(obs.tolist())) and not np.isfinite(obs).all():
        raise FloatingPointError(f"observation is not finite: {obs}")
    # np.clip's Python wrapper costs more than the two ufuncs (equal on finite values)
    out = obs.astype(np.float32)
    np.maximum(out, low, out=out)
    return np.minimum(out, high, out=out)


class PythonBackend:
    """The numpy ticks: the classes of :mod:`spil.envs.core.control` and
    :mod:`spil.envs.core.limits`, on copies of the reading's blocks."""

    name = "python"

    def passive_ds(self, action: CartesianResidualAction) -> PassiveDSTick:
        robot, task, ctrl = action.robot, action.task, action.controller
        guard, torque, reading = robot.guard, robot.guard.torque, robot.reading
        speed, push = action.max_speed, action.push_speed

        def tick(seg: np.ndarray, a: np.ndarray, w: float) -> None:
            q, dq, _, quat, jac, m, b = reading.arrays()
            x = robot.tool_point()
            mu = seg[0:3] + w * (seg[3:6] - seg[0:3])
            v = seg[6:9] + w * (seg[9:12] - seg[6:9])
            desired = ctrl.desired_velocity(x, mu, v, speed * a - push * task.normal(x))
            tau = ctrl.torques(q, dq, jac, m, b, desired, quat, task.target_orientation(x))
            torque[:] = guard.torques(tau, q, dq, m, b)

        return tick

    def servo(self, action: JointTanhAction) -> ServoTicks:
        robot, servo = action.robot, action.servo
        guard, torque, reading = robot.guard, robot.guard.torque, robot.reading
        q_target, dq_ff = action.q_target, action.dq_ff

        def first(seg: np.ndarray, a: np.ndarray) -> None:
            q, _, _, quat, jac, _, _ = reading.arrays()
            q_ref, ff = action.reference(q, robot.tool_point(), quat, jac, seg[3:6], seg[9:12])
            q_target[:] = action.targets(q_ref, a)
            dq_ff[:] = ff
            tick()

        def tick() -> None:
            q, dq = reading.q.copy(), reading.dq.copy()
            m, b = reading.mass.copy(), reading.bias.copy()
            tau = servo.torques(q, dq, q_target, dq_ff, m, b)
            torque[:] = guard.torques(tau, q, dq, m, b)

        return first, tick

    def outcome(self, env: RobotTaskEnv) -> Callable[[int], StepFigures]:
        robot, task, track = env.robot, env.task, env.track
        reading, prior_obs, n_steps = robot.reading, env.prior_observations, env.n_steps
        low, high = env.observation_low, env.observation_high
        assert track is not None

        def outcome(k: int) -> StepFigures:
            robot.read_pose()
            q, dq = reading.q.copy(), reading.dq.copy()
            if not math.isfinite(sum(q.tolist()) + sum(dq.tolist())):
                check_finite_state(q, dq)  # a float sum: the exact check if it isn't
            x = robot.tool_point()
            # the distance to the mean in plain floats (np.linalg.norm's sqrt of the sum of
            # squares, to the rounding of its dot's summation order)
            x0, x1, x2 = x.tolist()
            m0, m1, m2 = track.mean_floats(k)
            r0, r1, r2 = x0 - m0, x1 - m1, x2 - m2
            margins = robot.limit_margins(q)
            values = margins.tolist()
            # min() of finite floats is margins.min(); NaN (or inf) takes numpy's reduction
            margin = min(values) if math.isfinite(sum(values)) else float(_min(margins))
            obs = np.concatenate((q, dq, x, (k / n_steps,), prior_obs[k]))
            return _figures(
                StepFigures,
                (
                    x,
                    task.signed_distance(x),
                    math.sqrt(r0 * r0 + r1 * r1 + r2 * r2),
                    track.log_likelihood(k, x),
                    margins,
                    margin,
                    clipped_observation(obs, low, high),
                ),
            )

        return outcome


PYTHON = PythonBackend()
_min = np.minimum.reduce
# StepFigures from a tuple in C (the generated __new__ is a Python call, ~5x the cost)
_figures = tuple.__new__


class CompiledBackend:
    """The numba kernels of :mod:`spil.envs.core._tick_kernels` (loaded at the first
    binding). A tick whose linear systems cannot be factorised (a NaN state) runs the numpy
    tick instead, which reports such a state as it always did."""

    name = "compiled"

    def __init__(self) -> None:
        self._loaded: list[ModuleType | None] = []  # the module (or None: numba failed)

    def kernels(self) -> ModuleType | None:
        """The kernel module, or ``None`` if numba failed to import (then numpy runs)."""
        if not self._loaded:
            self._loaded.append(load_compiled(KERNELS, "the numpy ticks"))
        return self._loaded[0]

    def passive_ds(self, action: CartesianResidualAction) -> PassiveDSTick:
        numpy_tick = PYTHON.passive_ds(action)
        kernels = self.kernels()
        if kernels is None:
            return numpy_tick
        kernel = kernels.passive_ds_reading_tick
        robot, ctrl = action.robot, action.controller
        buf, consts, work = robot.reading.array, action.constants, action.work
        cp, cs, gp, gs = ctrl.params, ctrl.state, robot.guard.params, robot.guard.state
        # a surface without a compiled geometry: its plane at the tool point, every tick
        plane = action.plane_at_tool if action.geometry is None else None

        def tick(seg: np.ndarray, a: np.ndarray, w: float) -> None:
            if plane is not None:
                plane()
            if kernel(buf, seg, a, w, consts, cp, cs, gp, gs, work):
                numpy_tick(seg, a, w)

        return tick

    def servo(self, action: JointTanhAction) -> ServoTicks:
        numpy_first, numpy_tick = PYTHON.servo(action)
        kernels = self.kernels()
        if kernels is None:
            return numpy_first, numpy_tick
        first_kernel, kernel = kernels.servo_reference_tick, kernels.servo_reading_tick
        robot = action.robot
        buf, consts, work = robot.reading.array, action.constants, action.work
        q_target, dq_ff = action.q_target, action.dq_ff
        sp, gp, gs = action.servo.params, robot.guard.params, robot.guard.state
        plane = action.plane_at_tool if action.geometry is None else None

        def first(seg: np.ndarray, a: np.ndarray) -> None:
            if plane is not None:
                plane()
            code = first_kernel(buf, seg, a, consts, q_target, dq_ff, sp, gp, gs, work)
            if code == -2:  # the reference step failed (NaN state): numpy's, as it always did
                numpy_first(seg, a)
            elif code:
                numpy_tick()

        def tick() -> None:
            if kernel(buf, q_target, dq_ff, sp, gp, gs, work):
                numpy_tick()

        return first, tick

    def outcome(self, env: RobotTaskEnv) -> Callable[[int], StepFigures]:
        kernels = self.kernels()
        geometry = env.task.compiled_geometry()
        if kernels is None or geometry is None:
            return PYTHON.outcome(env)  # the task's signed distance in Python
        kernel = kernels.step_outcome
        robot, track, n_steps = env.robot, env.track, env.n_steps
        assert track is not None
        # the episode's arguments (_tick_kernels.step_outcome)
        table = np.concatenate(
            (
                track.means,
                track.cholesky.reshape(-1, 9),
                track.log_norm[:, None],
                env.prior_observations,
            ),
            axis=1,
        )
        limits = robot.limits
        consts = np.concatenate(
            (
                robot.tool_offset,
                geometry,
                limits.lower,
                limits.upper,
                env.observation_low,
                env.observation_high,
            )
        )
        obs, out = (
            np.zeros(env.observation_low.shape[0], dtype=np.float32),
            np.zeros(7 + robot.n_joints),
        )
        buf = robot.reading.array
        numpy_outcome = PYTHON.outcome(env)

        def outcome(k: int) -> StepFigures:
            robot.read_pose()
            if kernel(k, k / n_steps, buf, table, consts, obs, out):
                return numpy_outcome(k)  # it raises the error of the non-finite entries
            _, _, _, d, tracking, log_likelihood, margin = out[:7].tolist()
            return _figures(
                StepFigures,
                (out[:3].copy(), d, tracking, log_likelihood, out[7:].copy(), margin, obs.copy()),
            )

        return outcome
