"""The options of a :class:`~spil.envs.core.env.RobotTaskEnv`, as frozen dataclasses.

:class:`EnvConfig` holds everything an env takes besides its robot, its task and its render
mode; :class:`CameraOptions` the camera arguments of ``rgb_array`` frames (panda-gym's
names). Both validate their fields when they are built, with errors naming the field, so
that a bad value is refused where it enters. ``gym.make`` takes the same options as flat
keyword arguments (``gym.make("spil/KukaWriting-v0", action_type="joint_tanh",
render_width=640)``): :meth:`EnvConfig.from_options` maps them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from spil._util.checks import check_positive
from spil.envs.core.actions import ACTION_TYPES
from spil.envs.core.backend import BACKENDS
from spil.envs.core.control import PassiveDSGains
from spil.envs.core.priors import ViaPoint, ViaPointSpec, parse_via_points
from spil.envs.core.sim import Camera
from spil.envs.core.task import RewardWeights

MAX_DURATION = 300.0  # s: an episode's track is ~0.3 kB/step and its estimator call ~2 kB/step
MIN_CONTROL_HZ = 1.0  # Hz: at most physics_hz physics ticks per step
MIN_PHYSICS_HZ, MAX_PHYSICS_HZ = 60.0, 2000.0  # Hz: stable contact ... cost of a second
MAX_RENDER_PIXELS = 4096  # per side
DEFAULT_CONTROL_HZ = 120.0  # Hz, agent rate (and frame rate of rendered episodes)
#: ``EnvConfig.prior``'s default: the task's prior drives the tool (the residual mode);
#: ``prior=None`` switches it off (the from-scratch mode, :mod:`spil.envs.core.actions`).
TASK_PRIOR = "task"

ViaPointsLike = ViaPointSpec | tuple | dict | Sequence[ViaPointSpec | tuple | dict] | None


def bounded(value: object, name: str, low: float, high: float, *, open_low: bool = False) -> float:
    """``value`` as a float in ``[low, high]`` (``(low, high]`` if ``open_low``)."""
    v = check_positive(value, name, allow_zero=True)
    if v > high or v < low or (open_low and v == low):
        left = "(" if open_low else "["
        raise ValueError(f"{name} must lie in {left}{low:g}, {high:g}], got {value!r}")
    return v


def substeps(physics_hz: float, control_hz: object) -> tuple[float, int]:
    """``control_hz`` checked against ``physics_hz``, and the physics ticks per step."""
    hz = bounded(control_hz, "control_hz", MIN_CONTROL_HZ, physics_hz)
    ratio = physics_hz / hz
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ValueError(f"physics_hz ({physics_hz}) must be a multiple of control_hz ({hz})")
    return hz, int(round(ratio))


def check_prior(prior: object) -> bool:
    """Whether ``prior`` (an env's ``prior`` argument) switches the prior on: ``"task"``
    (the residual mode) or ``None`` (the from-scratch mode); anything else is refused."""
    if prior is None:
        return False
    if isinstance(prior, str) and prior == TASK_PRIOR:
        return True
    raise ValueError(f"prior must be {TASK_PRIOR!r} or None (switched off), got {prior!r}")


@dataclass(frozen=True)
class CameraOptions:
    """Camera of ``rgb_array`` frames, in panda-gym's names; ``None`` keeps the task's.

    Attributes
    ----------
    render_width, render_height : int, optional
        Frame size in pixels, ``1..4096``.
    render_target_position : (3,) tuple of float, optional
        Point looked at (m, world frame).
    render_distance : float, optional
        Camera distance to the target (m, positive).
    render_yaw, render_pitch : float, optional
        Degrees, pybullet's convention; the pitch lies in ``(-90, 90)``.
    """

    render_width: int | None = None
    render_height: int | None = None
    render_target_position: tuple[float, float, float] | None = None
    render_distance: float | None = None
    render_yaw: float | None = None
    render_pitch: float | None = None

    def __post_init__(self) -> None:
        for name in ("render_width", "render_height"):
            value = getattr(self, name)
            if value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise TypeError(f"{name} must be an int, got {value!r}")
            if not 1 <= value <= MAX_RENDER_PIXELS:
                raise ValueError(f"{name} must lie in [1, {MAX_RENDER_PIXELS}], got {value}")
            object.__setattr__(self, name, int(value))
        target = self.render_target_position
        if target is not None:
            t = np.asarray(target, dtype=float)
            if t.shape != (3,) or not np.all(np.isfinite(t)):
                raise ValueError(f"render_target_position must be 3 finite numbers, got {target!r}")
            object.__setattr__(self, "render_target_position", tuple(float(v) for v in t))
        distance = self.render_distance
        if distance is not None and not (math.isfinite(distance) and distance > 0):
            raise ValueError(f"render_distance must be positive and finite, got {distance!r}")
        if self.render_yaw is not None and not math.isfinite(self.render_yaw):
            raise ValueError(f"render_yaw must be finite, got {self.render_yaw!r}")
        pitch = self.render_pitch
        if pitch is not None and not (math.isfinite(pitch) and -90.0 < pitch < 90.0):
            raise ValueError(f"render_pitch must lie in (-90, 90) degrees, got {pitch!r}")

    def apply(self, default: Camera) -> Camera:
        """``default`` with the given options replaced."""
        names = {
            "render_width": "width",
            "render_height": "height",
            "render_target_position": "target",
            "render_distance": "distance",
            "render_yaw": "yaw",
            "render_pitch": "pitch",
        }
        given = {names[f.name]: getattr(self, f.name) for f in fields(self)}
        return replace(default, **{k: v for k, v in given.items() if v is not None})


CAMERA_ARGUMENTS = tuple(f.name for f in fields(CameraOptions))


@dataclass(frozen=True)
class EnvConfig:
    """The options of a :class:`~spil.envs.core.env.RobotTaskEnv` (its module docstring
    says what they do).

    Attributes
    ----------
    action_type : {"cartesian_residual", "joint_tanh"}
        :mod:`spil.envs.core.actions`.
    duration : float, optional
        Episode duration (s) in ``(0, 300]``; default the task's.
    control_hz : float
        Agent rate (Hz), in ``[1, physics_hz]``; ``physics_hz`` must be a multiple of it.
    physics_hz : float
        Physics and torque rate (Hz), in ``[60, 2000]``.
    via_points : optional
        Default via-points of every episode (``reset(options={"via_points": ...})``
        overrides them), in the forms of :func:`spil.envs.core.priors.parse_via_points`;
        kept as the parsed tuple (times within ``duration``, else within 300 s; the env
        checks them against the task's duration).
    gains : PassiveDSGains
        Of the passive DS controller (``"cartesian_residual"``); ``None`` gives the default.
    push_speed : float
        Constant desired speed into the surface (m/s, ``>= 0``).
    max_residual_speed : float
        Residual velocity of a full ``"cartesian_residual"`` action (m/s, ``> 0``).
    reward_weights : RewardWeights
        Of the task's reward; ``None`` gives the default.
    backend : {"auto", "compiled", "python"}
        The tick backend (:mod:`spil.envs.core.backend`).
    camera : CameraOptions
        Camera of ``rgb_array`` frames.
    prior : {"task", None}
        ``"task"`` (default): the action modifies what the task's prior asks of the arm
        (the residual mode); ``None``: the prior is switched off and the action alone
        drives the tool through the same action type (the from-scratch mode,
        :meth:`spil.envs.core.actions.ActionType.prior_off`). The task (its observation,
        reward and success test, which read the prior) is the same in both.
    """

    action_type: str = "cartesian_residual"
    duration: float | None = None
    control_hz: float = DEFAULT_CONTROL_HZ
    physics_hz: float = 240.0
    via_points: tuple[ViaPoint, ...] | None = None
    gains: PassiveDSGains = field(default_factory=PassiveDSGains)
    push_speed: float = 0.01
    max_residual_speed: float = 0.05
    reward_weights: RewardWeights = field(default_factory=RewardWeights)
    backend: str = "auto"
    camera: CameraOptions = field(default_factory=CameraOptions)
    prior: str | None = TASK_PRIOR

    def __post_init__(self) -> None:
        if self.action_type not in ACTION_TYPES:
            raise ValueError(
                f"action_type must be one of {list(ACTION_TYPES)}, got {self.action_type!r}"
            )
        self._set(
            "physics_hz", bounded(self.physics_hz, "physics_hz", MIN_PHYSICS_HZ, MAX_PHYSICS_HZ)
        )
        self._set("control_hz", substeps(self.physics_hz, self.control_hz)[0])
        if self.duration is not None:
            self._set(
                "duration", bounded(self.duration, "duration", 0.0, MAX_DURATION, open_low=True)
            )
        if self.via_points is not None:
            window = MAX_DURATION if self.duration is None else self.duration
            self._set("via_points", parse_via_points(self.via_points, window) or None)
        for name, kind in (("gains", PassiveDSGains), ("reward_weights", RewardWeights)):
            value = getattr(self, name)
            if value is None:
                self._set(name, kind())
            elif not isinstance(value, kind):
                raise TypeError(f"{name} must be a {kind.__name__}, got {type(value).__name__}")
        self._set("push_speed", check_positive(self.push_speed, "push_speed", allow_zero=True))
        self._set(
            "max_residual_speed", check_positive(self.max_residual_speed, "max_residual_speed")
        )
        if not isinstance(self.backend, str) or self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {list(BACKENDS)}, got {self.backend!r}")
        if not isinstance(self.camera, CameraOptions):
            raise TypeError(f"camera must be a CameraOptions, got {type(self.camera).__name__}")
        check_prior(self.prior)

    def _set(self, name: str, value: Any) -> None:
        object.__setattr__(self, name, value)

    @classmethod
    def option_names(cls) -> tuple[str, ...]:
        """The flat option names :meth:`from_options` takes (the fields, with the camera's
        own instead of ``camera``)."""
        return tuple(f.name for f in fields(cls) if f.name != "camera") + CAMERA_ARGUMENTS

    @classmethod
    def from_options(cls, **options: Any) -> EnvConfig:
        """The config of flat options (``gym.make``'s keyword arguments): the fields of
        this class and of :class:`CameraOptions`; an unknown name is a ``TypeError``.

        Parameters
        ----------
        **options
            Any of :meth:`option_names`.
        """
        unknown = sorted(set(options) - set(cls.option_names()))
        if unknown:
            raise TypeError(
                f"unknown env options {unknown}; expected some of {list(cls.option_names())}"
            )
        camera = {k: options.pop(k) for k in CAMERA_ARGUMENTS if k in options}
        return cls(**options, camera=CameraOptions(**camera))
