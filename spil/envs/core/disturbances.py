"""External disturbances of the arm: the one entry, its limits, and how each is applied.

Every external disturbance of a :class:`~spil.envs.core.env.RobotTaskEnv` goes through
:meth:`RobotTaskEnv.apply_disturbance <spil.envs.core.env.RobotTaskEnv.apply_disturbance>`
(``apply_external_force`` is that entry for a force): a task family that pushes the tool
(:mod:`spil.envs.kuka.families.disturbed`) and a user probing a policy use the same checks
and the same code. Two kinds, checked by :func:`check_force` and :func:`check_velocity_change`
where they enter:

force
    ``F`` (N, world frame) on a link (default the elbow) or at a world point, re-applied at
    every physics tick for ``duration`` s (pybullet clears external forces after each step).
    ``|F| <= MAX_FORCE`` (150 N) for the sum of the forces pending at once; a given point
    is such that the force's moment about the link's centre of mass is at most
    ``MAX_MOMENT`` (2 N m; larger moments spin the light wrist links faster than the guard
    can brake).
push
    A velocity change ``dv`` (m/s, world frame) of the tool point: an impulse applied as the
    one-tick force at the tool point ``F = Lambda(q) dv / dt`` with
    ``Lambda = (J M^-1 J^T)^-1`` the arm's operational-space inertia at the tool (``J`` the
    tool point's linear Jacobian, ``M`` the joint-space inertia, both at the tick the push
    acts). Over that tick the joint velocities change by ``dt M^-1 J^T F = M^-1 J^T Lambda dv``,
    which moves the (free) tool point by exactly ``J M^-1 J^T Lambda dv = dv``; contacts and
    the controller's torques act on top of it, as on a real push. ``|dv| <= MAX_VELOCITY_CHANGE``
    (0.2 m/s) for the sum of the pushes pending at once (they act at the next tick).

Why these maxima (the joint-limit guarantee)
--------------------------------------------
The joint-limit guard (:mod:`spil.envs.core.limits`) sees a disturbance only through the
state it leaves (its one-tick observer). It keeps the joints inside the URDF limits as long
as the torque it needs stays within the effort limits (300 N m per joint on the iiwa): a
force of ``F`` at the tool asks for ``|J^T F|`` of up to about 0.8 m ``|F|`` (the reach of
the tool from the shoulder), and an impulse ``dv`` has to be braked within the guard's
margin (0.03 rad) at the deceleration those limits allow. The maxima keep both inside with
room: under ``joint_tanh`` box-edge actions, 300 N with pushes of 1 m/s, overlapping
forces of 150 N each, forces at points 0.15-0.3 m from their link's origin, 150 N at the
tool point of the tool link (15 N m about its centre of mass) and pushes of 0.3 m/s all put
joints past their limits. ``scripts/benchmark_disturbances.py`` drives the KUKA ids
(10^5 steps each by default; the committed run's steps are in its JSON) with held
box-edge, random and huge actions under random disturbances at exactly the maxima (random
directions, links, points, durations and times) and finds no joint past its URDF limit
(``results/benchmark_disturbances.json``); the test suite runs a shorter version of it.
Beyond the maxima the guarantee is not claimed, so the entry refuses them (``ValueError``
naming the argument); non-finite values are refused too.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array

if TYPE_CHECKING:
    from spil.envs.core.robot import ArmRobot

MAX_FORCE = 150.0  # N, the largest external force (any link or point)
MAX_VELOCITY_CHANGE = 0.2  # m/s, the largest velocity change of the tool point by one push
MAX_MOMENT = 2.0  # N m, a force's moment about its link's centre of mass
_SLACK = 1e-9  # relative rounding allowance at the maxima


class Disturbance(NamedTuple):
    """A pending disturbance (:class:`~spil.envs.core.env.RobotTaskEnv` keeps a list).

    Attributes
    ----------
    link : int
        Link the force acts on (the tool link for a push).
    force : ndarray (3,)
        The force (N); for a push ``None`` until the tick it acts (computed there).
    ticks : int
        Physics ticks left.
    position : list of 3 floats or None
        World point of the force (``None``: the link's centre of mass; a push: the tool point).
    velocity_change : ndarray (3,) or None
        A push's velocity change (m/s); ``None`` for a force.
    """

    link: int
    force: np.ndarray | None
    ticks: int
    position: list[float] | None
    velocity_change: np.ndarray | None = None


def check_force(force: ArrayLike, name: str = "force") -> np.ndarray:
    """``force`` as a finite (3,) float array of norm at most :data:`MAX_FORCE` (N)."""
    return _bounded_vector(force, name, MAX_FORCE, "MAX_FORCE", "N")


def check_velocity_change(velocity_change: ArrayLike, name: str = "velocity_change") -> np.ndarray:
    """``velocity_change`` as a finite (3,) float array of norm at most
    :data:`MAX_VELOCITY_CHANGE` (m/s)."""
    return _bounded_vector(velocity_change, name, MAX_VELOCITY_CHANGE, "MAX_VELOCITY_CHANGE", "m/s")


def _bounded_vector(value: ArrayLike, name: str, limit: float, what: str, unit: str) -> np.ndarray:
    v = as_float_array(value, name, shape=(3,))
    norm = _norm(v)
    if norm > limit * (1.0 + _SLACK):
        raise ValueError(
            f"{name} must have a norm of at most {what} = {limit:g} {unit} (the joint-limit "
            f"guarantee's range, spil.envs.core.disturbances), got {norm:.6g} {unit}"
        )
    return v


def check_budget(pending: list[Disturbance], value: np.ndarray, name: str, *, push: bool) -> None:
    """Refuse ``value`` (a force or a push's velocity change) if the norms of the pending
    ones of its kind and its own sum beyond the maximum: the maxima bound what acts on the
    arm at one tick, not each call (ten 150-N forces at once are 1500 N)."""
    limit, unit = (MAX_VELOCITY_CHANGE, "m/s") if push else (MAX_FORCE, "N")
    same = [d.velocity_change if push else d.force for d in pending]
    total = sum(_norm(v) for v in same if v is not None)
    if total + _norm(value) > limit * (1.0 + _SLACK):
        raise ValueError(
            f"{name}: the pending ones already sum to {total:.6g} {unit}; with this one "
            f"({_norm(value):.6g} {unit}) they exceed the maximum of {limit:g} {unit} at one "
            "tick (spil.envs.core.disturbances)"
        )


def check_point(
    position: ArrayLike, force: np.ndarray, centre_of_mass: np.ndarray, name: str = "position"
) -> list[float]:
    """``position`` as 3 floats where ``force`` has a moment of at most :data:`MAX_MOMENT`
    (N m) about the pushed link's centre of mass: a larger moment spins the light wrist
    links faster than the guard can brake within the limits."""
    p = as_float_array(position, name, shape=(3,))
    r = p - centre_of_mass
    moment = _norm(np.cross(r / max(_norm(r), 1.0), force)) * max(_norm(r), 1.0)
    if moment > MAX_MOMENT * (1.0 + _SLACK):
        raise ValueError(
            f"{name}: the force's moment about the pushed link's centre of mass must be at "
            f"most MAX_MOMENT = {MAX_MOMENT:g} N m, got {moment:.6g} N m"
        )
    return p.tolist()


def _norm(v: np.ndarray) -> float:
    """The Euclidean norm of a finite vector without overflow (scaled by its largest entry)."""
    scale = float(np.abs(v).max())
    return 0.0 if scale == 0.0 else scale * float(np.sqrt(np.sum((v / scale) ** 2)))


def impulse_force(
    jacobian: np.ndarray, mass_matrix: np.ndarray, velocity_change: np.ndarray, dt: float
) -> np.ndarray:
    """The one-tick force (3,) at the tool point that changes its velocity by
    ``velocity_change``: ``Lambda dv / dt``, ``Lambda = (J M^-1 J^T)^-1`` (module docstring).

    Parameters
    ----------
    jacobian : ndarray (3, n)
        Linear Jacobian of the tool point.
    mass_matrix : ndarray (n, n)
    velocity_change : ndarray (3,)
    dt : float
        Physics time step (s).
    """
    m_inv_jt = np.linalg.solve(mass_matrix, jacobian.T)
    inverse_inertia = jacobian @ m_inv_jt  # J M^-1 J^T, SPD away from singularities
    return np.linalg.solve(inverse_inertia, velocity_change) / dt


def push_disturbance(velocity_change: np.ndarray, robot: ArmRobot) -> Disturbance:
    """The pending push of a checked ``velocity_change`` on ``robot``'s tool point."""
    return Disturbance(robot.tool_link, None, 1, None, velocity_change)
