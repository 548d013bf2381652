"""scripts/enjoy.py runs headless on a tiny saved SB3 model and a PI^BB theta.npz, reports
each episode's return and task, and writes a video when imageio is installed.

Budget: about 15 s (untrained SAC models saved, 100-step runs, one rendered).
"""

import importlib.util
import json
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
ENV = "spil/KukaWritingVariedDense-v0"


def _load(name):
    sys.path.insert(0, str(ROOT / "scripts"))
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _spil_zip(path, env_id, algo="sac", **hp):
    """A model zip as train_sb3 writes it (spec inside), untrained, without a training run."""
    from stable_baselines3.common.env_util import make_vec_env

    from spil.policy_search.sb3_algos import build_model
    from spil.policy_search.sb3_baselines import sb3_run_spec
    from spil.policy_search.sb3_files import save_model

    hyperparams = {"buffer_size": 10, "policy_kwargs": {"net_arch": [8]}, **hp}
    spec = sb3_run_spec(algo, env_id, hyperparams=hyperparams)
    venv = make_vec_env(env_id, n_envs=1, seed=0)
    save_model(build_model(spec, venv), path, spec)
    venv.close()
    return path


@pytest.fixture(scope="module")
def sac_zip(tmp_path_factory):
    return _spil_zip(tmp_path_factory.mktemp("enjoy") / "model.zip", ENV)


@pytest.fixture(scope="module")
def foreign_zip(tmp_path_factory):
    """A SAC zip saved by SB3 itself (no spil spec: loading it unpickles it)."""
    import gymnasium as gym
    from stable_baselines3 import SAC

    import spil.envs  # noqa: F401

    env = gym.make(ENV)
    model = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [8]}, buffer_size=10, seed=0)
    path = tmp_path_factory.mktemp("foreign") / "model.zip"
    model.save(path)
    env.close()
    return path


def test_enjoy_unpickles_nothing_without_trust_pickle(sac_zip, foreign_zip, tmp_path, capsys):
    enjoy = _load("enjoy")
    with pytest.raises(SystemExit):
        enjoy.main(["--env", ENV, "--model", str(foreign_zip), "--no-render"])
    assert "not saved by spil's train_sb3" in capsys.readouterr().err
    planted = tmp_path / "vecnormalize.pkl"
    planted.write_bytes(b"not a pickle we would open")
    with pytest.raises(SystemExit):
        enjoy.main(
            ["--env", ENV, "--model", str(sac_zip), "--vecnormalize", str(planted), "--no-render"]
        )
    assert "is a pickle: only with --trust-pickle" in capsys.readouterr().err
    # A result.json beside the model that records another sha256: the file was modified.
    moved = tmp_path / "model.zip"
    moved.write_bytes(sac_zip.read_bytes())
    (tmp_path / "result.json").write_text(json.dumps({"model_sha256": {"model.zip": "0" * 64}}))
    with pytest.raises(SystemExit):
        enjoy.main(["--env", ENV, "--model", str(moved), "--no-render"])
    assert "sha256 differs" in capsys.readouterr().err
    with pytest.warns(UserWarning, match="unpickles it"):
        out = enjoy.main(
            ["--env", ENV, "--model", str(foreign_zip), "--no-render", "--trust-pickle"]
        )
    assert out["episodes"][0]["steps"] == 100


def test_enjoy_loads_her_models_saved_by_spil_and_by_sb3(tmp_path):
    """Goal ids: SAC + HER, from train_sb3's zip (no pickle) and SB3's own (--trust-pickle)."""
    import gymnasium as gym
    from stable_baselines3 import SAC, HerReplayBuffer

    enjoy = _load("enjoy")
    goal = "spil/KukaWritingVariedGoalSparse-v0"
    ours = _spil_zip(tmp_path / "model.zip", goal)
    from spil.policy_search.sb3_files import read_spec

    spec = read_spec(ours)
    assert spec["policy"] == "MultiInputPolicy" and spec["her"]["n_sampled_goal"] == 4
    out = enjoy.main(["--env", goal, "--model", str(ours), "--no-render"])
    assert out["episodes"][0]["steps"] == 100
    env = gym.make(goal)
    theirs = SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        policy_kwargs={"net_arch": [8]},
        buffer_size=200,
        seed=0,
    )
    (tmp_path / "sb3").mkdir()
    theirs.save(tmp_path / "sb3" / "model.zip")
    env.close()
    with pytest.warns(UserWarning, match="unpickles it"):
        out = enjoy.main(
            ["--env", goal, "--model", str(tmp_path / "sb3" / "model.zip"), "--no-render"]
            + ["--trust-pickle"]
        )
    assert out["episodes"][0]["steps"] == 100


