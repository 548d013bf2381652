"""What an environment asks of a task: scene, surface geometry, prior, reward terms.

A :class:`SurfaceTask` builds its static scene once into a
:class:`~spil.envs.core.sim.BulletSim`, describes the surface the tool works on
(signed distance, outward normal, desired tool axis) and supplies the base
trajectory prior for a given episode duration. The reward of
:class:`RewardWeights` is computed by :func:`reward_terms` from the tool
position, the prior at the current phase and the via-points, so that every
task shares one definition:

``r = log N(x | mu_t, Sigma_t) - w_off max(d, 0) - w_pen max(-d, 0) - w_via sum_j e_j``

with ``d`` the signed surface distance of the tool point (positive outside,
metres, weights per metre) and ``e_j`` the distance to via-point ``j``, charged
once, at the control step nearest to its time.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from spil.envs.core.control import frame_quaternion
from spil.envs.core.priors import PriorTrack, TrajectoryPrior
from spil.envs.core.sim import BulletSim, Camera


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms (per metre for the distances).

    Attributes
    ----------
    log_likelihood : float
        Multiplier of the imitation-fidelity term ``log N(x | mu_t, Sigma_t)``.
    off_surface : float
        Penalty per metre of the tool point above the surface.
    penetration : float
        Penalty per metre of the tool point below the surface.
    via_point : float
        Penalty per metre of distance to a via-point, at its time step.
    contact_tolerance : float
        Distances within ``+-contact_tolerance`` (m) of the surface are not penalised
        (the tip sits in the contact's compliance band).
    """

    log_likelihood: float = 1.0
    off_surface: float = 1000.0
    penetration: float = 1000.0
    via_point: float = 1000.0
    contact_tolerance: float = 5e-4


@dataclass(frozen=True)
class SuccessThresholds:
    """When an episode of a surface task counts as a success (``info["is_success"]``).

    ``is_success`` at step ``k`` is true when, at every step ``0..k``, the tool point was
    within ``tracking`` of the (adapted) prior's mean and within ``surface`` of the surface
    (on the board, on the ball), and every via-point whose step has come was met within
    ``via_point``. At the last step it is the episode's success.

    Attributes
    ----------
    tracking : float
        Largest distance to the prior's mean (m).
    surface : float
        Largest absolute signed distance to the surface (m).
    via_point : float
        Largest distance to a via-point at its step (m).
    """

    tracking: float = 0.01
    surface: float = 0.005
    via_point: float = 0.005


class SurfaceTask(ABC):
    """A contact task on a surface, tracked with a trajectory prior.

    Attributes
    ----------
    tool : str
        Tool the robot carries ("marker", "finger").
    camera : Camera
        Camera of ``rgb_array`` frames.
    x_hint : ndarray (3,)
        World direction the tool's x axis is kept closest to (fixes the free rotation
        about the tool axis).
    default_duration : float
        Episode duration when none is given (s).
    success : SuccessThresholds
        Thresholds of ``info["is_success"]``.
    """

    success: SuccessThresholds = SuccessThresholds()
    tool: str
    camera: Camera
    x_hint: np.ndarray
    default_duration: float

    @abstractmethod
    def build(self, sim: BulletSim) -> None:
        """Create the scene bodies (once, before the initial state is saved)."""

    @abstractmethod
    def prior(self, duration: float, demonstrations: Any = None) -> TrajectoryPrior:
        """The base (not adapted) prior played over ``duration`` seconds.

        ``demonstrations`` replaces the task's own demonstration set for this prior.
        """

    @abstractmethod
    def signed_distance(self, x: np.ndarray) -> float:
        """Signed distance of a point (3,) to the surface (m), positive outside."""

    @abstractmethod
    def normal(self, x: np.ndarray) -> np.ndarray:
        """Outward unit normal (3,) of the surface at the point closest to ``x``."""

    def project(self, x: np.ndarray) -> np.ndarray:
        """Closest surface point to ``x`` (3,)."""
        return x - self.signed_distance(x) * self.normal(x)

    def tool_axis(self, x: np.ndarray) -> np.ndarray:
        """Desired tool z axis at ``x``: into the surface (the thesis's marker and finger)."""
        return -self.normal(x)

    def target_orientation(self, x: np.ndarray) -> np.ndarray:
        """Target tool quaternion ``(x, y, z, w)`` at ``x``: z along :meth:`tool_axis`."""
        return frame_quaternion(self.tool_axis(x), self.x_hint)

    def contact_geometry(self, x: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`normal` and :meth:`target_orientation` at ``x`` together (one physics tick).

        Parameters
        ----------
        x : sequence of 3 floats
            Tool point (world, m), e.g. the tuple pybullet returned.

        Returns
        -------
        normal : ndarray (3,)
        orientation : ndarray (4,)
            Fresh writable float64 arrays (the compiled ticks take one array type), equal
            to ``normal(x)`` and ``target_orientation(x)``. Tasks override it to compute the
            normal once for both (the default calls the two methods).
        """
        xa = np.array(x, dtype=float)
        return (
            np.array(self.normal(xa), dtype=float),
            np.array(self.target_orientation(xa), dtype=float),
        )

    def compiled_geometry(self) -> np.ndarray | None:
        """The surface as a :mod:`spil.envs.core.geometry` array, or ``None``.

        With an array the compiled ticks compute the normal, the target orientation and
        the signed distance themselves (equal to :meth:`contact_geometry` and
        :meth:`signed_distance` to rounding, tested); with ``None`` (the default, any
        surface) they call those methods. Environments read it at every reset.
        """
        return None


def reward_terms(
    weights: RewardWeights,
    track: PriorTrack,
    k: int,
    x: np.ndarray,
    signed_distance: float,
    via_errors: Sequence[float],
    log_likelihood: float | None = None,
) -> dict[str, float]:
    """The reward's terms at control step ``k`` (prior index) for tool position ``x``.

    ``via_errors`` are the distances (m) to the via-points whose time step is ``k``;
    ``log_likelihood`` is ``track.log_likelihood(k, x)`` when the caller computed it.
    Returns a dict of the separately weighted terms and their sum under ``"reward"``.
    """
    tol = weights.contact_tolerance
    if log_likelihood is None:
        log_likelihood = track.log_likelihood(k, x)
    terms = {
        "reward_log_likelihood": weights.log_likelihood * log_likelihood,
        "reward_off_surface": -weights.off_surface * max(signed_distance - tol, 0.0),
        "reward_penetration": -weights.penetration * max(-signed_distance - tol, 0.0),
        "reward_via_point": -weights.via_point * float(sum(via_errors)),
    }
    terms["reward"] = float(sum(terms.values()))
    return terms
