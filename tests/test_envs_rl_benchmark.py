"""scripts/benchmark_rl.py at a tiny budget: the JSON schema of the issue, the references
measured on the same tasks, the curve of every seed, one PNG per id.

Budget: about 7 s (one goal id, SAC + HER for 60 steps, four episodes; three learners built).
"""

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _load():
    sys.path.insert(0, str(ROOT / "scripts"))
    spec = importlib.util.spec_from_file_location(
        "benchmark_rl", ROOT / "scripts" / "benchmark_rl.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_benchmark_rl_writes_the_schema_and_curves(tmp_path):
    bench = _load()
    env_id = "spil/KukaWritingVariedGoal-v0"
    path = tmp_path / "rl.json"
    argv = ["--ids", env_id, "--steps", "60", "--seeds", "1", "--eval-every", "60"]
    argv += ["--eval-episodes", "1", "--final-episodes", "1", "--reference-episodes", "1"]
    bench.main([*argv, "--json", str(path), "--out", str(tmp_path)])
    data = json.loads(path.read_text())
    entry = data["envs"][env_id]
    assert set(entry) == {"prior", "random", "sac_her"}  # goal ids: SAC + HER
    for ref in ("prior", "random"):
        assert set(entry[ref]) == {"success_rate", "return"}
        assert 0.0 <= entry[ref]["success_rate"] <= 1.0 and -100 <= entry[ref]["return"] <= 0
    learner = entry["sac_her"]
    assert {"success_rate", "return", "steps", "wall_s", "per_seed"} <= set(learner)
    assert learner["steps"] == 60 and len(learner["per_seed"]) == 1
    for run in learner["per_seed"]:
        assert run["curve"]["steps"] == [0, 60]
        assert len(run["curve"]["success_rate"]) == 2
    mean = np.mean([r["success_rate"] for r in learner["per_seed"]])
    assert learner["success_rate"] == mean
    assert (tmp_path / "benchmark_rl_KukaWritingVariedGoal-v0.png").stat().st_size > 10_000
    assert data["budget"]["steps"] == 60


def test_box_ids_get_ppo_and_sac_goal_ids_sac_with_her():
    import gymnasium as gym
    from stable_baselines3 import PPO, SAC, HerReplayBuffer

    bench = _load()
    box, goal = gym.make("spil/KukaWritingVaried-v0"), gym.make("spil/KukaWritingVariedGoal-v0")
    try:
        assert bench.learners_for(box) == ["ppo", "sac"]
        assert bench.learners_for(box, ppo=False) == ["sac"]
        assert bench.learners_for(goal) == ["sac_her"]
        assert isinstance(bench.make_model("ppo", box, 0), PPO)
        assert isinstance(bench.make_model("sac", box, 0), SAC)
        her = bench.make_model("sac_her", goal, 0)
        assert isinstance(her.replay_buffer, HerReplayBuffer)
        cfg = bench.FULL
        assert bench.id_budget(cfg, "spil/KukaPolishingVariedGoal-v0") == (6000, 1500)
        assert bench.id_budget(cfg, "spil/KukaWritingVaried-v0") == (3000, 1000)
    finally:
        box.close()
        goal.close()