def test_enjoy_refuses_a_model_of_other_spaces_and_bad_values(sac_zip, capsys):
    enjoy = _load("enjoy")
    cases = [
        (["--env", "spil/KukaWritingVariedGoalSparse-v0", "--model", str(sac_zip)], "not the one"),
        (["--env", "spil/NoSuchEnv-v0", "--model", str(sac_zip)], "--env: env_id"),
        (["--env", ENV, "--model", str(sac_zip), "--episodes", "-5"], "--episodes"),
        (["--env", ENV, "--model", str(sac_zip), "--frame-skip", "0"], "--frame-skip"),
        (["--env", ENV, "--model", str(sac_zip), "--seed", "x"], "--seed"),
        (["--env", ENV, "--model", "missing.zip"], "does not exist"),
    ]
    for argv, message in cases:
        with pytest.raises(SystemExit) as info:
            enjoy.main([*argv, "--no-render"])
        assert info.value.code == 2
        assert message in capsys.readouterr().err


def test_enjoy_runs_a_saved_sb3_model_headless(sac_zip, tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    enjoy = _load("enjoy")
    assert enjoy.sb3_algo(sac_zip, "auto") == "sac"  # read from the zip, nothing unpickled
    out = enjoy.main(
        ["--env", ENV, "--model", str(sac_zip), "--no-render", "--json", str(tmp_path / "e.json")]
    )
    (episode,) = out["episodes"]
    assert episode["steps"] == 100 and -100.0 <= episode["return"] <= 0.0
    assert len(episode["scene_offset"]) == 3
    assert json.loads((tmp_path / "e.json").read_text())["episodes"][0] == episode


def test_enjoy_writes_a_video(sac_zip, tmp_path):
    pytest.importorskip("imageio")
    pytest.importorskip("imageio_ffmpeg")
    enjoy = _load("enjoy")
    video = tmp_path / "run.mp4"
    out = enjoy.main(
        ["--env", ENV, "--model", str(sac_zip), "--video", str(video), "--frame-skip", "10"]
    )
    assert out["frames"] == 10
    import imageio.v2 as imageio

    frames = imageio.mimread(video)
    assert len(frames) == 10 and frames[0].shape == (240, 320, 3)
    assert np.ptp(frames[0]) > 50  # a rendered scene, not a blank frame


def test_enjoy_runs_a_theta_npz_and_refuses_bad_models(tmp_path, capsys):
    from spil.io import save_npz

    enjoy = _load("enjoy")
    theta = tmp_path / "theta.npz"
    save_npz(theta, theta=np.zeros((5, 3)))  # the generic basis policy: zero residual
    out = enjoy.main(["--env", ENV, "--model", str(theta), "--no-render", "--seed", "7"])
    assert out["episodes"][0]["steps"] == 100
    bad = tmp_path / "not_a_model.zip"
    with zipfile.ZipFile(bad, "w") as z:
        z.writestr("other", "x")
    with pytest.raises(SystemExit):
        enjoy.main(["--env", ENV, "--model", str(bad), "--no-render"])
    assert "not saved by spil's train_sb3" in capsys.readouterr().err
    bad.write_bytes(b"not a zip")
    with pytest.raises(SystemExit):
        enjoy.main(["--env", ENV, "--model", str(bad), "--no-render"])
    assert "is not a readable SB3 zip" in capsys.readouterr().err
    save_npz(theta, theta=np.zeros(4))
    with pytest.raises(SystemExit):
        enjoy.main(["--env", ENV, "--model", str(theta), "--no-render"])
    assert "theta has 4 entries" in capsys.readouterr().err
