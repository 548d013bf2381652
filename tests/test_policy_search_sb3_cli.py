"""train_sb3.py and enjoy.py as a new user meets them: every learner (SAC, TQC, TD3, PPO,
ARS), HER on goal ids, gSDE only where the action space allows it, bad values as argparse
errors naming the flag, and SB3's logger inside the run's own folder.

Tiny networks and budgets of one or two short episodes (about 40 s in total)."""

from __future__ import annotations

import importlib.util
import tempfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("sb3_contrib")

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"
GOAL = "spil/KukaWritingVariedGoalSparse-v0"
TINY = {
    "sac": "buffer_size=1000,batch_size=16,learning_starts_episodes=1,gradient_steps=1",
    "tqc": "buffer_size=1000,batch_size=16,learning_starts_episodes=1,gradient_steps=1",
    "td3": "buffer_size=1000,batch_size=16,learning_starts_episodes=1,gradient_steps=1,"
    "train_freq=5",
    "ppo": "n_envs=1,n_steps=50,batch_size=50,n_epochs=1",
    "ars": "n_delta=1,n_top=1",
}


def _load(name):
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _train(out, env, algo, episodes=2, extra=()):
    return _load("train_sb3").main(
        [
            *["--env", env, "--algo", algo, "--episodes", str(episodes), "--eval-every", "1"],
            *["--hp", TINY[algo], "--no-tensorboard", "--no-progress", "--out", str(out)],
            *extra,
        ]
    )


@pytest.mark.parametrize("algo", ["sac", "tqc", "td3"])
def test_off_policy_learners_use_her_on_a_goal_id_and_enjoy_loads_the_model(tmp_path, algo):
    res = _train(tmp_path, GOAL, algo, extra=["--env-kwargs", "duration=0.5"])
    assert res["policy"] == "MultiInputPolicy" and res["her"] is True
    assert res["episodes"] == [0, 1, 2] and res["gradient_updates"] > 0
    assert np.isfinite(res["final_cost"])
    out = _load("enjoy").main(
        ["--env", GOAL, "--model", str(tmp_path / "model.zip"), "--no-render"]
    )
    assert out["episodes"][0]["steps"] == 100
    if algo != "sac":
        return
    # The resumed run continues from the restored HER buffer.
    more = _train(tmp_path, GOAL, algo, 3, ["--env-kwargs", "duration=0.5", "--resume"])
    assert more["episodes"] == [0, 1, 2, 3] and more["cost"][:3] == res["cost"]


@pytest.mark.parametrize("algo", ["ppo", "ars"])
def test_ppo_and_ars_train_and_load(tmp_path, algo):
    res = _train(tmp_path, "Pendulum-v1", algo)
    assert res["policy"] == ("LinearPolicy" if algo == "ars" else "MlpPolicy")
    assert res["trained_episodes"] >= 2 and np.isfinite(res["final_cost"])
    out = _load("enjoy").main(
        ["--env", "Pendulum-v1", "--model", str(tmp_path / "model.zip"), "--no-render"]
    )
    assert out["episodes"][0]["steps"] == 200
    goal = _load("train_sb3")
    if algo == "ppo":  # PPO takes a Dict observation with MultiInputPolicy (no HER)
        res = _train(tmp_path / "goal", GOAL, "ppo", 1, ["--env-kwargs", "duration=0.5"])
        assert res["policy"] == "MultiInputPolicy" and res["her"] is False
    else:
        with pytest.raises(SystemExit):
            goal.main(["--env", GOAL, "--algo", "ars", "--out", str(tmp_path / "g")])


