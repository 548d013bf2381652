"""Disturbances (writing and polishing): the surface moves during the episode and the tool
is pushed.

Drawn at every reset from the env's ``np_random``:

surface motion
    a *step* (probability 1/2): at a time ``t_s`` uniform in ``[0.2 T, 0.6 T]`` the
    surface (the board with its stand, the ball) moves by ``o_s`` along a smooth ramp of
    ``RAMP`` = 0.2 s (``o(t) = o_s S((t - t_s) / RAMP)``, ``S(u) = 3u^2 - 2u^3`` on
    ``[0, 1]``); or a *drift*: ``o(t) = o_s t / T``. ``o_s`` has a length uniform in the
    level's range and a uniformly random direction whose component along the world z axis
    (the board's normal, the ball's vertical) is scaled by 1/4. The surface is moved at the
    start of every control step to ``o(t_{k+1})`` (:meth:`DisturbedTask.before_step`).
pushes
    ``n_push`` velocity changes of the tool point, norm ``push`` (m/s) in uniformly random
    directions, at distinct steps uniform in ``[0.1 K, 0.9 K]``, through the env's one
    disturbance entry (:meth:`~spil.envs.core.env.RobotTaskEnv.apply_disturbance`, within
    its maximum of 0.2 m/s, so the joint limits hold; a push the user has pending at the
    same tick leaves the family's push only what remains of that maximum).
sensor noise
    Gaussian noise on the observed ``q`` (rad), ``q_dot`` (rad/s), tool point and surface
    offset (m), drawn from ``np_random`` at every observation (the physics, the reward and
    the success test use the true values).

=======  ================  ========================  =====================================
level    ``|o_s|`` (cm)    pushes                    noise (q, q_dot, positions)
=======  ================  ========================  =====================================
easy     1.0 - 2.0         1 of 0.1 m/s              none
medium   2.0 - 3.0         2 of 0.15 m/s             1e-3 rad, 1e-2 rad/s, 1 mm
hard     3.0 - 4.0         3 of 0.2 m/s              2e-3 rad, 2e-2 rad/s, 2 mm
=======  ================  ========================  =====================================

Hard is near the edge of what the oracle does: holding the tool ``o`` away from the prior's
mean takes a residual of ``h |o|`` against the prior's pull (``h = 25 1/s``), and the
registered 1 m/s per unit action covers ``|o| <= 4 cm`` (at 5 cm the oracle saturates the
box and loses the path after a step).

The target path is the prior's mean carried by the surface, ``p_k = mu_k + o(t_k)`` (the
letter written on the moving board, the stroke on the moving ball); success and reward as in
:mod:`spil.envs.kuka.families._common` (the thesis's thresholds against ``p_k`` at every
step).

Observation (``Box``, float32)
    The base observation of :class:`~spil.envs.core.env.RobotTaskEnv` (noisy ``q``,
    ``q_dot``, tool point at medium and hard) followed by the surface's current offset
    ``o(t_k) / 2 cm`` (3, noisy likewise): the motion is seen only through the state, never
    its schedule (the step's time and size, the drift's rate, the pushes).

References (:mod:`spil.envs.families`)
    ``constant``: no task parameter is observed at the reset (the offset starts at zero),
    so it is one residual for every episode: :data:`CONSTANT_ACTIONS`, the best of a small
    grid on the easy level. ``oracle``: privileged knowledge of the true surface motion
    ``o(t)`` (read from the task, never from the observation), followed with the prior's
    DS (``u = o_dot + h o`` and feedback on the true tool error,
    :meth:`~spil.envs.kuka.families._common.FamilyTask.tracking_action`); it does not use
    the push schedule.

``reset(options={"surface_motion": ..., "pushes": ...})`` replays an episode's draw (the
values :meth:`DisturbedTask.reset_scene` returns; copies use it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces

from spil._util.checks import as_float_array
from spil.envs.core.backend import StepFigures
from spil.envs.core.disturbances import (
    MAX_VELOCITY_CHANGE,
    check_velocity_change,
    push_disturbance,
)
from spil.envs.core.goal import OFFSET_SCALE
from spil.envs.core.sim import BulletSim
from spil.envs.core.task import Episode, SurfaceTask
from spil.envs.kuka.families._common import FamilyTask, register_family_ids
from spil.envs.kuka.polishing import PolishingTask
from spil.envs.kuka.writing import WritingTask

RAMP = 0.2  # s, the duration of a surface step
MAX_OFFSET = 0.1  # m, the largest surface offset a reset option may give
_OFFSET_BOUND = MAX_OFFSET / OFFSET_SCALE
_Z_SCALE = np.array([1.0, 1.0, 0.25])  # the motion's direction: vertical component scaled


@dataclass(frozen=True)
class DisturbanceLevel:
    """One level's distribution (module docstring's table)."""

    offset: tuple[float, float]  # m, range of |o_s|
    n_push: int
    push: float  # m/s
    noise_q: float  # rad
    noise_dq: float  # rad/s
    noise_x: float  # m


LEVELS = {
    "easy": DisturbanceLevel((0.010, 0.020), 1, 0.1, 0.0, 0.0, 0.0),
    "medium": DisturbanceLevel((0.020, 0.030), 2, 0.15, 1e-3, 1e-2, 1e-3),
    "hard": DisturbanceLevel((0.030, 0.040), 3, 0.2, 2e-3, 2e-2, 2e-3),
}
#: the constant reference per task (module docstring): the best of a grid of 13 residuals
#: (zero, and +-0.1, +-0.2 along each world axis) by success, then return, over 5 easy
#: episodes (seeds 50000-50004); each succeeded in 1 of the 5
CONSTANT_ACTIONS = {"writing": (0.0, 0.1, 0.0), "polishing": (0.0, -0.1, 0.0)}


class DisturbedTask(FamilyTask):
    """A nominal task whose surface moves during the episode, with pushes on the tool and
    sensor noise (module docstring).

    Parameters
    ----------
    task : SurfaceTask
    difficulty : {"easy", "medium", "hard"}
    reward_type : {"dense", "sparse"}
    constant_action : (3,) tuple of float
        The constant reference's residual.

    Attributes
    ----------
    motion : ndarray (5,)
        ``[kind (0 step, 1 drift), t_s (s), o_s (3, m)]``.
    pushes : ndarray (P, 4)
        ``[phase, velocity change (3, m/s)]`` per push.
    """

    reset_options = ("surface_motion", "pushes")

    def __init__(
        self,
        task: SurfaceTask,
        difficulty: str = "medium",
        reward_type: str = "dense",
        constant_action: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ):
        super().__init__(task, difficulty, reward_type)
        self.level = LEVELS[self.difficulty]
        self.constant_action = np.array(constant_action, dtype=float)
        self.motion = np.zeros(5)
        self.pushes = np.zeros((0, 4))
        self._push_steps: dict[int, np.ndarray] = {}
        self._rng = np.random.default_rng(0)
        self._low = self._high = np.zeros(0, dtype=np.float32)
        self._noise = np.zeros(0)
        self._n = 0

    # ------------------------------------------------------------- the episode's scene
    def episode_options(self, options: dict[str, Any]) -> dict[str, Any]:
        out = {}
        if "surface_motion" in options:
            m = as_float_array(options["surface_motion"], "surface_motion", shape=(5,))
            if m[0] not in (0.0, 1.0) or m[1] < 0 or np.linalg.norm(m[2:]) > MAX_OFFSET:
                raise ValueError(
                    "surface_motion must be [kind 0 or 1, t_s >= 0, o_s (3) of norm <= "
                    f"{MAX_OFFSET} m], got {m}"
                )
            out["surface_motion"] = m
        if "pushes" in options:
            p = as_float_array(options["pushes"], "pushes", ndim=2).reshape(-1, 4)
            if np.any((p[:, 0] < 0) | (p[:, 0] > 1)):
                raise ValueError(f"pushes' phases must lie in [0, 1], got {p[:, 0]}")
            for i, dv in enumerate(p[:, 1:]):
                check_velocity_change(dv, f"pushes[{i}] velocity change")
            out["pushes"] = p
        return out

    def reset_scene(
        self, sim: BulletSim, rng: np.random.Generator, options: dict[str, Any]
    ) -> dict[str, Any]:
        """Draw the surface motion and the pushes (always from ``rng``: forced options
        leave the stream as it was); the surface starts at its nominal place."""
        lv = self.level
        kind = float(rng.random() < 0.5)
        t_s = rng.uniform(0.2, 0.6) * self.default_duration
        direction = _unit(rng) * _Z_SCALE
        o_s = rng.uniform(*lv.offset) * direction / np.linalg.norm(direction)
        phases = np.sort(rng.choice(np.linspace(0.1, 0.9, 33), size=lv.n_push, replace=False))
        dvs = lv.push * np.array([_unit(rng) for _ in range(lv.n_push)]).reshape(-1, 3)
        self.motion = options.get("surface_motion", np.concatenate(([kind, t_s], o_s)))
        self.pushes = options.get("pushes", np.column_stack((phases, dvs)))
        self._rng = rng
        self.place(sim, np.zeros(3))
        return {"surface_motion": self.motion.copy(), "pushes": self.pushes.copy()}

    def offset_at(self, t: float, duration: float) -> np.ndarray:
        """The surface offset ``o(t)`` (3,) (m) of this episode (privileged)."""
        kind, t_s, o_s = self.motion[0], self.motion[1], self.motion[2:]
        if kind == 1.0:
            return o_s * (t / duration)
        u = min(max((t - t_s) / RAMP, 0.0), 1.0)
        return o_s * (u * u * (3.0 - 2.0 * u))

    def begin_episode(self, episode: Episode) -> None:
        times = episode.track.times
        self._n = n = times.shape[0] - 1
        duration = float(times[-1])
        offsets = np.array([self.offset_at(float(t), duration) for t in times])
        self.target = episode.track.means + offsets
        self._push_steps = {int(np.clip(round(p[0] * n), 0, n - 1)): p[1:] for p in self.pushes}

    def before_step(self, env: Any, k: int) -> None:
        """Move the surface to ``o(t_{k+1})`` and queue the step's push (through the env's
        disturbance entry; scheduled again when a copy replays the episode)."""
        offset = self.target[k + 1] - env.track.means[k + 1]
        if not np.array_equal(offset, self.offset):
            self.place(env.sim, offset)
            env.surface_moved()
        dv = self._push_steps.get(k)
        if dv is not None:
            # within what the entry's maximum leaves beside pushes the user has pending
            pending = sum(
                float(np.linalg.norm(d.velocity_change))
                for d in env.pending_disturbances
                if d.velocity_change is not None
            )
            room = max(MAX_VELOCITY_CHANGE - pending, 0.0)
            norm = float(np.linalg.norm(dv))
            if norm > room:
                dv = dv * (room / norm)
            env._disturb(push_disturbance(check_velocity_change(dv), env.robot), record=False)

    # ------------------------------------------------------------------ observation
    def observation_space(self, base: spaces.Box) -> spaces.Space:
        bound = np.full(3, _OFFSET_BOUND, dtype=np.float32)
        self._low = low = np.concatenate([base.low, -bound])
        self._high = high = np.concatenate([base.high, bound])
        # the noise's standard deviation per entry: base = [q (n), q_dot (n), x (3), phase,
        # the task's entries], then the offset
        lv, n_task = self.level, len(self.observation_bounds()[0])
        n = (base.shape[0] - 4 - n_task) // 2
        self._noise = noise = np.zeros(low.shape[0])
        noise[:n], noise[n : 2 * n] = lv.noise_q, lv.noise_dq
        noise[2 * n : 2 * n + 3] = lv.noise_x
        noise[-3:] = lv.noise_x / OFFSET_SCALE
        return spaces.Box(low, high, dtype=np.float32)

    def observe(self, episode: Episode, k: int, figures: StepFigures) -> Any:
        obs = np.concatenate([figures.observation, self.offset / OFFSET_SCALE])
        lv = self.level
        if lv.noise_x > 0.0:
            obs = obs + self._noise * self._rng.standard_normal(obs.shape[0])
        return np.clip(obs, self._low, self._high).astype(np.float32)

    # ------------------------------------------------------------------ references
    def reference_action(self, env: Any, name: str, observation: Any) -> np.ndarray:
        """``"constant"`` (:attr:`constant_action`) or ``"oracle"`` (the true surface
        motion, module docstring)."""
        if name == "oracle":
            return self.tracking_action(env, env.k, self.target)
        if name != "constant":
            raise ValueError(f"name must be 'constant' or 'oracle', got {name!r}")
        return self.constant_action.copy()


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.standard_normal(3)
    return v / np.linalg.norm(v)


def disturbed_writing(
    difficulty: str = "medium", reward_type: str = "dense", letter: str = "N"
) -> DisturbedTask:
    """The writing task (:class:`~spil.envs.kuka.writing.WritingTask` of ``letter``) with
    surface motion, pushes and sensor noise."""
    return DisturbedTask(WritingTask(letter), difficulty, reward_type, CONSTANT_ACTIONS["writing"])


def disturbed_polishing(difficulty: str = "medium", reward_type: str = "dense") -> DisturbedTask:
    """The polishing task (:class:`~spil.envs.kuka.polishing.PolishingTask`) with surface
    motion, pushes and sensor noise."""
    return DisturbedTask(PolishingTask(), difficulty, reward_type, CONSTANT_ACTIONS["polishing"])


#: the ids (module docstring; max_episode_steps: the thesis durations at 20 Hz)
DISTURBED_IDS = register_family_ids(
    "disturbed",
    (
        ("Writing", f"{__name__}:disturbed_writing", 100),
        ("Polishing", f"{__name__}:disturbed_polishing", 120),
    ),
)
