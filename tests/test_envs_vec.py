"""spil.envs.make_vec: batches of envs per worker process, an SB3 VecEnv.

The reference is ``n`` plain envs stepped one after another with SB3's auto-reset
(``DummyVecEnv``'s semantics, written out here): env ``i`` of the vector must equal env
``i`` of the reference, bit for bit, at every step, across episode ends.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import spil.envs
from spil.envs.vec import BatchVecEnv, make_vec

ROOT = Path(__file__).resolve().parents[1]


def sequential(env_id: str, n: int, seed: int, actions: np.ndarray, **kwargs) -> list:
    """``[(obs, rewards, dones, infos)]`` per step of ``n`` plain envs (seeds ``seed + i``),
    with the first entry the reset's observations."""
    envs = [gym.make(env_id, **kwargs) for _ in range(n)]
    try:
        obs = [env.reset(seed=seed + i)[0] for i, env in enumerate(envs)]
        out: list = [(obs, None, None, None)]
        for a in actions:
            step = []
            for env, ai in zip(envs, a, strict=True):
                o, r, term, trunc, info = env.step(ai)
                info["TimeLimit.truncated"] = bool(trunc and not term)
                if term or trunc:
                    info["terminal_observation"] = o
                    o, _ = env.reset()
                step.append((o, r, term or trunc, info))
            out.append(tuple(list(x) for x in zip(*step, strict=True)))
        return out
    finally:
        for env in envs:
            env.close()


def assert_obs_equal(got, want) -> None:
    if isinstance(want, dict):
        assert set(got) == set(want)
        for key in want:
            np.testing.assert_array_equal(got[key], want[key])
    else:
        np.testing.assert_array_equal(got, want)


def stack(obs: list):
    if isinstance(obs[0], dict):
        return {k: np.stack([o[k] for o in obs]) for k in obs[0]}
    return np.stack(obs)


@pytest.mark.parametrize(
    "env_id", ["spil/KukaWriting-v0", "spil/KukaPolishingVariedGoal-v0"], ids=["box", "dict"]
)
def test_matches_sequential_envs_step_for_step(env_id):
    n, seed, steps = 3, 11, 9
    kwargs = {"max_episode_steps": 4}  # two episode ends within the run
    probe = gym.make(env_id)
    space = probe.action_space
    probe.close()
    rng = np.random.default_rng(0)
    actions = rng.uniform(space.low, space.high, (steps, n, *space.shape)).astype(space.dtype)
    want = sequential(env_id, n, seed, actions, **kwargs)
    vec = make_vec(env_id, n, workers=2, seed=seed, **kwargs)
    try:
        assert isinstance(vec, BatchVecEnv) and [len(r) for r in vec.rows] == [2, 1]
        assert_obs_equal(vec.reset(), stack(want[0][0]))
        ends = 0
        for a, (obs, rewards, dones, infos) in zip(actions, want[1:], strict=True):
            got_obs, got_rewards, got_dones, got_infos = vec.step(a)
            assert_obs_equal(got_obs, stack(obs))
            np.testing.assert_array_equal(got_rewards, np.array(rewards, dtype=float))
            np.testing.assert_array_equal(got_dones, dones)
            for got, ref in zip(got_infos, infos, strict=True):
                assert set(got) == set(ref)
                assert got["is_success"] == ref["is_success"]
                assert got["TimeLimit.truncated"] == ref["TimeLimit.truncated"]
                if "terminal_observation" in ref:
                    ends += 1
                    assert_obs_equal(got["terminal_observation"], ref["terminal_observation"])
        assert ends == 2 * n
    finally:
        vec.close()


def test_seeds_reset_infos_attributes_and_errors():
    vec = make_vec("spil/KukaWriting-v0", 2, workers=2, max_episode_steps=3)
    try:
        assert vec.num_envs == 2 and vec.render_mode is None
        vec.seed(4)
        first = vec.reset()
        assert len(vec.reset_infos) == 2 and "phase" in vec.reset_infos[0]
        vec.seed(4)
        np.testing.assert_array_equal(vec.reset(), first)  # the same seeds, the same starts
        assert vec.get_attr("action_type", indices=[1]) == ["cartesian_residual"]
        assert vec.env_is_wrapped(gym.wrappers.TimeLimit) == [True, True]
        vec.set_attr("marker", 3, indices=1)
        assert vec.get_attr("marker", indices=[1]) == [3]
        with pytest.raises(RuntimeError, match="AttributeError"):
            vec.env_method("no_such_method")
        with pytest.raises(ValueError, match="actions must be an array of shape"):
            vec.step(np.zeros((3, 7)))
        vec.step(np.zeros((2, *vec.action_space.shape), dtype=np.float32))  # still serving
    finally:
        vec.close()
    assert not any(p.is_alive() for p in vec._processes)
    assert [p.exitcode for p in vec._processes] == [0, 0]
    with pytest.raises(RuntimeError, match="closed"):
        vec.reset()
    vec.close()  # twice is fine


@pytest.mark.parametrize(
    ("n", "workers", "match"),
    [(0, None, "n must be"), (2, 3, "workers must be"), (2, 0, "workers must be"), (1.5, 1, "n")],
)
def test_bad_sizes_are_refused(n, workers, match):
    with pytest.raises(ValueError, match=match):
        make_vec("spil/KukaWriting-v0", n, workers=workers)


def test_unknown_id_is_refused_before_any_worker_starts():
    with pytest.raises(gym.error.Error):
        make_vec("spil/NoSuchEnv-v0", 2)


def test_sb3_learns_on_it():
    from stable_baselines3 import PPO

    vec = spil.envs.make_vec("spil/KukaWriting-v0", 2, workers=2, seed=0, max_episode_steps=8)
    try:
        model = PPO("MlpPolicy", vec, n_steps=8, batch_size=16, n_epochs=1, seed=0, device="cpu")
        model.learn(total_timesteps=32)
        assert model.num_timesteps == 32
    finally:
        vec.close()


def test_no_orphan_processes_when_the_parent_exits_without_close(tmp_path):
    script = tmp_path / "parent.py"
    script.write_text(
        textwrap.dedent(
            """
            import spil.envs

            if __name__ == "__main__":
                vec = spil.envs.make_vec("spil/KukaWriting-v0", 2, workers=2)
                vec.reset()
                print(*vec.pids)
            """
        )
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run(
        [sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    assert "leaked" not in out.stderr  # the shared block was freed
    pids = [int(p) for p in out.stdout.split()]
    assert len(pids) == 2
    assert not [p for p in pids if Path(f"/proc/{p}").exists()]
