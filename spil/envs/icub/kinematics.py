"""Position kinematics of a serial chain read from a URDF, in numpy.

pybullet's ``calculateJacobian`` and ``getLinkState`` cost tens of microseconds
per call and need the joint states set first; the sequencing rollout evaluates
forward kinematics and the hand Jacobian several times per control step, so
the 7-joint chain is evaluated here from the joint origins and axes of the
URDF (read once). ``tests/test_icub_robot.py`` checks it against pybullet.

Joints of the chain that are not active are frozen at given positions and
folded into constant transforms.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from spil._util.checks import as_float_array

# _LEVI_CIVITA[3 j + k, l] = eps_ljk, so (a r^T).ravel() @ _LEVI_CIVITA = a x r.
_LEVI_CIVITA = np.zeros((9, 3))
for _l, _j, _k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
    _LEVI_CIVITA[3 * _j + _k, _l] = 1.0
    _LEVI_CIVITA[3 * _k + _j, _l] = -1.0


def rpy_matrix(rpy: Sequence[float]) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw rotation ``R = Rz(yaw) Ry(pitch) Rx(roll)``, shape (3, 3)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation by ``angle`` about the unit ``axis`` (Rodrigues), shape (3, 3)."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


@dataclass(frozen=True)
class JointSpec:
    """One URDF joint: name, type, origin in the parent frame, unit axis and limits."""

    name: str
    kind: str
    translation: np.ndarray
    rotation: np.ndarray
    axis: np.ndarray
    lower: float
    upper: float


def _floats(element, key: str) -> list[float]:
    if element is None:
        return [0.0, 0.0, 0.0]
    return [float(v) for v in element.get(key, "0 0 0").split()]


def read_urdf_chain(urdf_path: str | Path, base_link: str, tip_link: str) -> list[JointSpec]:
    """Joints from ``base_link`` to ``tip_link`` in kinematic order (base first)."""
    root = ET.parse(str(urdf_path)).getroot()
    by_child = {}
    for joint in root.findall("joint"):
        child = joint.find("child")
        if child is None:
            raise ValueError(f"joint {joint.get('name')!r} of {urdf_path} has no child link")
        by_child[child.get("link")] = joint
    chain = []
    link = tip_link
    while link != base_link:
        if link not in by_child:
            raise ValueError(f"no joint chain from {base_link!r} to {tip_link!r} in {urdf_path}")
        joint = by_child[link]
        origin = joint.find("origin")
        xyz = _floats(origin, "xyz")
        rpy = _floats(origin, "rpy")
        axis_el = joint.find("axis")
        axis = (
            np.array([1.0, 0.0, 0.0])
            if axis_el is None
            else np.array([float(v) for v in axis_el.get("xyz").split()])
        )
        axis = axis / np.linalg.norm(axis)
        limit = joint.find("limit")
        lower = -np.inf if limit is None else float(limit.get("lower", "-inf"))
        upper = np.inf if limit is None else float(limit.get("upper", "inf"))
        chain.append(
            JointSpec(
                name=joint.get("name"),
                kind=joint.get("type"),
                translation=np.array(xyz),
                rotation=rpy_matrix(rpy),
                axis=axis,
                lower=lower,
                upper=upper,
            )
        )
        link = joint.find("parent").get("link")
    return chain[::-1]


class SerialChainKinematics:
    """Tip position and positional Jacobian of the active joints of a URDF chain.

    Parameters
    ----------
    chain : list of JointSpec
        Joints from the base link to the tip link (see :func:`read_urdf_chain`).
    active_joints : sequence of str
        Names of the joints that move, in the order of the configuration vector ``q``.
    frozen_positions : mapping str -> float, optional
        Positions of the chain's other revolute joints (default 0).
    base_position : array_like, shape (3,)
        World position of the base link.
    base_rotation : array_like, shape (3, 3)
        World orientation of the base link.
    tip_offset : array_like, shape (3,)
        Point on the tip link, in the tip-link frame, whose position is returned.
    """

    def __init__(
        self,
        chain: Sequence[JointSpec],
        active_joints: Sequence[str],
        frozen_positions: Mapping[str, float] | None = None,
        base_position: ArrayLike = (0.0, 0.0, 0.0),
        base_rotation: ArrayLike | None = None,
        tip_offset: ArrayLike = (0.0, 0.0, 0.0),
    ) -> None:
        frozen = dict(frozen_positions or {})
        names = [j.name for j in chain]
        missing = [n for n in active_joints if n not in names]
        if missing:
            raise ValueError(f"active_joints {missing} are not in the chain {names}")
        order = {n: i for i, n in enumerate(active_joints)}
        base_rotation = np.eye(3) if base_rotation is None else np.asarray(base_rotation, float)
        # Collapse everything between two active joints into one constant transform
        # (R_k, t_k) that precedes active joint k; the tail after the last one ends at the tip.
        rot, trans = base_rotation.copy(), np.asarray(base_position, float).copy()
        pre_rots, pre_transs, axes_list = [], [], []
        self.joint_names = tuple(active_joints)
        self.lower = np.empty(len(active_joints))
        self.upper = np.empty(len(active_joints))
        seen = []
        for joint in chain:
            trans = trans + rot @ joint.translation
            rot = rot @ joint.rotation
            if joint.name in order:
                if order[joint.name] != len(seen):
                    raise ValueError("active_joints must be listed in kinematic order (base first)")
                seen.append(joint.name)
                pre_rots.append(rot)
                pre_transs.append(trans)
                axes_list.append(joint.axis)
                self.lower[len(seen) - 1] = joint.lower
                self.upper[len(seen) - 1] = joint.upper
                rot, trans = np.eye(3), np.zeros(3)
            elif joint.kind in ("revolute", "continuous"):
                rot = rot @ axis_angle_matrix(joint.axis, frozen.get(joint.name, 0.0))
            elif joint.kind != "fixed":
                raise ValueError(f"joint {joint.name!r} of type {joint.kind!r} is not supported")
        tail = trans + rot @ np.asarray(tip_offset, float)
        pre_rot = np.array(pre_rots)
        pre_trans = np.array(pre_transs)
        axes = np.array(axes_list)
        d = len(axes)
        skew = np.zeros((d, 3, 3))
        skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -axes[:, 2], axes[:, 1], -axes[:, 0]
        skew = skew - np.swapaxes(skew, 1, 2)
        # Link transform i is [P_i R_i(q_i), t_i] with R_i(q) = I + sin q K_i + (1 - cos q) K_i^2
        # (Rodrigues), so P_i, P_i K_i and P_i K_i^2 are all the per-call work needs.
        self._rodrigues = np.stack(
            [
                pre_rot.reshape(d, 9),
                (pre_rot @ skew).reshape(d, 9),
                (pre_rot @ skew @ skew).reshape(d, 9),
            ],
            axis=1,
        )  # (d, 3, 9): [1, sin q, 1 - cos q] @ this = P_i R_i(q), flattened
        self._coef = np.zeros((d, 1, 3))
        self._coef[:, 0, 0] = 1.0
        self._pre_trans = pre_trans
        # The joint axis is invariant under its own rotation: world axis = R_{i-1} P_i a_i.
        self._axes_after_pre = np.einsum("nij,nj->ni", pre_rot, axes)
        self._origins_h = np.concatenate([pre_trans, np.ones((d, 1))], axis=1)[:, :, None]
        self._axes_h = np.concatenate([self._axes_after_pre, np.zeros((d, 1))], axis=1)[:, :, None]
        # Slot 0 holds the identity so that the prefix products give the frame *before*
        # each joint directly (slots 0..d-1) and the tip frame (slot d + 1).
        self._template = np.zeros((d + 2, 4, 4))
        self._template[:, 3, 3] = 1.0
        self._template[0, :3, :3] = np.eye(3)
        self._template[1 : d + 1, :3, 3] = pre_trans
        self._template[d + 1, :3, :3] = np.eye(3)
        self._template[d + 1, :3, 3] = tail

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    def forward(self, q: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Tip position (3,) and positional Jacobian (3, d) at configuration ``q`` (d,).

        Column ``i`` of the Jacobian is ``z_i x (p_tip - p_i)`` with ``z_i`` the world axis of
        active joint ``i`` and ``p_i`` a point on it.
        """
        q = np.asarray(q, dtype=float)
        d = self.n_joints
        links = self._template.copy()
        coef = self._coef.copy()
        coef[:, 0, 1] = np.sin(q)
        coef[:, 0, 2] = 1.0 - np.cos(q)
        links[1 : d + 1, :3, :3] = (coef @ self._rodrigues).reshape(d, 3, 3)
        # Inclusive prefix product of the link transforms in log2 steps (Hillis-Steele):
        # three batched 4x4 products instead of d + 1 sequential ones.
        # numpy buffers overlapping operands of ``out=``, so each level can be done in place.
        frames = links
        shift = 1
        while shift <= d + 1:
            np.matmul(frames[:-shift], frames[shift:], out=frames[shift:])
            shift *= 2
        tip = frames[d + 1, :3, 3]
        before = frames[:d]
        # Homogeneous 4-vectors: joint origins (w = 1) and axes (w = 0) in one product each.
        points = (before @ self._origins_h)[:, :3, 0]
        axes = (before @ self._axes_h)[:, :3, 0]
        # Column i is z_i x r_i, r_i = tip - p_i: (z x r)_l = eps_ljk z_j r_k, i.e. the
        # outer products z_i r_i^T contracted with the Levi-Civita symbol in one product.
        outer = axes[:, :, None] * (tip - points)[:, None, :]
        jac = (outer.reshape(d, 9) @ _LEVI_CIVITA).T
        return tip.copy(), jac

    def position(self, q: ArrayLike) -> np.ndarray:
        """Tip position (3,) at ``q`` (d,)."""
        return self.forward(q)[0]

    def positions(self, q: ArrayLike) -> np.ndarray:
        """Tip positions (T, 3) of a batch of configurations ``q`` (T, d)."""
        q = as_float_array(q, "q", shape=(None, self.n_joints))
        return np.array([self.forward(qi)[0] for qi in q]).reshape(len(q), 3)

    def forward_batch(self, q: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`forward` of a stack of configurations ``q`` (B, d): tips (B, 3), Jacobians
        (B, 3, d).

        The same algebra with a leading batch axis (one numpy call per operation for the
        whole stack), used by the batched rollouts of :mod:`spil.envs.icub.task`; equal to
        :meth:`forward` row by row up to rounding (tested).
        """
        q = np.asarray(q, dtype=float)
        b, d = q.shape
        links = np.broadcast_to(self._template, (b, *self._template.shape)).copy()
        coef = np.empty((b, d, 1, 3))
        coef[:, :, 0, 0] = 1.0
        coef[:, :, 0, 1] = np.sin(q)
        coef[:, :, 0, 2] = 1.0 - np.cos(q)
        links[:, 1 : d + 1, :3, :3] = (coef @ self._rodrigues).reshape(b, d, 3, 3)
        frames = links
        shift = 1
        while shift <= d + 1:
            np.matmul(frames[:, :-shift], frames[:, shift:], out=frames[:, shift:])
            shift *= 2
        tip = frames[:, d + 1, :3, 3]
        before = frames[:, :d]
        points = (before @ self._origins_h)[..., :3, 0]
        axes = (before @ self._axes_h)[..., :3, 0]
        outer = axes[..., :, None] * (tip[:, None, :] - points)[..., None, :]
        jac = np.swapaxes(outer.reshape(b, d, 9) @ _LEVI_CIVITA, 1, 2)
        return tip.copy(), jac
