"""The table of spil environments registered with Gymnasium under the ``spil/`` namespace.

Adding an environment
---------------------
A task family is a task class (:class:`spil.envs.core.task.SurfaceTask`, see the recipe in
that module's docstring) and a row of :data:`_TASK_TABLE`: ``TaskRow(id, "module:Class",
max_episode_steps)``. Its id is then a :class:`~spil.envs.core.env.RobotTaskEnv` of the
row's robot and that task, built by :func:`make_task_env`; ``gym.make(id, **kwargs)`` takes
the task class's constructor arguments and the env options of
:class:`~spil.envs.core.config.EnvConfig` (flat, as :meth:`EnvConfig.from_options
<spil.envs.core.config.EnvConfig.from_options>` names them). A row with a ``shift`` is a
varied id: its task is wrapped in a :class:`~spil.envs.core.goal.GoalTask` moving the surface
in that box at every reset, which adds ``reward_type`` and ``goal_conditioned``. An
environment with its own class (the iCub) is a row of :data:`_ENV_TABLE`. The tests iterate
over :data:`ENV_IDS` and :data:`RL_ENV_IDS`.

``max_episode_steps`` is each env's own episode length at its registered defaults (the
env truncates there itself; the tests check the two agree): KUKA writing ``round(T f)``
with the LASA "N" reference's duration ``T = 4.99 s`` at ``f = 120 Hz``, polishing 6 s at
120 Hz, iCub 20 s at 10 Hz. An episode made longer through the constructor or
``reset(options=...)`` needs ``gym.make(env_id, max_episode_steps=n)`` with its own length
(or ``env.unwrapped``), since Gymnasium's ``TimeLimit`` truncates at the registered value.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import gymnasium

from spil.envs.icub import family as icub_family

if TYPE_CHECKING:
    from spil.envs.core.env import RobotTaskEnv

KUKA_IIWA = "spil.envs.kuka.robot:KukaIiwa"
WRITING = "spil.envs.kuka.writing:WritingTask"
POLISHING = "spil.envs.kuka.polishing:PolishingTask"
# The varied ids' surface offsets (m, half widths of the uniform box per world axis): the
# board (with its stand) +-2.5 cm in x and y, +-1 cm in z; the ball +-2 cm per axis.
WRITING_SHIFT = (0.025, 0.025, 0.01)
POLISHING_SHIFT = (0.02, 0.02, 0.02)
GOAL_OPTIONS = ("reward_type", "goal_conditioned")  # what a shift adds (GoalTask's)


@dataclasses.dataclass(frozen=True)
class TaskRow:
    """A task id: a :class:`~spil.envs.core.env.RobotTaskEnv` of ``robot`` and ``task``.

    Attributes
    ----------
    env_id : str
    task : str
        ``"module:callable"`` returning the :class:`~spil.envs.core.task.SurfaceTask` (a
        task class); its parameters are the id's task keyword arguments.
    max_episode_steps : int
    kwargs : mapping
        Registered defaults (task arguments and env options).
    shift : (3,) tuple of float, optional
        A varied id: the half widths (m) of the surface's offset box.
    robot : str
        ``"module:callable"`` ``(sim, tool) -> ArmRobot``.
    """

    env_id: str
    task: str
    max_episode_steps: int
    kwargs: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    shift: tuple[float, float, float] | None = None
    robot: str = KUKA_IIWA


# (id, entry point, default kwargs, max_episode_steps): envs with their own class
_ENV_TABLE: list[tuple[str, str, dict, int]] = [
    ("spil/ICubSequencing-v0", "spil.envs.icub.env:ICubSequencingEnv", {}, 200),
]
# the thesis settings
_TASK_TABLE: list[TaskRow] = [
    TaskRow("spil/KukaWriting-v0", WRITING, 599),
    TaskRow("spil/KukaPolishing-v0", POLISHING, 720),
]
# The RL benchmark (README "RL benchmark", :mod:`spil.envs.core.goal`): the surface moves at
# every reset, by an offset drawn from ``np_random`` that the prior does not know; dense or
# sparse rewards, Box or goal-conditioned Dict observations; 20 Hz (a full residual action
# 1 m/s), the thesis durations.
_RL_TABLE: list[TaskRow] = [
    TaskRow(
        f"spil/Kuka{name}Varied{variant}-v0",
        task,
        steps,
        {**kwargs, "control_hz": 20.0, "max_residual_speed": 1.0},
        shift=shift,
    )
    for name, task, shift, steps in (
        ("Writing", WRITING, WRITING_SHIFT, 100),
        ("Polishing", POLISHING, POLISHING_SHIFT, 120),
    )
    for variant, kwargs in (
        ("Dense", {"reward_type": "dense"}),
        ("Sparse", {"reward_type": "sparse"}),
        ("GoalSparse", {"reward_type": "sparse", "goal_conditioned": True}),
        ("GoalDense", {"reward_type": "dense", "goal_conditioned": True}),
    )
]
# The ids of the previous release whose reward type was implicit, and their names now (the
# reward type always in the name, ``docs/decisions.md``): deprecated aliases, kept for one
# release; ``gym.make`` of one warns (``DeprecationWarning``) and builds the new id's env.
RENAMED_IDS: dict[str, str] = {
    f"spil/Kuka{name}{old}-v0": f"spil/Kuka{name}{new}-v0"
    for name in ("Writing", "Polishing")
    for old, new in (("Varied", "VariedDense"), ("VariedGoal", "VariedGoalSparse"))
}

ENV_IDS: list[str] = [row[0] for row in _ENV_TABLE] + [row.env_id for row in _TASK_TABLE]
RL_ENV_IDS: list[str] = [row.env_id for row in _RL_TABLE]
# the task and robot callables make_task_env may import: those of registered rows
_TASKS: set[str] = set()
_ROBOTS: set[str] = set()


def register_envs() -> None:
    """Register every row of the tables (idempotent)."""
    for env_id, entry_point, kwargs, max_steps in _ENV_TABLE + icub_family.ENV_ROWS:
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id, entry_point=entry_point, kwargs=dict(kwargs), max_episode_steps=max_steps
            )
    icub_family.register_family_entries()
    for row in _TASK_TABLE + _RL_TABLE:
        register_task(row)
    import spil.envs.kuka.families  # noqa: F401, E402  (the families' rows)

    for old_id, new_id in RENAMED_IDS.items():
        register_alias(old_id, new_id)


def canonical_id(env_id: str) -> str:
    """The current name of ``env_id``: the new id of a deprecated alias, else ``env_id``."""
    return RENAMED_IDS.get(env_id, env_id)


def register_alias(old_id: str, new_id: str) -> None:
    """Register ``old_id`` as a deprecated alias of the registered ``new_id`` (idempotent):
    the same entry point, defaults and episode length, through :func:`make_renamed_env`."""
    if old_id in gymnasium.registry:
        return
    spec = gymnasium.spec(new_id)
    gymnasium.register(
        id=old_id,
        entry_point=f"{__name__}:make_renamed_env",
        kwargs={"renamed": [old_id, new_id], **spec.kwargs},
        max_episode_steps=spec.max_episode_steps,
    )


def env_signature(env_id: str) -> inspect.Signature:
    """The keyword arguments ``gym.make(env_id, ...)`` takes, with their defaults (the id's
    registered ones where it sets them), as an explicit signature (``help`` and tools show
    it; ``gym.make`` itself takes ``**kwargs``).

    For a task row: the task's constructor parameters, the env options of
    :class:`~spil.envs.core.config.EnvConfig` (flat, :meth:`EnvConfig.option_names
    <spil.envs.core.config.EnvConfig.option_names>`), ``reward_type`` and
    ``goal_conditioned`` on a varied id, and ``render_mode``; for an env with its own class
    (the iCub), that class's constructor. Every name is keyword-only.
    """
    spec = gymnasium.spec(env_id)
    kwargs = dict(spec.kwargs)
    kwargs.pop("renamed", None)
    if spec.entry_point not in (f"{__name__}:make_task_env", f"{__name__}:make_renamed_env"):
        cls = gymnasium.envs.registration.load_env_creator(spec.entry_point)  # type: ignore[arg-type]
        params = list(inspect.signature(cls).parameters.values())
    else:
        params = _task_parameters(
            kwargs.pop("task"), kwargs.pop("robot"), kwargs.pop("shift", None)
        )
    out = [
        p.replace(kind=inspect.Parameter.KEYWORD_ONLY, default=kwargs.get(p.name, p.default))
        for p in params
        if p.kind not in (inspect.Parameter.VAR_KEYWORD, inspect.Parameter.VAR_POSITIONAL)
    ]
    return inspect.Signature(out)


def _task_parameters(task: str, robot: str, shift: Any) -> list[inspect.Parameter]:
    """The parameters of :func:`make_task_env` for one row, in the order of its docstring."""
    from spil.envs.core.config import CameraOptions, EnvConfig
    from spil.envs.core.goal import GoalTask

    kw = inspect.Parameter.KEYWORD_ONLY
    env_names = set(EnvConfig.option_names())
    goal_names = set(GOAL_OPTIONS) if shift is not None else set()
    task_params = [
        p
        for p in inspect.signature(_load(task, "task", _TASKS)).parameters.values()
        if p.name not in env_names | goal_names
    ]
    config = [f for f in dataclasses.fields(EnvConfig) if f.name != "camera"]
    config += list(dataclasses.fields(CameraOptions))
    env_params = [
        inspect.Parameter(
            f.name,
            kw,
            default=None if f.default is dataclasses.MISSING else f.default,
            annotation=f.type,
        )
        for f in config
    ]
    goal_params = [
        p for p in inspect.signature(GoalTask).parameters.values() if p.name in goal_names
    ]
    render = inspect.Parameter("render_mode", kw, default=None, annotation="str | None")
    return [*task_params, *env_params, *goal_params, render]


def make_renamed_env(renamed: Sequence[str], **kwargs: Any) -> gymnasium.Env:
    """The env of a deprecated alias: warns that ``renamed = (old_id, new_id)`` is
    deprecated, then builds ``new_id``'s env (:func:`make_task_env`) from ``kwargs``."""
    old_id, new_id = renamed
    warnings.warn(
        f"{old_id} is deprecated and will be removed in the next release; use {new_id} "
        "(the same env)",
        DeprecationWarning,
        stacklevel=3,  # gym.make's caller
    )
    return make_task_env(**kwargs)


