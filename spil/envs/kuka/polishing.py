"""Polishing a path on a ball with a finger tool (thesis 9.2.2).

Scene. The thesis's ball (radius 0.3 m) was identified at
``[-0.7631, -0.0271, 0.0698] m`` in its robot's base frame, i.e. 0.766 m away in the
horizontal plane and 7 cm above the base. The same relative placement is used
here in the iiwa's base frame rotated by 180 degrees about z (pybullet's iiwa
faces +x, so the ball is in front of it): centre ``(0.7631, 0.0271, 0.0698) m``.
The robot stands on a 23 cm pedestal (visual only) so that the ball rests on the
floor, as on the thesis's table.

Demonstrations. Five strokes drawn on the robot-facing cap of the ball
(:func:`default_demonstrations`): in spherical coordinates about the centre, with
polar angle ``theta`` from the vertical and azimuth ``phi`` measured from the
direction towards the robot, ``phi`` sweeps from -40 to +40 degrees while ``theta``
makes one arch from 50 to 36 and back to 50 degrees, 6 s per stroke, each
demonstration with its own small random offsets, amplitude and timing (seeded).

Prior. Riemannian GMM (8 components on ``R x S^2``) and GMR give a reference of 200
points on the sphere (:func:`spil.imitation.manifolds.gmr.fit_manifold_reference`); the
manifold structured-prediction estimator
(:class:`spil.imitation.manifolds.estimator.ManifoldStructuredPredictionEstimator`,
Algorithm 3, ``kappa = 6 s^-2``, i.e. ``6 T^2`` on the phase) fitted on it is the prior,
on a :class:`~spil.imitation.manifolds.sphere.Sphere` with the ball's centre and radius.
The finger points at the ball's centre.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, cast

import numpy as np
from numpy.typing import ArrayLike

from spil.envs.core import geometry
from spil.envs.core.control import frame_quaternion_floats
from spil.envs.core.priors import ManifoldEstimatorPrior
from spil.envs.core.sim import BulletSim, Camera
from spil.envs.core.task import SurfaceTask

if TYPE_CHECKING:
    from spil.imitation.manifolds.reference import ManifoldReference

BALL_CENTRE = np.array([0.7631, 0.0271, 0.0698])  # m, world = iiwa base frame
BALL_RADIUS = 0.3  # m
PEDESTAL_HEIGHT = BALL_RADIUS - BALL_CENTRE[2]  # the ball rests on the floor
DEMO_DURATION = 6.0  # s


def sphere_point(theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Points ``(..., 3)`` on the ball at polar angle ``theta`` (from +z) and azimuth ``phi``.

    ``phi = 0`` points from the centre towards the robot (world -x).
    """
    st = np.sin(theta)
    u = np.stack([-st * np.cos(phi), -st * np.sin(phi), np.cos(theta)], axis=-1)
    return BALL_CENTRE + BALL_RADIUS * u


