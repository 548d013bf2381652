"""The KUKA LBR iiwa of ``pybullet_data`` with a marker or a finger tool on its flange.

pybullet ships ``kuka_iiwa/model.urdf`` (7-DoF LBR iiwa 14; the thesis used the
LWR IV+, same kinematic structure). A tool is added as an extra link on a fixed
joint at the flange (4.5 cm beyond the link-7 frame), with a sphere at its tip
as its only collision shape, so that contacts with the board or the ball happen
at one well-defined point. The generated URDF is written once per tool into a
cache directory (atomically, so that parallel processes can share it) with
absolute mesh paths.

Tool centre point (TCP): the very tip of the tool, on the link-7 z axis:

====================  ========  ===========  ================
tool                  length    tip radius   TCP in link 7
====================  ========  ===========  ================
``"marker"``          10 cm     5 mm         (0, 0, 0.145) m
``"finger"``          8 cm      10 mm        (0, 0, 0.125) m
====================  ========  ===========  ================
"""

from __future__ import annotations

import hashlib
import os
import re
import tempfile
from dataclasses import dataclass

import numpy as np

from spil.envs.core.robot import ArmRobot
from spil.envs.core.sim import BulletSim, Vector

FLANGE_OFFSET = 0.045  # link-7 frame to flange face (m), from the link_7 mesh

# A comfortable elbow-up posture with the flange pointing down, in front of the base.
KUKA_HOME = np.array([0.0, 0.55, 0.0, -1.45, 0.0, 1.15, 0.0])


@dataclass(frozen=True)
class Tool:
    """A cylindrical tool with a spherical tip."""

    name: str
    length: float
    radius: float
    tip_radius: float
    mass: float
    rgba: tuple[float, float, float, float]

    @property
    def tcp_offset(self) -> np.ndarray:
        """TCP in the link-7 frame (m)."""
        return np.array([0.0, 0.0, FLANGE_OFFSET + self.length])


TOOLS = {
    "marker": Tool("marker", 0.10, 0.008, 0.005, 0.05, (0.1, 0.1, 0.1, 1.0)),
    "finger": Tool("finger", 0.08, 0.012, 0.010, 0.08, (0.95, 0.8, 0.2, 1.0)),
}


def _tool_urdf_text(tool: Tool) -> str:
    import pybullet_data

    base = os.path.join(pybullet_data.getDataPath(), "kuka_iiwa")
    with open(os.path.join(base, "model.urdf")) as f:
        text = f.read()
    text = re.sub(r'filename="(meshes/[^"]+)"', lambda m: f'filename="{base}/{m.group(1)}"', text)
    r, g, b, a = tool.rgba
    tip_z = tool.length - tool.tip_radius
    # Inertial origin at the link frame: pybullet's Jacobian takes points around the COM.
    link = f"""
  <joint name="tool_joint" type="fixed">
    <parent link="lbr_iiwa_link_7"/>
    <child link="tool_{tool.name}"/>
    <origin rpy="0 0 0" xyz="0 0 {FLANGE_OFFSET}"/>
  </joint>
  <link name="tool_{tool.name}">
    <inertial>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <mass value="{tool.mass}"/>
      <inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-5"/>
    </inertial>
    <visual>
      <origin rpy="0 0 0" xyz="0 0 {tool.length / 2}"/>
      <geometry><cylinder radius="{tool.radius}" length="{tool.length}"/></geometry>
      <material name="tool_colour"><color rgba="{r} {g} {b} {a}"/></material>
    </visual>
    <collision>
      <origin rpy="0 0 0" xyz="0 0 {tip_z}"/>
      <geometry><sphere radius="{tool.tip_radius}"/></geometry>
    </collision>
  </link>
</robot>"""
    return text.replace("</robot>", link, 1)


def tool_urdf_path(tool_name: str) -> str:
    """Path of the generated iiwa-plus-tool URDF (written on first use)."""
    if tool_name not in TOOLS:
        raise ValueError(f"tool must be one of {sorted(TOOLS)}, got {tool_name!r}")
    text = _tool_urdf_text(TOOLS[tool_name])
    directory = os.path.join(tempfile.gettempdir(), f"spil-urdf-{os.getuid()}")
    os.makedirs(directory, exist_ok=True)
    digest = hashlib.sha1(text.encode()).hexdigest()[:12]
    path = os.path.join(directory, f"kuka_iiwa_{tool_name}_{digest}.urdf")
    if not os.path.isfile(path):
        fd, tmp = tempfile.mkstemp(dir=directory, suffix=".urdf")
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    return path


class KukaIiwa(ArmRobot):
    """The iiwa with ``tool`` ("marker" or "finger"); joints 0-6 movable, the tool is link 7."""

    def __init__(
        self,
        sim: BulletSim,
        tool: str = "marker",
        home: Vector = KUKA_HOME,
        name: str = "robot",
    ) -> None:
        path = tool_urdf_path(tool)
        self.tool = TOOLS[tool]
        super().__init__(
            sim,
            path,
            tool_link=7,
            tool_offset=(0.0, 0.0, self.tool.length),
            home=home,
            name=name,
        )
        c = sim.bullet
        # Low tip friction: a marker or a polishing pad slides on the surface.
        c.changeDynamics(self.body, 7, lateralFriction=0.1, spinningFriction=0.0)