def test_gsde_follows_the_action_space(tmp_path, capsys):
    """The zoo's PPO has use_sde=True, which SB3 refuses on CartPole's Discrete actions."""
    res = _train(tmp_path, "CartPole-v1", "ppo", 1)
    assert np.isfinite(res["final_cost"])
    train = _load("train_sb3")
    for argv, flag in (
        (["--env", "CartPole-v1", "--algo", "ppo", "--gsde", "on"], "--gsde"),
        (["--env", "CartPole-v1", "--algo", "sac"], "--algo"),
        (["--env", "Pendulum-v1", "--algo", "td3", "--gsde", "on"], "--gsde"),
        (["--env", "CartPole-v1", "--algo", "ppo", "--hp", "use_sde=True"], "--hp"),
    ):
        with pytest.raises(SystemExit) as info:
            train.main([*argv, "--out", str(tmp_path / "x")])
        assert info.value.code == 2
        err = capsys.readouterr().err
        assert f"error: {flag}" in err and "Traceback" not in err
    off = _train(tmp_path / "off", "Pendulum-v1", "ppo", 1, ["--gsde", "off"])
    assert np.isfinite(off["final_cost"])


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["--env", "spil/NoSuchEnv-v0"], "--env"),
        (["--episodes", "-5"], "--episodes"),
        (["--episodes", "x"], "--episodes"),
        (["--eval-every", "0"], "--eval-every"),
        (["--eval-episodes", "0"], "--eval-episodes"),
        (["--seed", "-1"], "--seed"),
        (["--env-kwargs", "max_null_speed=9"], "--env-kwargs"),
        (["--env-kwargs", "nonsense"], "--env-kwargs"),
        (["--env-kwargs", "no_such_option=1"], "--env-kwargs"),
        (["--hp", "no_such_argument=1"], "--hp"),
        (["--hp", "buffer_size=1e12"], "--hp"),
        (["--hp", "policy_kwargs=3"], "--hp"),
        (["--algo", "a2c"], "--algo"),
    ],
)
def test_train_sb3_bad_values_are_argparse_errors_before_anything_runs(
    tmp_path, capsys, argv, flag
):
    train = _load("train_sb3")
    algo = [] if "--algo" in argv else ["--algo", "sac"]
    with pytest.raises(SystemExit) as info:
        train.main([*argv, *algo, "--out", str(tmp_path / "run")])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert flag in err.splitlines()[-1] and "Traceback" not in err
    assert not (tmp_path / "run").exists()


def test_help_names_the_package_that_registers_the_ids():
    text = " ".join(_load("train_sb3").build_parser().format_help().split())
    assert "'import spil.envs' registers" in text and "'import envs'" not in text
    for algo in ("sac", "tqc", "td3", "ppo", "ars"):
        assert algo in text


def test_sb3_logs_only_into_the_run_folder(tmp_path, monkeypatch):
    """SB3's logger used to make an SB3-<date> folder in the temp dir on every run."""
    temp = tmp_path / "system_tmp"
    temp.mkdir()
    monkeypatch.delenv("SB3_LOGDIR", raising=False)
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    _train(tmp_path / "run", "Pendulum-v1", "ppo", 1)

    def sb3_folders():  # (torch may keep its own compile cache there: not SB3's logs)
        return [p for p in temp.iterdir() if p.name.startswith("SB3-")]

    assert sb3_folders() == []
    pytest.importorskip("tensorboard")
    train = _load("train_sb3")
    train.main(
        [
            *["--env", "Pendulum-v1", "--algo", "ppo", "--episodes", "1", "--hp", TINY["ppo"]],
            *["--no-progress", "--out", str(tmp_path / "tb_run")],
        ]
    )
    assert sb3_folders() == []
    (events,) = (tmp_path / "tb_run" / "tb").iterdir()
    assert events.name == "ppo_1" and any(events.iterdir())


def test_statistics_and_replay_buffers_round_trip_exactly(tmp_path):
    """VecNormalize statistics and a HER replay buffer survive the .npz files bit for bit."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    import spil.envs  # noqa: F401  (registers the ids)
    from spil.policy_search.sb3_algos import build_model
    from spil.policy_search.sb3_baselines import sb3_run_spec
    from spil.policy_search.sb3_files import (
        load_replay_buffer,
        load_vecnormalize,
        save_replay_buffer,
        save_vecnormalize,
    )

    venv = VecNormalize(make_vec_env(GOAL, n_envs=1, seed=0), gamma=0.9)
    spec = sb3_run_spec("sac", GOAL, hyperparams={"buffer_size": 300, "learning_starts": 150})
    model = build_model(spec, venv)
    from stable_baselines3.common.logger import configure

    model.set_logger(configure(str(tmp_path), []))  # not SB3's default temp folder
    model.learn(150)  # fills the buffer (no gradient step yet) and the statistics
    save_vecnormalize(venv, tmp_path / "stats.npz")
    save_replay_buffer(model, tmp_path / "buffer.npz")
    again = load_vecnormalize(tmp_path / "stats.npz", make_vec_env(GOAL, n_envs=1, seed=1))
    obs = venv.get_original_obs()
    got, want = again.normalize_obs(obs), venv.normalize_obs(obs)
    for key in want:
        np.testing.assert_array_equal(got[key], want[key])
    fresh = build_model(spec, again)
    load_replay_buffer(fresh, tmp_path / "buffer.npz")
    a, b = model.replay_buffer, fresh.replay_buffer
    assert (a.pos, a.full) == (b.pos, b.full) and a.pos >= 150 and not a.full
    for key in a.observations:
        np.testing.assert_array_equal(a.observations[key], b.observations[key])
    np.testing.assert_array_equal(a.actions, b.actions)
    np.testing.assert_array_equal(a.ep_length, b.ep_length)
    np.testing.assert_array_equal(a.ep_start, b.ep_start)
    venv.close()
