"""What an environment asks of a task: scene, surface geometry, prior, and the objective
(reward, success and the task's part of the observation).

A :class:`SurfaceTask` builds its static scene once into a
:class:`~spil.envs.core.sim.BulletSim`, describes the surface the tool works on
(signed distance, outward normal, desired tool axis) and supplies the base
trajectory prior for a given episode duration. It also owns what an episode is scored on
(panda-gym's split: the env steps the robot, the task says what the step was worth):

* the observation's task part, :meth:`SurfaceTask.observation_entries` (a table of the
  episode's steps: the prior's mean and Cholesky factor, the next via-point) with its
  bounds, and :meth:`SurfaceTask.observe` / :meth:`SurfaceTask.observation_space` for
  entries that depend on the tool point (the varied tasks' goals);
* reward and success, :meth:`SurfaceTask.score`: by default the thesis's reward of
  :class:`RewardWeights`, computed by :func:`reward_terms` from the tool position, the
  prior at the current phase and the via-points,

  ``r = log N(x | mu_t, Sigma_t) - w_off max(d, 0) - w_pen max(-d, 0) - w_via sum_j e_j``

  with ``d`` the signed surface distance of the tool point (positive outside, metres,
  weights per metre) and ``e_j`` the distance to via-point ``j``, charged once, at the
  control step nearest to its time; and success by :class:`SuccessThresholds`.

Adding a task family
--------------------
Subclass :class:`SurfaceTask`: set ``tool``, ``camera``, ``x_hint``, ``default_duration``
(and ``surface_bodies`` if a varied id moves the surface), implement :meth:`~SurfaceTask.build`,
:meth:`~SurfaceTask.prior`, :meth:`~SurfaceTask.signed_distance` and
:meth:`~SurfaceTask.normal`; give :meth:`~SurfaceTask.compiled_geometry` if the surface is a
plane or a sphere (the compiled ticks then compute the contact geometry themselves; any
other surface is evaluated through :meth:`~SurfaceTask.contact_geometry` at every tick) and
override the objective methods only if it is not the thesis's. Then add a row to
:mod:`spil.envs.registration`: the task's constructor arguments become the id's
``gym.make`` keyword arguments, beside the env options of
:class:`spil.envs.core.config.EnvConfig`.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from gymnasium import spaces

from spil.envs.core.control import frame_quaternion
from spil.envs.core.priors import PriorTrack, TrajectoryPrior, ViaPoint
from spil.envs.core.sim import BulletSim, Camera

if TYPE_CHECKING:
    from spil.envs.core.backend import StepFigures

POSITION_BOUND = 3.0  # m, every world position in the observation
CHOLESKY_BOUND = 1.0  # m, entries of the prior's Cholesky factor
_NO_VIA_POINT = np.zeros(5)  # the observation's via-point block when none is ahead
_NO_VIA_POINT.setflags(write=False)
# a Score from a tuple in C (the generated __new__ is a Python call, ~5x the cost)
_score = tuple.__new__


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


@dataclass
class Episode:
    """What an episode's objective reads: its prior, via-points and the running success.

    Attributes
    ----------
    track : PriorTrack
        The (adapted) prior on the episode's steps.
    via_points : tuple of ViaPoint
        Its via-points, on the surface, in time order.
    via_steps : list of int
        The control step of each via-point.
    weights : RewardWeights
        Of the reward.
    via_errors : list of float
        Distance (m) to each via-point at its step, NaN before it.
    held : bool
        Whether the task's success condition held at every step so far.
    """

    track: PriorTrack
    via_points: tuple[ViaPoint, ...]
    via_steps: list[int]
    weights: RewardWeights
    via_errors: list[float] = field(init=False)
    held: bool = True

    def __post_init__(self) -> None:
        self.via_errors = [math.nan] * len(self.via_points)

    def record_via_points(self, k: int, x: np.ndarray) -> list[float]:
        """Distances (m) of ``x`` to the via-points whose step is ``k`` (also recorded)."""
        now = []
        for i, step_i in enumerate(self.via_steps):
            if step_i == k:
                err = float(np.linalg.norm(x - self.via_points[i].position))
                self.via_errors[i] = err
                now.append(err)
        return now


class Score(NamedTuple):
    """What a step was worth (:meth:`SurfaceTask.score`).

    Attributes
    ----------
    reward : float
    info : dict
        The task's entries of the step's ``info`` (its reward terms, goal figures).
    success : bool
        ``info["is_success"]``.
    """

    reward: float
    info: dict[str, Any]
    success: bool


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
    #: Observations are ``Dict(observation, achieved_goal, desired_goal)`` and the env has
    #: ``compute_reward``, ``compute_terminated`` and ``compute_truncated`` (the goal tasks
    #: of :mod:`spil.envs.core.goal`).
    goal_conditioned: bool = False
    #: The task's own ``reset`` options (see :meth:`episode_options`).
    reset_options: tuple[str, ...] = ()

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

    # ------------------------------------------------------------- the episode's scene
    def episode_options(self, options: dict[str, Any]) -> dict[str, Any]:
        """The task's ``reset`` options (names in :attr:`reset_options`), checked and
        normalised before anything of the episode is set up (here: none)."""
        return {}

    def reset_scene(
        self, sim: BulletSim, rng: np.random.Generator, options: dict[str, Any]
    ) -> dict[str, Any]:
        """Set up the episode's scene after the initial snapshot is restored, drawing any
        variation from ``rng`` (the env's ``np_random``); returns the reset options that
        replay this episode exactly (copies and pickles replay them). Here: nothing."""
        return {}

    def start_point(self, point: np.ndarray) -> np.ndarray:
        """Where the tool starts for the prior's start ``point`` (here: on it)."""
        return point

    def plan_points(self, means: np.ndarray) -> np.ndarray:
        """The points the rendered plan shows for the prior's means (here: themselves)."""
        return means

    # -------------------------------------------------------------- the objective
    def observation_entries(self, episode: Episode) -> np.ndarray:
        """The observation's task part at every step of the episode, ``(K + 1, 14)``:
        ``[mu_k (3), chol lower triangle (6), next via-point position (3), its time to go /
        duration (1), via-point flag (1)]`` (they depend on the step alone)."""
        tr, vps, steps = episode.track, episode.via_points, episode.via_steps
        via = np.broadcast_to(_NO_VIA_POINT, (tr.means.shape[0], 5)).copy()
        if steps:
            ahead = np.asarray(steps)[None, :] >= np.arange(via.shape[0])[:, None]
            rows = np.flatnonzero(ahead.any(axis=1))
            nxt = ahead[rows].argmax(axis=1)  # the first via-point at or after step k
            times = np.array([v.time for v in vps])[nxt]
            togo = (times - tr.times[rows]) / tr.times[-1]
            via[rows, :3] = np.array([v.position for v in vps])[nxt]
            via[rows, 3] = np.where(0.0 > togo, 0.0, togo)  # max(togo, 0.0)
            via[rows, 4] = 1.0
        return np.concatenate((tr.means, tr.tril, via), axis=1)

    def observation_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds ``(low, high)`` of :meth:`observation_entries`' columns."""
        pos = np.full(3, POSITION_BOUND)
        chol = np.full(6, CHOLESKY_BOUND)
        return (
            np.concatenate([-pos, -chol, -pos, [0.0, 0.0]]),
            np.concatenate([pos, chol, pos, [1.0, 1.0]]),
        )

    def observation_space(self, base: spaces.Box) -> spaces.Space:
        """The env's observation space for the base one (here: ``base``)."""
        return base

    def observe(self, episode: Episode, k: int, figures: StepFigures) -> Any:
        """The observation at step ``k`` from the step's figures (here: the base one)."""
        return figures.observation

    def compute_reward(
        self, achieved_goal: Any, desired_goal: Any, info: Any = None
    ) -> np.ndarray | float:
        """The reward of goals, for goal-conditioned tasks (:attr:`goal_conditioned`), whose
        envs expose it as ``compute_reward``; others have none."""
        raise NotImplementedError(f"{type(self).__name__} is not goal-conditioned")

    def compute_terminated(
        self, achieved_goal: Any, desired_goal: Any, info: Any = None
    ) -> np.ndarray | bool:
        """Whether goals end the episode, for goal-conditioned tasks (as
        :meth:`compute_reward`)."""
        raise NotImplementedError(f"{type(self).__name__} is not goal-conditioned")

    def compute_truncated(
        self, achieved_goal: Any, desired_goal: Any, info: Any = None
    ) -> np.ndarray | bool:
        """Whether goals truncate the episode, for goal-conditioned tasks (as
        :meth:`compute_reward`)."""
        raise NotImplementedError(f"{type(self).__name__} is not goal-conditioned")

    def score(
        self,
        episode: Episode,
        k: int,
        figures: StepFigures,
        via_now: Sequence[float],
        *,
        rewarded: bool = True,
    ) -> Score:
        """Reward, info entries and success of step ``k`` (``rewarded=False`` at reset:
        success only).

        Here the thesis's: :func:`reward_terms` (every term in ``info``) and success by
        :attr:`success`: so far within ``tracking`` of the prior's mean and ``surface`` of
        the surface, and every via-point due met within ``via_point``.
        """
        crit = self.success
        episode.held &= (
            figures.tracking_error <= crit.tracking
            and abs(figures.surface_distance) <= crit.surface
        )
        errors = episode.via_errors
        success = bool(episode.held and (not errors or all(not e > crit.via_point for e in errors)))
        if not rewarded:
            return _score(Score, (0.0, {}, success))
        terms = reward_terms(
            episode.weights,
            episode.track,
            k,
            figures.x,
            figures.surface_distance,
            via_now,
            figures.log_likelihood,
        )
        return _score(Score, (terms["reward"], terms, success))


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
