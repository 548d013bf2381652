"""Gymnasium contract of the KUKA environments: determinism, isolation, errors, closing,
memory, rendering, vectorisation (the checkers at the defaults: test_envs_contract.py).

Budget: about 40 s (the spawn-context AsyncVectorEnv dominates).
"""

import gc
import os

import gymnasium as gym
import numpy as np
import pytest

import spil.envs
from spil.envs.registration import ENV_IDS

KUKA_IDS = [env_id for env_id in ENV_IDS if env_id.startswith("spil/Kuka")]
ACTION_TYPES = ["cartesian_residual", "joint_tanh"]
SHORT = 0.5  # s: 60 steps at 120 Hz, enough for every contract check


def test_ids_are_registered():
    assert KUKA_IDS == ["spil/KukaWriting-v0", "spil/KukaPolishing-v0"]
    assert set(KUKA_IDS) <= set(spil.envs.ENV_IDS)
    for env_id in KUKA_IDS:
        assert env_id in gym.registry


def _make(env_id, **kwargs):
    kwargs.setdefault("duration", SHORT)
    return gym.make(env_id, **kwargs)


# The checkers at the registered defaults: tests/test_envs_contract.py.


def _rollout(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    rewards = []
    for a in actions:
        obs, r, terminated, truncated, _ = env.step(a)
        out.append(obs)
        rewards.append(r)
        if terminated or truncated:
            break
    return np.array(out), np.array(rewards)


@pytest.mark.parametrize("action_type", ACTION_TYPES)
@pytest.mark.parametrize("env_id", KUKA_IDS)
def test_same_seed_and_actions_give_bit_identical_rollouts(env_id, action_type):
    a = _make(env_id, action_type=action_type)
    b = _make(env_id, action_type=action_type)
    try:
        actions = np.random.default_rng(0).uniform(-1, 1, (60,) + a.action_space.shape)
        first = _rollout(a, 3, actions)
        second = _rollout(a, 3, actions)  # same instance again
        other = _rollout(b, 3, actions)  # another instance
        for x, y in ((first, second), (first, other)):
            np.testing.assert_array_equal(x[0], y[0])
            np.testing.assert_array_equal(x[1], y[1])
        assert np.ptp(first[0][:, :7], axis=0).max() > 1e-3  # the arm really moved
    finally:
        a.close()
        b.close()


def test_interleaved_envs_equal_each_run_alone():
    ids = KUKA_IDS + KUKA_IDS[:1]  # two writing envs and a polishing env in one process
    made = [_make(i) for i in ids]
    try:
        rng = np.random.default_rng(1)
        actions = [rng.uniform(-1, 1, (60, 3)) for _ in made]
        alone = [_rollout(e, 5, acts) for e, acts in zip(made, actions)]
        for e in made:
            e.reset(seed=5)
        together = [[] for _ in made]
        for t in range(60):
            for i, e in enumerate(made):
                together[i].append(e.step(actions[i][t])[1])
        for i in range(len(made)):
            np.testing.assert_array_equal(np.array(together[i]), alone[i][1])
    finally:
        for e in made:
            e.close()


@pytest.mark.parametrize("env_id", KUKA_IDS)
def test_reset_seed_semantics(env_id):
    env = _make(env_id)
    try:
        env.reset(seed=7)
        state = env.unwrapped.np_random.bit_generator.state
        env.reset()  # seed=None must not reseed from entropy
        assert env.unwrapped.np_random.bit_generator.state == state
        env.reset(seed=8)
        assert env.unwrapped.np_random.bit_generator.state != state
    finally:
        env.close()


@pytest.mark.parametrize("env_id", KUKA_IDS)
def test_metadata_is_a_constant(env_id):
    env = _make(env_id, render_mode="rgb_array")
    try:
        cls = type(env.unwrapped)
        before = dict(cls.metadata)
        env.reset(seed=0)
        env.render()
        assert env.unwrapped.metadata is cls.metadata
        assert cls.metadata == before
        assert set(cls.metadata["render_modes"]) == {"rgb_array", "human"}
    finally:
        env.close()


def test_render_fps_is_the_control_rate():
    from spil.envs.core.config import EnvConfig
    from spil.envs.core.env import RobotTaskEnv

    default_hz = EnvConfig().control_hz
    assert RobotTaskEnv.metadata["render_fps"] == default_hz == 120.0
    env = _make("spil/KukaWriting-v0", control_hz=60.0, render_mode="rgb_array")
    try:
        u = env.unwrapped
        cls = type(u)
        assert cls.metadata["render_fps"] == default_hz  # the class constant is untouched
        assert u.metadata == {**cls.metadata, "render_fps": 60.0}
        assert env.metadata["render_fps"] == 60.0  # what video recorders read
        env.reset(seed=0, options={"control_hz": 40.0})
        assert u.metadata["render_fps"] == 40.0
        env.reset(seed=0, options={"control_hz": 120.0})
        assert u.metadata is cls.metadata
        env.reset(seed=0)  # back to the instance's own rate
        assert u.metadata["render_fps"] == 60.0 and cls.metadata["render_fps"] == 120.0
    finally:
        env.close()


def test_prior_and_track_caches_stay_bounded():
    from spil.envs.core.env import _CACHE_SIZE

    env = _make("spil/KukaWriting-v0")
    try:
        u = env.unwrapped
        for i in range(_CACHE_SIZE + 4):
            env.reset(options={"duration": 0.1 + 0.01 * i})
            env.reset(options={"duration": 0.1, "control_hz": 120.0 / (i + 1)})
            assert len(u._base_priors) <= _CACHE_SIZE and len(u._base_tracks) <= _CACHE_SIZE
        assert len(u._base_priors) == len(u._base_tracks) == _CACHE_SIZE
        # least recently used goes first: the duration 0.1 prior, used at every step, stays
        prior = u._base_priors[0.1]
        env.reset(options={"duration": 0.1})
        assert u.prior is prior
    finally:
        env.close()


def test_external_forces_are_validated_and_keep_their_own_position():
    env = _make("spil/KukaWriting-v0")
    try:
        u = env.unwrapped
        env.reset(seed=0)
        with pytest.raises(ValueError, match="position contains NaN or inf"):
            u.apply_external_force([0.0, 0.0, 10.0], 0.1, position=[np.nan, 0.0, 0.5])
        with pytest.raises(ValueError, match=r"position must have shape \(3,\)"):
            u.apply_external_force([0.0, 0.0, 10.0], 0.1, position=[0.0, 0.5])
        with pytest.raises(ValueError, match=r"force must have shape \(3,\)"):
            u.apply_external_force(np.zeros((3, 1)), 0.1)
        with pytest.raises(ValueError, match="force contains NaN"):
            u.apply_external_force([np.nan, 0.0, 0.0], 0.1)
        assert u._external == []  # nothing was queued by the refused calls
        # a push at a point, then one at the link's centre of mass, both pending at once
        u.apply_external_force([0.0, 15.0, 0.0], 0.05, link=7, position=u._x)
        u.apply_external_force([0.0, 0.0, 40.0], 0.1)
        for _ in range(15):
            obs, reward, *_ = env.step(np.zeros(3))
            assert np.all(np.isfinite(obs)) and np.isfinite(reward)
        assert u._external == []
        # beyond the maxima of the joint-limit guarantee: refused where it enters
        with pytest.raises(ValueError, match="force must have a norm of at most MAX_FORCE"):
            u.apply_external_force([1e300, 0.0, 0.0], 0.1)
        with pytest.raises(ValueError, match="moment .* must be at most MAX_MOMENT = 2 N m"):
            u.apply_external_force([10.0, 0.0, 0.0], 0.1, position=[0.0, 1e300, 0.0])
        with pytest.raises(ValueError, match="MAX_MOMENT"):
            u.apply_external_force([10.0, 0.0, 0.0], 0.1, position=u._x)  # far from the elbow
        assert u._external == []
        obs, _ = env.reset(seed=0)  # reset restores a valid state
        assert np.all(np.isfinite(obs)) and np.isfinite(env.step(np.zeros(3))[1])
    finally:
        env.close()


@pytest.mark.parametrize("env_id", KUKA_IDS)
def test_bad_actions_and_options_raise(env_id):
    env = _make(env_id)
    try:
        env.reset(seed=0)
        with pytest.raises(ValueError, match="NaN"):
            env.step(np.array([np.nan, 0.0, 0.0]))
        with pytest.raises(ValueError, match="NaN or inf"):
            env.step(np.array([np.inf, 0.0, 0.0]))
        with pytest.raises(ValueError, match="shape"):
            env.step(np.zeros(5))
        # same size, other shape: refused, not reshaped
        for bad in (np.zeros((3, 1)), np.zeros((1, 3)), [[0.0, 0.0, 0.0]], np.zeros((3, 1, 1))):
            with pytest.raises(ValueError, match=r"action must have shape \(3,\), got"):
                env.step(bad)
        with pytest.raises(ValueError, match=r"action must have shape \(3,\), got \(\)"):
            env.step(0.0)
        with pytest.raises(ValueError, match="unknown reset options"):
            env.reset(options={"via_point": None})
        with pytest.raises(ValueError, match="via_points"):
            env.reset(options={"via_points": [(10.0, [0.5, 0.0, 0.2])]})
        with pytest.raises(ValueError, match="multiple of control_hz"):
            env.reset(options={"control_hz": 100.0})
    finally:
        env.close()
    with pytest.raises(ValueError, match="action_type"):
        gym.make(env_id, action_type="joint_position")
    with pytest.warns(UserWarning, match="render_mode"):  # gymnasium's own warning first
        with pytest.raises(ValueError, match="render_mode"):
            gym.make(env_id, render_mode="ansi")


@pytest.mark.parametrize("env_id", KUKA_IDS)
def test_step_after_the_end_and_close_twice(env_id):
    env = _make(env_id, duration=0.05)
    env.reset(seed=0)
    truncated = False
    while not truncated:
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        assert not terminated
    assert info["is_success"] in (True, False)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(3))
    env.close()
    env.close()
    with pytest.raises(RuntimeError, match="closed"):
        env.unwrapped.reset()


