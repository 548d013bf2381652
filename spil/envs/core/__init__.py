"""Shared environment machinery: one pybullet world per env, a torque-controlled arm, the
passive DS controller, trajectory-prior adapters, surface tasks and the generic env.

- :mod:`spil.envs.core.sim`: :class:`BulletSim` (private client, named bodies, snapshots, frames)
- :mod:`spil.envs.core.robot`: :class:`ArmRobot` (URDF joints/limits, the reading of its state,
  FK, Jacobian, torques, IK); :mod:`spil.envs.core.readings` the reading array
- :mod:`spil.envs.core.control`: :class:`PassiveDSController` (eqs. 9.1-9.2), a joint servo
- :mod:`spil.envs.core.limits`: :class:`JointLimitGuard`, the barrier on every torque
- :mod:`spil.envs.core.backend`: the tick backend (compiled or numpy), chosen once per env;
  :mod:`spil.envs.core._tick_kernels` its numba kernels
- :mod:`spil.envs.core.priors`: :class:`TrajectoryPrior` adapters around the spil estimators
- :mod:`spil.envs.core.task`: :class:`SurfaceTask` (scene, surface, prior and the objective:
  reward, success, the observation's task part), :class:`Episode`
- :mod:`spil.envs.core.actions`: ``"cartesian_residual"`` and ``"joint_tanh"`` action types
- :mod:`spil.envs.core.config`: :class:`EnvConfig`, :class:`CameraOptions` (the env options)
- :mod:`spil.envs.core.env`: :class:`RobotTaskEnv` composing them
- :mod:`spil.envs.core.variation`: :class:`SceneShift`, :class:`TranslatedTask` (a moved surface)
- :mod:`spil.envs.core.goal`: :class:`GoalTask` (the RL ids: variation, rewards, goals)
- :mod:`spil.envs.core.lifecycle`: render mode, close and copies shared with the iCub env
"""
