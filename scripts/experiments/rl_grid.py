"""The grids of ``scripts/benchmark_rl.py``: which tasks, modes, learners and seeds it runs.

A grid is a list of :class:`Block` rows: tasks (an env id with kwargs, the family and
level it stands for), the modes to run them in (``spil.policy_search.rl_cells.MODES``: a
mode is env kwargs, ``scratch`` adds ``prior=None``), the learners and the number of
training seeds, with one :class:`~spil.policy_search.rl_cells.Budget` for every cell.

* ``families`` — the benchmark's grid, sized for a 2-core machine: SAC (with HER on goal
  ids) on the medium and hard level of every family in both modes with 5 seeds; TQC, TD3,
  PPO and ARS on the medium levels in the residual mode with 3 seeds. Its tasks are the
  rows of :data:`FAMILY_TASKS`, one per (task family, level) id and kwargs.
* ``varied`` — the same learners on today's varied ids (``spil.envs.RL_ENV_IDS``, residual
  mode only: they have no ``prior`` switch), as a demonstration of the machinery.
* ``quick`` — the main job's smoke run: one small cell per family of ``varied``.

ARS's linear policy takes a flat ``Box``: it is left out on goal-conditioned ids.
"""

from __future__ import annotations

from dataclasses import dataclass

from spil.policy_search.rl_cells import Budget, Cell, Task

#: The grid's step budget per cell (rounded up to whole episodes between evaluations).
STEPS = 10_000

#: The task families' rows: ``Task.of(id, kwargs, family=..., level=...)``, e.g.
#: ``Task.of("spil/KukaWritingPose-v0", {"difficulty": "medium"}, "pose/writing",
#: "medium")``. Empty until the families are registered.
FAMILY_TASKS: list[Task] = []

VARIED_TASKS = [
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


def _standard(tasks: list[Task], modes_sac: tuple[str, ...], levels_sac, levels_others) -> tuple:
    sac = tuple(t for t in tasks if t.level in levels_sac)
    others = tuple(t for t in tasks if t.level in levels_others)
    return (
        Block(sac, modes_sac, ("sac",), 5),
        Block(others, ("residual",), ("tqc", "td3", "ppo", "ars"), 3),
    )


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
        For an unknown name, or ``families`` while :data:`FAMILY_TASKS` is empty.
    """
    if name == "families":
        if not FAMILY_TASKS:
            raise ValueError(
                "the task families are not registered yet (scripts/experiments/rl_grid.py "
                "FAMILY_TASKS is empty); run --grid varied on today's ids"
            )
        blocks = _standard(FAMILY_TASKS, ("residual", "scratch"), ("medium", "hard"), ("medium",))
        budget = Budget(STEPS)
    elif name == "varied":
        blocks = _standard(VARIED_TASKS, ("residual",), ("varied",), ("varied",))
        budget = Budget(STEPS)
    elif name == "quick":
        box = tuple(t for t in VARIED_TASKS if not t.env_id.endswith("Goal-v0"))
        blocks = (Block(box[:1] + box[1:2], ("residual",), ("sac",), 1),)
        budget = Budget(1_000, evaluations=2, eval_episodes=5)
    else:
        raise ValueError(f"grid must be 'families', 'varied' or 'quick', got {name!r}")
    if seeds is not None:
        blocks = tuple(Block(b.tasks, b.modes, b.algos, seeds) for b in blocks)
    budget = Budget(
        budget.steps if steps is None else steps,
        budget.evaluations if evaluations is None else evaluations,
        budget.eval_episodes if eval_episodes is None else eval_episodes,
    )
    return Grid(name, blocks, budget)
