"""``spil/ICubSequencing-v0``: Gymnasium/SB3 conformance, determinism, isolation, limits,
memory, rendering, vector envs, and the return = -J_KL identity.

iCub loads in ~0.5 s, so instances are shared through module-scoped fixtures.
Budget: < 40 s (the spawn AsyncVectorEnv smoke run is most of it).
"""

import gc
import importlib.util
import os
import tracemalloc
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest

import spil.envs  # noqa: F401  (registers the ids)
from spil.envs.icub.env import ICubSequencingEnv
from spil.envs.icub.robot import DEFAULT_ACTIVE_JOINTS, WRIST_JOINTS
from spil.imitation.sequencing import ActivationSchedule
from spil.io import save_npz

ENV_ID = "spil/ICubSequencing-v0"


@pytest.fixture(scope="module")
def env():
    e = ICubSequencingEnv()
    yield e
    e.close()


@pytest.fixture(scope="module")
def env_b():
    e = ICubSequencingEnv()
    yield e
    e.close()


def _episode(env, actions, seed=0):
    obs, _ = env.reset(seed=seed)
    observations, rewards, infos = [obs], [], []
    for a in actions:
        obs, r, terminated, truncated, info = env.step(a)
        observations.append(obs)
        rewards.append(r)
        infos.append(info)
        assert not terminated
    assert truncated
    return np.array(observations), np.array(rewards), infos


def test_gymnasium_and_sb3_checkers_without_warnings(env):
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check(env, skip_render_check=True)
        sb3_check(env, warn=True)


def test_gymnasium_checker_with_render_check_on_the_registered_env():
    from gymnasium.utils.env_checker import check_env as gym_check

    made = gymnasium.make(ENV_ID, render_mode="rgb_array")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            # renders this instance, then makes one env per declared render mode from the spec
            gym_check(made.unwrapped)
    finally:
        made.close()


def test_spaces_and_episode_length(env):
    assert env.action_space.dtype == np.float32 and env.observation_space.dtype == np.float32
    assert np.all(np.isfinite(env.observation_space.low))
    assert np.all(np.isfinite(env.observation_space.high))
    assert env.n_steps == 200  # 20 s at 10 Hz
    assert env.metadata is ICubSequencingEnv.metadata
    assert env.metadata["render_fps"] == env.task.control_rate == 10.0  # one frame per step
    with pytest.raises(ValueError, match="options"):
        env.reset(options={"letter": "N"})


def test_return_equals_minus_j_kl_and_tracking(env):
    rng = np.random.default_rng(0)
    theta = rng.normal(scale=0.3, size=env.n_parameters)
    assert env.n_parameters == 35
    obs, rewards, infos = _episode(env, env.parameter_actions(theta))
    assert np.all([env.observation_space.contains(o) for o in obs])
    np.testing.assert_allclose(rewards.sum(), -env.rollout_cost(theta), rtol=1e-12)
    np.testing.assert_allclose(rewards, [-i["kl"] for i in infos])
    assert max(i["cartesian_error"] for i in infos) < 1e-3
    assert min(i["joint_limit_margin"] for i in infos) > 0
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(7, np.float32))


def test_determinism_within_and_across_instances(env, env_b):
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, size=(env.n_steps, 7)).astype(np.float32)
    first = _episode(env, actions, seed=3)
    second = _episode(env, actions, seed=3)
    other = _episode(env_b, actions, seed=3)
    for a, b, c in zip(first[:2], second[:2], other[:2]):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, c)


def test_client_isolation_interleaved(env, env_b):
    rng = np.random.default_rng(2)
    acts_a = rng.uniform(-1, 1, size=(env.n_steps, 7))
    acts_b = rng.uniform(-1, 1, size=(env.n_steps, 7))
    alone_a = _episode(env, acts_a)[0]
    alone_b = _episode(env_b, acts_b)[0]
    env.reset(seed=0)
    env_b.reset(seed=0)
    inter_a, inter_b = [], []
    for a, b in zip(acts_a, acts_b):
        inter_a.append(env.step(a)[0])
        inter_b.append(env_b.step(b)[0])
        # each pybullet world holds its own robot's configuration
        for e in (env, env_b):
            _ = e.sim  # brings the body to the IK state
            np.testing.assert_allclose(e.robot.positions(), e._q, atol=1e-12)
    np.testing.assert_array_equal(np.array(inter_a), alone_a[1:])
    np.testing.assert_array_equal(np.array(inter_b), alone_b[1:])
    assert env.sim.client._client != env_b.sim.client._client


def test_tanh_mode_never_violates_limits(env):
    lo, hi = env.task.lower, env.task.upper
    rng = np.random.default_rng(4)
    for actions in (
        np.ones((env.n_steps, 7)),
        -np.ones((env.n_steps, 7)),
        np.sign(rng.normal(size=(env.n_steps, 7))) * 1e6,
        rng.uniform(-1, 1, size=(env.n_steps, 7)),
    ):
        _, _, infos = _episode(env, actions)
        q = np.array([i["joint_limit_margins"] for i in infos])
        assert np.all(q > 0), "a joint reached its limit"
        assert max(i["cartesian_error"] for i in infos) < 1e-3
    obs, _ = env.reset(seed=0)
    d = env.task.n_joints
    assert np.all((obs[1 : 1 + d] >= lo) & (obs[1 : 1 + d] <= hi))
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.full(7, np.nan, np.float32))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(6, np.float32))


