"""The RL benchmark's grids (scripts/experiments/rl_grid.py): the families grid built from
the task-family table, with an empty table and with entries (temporary ids and entries
registered here), the goal variants for SAC with HER, and the quick grid in both modes.

Budget: a few seconds (each temporary id is built once, to probe its spaces).
"""

import sys
from pathlib import Path

import gymnasium
import pytest

import spil.envs  # noqa: F401  (registers the ids)
from spil.envs import families
from spil.envs.families import FamilyEntry, register_family
from spil.envs.registration import WRITING, WRITING_SHIFT, TaskRow, register_task

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
from experiments import rl_grid  # noqa: E402

RL = {"control_hz": 20.0, "max_residual_speed": 1.0}
BOX = "spil/KukaWritingGridTestDense-v0"
GOAL = "spil/KukaWritingGridTestGoalSparse-v0"
OTHER = "spil/KukaWritingGridOtherDense-v0"  # a family without a goal variant


@pytest.fixture
def empty_table(monkeypatch):
    monkeypatch.setattr(families, "_ENTRIES", {})


@pytest.fixture
def two_families(empty_table):
    """Two families of temporary ids: one with a goal variant (medium and hard), one without
    (medium only)."""
    rows = [
        TaskRow(BOX, WRITING, 100, {**RL, "reward_type": "dense"}, shift=WRITING_SHIFT),
        TaskRow(
            GOAL,
            WRITING,
            100,
            {**RL, "reward_type": "sparse", "goal_conditioned": True},
            shift=WRITING_SHIFT,
        ),
        TaskRow(OTHER, WRITING, 100, {**RL, "reward_type": "dense"}, shift=WRITING_SHIFT),
    ]
    for row in rows:
        register_task(row)
    # levels through kwargs the ids do not take: the grid never builds them with the kwargs
    register_family(FamilyEntry(BOX, "pose/writing", "medium", {"letter": "N"}))
    register_family(FamilyEntry(BOX, "pose/writing", "hard", {"letter": "S"}))
    register_family(FamilyEntry(OTHER, "via/writing", "medium", {"letter": "N"}))
    try:
        yield
    finally:
        for row in rows:
            gymnasium.registry.pop(row.env_id, None)


def test_with_an_empty_table_the_families_grid_is_refused_and_quick_runs_the_varied_ids(
    empty_table,
):
    assert rl_grid.family_tasks() == []
    with pytest.raises(ValueError, match="no task family is registered"):
        rl_grid.grid("families")
    quick = rl_grid.grid("quick").cells()
    ids = {c.task.env_id for c in quick}
    assert ids == {t.env_id for t in rl_grid.varied_tasks() if "Goal" not in t.env_id}
    assert len(ids) == 2
    assert {(c.task.env_id, c.mode) for c in quick} == {(i, m) for i in ids for m in rl_grid.MODES}
    assert {c.algo for c in quick} == {"sac"} and {c.seed for c in quick} == {0}
    assert all(c.budget.steps <= 1_000 for c in quick)


def test_the_families_grid_is_the_table_with_goal_variants_for_her(two_families):
    tasks = rl_grid.family_tasks()
    assert [(t.env_id, t.family, t.level, dict(t.kwargs)) for t in tasks] == [
        (BOX, "pose/writing", "medium", {"letter": "N"}),
        (BOX, "pose/writing", "hard", {"letter": "S"}),
        (OTHER, "via/writing", "medium", {"letter": "N"}),
    ]
    assert rl_grid.goal_variant(BOX) == GOAL and rl_grid.goal_variant(OTHER) is None
    cells = rl_grid.grid("families").cells()
    rows = {(c.task.env_id, c.task.level, c.mode, c.algo) for c in cells}

    # SAC, both modes, medium and hard, 5 seeds, on the Box ids
    sac = [c for c in cells if c.algo == "sac" and c.task.env_id != GOAL]
    assert len(sac) == 3 * 2 * 5
    assert {c.seed for c in sac} == set(range(5))
    # the other learners: medium levels, residual, 3 seeds
    others = [c for c in cells if c.algo != "sac"]
    assert {(c.task.level, c.mode) for c in others} == {("medium", "residual")}
    assert len(others) == 2 * 4 * 3
    # SAC with HER on the goal variant of the medium level only, residual, 3 seeds; no ARS
    her = [c for c in cells if c.task.env_id == GOAL]
    assert {(c.task.level, c.mode, c.algo) for c in her} == {("medium", "residual", "sac")}
    assert len(her) == 3 and dict(her[0].task.kwargs) == {"letter": "N"}
    assert her[0].task.family == "pose/writing"
    assert (GOAL, "medium", "residual", "ars") not in rows
    assert len(cells) == len(sac) + len(others) + len(her)
    # the scratch cells differ from the residual ones exactly by prior=None in the kwargs
    scratch = next(c for c in sac if c.mode == "scratch")
    assert scratch.env_kwargs == {**dict(scratch.task.kwargs), "prior": None}
    assert "prior=null" in scratch.key


def test_quick_runs_one_cell_per_family_at_its_medium_level_in_both_modes(two_families):
    quick = rl_grid.grid("quick").cells()
    assert {(c.task.family, c.task.level, c.mode) for c in quick} == {
        (f, "medium", m) for f in ("pose/writing", "via/writing") for m in rl_grid.MODES
    }
    assert len(quick) == 4
