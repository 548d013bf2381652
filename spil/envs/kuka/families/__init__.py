"""RL task families of the KUKA tasks: the surface's pose varied per episode.

:mod:`~spil.envs.kuka.families.pose`
    ``spil/Kuka{Writing,Polishing}Pose*-v0``: the board translated and rotated (tilt about
    both tangent axes, yaw about its normal), the ball moved, its radius changed and the
    stroke turned on it; the pose is observed.
:mod:`~spil.envs.kuka.families.hidden`
    ``spil/Kuka{Writing,Polishing}Hidden*-v0``: the same poses, not observed; the
    observation carries the tool's contact force and normal and a noisy proximity reading
    along the tool axis.

Their registration rows are :data:`spil.envs.kuka.families.rows.SURFACE_ROWS`.
"""
