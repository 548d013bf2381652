"""What a rendered frame shows of the task: the prior, the via-points and the ink.

:class:`TaskMarkers` adds visual-only bodies (no collision shape, mass 0) to a
:class:`~spil.envs.core.sim.BulletSim`: a dotted line along the episode's (adapted) prior
mean, a larger marker per via-point, and the ink trace, one dot where the tool touched the
surface at each step (the letter on the board, the polished path on the ball). They never
touch the physics, so rollouts with and without them are identical.

pybullet's ``restoreState`` needs the set of bodies it saved, so the dots are created once,
before the initial snapshot, parked out of sight, and moved into place
(``resetBasePositionAndOrientation``) when an episode starts or the tool writes; restoring
the snapshot parks them again. Environments create markers only when they render
(``render_mode`` not ``None``): a training env has no extra body.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from spil.envs.core.sim import BulletSim, Vector

PARKED = (0.0, 0.0, -50.0)  # m: out of every camera's view
PRIOR_RGBA = (0.1, 0.65, 0.2, 1.0)  # green
VIA_RGBA = (0.9, 0.1, 0.1, 1.0)  # red
INK_RGBA = (0.05, 0.05, 0.45, 1.0)  # dark blue


class TaskMarkers:
    """Pools of visual-only dots for the prior path, via-points and ink trace.

    Parameters
    ----------
    sim : BulletSim
    n_prior : int
        Dots along the prior's mean.
    n_via : int
        Via-point markers (more via-points than this are not shown).
    n_ink : int
        Ink dots; a longer episode reuses them from its start (oldest first).
    prior_radius, via_radius, ink_radius : float
        Dot radii (m).
    """

    def __init__(
        self,
        sim: BulletSim,
        *,
        n_prior: int = 60,
        n_via: int = 4,
        n_ink: int = 400,
        prior_radius: float = 0.004,
        via_radius: float = 0.008,
        ink_radius: float = 0.005,
    ) -> None:
        self.sim = sim
        self._prior = self._pool(n_prior, prior_radius, PRIOR_RGBA)
        self._via = self._pool(n_via, via_radius, VIA_RGBA)
        self._ink = self._pool(n_ink, ink_radius, INK_RGBA)
        self._next_ink = 0

    def _pool(self, n: int, radius: float, rgba: Sequence[float]) -> list[int]:
        c = self.sim.bullet
        visual = c.createVisualShape(c.GEOM_SPHERE, radius=float(radius), rgbaColor=list(rgba))
        ids = c.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=-1,
            baseVisualShapeIndex=visual,
            basePosition=list(PARKED),
            batchPositions=[list(PARKED)] * n,
        )
        return list(ids) if isinstance(ids, (list, tuple)) else [ids]

    def _place(self, body: int, position: Vector) -> None:
        self.sim.bullet.resetBasePositionAndOrientation(
            body, list(map(float, position)), [0, 0, 0, 1]
        )

    def show_plan(self, means: np.ndarray, via_points: Sequence[np.ndarray] = ()) -> None:
        """Dots along ``means`` (T, 3) (evenly subsampled) and one marker per via-point."""
        idx = np.linspace(0, len(means) - 1, len(self._prior)).round().astype(int)
        for body, i in zip(self._prior, idx):
            self._place(body, means[i])
        for body, p in zip(self._via, via_points):
            self._place(body, p)
        self._next_ink = 0

    def ink(self, position: np.ndarray) -> None:
        """Leave an ink dot at ``position`` (3,)."""
        self._place(self._ink[self._next_ink % len(self._ink)], position)
        self._next_ink += 1
