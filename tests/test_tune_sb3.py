"""scripts/tune_sb3.py at a tiny budget: equal Optuna trials with tuning seeds, scored on the
tuning evaluation seeds, and the best trial shipped as an rl-zoo3 file that reads back.

Budget: about 15 s of CPU (two SAC trials of one episode, one scoring episode each).
"""

import importlib.util
import sys
from pathlib import Path

import pytest

from spil.policy_search.rl_seeds import TUNING_TRAIN_SEEDS
from spil.policy_search.zoo_hyperparams import load_hyperparams, read_zoo_file

ROOT = Path(__file__).resolve().parents[1]
ENV = "spil/KukaWritingVariedDense-v0"


def _script():
    sys.path.insert(0, str(ROOT / "scripts"))
    spec = importlib.util.spec_from_file_location("tune_sb3", ROOT / "scripts" / "tune_sb3.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_two_trials_and_the_best_one_shipped(tmp_path):
    tune = _script()
    argv = ["--algo", "sac", "--envs", ENV, "--trials", "2", "--steps", "100"]
    argv += ["--eval-episodes", "1", "--work-dir", str(tmp_path / "work")]
    argv += ["--write-yaml", "--yaml-dir", str(tmp_path), "--yaml-ids", ENV]
    study = tune.main(argv)
    records = study["records"]
    assert [r["seed"] for r in records] == list(TUNING_TRAIN_SEEDS[:2])
    assert records[0]["hyperparams"] != records[1]["hyperparams"]  # TPE sampled two points
    for r in records:
        env = r["envs"][ENV]
        assert r["score"] == pytest.approx(env["success_rate"] + 0.01 * env["return"] / 100)
    best = max(records, key=lambda r: r["score"])
    assert study["best"]["number"] == best["number"]
    path = tmp_path / "sac.yml"
    assert list(read_zoo_file(path)) == [ENV]
    shipped = load_hyperparams("sac", ENV, path)
    hp = best["hyperparams"]
    assert shipped["learning_rate"] == pytest.approx(hp["learning_rate"])
    assert shipped["learning_starts"] == hp["learning_starts_episodes"] * 100
    assert shipped["policy_kwargs"]["net_arch"] == hp["policy_kwargs"]["net_arch"]


def test_bad_flags_are_argparse_errors(capsys):
    tune = _script()
    with pytest.raises(SystemExit):
        tune.main(["--eval-episodes", "21"])
    assert "--eval-episodes" in capsys.readouterr().err
