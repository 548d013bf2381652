"""One float64 array holding what pybullet reports of an arm at a physics tick.

Both tick backends (:mod:`spil.envs.core.backend`) read the arm's state, tool link pose,
Jacobian, mass matrix and bias from this array: it is the one way the envs read the robot
(:meth:`spil.envs.core.robot.ArmRobot.read_dynamics` and its siblings fill it). The
compiled ticks take it as it is; the numpy ticks take copies of its blocks
(:meth:`Reading.arrays`). Passing pybullet's nested tuples to a compiled function instead
would cost numba a type inspection and a conversion per float at every call (about 6 us a
tick for a 7-joint arm), while :meth:`struct.Struct.pack_into` writes the same floats into
the preallocated array in a quarter of that.

Layout for ``n`` joints (:class:`ReadingLayout`)::

    [q (n), q_dot (n), link position (3), link quaternion (4),
     Jacobian rows (6 n: linear rows, then angular rows), mass matrix (n n, row by row),
     bias torques (n)]
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import chain

import numpy as np

_rows = chain.from_iterable  # the floats of a matrix given as rows, in order


@dataclass(frozen=True)
class ReadingLayout:
    """Offsets of the blocks of a reading array for an arm of ``n`` joints."""

    n: int
    q: int = field(init=False)
    dq: int = field(init=False)
    position: int = field(init=False)
    quaternion: int = field(init=False)
    jacobian: int = field(init=False)
    mass: int = field(init=False)
    bias: int = field(init=False)
    size: int = field(init=False)

    def __post_init__(self) -> None:
        n = int(self.n)
        if n < 1:
            raise ValueError(f"n must be a positive number of joints, got {self.n!r}")
        offsets = {"q": 0, "dq": n, "position": 2 * n, "quaternion": 2 * n + 3}
        offsets["jacobian"] = 2 * n + 7
        offsets["mass"] = offsets["jacobian"] + 6 * n
        offsets["bias"] = offsets["mass"] + n * n
        offsets["size"] = offsets["bias"] + n
        for name, value in offsets.items():
            object.__setattr__(self, name, value)


class Reading:
    """The reading array of an arm of ``n`` joints, the packing of pybullet's results into
    it, and views of its blocks.

    Each ``pack_*`` method takes what the pybullet calls return (sequences of floats; the
    Jacobian's and the mass matrix's rows as sequences of rows) and writes it at its
    :class:`ReadingLayout` offsets; an argument of another length makes it raise
    ``struct.error``. The Jacobian's linear and angular parts are three rows each whatever
    ``n``, so they are unpacked row by row; the mass matrix's ``n`` rows are chained.

    Attributes
    ----------
    layout : ReadingLayout
    array : ndarray (layout.size,)
        The float64 array (a view of a ``bytearray``: ``pack_into`` writes into a
        bytearray several times faster than into an ndarray's buffer).
    q, dq, position, quaternion, bias : ndarray
        Views of the blocks, ``(n,)``, ``(n,)``, ``(3,)``, ``(4,)``, ``(n,)``.
    jacobian, mass : ndarray
        Views ``(6, n)`` and ``(n, n)``.
    """

    def __init__(self, n: int) -> None:
        self.layout = lay = ReadingLayout(n)
        n = lay.n
        self._bytes = bytearray(8 * lay.size)
        self.array = a = np.frombuffer(self._bytes)
        self._joints = struct.Struct(f"{2 * n}d").pack_into
        self._pose = struct.Struct(f"{2 * n + 7}d").pack_into
        self._jacobian = struct.Struct(f"{6 * n}d").pack_into
        self._mass_bias = struct.Struct(f"{n * n + n}d").pack_into
        self._dynamics = struct.Struct(f"{lay.size}d").pack_into
        self._mass_offset, self._jacobian_offset = 8 * lay.mass, 8 * lay.jacobian
        self.q, self.dq = a[lay.q : lay.q + n], a[lay.dq : lay.dq + n]
        self.position = a[lay.position : lay.position + 3]
        self.quaternion = a[lay.quaternion : lay.quaternion + 4]
        self.jacobian = a[lay.jacobian : lay.mass].reshape(6, n)
        self.mass = a[lay.mass : lay.bias].reshape(n, n)
        self.bias = a[lay.bias : lay.bias + n]

    def pack_joints(self, q: Sequence[float], dq: Sequence[float]) -> None:
        """Write the joint positions and velocities."""
        self._joints(self._bytes, 0, *q, *dq)

    def pack_pose(
        self, q: Sequence[float], dq: Sequence[float], position: Sequence, quaternion: Sequence
    ) -> None:
        """Write the joint state and the tool link's pose."""
        self._pose(self._bytes, 0, *q, *dq, *position, *quaternion)

    def pack_jacobian(
        self, linear: Sequence[Sequence[float]], angular: Sequence[Sequence[float]]
    ) -> None:
        """Write the Jacobian (its 3 linear rows, then its 3 angular rows)."""
        l0, l1, l2 = linear
        a0, a1, a2 = angular
        self._jacobian(self._bytes, self._jacobian_offset, *l0, *l1, *l2, *a0, *a1, *a2)

    def pack_mass_bias(self, mass: Sequence[Sequence[float]], bias: Sequence[float]) -> None:
        """Write the mass matrix (``n`` rows) and the bias torques."""
        self._mass_bias(self._bytes, self._mass_offset, *_rows(mass), *bias)

    def pack_dynamics(
        self,
        q: Sequence[float],
        dq: Sequence[float],
        position: Sequence,
        quaternion: Sequence,
        linear: Sequence[Sequence[float]],
        angular: Sequence[Sequence[float]],
        mass: Sequence[Sequence[float]],
        bias: Sequence[float],
    ) -> None:
        """Write every block in one call (the pose, :meth:`pack_jacobian`, then
        :meth:`pack_mass_bias`)."""
        l0, l1, l2 = linear
        a0, a1, a2 = angular
        self._dynamics(
            self._bytes, 0, *q, *dq, *position, *quaternion,
            *l0, *l1, *l2, *a0, *a1, *a2, *_rows(mass), *bias,
        )  # fmt: skip

    def arrays(self) -> tuple[np.ndarray, ...]:
        """Copies of ``q, q_dot, link position, link quaternion, J, M, b`` (what the numpy
        ticks compute with)."""
        return (
            self.q.copy(),
            self.dq.copy(),
            self.position.copy(),
            self.quaternion.copy(),
            self.jacobian.copy(),
            self.mass.copy(),
            self.bias.copy(),
        )


def work_size(n: int) -> int:
    """Floats of scratch space the compiled ticks (:mod:`spil.envs.core._tick_kernels`)
    need for an arm of ``n`` joints: the owner allocates it once and passes it at every
    tick, so that a tick allocates nothing."""
    return 256 + 32 * n + 8 * n * n
