"""One float64 array holding what pybullet reports of an arm at a physics tick.

The compiled ticks (:mod:`spil.envs.core._tick_kernels`) read the arm's state, tool link
pose, Jacobian, mass matrix and bias from one flat array instead of pybullet's nested
tuples: passing a nested tuple to a compiled function costs numba a type inspection and a
conversion per float at every call (about 6 us a tick for a 7-joint arm), while
:meth:`struct.Struct.pack_into` writes the same floats into a preallocated array in a
quarter of that. :class:`ReadingLayout` gives the offsets; :func:`packer` builds the
packing functions.

Layout for ``n`` joints (``ReadingLayout(n)``)::

    [q (n), q_dot (n), link position (3), link quaternion (4),
     Jacobian rows (6 n: linear rows, then angular rows), mass matrix (n n, row by row),
     bias torques (n)]
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field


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


def packer(offset: int, blocks: Sequence[tuple[int, int]]) -> Callable[..., None]:
    """``pack(buffer, *args)``: the floats of ``args`` written into ``buffer`` from ``offset``.

    Parameters
    ----------
    offset : int
        Index of the first float written (a :class:`ReadingLayout` offset).
    blocks : sequence of (rows, length)
        One entry per argument: ``(0, length)`` for a flat sequence of ``length`` floats,
        ``(rows, length)`` for ``rows`` rows of ``length`` floats each (a nested tuple, as
        pybullet returns matrices). An argument of another length makes the call raise
        ``struct.error``.

    Notes
    -----
    The call unpacks every row into one argument list (``*a[0], *a[1], ...``), written out
    as source once per block structure: iterating a chain of rows costs about twice as
    much per call.
    """
    offset = int(offset)
    if offset < 0:
        raise ValueError(f"offset must be >= 0, got {offset!r}")
    names = [f"a{i}" for i in range(len(blocks))]
    parts: list[str] = []
    count = 0
    for name, (rows, length) in zip(names, blocks):
        rows, length = int(rows), int(length)
        if rows < 0 or length < 1:
            raise ValueError(f"blocks must be (rows >= 0, length >= 1) pairs, got {list(blocks)}")
        parts.extend([f"*{name}"] if rows == 0 else [f"*{name}[{j}]" for j in range(rows)])
        count += max(rows, 1) * length
    pack = struct.Struct(f"{count}d").pack_into
    source = f"lambda buffer, {', '.join(names)}: pack(buffer, {8 * offset}, {', '.join(parts)})"
    return eval(source, {"pack": pack})  # noqa: S307  (the source is built above from ints)


def joint_columns(n: int) -> Callable[[Sequence], tuple[list[float], list[float]]]:
    """``columns(states) -> (q, q_dot)``: the positions and velocities (lists of ``n``
    floats) of a ``getJointStates`` result, each entry ``(position, velocity, reaction
    forces, applied torque)``.

    Written out as source for ``n`` (``[s[0][0], s[1][0], ...]``): half the cost of two
    list comprehensions, which pay for a frame and an iterator each.
    """
    n = int(n)
    if n < 1:
        raise ValueError(f"n must be a positive number of joints, got {n!r}")
    q = ", ".join(f"s[{i}][0]" for i in range(n))
    dq = ", ".join(f"s[{i}][1]" for i in range(n))
    return eval(f"lambda s: ([{q}], [{dq}])", {})  # noqa: S307  (the source is built from ints)


def work_size(n: int) -> int:
    """Floats of scratch space the compiled ticks (:mod:`spil.envs.core._tick_kernels`)
    need for an arm of ``n`` joints: the owner allocates it once and passes it at every
    tick, so that a tick allocates nothing."""
    return 256 + 32 * n + 8 * n * n
