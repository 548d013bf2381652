"""Seeded task variation: the work surface moved away from where the prior was fitted.

A :class:`SceneShift` is a distribution of translations of the task's surface (the board,
the ball), uniform in an axis-aligned box; :class:`TranslatedTask` wraps a
:class:`~spil.envs.core.task.SurfaceTask` so that its surface geometry (signed distance,
normal, projection, tool orientation) and its bodies in the sim follow the drawn offset,
while its prior stays the nominal one. The prior alone therefore writes the letter (or
polishes the stroke) where the surface used to be; a residual policy that sees the offset
can move the tool onto the displaced path.

Translations keep the geometry exact and cheap: the surface normal at ``x`` on the moved
surface is the nominal normal at ``x - offset``, so the target path of an episode is the
prior's mean plus the offset, with the nominal normals.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from spil._util.checks import as_float_array
from spil.envs.core import geometry
from spil.envs.core.priors import TrajectoryPrior
from spil.envs.core.sim import BulletSim
from spil.envs.core.task import SurfaceTask


@dataclass(frozen=True)
class SceneShift:
    """Uniform translations of the surface in the box ``[-half_widths, half_widths]`` (m).

    Attributes
    ----------
    half_widths : tuple of 3 floats
        Half widths of the box per world axis (m), each ``>= 0``.
    """

    half_widths: tuple[float, float, float]

    def __post_init__(self) -> None:
        hw = as_float_array(self.half_widths, "half_widths", shape=(3,))
        if np.any(hw < 0):
            raise ValueError(f"half_widths must be >= 0, got {self.half_widths!r}")
        object.__setattr__(self, "half_widths", tuple(float(v) for v in hw))

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """One offset (3,) drawn from ``rng`` (m)."""
        hw = np.asarray(self.half_widths)
        return rng.uniform(-hw, hw)

    def check(self, offset: Any, name: str = "scene_offset") -> np.ndarray:
        """``offset`` as a finite (3,) float array inside the box (m)."""
        off = as_float_array(offset, name, shape=(3,))
        if np.any(np.abs(off) > np.asarray(self.half_widths) + 1e-12):
            raise ValueError(f"{name} must lie within +-{list(self.half_widths)} m, got {offset!r}")
        return off


class TranslatedTask(SurfaceTask):
    """A surface task whose surface is translated by :attr:`offset` (its prior is not).

    Parameters
    ----------
    task : SurfaceTask
        The nominal task; its ``surface_bodies`` (names of the sim bodies that make the
        surface) are moved by :meth:`place`.
    """

    def __init__(self, task: SurfaceTask) -> None:
        self.inner = task
        self.tool = task.tool
        self.camera = task.camera
        self.x_hint = task.x_hint
        self.default_duration = task.default_duration
        self.success = task.success
        self.surface_bodies: Sequence[str] = tuple(getattr(task, "surface_bodies", ()))
        if not self.surface_bodies:
            raise ValueError(f"{type(task).__name__} names no surface_bodies to move")
        self.offset = np.zeros(3)
        self._nominal: dict[str, np.ndarray] = {}

    def build(self, sim: BulletSim) -> None:
        self.inner.build(sim)
        self._nominal = {name: sim.base_position(name) for name in self.surface_bodies}

    def place(self, sim: BulletSim, offset: np.ndarray) -> None:
        """Move the surface bodies to their nominal poses plus ``offset`` (3,) (m)."""
        self.offset = np.array(offset, dtype=float)
        for name, position in self._nominal.items():
            sim.set_base_position(name, position + self.offset)

    def prior(self, duration: float, demonstrations: Any = None) -> TrajectoryPrior:
        return self.inner.prior(duration, demonstrations)

    def signed_distance(self, x: np.ndarray) -> float:
        return self.inner.signed_distance(x - self.offset)

    def normal(self, x: np.ndarray) -> np.ndarray:
        return self.inner.normal(x - self.offset)

    def project(self, x: np.ndarray) -> np.ndarray:
        return self.inner.project(x - self.offset) + self.offset

    def tool_axis(self, x: np.ndarray) -> np.ndarray:
        return self.inner.tool_axis(x - self.offset)

    def target_orientation(self, x: np.ndarray) -> np.ndarray:
        return self.inner.target_orientation(x - self.offset)

    def contact_geometry(self, x: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        return self.inner.contact_geometry(np.subtract(x, self.offset).tolist())

    def compiled_geometry(self) -> np.ndarray | None:
        inner = self.inner.compiled_geometry()
        return None if inner is None else geometry.translated(inner, self.offset)
