"""The varied RL ids (spil.envs.RL_ENV_IDS): seeded variation drawn from np_random, the
variation visible in the observation, bounded dense / panda-gym sparse rewards for every
action type, compute_reward equal to the step reward on batches, success as documented,
independent copies, clear errors, and SAC + HER training on a goal id.

Budget: about 35 s (episodes are 100-120 steps at 20 Hz).
"""

import copy
import tempfile
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils import seeding
from hypothesis import given, settings
from hypothesis import strategies as st

import spil.envs  # noqa: F401  (registers the ids)
from spil.envs.core.goal import normalised_error, surface_frame
from spil.envs.registration import POLISHING_SHIFT, RL_ENV_IDS, WRITING_SHIFT

WRITING = "spil/KukaWritingVariedDense-v0"
POLISHING = "spil/KukaPolishingVariedDense-v0"
SHIFTS = {WRITING: WRITING_SHIFT, POLISHING: POLISHING_SHIFT}


def _rollout(env, policy, seed, options=None):
    obs, info = env.reset(seed=seed, options=options)
    obs_list, rewards, infos = [obs], [], [info]
    done = False
    while not done:
        obs, r, terminated, truncated, info = env.step(policy(obs, env))
        obs_list.append(obs)
        rewards.append(r)
        infos.append(info)
        done = terminated or truncated
    return obs_list, np.array(rewards), infos


def test_the_ids_are_registered_with_their_lengths():
    assert len(RL_ENV_IDS) == 8
    for env_id in RL_ENV_IDS:
        spec = gym.spec(env_id)
        assert spec.max_episode_steps == (100 if "Writing" in env_id else 120)


@pytest.mark.parametrize("env_id", [WRITING, POLISHING])
def test_reset_draws_the_offset_from_np_random(env_id, envs):
    env = envs(env_id)
    hw = np.array(SHIFTS[env_id])
    obs7, info7 = env.reset(seed=7)
    rng, _ = seeding.np_random(7)  # what Gymnasium seeds np_random with
    np.testing.assert_array_equal(info7["scene_offset"], rng.uniform(-hw, hw))
    obs8, info8 = env.reset(seed=8)
    assert not np.allclose(info7["scene_offset"], info8["scene_offset"])
    assert not np.array_equal(obs7, obs8)
    again, info = env.reset(seed=7)
    np.testing.assert_array_equal(again, obs7)
    # unseeded resets keep drawing from the same generator: new tasks every episode
    offsets = [env.reset()[1]["scene_offset"] for _ in range(3)]
    assert len({tuple(o) for o in offsets}) == 3
    assert all(np.all(np.abs(o) <= hw) for o in offsets)
    # the surface moved: the tool starts on it, on the displaced path's start
    assert abs(info["surface_distance"]) < 2e-3
    assert info["goal_error"] < 0.5


def test_only_goal_ids_expose_compute_reward(envs):
    assert not hasattr(envs(WRITING), "compute_reward")  # the checkers' GoalEnv test
    assert hasattr(envs("spil/KukaWritingVariedGoalSparse-v0"), "compute_reward")


def test_the_offset_is_in_the_observation(envs):
    env = envs(WRITING)
    obs, info = env.reset(seed=3)
    n_base = env.observation_space.shape[0] - 9
    np.testing.assert_allclose(obs[n_base : n_base + 3], info["scene_offset"] / 0.02, rtol=1e-6)
    np.testing.assert_array_equal(obs[-3:], [0.0, 0.0, 1.0])  # the board's normal
    goal = envs("spil/KukaWritingVariedGoalSparse-v0")
    gobs, ginfo = goal.reset(seed=3)
    np.testing.assert_array_equal(ginfo["scene_offset"], info["scene_offset"])
    np.testing.assert_allclose(gobs["desired_goal"], 100 * info["scene_offset"], rtol=1e-6)
    assert goal.observation_space.contains(gobs)


def _zero(obs, env):
    return np.zeros(env.action_space.shape, dtype=np.float32)


def _oracle(obs, env):
    """The residual that holds the tool on the moved surface: a = h g / V."""
    return np.clip(25.0 * env.task.offset / env.action_map.max_speed, -1, 1).astype(np.float32)


