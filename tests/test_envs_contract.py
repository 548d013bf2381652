"""The Gymnasium contract at the registered defaults, for every id x action type x render
mode: both checkers with warnings as errors, registered lengths, determinism after a reset
one step in, independent copies (deepcopy, pickle across processes), success in ``info``,
a dead display, bounded arguments, and what ``render()`` shows.

Budget: about 60 s (twelve checker runs and one spawned process), and about 25 s for the
varied RL ids (ten checker runs, eight 100-120 step episodes).
"""

import copy
import multiprocessing
import pickle

import gymnasium as gym
import numpy as np
import pytest

import spil.envs  # noqa: F401  (registers the ids)
from spil.envs.registration import ENV_IDS, RL_ENV_IDS

KUKA_IDS = ["spil/KukaWriting-v0", "spil/KukaPolishing-v0"]
ICUB_ID = "spil/ICubSequencing-v0"
CONFIGS = [(i, {"action_type": a}) for i in KUKA_IDS for a in ("cartesian_residual", "joint_tanh")]
CONFIGS.append((ICUB_ID, {}))
RENDER_MODES = [None, "rgb_array", "human"]
# the varied RL ids (Box and Dict observations): every id headless, two rendering
RL_CONFIGS = [(i, None) for i in RL_ENV_IDS]
RL_CONFIGS += [
    ("spil/KukaWritingVariedDense-v0", "rgb_array"),
    ("spil/KukaPolishingVariedGoalSparse-v0", "rgb_array"),
]


@pytest.mark.parametrize("render_mode", RENDER_MODES)
@pytest.mark.parametrize(("env_id", "kwargs"), CONFIGS, ids=lambda c: str(c))
def test_checkers_pass_at_registered_defaults(
    env_id, kwargs, render_mode, monkeypatch, env_checkers
):
    monkeypatch.delenv("DISPLAY", raising=False)  # "human" runs headless without a display
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    env_checkers(env_id, render_mode, **kwargs)


@pytest.mark.parametrize(("env_id", "render_mode"), RL_CONFIGS)
def test_checkers_pass_on_the_varied_ids(env_id, render_mode, env_checkers):
    env_checkers(env_id, render_mode)


@pytest.mark.parametrize("env_id", ENV_IDS + RL_ENV_IDS)
def test_max_episode_steps_is_registered_and_is_the_episode_length(env_id):
    env = gym.make(env_id)
    try:
        assert env.spec.max_episode_steps == env.unwrapped.n_steps
        env.reset()
        a = np.zeros(env.action_space.shape)
        steps, truncated = 0, False
        while not truncated:
            *_, terminated, truncated, _ = env.step(a)
            assert not terminated
            steps += 1
        assert steps == env.spec.max_episode_steps
    finally:
        env.close()


@pytest.mark.parametrize("env_id", KUKA_IDS)
def test_a_reset_one_or_two_steps_in_is_a_fresh_start(env_id):
    """The checker's case: contacts left by a short episode must not leak into the next."""
    env = gym.make(env_id).unwrapped
    fresh = gym.make(env_id).unwrapped
    try:
        a = np.array([0.3, -0.2, 0.5])
        fresh.reset(seed=1)
        reference = [fresh.step(a)[0] for _ in range(3)]
        for k in (1, 2, 1):
            env.reset(seed=1)
            for _ in range(k):
                env.step(a)
        env.reset(seed=1)
        for want in reference:
            np.testing.assert_array_equal(env.step(a)[0], want)
    finally:
        env.close()
        fresh.close()


