"""No SB3 model spil builds writes into the system temp dir: SB3 makes its own logger at
the first ``learn`` of a model without one, and that logger creates an ``SB3-<date>``
folder in the temp dir even when it writes nothing (41 after one main job and one suite
run). Budget: a few seconds (Pendulum, a few hundred steps)."""

import importlib.util
import tempfile
from pathlib import Path

import pytest

from spil.policy_search.sb3_algos import build_model
from spil.policy_search.sb3_baselines import sb3_run_spec

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def _left(temp):
    """What landed in the temp dir, but torch's own compile cache (not SB3's, not spil's)."""
    return [p.name for p in temp.iterdir() if not p.name.startswith("torchinductor_")]


@pytest.fixture
def system_tmp(tmp_path, monkeypatch):
    temp = tmp_path / "system_tmp"
    temp.mkdir()
    monkeypatch.delenv("SB3_LOGDIR", raising=False)
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    return temp


def _tiny(algo):
    return {"ppo": {"n_steps": 64, "batch_size": 32, "n_epochs": 1}}.get(
        algo, {"learning_starts": 50, "batch_size": 16, "buffer_size": 500}
    )


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_a_built_model_learns_without_touching_the_temp_dir(system_tmp, algo):
    from stable_baselines3.common.env_util import make_vec_env

    spec = sb3_run_spec(algo, "Pendulum-v1", hyperparams=_tiny(algo), seed=0)
    venv = make_vec_env("Pendulum-v1", n_envs=1, seed=0)
    try:
        model = build_model(spec, venv)
        model.learn(128)
    finally:
        venv.close()
    assert _left(system_tmp) == []


def test_the_sbx_benchmark_models_leave_the_temp_dir_empty(system_tmp):
    spec = importlib.util.spec_from_file_location("benchmark_sbx", SCRIPTS / "benchmark_sbx.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    model, _ = module.make_model("sb3", "ppo", "Pendulum-v1", 0)
    try:
        model.learn(64)
    finally:
        model.get_env().close()
    assert _left(system_tmp) == []
