"""The KUKA task families of the RL benchmark registered here. Importing the package
registers their ids and their :class:`~spil.envs.families.FamilyEntry` rows.

:mod:`~spil.envs.kuka.families.pose`
    ``spil/Kuka{Writing,Polishing}Pose*-v0``: the board translated and rotated (tilt about
    both tangent axes, yaw about its normal), the ball moved, its radius changed and the
    stroke turned on it; the pose is observed.
:mod:`~spil.envs.kuka.families.hidden`
    ``spil/Kuka{Writing,Polishing}Hidden*-v0``: the same poses, not observed; the
    observation carries the tool's contact force and normal and a noisy proximity reading
    along the tool axis. (Their rows: :mod:`~spil.envs.kuka.families.rows`.)
:mod:`~spil.envs.kuka.families.via`, :mod:`~spil.envs.kuka.families.disturbed`
    Via-point goals and disturbances.
"""

from spil.envs.kuka.families import disturbed, rows, via

__all__ = ["disturbed", "rows", "via"]