@pytest.mark.parametrize("env_id", KUKA_IDS)
def test_reward_terms_are_reported_and_sum_up(env_id):
    env = _make(env_id)
    try:
        env.reset(seed=0)
        env.action_space.seed(0)
        for _ in range(20):
            obs, reward, _, _, info = env.step(env.action_space.sample())
            terms = [v for k, v in info.items() if k.startswith("reward_")]
            assert len(terms) == 4
            assert reward == pytest.approx(sum(terms), abs=1e-9)
            assert np.isfinite(reward)
            assert env.observation_space.contains(obs)
    finally:
        env.close()


def _rss_bytes():
    with open(f"/proc/{os.getpid()}/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


@pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="needs /proc")
@pytest.mark.parametrize("env_id", KUKA_IDS)
def test_memory_is_flat_over_500_resets(env_id):
    env = _make(env_id)
    try:
        for _ in range(50):  # warm-up: caches, allocator pools
            env.reset()
            env.step(np.zeros(3))
        gc.collect()
        before = _rss_bytes()
        for i in range(500):
            env.reset(seed=i)
            env.step(np.zeros(3))
        gc.collect()
        assert _rss_bytes() - before < 4 * 2**20
    finally:
        env.close()


@pytest.mark.parametrize("env_id", KUKA_IDS)
def test_rgb_array_frames(env_id):
    env = _make(env_id, render_mode="rgb_array")
    try:
        env.reset(seed=0)
        frame = env.render()
        assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
        assert frame.std() > 5.0
        for _ in range(30):
            env.step(np.ones(3))
        assert not np.array_equal(env.render(), frame)  # the arm moved in the picture
    finally:
        env.close()
    env = _make(env_id)
    try:
        env.reset(seed=0)
        assert env.render() is None
    finally:
        env.close()


