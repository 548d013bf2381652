"""The KUKA iiwa tasks of thesis 9.2: ``spil/KukaWriting-v0`` (:mod:`spil.envs.kuka.writing`)
and ``spil/KukaPolishing-v0`` (:mod:`spil.envs.kuka.polishing`); ``spil/KukaWritingVaried*-v0``
and ``spil/KukaPolishingVaried*-v0``: the same tasks on a surface moved at every reset, for
RL (:class:`spil.envs.core.goal.GoalTask`); ``spil/Kuka{Writing,Polishing}{Pose,Hidden}*-v0``:
the RL task families of :mod:`spil.envs.kuka.families` (the surface's pose varied, observed
or sensed).

Each id is a :class:`spil.envs.core.env.RobotTaskEnv` with the iiwa of
:mod:`spil.envs.kuka.robot` and the task of its row in :mod:`spil.envs.registration`; see
that class for timing, control, observation and reward, and the task modules for the
scenes and priors.

Physics 240 Hz, torques at 240 Hz, agent at 120 Hz by default. Controller gains
(:class:`spil.envs.core.control.PassiveDSGains`): damping ``d1 = 300 N s/m`` along the
desired velocity and ``d2 = 200 N s/m`` across it, ``h = 25 1/s`` (stiffness
``h d = 5000-7500 N/m``), orientation ``K_o = 100 N m/rad``, ``D_o = 5 N m s/rad``,
slerp rate 10 1/s, null-space posture 20 N m/rad and 8 N m s/rad about the
episode's initial configuration; contact push 1 cm/s into the surface (2-3 N of
contact force). The gains were chosen so that the tool tracks the prior (including
via-point adaptations with the thesis's ``kappa = 6 s^-2``) to about 2 mm and comes
back within 5 mm of it less than 0.1 s after a 120 N, 0.5 s lift of the elbow
(which displaces it by 1-1.5 cm).
"""
