"""Via-point goals (writing and polishing): pass through a point the prior does not know.

At every reset a via-point ``v`` is drawn from the env's ``np_random``: a phase ``s_v`` of
the letter (the stroke) and a tangential offset ``d`` (2-D, in the surface frame at the
prior's mean ``mu(t_v)``, :func:`spil.envs.core.goal.surface_frame`) of the prior's path
there; ``v`` is ``mu(t_v) + R_{1:2} d`` projected onto the surface, at the control step
``k_v = round(s_v K)`` (time ``t_v``). The env's prior is *not* adapted to it. The target
path is the thesis's own adaptation of the prior to ``v`` (eqs. 6.4-6.6, a hard via-point
through :meth:`~spil.envs.core.priors.TrajectoryPrior.with_via_points`), played on the
episode's steps.

Distribution per level (``difficulty``; ``|d|`` uniform in the range, its direction uniform)

=======  ==============  ===============
level    ``|d|`` (cm)    ``s_v``
=======  ==============  ===============
easy     1.0 - 2.0       0.3 - 0.7
medium   2.0 - 3.0       0.25 - 0.75
hard     3.0 - 4.0       0.2 - 0.8
=======  ==============  ===============

Easy is about the size of the Varied ids' surface offsets (up to 2.5 cm); hard is near the
edge of what the oracle (below) still does: holding the path ``d`` away from the prior's
mean takes a residual of ``h |d|`` against the prior's pull (``h = 25 1/s``), and the
registered 1 m/s per unit action covers ``|d| <= 4 cm``; at 5 cm the oracle saturates the
action box and misses the via-point.

Success and reward (:mod:`spil.envs.kuka.families._common`)
    The thesis's thresholds against the target path at every step (1 cm along the surface,
    5 mm across), and at ``k_v`` within 5 mm of ``v``: the step error there is
    ``max(m_k, |x - v| / 5 mm)``. Dense ``-min(m, 10) / 10``, sparse ``0`` / ``-1``.

Observation (``Box``, float32)
    The base observation of :class:`~spil.envs.core.env.RobotTaskEnv` (its via-point block
    shows ``v``: position, time to go over the duration, flag, until ``k_v``) followed by
    ``(v - mu(t_v)) / 2 cm`` (3, world frame) for the whole episode.

References (:mod:`spil.envs.families`)
    ``constant``: the residual whose steady offset ``max_speed a / h`` is the via offset
    ``v - mu(t_v)`` shortened to 9 mm (the largest constant offset that keeps the rest of
    the path within the 1-cm tracking threshold); it reads only the observation's last
    block. ``oracle``: the target path itself (the via-point adaptation of the prior)
    followed by the prior's DS, ``u = d_dot + h d`` with ``d`` the adapted mean minus the
    prior's (:meth:`~spil.envs.kuka.families._common.FamilyTask.tracking_action`).

``reset(options={"via_phase": s, "via_offset": (d_1, d_2)})`` fixes the episode's via-point
(``s`` in ``[0, 1]``, ``|d| <= 10 cm``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from spil._util.checks import as_float_array
from spil.envs.core.backend import StepFigures
from spil.envs.core.goal import OFFSET_SCALE, surface_frame
from spil.envs.core.sim import BulletSim
from spil.envs.core.task import Episode, SurfaceTask
from spil.envs.kuka.families._common import NORMAL_TOLERANCE, FamilyTask, register_family_ids
from spil.envs.kuka.polishing import PolishingTask
from spil.envs.kuka.writing import WritingTask

#: per level: (|d| range (m), s_v range)
VIA_LEVELS: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {
    "easy": ((0.010, 0.020), (0.3, 0.7)),
    "medium": ((0.020, 0.030), (0.25, 0.75)),
    "hard": ((0.030, 0.040), (0.2, 0.8)),
}
MAX_VIA_OFFSET = 0.1  # m, the largest offset a reset option may force
CONSTANT_OFFSET = 0.009  # m, the constant reference's largest steady offset
_OFFSET_BOUND = MAX_VIA_OFFSET / OFFSET_SCALE


class ViaPointTask(FamilyTask):
    """A nominal task with a via-point per episode that its prior does not know (module
    docstring).

    Parameters
    ----------
    task : SurfaceTask
    difficulty : {"easy", "medium", "hard"}
    reward_type : {"dense", "sparse"}

    Attributes
    ----------
    via_phase : float
    via_offset : ndarray (2,)
        The episode's draw (m, surface frame).
    via_point : ndarray (3,)
        ``v`` (m, world), set at the reset's first measurement.
    via_step : int
    """

    reset_options = ("via_phase", "via_offset")

    def __init__(self, task: SurfaceTask, difficulty: str = "medium", reward_type: str = "dense"):
        super().__init__(task, difficulty, reward_type)
        self.via_phase = 0.5
        self.via_offset = np.zeros(2)
        self.via_point = np.zeros(3)
        self.via_step = 0
        self._via_block = np.zeros(3)

    # ------------------------------------------------------------- the episode's scene
    def episode_options(self, options: dict[str, Any]) -> dict[str, Any]:
        out = {}
        if "via_phase" in options:
            s = float(as_float_array(options["via_phase"], "via_phase", ndim=0))
            if not 0.0 <= s <= 1.0:
                raise ValueError(f"via_phase must lie in [0, 1], got {s}")
            out["via_phase"] = s
        if "via_offset" in options:
            d = as_float_array(options["via_offset"], "via_offset", shape=(2,))
            if np.linalg.norm(d) > MAX_VIA_OFFSET:
                raise ValueError(f"via_offset must be at most {MAX_VIA_OFFSET} m long, got {d}")
            out["via_offset"] = d
        return out

    def reset_scene(
        self, sim: BulletSim, rng: np.random.Generator, options: dict[str, Any]
    ) -> dict[str, Any]:
        """Draw the via-point's phase and offset (both from ``rng``, always, so that a
        forced option leaves the stream as it was)."""
        (r_lo, r_hi), (s_lo, s_hi) = VIA_LEVELS[self.difficulty]
        s, radius, angle = (
            rng.uniform(s_lo, s_hi),
            rng.uniform(r_lo, r_hi),
            rng.uniform(0, 2 * np.pi),
        )
        self.via_phase = float(options.get("via_phase", s))
        drawn = radius * np.array([np.cos(angle), np.sin(angle)])
        self.via_offset = np.array(options.get("via_offset", drawn), dtype=float)
        return {"via_phase": self.via_phase, "via_offset": self.via_offset.copy()}

    def begin_episode(self, episode: Episode) -> None:
        """The via-point on this episode's steps and the prior adapted to it (the target)."""
        track = episode.track
        n = track.times.shape[0] - 1
        self.via_step = k_v = int(np.clip(round(self.via_phase * n), 1, n))
        mean = track.means[k_v]
        frame = surface_frame(self.inner.normal(mean))
        self.via_point = v = self.inner.project(mean + frame[:, :2] @ self.via_offset)
        self._via_block = (v - mean) / OFFSET_SCALE
        duration = float(track.times[-1])
        adapted = self.nominal_prior(duration).with_via_points([(float(track.times[k_v]), v)])
        self.target = adapted.track(n).means

    def step_error(self, episode: Episode, k: int, x: np.ndarray, m: float) -> float:
        if k != self.via_step:
            return m
        return max(m, float(np.linalg.norm(x - self.via_point)) / NORMAL_TOLERANCE)

    # ------------------------------------------------------------------ observation
    def observation_space(self, base: spaces.Box) -> spaces.Space:
        bound = np.full(3, _OFFSET_BOUND, dtype=np.float32)
        return spaces.Box(
            np.concatenate([base.low, -bound]), np.concatenate([base.high, bound]), dtype=np.float32
        )

    def observe(self, episode: Episode, k: int, figures: StepFigures) -> Any:
        base = figures.observation.copy()
        if k <= self.via_step:  # the base's via-point block: v, its time to go, the flag
            times = episode.track.times
            base[-5:-2] = self.via_point
            base[-2] = (times[self.via_step] - times[k]) / times[-1]
            base[-1] = 1.0
        return np.concatenate([base, self._via_block.astype(np.float32)])

    # ------------------------------------------------------------------ references
    def reference_action(self, env: Any, name: str, observation: Any) -> np.ndarray:
        """``"constant"`` (from the observation's via offset) or ``"oracle"`` (the adapted
        prior's mean), module docstring."""
        if name == "oracle":
            return self.tracking_action(env, env.k, self.target)
        if name != "constant":
            raise ValueError(f"name must be 'constant' or 'oracle', got {name!r}")
        d = OFFSET_SCALE * np.asarray(observation, dtype=float)[-3:]
        length = float(np.linalg.norm(d))
        if length > CONSTANT_OFFSET:
            d = d * (CONSTANT_OFFSET / length)
        u = env.config.gains.h * d
        return np.clip(u / env.config.max_residual_speed, -1.0, 1.0)


def via_writing(
    difficulty: str = "medium", reward_type: str = "dense", letter: str = "N"
) -> ViaPointTask:
    """The writing task (:class:`~spil.envs.kuka.writing.WritingTask` of ``letter``) with a
    via-point per episode."""
    return ViaPointTask(WritingTask(letter), difficulty, reward_type)


def via_polishing(difficulty: str = "medium", reward_type: str = "dense") -> ViaPointTask:
    """The polishing task (:class:`~spil.envs.kuka.polishing.PolishingTask`) with a
    via-point per episode."""
    return ViaPointTask(PolishingTask(), difficulty, reward_type)


#: the ids (module docstring; max_episode_steps: the thesis durations at 20 Hz)
VIA_IDS = register_family_ids(
    "via",
    (
        ("Writing", f"{__name__}:via_writing", 100),
        ("Polishing", f"{__name__}:via_polishing", 120),
    ),
)
