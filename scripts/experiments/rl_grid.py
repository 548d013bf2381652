"""The grids of ``scripts/benchmark_rl.py``: which tasks, modes, learners and seeds it runs.

A grid is a list of :class:`Block` rows: tasks (an env id with kwargs, the family and
level it stands for), the modes to run them in (``spil.policy_search.rl_cells.MODES``: a
mode is env kwargs, ``scratch`` adds ``prior=None``), the learners and the number of
training seeds, with one :class:`~spil.policy_search.rl_cells.Budget` for every cell.

* ``families`` — the benchmark's grid. Its tasks are :func:`family_tasks`, one per
  registered :class:`~spil.envs.families.FamilyEntry` (the ``...Dense-v0`` Box id of each
  task family and level). SAC on the medium and hard level of every family in both modes
  with 5 seeds (the residual-vs-scratch measurement); TQC, TD3, PPO and ARS on the medium
  levels in the residual mode with 3 seeds, and there too SAC with HER on the
  goal-conditioned variant of each medium level (:func:`goal_variant`: the
  ``...GoalSparse-v0`` id of the same family, where one is registered; same distribution
  and success test, sparse reward, ``Dict`` observation), as one more learner of the same
  task. The goal variants are not run at the hard level nor in the scratch mode: the
  two-mode measurement is SAC's on the Box ids, and doubling it with HER would double the
  grid's core-hours.
* ``varied`` — the same blocks on the varied ids (``spil.envs.RL_ENV_IDS``: the surface
  moved at every reset, one level), both modes, as a demonstration of the machinery.
* ``quick`` — the main job's smoke run: one small SAC cell per family (its medium level;
  the varied ids while no family is registered) in both modes, one seed.

ARS's linear policy takes a flat ``Box``: it is left out on goal-conditioned ids.
"""

from __future__ import annotations

from dataclasses import dataclass

from spil.policy_search.rl_cells import Budget, Cell, Task

MODES = ("residual", "scratch")

#: The grid's step budget per cell (rounded up to whole episodes between evaluations).
STEPS = 10_000
#: The Box id's suffix a family entry names, and its goal-conditioned variant's.
BOX_SUFFIX, GOAL_SUFFIX = "Dense-v0", "GoalSparse-v0"


def family_tasks() -> list[Task]:
    """The task families' rows, one :class:`Task` per registered
    :class:`~spil.envs.families.FamilyEntry` (``Task.of(id, kwargs, family, level)``), in
    registration order; empty while no family is registered."""
    from spil.envs.families import family_entries

    return [
        Task.of(e.env_id, dict(e.kwargs), family=e.family, level=e.level) for e in family_entries()
    ]


def goal_variant(env_id: str) -> str | None:
    """The registered goal-conditioned variant of a Box id (``...Dense-v0`` ->
    ``...GoalSparse-v0``, the id scheme of the task families), or ``None``."""
    import gymnasium

    if not env_id.endswith(BOX_SUFFIX):
        return None
    goal = env_id[: -len(BOX_SUFFIX)] + GOAL_SUFFIX
    return goal if goal in gymnasium.registry else None


def goal_tasks(tasks: list[Task]) -> list[Task]:
    """The goal-conditioned variant of each task that has one (same kwargs, family, level)."""
    out = []
    for t in tasks:
        goal = goal_variant(t.env_id)
        if goal is not None:
            out.append(Task(goal, t.kwargs, t.family, t.level))
    return out


def varied_tasks() -> list[Task]:
    """The varied ids' rows: the dense Box id and the sparse goal id of each task."""
    return [
        Task.of(f"spil/Kuka{task}Varied{variant}-v0", family=task.lower(), level="varied")
        for task in ("Writing", "Polishing")
        for variant in ("Dense", "GoalSparse")
    ]


@dataclass(frozen=True)
class Block:
    """Tasks x modes x algorithms x seeds."""

    tasks: tuple[Task, ...]
    modes: tuple[str, ...]
    algos: tuple[str, ...]
    seeds: int


@dataclass(frozen=True)
class Grid:
    name: str
    blocks: tuple[Block, ...]
    budget: Budget

    def cells(self) -> list[Cell]:
        """Every cell of the grid, in priority order (first block first, seeds outermost,
        so that a partial grid has whole seeds of every task)."""
        from spil.policy_search._env_checks import probe_env

        goal = {}
        out: list[Cell] = []
        for block in self.blocks:
            for seed in range(block.seeds):
                for task in block.tasks:
                    if task.env_id not in goal:
                        goal[task.env_id] = probe_env(task.env_id).goal_conditioned
                    for mode in block.modes:
                        for algo in block.algos:
                            if algo == "ars" and goal[task.env_id]:
                                continue
                            out.append(Cell.of(task, mode, algo, seed, self.budget))
        return out


def _standard(box: list[Task], her: list[Task], sac_levels: tuple, other_levels: tuple):
    """The benchmark's blocks (module docstring): ``box`` the Box tasks, ``her`` their
    goal-conditioned variants."""
    return (
        Block(tuple(t for t in box if t.level in sac_levels), MODES, ("sac",), 5),
        Block(
            tuple(t for t in box if t.level in other_levels),
            ("residual",),
            ("tqc", "td3", "ppo", "ars"),
            3,
        ),
        Block(tuple(t for t in her if t.level in other_levels), ("residual",), ("sac",), 3),
    )


def _quick_tasks() -> list[Task]:
    """One task per family (its medium level, else its first), else the varied Box ids."""
    chosen: dict[str, Task] = {}
    for t in family_tasks():
        if t.family not in chosen or (t.level == "medium" and chosen[t.family].level != "medium"):
            chosen[t.family] = t
    if chosen:
        return list(chosen.values())
    return [t for t in varied_tasks() if "Goal" not in t.env_id]


def grid(
    name: str,
    steps: int | None = None,
    seeds: int | None = None,
    evaluations: int | None = None,
    eval_episodes: int | None = None,
) -> Grid:
    """The named grid; ``steps`` per cell, ``seeds`` per block, ``evaluations`` per cell and
    ``eval_episodes`` per evaluation replace the grid's own if given (demonstrations, tests).

    Raises
    ------
    ValueError
        For an unknown name, or ``families`` while no task family is registered.
    """
    if name == "families":
        tasks = family_tasks()
        if not tasks:
            raise ValueError(
                "no task family is registered (spil.envs.families.family_entries() is "
                "empty); run --grid varied on the varied ids"
            )
        blocks = _standard(tasks, goal_tasks(tasks), ("medium", "hard"), ("medium",))
        budget = Budget(STEPS)
    elif name == "varied":
        tasks = varied_tasks()
        box = [t for t in tasks if "Goal" not in t.env_id]
        her = [t for t in tasks if "Goal" in t.env_id]
        blocks = _standard(box, her, ("varied",), ("varied",))
        budget = Budget(STEPS)
    elif name == "quick":
        blocks = (Block(tuple(_quick_tasks()), MODES, ("sac",), 1),)
        budget = Budget(1_000, evaluations=2, eval_episodes=5)
    else:
        raise ValueError(f"grid must be 'families', 'varied' or 'quick', got {name!r}")
    blocks = tuple(b for b in blocks if b.tasks)
    if seeds is not None:
        blocks = tuple(Block(b.tasks, b.modes, b.algos, seeds) for b in blocks)
    budget = Budget(
        budget.steps if steps is None else steps,
        budget.evaluations if evaluations is None else evaluations,
        budget.eval_episodes if eval_episodes is None else eval_episodes,
    )
    return Grid(name, blocks, budget)
