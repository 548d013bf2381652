"""Registration rows of the surface pose and hidden surface families, and their
:class:`~spil.envs.families.FamilyEntry` rows (one per level of each ``...Dense-v0`` id).

Ids (20 Hz, a full residual action 1 m/s, the thesis durations: 100 steps writing, 120
polishing; ``difficulty`` ``"easy"``, ``"medium"`` (default) or ``"hard"``)::

    spil/Kuka{Writing,Polishing}Pose{Dense,Sparse,GoalDense,GoalSparse}-v0
    spil/Kuka{Writing,Polishing}Hidden{Dense,Sparse}-v0

The hidden family has no goal-conditioned ids: a desired goal would show the surface the
family hides.
"""

from __future__ import annotations

from spil.envs.families import LEVELS, FamilyEntry, register_family
from spil.envs.registration import TaskRow, register_task

_MODULE = "spil.envs.kuka.families"
_TASKS = {
    ("Writing", "Pose"): f"{_MODULE}.pose:writing_pose",
    ("Polishing", "Pose"): f"{_MODULE}.pose:polishing_pose",
    ("Writing", "Hidden"): f"{_MODULE}.hidden:writing_hidden",
    ("Polishing", "Hidden"): f"{_MODULE}.hidden:polishing_hidden",
}
_STEPS = {"Writing": 100, "Polishing": 120}
_VARIANTS = {
    "Dense": {"reward_type": "dense"},
    "Sparse": {"reward_type": "sparse"},
    "GoalDense": {"reward_type": "dense", "goal_conditioned": True},
    "GoalSparse": {"reward_type": "sparse", "goal_conditioned": True},
}
_FAMILY_VARIANTS = {"Pose": tuple(_VARIANTS), "Hidden": ("Dense", "Sparse")}
RL_OPTIONS = {"control_hz": 20.0, "max_residual_speed": 1.0}

ROWS: list[TaskRow] = [
    TaskRow(f"spil/Kuka{task}{family}{variant}-v0", path, _STEPS[task], {**RL_OPTIONS, **kw})
    for (task, family), path in _TASKS.items()
    for variant in _FAMILY_VARIANTS[family]
    for kw in (_VARIANTS[variant],)
]
IDS: list[str] = [row.env_id for row in ROWS]

for _row in ROWS:
    register_task(_row)

for (_task, _family), _ in _TASKS.items():
    for _level in LEVELS:
        register_family(
            FamilyEntry(
                f"spil/Kuka{_task}{_family}Dense-v0",
                f"{_family.lower()}/{_task.lower()}",
                _level,
                {"difficulty": _level},
            )
        )