def test_memory_flat_over_resets(env):
    for _ in range(20):
        env.reset(seed=0)
    gc.collect()
    tracemalloc.start()
    before = tracemalloc.take_snapshot()
    for i in range(500):
        env.reset(seed=i)
        env.step(np.zeros(7, np.float32))
    gc.collect()
    after = tracemalloc.take_snapshot()
    tracemalloc.stop()
    growth = sum(s.size_diff for s in after.compare_to(before, "filename"))
    assert growth < 200_000, growth
    # pybullet's own (C) memory: resident set size over more resets (Linux only).
    statm = Path("/proc/self/statm")
    if statm.exists():
        rss = lambda: int(statm.read_text().split()[1])  # noqa: E731  (pages)
        start = rss()
        for i in range(500):
            env.reset(seed=i)
            env.step(np.zeros(7, np.float32))
        assert (rss() - start) * os.sysconf("SC_PAGE_SIZE") < 5e6


def test_render_frame_and_close_twice():
    e = ICubSequencingEnv(render_mode="rgb_array")
    e.reset(seed=0)
    for _ in range(60):
        e.step(np.zeros(7, np.float32))
    frame = e.render()
    cam = e.sim.camera
    assert frame.shape == (cam.height, cam.width, 3) and frame.dtype == np.uint8
    assert frame.std() > 5  # not a blank image
    e.close()
    e.close()
    for call in (e.reset, lambda: e.step(np.zeros(7, np.float32)), e.render, lambda: e.sim):
        with pytest.raises(RuntimeError, match="the environment is closed"):
            call()


def test_options_plain_space_rate_schedule_and_wrist():
    sched = ActivationSchedule(duration=10.0, windows=((1, 3.0, 7.0),), transition=0.3)
    e = ICubSequencingEnv(
        joint_space="plain",
        control_rate=5.0,
        schedule=sched,
        active_joints=DEFAULT_ACTIVE_JOINTS + WRIST_JOINTS,
        n_basis=4,
    )
    try:
        assert e.n_steps == 50 and e.action_space.shape == (10,) and e.n_parameters == 40
        assert e.metadata == {**ICubSequencingEnv.metadata, "render_fps": 5.0}
        assert ICubSequencingEnv.metadata["render_fps"] == 10.0
        _, rewards, infos = _episode(e, np.zeros((50, 10)))
        assert np.all(np.isfinite(rewards))
        assert max(i["cartesian_error"] for i in infos) < 1e-3
    finally:
        e.close()
    with pytest.raises(ValueError, match="joint_space"):
        ICubSequencingEnv(joint_space="joint")
    with pytest.raises(ValueError, match="render_mode"):
        ICubSequencingEnv(render_mode="ascii")


def test_vector_envs_smoke():
    sync = gymnasium.vector.SyncVectorEnv([lambda: gymnasium.make(ENV_ID)] * 2)
    obs, _ = sync.reset(seed=0)
    assert obs.shape == (2, 30)
    for _ in range(3):
        obs, *_ = sync.step(sync.action_space.sample())
    sync.close()
    # "module:id" makes the spawned subprocesses import envs (which registers the ids) first.
    asyn = gymnasium.vector.AsyncVectorEnv(
        [lambda: gymnasium.make("spil.envs:" + ENV_ID)] * 2, context="spawn"
    )
    obs, _ = asyn.reset(seed=0)
    obs2, rewards, *_ = asyn.step(np.zeros((2, 7), np.float32))
    np.testing.assert_array_equal(obs2[0], obs2[1])
    assert np.all(np.isfinite(rewards))
    asyn.close()


@pytest.fixture(scope="module")
def figure_icub():
    path = Path(__file__).resolve().parents[1] / "scripts" / "figure_icub.py"
    with pytest.MonkeyPatch.context() as mp:
        mp.syspath_prepend(str(path.parent))
        spec = importlib.util.spec_from_file_location("figure_icub", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        yield module


def test_figure_script_loads_theta_without_pickle(tmp_path, figure_icub):
    theta = np.arange(35.0).reshape(5, 7)
    save_npz(tmp_path / "theta.npz", theta=theta)  # what scripts/train_pi2.py writes
    np.testing.assert_array_equal(figure_icub.load_theta(tmp_path / "theta.npz"), theta)
    np.save(tmp_path / "theta.npy", theta.ravel())
    np.testing.assert_array_equal(figure_icub.load_theta(tmp_path / "theta.npy"), theta.ravel())
    np.save(tmp_path / "objects.npy", np.array([{"theta": 0}], dtype=object))
    with pytest.raises(ValueError, match="pickle"):
        figure_icub.load_theta(tmp_path / "objects.npy")
    save_npz(tmp_path / "other.npz", mean=theta)
    with pytest.raises(ValueError, match="'theta'"):
        figure_icub.load_theta(tmp_path / "other.npz")
    with pytest.raises(ValueError, match=r"\.npz"):
        figure_icub.load_theta(tmp_path / "theta.txt")


def test_figure_script_smoke(tmp_path, figure_icub):
    module = figure_icub
    theta = tmp_path / "theta.npz"
    save_npz(theta, theta=np.zeros((5, 7)))  # the layout of train_pi2.py's theta.npz
    out = module.main(
        ["--out", str(tmp_path), "--json", str(tmp_path / "s.json"), "--theta", str(theta)]
    )
    assert len(out["figures"]) == 5 and all(Path(p).stat().st_size > 10_000 for p in out["figures"])
    assert out["theta_cost"] == pytest.approx(out["plain_ik_cost"])
    assert out["posture_feedback_cost"] < out["plain_ik_cost"]
    assert out["plain_ik_max_cartesian_error_m"] < 1e-3
