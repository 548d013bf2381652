"""``spil/KukaWriting-v0`` and ``spil/KukaPolishing-v0``: the KUKA iiwa tasks of thesis 9.2;
``spil/KukaWritingVaried*-v0`` and ``spil/KukaPolishingVaried*-v0``: the same tasks on a
surface moved at every reset, for RL (:mod:`spil.envs.core.goal`).

Both are :class:`spil.envs.core.env.RobotTaskEnv` with the iiwa of :mod:`spil.envs.kuka.robot`;
see that class for timing, control, observation and reward, and
:mod:`spil.envs.kuka.writing` / :mod:`spil.envs.kuka.polishing` for the scenes and priors.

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

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from numpy.typing import ArrayLike

from spil.envs.core.env import RobotTaskEnv
from spil.envs.core.goal import VariedTaskEnv
from spil.envs.core.variation import SceneShift
from spil.envs.kuka.robot import KukaIiwa

if TYPE_CHECKING:
    from spil.imitation.data import Demonstrations


def _kuka(sim, tool: str) -> KukaIiwa:
    return KukaIiwa(sim, tool)


class KukaWritingEnv(RobotTaskEnv):
    """Write a LASA letter on a board (``spil/KukaWriting-v0``).

    Parameters
    ----------
    letter : str
        LASA shape, default ``"N"``.
    demonstrations : spil.imitation.data.Demonstrations, optional
        Planar demonstrations replacing the letter.
    scale : float
        Letter size on the board (m), default 0.15.
    **kwargs
        Of :class:`~spil.envs.core.env.RobotTaskEnv` (``render_mode``, ``action_type``,
        ``duration``, ``control_hz``, ``via_points``, ...).
    """

    def __init__(
        self,
        letter: str = "N",
        demonstrations: Demonstrations | None = None,
        scale: float = 0.15,
        **kwargs: Any,
    ) -> None:
        from spil.envs.kuka.writing import WritingTask

        task = WritingTask(letter=letter, demonstrations=demonstrations, scale=scale)
        super().__init__(_kuka, task, **kwargs)


class KukaPolishingEnv(RobotTaskEnv):
    """Polish a path on a ball (``spil/KukaPolishing-v0``).

    Parameters
    ----------
    demonstrations : sequence of (T, 3) arrays, optional
        Demonstrated tool paths on the ball surface (world frame, m); default the
        synthetic strokes of :func:`spil.envs.kuka.polishing.default_demonstrations`.
    **kwargs
        Of :class:`~spil.envs.core.env.RobotTaskEnv`.
    """

    def __init__(self, demonstrations: ArrayLike | None = None, **kwargs: Any) -> None:
        from spil.envs.kuka.polishing import PolishingTask

        task = PolishingTask(demonstrations=demonstrations)
        super().__init__(_kuka, task, **kwargs)


# Offsets of the varied ids' surfaces (m, half widths of the uniform box per world axis).
WRITING_SHIFT = (0.025, 0.025, 0.01)
POLISHING_SHIFT = (0.02, 0.02, 0.02)


class KukaWritingVariedEnv(VariedTaskEnv):
    """Write the letter "N" on a board moved at every reset (``spil/KukaWritingVaried*-v0``).

    Task distribution: the board (with its stand) is translated by an offset drawn
    uniformly from ``[-2.5, 2.5] cm x [-2.5, 2.5] cm x [-1, 1] cm`` (world x, y, z) by
    ``self.np_random``; the prior is the nominal ``spil/KukaWriting-v0`` one, fitted for
    the board at its nominal pose, and does not see the offset. Success: the tool within
    1 cm of the letter on the moved board and 5 mm of its surface at every step. 4.99 s
    at 20 Hz: 100 steps. See :mod:`spil.envs.core.goal` for rewards and observations.

    Parameters
    ----------
    reward_type : {"dense", "sparse"}
    goal_conditioned : bool
    **kwargs
        Of :class:`~spil.envs.core.goal.VariedTaskEnv` and
        :class:`~spil.envs.core.env.RobotTaskEnv`.
    """

    def __init__(
        self, reward_type: str = "dense", goal_conditioned: bool = False, **kwargs: Any
    ) -> None:
        from spil.envs.kuka.writing import WritingTask

        super().__init__(
            _kuka,
            WritingTask(),
            shift=SceneShift(WRITING_SHIFT),
            reward_type=reward_type,
            goal_conditioned=goal_conditioned,
            **kwargs,
        )


class KukaPolishingVariedEnv(VariedTaskEnv):
    """Polish the stroke on a ball moved at every reset (``spil/KukaPolishingVaried*-v0``).

    Task distribution: the ball is translated by an offset drawn uniformly from
    ``[-2, 2] cm`` per world axis by ``self.np_random`` (its radius stays 0.3 m); the prior
    is the nominal ``spil/KukaPolishing-v0`` one and does not see the offset. Success: the
    finger within 1 cm of the stroke on the moved ball and 5 mm of its surface at every
    step. 6 s at 20 Hz: 120 steps. See :mod:`spil.envs.core.goal`.

    Parameters
    ----------
    reward_type : {"dense", "sparse"}
    goal_conditioned : bool
    **kwargs
        Of :class:`~spil.envs.core.goal.VariedTaskEnv` and
        :class:`~spil.envs.core.env.RobotTaskEnv`.
    """

    def __init__(
        self, reward_type: str = "dense", goal_conditioned: bool = False, **kwargs: Any
    ) -> None:
        from spil.envs.kuka.polishing import PolishingTask

        super().__init__(
            _kuka,
            PolishingTask(),
            shift=SceneShift(POLISHING_SHIFT),
            reward_type=reward_type,
            goal_conditioned=goal_conditioned,
            **kwargs,
        )
