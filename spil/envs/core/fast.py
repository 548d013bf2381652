"""Compiled physics ticks for the KUKA envs (optional numba acceleration).

With numba installed (the ``fast`` extra) the control of a physics tick, from the
pybullet readings to the torque sent, runs as one compiled call
(:mod:`spil.envs.core._tick_kernels`): the tool point and the surface geometry
(:mod:`spil.envs.core.geometry`), the passive DS controller or the joint servo, then the
joint-limit guard (its brake included). So does the end of a step: observation, reward
figures and joint-limit margins from the step's last reading. The robot packs what
pybullet returns into one float64 array first (:mod:`spil.envs.core.readings`). A task
without a :meth:`~spil.envs.core.task.SurfaceTask.compiled_geometry` keeps the compiled
ticks (its normal and orientation are computed in Python) and ends its steps in numpy.
Without numba, with ``SPIL_DISABLE_NUMBA=1`` or with
:data:`USE_NUMBA` set to ``False``, the numpy classes
(:class:`~spil.envs.core.control.PassiveDSController`,
:class:`~spil.envs.core.control.JointServoController`,
:class:`~spil.envs.core.limits.JointLimitGuard`) run instead; they are the twins the
compiled ticks are tested against (equal to rounding), and the state both paths read and
write lives in the same arrays, so a run may switch between them at any tick.

numba is imported on the first ``step`` of an env, not at construction or reset (about
0.7 s, plus loading the cached kernels; compiling them once per installation takes a few
seconds more).
"""

from __future__ import annotations

from types import ModuleType

from spil._util.compiled import NUMBA_ALLOWED, load_compiled

#: Use the compiled ticks when numba is available (default: unless ``SPIL_DISABLE_NUMBA``).
USE_NUMBA = NUMBA_ALLOWED


_LOADED: list[ModuleType | None] = []  # the module (or None: numba failed), once tried


def _load() -> ModuleType | None:
    if not _LOADED:
        _LOADED.append(load_compiled("spil.envs.core._tick_kernels", "the numpy ticks"))
    return _LOADED[0]


def kernels() -> ModuleType | None:
    """The compiled-tick module, or ``None`` when the numpy path is to run (called at every
    step: a list read once loaded)."""
    if not USE_NUMBA:
        return None
    return _LOADED[0] if _LOADED else _load()