@pytest.mark.parametrize("env_id", [WRITING, POLISHING])
def test_the_prior_alone_fails_a_moved_surface_and_a_residual_can_succeed(env_id, envs):
    env = envs(env_id)
    hw = np.array(SHIFTS[env_id])
    far = np.array([1.0, -1.0, -1.0]) * hw  # a corner of the box
    _, rewards, infos = _rollout(env, _zero, 0, {"scene_offset": far})
    assert not infos[-1]["is_success"]
    assert rewards.sum() < -5.0  # dense: there is something to learn
    _, rewards, infos = _rollout(env, _oracle, 0, {"scene_offset": far})
    assert infos[-1]["is_success"]
    assert -2.0 < rewards.sum() <= 0.0
    # with no offset, the prior alone is the solution
    _, _, infos = _rollout(env, _zero, 0, {"scene_offset": np.zeros(3)})
    assert infos[-1]["is_success"]


@pytest.mark.parametrize(
    ("env_id", "action_type"),
    [(WRITING, "cartesian_residual"), (POLISHING, "cartesian_residual"), (WRITING, "joint_tanh")],
)
def test_dense_and_sparse_returns_are_bounded_for_every_action_type(env_id, action_type, envs):
    env = envs(env_id, action_type=action_type)
    env.action_space.seed(0)
    policies = {
        "zero": _zero,
        "random": lambda obs, env: env.action_space.sample(),
        "plus": lambda obs, env: np.ones(env.action_space.shape, dtype=np.float32),
        "minus": lambda obs, env: -np.ones(env.action_space.shape, dtype=np.float32),
    }
    for name, policy in policies.items():
        _, rewards, infos = _rollout(env, policy, 1)
        m = np.array([i["goal_error"] for i in infos[1:]])
        np.testing.assert_allclose(rewards, -np.minimum(m, 10.0) / 10.0, rtol=1e-6)
        sparse = -(m > 1.0).astype(float)  # what the sparse ids return for the same steps
        for r in (rewards, sparse):
            assert np.all(r <= 0.0) and np.all(r >= -1.0)
            assert -len(r) <= r.sum() <= 0.0
        if name != "zero":
            assert rewards.sum() < -1.0, name  # box-edge and random actions cost
    sparse_env = envs(env_id, action_type=action_type, reward_type="sparse")
    _, rewards, infos = _rollout(sparse_env, _zero, 1)
    np.testing.assert_array_equal(
        rewards, -(np.array([i["goal_error"] for i in infos[1:]]) > 1.0).astype(float)
    )


@pytest.mark.parametrize("reward_type", ["dense", "sparse"])
def test_compute_reward_is_the_step_reward_on_batches(reward_type, envs):
    env = envs("spil/KukaPolishingVariedGoalSparse-v0", reward_type=reward_type)
    env.action_space.seed(2)
    obs, rewards, infos = _rollout(env, lambda o, e: 0.3 * e.action_space.sample(), 4)
    ag = np.stack([o["achieved_goal"] for o in obs[1:]])
    dg = np.stack([o["desired_goal"] for o in obs[1:]])
    batch = env.compute_reward(ag, dg, np.array(infos[1:], dtype=object))
    assert batch.shape == rewards.shape
    np.testing.assert_array_equal(batch, rewards)
    # one step at a time, as the env computes it
    assert [env.compute_reward(a, d, i) for a, d, i in zip(ag, dg, infos[1:])] == list(rewards)
    # (2, n) batches, achieved goals as desired ones (HER's relabelling), no infos
    assert np.all(env.compute_reward(ag, ag, [{}] * len(ag)) == 0.0)
    two = env.compute_reward(np.stack([ag, dg]), np.stack([dg, dg]), None)
    np.testing.assert_array_equal(two[0], rewards)
    # success is "every step so far within tolerance"
    ok = np.cumprod([i["goal_error"] <= 1.0 for i in infos]).astype(bool)
    assert [i["is_success"] for i in infos] == list(ok)


