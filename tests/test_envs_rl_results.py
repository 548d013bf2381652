"""The earlier committed RL run on the varied ids (results/benchmark_rl_v1.json, written by
the format-1 version of scripts/benchmark_rl.py) meets its targets on every id it ran: the
prior alone succeeds in at most 60% of the tasks, a learner reaches at least 90% within the
stated budget (``budget["steps"]``, or the id's own in ``budget["steps_by_id"]``), with at
least 3 seeds, and each id has its learning-curve figure.

Budget: well under a second (reads the files).
"""

import json
from pathlib import Path

import pytest

RESULTS = Path(__file__).resolve().parents[1] / "results"
DATA = json.loads((RESULTS / "benchmark_rl_v1.json").read_text())
IDS = list(DATA["envs"])


def test_the_full_run_covers_the_box_and_goal_ids_of_both_tasks():
    assert not DATA["budget"]["quick"]
    for task in ("Writing", "Polishing"):
        assert f"spil/Kuka{task}Varied-v0" in IDS
        assert f"spil/Kuka{task}VariedGoal-v0" in IDS


@pytest.mark.parametrize("env_id", IDS)
def test_targets(env_id):
    entry = DATA["envs"][env_id]
    assert entry["prior"]["success_rate"] <= 0.6
    assert entry["random"]["success_rate"] <= entry["prior"]["success_rate"]
    learners = {k: v for k, v in entry.items() if k in ("ppo", "sac", "sac_her")}
    assert learners
    for learner in learners.values():
        assert len(learner["per_seed"]) >= 3
        budget = DATA["budget"]
        assert learner["steps"] == budget.get("steps_by_id", {}).get(env_id, budget["steps"])
        final = [run["curve"]["success_rate"][-1] for run in learner["per_seed"]]
        assert final == [run["success_rate"] for run in learner["per_seed"]]
    assert max(v["success_rate"] for v in learners.values()) >= 0.9
    assert (RESULTS / f"benchmark_rl_{env_id.split('/')[-1]}.png").is_file()