# --------------------------------------------------------------------------- copies
def _advance(env, n, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        env.step(rng.uniform(-1, 1, env.action_space.shape))


@pytest.mark.parametrize("env_id", [*KUKA_IDS, ICUB_ID])
def test_deepcopy_and_pickle_are_independent_bit_identical_copies(env_id):
    env = gym.make(env_id).unwrapped
    try:
        env.reset(seed=4)
        _advance(env, 15)
        if env_id != ICUB_ID:
            env.apply_external_force([0.0, 0.0, 40.0], 0.05)
            _advance(env, 5, seed=1)
        clones = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
        a = np.full(env.action_space.shape, 0.5)
        obs = [e.step(a)[0] for e in (env, *clones)]
        for o in obs[1:]:
            np.testing.assert_array_equal(o, obs[0])
        before = env.step(a)[0]  # the original, one step further
        state_after = copy.deepcopy(env)
        _advance(clones[0], 10, seed=2)  # stepping a copy leaves the original alone
        np.testing.assert_array_equal(env.step(a)[0], state_after.step(a)[0])
        assert not np.array_equal(before, clones[0].step(a)[0])
        for c in clones:
            c.close()
        del clones
        env.step(a)  # closing and deleting copies leaves the original connected
        state_after.close()
    finally:
        env.close()
    closed = copy.deepcopy(env)
    with pytest.raises(RuntimeError, match="closed"):
        closed.reset()
    with pytest.raises(TypeError, match="deepcopy"):
        copy.copy(env)


def _child_steps(payload: bytes, actions: np.ndarray) -> np.ndarray:
    env = pickle.loads(payload)
    try:
        return np.array([env.step(a)[0] for a in actions])
    finally:
        env.close()


def test_an_env_unpickled_in_another_process_continues_the_episode():
    env = gym.make("spil/KukaPolishing-v0", action_type="joint_tanh").unwrapped
    try:
        env.reset(seed=2)
        _advance(env, 10)
        payload = pickle.dumps(env)
        actions = np.random.default_rng(5).uniform(-1, 1, (5, 7))
        with multiprocessing.get_context("spawn").Pool(1) as pool:
            remote = pool.apply(_child_steps, (payload, actions))
        local = np.array([env.step(a)[0] for a in actions])
        np.testing.assert_array_equal(remote, local)
    finally:
        env.close()


# --------------------------------------------------------------------------- success
@pytest.mark.parametrize("env_id", KUKA_IDS)
def test_success_is_reported_at_every_step_and_means_the_task(env_id):
    env = gym.make(env_id, action_type="joint_tanh").unwrapped
    try:
        crit = env.task.success
        for action, expected in ((np.zeros(7), True), (np.ones(7), False)):
            _, info = env.reset()
            assert info["is_success"] is True  # nothing failed yet
            flags, done = [], False
            while not done:
                *_, done, info = env.step(action)
                flags.append(info["is_success"])
                held = (
                    info["tracking_error"] <= crit.tracking
                    and abs(info["surface_distance"]) <= crit.surface
                )
                if not held:
                    assert not info["is_success"]
            assert flags[-1] is expected
            assert all(flags[i] >= flags[i + 1] for i in range(len(flags) - 1))  # never regained
    finally:
        env.close()


def test_success_needs_the_via_points():
    env = gym.make("spil/KukaWriting-v0").unwrapped
    try:
        env.reset(options={"via_points": [(2.0, (0.55, 0.0, 0.2))]})
        done = False
        while not done:
            *_, done, info = env.step(np.zeros(3))
        assert info["via_point_errors"][0] <= env.task.success.via_point
        assert info["is_success"]
        # a 12 N sideways push on the tool before the via-point: tracking (< 1 cm) and
        # contact (< 5 mm) hold, the via-point (5 mm) is missed
        env.reset(options={"via_points": [(2.0, (0.55, 0.0, 0.2))]})
        done, k, worst_tracking, worst_surface = False, 0, 0.0, 0.0
        while not done:
            if k == 204:
                env.apply_external_force(
                    [0.0, 12.0, 0.0], 0.4, link=7, position=env.robot.tool_position()
                )
            *_, done, info = env.step(np.zeros(3))
            worst_tracking = max(worst_tracking, info["tracking_error"])
            worst_surface = max(worst_surface, abs(info["surface_distance"]))
            k += 1
        assert worst_tracking <= env.task.success.tracking
        assert worst_surface <= env.task.success.surface
        assert info["via_point_errors"][0] > env.task.success.via_point
        assert not info["is_success"]
    finally:
        env.close()


def test_icub_success_needs_tracking_and_a_low_j_kl():
    from spil.envs.icub.env import SUCCESS_MEAN_KL

    env = gym.make(ICUB_ID).unwrapped
    try:
        for action, expected in ((np.zeros(7), True), (np.ones(7), False)):
            env.reset()
            done, total = False, 0.0
            while not done:
                _, r, _, done, info = env.step(action)
                total -= r
                assert "is_success" in info
            assert info["j_kl"] == pytest.approx(total)
            assert info["is_success"] is expected
            assert (info["j_kl"] <= SUCCESS_MEAN_KL * env.n_steps) is expected
    finally:
        env.close()


# --------------------------------------------------------------------------- display, bounds
@pytest.mark.parametrize("env_id", [KUKA_IDS[0], ICUB_ID])
def test_human_mode_with_a_dead_display_raises_a_clear_error(env_id, monkeypatch):
    monkeypatch.setenv("DISPLAY", ":987")
    with pytest.raises(RuntimeError, match=r"DISPLAY=':987' cannot be opened"):
        gym.make(env_id, render_mode="human")


def test_arguments_are_bounded_with_the_limit_in_the_message():
    env = gym.make("spil/KukaWriting-v0").unwrapped
    try:
        env.reset()
        with pytest.raises(ValueError, match=r"link must be an int in \[-1, 7\]"):
            env.apply_external_force([0, 0, 1], 0.1, link=999)
        with pytest.raises(TypeError, match="link"):
            env.apply_external_force([0, 0, 1], 0.1, link=1.5)
        with pytest.raises(ValueError, match=r"duration must lie in \(0, 300\]"):
            env.apply_external_force([0, 0, 1], 1e9)
        env.step(np.zeros(3))  # nothing was queued by the refused calls
        with pytest.raises(ValueError, match=r"duration must lie in \(0, 300\]"):
            env.reset(options={"duration": 1e5})
        with pytest.raises(ValueError, match=r"control_hz must lie in \[1, 240\]"):
            env.reset(options={"control_hz": 1e-9})
    finally:
        env.close()
    with pytest.raises(ValueError, match=r"control_hz must lie in \[1, 240\]"):
        gym.make("spil/KukaWriting-v0", control_hz=1e-9)
    with pytest.raises(ValueError, match=r"physics_hz must lie in \[60, 2000\]"):
        gym.make("spil/KukaWriting-v0", physics_hz=1e7)
    with pytest.raises(ValueError, match=r"render_width must lie in \[1, 4096\]"):
        gym.make("spil/KukaWriting-v0", render_width=0)
    with pytest.raises(ValueError, match=r"render_pitch"):
        gym.make("spil/KukaWriting-v0", render_pitch=95.0)
    with pytest.raises(ValueError, match=r"max_null_speed must be <= 5.0"):
        gym.make(ICUB_ID, max_null_speed=6.0)
    with pytest.raises(ValueError, match=r"max_null_speed must be > 0.0"):
        gym.make(ICUB_ID, max_null_speed=0.0)
    with pytest.raises(TypeError, match=r"max_null_speed must be a real number"):
        gym.make(ICUB_ID, max_null_speed="0.5")
    with pytest.raises(ValueError, match=r"control_rate must be <= 100"):
        gym.make(ICUB_ID, control_rate=1e6)


# --------------------------------------------------------------------------- render
def test_frames_use_the_camera_arguments_and_markers_do_not_touch_the_physics():
    kwargs = {"action_type": "joint_tanh", "via_points": [(1.0, (0.55, 0.02, 0.2))]}
    plain = gym.make("spil/KukaWriting-v0", **kwargs).unwrapped
    shown = gym.make(
        "spil/KukaWriting-v0",
        render_mode="rgb_array",
        render_width=200,
        render_height=120,
        render_target_position=(0.55, 0.0, 0.2),
        render_distance=0.6,
        render_yaw=90.0,
        render_pitch=-80.0,
        **kwargs,
    ).unwrapped
    try:
        a = np.full(7, 0.2)
        plain.reset(seed=0)
        shown.reset(seed=0)
        first = shown.render()
        assert first.shape == (120, 200, 3) and first.dtype == np.uint8
        for _ in range(200):
            np.testing.assert_array_equal(plain.step(a)[0], shown.step(a)[0])
        last = shown.render()
        assert np.abs(last.astype(int) - first.astype(int)).sum() > 0
        c = shown.sim.client
        markers = shown.markers
        inked = [b for b in markers._ink if c.getBasePositionAndOrientation(b)[0][2] > -1.0]
        assert len(inked) > 10  # ink dots were laid ...
        for b in inked:  # ... on the board
            assert abs(c.getBasePositionAndOrientation(b)[0][2] - 0.2) <= 2e-3
        for b in markers._prior + markers._via + markers._ink:  # visual only
            assert c.getCollisionShapeData(b, -1) == ()
        assert plain.markers is None  # envs that do not render carry no marker bodies
    finally:
        plain.close()
        shown.close()