@settings(max_examples=30, deadline=None)
@given(
    st.floats(-1e3, 1e3),
    st.floats(-1e3, 1e3),
    st.floats(-1e3, 1e3),
    st.floats(0.0, 0.49 * np.pi),
    st.floats(0.0, 2 * np.pi),
)
def test_surface_frame_and_normalised_error(t1, t2, s, theta, phi):
    n = np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])
    frame = surface_frame(n)
    np.testing.assert_allclose(frame.T @ frame, np.eye(3), atol=1e-12)
    assert np.linalg.det(frame) == pytest.approx(1.0)
    np.testing.assert_array_equal(frame[:, 2], n)
    # t_1 lies in the plane of the world x axis and n, on the side of +x
    assert frame[:, 0] @ np.cross(n, [1.0, 0.0, 0.0]) == pytest.approx(0.0, abs=1e-12)
    assert frame[0, 0] > 0
    e_world = frame @ np.array([t1, t2, s])
    dg = np.array([0.3, -2.0, 5.0])
    m = normalised_error(frame.T @ (frame @ dg + e_world), dg)
    expected = np.sqrt(t1**2 + t2**2 + (s / 0.5) ** 2)
    assert m == pytest.approx(expected, rel=1e-9, abs=1e-9 * (1 + abs(t1) + abs(t2) + abs(s)))
    np.testing.assert_array_equal(surface_frame([0.0, 0.0, 1.0]), np.eye(3))


def test_copies_replay_the_drawn_task(envs):
    env = envs(WRITING)
    env.reset()  # unseeded: the copy cannot redraw it from a seed
    a = np.array([0.2, -0.1, 0.3], dtype=np.float32)
    for _ in range(3):
        env.step(a)
    clone = copy.deepcopy(env)
    try:
        np.testing.assert_array_equal(clone.task.offset, env.task.offset)
        np.testing.assert_array_equal(clone.step(a)[0], env.step(a)[0])
        np.testing.assert_array_equal(
            clone.reset()[1]["scene_offset"], env.reset()[1]["scene_offset"]
        )
    finally:
        clone.close()


def test_bad_arguments_name_themselves(envs):
    env = envs(WRITING)
    with pytest.raises(ValueError, match="scene_offset"):
        env.reset(options={"scene_offset": [0.5, 0.0, 0.0]})
    with pytest.raises(ValueError, match="scene_offset"):
        env.reset(options={"scene_offset": [np.nan, 0.0, 0.0]})
    with pytest.raises(ValueError, match="scene_offset"):
        env.reset(options={"scene_offset": [0.0, 0.0]})
    with pytest.raises(ValueError, match="reward_type"):
        gym.make(WRITING, reward_type="shaped")
    with pytest.raises(TypeError, match="goal_conditioned"):
        gym.make(WRITING, goal_conditioned="yes")
    goal = envs("spil/KukaWritingVariedGoalSparse-v0")
    goal.reset(seed=0)
    with pytest.raises(ValueError, match="achieved_goal"):
        goal.compute_reward(np.zeros((4, 3)), np.zeros((3, 3)), {})
    assert goal.compute_reward(np.zeros(3), np.zeros(3), None) == 0.0


def test_sac_with_her_trains_on_a_goal_id(tmp_path, monkeypatch):
    from stable_baselines3 import SAC, HerReplayBuffer
    from stable_baselines3.common.logger import configure

    env = gym.make("spil/KukaWritingVariedGoalSparse-v0")
    temp = tmp_path / "system_tmp"  # SB3's default logger used to leave SB3-<date> here
    temp.mkdir()
    monkeypatch.delenv("SB3_LOGDIR", raising=False)
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    try:
        model = SAC(
            "MultiInputPolicy",
            env,
            replay_buffer_class=HerReplayBuffer,
            replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
            learning_starts=100,
            batch_size=32,
            policy_kwargs={"net_arch": [16, 16]},
            seed=0,
        )
        model.set_logger(configure(str(tmp_path / "run"), []))  # the run's own folder
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            model.learn(150)
        assert [p for p in temp.iterdir() if p.name.startswith("SB3-")] == []
        assert model.num_timesteps == 150
        buffer = model.replay_buffer
        sample = buffer.sample(64)  # relabelled goals, rewards from env.compute_reward
        r = sample.rewards.numpy().ravel()
        assert set(np.unique(r)) <= {-1.0, 0.0}
        assert np.any(r == 0.0)  # hindsight goals the tool reached
    finally:
        env.close()