def register_task(row: TaskRow) -> None:
    """Register a task row with Gymnasium (idempotent by id): ``gym.make(row.env_id)`` then
    builds the env through :func:`make_task_env`. A family outside this table (a project of
    its own) registers its rows with this too."""
    _TASKS.add(row.task)
    _ROBOTS.add(row.robot)
    if row.env_id in gymnasium.registry:
        return
    kwargs: dict[str, Any] = {"task": row.task, "robot": row.robot}
    if row.shift is not None:
        kwargs["shift"] = tuple(row.shift)
    gymnasium.register(
        id=row.env_id,
        entry_point=f"{__name__}:make_task_env",
        kwargs={**kwargs, **row.kwargs},
        max_episode_steps=row.max_episode_steps,
    )


def make_task_env(
    task: str,
    robot: str = KUKA_IIWA,
    *,
    shift: tuple[float, float, float] | None = None,
    render_mode: str | None = None,
    **options: Any,
) -> RobotTaskEnv:
    """The env of a task row (the entry point ``gym.make`` calls for it).

    Parameters
    ----------
    task, robot : str
        The row's task and robot (``"module:callable"``, one of the table's).
    shift : (3,) tuple of float, optional
        The surface's offset box of a varied id (:class:`spil.envs.core.goal.GoalTask`).
    render_mode : {None, "rgb_array", "human"}
    **options
        The task callable's parameters (for the writing task ``letter``,
        ``demonstrations``, ``scale``), the env options of
        :meth:`spil.envs.core.config.EnvConfig.option_names` (``action_type``,
        ``duration``, ``control_hz``, ..., ``render_width``, ..., ``prior`` (``None``: the
        from-scratch mode); a task parameter of the
        same name is not reachable), and with a ``shift`` ``reward_type`` and
        ``goal_conditioned``. Any other name is a ``TypeError``. :func:`env_signature`
        gives them for one id as an explicit signature.
    """
    from spil.envs.core.config import EnvConfig
    from spil.envs.core.env import RobotTaskEnv
    from spil.envs.core.goal import GoalTask

    make_task, make_robot = _load(task, "task", _TASKS), _load(robot, "robot", _ROBOTS)
    env_names = set(EnvConfig.option_names())
    goal_names = set(GOAL_OPTIONS) if shift is not None else set()
    task_names = set(inspect.signature(make_task).parameters) - env_names - goal_names
    unknown = set(options) - env_names - goal_names - task_names
    if unknown:
        raise TypeError(
            f"unexpected keyword arguments {sorted(unknown)} for the task {task}: it takes "
            f"{sorted(task_names | goal_names)} and the env options {sorted(env_names)}"
        )
    surface = make_task(**{k: v for k, v in options.items() if k in task_names})
    if shift is not None:
        surface = GoalTask(surface, shift, **{k: v for k, v in options.items() if k in goal_names})
    config = EnvConfig.from_options(**{k: v for k, v in options.items() if k in env_names})
    return RobotTaskEnv(make_robot, surface, config, render_mode=render_mode)


# What Gymnasium reads of an entry point before it calls it: the render modes, so that
# "human" is taken as native (no HumanRendering wrapper) and others are warned about. The
# env's own metadata, tested to be equal.
make_task_env.metadata = {  # type: ignore[attr-defined]
    "render_modes": ["rgb_array", "human"],
    "render_fps": 120.0,
}
make_renamed_env.metadata = make_task_env.metadata  # type: ignore[attr-defined]


def _load(path: str, name: str, allowed: set[str]) -> Callable[..., Any]:
    """The callable at ``"module:attribute"`` ``path``, one of ``allowed`` (the table's:
    nothing else is imported)."""
    if path not in allowed:
        raise ValueError(f"{name} must be one of the registered {sorted(allowed)}, got {path!r}")
    module, attribute = path.split(":")
    return getattr(importlib.import_module(module), attribute)
