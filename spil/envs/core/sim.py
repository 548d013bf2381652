"""One isolated pybullet physics world per environment.

:class:`BulletSim` owns a private :class:`pybullet_utils.bullet_client.BulletClient`
(never pybullet's module-level default client, so several environments in one
process cannot see or step each other), loads bodies once under names,
snapshots the world with ``saveState`` and restores it on reset (no
``loadURDF``/``resetSimulation`` after construction), and renders RGB frames
headlessly with the TinyRenderer from an explicit camera.

pybullet prints build banners and URDF parser warnings from C code straight to
file descriptors 1 and 2; Python-level redirection cannot catch them, so
:func:`silenced_c_output` swaps the descriptors themselves with ``os.dup2``
around connection and loading, flushing C's stdio buffers (``fflush(NULL)``)
before the descriptors are restored.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import os
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np


def flush_c_streams() -> None:
    """``fflush(NULL)``: push out whatever C code left in its stdio buffers."""
    with contextlib.suppress(Exception):
        _libc().fflush(None)


@functools.lru_cache(maxsize=1)
def _libc():
    return ctypes.CDLL(None)


@contextlib.contextmanager
def silenced_c_output() -> Iterator[None]:
    """Redirect file descriptors 1 and 2 to ``os.devnull`` for the duration of the block.

    Python's buffers are flushed first so that nothing written before the block
    is lost or reordered. Errors raised inside the block still propagate (only
    the C-level chatter is dropped). If the descriptors cannot be duplicated
    (an unusual embedding), the block runs unredirected.
    """
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    try:
        saved = [os.dup(1), os.dup(2)]
    except OSError:
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        flush_c_streams()
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        # C stdio is block-buffered when stdout is not a terminal: without this flush the
        # chatter would leave the buffer later, after the descriptors are restored.
        flush_c_streams()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


def _display_available() -> bool:
    """Whether a GUI can be opened: ``False`` without ``DISPLAY``/``WAYLAND_DISPLAY``.

    Raises
    ------
    RuntimeError
        If ``DISPLAY`` names an X server that cannot be reached: pybullet's GUI would
        then end the process with status 1, its message swallowed by
        :func:`silenced_c_output`.
    """
    if not sys.platform.startswith("linux"):
        return True
    display = os.environ.get("DISPLAY")
    if not display:
        return bool(os.environ.get("WAYLAND_DISPLAY"))
    reason = _x_display_error(display)
    if reason is not None:
        raise RuntimeError(
            f"render_mode='human' needs a GUI, but DISPLAY={display!r} cannot be opened "
            f"({reason}); start an X server, unset DISPLAY (the env then runs headless) or "
            "use render_mode='rgb_array'"
        )
    return True


def _x_display_error(display: str) -> str | None:
    """Why ``display`` cannot be opened with Xlib, or ``None`` if it can."""
    import ctypes.util

    name = ctypes.util.find_library("X11")
    if name is None:
        return "libX11 is not installed"
    try:
        xlib = ctypes.CDLL(name)
    except OSError as exc:
        return f"libX11 cannot be loaded: {exc}"
    xlib.XOpenDisplay.restype = ctypes.c_void_p
    xlib.XOpenDisplay.argtypes = [ctypes.c_char_p]
    handle = xlib.XOpenDisplay(display.encode())
    if not handle:
        return "no X server answers there"
    xlib.XCloseDisplay.argtypes = [ctypes.c_void_p]
    xlib.XCloseDisplay(handle)
    return None


with silenced_c_output():  # the import itself prints a build banner from C
    import pybullet
    from pybullet_utils.bullet_client import BulletClient


#: A point, a direction, extents or a colour: a sequence of floats or an array.
Vector = Sequence[float] | np.ndarray


@dataclass(frozen=True)
class Camera:
    """An explicit camera for :meth:`BulletSim.render`.

    Parameters
    ----------
    target : (3,) sequence of float
        Point looked at, world frame (m).
    distance : float
        Distance from the target (m).
    yaw, pitch : float
        Camera yaw and pitch (degrees, pybullet's convention).
    fov : float
        Vertical field of view (degrees).
    width, height : int
        Frame size in pixels.
    near, far : float
        Clipping planes (m).
    """

    target: tuple[float, float, float] = (0.5, 0.0, 0.4)
    distance: float = 1.6
    yaw: float = 50.0
    pitch: float = -25.0
    fov: float = 50.0
    width: int = 320
    height: int = 240
    near: float = 0.05
    far: float = 10.0


class BulletSim:
    """A private pybullet world: named bodies, state snapshots, stepping and rendering.

    Parameters
    ----------
    render_mode : {None, "rgb_array", "human"}
        ``"human"`` connects a GUI window when a display is available (``DISPLAY`` or
        ``WAYLAND_DISPLAY`` set, or not Linux) and falls back to ``DIRECT`` otherwise
        (:attr:`gui` tells which); anything else connects ``DIRECT`` (headless;
        ``"rgb_array"`` frames come from the TinyRenderer).
    timestep : float
        Physics time step in seconds (default 1/240 s, pybullet's default).
    gravity : (3,) sequence of float
        Gravity in m/s^2.
    camera : Camera, optional
        Camera used by :meth:`render`.

    Attributes
    ----------
    client : BulletClient
        The private client. Every pybullet call of the owner goes through it
        (``sim.client.calculateJacobian(...)``) so that it reaches this world only.
    bodies : dict[str, int]
        Body ids by name.
    timestep : float
        Physics time step (s).
    gui : bool
        Whether a GUI window is connected.

    Notes
    -----
    ``deterministicOverlappingPairs=1`` makes the broad-phase pair order, and
    therefore the contact solver, independent of insertion history, so that a
    restored state followed by the same torques gives bit-identical results.
    """

    def __init__(
        self,
        render_mode: str | None = None,
        *,
        timestep: float = 1.0 / 240.0,
        gravity: Vector = (0.0, 0.0, -9.81),
        camera: Camera | None = None,
    ) -> None:
        if render_mode not in (None, "rgb_array", "human"):
            raise ValueError(
                f"render_mode must be None, 'rgb_array' or 'human', got {render_mode!r}"
            )
        if not (np.isfinite(timestep) and timestep > 0):
            raise ValueError(f"timestep must be a positive finite number, got {timestep!r}")
        self.render_mode = render_mode
        self.timestep = float(timestep)
        self.camera = camera if camera is not None else Camera()
        self.bodies: dict[str, int] = {}
        self._states: dict[str, int] = {}
        # Without a display pybullet's GUI connection blocks forever (observed on Linux
        # with no X server); "human" then degrades to a headless DIRECT connection, so
        # that code and checkers that open every declared render mode keep working.
        self.gui = render_mode == "human" and _display_available()
        connection = pybullet.GUI if self.gui else pybullet.DIRECT
        with silenced_c_output():
            self.client: BulletClient | None = BulletClient(connection_mode=connection)
        c = self.client
        if self.gui:
            c.configureDebugVisualizer(c.COV_ENABLE_GUI, 0)
        c.setTimeStep(self.timestep)
        c.setGravity(*map(float, gravity))
        c.setPhysicsEngineParameter(deterministicOverlappingPairs=1)
        # Bound once: BulletClient.__getattr__ builds a partial on every attribute access.
        self._step_simulation = c.stepSimulation
        #: One physics step with no checks (:meth:`step` checks that the sim is open): the
        #: per-tick call of an env that checked it at the start of its ``step``.
        self.step_once = self._step_simulation

    # ------------------------------------------------------------------ bodies
    def load_urdf(
        self,
        name: str,
        file_name: str,
        *,
        base_position: Vector = (0.0, 0.0, 0.0),
        base_orientation: Vector = (0.0, 0.0, 0.0, 1.0),
        fixed_base: bool = True,
        flags: int = 0,
        scaling: float = 1.0,
    ) -> int:
        """Load a URDF once and remember it as ``name``; returns its body id.

        ``file_name`` may be absolute or relative to ``pybullet_data``.
        """
        self._check_name(name)
        if not os.path.isabs(file_name):
            import pybullet_data

            file_name = os.path.join(pybullet_data.getDataPath(), file_name)
        if not os.path.isfile(file_name):
            raise FileNotFoundError(f"URDF file not found: {file_name}")
        with silenced_c_output():
            body = self.bullet.loadURDF(
                file_name,
                basePosition=list(map(float, base_position)),
                baseOrientation=list(map(float, base_orientation)),
                useFixedBase=bool(fixed_base),
                flags=int(flags),
                globalScaling=float(scaling),
            )
        if body < 0:
            raise RuntimeError(f"pybullet could not load {file_name}")
        self.bodies[name] = body
        return body

    def create_box(
        self,
        name: str,
        half_extents: Vector,
        *,
        position: Vector,
        orientation: Vector = (0.0, 0.0, 0.0, 1.0),
        mass: float = 0.0,
        rgba: Vector = (0.9, 0.9, 0.9, 1.0),
        collision: bool = True,
    ) -> int:
        """Create a box body (static when ``mass == 0``); returns its body id."""
        c = self.bullet
        he = list(map(float, half_extents))
        visual = c.createVisualShape(c.GEOM_BOX, halfExtents=he, rgbaColor=list(rgba))
        shape = c.createCollisionShape(c.GEOM_BOX, halfExtents=he) if collision else -1
        return self._multibody(name, mass, shape, visual, position, orientation)

    def create_sphere(
        self,
        name: str,
        radius: float,
        *,
        position: Vector,
        mass: float = 0.0,
        rgba: Vector = (0.2, 0.4, 0.9, 1.0),
        collision: bool = True,
    ) -> int:
        """Create a sphere body (static when ``mass == 0``); returns its body id."""
        c = self.bullet
        r = float(radius)
        if r >= 0.05:
            # pybullet's own sphere visual is a coarse polyhedron (a few cm off the true
            # surface at this size); a UV-sphere mesh makes contact on it look right.
            vertices, indices = _uv_sphere(r, 24, 48)
            visual = c.createVisualShape(
                c.GEOM_MESH, vertices=vertices, indices=indices, rgbaColor=list(rgba)
            )
        else:
            visual = c.createVisualShape(c.GEOM_SPHERE, radius=r, rgbaColor=list(rgba))
        shape = c.createCollisionShape(c.GEOM_SPHERE, radius=r) if collision else -1
        return self._multibody(name, mass, shape, visual, position, (0.0, 0.0, 0.0, 1.0))

    def body(self, name: str) -> int:
        """The body id registered as ``name``."""
        try:
            return self.bodies[name]
        except KeyError:
            raise KeyError(f"no body named {name!r}; known: {sorted(self.bodies)}") from None

    def set_base_position(self, name: str, position: Vector) -> None:
        """Move body ``name``'s base to ``position`` (m, world), keeping its orientation."""
        c = self.bullet
        body = self.body(name)
        orientation = c.getBasePositionAndOrientation(body)[1]
        c.resetBasePositionAndOrientation(body, list(map(float, position)), orientation)

    def base_position(self, name: str) -> np.ndarray:
        """World position (3,) of body ``name``'s base (m)."""
        return np.array(self.bullet.getBasePositionAndOrientation(self.body(name))[0])

    def apply_force(
        self, name: str, link: int, force: np.ndarray, position: Vector | None = None
    ) -> None:
        """Apply ``force`` (3,) (N, world frame) to ``link`` of body ``name`` for the next step.

        ``position`` is the world point (m); default the link's centre of mass (``link = -1``:
        the base). pybullet clears external forces after every step.
        """
        c = self.bullet
        body = self.body(name)
        if position is not None:
            point = list(position)
        elif link == -1:
            point = list(c.getBasePositionAndOrientation(body)[0])
        else:
            point = list(c.getLinkState(body, link)[0])
        c.applyExternalForce(body, link, list(map(float, force)), point, c.WORLD_FRAME)

    # ------------------------------------------------------------ state, time
    def save_state(self, key: str = "initial") -> int:
        """Snapshot the whole world in memory under ``key`` (replacing an older one).

        Collision detection is run first, so that the snapshot is taken with the contact
        manifolds of its own poses, as every :meth:`restore_state` leaves them.
        """
        c = self.bullet
        c.performCollisionDetection()
        if key in self._states:
            c.removeState(self._states[key])
        self._states[key] = c.saveState()
        return self._states[key]

    def restore_state(self, key: str = "initial") -> None:
        """Restore the snapshot saved under ``key`` (positions, velocities, contacts).

        ``restoreState`` leaves the contact manifolds (and their warm-start impulses) of
        the state before it in the collision world: an episode reset one step after
        touching the ball would start with the previous episode's contacts and diverge
        from a fresh one (0.036 rad/s on a joint velocity after one step). Collision
        detection is therefore run on the restored poses, which drops every manifold
        whose bodies no longer touch, and the world is as :meth:`save_state` left it.
        """
        if key not in self._states:
            raise KeyError(f"no saved state {key!r}; call save_state({key!r}) first")
        self.bullet.restoreState(stateId=self._states[key])
        self.bullet.performCollisionDetection()

    def step(self, n: int = 1) -> None:
        """Advance the physics by ``n`` time steps."""
        if self.client is None:
            raise RuntimeError("the simulation is closed")
        step = self._step_simulation
        if n == 1:
            step()
            return
        for _ in range(int(n)):
            step()

    # --------------------------------------------------------------- render
    def render(self, camera: Camera | None = None) -> np.ndarray:
        """An RGB frame ``(height, width, 3)`` uint8 from the TinyRenderer (works headless)."""
        cam = camera if camera is not None else self.camera
        c = self.bullet
        view = c.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=list(cam.target),
            distance=cam.distance,
            yaw=cam.yaw,
            pitch=cam.pitch,
            roll=0.0,
            upAxisIndex=2,
        )
        proj = c.computeProjectionMatrixFOV(
            fov=cam.fov, aspect=cam.width / cam.height, nearVal=cam.near, farVal=cam.far
        )
        _, _, rgba, _, _ = c.getCameraImage(
            width=cam.width,
            height=cam.height,
            viewMatrix=view,
            projectionMatrix=proj,
            renderer=c.ER_TINY_RENDERER,
        )
        frame = np.asarray(rgba, dtype=np.uint8).reshape(cam.height, cam.width, 4)
        return np.ascontiguousarray(frame[..., :3])

    # ---------------------------------------------------------------- close
    @property
    def closed(self) -> bool:
        return self.client is None

    def close(self) -> None:
        """Disconnect the client; calling it again does nothing."""
        if self.client is None:
            return
        with contextlib.suppress(Exception):
            self.client.disconnect()
        self.client = None
        self.bodies.clear()
        self._states.clear()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):
            self.close()

    # -------------------------------------------------------------- helpers
    @property
    def bullet(self) -> BulletClient:
        """The open client (:attr:`client`; ``RuntimeError`` once closed)."""
        if self.client is None:
            raise RuntimeError("the simulation is closed")
        return self.client

    def _check_name(self, name: str) -> None:
        if not isinstance(name, str) or not name:
            raise TypeError(f"body name must be a non-empty string, got {name!r}")
        if name in self.bodies:
            raise ValueError(f"a body named {name!r} already exists")

    def _multibody(self, name, mass, shape, visual, position, orientation) -> int:
        self._check_name(name)
        body = self.bullet.createMultiBody(
            baseMass=float(mass),
            baseCollisionShapeIndex=shape,
            baseVisualShapeIndex=visual,
            basePosition=list(map(float, position)),
            baseOrientation=list(map(float, orientation)),
        )
        self.bodies[name] = body
        return body


def _uv_sphere(radius: float, n_lat: int, n_lon: int) -> tuple[list, list]:
    """Vertices and counter-clockwise triangle indices of a UV sphere."""
    theta = np.linspace(0.0, np.pi, n_lat + 1)
    phi = np.linspace(0.0, 2.0 * np.pi, n_lon, endpoint=False)
    th, ph = np.meshgrid(theta, phi, indexing="ij")
    verts = radius * np.stack(
        [np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], axis=-1
    ).reshape(-1, 3)
    idx = []
    for i in range(n_lat):
        for j in range(n_lon):
            a, b = i * n_lon + j, i * n_lon + (j + 1) % n_lon
            c, d = a + n_lon, b + n_lon
            idx += [a, c, b, b, c, d]
    return verts.tolist(), idx
