"""SB3 baselines: budget accounting in episodes, deterministic evaluation, checkpoint/resume.

Runs on Gymnasium's Pendulum-v1 (T = 200) with tiny networks (~10 s in total)."""

import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from spil.policy_search.sb3_baselines import HYPERPARAMS, episode_length, train_sb3  # noqa: E402

TINY_PPO = {
    "n_envs": 2,
    "n_steps": 100,
    "batch_size": 50,
    "n_epochs": 1,
    "policy_kwargs": {
        "net_arch": {"pi": [16], "vf": [16]},
        "log_std_init": -2.0,
        "ortho_init": False,
        "activation_fn": "relu",
    },
}
TINY_SAC = {
    "buffer_size": 2000,
    "batch_size": 32,
    "train_freq": 8,
    "gradient_steps": 1,
    "learning_starts_episodes": 1,
    "policy_kwargs": {"net_arch": [16]},
}


def _pendulum(algo, tmp_path, n_episodes, **options):
    """``train_sb3`` on Pendulum-v1 into ``tmp_path`` (seed 0 and TINY_PPO unless given),
    quiet and without TensorBoard."""
    options = {"seed": 0, "hyperparams": TINY_PPO, "tensorboard": False, **options}
    return train_sb3(
        algo, "Pendulum-v1", n_episodes=n_episodes, out_dir=tmp_path, progress=False, **options
    )


def test_rl_zoo_settings_are_documented_values():
    assert HYPERPARAMS["ppo"]["learning_rate"] == 3e-5 and HYPERPARAMS["ppo"]["n_epochs"] == 20
    assert HYPERPARAMS["sac"]["tau"] == 0.02 and HYPERPARAMS["sac"]["gamma"] == 0.98


def test_ppo_budget_curve_and_resume(tmp_path):
    assert episode_length("Pendulum-v1") == 200
    first = _pendulum("ppo", tmp_path, 2, eval_every_episodes=1)
    assert first["episodes"] == [0, 1, 2] and len(first["cost"]) == 3
    assert all(c > 0 for c in first["cost"])  # Pendulum rewards are negative: cost = -return
    assert (tmp_path / "checkpoint.zip").exists() and (tmp_path / "model.zip").exists()
    # Same command with a larger budget continues from the checkpoint, when asked to.
    more = _pendulum("ppo", tmp_path, 4, eval_every_episodes=1, existing="resume")
    assert more["episodes"] == [0, 1, 2, 3, 4]
    assert more["cost"][:3] == first["cost"]
    # The saved model loads and acts deterministically in the env's action space.
    from stable_baselines3 import PPO

    model = PPO.load(tmp_path / "model.zip", device="cpu")
    obs = np.zeros((1, 3), dtype=np.float32)
    a1, _ = model.predict(obs, deterministic=True)
    a2, _ = model.predict(obs, deterministic=True)
    assert a1.shape == (1, 1) and np.array_equal(a1, a2)


def test_sac_runs_and_other_seed_dir_is_refused(tmp_path):
    res = _pendulum("sac", tmp_path, 2, seed=1, hyperparams=TINY_SAC, eval_every_episodes=1)
    assert res["episodes"] == [0, 1, 2] and np.isfinite(res["final_cost"])
    assert (tmp_path / "checkpoint_replay_buffer.npz").exists()
    with pytest.raises(ValueError, match="another algo/seed"):
        _pendulum("sac", tmp_path, 3, seed=2, hyperparams=TINY_SAC, existing="resume")


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="algo"):
        train_sb3("a2c", "Pendulum-v1", n_episodes=1, out_dir=tmp_path)
    with pytest.raises(TypeError, match="n_episodes"):
        train_sb3("ppo", "Pendulum-v1", n_episodes=1.5, out_dir=tmp_path)
    with pytest.raises(TypeError, match="hyperparams"):
        train_sb3("ppo", "Pendulum-v1", n_episodes=1, out_dir=tmp_path, hyperparams=[1])


def test_spil_ids_resolve_in_a_fresh_process():
    # Pool workers start without `import envs`; the baselines must register the ids.
    from pathlib import Path

    env_id = "spil/ICubSequencing-v0"
    code = (
        "import gymnasium; from spil.policy_search.sb3_baselines import _register; "
        f"_register({env_id!r}); print({env_id!r} in gymnasium.registry)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        cwd=str(Path(__file__).parents[1]),
    )
    assert out.stdout.strip() == "True"


def test_ppo_smoke_run_on_kuka_writing_through_the_script(tmp_path):
    """scripts/train_sb3.py on a spil env: 2 episodes of 120 steps (240 timesteps)."""
    import importlib.util
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "scripts" / "train_sb3.py"
    spec = importlib.util.spec_from_file_location("train_sb3", script)
    train = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(train)
    res = train.main(
        [
            "--env",
            "spil/KukaWriting-v0",
            "--env-kwargs",
            "duration=1.0",
            "--algo",
            "ppo",
            "--episodes",
            "2",
            "--eval-every",
            "1",
            "--hp",
            "n_envs=1,n_steps=120,batch_size=60,n_epochs=1",
            "--no-tensorboard",
            "--no-progress",
            "--out",
            str(tmp_path),
        ]
    )
    assert res["T"] == 120 and res["episodes"] == [0, 1, 2]
    assert np.all(np.isfinite(res["cost"]))
    from spil.policy_search._files import sha256_file

    assert res["model_sha256"] == {
        name: sha256_file(tmp_path / name) for name in ("model.zip", "vecnormalize.npz")
    }
    assert (tmp_path / "model.zip").exists() and (tmp_path / "learning_curve.png").exists()


