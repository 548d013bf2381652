"""scripts/enjoy.py runs headless on a tiny saved SB3 model and a PI^BB theta.npz, reports
each episode's return and task, and writes a video when imageio is installed.

Budget: about 8 s (an untrained SAC saved, three 100-step runs, one rendered).
"""

import importlib.util
import json
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
ENV = "spil/KukaWritingVaried-v0"


def _load(name):
    sys.path.insert(0, str(ROOT / "scripts"))
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def sac_zip(tmp_path_factory):
    import gymnasium as gym
    from stable_baselines3 import SAC

    import spil.envs  # noqa: F401

    env = gym.make(ENV)
    model = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [8]}, buffer_size=10, seed=0)
    path = tmp_path_factory.mktemp("enjoy") / "model.zip"
    model.save(path)
    env.close()
    from spil.io import save_json
    from spil.policy_search._files import sha256_file

    save_json(path.parent / "result.json", {"model_sha256": {"model.zip": sha256_file(path)}})
    return path


def test_enjoy_unpickles_only_what_a_run_recorded(sac_zip, tmp_path, capsys):
    enjoy = _load("enjoy")
    stray = tmp_path / "model.zip"
    stray.write_bytes(sac_zip.read_bytes())  # the same bytes, but no run records them here
    with pytest.raises(SystemExit):
        enjoy.main(["--env", ENV, "--model", str(stray), "--no-render"])
    assert "no result.json of train_sb3" in capsys.readouterr().err
    (tmp_path / "result.json").write_text(json.dumps({"model_sha256": {"model.zip": "0" * 64}}))
    with pytest.raises(SystemExit):
        enjoy.main(["--env", ENV, "--model", str(stray), "--no-render"])
    assert "refusing to unpickle" in capsys.readouterr().err
    planted = tmp_path / "vecnormalize.pkl"
    planted.write_bytes(b"not checked")
    with pytest.raises(SystemExit):
        enjoy.main(
            ["--env", ENV, "--model", str(sac_zip), "--vecnormalize", str(planted), "--no-render"]
        )
    assert "--vecnormalize" in capsys.readouterr().err
    out = enjoy.main(["--env", ENV, "--model", str(stray), "--no-render", "--trust-pickle"])
    assert out["episodes"][0]["steps"] == 100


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
    assert "not a stable-baselines3 zip" in capsys.readouterr().err
    save_npz(theta, theta=np.zeros(4))
    with pytest.raises(SystemExit):
        enjoy.main(["--env", ENV, "--model", str(theta), "--no-render"])
    assert "theta has 4 entries" in capsys.readouterr().err
