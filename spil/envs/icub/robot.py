"""The iCub humanoid (``icub-models``' ``iCubGazeboV2_5``) for the sequencing task.

* Fixed base (root link = pelvis) at :data:`BASE_POSITION`, turned by 180 deg about z so that
  world ``+x`` is the robot's front, ``+y`` its left, ``+z`` up. The right hand works on the
  ``-y`` side.
* Loaded once with ``URDF_MERGE_FIXED_LINKS``: the raw model has 212 links, most of them
  massless skin and sensor frames that break pybullet's state queries; merged, 32 revolute
  joints remain. The loader's warnings are silenced at the file-descriptor level
  (:func:`spil.envs.core.sim.silenced_c_output`).
* The rollout is kinematic: joint positions are set every step (``resetJointStatesMultiDof``)
  and physics is never stepped, as in the thesis's use of the robot, so the model's
  placeholder masses and inertias (pybullet warns "No inertial data ... using mass=1")
  never matter.
* The hand point is the origin of ``r_hand_dh_frame`` (the palm frame of iCub's DH
  convention), a fixed offset on the ``r_hand`` link.
* Active joints (default, kinematic order base first): torso pitch, roll, yaw and right
  shoulder pitch, roll, yaw and elbow; a 7-DoF chain for a 3-D hand position, so a 4-D
  null space. :data:`WRIST_JOINTS` can be appended. Limits come from the URDF.
* :data:`NATURAL_POSE`: upright torso, upper arm slightly forward and abducted, elbow bent
  by 0.8 rad (the all-zero pose violates the elbow's lower limit of 0.26 rad).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from spil.envs.icub.kinematics import SerialChainKinematics, read_urdf_chain

if TYPE_CHECKING:
    from spil.envs.core.sim import BulletSim

ICUB_MODEL = "iCubGazeboV2_5"
BASE_POSITION = (0.0, 0.0, 0.6)
BASE_YAW = np.pi
HAND_LINK = "r_hand_dh_frame"
TORSO_JOINTS = ("torso_pitch", "torso_roll", "torso_yaw")
ARM_JOINTS = ("r_shoulder_pitch", "r_shoulder_roll", "r_shoulder_yaw", "r_elbow")
WRIST_JOINTS = ("r_wrist_prosup", "r_wrist_pitch", "r_wrist_yaw")
DEFAULT_ACTIVE_JOINTS = TORSO_JOINTS + ARM_JOINTS
ALL_CHAIN_JOINTS = DEFAULT_ACTIVE_JOINTS + WRIST_JOINTS
NATURAL_POSE: dict[str, float] = {
    "torso_pitch": 0.0,
    "torso_roll": 0.0,
    "torso_yaw": 0.0,
    "r_shoulder_pitch": -0.5,
    "r_shoulder_roll": 0.4,
    "r_shoulder_yaw": 0.0,
    "r_elbow": 0.8,
    "r_wrist_prosup": 0.0,
    "r_wrist_pitch": 0.0,
    "r_wrist_yaw": 0.0,
}


def urdf_path() -> Path:
    """Path of the iCub URDF shipped by ``icub-models``."""
    import icub_models

    return Path(icub_models.get_model_file(ICUB_MODEL))


def base_rotation() -> np.ndarray:
    """World orientation of the root link, shape (3, 3)."""
    c, s = np.cos(BASE_YAW), np.sin(BASE_YAW)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def base_quaternion() -> tuple[float, float, float, float]:
    """World orientation of the root link as an ``(x, y, z, w)`` quaternion."""
    return (0.0, 0.0, float(np.sin(BASE_YAW / 2)), float(np.cos(BASE_YAW / 2)))


@lru_cache(maxsize=4)
def _chain(tip_link: str):
    return tuple(read_urdf_chain(urdf_path(), "root_link", tip_link))


def check_active_joints(active_joints: Sequence[str]) -> tuple[str, ...]:
    """Validate a choice of active joints (a kinematic-order subset of the hand chain)."""
    names = tuple(active_joints)
    unknown = [n for n in names if n not in ALL_CHAIN_JOINTS]
    if unknown or not names:
        raise ValueError(f"active_joints must be a non-empty subset of {ALL_CHAIN_JOINTS}")
    order = [ALL_CHAIN_JOINTS.index(n) for n in names]
    if order != sorted(set(order)):
        raise ValueError("active_joints must be listed once each, in kinematic order (base first)")
    return names


def hand_kinematics(
    active_joints: Sequence[str] = DEFAULT_ACTIVE_JOINTS,
    pose: Mapping[str, float] | None = None,
    tip_link: str = HAND_LINK,
) -> SerialChainKinematics:
    """Numpy kinematics of the hand point for the given active joints.

    Inactive chain joints are frozen at ``pose`` (default :data:`NATURAL_POSE`).
    """
    names = check_active_joints(active_joints)
    frozen = dict(NATURAL_POSE if pose is None else pose)
    return SerialChainKinematics(
        _chain(tip_link),
        names,
        frozen_positions=frozen,
        base_position=BASE_POSITION,
        base_rotation=base_rotation(),
    )


def natural_configuration(active_joints: Sequence[str] = DEFAULT_ACTIVE_JOINTS) -> np.ndarray:
    """:data:`NATURAL_POSE` restricted to ``active_joints``, shape (d,)."""
    return np.array([NATURAL_POSE[n] for n in check_active_joints(active_joints)])


class ICubBody:
    """The iCub loaded into a :class:`~spil.envs.core.sim.BulletSim`, driven kinematically.

    Parameters
    ----------
    sim : BulletSim
    active_joints : sequence of str
    name : str
        Body name inside ``sim``.
    """

    def __init__(
        self,
        sim: BulletSim,
        active_joints: Sequence[str] = DEFAULT_ACTIVE_JOINTS,
        name: str = "icub",
    ) -> None:
        import pybullet

        self.sim = sim
        self.active_joints = check_active_joints(active_joints)
        self.body_id = sim.load_urdf(
            name,
            str(urdf_path()),
            base_position=BASE_POSITION,
            base_orientation=base_quaternion(),
            fixed_base=True,
            flags=pybullet.URDF_MERGE_FIXED_LINKS,
        )
        c = sim.bullet
        info = {}
        for j in range(c.getNumJoints(self.body_id)):
            ji = c.getJointInfo(self.body_id, j)
            info[ji[1].decode()] = (j, ji[8], ji[9], ji[12].decode())
        self.joint_index = {n: info[n][0] for n in info}
        self.link_index = {info[n][3]: info[n][0] for n in info}
        self.indices = [info[n][0] for n in self.active_joints]
        self.lower = np.array([info[n][1] for n in self.active_joints])
        self.upper = np.array([info[n][2] for n in self.active_joints])
        # The rest of the body holds the natural pose (left arm mirrored, legs straight).
        pose = dict(NATURAL_POSE)
        for side in ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow"):
            pose["l_" + side] = NATURAL_POSE["r_" + side]
        for n, (j, lo, hi, _) in info.items():
            if n not in self.active_joints:
                c.resetJointState(self.body_id, j, float(np.clip(pose.get(n, 0.0), lo, hi)))
        self._reset_states = c.resetJointStatesMultiDof
        self._get_states = c.getJointStates

    def set_positions(self, q: ArrayLike) -> None:
        """Set the active joints to ``q`` (d,) (kinematic rollout: no physics step)."""
        self._reset_states(self.body_id, self.indices, np.reshape(q, (-1, 1)).tolist())

    def positions(self) -> np.ndarray:
        """Current active joint positions (d,)."""
        return np.array([s[0] for s in self._get_states(self.body_id, self.indices)])

    def link_frame_position(self, link_name: str) -> np.ndarray:
        """World position of a link's URDF frame from pybullet's own forward kinematics."""
        state = self.sim.bullet.getLinkState(
            self.body_id, self.link_index[link_name], computeForwardKinematics=True
        )
        return np.array(state[4])


class PybulletHandKinematics:
    """The hand position and Jacobian from pybullet itself (``getLinkState`` and
    ``calculateJacobian``), with the interface of :class:`SerialChainKinematics`.

    It moves the body's joints to ``q`` on every call. It is the reference the numpy
    kinematics is tested against and the peer of the benchmark; it is several times slower
    (three pybullet calls of 10-40 us each per evaluation).
    """

    def __init__(self, body: ICubBody, tip_link: str = HAND_LINK) -> None:
        self.body = body
        c = body.sim.bullet
        chain = _chain(tip_link)
        # The tip is a fixed frame merged into the last moving link ("r_hand"). For this
        # fixed-base body pybullet's calculateJacobian takes the point in that link's URDF
        # frame and returns the Jacobian in the *base* frame (both checked in the tests).
        offset = np.zeros(3)
        for joint in reversed(chain):
            if joint.kind != "fixed":
                break
            offset = joint.rotation @ offset + joint.translation
        self._link = body.link_index["r_hand"]
        self._offset = offset
        self._local = offset.tolist()
        self._base_rotation = base_rotation()
        self.joint_names = body.active_joints
        self.lower, self.upper = body.lower, body.upper
        n_joints = c.getNumJoints(body.body_id)
        fixed = c.JOINT_FIXED
        self._movable = [j for j in range(n_joints) if c.getJointInfo(body.body_id, j)[2] != fixed]
        self._active_cols = [self._movable.index(j) for j in body.indices]
        self._client = c
        from spil.envs.core.sim import silenced_c_output

        # The first Jacobian builds pybullet's inverse-dynamics tree, which warns from C
        # about the model's non-unit joint axes; it normalises them, as the URDF reader does.
        with silenced_c_output():
            self.forward(np.clip(np.zeros(self.n_joints), self.lower, self.upper))

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    def forward(self, q: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        c, b = self._client, self.body.body_id
        self.body.set_positions(q)
        state = c.getLinkState(b, self._link, computeForwardKinematics=True)
        rot = np.array(c.getMatrixFromQuaternion(state[5])).reshape(3, 3)
        tip = np.array(state[4]) + rot @ self._offset
        positions = [s[0] for s in c.getJointStates(b, self._movable)]
        zeros = [0.0] * len(positions)
        lin, _ = c.calculateJacobian(b, self._link, self._local, positions, zeros, zeros)
        return tip, self._base_rotation @ np.array(lin)[:, self._active_cols]

    def position(self, q: ArrayLike) -> np.ndarray:
        return self.forward(q)[0]