def test_sync_vector_env_smoke():
    venv = gym.vector.SyncVectorEnv([lambda i=i: _make(KUKA_IDS[i % 2]) for i in range(2)])
    try:
        obs, _ = venv.reset(seed=0)
        assert obs.shape == (2, 32)
        for _ in range(5):
            obs, rewards, _, _, _ = venv.step(np.zeros((2, 3), dtype=np.float32))
        assert np.all(np.isfinite(rewards))
    finally:
        venv.close()


def _make_writing():
    import spil.envs  # noqa: F401  (registers the ids in the spawned process)

    return gym.make("spil/KukaWriting-v0", duration=SHORT)


def _make_polishing():
    import spil.envs  # noqa: F401

    return gym.make("spil/KukaPolishing-v0", duration=SHORT)


def test_async_vector_env_spawn_smoke():
    venv = gym.vector.AsyncVectorEnv([_make_writing, _make_polishing], context="spawn")
    try:
        obs, _ = venv.reset(seed=0)
        assert obs.shape == (2, 32)
        for _ in range(5):
            obs, rewards, _, _, _ = venv.step(np.zeros((2, 3), dtype=np.float32))
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rewards))
    finally:
        venv.close()


def test_reset_options_apply_to_one_episode():
    from spil.envs.kuka.polishing import default_demonstrations

    env = _make("spil/KukaWriting-v0")
    try:
        u = env.unwrapped
        env.reset(seed=0)
        default_means = u.track.means.copy()
        env.reset(options={"demonstrations": "S", "control_hz": 60.0, "duration": 1.0})
        assert u.n_substeps == 4 and u.n_steps == 60
        assert not np.allclose(u.track.means, default_means[: len(u.track.means)])
        env.reset()
        assert u.n_substeps == 2 and u.n_steps == 60  # SHORT episode at 120 Hz again
        np.testing.assert_array_equal(u.track.means, default_means)
    finally:
        env.close()
    env = _make("spil/KukaPolishing-v0")
    try:
        demos = default_demonstrations(seed=3)
        env.reset(options={"demonstrations": demos})
        first = env.unwrapped.track.means.copy()
        env.reset(options={"demonstrations": demos})  # same object: prior reused
        np.testing.assert_array_equal(env.unwrapped.track.means, first)
        with pytest.raises(ValueError, match="demonstrations"):
            env.reset(options={"demonstrations": np.zeros((1, 10, 3))})
    finally:
        env.close()
