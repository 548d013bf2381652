"""What a rendered frame shows of the task: the target path, the via-points and the trace.

:class:`TaskMarkers` adds visual-only bodies (no collision shape, mass 0) to a
:class:`~spil.envs.core.sim.BulletSim`: a dotted line along the episode's target path (the
adapted prior's mean, moved with the surface on the varied ids; green), a larger marker
per via-point (red), and the trace, the ink the tool left where it touched the surface
(dark blue): dots every :data:`INK_SPACING` along the tool's path, filled in between the
steps, so the whole trace so far shows as one line at any control rate (the iCub's: the
hand's path) (the letter on the
board, the polished path on the ball); a lift breaks it. The pool holds
``n_ink`` dots (400: 1.2 m of trace; a longer trace reuses them from its start). They never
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
INK_SPACING = 3e-3  # m between trace dots (their radius is 5 mm: a continuous line)


class TaskMarkers:
    """Pools of visual-only dots for the prior path, via-points and ink trace.

    Parameters
    ----------
    sim : BulletSim
    n_prior : int
        Dots along the target path.
    n_via : int
        Via-point markers (more via-points than this are not shown).
    n_ink : int
        Ink dots; a longer episode reuses them from its start (oldest first).
    prior_radius, via_radius, ink_radius : float
        Dot radii (m).
    ink_spacing : float
        Distance between trace dots (m), at most ``2 ink_radius`` for a continuous line.
    """

    def __init__(
        self,
        sim: BulletSim,
        *,
        n_prior: int = 100,
        n_via: int = 4,
        n_ink: int = 400,
        prior_radius: float = 0.0035,
        via_radius: float = 0.01,
        ink_radius: float = 0.005,
        ink_spacing: float = INK_SPACING,
    ) -> None:
        self.sim = sim
        self.ink_spacing = float(ink_spacing)
        self._prior = self._pool(n_prior, prior_radius, PRIOR_RGBA)
        self._via = self._pool(n_via, via_radius, VIA_RGBA)
        self._ink = self._pool(n_ink, ink_radius, INK_RGBA)
        self._next_ink = 0
        self._last_ink: np.ndarray | None = None  # the trace's end (None: lifted)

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

    def reset_trace(self) -> None:
        """Start a new trace (at a reset: restoring the snapshot parked the old dots)."""
        self._next_ink = 0
        self._last_ink = None

    def ink(self, position: np.ndarray) -> None:
        """Leave an ink dot at ``position`` (3,)."""
        self._place(self._ink[self._next_ink % len(self._ink)], position)
        self._next_ink += 1

    def trace(self, position: np.ndarray, touching: bool) -> None:
        """Extend the trace to the tool at ``position`` (3,) if it is ``touching`` the
        surface: dots every ``ink_spacing`` from the trace's end (a first contact is
        one dot); a tool off the surface ends the trace's current line."""
        if not touching:
            self._last_ink = None
            return
        last = self._last_ink
        if last is None:
            self.ink(position)
            self._last_ink = np.array(position, dtype=float)
            return
        gap = float(np.linalg.norm(position - last))
        if gap < self.ink_spacing:
            return
        n = int(np.ceil(gap / self.ink_spacing))  # dots at most ink_spacing apart
        for i in range(1, n + 1):
            self.ink(last + (position - last) * (i / n))
        self._last_ink = np.array(position, dtype=float)