def test_model_saves_are_fsynced_before_the_rename(tmp_path, monkeypatch):
    import os
    import zipfile

    from spil.policy_search import sb3_files

    events = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd):
        events.append("fsync")
        real_fsync(fd)

    def replace(src, dst):
        events.append(("replace", os.path.basename(dst)))
        real_replace(src, dst)

    class FakeModel:
        num_timesteps = 7

        def save(self, path):
            with zipfile.ZipFile(path, "w") as z:
                z.writestr("data", "{}")

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    sb3_files.save_model(FakeModel(), tmp_path / "model.zip", {"format": "x"})
    assert events == ["fsync", ("replace", "model.zip")]
    with zipfile.ZipFile(tmp_path / "model.zip") as z:
        assert sorted(z.namelist()) == ["data", "spil.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.zip"]


def _manual_return(model, obs_rms, clip_obs, seed, epsilon=1e-8):
    """-return of the deterministic policy, by hand: normalise, predict, step, sum."""
    import gymnasium

    env = gymnasium.make("Pendulum-v1")
    obs, _ = env.reset(seed=seed)
    total, done = 0.0, False
    while not done:
        if obs_rms is not None:
            obs = np.clip(
                (obs - obs_rms.mean) / np.sqrt(obs_rms.var + epsilon), -clip_obs, clip_obs
            )
        action, _ = model.predict(obs.astype(np.float32), deterministic=True)
        obs, reward, terminated, truncated, _ = env.step(action)
        total += float(reward)
        done = terminated or truncated
    env.close()
    return -total


def test_final_cost_is_the_cost_of_the_saved_model_and_overshoot_is_reported(tmp_path):
    """PPO with normalisation, 1 episode requested, updates of 2 x 200 steps (2 episodes)."""
    from stable_baselines3 import PPO

    from spil.policy_search.sb3_files import load_vecnormalize

    hp = {**TINY_PPO, "n_steps": 200, "batch_size": 100, "normalize": True}
    res = train_sb3(
        "ppo",
        "Pendulum-v1",
        n_episodes=1,
        seed=0,
        out_dir=tmp_path,
        hyperparams=hp,
        tensorboard=False,
        progress=False,
    )
    model = PPO.load(tmp_path / "model.zip", device="cpu")
    stats = load_vecnormalize(tmp_path / "vecnormalize.npz", _dummy_venv())
    want = _manual_return(model, stats.obs_rms, stats.clip_obs, seed=10_000)
    assert res["final_cost"] == pytest.approx(want, rel=1e-5)
    assert res["final_cost_of"] == "model.zip with vecnormalize.npz"
    assert res["requested_episodes"] == 1 and res["trained_episodes"] == 2
    assert res["gradient_updates"] >= 1 and res["episodes"] == [0]
    assert (
        "whole updates" in res["notes"][0]
        and "1 episode(s) requested, 2 trained" in (res["notes"][0])
    )


def _dummy_venv():
    import gymnasium
    from stable_baselines3.common.vec_env import DummyVecEnv

    return DummyVecEnv([lambda: gymnasium.make("Pendulum-v1")])


def test_sac_that_never_trained_says_so(tmp_path):
    res = train_sb3(
        "sac",
        "Pendulum-v1",
        n_episodes=1,
        out_dir=tmp_path,
        hyperparams={**TINY_SAC, "learning_starts_episodes": 2},
        tensorboard=False,
        progress=False,
    )
    assert res["gradient_updates"] == 0 and "SAC did not train" in res["notes"][0]
    assert res["final_cost"] == pytest.approx(res["cost"][0], rel=1e-6)  # untrained policy


def test_resume_is_explicit_and_only_from_files_this_run_wrote(
    tmp_path, monkeypatch, held_elsewhere
):
    from stable_baselines3 import PPO

    from spil.policy_search._files import CorruptStateError, RunDirectoryBusy

    kw = dict(
        seed=0,
        out_dir=tmp_path,
        eval_every_episodes=1,
        hyperparams=TINY_PPO,
        tensorboard=False,
        progress=False,
    )
    train_sb3("ppo", "Pendulum-v1", n_episodes=1, **kw)
    with pytest.raises(FileExistsError, match="--resume"):
        train_sb3("ppo", "Pendulum-v1", n_episodes=2, **kw)
    with held_elsewhere(tmp_path), pytest.raises(RunDirectoryBusy):
        train_sb3("ppo", "Pendulum-v1", n_episodes=2, existing="resume", **kw)
    # A modified checkpoint (here: any other bytes) is refused before it is opened.
    (tmp_path / "checkpoint.zip").write_bytes((tmp_path / "model.zip").read_bytes() + b"\0")
    loads = []
    monkeypatch.setattr(PPO, "load", classmethod(lambda cls, *a, **k: loads.append(a)))
    with pytest.raises(CorruptStateError, match="checkpoint.zip is not the file this run wrote"):
        train_sb3("ppo", "Pendulum-v1", n_episodes=2, existing="resume", **kw)
    assert loads == []
    monkeypatch.undo()
    # Starting over deletes the run's files (and only those) and leaves no temp file.
    (tmp_path / "notes.txt").write_text("mine")
    (tmp_path / ".checkpoint.tmp.zip").write_bytes(b"half")
    res = train_sb3("ppo", "Pendulum-v1", n_episodes=1, existing="restart", **kw)
    assert res["episodes"] == [0, 1]
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        ".lock",
        "checkpoint.zip",
        "checkpoint_vecnormalize.npz",
        "curve.json",
        "model.zip",
        "notes.txt",
        "vecnormalize.npz",
    ]
    with pytest.raises(ValueError, match="existing"):
        train_sb3("ppo", "Pendulum-v1", n_episodes=1, existing="overwrite", **kw)