def default_demonstrations(n_demos: int = 5, n_points: int = 200, seed: int = 0) -> np.ndarray:
    """Synthetic polishing strokes on the ball, ``(n_demos, n_points, 3)`` in metres (world)."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, n_points)
    demos = []
    for _ in range(n_demos):
        warp = s + rng.uniform(-0.03, 0.03) * np.sin(np.pi * s)  # timing variation
        phi = np.deg2rad(-40.0 + 80.0 * warp + rng.normal(0.0, 1.5))
        arch = (14.0 + rng.normal(0.0, 1.5)) * np.sin(np.pi * warp)
        theta = np.deg2rad(50.0 - arch + rng.normal(0.0, 1.0))
        demos.append(sphere_point(theta, phi))
    return np.asarray(demos)


def _sphere():
    from spil.imitation.manifolds.sphere import Sphere

    return Sphere(dim=2, radius=BALL_RADIUS, center=BALL_CENTRE)


def sphere_reference(
    demos: np.ndarray, n_components: int = 8, n_points: int = 200
) -> ManifoldReference:
    """Riemannian GMM/GMR reference on the ball from demonstrations (thesis 9.1.3 pipeline).

    Parameters
    ----------
    demos : (M, T, 3)
        ``M >= 2`` demonstrations on the ball (world, m; projected radially onto it),
        each sampled at ``T`` uniform normalised times.
    n_components : int
        Components of the Riemannian GMM on ``R x S^2``.
    n_points : int
        Reference points (uniform phases).

    Returns
    -------
    spil.imitation.manifolds.reference.ManifoldReference
    """
    from spil.imitation.manifolds.gmr import fit_manifold_reference

    demos = np.asarray(demos, dtype=float)
    if demos.ndim != 3 or demos.shape[0] < 2 or demos.shape[2] != 3 or demos.shape[1] < 2:
        raise ValueError(f"demonstrations must have shape (M >= 2, T >= 2, 3), got {demos.shape}")
    m = _sphere()
    n_demos, n_samples, _ = demos.shape
    phases = np.tile(np.linspace(0.0, 1.0, n_samples), n_demos)
    points = m.project(demos.reshape(-1, 3))
    reference, _ = fit_manifold_reference(
        m,
        phases,
        points,
        np.linspace(0.0, 1.0, n_points),
        n_components=n_components,
        duration=DEMO_DURATION,
    )
    return reference


@functools.lru_cache(maxsize=4)
def _default_reference():
    # the GMM fit costs seconds: fitted once per machine and release (spil.imitation.disk_cache)
    from spil.imitation.disk_cache import cached_reference

    demos = default_demonstrations()
    inputs = {"demos": demos, "n_components": 8, "n_points": 200, "duration": DEMO_DURATION}
    reference = cached_reference(
        "kuka-polishing-reference", inputs, lambda: sphere_reference(demos), _sphere()
    )
    return cast("ManifoldReference", reference)


class PolishingTask(SurfaceTask):
    """Polish along the demonstrated stroke on the ball.

    Parameters
    ----------
    demonstrations : (M, T, 3) array_like, optional
        Demonstrated paths on the ball surface (world, m), aligned in time; default
        :func:`default_demonstrations`.
    duration : float
        Default episode duration (s).
    """

    tool = "finger"
    surface_bodies = ("ball",)  # what a varied episode moves

    def __init__(
        self, demonstrations: ArrayLike | None = None, duration: float = DEMO_DURATION
    ) -> None:
        if demonstrations is None:
            self.reference = _default_reference()
        else:
            self.reference = sphere_reference(np.asarray(demonstrations, dtype=float))
        self.default_duration = float(duration)
        self.x_hint = np.array([-1.0, 0.0, 0.0])
        # From above the stroke (it runs along y on the ball's side facing the arm, normal
        # about (-0.6, 0, 0.8)), so that the arm reaching it from -x hides none of it.
        self.camera = Camera(
            target=(0.6, 0.03, 0.27), distance=0.55, yaw=-15.0, pitch=-70.0, width=320, height=240
        )

    def build(self, sim: BulletSim) -> None:
        sim.create_sphere("ball", BALL_RADIUS, position=BALL_CENTRE, rgba=(0.72, 0.8, 0.92, 1.0))
        sim.create_box(
            "floor",
            (1.5, 1.5, 0.005),
            position=(0.4, 0.0, -PEDESTAL_HEIGHT - 0.005),
            rgba=(0.75, 0.75, 0.72, 1.0),
            collision=False,
        )
        sim.create_box(
            "pedestal",
            (0.12, 0.12, 0.5 * PEDESTAL_HEIGHT),
            position=(0.0, 0.0, -0.5 * PEDESTAL_HEIGHT),
            rgba=(0.35, 0.35, 0.4, 1.0),
            collision=False,
        )

    def prior(
        self, duration: float, demonstrations: ArrayLike | None = None
    ) -> ManifoldEstimatorPrior:
        """Manifold SP prior; ``demonstrations`` (M, T, 3) on the ball replace the default."""
        reference = (
            self.reference
            if demonstrations is None
            else sphere_reference(np.asarray(demonstrations, dtype=float))
        )
        return ManifoldEstimatorPrior(reference, duration)

    def signed_distance(self, x: np.ndarray) -> float:
        # plain floats: equal to float(np.sqrt(d @ d)) - BALL_RADIUS, d = x - BALL_CENTRE
        x0, x1, x2 = x.tolist() if isinstance(x, np.ndarray) else x
        dx, dy, dz = x0 - _CX, x1 - _CY, x2 - _CZ
        return math.sqrt(dx * dx + dy * dy + dz * dz) - BALL_RADIUS

    def normal(self, x: np.ndarray) -> np.ndarray:
        d = x - BALL_CENTRE
        return d / np.sqrt(d @ d)

    def project(self, x: np.ndarray) -> np.ndarray:
        return BALL_CENTRE + BALL_RADIUS * self.normal(x)

    def contact_geometry(self, x: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """The normal once, in plain floats, for both (equal to :meth:`normal` and
        :meth:`~spil.envs.core.task.SurfaceTask.target_orientation`, tested)."""
        dx, dy, dz = x[0] - _CX, x[1] - _CY, x[2] - _CZ
        r = math.sqrt(dx * dx + dy * dy + dz * dz)
        nx, ny, nz = dx / r, dy / r, dz / r
        hx, hy, hz = self.x_hint.tolist()
        return np.array((nx, ny, nz)), frame_quaternion_floats(-nx, -ny, -nz, hx, hy, hz)

    def compiled_geometry(self) -> np.ndarray:
        """The ball, for the compiled ticks."""
        return geometry.sphere(BALL_CENTRE, BALL_RADIUS, self.x_hint)


_CX, _CY, _CZ = BALL_CENTRE.tolist()
